"""Stroke sizing: the bow speed of the dynamics pass (the paper's alpha rule in its profile) and the paper's three short-bow cases."""
from __future__ import annotations

from typing import TYPE_CHECKING

import math
from dataclasses import dataclass, replace

import numpy as np

from compiler.errors import Diagnostic, Level
from compiler.ir.common import Bow, BowMark
from compiler.ir.performance import PHRASE_JOIN_S, Performance, PerfNote, PerfRest, SizingCase, Stage, Stroke, bow_groups
from compiler.legato.rolls import RollGeometry, RollPolicy
from compiler.planning import STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S
from compiler.passes.base import PassContext, PassResult
from compiler.rig import Rig

if TYPE_CHECKING:
    from compiler.planning import Planner

# The paper caps the duration in alpha(d) at 3 s: a 3 s note takes the whole bow.
DURATION_CAP_S = 3.0


def alpha(duration_s: float) -> float:
    """Fraction of the bow for a note of `duration_s` [s]: (1 - cos(pi d / 3)) / 2, d capped at 3 s."""
    d = min(max(duration_s, 0.0), DURATION_CAP_S)
    return (1.0 - math.cos(math.pi * d / DURATION_CAP_S)) / 2.0


# A stroke of length D in T seconds with ramps of a quarter of T needs a tool
# acceleration of D / (T/4 * 3T/4) = (16/3) D / T^2.
RAMP_ACCEL_FACTOR = 16.0 / 3.0


def cruise_time_s(bowed_s: float, moves: int = 1) -> float:
    """Of a stroke bowed for bowed_s [s] in `moves` moves (each from rest to rest), the time between
    the moves' ramps: the stroke's length over it is the speed the bow cruises at."""
    return bowed_s - moves * min(STROKE_RAMP_FRACTION * bowed_s / moves, STROKE_RAMP_MAX_S)


def accel_bound_m(bowed_s: float, max_bow_accel_m_s2: float) -> float:
    """The longest stroke [m] drawn in bowed_s [s] within max_bow_accel_m_s2 (ramps of a quarter)."""
    return max_bow_accel_m_s2 * bowed_s ** 2 / RAMP_ACCEL_FACTOR


def reachable_speed_m_s(bowed_s: float, max_bow_accel_m_s2: float) -> float:
    """The fastest speed [m/s] a stroke bowed for bowed_s [s] cruises at: the longest stroke within
    the acceleration bound (stroke_fraction's) over its cruise time; a T = 0.17 s note before a
    crossing reaches a T / 4 = 0.085 m/s at 2 m/s^2."""
    return accel_bound_m(bowed_s, max_bow_accel_m_s2) / cruise_time_s(bowed_s)


def stroke_fraction(written_s: float, bowed_s: float, bow_length_m: float, profile: str,
                    min_bow_speed_m_s: float, max_bow_accel_m_s2: float, bow_speed_m_s: float | None = None,
                    moves: int = 1) -> float:
    """Bow fraction for one stroke written `written_s` long and bowed for `bowed_s` (shorter when a
    crossing takes time from its end).

    paper: the paper's alpha of the written duration; default: the note's bow speed (the dynamics
    pass) times the bowed time between the ramps of its `moves` (each starts and ends at rest), or
    without one alpha of the bowed time, at least
    `min_bow_speed_m_s` (alpha gives a 0.25 s note 7 mm). Both: never more than the bow can cover
    in the bowed time within `max_bow_accel_m_s2` (a very short stroke is kept short)."""
    if profile == "paper":
        frac = alpha(written_s)
    elif bow_speed_m_s is not None:  # the speed between the moves' ramps (what verify's median sees)
        frac = bow_speed_m_s * cruise_time_s(bowed_s, moves) / bow_length_m
    else:
        frac = max(alpha(bowed_s), min_bow_speed_m_s * bowed_s / bow_length_m)
    frac = min(frac, accel_bound_m(bowed_s, max_bow_accel_m_s2) / bow_length_m)
    return min(frac, 1.0)


# --motion moves: a bow change whose depth changes by less than this is not pressed first (the
# stroke's first move draws it; a sixth of the contact's 0.3 mm penetration tolerance).
PRESS_MIN_M = 5e-5
# Bow places at which the change of depth of a press is taken (its largest: one time wherever it is).
PRESS_SAMPLES = 33
# The press's tool acceleration [m/s^2]: twice the strokes' bound (rig bowing.max_bow_accel_m_s2) for
# a move of a few millimetres; on the shipped rig its joints then reach about 43 % of their
# acceleration caps (Twinkle, minuet_g, sf_fp), and the compile's checks hold every move to them.
PRESS_ACCEL_M_S2 = 4.0
# A press takes its time from the note before it, which may lose at most this fraction of its speed
# to it (its stroke within the acceleration bound in the time left); else the note keeps its ramp.
PRESS_SPEED_COST = 0.05


