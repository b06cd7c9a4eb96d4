"""Rocks: for fast alternation between adjacent strings (X, M, X ...) the bow stays near the double stop.

A rock is a roll (TransitionKind.ROLL) whose RollPlan ends short of the planned inclination on the
side of an alternation's run: phase_to < 1 for the roll into a run on M that a roll back to X ends
(`alternations`, `retraces`), phase_from > -1 for that roll back (compiler.roll's phase: 0 the double
stop, +-1 each string's planned inclination). Timing plans them (`plan_inputs`, `plan_rock`,
`turnarounds`); the phrase's trajectory poses them (`paths`, `held_transforms`).

- **One path.** A chain of rolls that retrace each other is posed on its first roll's path (`Path`):
  rolling back along the roll back's own path would start from M's planned coordinates, which on the
  shipped rig lie 10-57 mm of TCP (sounding point 2-24 mm, skew 2-5 deg, tilt 5-10 deg) from the
  double stop's. So the bands and clearances are the path's too, and the notes of a chain play at the
  sounding points its first roll's notes had (a chain needs its notes' sounding points to agree).
- **How far.** The roll's law (compiler.legato.rolls.plan_roll) crosses the double-stop band at the
  rate w the tolerance needs (at least MIN_RATE_PER_S) and decelerates over the half's room h
  (0.45 of a note two rolls share), covering about w h / 2. A full roll must cover 1 there, so
  w = 2 / h and its deceleration ~ 2 / h^2; a rock that stops where the room ends at the
  tolerance's rate covers p = w h / 2 < 1 and decelerates p times less. It must still hold the other
  string ROCK_CLEARANCE_M clear (compiler.roll.rock_phases; 0.36-0.65 of the phase on the shipped rig).
- **The note between.** A long run is held: from the roll in's end to the roll out's start
  (`hold_weight`). A short one (a lone note: s, n, s) turns about instead (`turn_phase`): both rolls
  at one rate, the phase's acceleration ramped from 0 at each double stop (where the corner's own
  acceleration peaks) to a plateau, so that it never rests; at the same rate that is the same peak
  acceleration as stopping at the rock's end and starting again, but under a quarter of the jerk, and the
  force comes back from the crossing force by the turn's apex instead of by the rock's end.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from compiler.ir.common import String
from compiler.ir.performance import PHRASE_JOIN_S, PerfNote, PerfRest, RollPlan, Transition
from compiler.roll import ROCK_CLEARANCE_M
from compiler.legato.rolls import _AREA, plan_roll, roll_force, roll_phase

# A rock's end this close to a full roll's is a full roll (the hold buys nothing there).
ROCK_MAX_PHASE = 0.9
# The clearance a rock's ends are planned for beyond compiler.roll.ROCK_CLEARANCE_M [m]: the ends are bisected
# on the still bow, and the held note between two of them came 0.02 um nearer the other string (G-D, the test).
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


def retraces(a: Transition, b: Transition) -> bool:
    """Whether roll b (the next after a, plain joins between) rolls back the way a came, between notes at
    the sounding points a's were at: b then lies on a's path (`Path`)."""
    return (b.from_string is a.to_string and b.to_string is a.from_string
            and b.to_contact[1] == a.from_contact[1] and b.from_contact[1] == a.to_contact[1])


def alternations(items: list, note_pos: list[int], found: list[tuple[int, int]]) -> dict[int, tuple[bool, bool]]:
    """{item index of a roll: (rock before, rock after)} for the rolls `found` ((item index, position of
    the note before)): a roll X -> M rocks after when the transition ending M's run (notes joined by
    nothing: no transition, no rest, no gap) is a roll that `retraces` it, and that roll then rocks before."""
    rolls = {k: j for j, k in found}  # position of the note before -> the roll's item index

    def apart(k: int) -> bool:
        """Notes k and k + 1 not in one phrase (passes.lowering.phrases): a transition or rest between, or a
        gap between their sounding spans (a late note's)."""
        a, b = items[note_pos[k]], items[note_pos[k + 1]]
        return (any(isinstance(items[i], (Transition, PerfRest)) for i in range(note_pos[k] + 1, note_pos[k + 1]))
                or (isinstance(a, PerfNote) and isinstance(b, PerfNote)
                    and abs(a.sounding.end_s - b.sounding.start_s) >= PHRASE_JOIN_S))

    ends_run = {k for k in range(len(note_pos) - 1) if apart(k)}
    out = {j: [False, False] for j, _ in found}
    for j, k in found:
        m = next((m for m in range(k + 1, len(note_pos) - 1) if m in ends_run), None)
        if m in rolls and retraces(items[j], items[rolls[m]]):
            out[j][1] = out[rolls[m]][0] = True
    return {j: (a, b) for j, (a, b) in out.items()}


def plan_rock(band: tuple[float, float], tolerance_s: float, before_s: float, after_s: float,
              ends: RockEnds, keep: tuple[bool, bool] = (False, False)) -> RollPlan:
    """`plan_roll` with the ends that face an alternation's run stopped where that half's room ends at
    the rate the rest of the plan needs (at least the clearance, at most a full roll; one past
    ROCK_MAX_PHASE a full roll, unless `keep` (before, after) says it is a chain's and stays short):
    see the module docstring. No rock end: plan_roll's full roll."""
    if not (ends.before or ends.after):
        return plan_roll(band, tolerance_s, before_s, after_s)
    lo, hi = band
    sides = list(zip((ends.before, ends.after), (ends.clear_before, ends.clear_after), (-lo, hi), (before_s, after_s)))
    # from the least reach (the clearance), whose rate is the tolerance's (or the full side's)
    reach = [max(c, edge) if rock else 1.0 for rock, c, edge, _ in sides]
    for _ in range(SIZING_ROUNDS):
        w = plan_roll(band, tolerance_s, before_s, after_s, -reach[0], reach[1]).speed_per_s
        reach = [min(1.0, max(c, edge, _AREA * w * room)) if rock else 1.0 for rock, c, edge, room in sides]
    reach = [min(r, ROCK_MAX_PHASE) if k else (1.0 if r >= ROCK_MAX_PHASE else r) for r, k in zip(reach, keep)]
    return plan_roll(band, tolerance_s, before_s, after_s, -reach[0], reach[1])


def held_pairs(rolls: list[Transition]) -> list[tuple[Transition, Transition]]:
    """The consecutive rolls of a phrase between which the bow is held on one path, a chain: the second
    `retraces` the first and one of them stops short of the run's planned inclination (between full rolls
    each keeps its own path: retracing the first's cost lightly_row's two rolls 149-209 % of the jerk cap)."""
    return [(a, b) for a, b in zip(rolls, rolls[1:])
            if retraces(a, b) and (a.roll.phase_to < 1.0 or b.roll.phase_from > -1.0)]


@dataclass(frozen=True, slots=True)
class Path:
    """The roll path (compiler.roll.roll_transforms from from_string to to_string, the anchor's notes'
    sounding points) a roll is posed on, and the sign that maps its own phase to the path's. A rock's
    rolls all lie on their chain's first roll's path, so that rocking back retraces it: the roll back's
    own path would start from M's planned coordinates, which on the shipped rig lie 10-57 mm of TCP
    (sounding point 2-24 mm, skew 2-5 deg, tilt 5-10 deg) from the double stop's, and the note held
    between would have to move there and back."""

    from_string: String
    to_string: String
    sign: float
    anchor: Transition


def paths(rolls: list[Transition]) -> dict[int, Path]:
    """{note a roll leads to: its Path} for a phrase's rolls, in order: its own, or its chain's first (a chain:
    `held_pairs`)."""
    held = {id(b) for _, b in held_pairs(rolls)}
    out: dict[int, Path] = {}
    anchor = None
    for r in rolls:
        anchor = anchor if id(r) in held else r
        out[r.before_note] = Path(anchor.from_string, anchor.to_string,
                                  1.0 if r.from_string is anchor.from_string else -1.0, anchor)
    return out


def landing_offsets(plan, rolls: list[Transition], on_path: dict[int, Path], t_s: np.ndarray, lead_s: float,
                    crossing_force_n: float, sounding_point_of) -> np.ndarray:
    """What to add to the strokes' bow fractions (n,) at times t_s so that a chain's rolls back land where
    their path does: a roll the other way along its chain's path (sign -1) lands on the string it goes to
    at the path's departure place of its own start, not where its own path lands (stroke sizing put the
    next note there, `Transition.u_to`); the difference is taken from its onset and faded out
    (smootherstep) by the end of its trail. lead_s: how far the clock runs ahead of the onset;
    sounding_point_of(roll): the sounding point the path's double stop is at (None: the plan's)."""
    from compiler.roll import departure_place

    out = np.zeros(len(t_s))
    for r in rolls:
        path = on_path[r.before_note]
        if path.sign > 0:
            continue
        u = departure_place(plan, path.from_string, path.to_string, [r.u_from], force_n=crossing_force_n,
                            sounding_point_m=sounding_point_of(path.anchor))
        start, end = r.span.start_s, r.span.start_s + lead_s + r.roll.trail_s
        sel = (t_s >= start) & (t_s < end)
        out[sel] += (float(u[0]) - r.u_to) * (1.0 - _smooth((t_s[sel] - start) / (end - start)))
    return out


# A short held run turns about (see `turn_phase`): the phase's acceleration ramps (raised cosine) over this
# share of the run at each end, so that it is 0 at both double stops, where the corner's own (centripetal)
# acceleration peaks. Its rate goes from w to -w: the peak acceleration is 2.5 w / D, the jerk 19.6 w / D^2
# (the roll's law, stopping at the rock's end in 0.45 of the note and starting again: 2.5 w / D and 86 w / D^2
# at the same rate), and it reaches TURN_APEX w D.
TURN_RAMP_SHARE = 0.2
_TX = np.linspace(0.0, 1.0, 4097)
_RHO = np.where(_TX < TURN_RAMP_SHARE, 0.5 * (1.0 - np.cos(np.pi * _TX / TURN_RAMP_SHARE)),
                np.where(_TX > 1.0 - TURN_RAMP_SHARE, 0.5 * (1.0 - np.cos(np.pi * (1.0 - _TX) / TURN_RAMP_SHARE)), 1.0))


def _integral(y: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(_TX))))


