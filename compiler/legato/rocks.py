"""Rocks: for fast alternation between adjacent strings (X, M, X ...) the bow stays near the double stop.

A rock is a roll (TransitionKind.ROLL) whose RollPlan ends short of the planned inclination on the
side of an alternation's middle run: phase_to < 1 for the roll into the run on M, phase_from > -1
for the roll out of it back to X (compiler.roll's phase: 0 the double stop, +-1 each string's own
planned inclination). Between the two, `held_transforms` keeps the bow on M: the roll in's pose and
the roll out's, each at its own phase, blended over the run in M's bow coordinates (hair place,
penetration, sounding point, inclination, skew, tilt), so that the hair presses M as both do.

Why a rock is gentler: the roll's law (compiler.legato.rolls.plan_roll) crosses the double-stop band
at the rate w the tolerance needs and decelerates over the half's time h, which covers a phase of
about w h / 2. A full roll must cover 1 in the room it has (a note shared by two rolls: 0.45 of
it), so w = 2 / room; its deceleration ~ w / h = 2 / room^2. A rock that stops where that room
ends, at the tolerance's rate, covers p = w_tol room / 2 < 1 and decelerates by p times less; the
rate at the double stop (the centripetal term of the corner there, ~ w^2) drops as (w_tol room / 2)^2.
It must still hold the other string ROCK_CLEARANCE_M clear while the note sounds
(compiler.roll.rock_phases), which on the shipped rig is 0.36-0.64 of the phase at the plan's force.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.ir.common import String
from compiler.ir.performance import PerfRest, RollPlan, Transition
from compiler.roll import ROCK_CLEARANCE_M
from compiler.legato.rolls import _AREA, plan_roll, roll_force, roll_phase

# A rock's end this close to a full roll's is a full roll (the hold would buy nothing).
ROCK_MAX_PHASE = 0.9
# The clearance a rock's ends are planned for beyond compiler.roll.ROCK_CLEARANCE_M [m]: the hold between
# two ends at the clearance blends their coordinates, which brings the other string 0.02 um nearer.
CLEARANCE_MARGIN_M = 1e-5
# Rounds of sizing a rock's ends to the rate its plan then needs (each shortens the rate's change).
SIZING_ROUNDS = 4


@dataclass(frozen=True, slots=True)
class RockEnds:
    """Which ends of a roll face an alternation's run (held near the double stop) and how close the
    other string then comes: the least phase that keeps it ROCK_CLEARANCE_M clear on that side."""

    before: bool  # the note it leaves was reached by a roll from the string it goes to
    after: bool  # the note it reaches is left by a roll back to the string it leaves
    clear_before: float = 1.0  # >= 0: |phase| of the clearance on the string left
    clear_after: float = 1.0


def alternations(items: list, note_pos: list[int], found: list[tuple[int, int]]) -> dict[int, tuple[bool, bool]]:
    """{item index of a roll: (rock before, rock after)} for the rolls `found` ((item index, position of
    the note before)): a roll X -> M rocks after when the transition ending M's run (notes joined by
    nothing: no transition, no rest) is a roll M -> X, and the roll M -> X then rocks before."""
    rolls = {k: j for j, k in found}  # position of the note before -> the roll's item index
    ends_run = {k for k in range(len(note_pos) - 1)
                if any(isinstance(items[i], (Transition, PerfRest)) for i in range(note_pos[k] + 1, note_pos[k + 1]))}
    out = {j: [False, False] for j, _ in found}
    for j, k in found:
        m = next((m for m in range(k + 1, len(note_pos) - 1) if m in ends_run), None)
        if m in rolls and items[rolls[m]].to_string is items[j].from_string:
            out[j][1] = out[rolls[m]][0] = True
    return {j: (a, b) for j, (a, b) in out.items()}


def plan_rock(band: tuple[float, float], tolerance_s: float, before_s: float, after_s: float, ends: RockEnds) -> RollPlan:
    """`plan_roll` with the ends that face an alternation's run stopped where that half's room ends at
    the rate the rest of the plan needs (at least the clearance, at most a full roll): see the module
    docstring. No rock end: plan_roll's full roll."""
    if not (ends.before or ends.after):
        return plan_roll(band, tolerance_s, before_s, after_s)
    lo, hi = band
    sides = list(zip((ends.before, ends.after), (ends.clear_before, ends.clear_after), (-lo, hi), (before_s, after_s)))
    # from the least reach (the clearance), whose rate is the tolerance's (or the full side's)
    reach = [max(c, edge) if rock else 1.0 for rock, c, edge, _ in sides]
    for _ in range(SIZING_ROUNDS):
        w = plan_roll(band, tolerance_s, before_s, after_s, -reach[0], reach[1]).speed_per_s
        reach = [min(1.0, max(c, edge, _AREA * w * room)) if rock else 1.0 for rock, c, edge, room in sides]
    reach = [1.0 if r >= ROCK_MAX_PHASE else r for r in reach]
    return plan_roll(band, tolerance_s, before_s, after_s, -reach[0], reach[1])