def press_force_n(pn: PerfNote) -> float:
    """The force [N] a note's first move starts from where it is pressed first: its attack's, else
    its hairpin's start."""
    p = pn.playing
    return p.attack_force_n if p.attack_s > 0 else p.force_start_n


def press_time_s(plan, before: PerfNote, after: PerfNote, period_s: float) -> float:
    """--motion moves: the time [s, whole periods] of the depth-only move at the bow change from
    `before` to `after` on one string (the lowering's press: it sets the new note's force before its
    stroke, as a cellist sets the weight at the change); 0 for double stops, notes without Playing,
    other strings, or a change of depth under PRESS_MIN_M. The depth is the largest change of planned
    penetration over the bow (the same wherever the bow changes, so the sizing budgets the time the
    lowering takes), drawn in a triangle at PRESS_ACCEL_M_S2 (from rest to rest)."""
    if (before.string is not after.string or before.double_stop is not None or after.double_stop is not None
            or before.playing is None or after.playing is None):
        return 0.0
    k = before.string.order
    u = np.linspace(plan.hair_place_m[k, 0], plan.hair_place_m[k, 1], PRESS_SAMPLES)
    was = plan.penetration_at(k, u, np.full_like(u, before.playing.sounding_point_m), before.playing.force_end_n)
    now = plan.penetration_at(k, u, np.full_like(u, after.playing.sounding_point_m), press_force_n(after))
    depth = float(np.max(np.abs(now - was)))
    if depth < PRESS_MIN_M:
        return 0.0
    return math.ceil(2.0 * math.sqrt(depth / PRESS_ACCEL_M_S2) / period_s - 1e-9) * period_s


def presses_s(perf: Performance, plan, rig: Rig, bowed_s) -> tuple[dict[int, float], dict[int, float]]:
    """({note index: its press_time_s}, {note index: the press_time_s drawn in its first move}).

    A note is pressed after where a note on the same string follows directly (no rest, no
    transition, no staccato's silence between: a plain bow change, lowered in one phrase) and it has
    the time to spare: bowed_s(note) [s] less the press still reaches (1 - PRESS_SPEED_COST) of its
    planned speed within the bow's acceleration bound and sounds 1.25 x the rig's
    min_sounding_fraction of its written length. Elsewhere on one string (a short note before or
    after a crossing, after a staccato) the next note's first move draws the change of depth: that
    move is given the press's time too (its stroke's min_duration_s, which the timing pass keeps)."""
    items = perf.items
    pressed, drawn = {}, {}
    for a, z in zip(items, items[1:]):
        if not (isinstance(a, PerfNote) and isinstance(z, PerfNote)):
            continue
        t = press_time_s(plan, a, z, rig.limits.control_period_s)
        if t <= 0:
            continue
        left = bowed_s(a) - t
        if (abs(a.note.onset_s + a.playing.sounding_fraction * a.note.duration_s - z.note.onset_s) < PHRASE_JOIN_S
                and left >= 1.25 * rig.bowing.min_sounding_fraction * a.note.duration_s
                and reachable_speed_m_s(left, rig.bowing.max_bow_accel_m_s2)
                >= (1.0 - PRESS_SPEED_COST) * a.playing.bow_speed_m_s):
            pressed[a.note.index] = t
        else:
            drawn[z.note.index] = t
    return pressed, drawn


def stroke_contact(pn: PerfNote) -> tuple[float | None, float | None]:
    """(force [N], sounding point [m]) a note's strokes are checked at: its strongest force (as the
    lowering cuts them into moves) and its sounding point; (None, None): the rig's defaults."""
    p = pn.playing
    if p is None:
        return None, None
    return max(p.force_start_n, p.force_end_n, p.attack_force_n), p.sounding_point_m


def _left(u: float, bow: Bow) -> float:
    return 1.0 - u if bow is Bow.DOWN else u