_TURN_COVER = _integral(1.0 - 2.0 * _integral(_RHO) / _integral(_RHO)[-1])
TURN_APEX = float(np.interp(0.5, _TX, _TURN_COVER))  # 0.298


def turn_phase(w_per_s: float, span_s: float, s_s: np.ndarray) -> np.ndarray:
    """|phase| s_s after a double stop crossed at w_per_s, on a run that turns about to cross the next one
    span_s later at -w_per_s (0 at both ends)."""
    return w_per_s * span_s * np.interp(np.clip(np.asarray(s_s, float) / span_s, 0.0, 1.0), _TX, _TURN_COVER)


def turns(roll_in: Transition, roll_out: Transition) -> bool:
    """Whether the run between two rolls that `retraces` each other turns about (`turn_phase`) instead of
    resting at the rock's ends: both at one rate, and the turn's apex within the roll's phase. `turnarounds`
    makes it so where it can."""
    w = roll_in.roll.speed_per_s
    return (retraces(roll_in, roll_out) and roll_out.roll.speed_per_s == w
            and TURN_APEX * w * (roll_out.span.start_s - roll_in.span.start_s) <= 1.0)


def turnarounds(items: list, found: list[tuple[int, int]], ends: dict[int, RockEnds]) -> None:
    """Gives the rolls (items[j] for j of `found`) of each chain of short runs between rocks one rate: the
    fastest of them, and at least what turns each run about past its clearances; the plans keep their ends
    (their halves shorten; faster, each still crosses its band within the tolerance). A run whose turn would
    pass the roll's phase (a long one) keeps its rests and ends a chain."""
    order = [j for j, _ in sorted(found, key=lambda f: f[1])]
    chains: list[list[int]] = []
    for a, b in zip(order, order[1:]):
        if not (ends[a].after and ends[b].before and retraces(items[a], items[b])):
            continue
        span = items[b].span.start_s - items[a].span.start_s
        w = max(items[a].roll.speed_per_s, items[b].roll.speed_per_s,
                max(ends[a].clear_after, ends[b].clear_before) / (TURN_APEX * span))
        if TURN_APEX * w * span > 1.0:
            continue
        if chains and chains[-1][-1] == a:
            chains[-1].append(b)
        else:
            chains.append([a, b])
    for chain in chains:
        w = max(items[j].roll.speed_per_s for j in chain)
        for a, b in zip(chain, chain[1:]):
            w = max(w, max(ends[a].clear_after, ends[b].clear_before)
                    / (TURN_APEX * (items[b].span.start_s - items[a].span.start_s)))
        spans = [items[b].span.start_s - items[a].span.start_s for a, b in zip(chain, chain[1:])]
        if TURN_APEX * w * max(spans) > 1.0:
            continue
        for j in chain:
            r = items[j].roll
            items[j] = items[j].timed(items[j].span, None, replace(
                r, lead_s=-r.phase_from / (_AREA * w), trail_s=r.phase_to / (_AREA * w), speed_per_s=w))


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def hold_weight(t_s: np.ndarray, zero_in_s: float, zero_out_s: float, tolerance_s: float) -> np.ndarray:
    """How far (0..1, C2) the held phase has gone from the roll in's to the roll out's at times t_s: 0 until
    the roll in has left the old string (tolerance_s after its double stop at zero_in_s), 1 from
    tolerance_s before the roll out's double stop (zero_out_s), so that both strings' touches are the rolls'."""
    a, b = zero_in_s + tolerance_s, zero_out_s - tolerance_s
    return _smooth((np.asarray(t_s, float) - a) / max(b - a, 1e-9))


