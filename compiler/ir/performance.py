"""Performance IR: how each note is bowed, and what happens between notes.

Items are in time order. Passes fill it in stage by stage (strings, bowing,
strokes, transitions, timing); `Performance.verify(stage)` checks the
invariants each stage guarantees. Bow position is the fraction u of the bow
line, 0 at the frog and 1 at the tip.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from compiler.errors import IRVerificationError, Where
from compiler.ir.common import Bow, BowMark, ScoreSeconds, String
from compiler.ir.motion import MoveKind
from compiler.ir.score import Score, ScoreNote

_EPS = 1e-9
# Two notes are one phrase (lowering.phrases, the rocks' runs, the presses) when the first one stops
# sounding within this of the second's start.
PHRASE_JOIN_S = 1e-9


class SizingCase(enum.Enum):
    """How the stroke sizing rule placed a stroke (the paper's three cases, plus multi-bow)."""

    NORMAL = "normal"  # the whole planned length fits in the bow direction
    FINISH = "finish"  # short by at most the tolerance: ends at the frog/tip
    FLIP = "flip"  # the direction was reversed to find enough bow
    RESET = "reset"  # the bow was retaken to the frog (down) or tip (up)
    MULTI = "multi"  # one of several bows of a note longer than the bow cap


@dataclass(frozen=True, slots=True)
class Span:
    """An interval on the score's clock [s]."""

    start_s: ScoreSeconds
    end_s: ScoreSeconds

    def __post_init__(self) -> None:
        if self.end_s < self.start_s - _EPS:
            raise IRVerificationError(f"span ends before it starts: {self.start_s} .. {self.end_s}")

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True, slots=True)
class Stroke:
    """One bow stroke: a straight move along the string's line at constant direction."""

    bow: Bow
    u_start: float
    u_end: float
    length_m: float  # positional length along the string's line
    share: float  # fraction of the note's sounding time this stroke takes, (0, 1]
    case: SizingCase
    min_duration_s: float = 0.0  # shortest time it can be drawn in within the rig's limits (timing keeps to it)
    # --motion moves: the time [s] the bow stands after it, at the note's last stroke, pressing to the next
    # note's depth (stroke_sizing.press_time_s; lowering): the stroke is drawn in its share less this
    press_s: float = 0.0

    def __post_init__(self) -> None:
        for name, u in (("u_start", self.u_start), ("u_end", self.u_end)):
            if not -_EPS <= u <= 1 + _EPS:
                raise IRVerificationError(f"stroke {name} = {u} leaves the bow [0, 1]")
        if (self.u_end - self.u_start) * (1 if self.bow is Bow.DOWN else -1) < -_EPS:
            raise IRVerificationError(f"{self.bow.value}-bow stroke runs backwards: {self.u_start} -> {self.u_end}")
        if not 0 < self.share <= 1 + _EPS:
            raise IRVerificationError(f"stroke share {self.share} outside (0, 1]")


@dataclass(frozen=True, slots=True)
class Playing:
    """How a note is bowed (the dynamics pass, compiler/dynamics.py): at its middle, and at its start
    and end where a hairpin shapes it. Speeds [m/s] are the bow's along the string; forces [N] the
    hair's on the string; the sounding point [m from the bridge] holds for the whole note.

    attack_force_n: the force the note's first move presses to (an accent, sf, fp: above
    force_start_n; else force_start_n). sounding_fraction: of the written length the note sounds
    (staccato, portato: less than 1; the bow stops on the string for the rest)."""

    level: float  # 1 ppp .. 8 fff, at the note's middle
    bow_speed_m_s: float
    force_n: float
    sounding_point_m: float
    bow_speed_start_m_s: float
    bow_speed_end_m_s: float
    force_start_n: float
    force_end_n: float
    attack_force_n: float
    attack_s: float = 0.0  # how long the attack's move is (0: no separate attack)
    sounding_fraction: float = 1.0

    def __post_init__(self) -> None:
        for name in ("bow_speed_m_s", "force_n", "sounding_point_m", "bow_speed_start_m_s", "bow_speed_end_m_s",
                     "force_start_n", "force_end_n", "attack_force_n"):
            x = getattr(self, name)
            if not (x > 0 and x < float("inf")):
                raise IRVerificationError(f"playing {name} = {x} is not a positive number")
        if not 0 < self.sounding_fraction <= 1:
            raise IRVerificationError(f"playing sounding_fraction {self.sounding_fraction} outside (0, 1]")

    def force_at(self, fraction: float) -> float:
        """The planned force [N] a fraction 0..1 through the note (the hairpin's line)."""
        return self.force_start_n + fraction * (self.force_end_n - self.force_start_n)


