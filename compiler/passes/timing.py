"""Timing: when every note sounds and every transition moves, on the score's clock.

Policy (the musician's rule): a transition takes its time from the end of the
note before it, so the next onset stays where the score puts it. Only when
that would leave the note less than `min_sounding_fraction` of its written
length does the next onset move, and the lateness is then recovered within
the following notes (each late note still ends at its written end when it
can). `strict` refuses instead and names every note that cannot be on time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

from compiler.choices import DEFAULT_MOTION, TIMING_POLICIES
from compiler.errors import CelloccError, Diagnostic, Level, TimingError
from compiler.ir.common import ScoreSeconds
from compiler.ir.performance import LiftPlan, Performance, PerfNote, PerfRest, Span, Stage, Transition, TransitionKind
from compiler.legato.rocks import plan_rolls
from compiler.legato.rolls import RollGeometry, roll_room_s
from compiler.legato.time_law import End, StrokeLaw
from compiler.legato.trajectory import SOUNDING_LEAD_S, start_lead_s
from compiler.motion_model import n_ticks
from compiler.planning import STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S
from compiler.passes.base import PassContext, PassResult
from compiler.rig import Rig

# A note this much late (or shortened) is worth telling the musician about.
REPORT_THRESHOLD_S = 0.0005


class TransitionTimer(Protocol):
    """Where a transition's duration comes from: one place, replaceable."""

    def prepare(self, transitions: list[Transition]) -> None:
        """Called once with every transition of the performance before any duration_s (to batch work)."""
        ...

    def duration_s(self, t: Transition) -> tuple[float, float | None]:
        """(duration to plan [s], lower bound of the motion [s] or None if not computed)."""
        ...

    def lift_plan(self, t: Transition) -> LiftPlan | None:
        """The path the program takes (after duration_s), or None: an estimate, not lowered."""
        ...


@dataclass(frozen=True, slots=True)
class TimingSummary:
    """What the timing pass found, for the report."""

    late: tuple[tuple[PerfNote, float], ...]  # (note, lateness [s] past its onset on the tick grid)
    shortened_notes: int
    max_lateness_s: float
    end_lateness_s: float
    max_tempo_scale: float  # first-order estimate of the highest tempo scale holding every onset

    @property
    def late_notes(self) -> int:
        return len(self.late)