def held_phase(roll_in: Transition, roll_out: Transition, t_s: np.ndarray, zero_in_s: float, zero_out_s: float,
               tolerance_s: float, note_force_n: np.ndarray, crossing_force_n: float) -> tuple[np.ndarray, np.ndarray]:
    """(|phase| (n,) > 0 on the held string, force [N] (n,)) at score times t_s between roll_in's double stop
    (zero_in_s) and roll_out's (zero_out_s): the turn about (`turns`), its force back from the crossing force
    by the apex; else from the roll in's phase (rising to its end) to the roll out's (leaving its start) by
    `hold_weight`, each at its own taper (compiler.legato.rolls.roll_force) from note_force_n (n,)."""
    t = np.asarray(t_s, float)
    span = zero_out_s - zero_in_s
    if turns(roll_in, roll_out):
        turn = np.maximum(turn_phase(roll_in.roll.speed_per_s, span, t - zero_in_s), 1e-12)
        apex = TURN_APEX * roll_in.roll.speed_per_s * span
        force = np.where(t - zero_in_s < 0.5 * span,
                         roll_force(replace(roll_in.roll, phase_to=apex), turn, note_force_n, crossing_force_n),
                         roll_force(replace(roll_out.roll, phase_from=-apex), -turn, note_force_n, crossing_force_n))
        return turn, force
    ph_in = np.clip(roll_phase(roll_in.roll, t - zero_in_s), 1e-12, 1.0)
    ph_out = np.clip(roll_phase(roll_out.roll, t - zero_out_s), -1.0, -1e-12)
    w = hold_weight(t, zero_in_s, zero_out_s, tolerance_s)
    force = ((1.0 - w) * roll_force(roll_in.roll, ph_in, note_force_n, crossing_force_n)
             + w * roll_force(roll_out.roll, ph_out, note_force_n, crossing_force_n))
    return (1.0 - w) * ph_in - w * ph_out, force