@dataclass(frozen=True, slots=True)
class PerfNote:
    """A note as performed: string, bowing, strokes and, after timing, when it sounds."""

    note: ScoreNote
    string: String | None = None
    fingered: bool = False  # not an open string: the left hand is missing
    bow_mark: BowMark | None = None
    bow_explicit: bool = False  # the bowings file fixed the direction
    strokes: tuple[Stroke, ...] = ()
    sounding: Span | None = None  # planned, score clock
    playing: Playing | None = None  # the dynamics pass's; None: the rig's defaults (the paper profile)
    # a double stop: the second string, adjacent to `string` (which takes the bow fraction u), pressed with it
    double_stop: String | None = None

    def __post_init__(self) -> None:
        if self.double_stop is not None and (self.string is None
                                             or abs(self.double_stop.order - self.string.order) != 1):
            raise IRVerificationError(f"note {self.note.index}: double stop on {self.string} and "
                                      f"{self.double_stop.value}, not adjacent strings")

    @property
    def where(self) -> Where:
        return self.note.where

    @property
    def strings(self) -> tuple[String, ...]:
        """The strings it sounds on: one, or a double stop's two."""
        return (self.string,) if self.double_stop is None else (self.string, self.double_stop)

    @property
    def u_start(self) -> float:
        return self.strokes[0].u_start

    @property
    def u_end(self) -> float:
        return self.strokes[-1].u_end

    @property
    def written_sounding_end_s(self) -> float:
        """Where the note stops sounding as written [s, score clock]: its end; staccato and portato
        sooner (Playing.sounding_fraction), the bow then standing on the string."""
        fraction = self.playing.sounding_fraction if self.playing is not None else 1.0
        return self.note.onset_s + fraction * self.note.duration_s

    @property
    def min_sounding_s(self) -> float:
        """Shortest sounding [s] in which every stroke keeps to its min_duration_s."""
        return max(((st.min_duration_s + st.press_s) / st.share for st in self.strokes), default=0.0)

    # the passes rebuild thousands of these per sizing round: the constructor, not dataclasses.replace
    def with_strokes(self, strokes: tuple[Stroke, ...]) -> PerfNote:
        return PerfNote(self.note, self.string, self.fingered, self.bow_mark, self.bow_explicit, strokes, self.sounding,
                        self.playing, self.double_stop)

    def with_sounding(self, sounding: Span) -> PerfNote:
        return PerfNote(self.note, self.string, self.fingered, self.bow_mark, self.bow_explicit, self.strokes, sounding,
                        self.playing, self.double_stop)

    def with_playing(self, playing: Playing | None) -> PerfNote:
        return PerfNote(self.note, self.string, self.fingered, self.bow_mark, self.bow_explicit, self.strokes,
                        self.sounding, playing, self.double_stop)


def bow_groups(notes: tuple[PerfNote, ...] | list[PerfNote]) -> list[list[int]]:
    """The notes' indices grouped by bow: a slur's first note and the SLURRED notes after it, every
    other note alone (what stroke sizing sizes as one stroke, and the dynamics pass bounds as one bow)."""
    groups: list[list[int]] = []
    for pn in notes:
        if pn.bow_mark is BowMark.SLURRED and groups:
            groups[-1].append(pn.note.index)
        else:
            groups.append([pn.note.index])
    return groups


