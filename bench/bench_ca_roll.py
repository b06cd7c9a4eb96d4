"""C<->A lifted against rolled (issue 12): `.venv/bin/python bench/bench_ca_roll.py`.

For C->A and A->C with the bow at the frog, the middle and the tip, prints
- the lifted crossing's time: today's planner (`Planner.transition`, as bench_crossings.py), from
  the same bow place on the first string to where the roll lands on the last;
- the roll across the strings between, rest to rest with the bow held still: `compiler.roll`'s
  paths C->G->D->A (or back) sampled, joined, through IK, timed with TOPP-RA at the rig's joint
  speed, acceleration and torque limits (`compiler.timing.topp.min_time` on 800 gridpoints, limits
  x 0.95, else the first of 0.9, 0.85, 0.8 whose dense re-check holds the real limits: printed) -
  one motion, the arm does not stop on G or D;
- what the strings between do on that timed path, sampled every control period and judged with
  `sounding.sounding_samples`: how long each is pressed alone (it would sound that long if the
  bow slid: in a legato roll) and how long it sounds here (the bow is still: it should not);
- where a roll lands off the bow (its crossing place outside 0..1) the row says so and, for the
  frog or the tip, the place nearest it from which the whole roll stays on the bow is used.

"pick": legato rolls slide the bow, so a string between would sound as long as it is pressed
alone: lift where that passes SOUND_BETWEEN_MAX_S (the issue's rule); "faster": which of the two
times is shorter. The lift is today's rest-to-rest moves (stops between them, 95 % of the
limits); the roll is one TOPP-RA motion, what the continuous backend runs, not `--motion moves`.

Then the adjacent rolls (rest to rest) against their lifts, for comparison, and the same rolls as
`--motion moves` would run them: the fewest equal-phase straight tool moves whose chords keep the
hair within the penetration tolerance of what the force needs on the string it presses most and
no other string pressed, each a rest-to-rest movel timed as the planner times its movels. The motion times are
computed, not measured; the wall time and a calibration loop are printed beside them.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compiler.bow_plan import PIECE_SAMPLES, PIECE_SAMPLING_MARGIN_M  # noqa: E402
from compiler.ir.common import String  # noqa: E402
from compiler.ir.performance import Transition, TransitionKind  # noqa: E402
from compiler.kinematics.pose import interpolate_frames, matrix_to_pose  # noqa: E402
from compiler.planning import Planner  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.roll import crossing_place, double_stop_band, roll_transforms  # noqa: E402
from compiler.sounding import sounding_samples  # noqa: E402
from compiler.timing.limits import JointLimits  # noqa: E402
from compiler.timing.topp import min_time  # noqa: E402
from bench_compile import calibration_s  # noqa: E402  (the bench folder is on sys.path)

PLACES = (("frog", 0.0), ("middle", 0.5), ("tip", 1.0))
# Samples of each adjacent roll's phase -1..1.
ROLL_SAMPLES = 41
# The rule: lift where a roll would sound the strings between longer than this.
SOUND_BETWEEN_MAX_S = 0.015
# Rolls as rest-to-rest movels: at most this many, chords measured at BowPlan's points.
MAX_ROLL_PIECES = 12
# TOPP-RA's grid on the joint path, and the limit margins tried in turn.
GRIDPOINTS = 800
MARGINS = (0.95, 0.9, 0.85, 0.8)



def chain(a: String, b: String) -> list[String]:
    step = 1 if b.order > a.order else -1
    return [s for s in String if min(a.order, b.order) <= s.order <= max(a.order, b.order)][::step]


def landings(plan, strings: list[String], b0: float) -> list[float]:
    """The bow place on each string of the chain (NaN once a roll lands off the bow)."""
    places = [b0]
    for f, t in zip(strings, strings[1:]):
        places.append(float(crossing_place(plan, f, t, places[-1])[0]) if np.isfinite(places[-1]) else np.nan)
    return places


def start_on_bow(plan, strings: list[String], b0: float) -> float:
    """b0 if the whole chain lands on the bow, else the start nearest b0 from which it does (bisection)."""
    if np.all(np.isfinite(landings(plan, strings, b0))):
        return b0
    good = 0.5
    bad = b0
    for _ in range(30):
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if np.all(np.isfinite(landings(plan, strings, mid))) else (good, mid)
    return good


def roll_path(plan, strings: list[String], places: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """T_base_tcp (n, 4, 4) of the rolls along the chain, and the string the hair is on (n,)."""
    phases = np.linspace(-1.0, 1.0, ROLL_SAMPLES)
    T, on = [], []
    for i, (f, t) in enumerate(zip(strings, strings[1:])):
        keep = slice(0 if i == 0 else 1, None)  # the junction: the last roll's end is this one's start
        b = np.where(phases <= 0, places[i], places[i + 1])
        T.append(roll_transforms(plan, f, t, b, phases)[keep])
        on.append(np.where(phases <= 0, f.order, t.order)[keep])
    return np.concatenate(T), np.concatenate(on)


def movel_roll(planner: Planner, a: String, z: String, places: list[float]) -> tuple[int, float, float]:
    """(pieces, their total time [s], the chords' largest penetration error [m]) of the roll a -> z
    as rest-to-rest movels (see the module docstring)."""
    plan = planner.bow_plan
    k, j = a.order, z.order
    others = [x for x in range(4) if x not in (k, j)]
    limit = plan.contact.penetration_tolerance_m - PIECE_SAMPLING_MARGIN_M
    for n in range(2, MAX_ROLL_PIECES + 1, 2):
        phases = np.linspace(-1.0, 1.0, n + 1)
        T = roll_transforms(plan, a, z, np.where(phases <= 0, places[0], places[1]), phases)
        st = plan.bow.state(interpolate_frames(T[:-1], T[1:], np.linspace(0.0, 1.0, PIECE_SAMPLES)).reshape(-1, 4, 4))
        on = np.where(st.penetration_m[:, k] >= st.penetration_m[:, j], k, j)
        rows = np.arange(len(on))
        need = np.empty(len(on))
        for s in (k, j):
            m = on == s
            need[m] = plan.penetration_at(s, st.hair_place_m[m, s], st.sounding_point_m[m, s])
        err = float(np.abs(st.penetration_m[rows, on] - need).max())
        pressed = plan.contact.contact(st, plan.bow.hair_length_m).force_n > 0
        if err <= limit and not pressed[:, others].any():
            break
    else:
        raise RuntimeError(f"the roll {a.value}->{z.value} needs more than {MAX_ROLL_PIECES} movels")
    poses = matrix_to_pose(T, plan.near_rotvec[k])
    q, total = planner.q_at(poses[0], planner.q_ref(a), "roll start"), 0.0
    for i, pose in enumerate(poses[1:]):
        seg = planner._tool_segment(q, None, pose, f"roll {i + 1}")  # the planner's own movel timing
        total, q = total + seg.duration_s, seg.q_target_rad
    return n, total, err


def timed_roll(planner: Planner, limits: JointLimits, strings: list[String], places: list[float]):
    plan = planner.bow_plan
    T, _ = roll_path(plan, strings, places)
    q0 = planner.model.ik_near(T[0], planner.q_ref(strings[0]))
    path = planner.model.ik_path(T, q0)
    if path.branch_flips:
        raise RuntimeError(f"the roll {strings} flips IK branch at {path.branch_flips}")
    # TOPP-RA holds the limits at its gridpoints only: a dense grid, then a smaller margin until the
    # dense re-check passes (the margin used is returned).
    for margin in MARGINS:
        res = min_time(path.q, limits, model=planner.model, margin=margin, gridpoints=GRIDPOINTS)
        if res.ok:
            break
    else:
        raise RuntimeError(f"TOPP-RA: {res.status.value}: {res.message}")
    dt = planner.rig.limits.control_period_s
    t = np.arange(0.0, res.duration_s + dt / 2, dt)
    q, _, _ = res.sample(t)
    snd = sounding_samples(plan.bow, plan.contact, planner.model.fk_batch(q), dt)
    alone = snd.pressed & (snd.pressed.sum(axis=1, keepdims=True) == 1)
    air = ~snd.pressed.any(axis=1)
    # How far the timed spline strays from the penetration the force needs, where one string is pressed.
    rows, k = np.nonzero(alone)
    st = snd.state
    need = np.array([plan.penetration_at(int(s), st.hair_place_m[r:r + 1, s], st.sounding_point_m[r:r + 1, s])[0]
                     for r, s in zip(rows, k)])
    stray_m = float(np.abs(st.penetration_m[rows, k] - need).max())
    return res.duration_s, alone.sum(axis=0) * dt, snd.sounding.sum(axis=0) * dt, air.sum() * dt, margin, stray_m


def main() -> None:
    rig = load_rig(default_target())
    planner = Planner(rig, "default")
    plan = planner.bow_plan
    limits = JointLimits.from_rig_dict(rig.raw)
    c0, t0 = calibration_s(), time.perf_counter()
    strays = []  # each timed roll's largest |penetration - need| where one string is pressed [m]

    print("## C<->A: lifted against rolled across the strings between (rest to rest)\n")
    print("| crossing | place | from b -> lands b | lifted s | rolled s (margin) | strings between: pressed alone / sounding ms "
          "| in the air ms | pick |")
    print("|---|---|---|---|---|---|---|---|")
    for a, z in ((String.C, String.A), (String.A, String.C)):
        strings = chain(a, z)
        for name, b0 in PLACES:
            b_start = start_on_bow(plan, strings, b0)
            places = landings(plan, strings, b_start)
            lifted = planner.transition(Transition(TransitionKind.CROSSING, a, z, b_start, places[-1], 1)).duration_s
            rolled, alone_s, sound_s, air_s, margin, stray_m = timed_roll(planner, limits, strings, places)
            strays.append(stray_m)
            between = [s for s in strings[1:-1]]
            cells = ", ".join(f"{s.value} {alone_s[s.order] * 1000:.0f} / {sound_s[s.order] * 1000:.0f}" for s in between)
            legato_sounds = max(alone_s[s.order] for s in between)
            pick = "lift" if legato_sounds > SOUND_BETWEEN_MAX_S else "roll"
            moved = "" if b_start == b0 else f" (roll from {b_start:.3f}: from {b0:g} it lands off the bow)"
            print(f"| {a.value}->{z.value} | {name}{moved} | {b_start:.3f} -> {places[-1]:.3f} | {lifted:.3f} | "
                  f"{rolled:.3f} ({margin:g}) | {cells} | {air_s * 1000:.0f} | legato: {pick}; faster: "
                  f"{'roll' if rolled < lifted else 'lift'} |")

    print("\n## Adjacent crossings: lifted against rolled (rest to rest), and the double-stop band\n")
    print("| crossing | place | from b -> lands b | lifted s | rolled s (margin) | as movels: pieces, s | "
          "band: phase lo..hi | band deg (from + to) |")
    print("|---|---|---|---|---|---|---|---|")
    for a, z in ((String.A, String.D), (String.D, String.A), (String.D, String.G), (String.G, String.D),
                 (String.G, String.C), (String.C, String.G)):
        for name, b0 in PLACES:
            b_start = start_on_bow(plan, [a, z], b0)
            places = landings(plan, [a, z], b_start)
            lifted = planner.transition(Transition(TransitionKind.CROSSING, a, z, b_start, places[-1], 1)).duration_s
            rolled, *_, margin, stray_m = timed_roll(planner, limits, [a, z], places)
            strays.append(stray_m)
            pieces, movels_s, _ = movel_roll(planner, a, z, places)
            lo, hi = (x[0] for x in double_stop_band(plan, a, z, b_start))
            deg = band_degrees(plan, a, z, b_start, places[-1], lo, hi)
            print(f"| {a.value}->{z.value} | {name} | {b_start:.3f} -> {places[-1]:.3f} | {lifted:.3f} | {rolled:.3f} ({margin:g}) | "
                  f"{pieces}, {movels_s:.3f} | {lo:.3f}..{hi:.3f} | {deg[0]:.2f} + {deg[1]:.2f} = {deg[0] + deg[1]:.2f} |")
    print(f"\nthe timed splines stray at most {max(strays) * 1000:.3f} mm from the penetration the force needs "
          f"(rig tolerance {plan.contact.penetration_tolerance_m * 1000:.1f} mm)")
    print(f"\nwall {time.perf_counter() - t0:.1f} s (calibration loop {c0:.2f} s before, {calibration_s():.2f} s after)")


def band_degrees(plan, a: String, z: String, b_from: float, b_to: float, lo: float, hi: float) -> tuple[float, float]:
    """How far [deg] the hair rolls inside the band: on a from the band's edge to the double stop, on z
    from the double stop to the other edge (each about its own string)."""
    T = roll_transforms(plan, a, z, [b_from, b_from, b_to, b_to], [lo, 0.0, 1e-12, hi])
    st = plan.bow.state(T)
    incl_a, incl_z = st.inclination_deg[:, a.order], st.inclination_deg[:, z.order]
    return abs(incl_a[1] - incl_a[0]), abs(incl_z[3] - incl_z[2])


if __name__ == "__main__":
    main()