def held_transforms(plan, path: Path, roll_in: Transition, roll_out: Transition, b: np.ndarray, t_s: np.ndarray,
                    zero_in_s: float, zero_out_s: float, tolerance_s: float, note_force_n: np.ndarray,
                    crossing_force_n: float, sounding_point_m: float | None,
                    to_sounding_point_m: float | None) -> np.ndarray:
    """T_base_tcp (n, 4, 4) on M (roll_in's string reached, roll_out's left) at score times t_s (n,), between
    roll_in's double stop (zero_in_s) and roll_out's onset, at bow fractions b (n,) of M: on the rolls' path
    at `held_phase`; the path's sounding points as compiler.roll.roll_transforms takes them (None: the plan's)."""
    from compiler.roll import roll_transforms

    held, force = held_phase(roll_in, roll_out, t_s, zero_in_s, zero_out_s, tolerance_s, note_force_n,
                             crossing_force_n)
    phase = held if roll_in.to_string is path.to_string else -held
    n = len(phase)
    return roll_transforms(plan, path.from_string, path.to_string, b, phase, force_n=force,
                           sounding_point_m=None if sounding_point_m is None else np.full(n, sounding_point_m),
                           to_sounding_point_m=None if to_sounding_point_m is None else np.full(n, to_sounding_point_m))