class BowReason(enum.Enum):
    """Why a note is bowed the way it is (the bowing pass; shown by --dump-ir-after bowing and the report)."""

    FILE = "file"  # the bowings file
    MARK = "mark"  # the score's up-bow or down-bow mark
    SLUR = "slur"  # a later note of a slur: the bow of its first note
    ALTERNATE = "alternate"  # a bow change (the paper profile, or what the search found cheapest)
    STRONG_BEAT = "strong-beat"  # search: a down-bow on a downbeat or secondary strong beat
    PICKUP = "pickup"  # search: an up-bow into a downbeat
    BUDGET = "budget"  # search: not what an endless bow takes: bow saved for a later note, or crossing nearer the frog
    RETAKE = "retake"  # search: no direction has room: the bow is retaken (foreseen)
    HOOK = "hook"  # search: the same way on as the bow before, for the notes after it


class TransitionKind(enum.Enum):
    CROSSING = "crossing"  # to another string, or to or from a double stop, lifted
    RETAKE = "retake"  # same string(s), bow moved back in the air (a reset)
    ROLL = "roll"  # to an adjacent string in contact, through the double stop: zero time on the score clock


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, slots=True, eq=False)
class LiftMove:
    """One move of a lifted transition's path: a joint move (movej) to q_target_rad (6,) [rad], or a
    straight tool move (movel) to pose_target (6,) T_base_tcp, taking duration_s [s, whole ticks]
    with ramp_fraction of it speeding up (and again slowing down)."""

    kind: MoveKind
    q_target_rad: np.ndarray
    pose_target: np.ndarray | None
    duration_s: float
    label: str
    ramp_fraction: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_target_rad", _frozen(self.q_target_rad))
        object.__setattr__(self, "pose_target", _frozen(self.pose_target))
        if (self.pose_target is None) != (self.kind is MoveKind.MOVEJ) or not self.duration_s > 0:
            raise IRVerificationError(f"lift move {self.label}: {self.kind.value} of {self.duration_s} s "
                                      f"{'without' if self.pose_target is None else 'with'} a pose target")


@dataclass(frozen=True, slots=True, eq=False)
class LiftPlan:
    """The path a lifted transition (CROSSING, RETAKE) takes, as the planner chose it and re-planned it
    clear of the cello's solids where need be (timing pass, exact round): its moves, lift [m], the
    hair's least clearance from the strings while off them [m] and the arm's and bow's least
    clearance from the cello's solids [m] (None: not checked). Lowering emits it; the checks read it."""

    moves: tuple[LiftMove, ...]
    duration_s: float
    lift_m: float
    min_clearance_m: float | None
    body_clearance_m: float | None

    def __post_init__(self) -> None:
        if not self.moves or abs(sum(m.duration_s for m in self.moves) - self.duration_s) > 1e-9:
            raise IRVerificationError(f"lift plan of {self.duration_s} s has moves of "
                                      f"{sum(m.duration_s for m in self.moves)} s")


@dataclass(frozen=True, slots=True)
class RollPlan:
    """How a roll turns the bow about the strings around the next note's onset (compiler.legato.rolls).

    The roll phase (compiler.roll: -1 on the string left at its planned inclination, 0 the double
    stop, +1 on the string reached) goes from phase_from, lead_s before the onset, to phase_to,
    trail_s after it, in the notes either side. It is 0 at the onset, where its rate peaks at
    speed_per_s, and crosses [band_lo, band_hi] (a band around 0 holding the phases where both
    strings are pressed, at rig.crossing.crossing_force_n), so the
    new string is touched at most the rig's double-stop tolerance before the onset and the old one
    left at most that long after."""

    lead_s: float
    trail_s: float
    band_lo: float
    band_hi: float
    speed_per_s: float  # phase units per second at the onset (the peak)
    phase_from: float = -1.0  # where the roll starts: -1 from the planned inclination, else a rock's
    phase_to: float = 1.0

    def __post_init__(self) -> None:
        if not (self.lead_s > 0 and self.trail_s > 0 and self.speed_per_s > 0):
            raise IRVerificationError(f"roll plan needs positive lead, trail and speed: {self}")
        if not -1.0 < self.band_lo <= 0.0 <= self.band_hi < 1.0:
            raise IRVerificationError(f"roll plan's double-stop band {self.band_lo}..{self.band_hi} "
                                      "does not hold 0 inside (-1, 1)")
        if not (-1.0 <= self.phase_from <= self.band_lo and self.band_hi <= self.phase_to <= 1.0):
            raise IRVerificationError(f"roll plan's ends {self.phase_from}..{self.phase_to} do not hold its band")