@dataclass(frozen=True)
class ScheduleTiming:
    """Needs transitions; guarantees planned spans for every item, in order, never before the score.

    Late notes become diagnostics; the driver refuses them under `strict` (it can
    then also say which tempo scale holds, which needs whole compiles). A roll takes no time on
    the score's clock (the note before it keeps its whole length): its span is the onset, and its
    RollPlan (compiler.legato.rolls.plan_roll, from roll_geometry) places it in the notes around."""

    timer: TransitionTimer
    policy: str = "recover"
    roll_geometry: RollGeometry | None = None
    motion: str = DEFAULT_MOTION  # legato: a note's floor is also its phrase's time law's (sounding_floor_s)
    name = "timing"
    requires = Stage.TRANSITIONS
    stage = Stage.TIMING

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        if self.policy not in TIMING_POLICIES:
            raise TimingError(f"unknown timing policy {self.policy!r}; valid: {', '.join(TIMING_POLICIES)}")
        period = rig.limits.control_period_s
        fmin = rig.bowing.min_sounding_fraction
        min_speed = rig.contact.min_bow_speed_m_s
        items = list(perf.items)
        note_pos = [i for i, it in enumerate(items) if isinstance(it, PerfNote)]
        notes = [items[i] for i in note_pos]
        # the transition (and rest) between note k and note k+1
        between: dict[int, tuple[int | None, int | None]] = {}
        for k in range(len(note_pos) - 1):
            t_idx = r_idx = None
            for j in range(note_pos[k] + 1, note_pos[k + 1]):
                if isinstance(items[j], Transition):
                    t_idx = j
                elif isinstance(items[j], PerfRest):
                    r_idx = j
            between[k] = (t_idx, r_idx)

        def grid(t_s: float) -> float:
            """Score times on the controller's tick grid, so spans are whole ticks and
            the lowering's rounding can never disagree with them."""
            return round(t_s / period) * period

        self.timer.prepare([it for it in items if isinstance(it, Transition) and it.lifted])
        late: list[tuple[PerfNote, float, float]] = []
        start = grid(notes[0].note.onset_s)
        dead_s = None
        if self.motion == "legato":
            from compiler.sim.urscript.speed_control import SpeedControlModel
            dead_s = SpeedControlModel.of_rig(rig).dead_time_ticks * period
        rest_before = True  # the note starts a phrase from rest (legato)
        rolled_before = False  # a roll reaches it
        tol = rig.crossing.double_stop_tolerance_s

        def floor_s(pn: PerfNote, rest_after: bool, rolled_after: bool) -> float:
            """sounding_floor_s; under legato also its time law's (a phrase falling back is drawn with moves)."""
            out = sounding_floor_s(pn, fmin, min_speed, period)
            if dead_s is None:
                return out
            rolls_s = tol * (int(rolled_before) + int(rolled_after))
            return max(out, sounding_floor_s(pn, fmin, min_speed, period, (rest_before, rest_after, dead_s, rolls_s)))

        for k, pn in enumerate(notes):
            n = pn.note
            written_end = grid(pn.written_sounding_end_s)
            # every note sounds for at least one tick, and long enough to draw its strokes within the limits
            drawable = start + (math.ceil(pn.min_sounding_s / period - 1e-9) + len(pn.strokes)) * period
            if k + 1 == len(notes):
                end = max(written_end, start + floor_s(pn, True, False), start + period, drawable)
                items[note_pos[k]] = pn.with_sounding(Span(ScoreSeconds(start), ScoreSeconds(end)))
                break
            nxt = notes[k + 1].note
            t_idx, r_idx = between[k]
            cross = 0.0
            if t_idx is not None and items[t_idx].lifted:
                tr: Transition = items[t_idx]
                try:
                    planned, lower = self.timer.duration_s(tr)
                    path = self.timer.lift_plan(tr)
                except CelloccError as exc:  # give the planner's refusal its musical place
                    if exc.where is not None:
                        raise
                    raise type(exc)(f"{tr.kind.value} to {nxt.name}: {exc.message}",
                                    path=perf.score.source_path, where=nxt.where) from None
                cross = n_ticks(planned, period) * period  # never shorter than the motion
            # legato: a lift lands this early (from the note before, down to its floor: no onset is made
            # later for it), so that the phrase after it starts from rest in time to sound at its onset
            # (lowering takes the wait before a phrase as its lead)
            land = land_lead_s(notes[k + 1], min_speed, dead_s, period) if dead_s is not None and cross else 0.0
            onset_next = grid(nxt.onset_s)
            end = min(written_end, onset_next - cross - land)
            rest_after = r_idx is not None or (t_idx is not None and items[t_idx].lifted)
            rolled_after = t_idx is not None and items[t_idx].kind is TransitionKind.ROLL
            end = max(end, start + floor_s(pn, rest_after, rolled_after), start + period)
            if drawable > end + REPORT_THRESHOLD_S:
                diags.append(Diagnostic(Level.INFO, "stroke-lengthened",
                                        f"{n.name} sounds {(drawable - start) * 1000:.0f} ms, not "
                                        f"{(end - start) * 1000:.0f}: its stroke is too fast for the arm's joint "
                                        f"limits in less", n.where))
                end = drawable
            if written_end - end > REPORT_THRESHOLD_S and t_idx is not None and items[t_idx].lifted:
                diags.append(Diagnostic(Level.INFO, "shortened",
                                        f"{n.name} shortened by {(written_end - end) * 1000:.0f} ms for the "
                                        f"{items[t_idx].kind.value} to note {nxt.index}", n.where))
            next_start = max(onset_next, end + cross)
            land = max(0.0, min(land, next_start - end - cross))  # none taken from a note at its floor
            items[note_pos[k]] = pn.with_sounding(Span(ScoreSeconds(start), ScoreSeconds(end)))
            if r_idx is not None:
                rest: PerfRest = items[r_idx]
                rest_end = next_start - cross - land
                lifted = rest.lifted and rest_end - end >= 2 * rig.rests.lift_time_s + period
                items[r_idx] = rest.timed(Span(ScoreSeconds(end), ScoreSeconds(max(end, rest_end))), lifted)
            if t_idx is not None:
                lower, path = (lower, path) if items[t_idx].lifted else (None, None)
                items[t_idx] = items[t_idx].timed(Span(ScoreSeconds(next_start - land - cross),
                                                       ScoreSeconds(next_start - land)), lower, path=path)
            rest_before, rolled_before = rest_after, rolled_after
            lateness = next_start - onset_next
            if lateness > REPORT_THRESHOLD_S:
                late.append((notes[k + 1], lateness, cross))
            start = next_start

        self._plan_rolls(items, note_pos, rig)
        for pn, lat, cross in late:
            why = (f"the transition before it takes {cross * 1000:.0f} ms and the note before keeps "
                   f"{fmin:.0%} of its length" if cross > 0 else
                   f"lateness carried from the notes before, each kept at {fmin:.0%} of its length")
            diags.append(Diagnostic(Level.WARNING, "late", f"{pn.note.name} starts {lat * 1000:.0f} ms late: {why}",
                                    pn.where))
        return PassResult(replace(perf, items=tuple(items), timing_policy=self.policy), tuple(diags))

    def _plan_rolls(self, items: list, note_pos: list[int], rig: Rig) -> None:
        """Every roll's RollPlan, from the sounding lengths of the notes either side."""
        found = []  # (item index, note before's position)
        for k in range(len(note_pos) - 1):
            for j in range(note_pos[k] + 1, note_pos[k + 1]):
                if isinstance(items[j], Transition) and items[j].kind is TransitionKind.ROLL:
                    found.append((j, k))
        if not found or self.roll_geometry is None:  # the driver's estimated and trial rounds: times only
            return
        rolled_after = {k for _, k in found}  # notes a roll leaves (k) and reaches (k + 1)
        rooms = {j: (roll_room_s(items[note_pos[k]].sounding.duration_s, k - 1 in rolled_after),
                     roll_room_s(items[note_pos[k + 1]].sounding.duration_s, k + 1 in rolled_after)) for j, k in found}
        # rolls, and rocks where strings alternate (compiler.legato.rocks)
        plan_rolls(self.roll_geometry, items, note_pos, found, rig.crossing.double_stop_tolerance_s, rooms)


