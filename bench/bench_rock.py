"""Rocks on the shipped rig as planned: `.venv/bin/python bench/bench_rock.py [--note 0.25]` prints, for four
string pairs at three places of the bow, an alternation X, M, X of notes --note long with the bow held still:
the rolls' plans as timing makes them (compiler.legato.rocks.plan_rolls), posed as
the phrase's trajectory poses them (on one path; the lone note turning about), the IK along it every 2 ms, and
the peak joint acceleration and jerk (second and third differences) against the caps; beside it the same
rolls as full rolls (to each string's planned inclination). The bow's own motion (a bow change at each
onset) is not in it. Figures, not assertions (README, "Legato", Rocks)."""
import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from compiler.ir.common import ScoreSeconds, String  # noqa: E402
from compiler.ir.performance import Span, Transition, TransitionKind  # noqa: E402
from compiler.legato.rocks import held_transforms, paths, plan_rolls  # noqa: E402
from compiler.legato.rolls import RollGeometry, plan_roll, roll_force, roll_phase, roll_room_s  # noqa: E402
from compiler.planning import Planner  # noqa: E402
from compiler.resources import default_target  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.roll import crossing_place, roll_transforms  # noqa: E402

DT_S = 0.002


def alternation(plan, force_n, tol, x, m, b_x, note_s, rock):
    """The rolls X -> M at 0 and M -> X at note_s (as timing plans them, or full rolls in the same rooms),
    the landing on M."""
    b_m = float(crossing_place(plan, x, m, [b_x], force_n=force_n)[0])
    items = [None, Transition(TransitionKind.ROLL, x, m, b_x, b_m, 1), None,
             Transition(TransitionKind.ROLL, m, x, b_m, b_x, 2), None]
    for j, onset in ((1, 0.0), (3, note_s)):
        items[j] = items[j].timed(Span(ScoreSeconds(onset), ScoreSeconds(onset)), None)
    rooms = {1: (roll_room_s(note_s, False), roll_room_s(note_s, True)),
             3: (roll_room_s(note_s, True), roll_room_s(note_s, False))}
    geometry = RollGeometry(plan, force_n)
    if rock:
        plan_rolls(geometry, items, [0, 2, 4], [(1, 0), (3, 1)], tol, rooms)
    else:
        for j, band in zip((1, 3), geometry.bands([(x, m, b_x, None), (m, x, b_m, None)])):
            items[j] = items[j].timed(items[j].span, None, plan_roll(band, tol, *rooms[j]))
    return items[1], items[3], b_m


def poses(plan, force_n, tol, r_in, r_out, b_x, b_m, note_s, t):
    f = np.full(len(t), plan.force_n)
    path = paths([r_in, r_out])[r_out.before_note]
    T = np.empty((len(t), 4, 4))
    before, after = t <= 0.0, t >= note_s
    held = ~before & ~after
    ph = roll_phase(r_in.roll, t[before])
    T[before] = roll_transforms(plan, x_of(r_in), m_of(r_in), b_x, ph, force_n=roll_force(r_in.roll, ph, f[before], force_n))
    ph = np.maximum(roll_phase(r_out.roll, t[after] - note_s), 1e-12)
    fa = roll_force(r_out.roll, ph, f[after], force_n)
    if path.anchor is r_in:  # a rock (a chain): back along the roll in's path, onto b_x
        T[after] = roll_transforms(plan, x_of(r_in), m_of(r_in), b_x, -ph, force_n=fa)
    else:  # a full roll back on its own path, onto its own landing
        T[after] = roll_transforms(plan, m_of(r_in), x_of(r_in), crossing_place(plan, m_of(r_in), x_of(r_in), [b_m],
                                                                                  force_n=force_n)[0], ph, force_n=fa)
    if path.anchor is r_in:  # a rock (a chain): held on the roll in's path
        T[held] = held_transforms(plan, path, r_in, r_out, np.full(held.sum(), b_m), t[held], 0.0, note_s, tol, f[held],
                                  force_n, None, None)
    else:  # full rolls: each on its own path, the note between at its plan
        first = t[held] < 0.5 * note_s
        ph1 = np.maximum(roll_phase(r_in.roll, t[held]), 1e-12)
        ph2 = np.minimum(roll_phase(r_out.roll, t[held] - note_s), 0.0)
        T1 = roll_transforms(plan, x_of(r_in), m_of(r_in), b_m, ph1, force_n=roll_force(r_in.roll, ph1, f[held], force_n))
        T2 = roll_transforms(plan, m_of(r_in), x_of(r_in), b_m, ph2, force_n=roll_force(r_out.roll, ph2, f[held], force_n))
        T[held] = np.where(first[:, None, None], T1, T2)
    return T


def x_of(r):
    return r.from_string


def m_of(r):
    return r.to_string


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--note", type=float, default=0.25, help="each note's length [s]")
    args = ap.parse_args()
    rig = load_rig(default_target())
    pl = Planner(rig, "default")
    plan, force_n, tol = pl.bow_plan, rig.crossing.crossing_force_n, rig.crossing.double_stop_tolerance_s
    cap_a, cap_j = rig.limits.joint_accel_max_rad_s2, rig.limits.joint_jerk_max_rad_s3
    print(f"load average {os.getloadavg()[0]:.1f}; notes {args.note} s, tolerance {tol * 1000:.0f} ms")
    print("| pair | bow | rock: ends, rate | rock: peak accel, jerk | full rolls: rate | full rolls: peak accel, jerk |")
    print("|---|---|---|---|---|---|")
    for x, m in ((String.D, String.A), (String.A, String.D), (String.G, String.D), (String.C, String.G)):
        for b in (0.2, 0.5, 0.8):
            cells = [f"{x.value}->{m.value}", f"{b}"]
            for rock in (True, False):
                r_in, r_out, b_m = alternation(plan, force_n, tol, x, m, b, args.note, rock)
                t = np.arange(-r_in.roll.lead_s, args.note + r_out.roll.trail_s, DT_S)
                T = poses(plan, force_n, tol, r_in, r_out, b, b_m, args.note, t)
                q = np.array(pl.model.ik_path(T, pl.model.ik_near(T[0], pl.q_ref(x))).q)
                qdd = np.diff(q, 2, axis=0) / DT_S ** 2
                qddd = np.diff(q, 3, axis=0) / DT_S ** 3
                a = np.abs(qdd) / cap_a
                j = np.abs(qddd) / cap_j
                ja, jj = np.unravel_index(np.argmax(a), a.shape)[1], np.unravel_index(np.argmax(j), j.shape)[1]
                if rock:
                    cells.append(f"{r_in.roll.phase_to:.2f} / {r_out.roll.phase_from:.2f}, {r_in.roll.speed_per_s:.1f}/s")
                else:
                    cells.append(f"{r_in.roll.speed_per_s:.1f}/s")
                cells.append(f"{a.max():.0%} (joint {ja + 1}), {j.max():.0%} (joint {jj + 1})")
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