@dataclass(frozen=True, slots=True)
class Transition:
    """Before note `before_note`: the bow leaves the string, moves, and reseats (CROSSING, RETAKE),
    or rolls to the adjacent string in contact (ROLL: its span has zero length, at the onset, and
    `roll` says how the roll is shaped around it, in the notes either side)."""

    kind: TransitionKind
    from_string: String
    to_string: String
    u_from: float
    u_to: float
    before_note: int
    span: Span | None = None  # planned, score clock
    lower_bound_s: float | None = None  # minimum time of the motion (timing pass)
    from_double_stop: String | None = None  # the double stop's second string it leaves (PerfNote.double_stop)
    to_double_stop: String | None = None  # and the one it lands on
    # (force [N], sounding point [m]) of the bow where it leaves and where it lands: the notes'
    # (Playing), (None, None): the rig's defaults
    from_contact: tuple[float | None, float | None] = (None, None)
    to_contact: tuple[float | None, float | None] = (None, None)
    roll: RollPlan | None = None  # ROLL only, after timing
    path: LiftPlan | None = field(default=None, compare=False)  # lifted only, after the exact timing round

    def __post_init__(self) -> None:
        same = (self.from_string, self.from_double_stop) == (self.to_string, self.to_double_stop)
        if (self.kind is TransitionKind.RETAKE) != same:
            raise IRVerificationError(f"{self.kind.value} from {self.from_string.value} to {self.to_string.value}")
        if self.kind is TransitionKind.ROLL:
            if abs(self.from_string.order - self.to_string.order) != 1:
                raise IRVerificationError(f"roll from {self.from_string.value} to {self.to_string.value}: "
                                          "only adjacent strings roll")
            if self.span is not None and self.span.duration_s > _EPS:
                raise IRVerificationError(f"roll to note {self.before_note} takes {self.span.duration_s} s of the "
                                          "score clock: a roll's span has zero length")
            if self.path is not None:
                raise IRVerificationError(f"roll to note {self.before_note} carries a lift's path")
        elif self.roll is not None:
            raise IRVerificationError(f"{self.kind.value} to note {self.before_note} carries a roll plan")

    @property
    def lifted(self) -> bool:
        """The bow leaves the strings (the planner's motion, between notes)."""
        return self.kind is not TransitionKind.ROLL

    def timed(self, span: Span, lower_bound_s: float | None, roll: RollPlan | None = None,
              path: LiftPlan | None = None) -> Transition:
        return Transition(self.kind, self.from_string, self.to_string, self.u_from, self.u_to, self.before_note,
                          span, lower_bound_s, self.from_double_stop, self.to_double_stop, self.from_contact,
                          self.to_contact, roll, path)

    def at(self, u_from: float, u_to: float) -> Transition:
        """The same transition leaving and landing at other bow places, untimed."""
        return Transition(self.kind, self.from_string, self.to_string, u_from, u_to, self.before_note,
                          from_double_stop=self.from_double_stop, to_double_stop=self.to_double_stop,
                          from_contact=self.from_contact, to_contact=self.to_contact)


@dataclass(frozen=True, slots=True)
class PerfRest:
    """Written silence after note `after_note`; the bow stops on the string or lifts clear."""

    written: Span
    after_note: int
    lifted: bool
    span: Span | None = None  # planned, what remains of the rest after transitions

    def timed(self, span: Span, lifted: bool) -> PerfRest:
        return PerfRest(self.written, self.after_note, lifted, span)


Item = Union[PerfNote, Transition, PerfRest]


class Stage(enum.IntEnum):
    """What has been filled in: each pass raises the stage by one."""

    STRINGS = 1
    BOWING = 2
    DYNAMICS = 3
    STROKES = 4
    TRANSITIONS = 5
    TIMING = 6