# A stroke is sized to be drawable within the joint limits in this fraction of the time it is
# sized for: the final round's exact crossings may leave it a little less (the timing pass then
# lengthens the note, see Stroke.min_duration_s).
STROKE_TIME_SLACK = 0.8
# Fractions of a stroke too fast for the joint limits tried, longest first, when it is shortened.
SHORTEN_STEPS = 0.93 ** np.arange(1, 60)

# Bow places are kept on a grid of 1/1000 of the bow (under half a millimetre): the
# planner then meets the same places again and again and plans each transition once.
U_GRID = 1000


def _advance(u: float, bow: Bow, frac: float) -> float:
    end = min(1.0, u + frac) if bow is Bow.DOWN else max(0.0, u - frac)
    return round(end * U_GRID) / U_GRID


def first_place(bow: Bow, need: float) -> float:
    """Where the first note's stroke starts: at the frog for a down-bow; an up-bow (a pickup) starts
    where it ends at the frog, leaving the whole bow to the down-bow after it."""
    return 0.0 if bow is Bow.DOWN else min(1.0, math.ceil(need * U_GRID - 1e-9) / U_GRID)


def _sounding_point(pn: PerfNote) -> float | None:
    """The note's own sounding point [m] (its Playing), or None: the plan's."""
    return None if pn.playing is None else pn.playing.sounding_point_m