def held_pairs(rolls: list[Transition]) -> list[tuple[Transition, Transition]]:
    """The consecutive rolls of a phrase (X -> M, then M -> X) between which the bow is held on M: the
    first ends short of M's planned inclination or the second starts short of it."""
    out = []
    for a, b in zip(rolls, rolls[1:]):
        if (a.to_string is b.from_string and a.from_string is b.to_string
                and (a.roll.phase_to < 1.0 or b.roll.phase_from > -1.0)):
            out.append((a, b))
    return out


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def hold_weight(t_s: np.ndarray, zero_in_s: float, zero_out_s: float, tolerance_s: float) -> np.ndarray:
    """How far (0..1, C2) the held pose has gone from the roll in's to the roll out's at times t_s: 0 until
    the roll in has left the old string (tolerance_s after its double stop at zero_in_s), 1 from
    tolerance_s before the roll out's double stop (zero_out_s), so that both strings' touches are the rolls'."""
    a, b = zero_in_s + tolerance_s, zero_out_s - tolerance_s
    return _smooth((np.asarray(t_s, float) - a) / max(b - a, 1e-9))


def held_transforms(plan, roll_in: Transition, roll_out: Transition, b: np.ndarray, t_s: np.ndarray,
                    zero_in_s: float, zero_out_s: float, tolerance_s: float, note_force_n: np.ndarray,
                    crossing_force_n: float, sp_x_in: float | None, sp_m: np.ndarray | None,
                    sp_x_out: float | None) -> np.ndarray:
    """T_base_tcp (n, 4, 4) on M (roll_in's string reached, roll_out's left) at score times t_s (n,), between
    roll_in's double stop (zero_in_s) and roll_out's onset, at bow fractions b (n,) of M: roll_in's pose at
    its phase then and roll_out's at its, blended in M's bow coordinates by `hold_weight`. Each pose
    presses with the notes' forces (note_force_n, tapered as the rolls taper them) at M's sounding
    points sp_m (None: the plan's); sp_x_in / sp_x_out: the string X's notes' (roll_in's and roll_out's
    other side), as compiler.roll.roll_transforms takes them."""
    from compiler.roll import roll_transforms

    t = np.asarray(t_s, float)
    ph_in = np.clip(roll_phase(roll_in.roll, t - zero_in_s), 1e-12, 1.0)
    ph_out = np.clip(roll_phase(roll_out.roll, t - zero_out_s), -1.0, 0.0)
    n = len(t)

    def full(x: float | None) -> np.ndarray | None:
        return None if x is None else np.full(n, x)

    T_a = roll_transforms(plan, roll_in.from_string, roll_in.to_string, b, ph_in,
                          force_n=roll_force(roll_in.roll, ph_in, note_force_n, crossing_force_n),
                          sounding_point_m=full(sp_x_in), to_sounding_point_m=sp_m)
    T_b = roll_transforms(plan, roll_out.from_string, roll_out.to_string, b, ph_out,
                          force_n=roll_force(roll_out.roll, ph_out, note_force_n, crossing_force_n),
                          sounding_point_m=sp_m, to_sounding_point_m=full(sp_x_out))
    w = hold_weight(t, zero_in_s, zero_out_s, tolerance_s)
    mid = (w > 0.0) & (w < 1.0)
    out = np.where((w >= 1.0)[:, None, None], T_b, T_a)
    if mid.any():
        out[mid] = _blend_coordinates(plan, roll_in.to_string, T_a[mid], T_b[mid], w[mid])
    return out


def _blend_coordinates(plan, s: String, T_a: np.ndarray, T_b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Poses a fraction w (n,) of the way from T_a to T_b (n, 4, 4), both with the hair on s: the bow
    coordinates on s blended linearly, and the small remainder of each pose off its coordinates' pose (the
    roll's corner blend presses within 0.06 mm of them) blended as frames, so that w = 0 and 1 are exact."""
    from compiler.roll import _blend_frames

    k = s.order
    st_a, st_b = plan.bow.state(T_a), plan.bow.state(T_b)

    def coords(st) -> list[np.ndarray]:
        return [st.hair_place_m[:, k], -st.gap_m[:, k], st.sounding_point_m[:, k], st.inclination_deg[:, k],
                st.skew_deg[:, k], st.tilt_deg[:, k]]

    ca, cb = coords(st_a), coords(st_b)
    P_a, P_b = plan.bow.pose(k, *ca), plan.bow.pose(k, *cb)
    P = plan.bow.pose(k, *((1.0 - w) * x + w * y for x, y in zip(ca, cb)))
    E_a, E_b = np.linalg.inv(P_a) @ T_a, np.linalg.inv(P_b) @ T_b
    return P @ _blend_frames(E_a, E_b, w)


def rock_ends_of(plan, items: list, note_pos: list[int],
                 found: list[tuple[int, int]]) -> dict[int, RockEnds]:
    """RockEnds of every roll found ((item index, position of the note before)), the clearance phases
    (compiler.roll.rock_phases at the plan's force, the notes' sounding points) in one batch per pair of
    strings and sounding point."""
    faces = alternations(items, note_pos, found)
    todo: dict[tuple, list[int]] = {}
    for j, _ in found:
        if any(faces[j]):
            r = items[j]
            todo.setdefault((r.from_string, r.to_string, r.from_contact[1]), []).append(j)
    clear: dict[int, tuple[float, float]] = {}
    if todo:
        from compiler.roll import rock_phases
        for (a, b, sp), js in todo.items():
            lo, hi = rock_phases(plan, a, b, np.array([items[j].u_from for j in js]), ROCK_CLEARANCE_M + CLEARANCE_MARGIN_M,
                                 sounding_point_m=sp)
            clear.update({j: (float(-x), float(y)) for j, x, y in zip(js, lo, hi)})
    out = {}
    for j, _ in found:
        before, after = faces[j]
        c = clear.get(j, (1.0, 1.0))
        out[j] = RockEnds(before, after, c[0], c[1])
    return out


def is_rock(roll: RollPlan) -> bool:
    return roll.phase_from > -1.0 or roll.phase_to < 1.0