@dataclass(frozen=True, slots=True)
class Performance:
    score: Score
    items: tuple[Item, ...]
    profile: str
    timing_policy: str = "recover"
    bow_reasons: tuple[BowReason, ...] = ()  # per note, from the bowing pass (empty before it)

    @property
    def notes(self) -> tuple[PerfNote, ...]:
        return tuple(i for i in self.items if isinstance(i, PerfNote))

    @property
    def transitions(self) -> tuple[Transition, ...]:
        return tuple(i for i in self.items if isinstance(i, Transition))

    @property
    def lifts(self) -> tuple[Transition, ...]:
        """The transitions the planner moves between notes (every one but the rolls)."""
        return tuple(i for i in self.items if isinstance(i, Transition) and i.lifted)

    @property
    def rests(self) -> tuple[PerfRest, ...]:
        return tuple(i for i in self.items if isinstance(i, PerfRest))

    def verify(self, stage: Stage) -> None:
        """Check the invariants that hold once `stage` is reached; raises IRVerificationError."""
        notes = self.notes
        if len(notes) != len(self.score.notes):
            raise IRVerificationError(f"{len(notes)} performed notes for {len(self.score.notes)} written")
        for pn, sn in zip(notes, self.score.notes):
            if pn.note is not sn and pn.note != sn:
                raise IRVerificationError(f"note {sn.index}: performance and score disagree")
            if pn.string is None:
                raise IRVerificationError(f"note {sn.index} has no string after string assignment")
            if stage >= Stage.BOWING and pn.bow_mark is None:
                raise IRVerificationError(f"note {sn.index} has no bowing after bowing assignment")
            if stage is Stage.DYNAMICS and self.profile != "paper" and pn.playing is None:
                raise IRVerificationError(f"note {sn.index} has no playing after the dynamics pass")
            if stage >= Stage.STROKES:
                if not pn.strokes:
                    raise IRVerificationError(f"note {sn.index} has no stroke after stroke sizing")
                total = sum(s.share for s in pn.strokes)
                if abs(total - 1.0) > 1e-6:
                    raise IRVerificationError(f"note {sn.index}: stroke shares sum to {total}")
                for a, b in zip(pn.strokes, pn.strokes[1:]):
                    if abs(a.u_end - b.u_start) > 1e-9:
                        raise IRVerificationError(f"note {sn.index}: bow jumps between its strokes")
            if stage >= Stage.TIMING and pn.sounding is None:
                raise IRVerificationError(f"note {sn.index} has no planned time after timing")
        if stage >= Stage.TRANSITIONS:
            self._verify_continuity()
        if stage >= Stage.TIMING:
            self._verify_times()

    def _verify_continuity(self) -> None:
        prev: PerfNote | None = None
        pending: Transition | None = None
        for item in self.items:
            if isinstance(item, Transition):
                if prev is None or pending is not None:
                    raise IRVerificationError(f"transition before note {item.before_note} is misplaced")
                if item.from_string is not prev.string or item.from_double_stop is not prev.double_stop \
                        or abs(item.u_from - prev.u_end) > 1e-9:
                    raise IRVerificationError(f"transition before note {item.before_note} does not start where note {prev.note.index} ends")
                pending = item
            elif isinstance(item, PerfNote):
                if prev is not None:
                    string, u = (pending.to_string, pending.u_to) if pending else (prev.string, prev.u_end)
                    partner = pending.to_double_stop if pending else prev.double_stop
                    if item.string is not string or item.double_stop is not partner or abs(item.u_start - u) > 1e-9:
                        raise IRVerificationError(
                            f"note {item.note.index} starts on {item.string.value} at u={item.u_start:.4f} "
                            f"but the bow is on {string.value} at u={u:.4f}: a transition is missing")
                    if pending and pending.before_note != item.note.index:
                        raise IRVerificationError(f"transition names note {pending.before_note}, precedes {item.note.index}")
                prev, pending = item, None

    def _verify_times(self) -> None:
        t = -_EPS
        for item in self.items:
            span = item.sounding if isinstance(item, PerfNote) else item.span
            if span is None:
                raise IRVerificationError(f"{type(item).__name__} has no planned time after timing")
            if span.start_s < t - 1e-6:
                raise IRVerificationError(f"{type(item).__name__} at {span.start_s:.6f} s overlaps what comes before it ({t:.6f} s)")
            t = span.end_s