def land_lead_s(pn: PerfNote, min_speed_m_s: float, dead_s: float, period_s: float) -> float:
    """How long [s, whole ticks] before pn's onset a lift lands under legato: the phrase's start from rest
    (legato.trajectory.start_lead_s: the dead time, a sample, and its first stroke's ramp up to
    min_speed_m_s), estimated from the stroke at its written length (lowering takes what it needs of
    it). Landing at the onset, the bow sounded 14-18 ms after it."""
    st = pn.strokes[0]
    law = StrokeLaw.make(st.share * pn.note.duration_s, st.length_m, End.REST,
                         End.CHANGE if len(pn.strokes) > 1 else End.REST)
    return math.ceil(start_lead_s(law, min_speed_m_s, dead_s + period_s) / period_s - 1e-9) * period_s


def sounding_floor_s(pn: PerfNote, fmin: float, min_speed_m_s: float, period_s: float,
                     legato: tuple[bool, bool, float, float] | None = None) -> float:
    """The shortest event [s, whole ticks] that lets pn *sound* fmin of its written length, a bow
    slower than min_speed_m_s being silent (verify's rule). With moves each of its strokes starts and
    ends at rest (STROKE_RAMP_FRACTION ramps, at most STROKE_RAMP_MAX_S), which at 0.1 m/s costs 10 %
    of each ramp. legato (rest before, rest after, the controller's dead time [s], the rolls' silence
    [s]): its strokes are drawn with the phrase's time law (legato.time_law.StrokeLaw: from and to
    rest at a phrase's ends, bow changes between), slower out of rest than a trapezoid (the moves
    estimate left the fast étude's notes before a lift 28.8 % where 30 % was due), the dead time
    counts at each end from or to rest, and a roll's double stop is silent up to the rig's tolerance on
    either note (verify's rule). The note's last period stands still for its END flag (lowering), and the replay
    samples once a period. A fixed point of event = fmin·written + silent(event) + one period, from
    the strokes' lengths as sized."""
    need = fmin * pn.note.duration_s
    event = need
    for _ in range(4):
        silent = 0.0
        last = len(pn.strokes) - 1
        for i, st in enumerate(pn.strokes):
            d = st.share * event
            if legato is not None:
                rest_before, rest_after, dead_s, rolls_s = legato
                silent += rolls_s if i == 0 else 0.0
                law = StrokeLaw.make(d, st.length_m, End.REST if i == 0 and rest_before else End.CHANGE,
                                     End.REST if i == last and rest_after else End.CHANGE)
                # the dead time at each end from or to rest: the arm starts it late, and the clock's lead is
                # given back over the end ramp (measured: 20 ms slow where the law alone has 19)
                silent += law.slow_s(min_speed_m_s, period_s) + dead_s * (int(i == 0 and rest_before)
                                                                          + int(i == last and rest_after))
                if i == last and not rest_after:  # the motion runs SOUNDING_LEAD_S ahead of the marks: the
                    silent += SOUNDING_LEAD_S     # next stroke's slow start reaches into this note's event
                continue
            ramp = min(STROKE_RAMP_FRACTION * d, STROKE_RAMP_MAX_S)
            v = st.length_m / max(d - ramp, 1e-9)
            # each slow end rounds up to whole samples of the replay (one per period)
            silent += d if v <= min_speed_m_s else 2.0 * (ramp * min_speed_m_s / v + period_s)
        event = need + silent + period_s
    return math.ceil(event / period_s - 1e-9) * period_s