@dataclass(frozen=True)
class SizeStrokes:
    """Needs bowing; guarantees every note has strokes within the bow, shares summing to 1.

    bow_time_s: per note, how long the bow is actually drawn (after the timing pass
    shortened notes for crossings); None takes the written durations. Where the change to the next
    string will roll (rolls, compiler.legato.rolls), the next note starts where the double stop lands
    on its string (a different bow fraction), not at the same one.
    """

    bow_time_s: tuple[float, ...] | None = None
    planner: Planner | None = None  # the joint-limit check of strokes (checks.stroke_min_durations_s)
    rolls: RollPolicy = RollPolicy()
    roll_geometry: RollGeometry | None = None
    # --motion moves: a note's bowed time leaves the press at its bow change (presses_s) out
    presses: bool = False
    name = "strokes"
    requires = Stage.DYNAMICS
    stage = Stage.STROKES

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        u: float | None = None  # the first note's start: see first_place
        last_bow: Bow | None = None
        from compiler.bow_plan import BowPlan
        plan = self.planner.bow_plan if self.planner is not None else BowPlan.from_rig(rig)
        bow_len = {s: plan.length_m(s) for s in {pn.string for pn in perf.notes}}
        press, drawn = (presses_s(perf, plan, rig, self._bowed_s) if self.presses and perf.profile != "paper"
                        else ({}, {}))
        slurs = self._slur_times(perf.notes, press)
        items = []
        prev: PerfNote | None = None
        after_rest = False
        for item in perf.items:
            if not isinstance(item, PerfNote):
                after_rest = after_rest or isinstance(item, PerfRest)
                items.append(item)
                continue
            if (prev is not None and self.roll_geometry is not None and item.string is not prev.string
                    and self.rolls.allows(prev.string, item.string, item.note.index, after_rest)
                    and self.roll_geometry.too_fast(prev.string, item.string, u, rig.crossing.double_stop_tolerance_s,
                                                    _sounding_point(prev)) is None):
                landing = self.roll_geometry.landing_place(prev.string, item.string, u, _sounding_point(prev))
                if landing is not None:  # off the bow: the crossing lifts, and lands at the same place
                    u = landing
            strokes, u, last_bow = self._size_note(item, u, last_bow, rig, bow_len[item.string], perf.profile, diags,
                                                   slurs.get(item.note.index), plan, press.get(item.note.index, 0.0))
            prev = item.with_strokes(strokes)
            items.append(prev)
            after_rest = False
        items = self._with_min_durations(items)
        if drawn:  # a change of depth drawn in a note's first move takes that move the press's time more
            items = tuple(it.with_strokes((replace(it.strokes[0], min_duration_s=it.strokes[0].min_duration_s
                                                   + drawn[it.note.index]),) + it.strokes[1:])
                          if isinstance(it, PerfNote) and it.note.index in drawn else it for it in items)
        return PassResult(replace(perf, items=items), tuple(diags))

    def _with_min_durations(self, items: list) -> tuple:
        """items with every stroke's min_duration_s (one batch per string)."""
        if self.planner is None:
            return tuple(items)
        from compiler.checks import stroke_min_durations_s
        where = [(i, k, (it.string, *stroke_contact(it))) for i, it in enumerate(items) if isinstance(it, PerfNote)
                 for k in range(len(it.strokes))]
        for group in {w[2] for w in where}:
            mine = [(i, k) for i, k, wg in where if wg == group]
            st = [items[i].strokes[k] for i, k in mine]
            t = stroke_min_durations_s(self.planner, group[0], np.array([x.u_start for x in st]),
                                       np.array([x.u_end for x in st]), contact=group[1:])
            for (i, k), x, t_k in zip(mine, st, t.tolist()):
                strokes = list(items[i].strokes)
                strokes[k] = replace(x, min_duration_s=t_k)
                items[i] = items[i].with_strokes(tuple(strokes))
        return tuple(items)

    def _within_limits(self, pn: PerfNote, u: float, end: float, time_s: float, bow_len: float,
                       diags: list[Diagnostic]) -> float:
        """The stroke's end, brought nearer u where the stroke u -> end could not be drawn within
        the joint limits in STROKE_TIME_SLACK x time_s (the check of checks.stroke_min_durations_s;
        a bound over the whole line screens out the strokes that are far from it)."""
        if self.planner is None or abs(end - u) * bow_len < 1e-6:
            return end
        from compiler.checks import stroke_line_bound, stroke_min_durations_s
        t = STROKE_TIME_SLACK * time_s
        # the screen takes more moves than the lowering will (twice the parabola's stray): the bound
        # grows with them, and the exact check below and the timing pass decide
        contact = stroke_contact(pn)
        pieces = int(self.planner.bow_plan.pieces_estimate(pn.string, u, end, error_factor=2.0,
                                                           force_n=contact[0])[0])
        if stroke_line_bound(self.planner, pn.string, abs(end - u) * bow_len, t, pieces=pieces,
                             contact=contact) <= 1.0:
            return end
        cands = np.r_[end, u + (end - u) * SHORTEN_STEPS]
        cands = np.round(cands * U_GRID) / U_GRID
        # the whole stroke first: where the screen is only cautious, no shorter one is measured
        if stroke_min_durations_s(self.planner, pn.string, np.array([u]), cands[:1], contact=contact)[0] <= t:
            return end
        need = stroke_min_durations_s(self.planner, pn.string, np.full(len(cands) - 1, u), cands[1:],
                                      contact=contact)
        ok = np.flatnonzero(need <= t) + 1
        new = float(cands[ok[0]]) if ok.size else u
        diags.append(Diagnostic(Level.INFO, "stroke-shortened",
                                f"{abs(end - u) * bow_len * 1000:.0f} mm of bow in {time_s:.3f} s would pass the "
                                f"arm's joint limits: drawn {abs(new - u) * bow_len * 1000:.0f} mm", pn.where))
        return new

    def _bowed_s(self, pn: PerfNote) -> float:
        """How long pn is bowed: the last timing round's, else its written sounding (staccato: shorter)."""
        if self.bow_time_s is not None:
            return self.bow_time_s[pn.note.index]
        return pn.note.duration_s * (pn.playing.sounding_fraction if pn.playing is not None else 1.0)

    def _slur_times(self, notes: tuple[PerfNote, ...], press: dict[int, float]
                    ) -> dict[int, tuple[float, float, float | None]]:
        """Note index -> (written, bowed seconds, bow [m] at the notes' speeds or None) of the whole slur
        it is in: a slur's first note and the SLURRED notes after it are one bow, sized together
        (bowed: without their presses)."""
        groups = bow_groups(notes)
        times = {}
        for g in (g for g in groups if len(g) > 1):
            written = sum(notes[i].note.duration_s for i in g)
            bowed = sum(self._bowed_s(notes[i]) - press.get(i, 0.0) for i in g)
            played = all(notes[i].playing is not None for i in g)
            bow_m = sum(notes[i].playing.bow_speed_m_s * (self._bowed_s(notes[i]) - press.get(i, 0.0))
                        for i in g) if played else None
            times.update({i: (written, bowed, bow_m) for i in g})
        return times

    def _size_note(self, pn: PerfNote, u: float | None, last_bow: Bow | None, rig: Rig, bow_len: float, profile: str,
                   diags: list[Diagnostic], slur: tuple[float, float, float | None] | None = None, plan=None,
                   press_s: float = 0.0) -> tuple[tuple[Stroke, ...], float, Bow]:
        tol = rig.bowing.finish_tolerance_m / bow_len
        written = pn.note.duration_s
        d = self._bowed_s(pn) - press_s  # the press at its end stands the bow still
        speed = pn.playing.bow_speed_m_s if pn.playing is not None else None
        n_bows = max(1, math.ceil(written / DURATION_CAP_S - 1e-9)) if slur is None else 1
        frac = stroke_fraction(written / n_bows, d / n_bows, bow_len, profile, rig.bowing.min_bow_speed_m_s,
                               rig.bowing.max_bow_accel_m_s2, speed)
        if speed is not None and slur is None and plan is not None and profile != "paper":
            # a long stroke is several moves, each with its ramps (lowering): the bow they need
            p = pn.playing
            f = max(p.force_start_n, p.force_end_n, p.attack_force_n)
            moves = int(self.planner.stroke_pieces(pn.string, [0.0], [round(frac * U_GRID) / U_GRID], f,
                                                   p.sounding_point_m)[0] if self.planner is not None
                        else plan.pieces_estimate(pn.string, 0.0, frac, force_n=f)[0])
            if moves > 1:
                frac = stroke_fraction(written / n_bows, d / n_bows, bow_len, profile, rig.bowing.min_bow_speed_m_s,
                                       rig.bowing.max_bow_accel_m_s2, speed, moves)
        need = frac  # what must be left in the bow direction: the whole slur at its first note
        if slur is not None:  # a slur is one stroke shared by its notes in proportion to their bow
            played = slur[2] is not None and profile != "paper"
            whole = stroke_fraction(slur[0], slur[1], bow_len, profile, rig.bowing.min_bow_speed_m_s,
                                    rig.bowing.max_bow_accel_m_s2, slur[2] / slur[1] if played else None)
            frac = whole * (speed * d / slur[2] if played else d / slur[1])
            need = frac if pn.bow_mark is BowMark.SLURRED else whole
        if pn.bow_mark is BowMark.DOWN:
            bow = Bow.DOWN
        elif pn.bow_mark is BowMark.UP:
            bow = Bow.UP
        elif pn.bow_mark is BowMark.SLURRED and last_bow is not None:
            bow = last_bow
        else:
            bow = Bow.DOWN if last_bow is None else last_bow.flipped()
        if u is None:
            u = first_place(bow, need)

        left = _left(u, bow)
        if left >= need - 1e-12:
            case = SizingCase.NORMAL
        elif left >= need - tol or pn.bow_mark is BowMark.SLURRED:  # no bow change inside a slur
            case = SizingCase.FINISH
        elif not pn.bow_explicit and _left(u, bow.flipped()) >= need - tol:
            case = SizingCase.FLIP
            diags.append(Diagnostic(Level.INFO, "bow-flipped",
                                    f"{bow.value}-bow has {left * bow_len * 1000:.0f} mm left of the "
                                    f"{need * bow_len * 1000:.0f} mm needed: played {bow.flipped().value}-bow",
                                    pn.where))
            bow = bow.flipped()
        else:
            case = SizingCase.RESET
            start = 0.0 if bow is Bow.DOWN else 1.0
            diags.append(Diagnostic(Level.INFO, "bow-reset",
                                    f"{need * bow_len * 1000:.0f} mm of bow needed, not enough either way"
                                    f"{' (direction fixed by the bowing)' if pn.bow_explicit else ''}: "
                                    f"bow retaken to the {'frog' if bow is Bow.DOWN else 'tip'}", pn.where))
            u = start
        strokes = []
        for i in range(n_bows):
            if i > 0:  # a long note: change bow and continue
                bow = bow.flipped()
                case = SizingCase.MULTI
            end = _advance(u, bow, frac)
            if case is SizingCase.FINISH and left < frac:
                end = 1.0 if bow is Bow.DOWN else 0.0
            end = self._within_limits(pn, u, end, d / n_bows, bow_len, diags)
            if end == u and _left(u, bow) >= 1.0 / U_GRID:
                # a bow standing still never sounds (verify's rule): the shortest stroke is one grid
                # step, and the timing pass gives the note the time to draw it
                end = _advance(u, bow, 1.0 / U_GRID)
            strokes.append(Stroke(bow=bow, u_start=u, u_end=end, length_m=abs(end - u) * bow_len,
                                  share=1.0 / n_bows, case=case, press_s=press_s if i == n_bows - 1 else 0.0))
            u = end
        if n_bows > 1:
            diags.append(Diagnostic(Level.INFO, "multi-bow", f"{d:.2f} s note played with {n_bows} bows",
                                    pn.where))
        return tuple(strokes), u, bow