def plan_rolls(geometry, items: list, note_pos: list[int], found: list[tuple[int, int]], tolerance_s: float,
               rooms: dict[int, tuple[float, float]]) -> None:
    """Every roll found ((item index, position of the note before)) timed with its RollPlan: `plan_rock` in
    the rooms given ({item index: (before [s], after [s])}), its band and clearances on its own path; then
    the chains (`held_pairs`: an alternation with a short end) again on their first roll's path (an end
    that was short stays short), and `turnarounds`."""
    faces = alternations(items, note_pos, found)
    anchor = {j: j for j, _ in found}
    ends = _plan_all(geometry, items, found, faces, anchor, tolerance_s, rooms, {})
    order = [j for j, _ in sorted(found, key=lambda f: f[1])]
    keep: dict[int, list[bool]] = {}
    for a, b in zip(order, order[1:]):
        if faces[a][1] and faces[b][0] and (items[a].roll.phase_to < 1.0 or items[b].roll.phase_from > -1.0):
            anchor[b] = anchor[a]
            keep.setdefault(a, [False, False])[1] = items[a].roll.phase_to < 1.0
            keep.setdefault(b, [False, False])[0] = items[b].roll.phase_from > -1.0
    if keep:
        ends = _plan_all(geometry, items, [f for f in found if f[0] in keep], faces, anchor, tolerance_s, rooms,
                         keep) | {j: e for j, e in ends.items() if j not in keep}
    turnarounds(items, found, ends)


def _plan_all(geometry, items: list, found: list[tuple[int, int]], faces: dict, anchor: dict[int, int],
              tolerance_s: float, rooms: dict, keep: dict) -> dict[int, RockEnds]:
    """Plans the rolls found on their anchors' paths (`_inputs`), items[j] timed with each; their RockEnds."""
    bands, ends = _inputs(geometry, items, found, faces, anchor)
    for (j, _), band in zip(found, bands):
        roll = plan_rock(band, tolerance_s, *rooms[j], ends[j], tuple(keep.get(j, (False, False))))
        items[j] = items[j].timed(items[j].span, None, roll)
    return ends


def _inputs(geometry, items: list, found: list[tuple[int, int]], faces: dict,
            anchor: dict[int, int]) -> tuple[list[tuple[float, float]], dict[int, RockEnds]]:
    """For the rolls found: each one's double-stop band in its own phase, on its anchor's path (the band
    there, at the bow place on the path's first string, mirrored for a roll the other way), and its
    RockEnds, whose clearances (compiler.roll.rock_phases at the plan's force) are the path's too; batched
    per path."""
    from compiler.roll import departure_place, rock_phases

    plan = geometry.plan
    on: dict[int, tuple] = {}  # j -> (path from, path to, bow place on from, sounding point, sign)
    for j, _ in found:
        a, r = items[anchor[j]], items[j]
        sign = 1.0 if r.from_string is a.from_string else -1.0
        u = r.u_from if sign > 0 else float(departure_place(plan, a.from_string, a.to_string, [r.u_from],
                                                            force_n=geometry.force_n,
                                                            sounding_point_m=a.from_contact[1])[0])
        on[j] = (a.from_string, a.to_string, u, a.from_contact[1], sign)
    bands = []
    for (j, _), (lo, hi) in zip(found, geometry.bands([on[j][:4] for j, _ in found])):
        bands.append((lo, hi) if on[j][4] > 0 else (-hi, -lo))
    todo: dict[tuple, list[int]] = {}
    for j, _ in found:
        if any(faces[j]):
            todo.setdefault((on[j][0], on[j][1], on[j][3]), []).append(j)
    clear: dict[int, tuple[float, float]] = {}
    for (a, b, sp), js in todo.items():
        lo, hi = rock_phases(plan, a, b, np.array([on[j][2] for j in js]), ROCK_CLEARANCE_M + CLEARANCE_MARGIN_M,
                             sounding_point_m=sp)
        clear.update({j: (float(-x), float(y)) if on[j][4] > 0 else (float(y), float(-x))
                      for j, x, y in zip(js, lo, hi)})
    ends = {j: RockEnds(*faces[j], *clear.get(j, (1.0, 1.0))) for j, _ in found}
    return bands, ends