def summarise(perf: Performance, rig: Rig) -> TimingSummary:
    """Late/shortened counts and the tempo scale limit of a timed performance."""
    fmin = rig.bowing.min_sounding_fraction
    period = rig.limits.control_period_s
    notes = perf.notes
    # lateness beyond the tick grid's rounding of the written onset
    lateness = [(pn, pn.sounding.start_s - round(pn.note.onset_s / period) * period) for pn in notes]
    late = tuple((pn, lat) for pn, lat in lateness if lat > REPORT_THRESHOLD_S)
    shortened = [pn for pn in notes[:-1]
                 if round(pn.written_sounding_end_s / period) * period - pn.sounding.end_s > REPORT_THRESHOLD_S]
    limit = math.inf
    for tr in perf.lifts:
        nxt = perf.score.notes[tr.before_note]
        prv = perf.score.notes[tr.before_note - 1]
        gap = nxt.onset_s - prv.onset_s - fmin * prv.duration_s
        limit = min(limit, gap / tr.span.duration_s if gap > 0 else 0.0)
    max_late = max((pn.sounding.start_s - pn.note.onset_s for pn in notes), default=0.0)
    return TimingSummary(late, len(shortened), max(0.0, max_late),
                         max(0.0, notes[-1].sounding.start_s - notes[-1].note.onset_s),
                         1.0 if limit == math.inf else limit)


