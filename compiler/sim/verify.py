"""`cellocc verify`: replay a script and prove it plays the right strings, on time, touching nothing else.

The script itself is checked, not the compiler's plan: it runs through the
URScript interpreter (2 ms ticks), the samples go through the arm model
(vectorised FK), the bow state and the force model (`compiler.sounding`:
which string sounds, sample by sample), the fitted bow and strings as
capsules (`CelloGeometry`, for crossings and the stick) and the MuJoCo
scene (`CollisionChecker`, only where something is close). What the program
meant comes from its header: the note table (score clock, with
`program-start-s`), the event codes and the registers that announce them.

The replay comes a chunk of samples at a time (`compiler.sim.replay`); each
chunk is measured and dropped, keeping running figures (per segment, per note
and for the whole program), so memory does not grow with the program. Plots
and videos take the chunks through `sinks`. `cello_offset_m` replays against
the cello moved in the base frame (strings and solids); `calibration_margin`
replays once and measures that one motion against shifted cellos.

Tolerances (module constants and the rig, see docs/verify.md):
- a note sounds at a sample when the hair presses its string with a force
  inside the string's window (`contact:` of the rig), slides along it at
  least `contact.min_bow_speed_m_s` and presses no other string; each note
  must sound for the rig's `bowing.min_sounding_fraction` of its written
  length (a hair 0.5 mm above its string is silent);
- a note, crossing or rest that presses a string it should not is a
  wrong-string contact, but for a roll's double stop (notes on adjacent
  strings, no lift between): the string left pressed at most
  `crossing.double_stop_tolerance_s` after the onset and the new one at
  most that long before it, silent samples of the notes;
- a crossing must, at some instant, hold the hair CROSSING_CLEARANCE_M off
  every string, and never pass closer than that to a string it crosses over;
- onsets within ONSET_TOLERANCE_S of the plan (the note table, or the
  note table's `planned_onset_s` where the compiler deliberately starts late);
- joint position, speed, acceleration and TCP speed limits: the rig's `robot:`.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from compiler.schelleng import RAUCOUS, SURFACE, StringConstants, force_limits_n
from compiler.backend.header import HASH_KEY, NoteRow, ScriptHeader, hash_matches, parse_header
from compiler.bow_state import BowModel
from compiler.contact_force import ContactModel
from compiler.contract import BOW_CHANGE, EVENTS, EventKind
from compiler.errors import ScriptError, Where
from compiler.kinematics.pose import pose_to_matrix
from compiler.kinematics.ur5e import UR5eModel
from compiler.rig import LIMIT_SLACK, Rig, rig_from_dict
from compiler.sim.cello_geometry import STRING_NAMES, CelloGeometry
from compiler.sim.collisions import CollisionChecker, dh_frames
from compiler.sim.replay import CHUNK_SAMPLES, Replay, Trace
from compiler.sim.scene import JOINT_NAMES, scene_xml
from compiler.sim.urscript import SpeedControlModel, URScriptRuntimeError
from compiler.sounding import sounding_samples, sounding_together

CROSSING_CLEARANCE_M = 0.005
ONSET_TOLERANCE_S = 0.010
# calibration_margin: shifts searched up to this far each way [mm], bisected to this resolution [mm].
MARGIN_SEARCH_MM = 20.0
MARGIN_RESOLUTION_MM = 0.5
# The sound is computed this many samples at a time (the bow state's and force model's
# temporaries, about 1 KB a sample, stay small beside a chunk's).
SOUNDING_BATCH = 4096
# A note's event shorter than this fraction of its written length is named as a reason it is silent.
COVERED_FRACTION = 0.99
# Failures that end a calibration margin: a note that does not sound, a wrong string, a collision.
MARGIN_FAILURES = ("sounding", "wrong_string", "collision")
# At most this many failure lines are printed per kind of failure.
MAX_LINES_PER_KIND = 5
N_REPORTED_COLLISIONS = 5
# Contact events kept with their details (the rest are counted): memory stays bounded
# for a script that collides all along.
MAX_KEPT_COLLISIONS = 1000

# From the contract table: START flags only (an END is between events, like a rest).
NOTE_START_CODES = {e.code: e.strings[0].value for e in EVENTS if e.kind is EventKind.NOTE and not e.end}
NOTE_END_CODES = frozenset(e.code for e in EVENTS if e.kind is EventKind.NOTE and e.end)
CROSSING_CODES = {e.code: tuple(s.value for s in e.strings) for e in EVENTS
                  if e.kind is EventKind.CROSSING and not e.end}
BOW_CHANGE_CODE = BOW_CHANGE.code
_BITS = np.array([1, 2, 4, 8])  # string i <-> bit 1 << i of a touch mask

# A sink sees every chunk of the replay with its TCP poses (n, 4, 4) and hair-string distances (n, 4) [m].
ChunkSink = Callable[[Trace, NDArray[np.float64], NDArray[np.float64]], None]


@dataclass(frozen=True, slots=True)
class Failure:
    """One failed check, at a musical place."""

    kind: str
    where: Where
    message: str

    def line(self, path: str) -> str:
        place = self.where.describe()
        return f"{path}: {place}: {self.message}" if place else f"{path}: {self.message}"


@dataclass(frozen=True, slots=True)
class Segment:
    """Samples [k0, k1) during which the event register holds `code` (bow changes merged into notes)."""

    k0: int
    k1: int
    code: int
    note: int


@dataclass(frozen=True, slots=True)
class Crossing:
    """A crossing's figures [m]: its peak lift (at its best instant, the hair's distance to the
    nearest string) and its closest approach (the nearest the hair comes to any string while it is
    CROSSING_CLEARANCE_M off both the string it leaves and the one it lands on; the lift if never)."""

    segment: Segment
    lift_m: float
    clearance_m: float


@dataclass(frozen=True, slots=True)
class Spread:
    """Smallest, median and largest of a note's samples."""

    min: float
    median: float
    max: float

    @classmethod
    def of(cls, values: NDArray[np.float64]) -> Spread | None:
        return None if len(values) == 0 else cls(float(values.min()), float(np.median(values)), float(values.max()))

    def rounded(self, digits: int) -> dict[str, float]:
        return {"min": round(self.min, digits), "median": round(self.median, digits), "max": round(self.max, digits)}


@dataclass(frozen=True, slots=True)
class NoteSound:
    """What one note sounded like (the samples its note-start event and bow changes announce).

    sounding_s: time it sounds; sounding_fraction: of its written length; contact_fraction: of its
    samples with the hair pressing its string; first_sounding_s, last_sounding_s (score clock, None:
    silent); force_n, bow_speed_m_s (|speed|): over the samples that press its string (None: never);
    sounding_point_m: mean over the sounding samples [m from the bridge]; why_silent: the dominant
    reason of its silent samples, as a phrase ("" if none). A double stop sounds where both its strings
    sound together (`compiler.sounding.sounding_together`); string_sounding_s: each string's own time
    sounding (in the set), in the order of `strings`; force_n, bow speed and the sounding point are
    its first string's.
    """

    index: int
    strings: tuple[str, ...]
    string_sounding_s: tuple[float, ...]
    sounding_s: float
    sounding_fraction: float
    contact_fraction: float
    first_sounding_s: float | None
    last_sounding_s: float | None
    force_n: Spread | None
    bow_speed_m_s: Spread | None
    sounding_point_m: float | None
    why_silent: str


@dataclass(frozen=True, slots=True)
class Measurements:
    """What the replay measured: per segment, per note and for the whole program; see `report`."""

    samples: int
    period_s: float
    segments: tuple[Segment, ...]
    note_onset_s: dict[int, float]  # score clock
    note_end_s: dict[int, float]
    notes: dict[int, NoteSound]
    crossings: tuple[Crossing, ...]
    wrong_string_contact_s: float
    collisions: tuple[dict[str, Any], ...]  # the first MAX_KEPT_COLLISIONS contact events
    collision_events: int
    collision_checks: int
    max_joint_speed_rad_s: float
    max_joint_accel_rad_s2: float
    max_tcp_speed_m_s: float
    joint_limit_violations: int  # samples beyond a position limit
    runtime_error: URScriptRuntimeError | None


@dataclass(frozen=True, slots=True)
class VerifyResult:
    """Report (JSON-ready), failures (empty = ok) and the measurements."""

    report: dict[str, Any]
    failures: tuple[Failure, ...]
    measurements: Measurements
    header: ScriptHeader

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclass(frozen=True, slots=True)
class MarginSide:
    """One side of a calibration margin: the largest shift found to pass [mm], the smallest found
    to fail (None: none within MARGIN_SEARCH_MM) and its first failure."""

    margin_mm: float
    failed_at_mm: float | None
    failure: Failure | None

    def report(self, path: str) -> dict[str, Any]:
        return {"margin_mm": round(self.margin_mm, 3),
                "failed_at_mm": None if self.failed_at_mm is None else round(self.failed_at_mm, 3),
                "failure": None if self.failure is None else self.failure.line(path)}


@dataclass(frozen=True, slots=True)
class CalibrationMargin:
    """How far the cello may move along the strings' mean contact normal (normal_base, unit, base
    frame, from the hair into the strings) toward the bow and away from it with the script still
    passing (see `Verifier.calibration_margin`); evaluations: shifted cellos measured."""

    toward: MarginSide
    away: MarginSide
    normal_base: tuple[float, ...]
    evaluations: int
    compute_s: float

    def report(self, path: str) -> dict[str, Any]:
        return {
            "calibration_margin_mm": {"toward": round(self.toward.margin_mm, 3), "away": round(self.away.margin_mm, 3)},
            "calibration_margin": {
                "normal_base": [round(x, 6) for x in self.normal_base],
                "search_mm": MARGIN_SEARCH_MM, "resolution_mm": MARGIN_RESOLUTION_MM,
                "failures": list(MARGIN_FAILURES),
                "toward": self.toward.report(path), "away": self.away.report(path),
                "evaluations": self.evaluations, "compute_s": round(self.compute_s, 3),
            },
        }


@dataclass(slots=True)
class _Failures:
    items: list[Failure] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, kind: str, where: Where, message: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.counts[kind] <= MAX_LINES_PER_KIND:
            self.items.append(Failure(kind, where, message))


class _Touches:
    """Which strings a segment's samples press (force > 0), as a histogram of the 16 masks of
    pressed strings: per mask, the samples and the first one. Enough to answer, once the segment's
    allowed strings are known, how long and where it first pressed another."""

    __slots__ = ("counts", "first_k")

    def __init__(self) -> None:
        self.counts = np.zeros(16, dtype=np.int64)
        self.first_k = np.full(16, -1, dtype=np.int64)

    def add(self, k0: int, mask: NDArray[np.int64]) -> None:
        self.counts += np.bincount(mask, minlength=16)
        values, first = np.unique(mask, return_index=True)
        new = self.first_k[values] < 0
        self.first_k[values[new]] = k0 + first[new]

    def other(self, allowed: int) -> tuple[int, int, int]:
        """(samples pressing a string not in `allowed` (bits), the first such sample (-1: none), its mask)."""
        bad = [m for m in range(16) if self.counts[m] and m & ~allowed]
        if not bad:
            return 0, -1, 0
        m = min(bad, key=lambda b: self.first_k[b])
        return int(self.counts[bad].sum()), int(self.first_k[m]), m

    def union(self) -> int:
        return int(np.bitwise_or.reduce(np.flatnonzero(self.counts)))


def _percent(fraction: float) -> str:
    return f"{fraction * 100:.0f} %"


def _lowest_string(bits: int) -> str:
    return STRING_NAMES[(bits & -bits).bit_length() - 1]


@dataclass(frozen=True, slots=True)
class _Heard:
    """What verify keeps of `compiler.sounding.SoundingSamples` for a chunk: (n, 4), columns A..C."""

    force_n: NDArray[np.float64]
    bow_speed_m_s: NDArray[np.float64]
    sounding_point_m: NDArray[np.float64]
    deflected_gap_m: NDArray[np.float64]
    pressed: NDArray[np.bool_]
    in_window: NDArray[np.bool_]
    sounding: NDArray[np.bool_]

    @classmethod
    def of(cls, bow: BowModel, contact: ContactModel, T_base_tcp: NDArray[np.float64], dt_s: float,
           T_before: NDArray[np.float64] | None) -> _Heard:
        """sounding_samples, SOUNDING_BATCH samples at a time (T_before: the pose before the first)."""
        parts = []
        for i in range(0, len(T_base_tcp), SOUNDING_BATCH):
            before = T_before if i == 0 else T_base_tcp[i - 1:i]
            snd = sounding_samples(bow, contact, T_base_tcp[i:i + SOUNDING_BATCH], dt_s, T_before=before)
            parts.append([getattr(snd, f) for f in cls.__slots__])
        return cls(*(np.concatenate(col) for col in zip(*parts)))


class _Why(IntEnum):
    """Why a sample of a note is silent: the first that applies, in this order."""

    AIR = 0  # the hair does not press the note's string
    OTHER = 1  # it presses another string too
    HIGH = 2  # above the string's force window
    LOW = 3  # below it
    SLOW = 4  # slower than contact.min_bow_speed_m_s


class _Sound:
    """One note's sound, accumulated a chunk at a time: counts, sums and extremes, and the forces
    and speeds of the samples pressing its string (for the medians: one note's worth, dropped when
    the note is summed up), so memory stays flat in the program's length."""

    __slots__ = ("strings", "string", "samples", "pressed", "sounding", "string_sounding", "first_k", "last_k",
                 "point_sum_m", "force_n", "speed_m_s", "why", "air_gap_sum_m", "air_string", "high_n", "low_n",
                 "others", "rolled_from", "ring_end_k")

    def __init__(self, strings: tuple[int, ...], rolled_from: int | None = None, ring_end_k: int = -1) -> None:
        """strings: the note's (0 A .. 3 C), two for a double stop; the first takes the bow's figures.
        rolled_from: the string a rolled note leaves, which may still ring (pressed) before sample
        ring_end_k (the onset plus crossing.double_stop_tolerance_s): the note starts (first_k) where
        its own string sounds there, as a cellist hears the new note while the old one dies away."""
        self.strings = strings
        self.string = strings[0]
        self.rolled_from = rolled_from
        self.ring_end_k = ring_end_k
        self.samples = self.pressed = self.sounding = 0
        self.string_sounding = np.zeros(len(strings), dtype=np.int64)
        self.air_string = np.zeros(4, dtype=np.int64)  # silent samples with each of its strings in the air
        self.first_k = self.last_k = -1
        self.point_sum_m = 0.0
        self.force_n: list[NDArray[np.float64]] = []
        self.speed_m_s: list[NDArray[np.float64]] = []
        self.why = np.zeros(len(_Why), dtype=np.int64)
        self.air_gap_sum_m = 0.0
        self.high_n, self.low_n = 0.0, np.inf
        self.others = np.zeros(4, dtype=np.int64)  # silent samples pressing each other string too

    def add(self, k0: int, snd: _Heard, a: int, b: int, window_n: NDArray[np.float64], min_speed_m_s: float) -> None:
        """Samples a..b of a chunk (k0: the first one's index in the program); window_n (4, 2)."""
        j, js = self.string, list(self.strings)
        f = snd.force_n[a:b, j]
        v = np.abs(snd.bow_speed_m_s[a:b, j])
        if len(js) == 1:
            each = snd.sounding[a:b, js]
        else:
            each = sounding_together(snd.pressed[a:b], snd.in_window[a:b], snd.bow_speed_m_s[a:b], js, min_speed_m_s)
        on = each.all(axis=1)
        self.string_sounding += each.sum(axis=0)
        pressed = snd.pressed[a:b, js]
        own = pressed.all(axis=1)
        f_all = snd.force_n[a:b, js]
        self.samples += b - a
        self.pressed += int(own.sum())
        self.force_n.append(f[own])
        self.speed_m_s.append(v[own])
        hits = np.flatnonzero(on)
        if self.first_k < 0 and self.rolled_from is not None and k0 < self.ring_end_k:
            rings = self._rings(snd, a, min(b, a + self.ring_end_k - k0), min_speed_m_s)
            if len(rings):
                self.first_k = k0 + int(rings[0])
        if len(hits):
            if self.first_k < 0:
                self.first_k = k0 + int(hits[0])
            self.last_k = k0 + int(hits[-1])
            self.sounding += len(hits)
            self.point_sum_m += float(snd.sounding_point_m[a:b, j][on].sum())
        silent = ~on
        if not silent.any():
            return
        other = np.delete(snd.pressed[a:b], js, axis=1).any(axis=1)
        lo_n, hi_n = window_n[js, 0], window_n[js, 1]
        above, below = (f_all > hi_n).any(axis=1), (f_all < lo_n).any(axis=1)
        why = np.select([~own, other, above, below],
                        [_Why.AIR, _Why.OTHER, _Why.HIGH, _Why.LOW], _Why.SLOW)[silent]
        self.why += np.bincount(why, minlength=len(_Why))
        air = silent & ~own
        gaps = snd.deflected_gap_m[a:b, js]
        self.air_string[js] += (air[:, None] & ~pressed).sum(axis=0)
        self.air_gap_sum_m += float(np.where(pressed, -np.inf, gaps).max(axis=1)[air].sum())
        high, low = silent & own & ~other & above, silent & own & ~other & below
        if high.any():
            self.high_n = max(self.high_n, float(f_all[high].max()))
        if low.any():
            self.low_n = min(self.low_n, float(f_all[low].min()))
        self.others += snd.pressed[a:b][silent & own & other].sum(axis=0)

    def _rings(self, snd: _Heard, a: int, b: int, min_speed_m_s: float) -> NDArray[np.int64]:
        """Samples a..b (chunk indices, relative to a) where the note's strings sound as they would
        alone (pressed in their windows, the hair sliding at least min_speed_m_s) and nothing else
        is pressed but the string the roll left."""
        js = list(self.strings)
        others = np.ones(4, dtype=bool)
        others[js + [self.rolled_from]] = False
        own = (snd.in_window[a:b, js] & (np.abs(snd.bow_speed_m_s[a:b, js]) >= min_speed_m_s)).all(axis=1)
        return np.flatnonzero(own & ~snd.pressed[a:b][:, others].any(axis=1))

    def reason(self, duration_s: float, dt_s: float, window_n: NDArray[np.float64], min_speed_m_s: float) -> str:
        """The dominant reason of the silent samples, with its figure: "hair 2.1 mm above D for 40 % of the note"."""
        if not self.why.any():
            return ""
        why = _Why(int(np.argmax(self.why)))
        share = f"for {_percent(self.why[why] * dt_s / duration_s)} of the note"
        s = "+".join(STRING_NAMES[j] for j in self.strings)
        if why is _Why.AIR:
            s = STRING_NAMES[int(np.argmax(self.air_string))]
            gap_mm = self.air_gap_sum_m / self.why[why] * 1000
            return f"hair {gap_mm:.1f} mm above {s} {share}" if gap_mm >= 0.95 else \
                f"hair {gap_mm:.2f} mm above {s} {share}"
        if why is _Why.OTHER:
            others = self.others.copy()
            others[list(self.strings)] = 0
            return f"touches {STRING_NAMES[int(np.argmax(others))]} too {share}"
        if why is _Why.HIGH:
            return f"force {self.high_n:.1f} N above {s}'s window ({window_n[self.string, 1]:g} N) {share}"
        if why is _Why.LOW:
            return f"force {self.low_n:.2g} N below {s}'s window ({window_n[self.string, 0]:g} N) {share}"
        return f"bow slower than {min_speed_m_s:g} m/s {share}"


@dataclass(slots=True)
class _Open:
    """The segment being replayed, with its running figures."""

    k0: int
    k1: int
    code: int
    note: int
    touches: _Touches = field(default_factory=_Touches)
    sound: _Sound | None = None  # a note's
    lift_m: float = -np.inf  # crossing: max over samples of the nearest string's distance
    min_d_m: NDArray[np.float64] = field(default_factory=lambda: np.full(4, np.inf))
    passing_m: float = np.inf  # crossing: nearest string in between while off both ends
    closest_m: float = np.inf  # crossing: nearest string while off both ends
    lands: tuple[str, ...] = ()  # the strings a note plays, or a crossing lands on (double stops: two)
    ends: tuple[int, ...] = ()  # crossing: the strings it leaves and lands on (0 A .. 3 C), double stops' too
    near_ends: bool = False  # crossing: the hair has been within CROSSING_CLEARANCE_M of them
    masks: list[NDArray[np.int64]] = field(default_factory=list)  # a note's pressed strings per sample
    rolled_from: int | None = None  # a note straight after one on an adjacent string: that string

    @property
    def string(self) -> str | None:
        """The string a note plays, or a crossing lands on (the strings rests may touch)."""
        if self.code in NOTE_START_CODES:
            return NOTE_START_CODES[self.code]
        return CROSSING_CODES[self.code][1] if self.code in CROSSING_CODES else None

    def segment(self) -> Segment:
        return Segment(self.k0, self.k1, self.code, self.note)


@dataclass(slots=True)
class _Run:
    """Running state of one verify: what has been measured so far."""

    fails: _Failures = field(default_factory=_Failures)
    open: _Open | None = None
    last_regs: tuple[int, int] | None = None  # (event, note) of the previous sample
    last_strings: tuple[str, ...] = ()  # what the last note or crossing played or landed on
    pending_idle: list[tuple[_Open, str | None]] = field(default_factory=list)
    last_note: _Open | None = None  # the note closed last, if nothing but its END flag followed it
    last_k1: int = -1  # where the segment closed last ends
    pending_note: _Open | None = None  # a note whose strings are judged once the next segment is known
    segments: list[Segment] = field(default_factory=list)
    onsets: dict[int, float] = field(default_factory=dict)
    ends: dict[int, float] = field(default_factory=dict)
    notes: dict[int, NoteSound] = field(default_factory=dict)
    T_last: NDArray[np.float64] | None = None  # the previous chunk's last TCP pose (bow speed across chunks)
    crossings: list[Crossing] = field(default_factory=list)
    wrong_s: float = 0.0
    events: list[dict[str, Any]] = field(default_factory=list)
    extra_events: int = 0
    open_event: dict[tuple[str, str], tuple[int, dict[str, Any]]] = field(default_factory=dict)
    checks: int = 0
    over: dict[str, bool] = field(default_factory=dict)  # per limit kind: was the previous sample over it
    max_qd: float = 0.0
    max_qdd: float = 0.0
    max_tcp: float = 0.0
    q_violations: int = 0
    samples: int = 0


def shifted_cello(rig_dict: Mapping[str, Any], offset_m: Sequence[float]) -> dict[str, Any]:
    """A copy of the rig with its cello moved by offset_m (3,) in the base frame: the strings, the
    body, the endpin and the stand (what a misplaced instrument takes with it); the robot, its
    taught waypoints, the pedestal and the floor stay."""
    d = np.asarray(offset_m, dtype=float)
    rig = copy.deepcopy(dict(rig_dict))
    cello = rig.get("cello")
    if not isinstance(cello, dict) or not d.any():
        return rig

    def moved(p: Any) -> list[float]:
        return (np.asarray(p, dtype=float) + d).tolist()

    for string in cello.get("strings", {}).values():
        for key in ("bridge_m", "nut_m", "bowing_point_m"):
            if key in string:
                string[key] = moved(string[key])
    if "T_base_cello" in cello:
        T = np.array(cello["T_base_cello"], dtype=float)
        T[:3, 3] += d
        cello["T_base_cello"] = T.tolist()
    if "endpin_base_m" in cello:
        cello["endpin_base_m"] = moved(cello["endpin_base_m"])
    stand = cello.get("stand_base_m")
    if isinstance(stand, dict):
        for key in ("foot", "top"):
            if key in stand:
                stand[key] = moved(stand[key])
    return rig


class Verifier:
    """Everything verify needs for one rig, built once (scene, models, limits); cello_offset_m (3,):
    the cello moved that far in the base frame (`shifted_cello`)."""

    def __init__(self, rig_dict: Mapping[str, Any], rig_path: str = "<rig>",
                 cello_offset_m: Sequence[float] = (0.0, 0.0, 0.0)):
        self.rig_path = rig_path
        self.cello_offset_m = np.array(cello_offset_m, dtype=float)
        self.rig_dict = shifted_cello(rig_dict, self.cello_offset_m)
        self.rig: Rig = rig_from_dict(self.rig_dict, path=rig_path)
        self.model = UR5eModel.from_rig_dict(self.rig_dict)
        self.geometry = CelloGeometry.from_rig_dict(self.rig_dict)
        self.bow = BowModel.from_geometry(self.geometry)
        self.contact = ContactModel.from_rig_dict(self.rig_dict)
        self.scene_xml = scene_xml(self.rig_dict)
        self.mj_model = mujoco.MjModel.from_xml_string(self.scene_xml)
        self.checker = CollisionChecker(self.mj_model, pose_to_matrix(self.rig.tool.tcp_pose))

    def shifted(self, offset_m: Sequence[float]) -> Verifier:
        """The same rig with the cello moved a further offset_m (3,) [m] in the base frame."""
        moved = Verifier(self.rig_dict, self.rig_path, offset_m)
        moved.cello_offset_m = self.cello_offset_m + moved.cello_offset_m
        return moved

    @property
    def contact_normal_base(self) -> NDArray[np.float64]:
        """The strings' mean seated contact normal (3,), unit, from the hair into the instrument:
        a cello moved along it moves away from the bow."""
        c = self.bow.seated_normal_base.mean(axis=0)
        return c / np.linalg.norm(c)

    def header(self, text: str, path: str) -> ScriptHeader:
        """The script's header, ScriptError unless it is a cellocc script for this rig."""
        header = parse_header(text, path)
        if header.fields.get("target") not in (None, self.rig.name):
            raise ScriptError(f"the script was compiled for target {header.fields['target']!r}, "
                              f"not {self.rig.name!r}; pass --target", path=path)
        return header

    def verify(self, text: str, path: str, sinks: Iterable[ChunkSink] = (),
               chunk_samples: int = CHUNK_SAMPLES) -> VerifyResult:
        """Replay and check `text`; ScriptError if it is not a cellocc script for this rig or cannot run.
        Each chunk of `chunk_samples` goes to every sink after it is measured."""
        t_start = time.perf_counter()
        header = self.header(text, path)
        run = self._replay(text, path, header, chunk_samples)
        return self._measure(text, header, run.chunks(), lambda: run.error, sinks, t_start,
                             time.perf_counter() - t_start)

    def calibration_margin(self, text: str, path: str, sinks: Iterable[ChunkSink] = (),
                           chunk_samples: int = CHUNK_SAMPLES) -> tuple[VerifyResult, CalibrationMargin]:
        """`verify` (with its sinks), and how far [mm] the cello may move along the strings' mean
        contact normal, toward the bow and away from it, before a note stops sounding, a string is
        pressed that should not be or something collides (MARGIN_FAILURES): bisected to
        MARGIN_RESOLUTION_MM within MARGIN_SEARCH_MM, taking pass/fail as monotonic in the shift.

        The motion does not depend on the cello: the script is replayed once and its samples kept
        (about 220 bytes per 2 ms sample: 6.6 MB a minute), then measured against each shifted cello.
        """
        t_start = time.perf_counter()
        header = self.header(text, path)
        run = self._replay(text, path, header, chunk_samples)
        kept: list[Trace] = []

        def keep() -> Iterator[Trace]:
            for chunk in run.chunks():
                kept.append(chunk)
                yield chunk

        result = self._measure(text, header, keep(), lambda: run.error, sinks, t_start, time.perf_counter() - t_start)
        normal = self.contact_normal_base
        evaluations = 0

        def first_failure(shift_mm: float) -> Failure | None:
            nonlocal evaluations
            evaluations += 1
            moved = self.shifted(shift_mm / 1000.0 * normal)
            r = moved._measure(text, header, iter(kept), lambda: run.error, (), time.perf_counter())
            return next((f for f in r.failures if f.kind in MARGIN_FAILURES), None)

        base = next((f for f in result.failures if f.kind in MARGIN_FAILURES), None)
        sides: list[MarginSide] = []
        for sign in (-1.0, 1.0):  # toward the bow: against the normal
            if base is not None:
                sides.append(MarginSide(0.0, 0.0, base))
                continue
            lo, hi = 0.0, MARGIN_SEARCH_MM
            beyond = first_failure(sign * hi)
            if beyond is None:
                sides.append(MarginSide(hi, None, None))
                continue
            while hi - lo > MARGIN_RESOLUTION_MM:
                mid = (lo + hi) / 2.0
                fail = first_failure(sign * mid)
                if fail is None:
                    lo = mid
                else:
                    hi, beyond = mid, fail
            sides.append(MarginSide(lo, hi, beyond))
        margin = CalibrationMargin(sides[0], sides[1], tuple(float(x) for x in normal), evaluations,
                                   time.perf_counter() - t_start)
        report = {**result.report, **margin.report(Path(path).name)}
        return VerifyResult(report, result.failures, result.measurements, result.header), margin

    def _replay(self, text: str, path: str, header: ScriptHeader, chunk_samples: int) -> Replay:
        lim = self.rig.limits
        return Replay(text, path, header, self.model, self.rig.safe_joints_rad, lim.control_period_s,
                      self.rig.tool.payload_kg, self.rig.tool.payload_cog_m, chunk_samples,
                      SpeedControlModel.of_rig(self.rig))

    def _measure(self, text: str, header: ScriptHeader, chunks: Iterator[Trace],
                 error: Callable[[], URScriptRuntimeError | None], sinks: Iterable[ChunkSink],
                 t_start: float, t_parse: float = 0.0) -> VerifyResult:
        """Measure the replay's chunks (the time spent producing them, and t_parse [s] parsing the
        script, is the replay's), then check and report; `error()`: the runtime error once every
        chunk is out."""
        st = _Run()
        planned = _planned_onsets(header)
        t_replay = t_parse
        t_mark = time.perf_counter()
        # the last chunk's first sample and note registers (for a runtime error's note): not the chunk
        # itself, which would stay alive beside the next one while the replay builds it
        last: tuple[int, NDArray[np.int64]] | None = None
        for chunk in chunks:
            t_replay += time.perf_counter() - t_mark
            self._chunk(st, chunk, header, sinks)
            last = (chunk.k0, chunk.note_index)
            del chunk
            t_mark = time.perf_counter()
        t_replay += time.perf_counter() - t_mark
        meas = self._finish(st, error(), last, header, planned)
        if not hash_matches(text, header):
            st.fails.add("provenance", Where(), f"{HASH_KEY} does not match the script's header and body: "
                         "edited since cellocc wrote it")
        t_end = time.perf_counter()
        report = self._report(header, meas, st.fails, planned, t_end - t_start)
        report["compute_breakdown_s"] = {"replay": round(t_replay, 4), "checks": round(t_end - t_start - t_replay, 4)}
        ordered = sorted(st.fails.items, key=lambda f: -np.inf if f.where.time_s is None else f.where.time_s)
        return VerifyResult(report, tuple(ordered), meas, header)

    # -- measuring, a chunk at a time -------------------------------------------
    def _where(self, header: ScriptHeader, note: int, t_program_s: float) -> Where:
        t_score = t_program_s - header.program_start_s
        row = _row(header, note)
        if row is None:
            return Where(time_s=t_score)
        return Where(note=row.index, bar=row.bar, beat=row.beat, time_s=t_score)

    def _chunk(self, st: _Run, tr: Trace, header: ScriptHeader, sinks: Iterable[ChunkSink]) -> None:
        g = self.geometry
        frames = dh_frames(tr.q_rad)
        T = frames[5] @ self.model.T_flange_tcp  # = model.fk_batch(q), sharing the chain with the collision bound
        D = g.hair_string_distances(T)
        S = g.stick_string_distances(T)
        snd = _Heard.of(self.bow, self.contact, T, tr.period_s, st.T_last)
        st.T_last = T[-1:].copy()
        mask = snd.pressed @ _BITS
        ev, note = tr.event, tr.note_index
        change = np.r_[True, (ev[1:] != ev[:-1]) | (note[1:] != note[:-1])]
        starts = np.flatnonzero(change).tolist()
        ends = starts[1:] + [tr.n]
        for a, b in zip(starts, ends):
            code, idx = int(ev[a]), int(note[a])
            k = tr.k0 + a
            if a == 0 and st.last_regs == (code, idx):
                pass  # the run goes on from the previous chunk
            elif code == BOW_CHANGE_CODE and st.open is not None and st.open.code in NOTE_START_CODES:
                pass  # a bow change continues the note before it
            else:
                self._close(st, header)
                self._open(st, _Open(k, k, code, idx), header)
            self._extend(st.open, k, D[a:b], mask[a:b], snd, a, b)
        st.last_regs = (int(ev[-1]), int(note[-1]))
        self._collisions(st, tr, frames, S)
        self._limits(st, tr, header)
        st.samples = tr.k0 + tr.n
        for sink in sinks:
            sink(tr, T, D)

    def _open(self, st: _Run, seg: _Open, header: ScriptHeader) -> None:
        st.open = seg
        dt = self.rig.limits.control_period_s
        prev = st.last_note
        if seg.code in NOTE_START_CODES and prev is not None and st.last_k1 == seg.k0:
            k, j = STRING_NAMES.index(prev.string), STRING_NAMES.index(NOTE_START_CODES[seg.code])
            if abs(k - j) == 1:  # no lift between: the bow rolled across
                seg.rolled_from = k
        if st.pending_note is not None and not (seg.code in NOTE_END_CODES and seg.note == st.pending_note.note):
            self._strings(st, st.pending_note, seg if seg.rolled_from is not None else None, header)
        if seg.string is not None:
            row, before = _row(header, seg.note), _row(header, seg.note - 1)
            seg.lands = tuple(dict.fromkeys(
                ((seg.string,) if seg.code in CROSSING_CODES or row is None or row.string != seg.string else ())
                + (row.strings if row is not None else ())))
            if seg.code in CROSSING_CODES:
                names = CROSSING_CODES[seg.code] + seg.lands + (before.strings if before is not None else ())
                seg.ends = tuple(sorted({STRING_NAMES.index(x) for x in names}))
            for idle, before_strings in st.pending_idle:
                self._idle(st, idle, before_strings, seg.lands, header)
            st.pending_idle.clear()
        if seg.code in NOTE_START_CODES:
            row = _row(header, seg.note)
            strings = row.strings if row is not None and row.string == seg.string else (seg.string,)
            window = int(round(self.rig.crossing.double_stop_tolerance_s / dt))  # as _strings allows it
            seg.sound = _Sound(tuple(STRING_NAMES.index(x) for x in strings), seg.rolled_from, seg.k0 + window)
            if row is None:
                st.fails.add("table", self._where(header, seg.note, seg.k0 * dt),
                             f"note index {seg.note} announced but not in the note table")
            elif row.string != seg.string:
                st.fails.add("table", self._where(header, seg.note, seg.k0 * dt),
                             f"event says {seg.string} but the note table says {row.string}")

    def _extend(self, seg: _Open, k0: int, D: NDArray[np.float64], mask: NDArray[np.int64],
                snd: _Heard, a: int, b: int) -> None:
        """Samples a..b of the chunk (D, mask: those samples'; snd: the chunk's) go on `seg` from k0."""
        seg.k1 = k0 + len(D)
        seg.touches.add(k0, mask)
        if seg.sound is not None:
            seg.masks.append(mask)
            seg.sound.add(k0, snd, a, b, self.contact.force_window_n, self.contact.min_bow_speed_m_s)
        elif seg.code in CROSSING_CODES:
            ends = list(seg.ends)
            nearest = D.min(axis=1)
            seg.lift_m = max(seg.lift_m, float(nearest.max()))
            seg.min_d_m = np.minimum(seg.min_d_m, D.min(axis=0))
            # a seated bow is a few millimetres from its neighbours: the strings in between must be
            # clear while the hair is off the strings it leaves and the ones it lands on
            # (the capsule distance is unsigned beyond the radii: a double stop pressed 7-8 mm deep reads as
            # clear until the hair rises through the strings; it is off them once it was near them first)
            off = (D[:, ends] >= CROSSING_CLEARANCE_M).all(axis=1)
            off &= seg.near_ends | np.maximum.accumulate(~off)
            seg.near_ends = seg.near_ends or bool((~off).any())
            if off.any():
                seg.closest_m = min(seg.closest_m, float(nearest[off].min()))
                between = [j for j in range(min(ends) + 1, max(ends)) if j not in ends]
                if between:
                    seg.passing_m = min(seg.passing_m, float(D[off][:, between].min()))

    def _close(self, st: _Run, header: ScriptHeader) -> None:
        seg = st.open
        if seg is None:
            return
        st.open = None
        st.segments.append(seg.segment())
        if seg.code in NOTE_START_CODES:
            st.last_note = seg
        elif not (seg.code in NOTE_END_CODES and st.last_note is not None and seg.note == st.last_note.note):
            st.last_note = None  # a lift, a rest, another event: not a roll
        st.last_k1 = seg.k1
        if seg.code in NOTE_START_CODES:
            self._note(st, seg, header)
        elif seg.code in CROSSING_CODES:
            self._crossing(st, seg, header)
        else:
            st.pending_idle.append((seg, st.last_strings))
        if seg.string is not None:
            st.last_strings = seg.lands

    def _note(self, st: _Run, seg: _Open, header: ScriptHeader) -> None:
        """One note's segment: how it sounded (`NoteSound`), and seconds on another string."""
        row = _row(header, seg.note)
        if row is None:
            return
        dt = self.rig.limits.control_period_s
        t0 = header.program_start_s
        st.onsets.setdefault(seg.note, seg.k0 * dt - t0)
        st.ends[seg.note] = seg.k1 * dt - t0
        st.pending_note = seg  # its strings: once the next segment shows whether the bow rolls on
        sound = self._sound(seg.sound, row, header)
        before = st.notes.get(seg.note)
        st.notes[seg.note] = sound if before is None else _merged(before, sound, row.duration_s)

    def _strings(self, st: _Run, seg: _Open, after: _Open | None, header: ScriptHeader) -> None:
        """A note's touches of another string: wrong, but for the double stop of a roll (no lift between
        notes on adjacent strings), the string left pressed at most crossing.double_stop_tolerance_s
        after the onset and the next one at most that long before the next onset (`after`: that note's
        segment, or None). Those samples are silent (they count against the sounding fraction)."""
        st.pending_note = None
        row = _row(header, seg.note)
        dt = self.rig.limits.control_period_s
        allowed = sum(1 << j for j in seg.sound.strings)  # a double stop's two
        masks = np.concatenate(seg.masks) if seg.masks else np.zeros(0, dtype=np.int64)
        window = int(round(self.rig.crossing.double_stop_tolerance_s / dt))
        bad = (masks & ~allowed) != 0
        if seg.rolled_from is not None:
            head = np.arange(len(masks)) < window
            bad &= ~(head & ((masks & ~(allowed | (1 << seg.rolled_from))) == 0))
        if after is not None:
            nxt = STRING_NAMES.index(after.string)
            tail = seg.k0 + np.arange(len(masks)) >= after.k0 - window
            bad &= ~(tail & ((masks & ~(allowed | (1 << nxt))) == 0))
        wrong = int(bad.sum())
        if wrong:
            k = int(np.flatnonzero(bad)[0])
            st.fails.add("wrong_string", self._where(header, seg.note, (seg.k0 + k) * dt),
                         f"bow on {_lowest_string(int(masks[k]) & ~allowed)} while note wants {'+'.join(row.strings)}")
        st.wrong_s += wrong * dt
        seg.masks = []

    def _sound(self, acc: _Sound, row: NoteRow, header: ScriptHeader) -> NoteSound:
        """A note's accumulated sound, summed up (its per-sample forces and speeds are dropped)."""
        dt, t0 = self.rig.limits.control_period_s, header.program_start_s
        window = self.contact.force_window_n
        force = np.concatenate(acc.force_n) if acc.force_n else np.zeros(0)
        speed = np.concatenate(acc.speed_m_s) if acc.speed_m_s else np.zeros(0)
        return NoteSound(
            index=row.index, strings=tuple(STRING_NAMES[j] for j in acc.strings),
            string_sounding_s=tuple(float(x) * dt for x in acc.string_sounding), sounding_s=acc.sounding * dt,
            sounding_fraction=acc.sounding * dt / row.duration_s,
            contact_fraction=acc.pressed / max(acc.samples, 1),
            first_sounding_s=None if acc.first_k < 0 else acc.first_k * dt - t0,
            last_sounding_s=None if acc.last_k < 0 else acc.last_k * dt - t0,
            force_n=Spread.of(force), bow_speed_m_s=Spread.of(speed),
            sounding_point_m=acc.point_sum_m / acc.sounding if acc.sounding else None,
            why_silent=_why_silent(acc, row.duration_s, dt, window, self.contact.min_bow_speed_m_s))

    def _crossing(self, st: _Run, seg: _Open, header: ScriptHeader) -> None:
        """One crossing: its lift, its pass over strings in between, touches of a string that is
        neither its start nor its target."""
        dt = self.rig.limits.control_period_s
        a, b = CROSSING_CODES[seg.code]
        between = [j for j in range(min(seg.ends) + 1, max(seg.ends)) if j not in seg.ends]
        where = self._where(header, seg.note, seg.k0 * dt)
        need = f"needs {CROSSING_CLEARANCE_M * 1000:.0f} mm"
        if seg.lift_m < CROSSING_CLEARANCE_M:
            st.fails.add("crossing", where,
                         f"crossing {a}->{b} lifts the hair only {seg.lift_m * 1000:.1f} mm clear of the strings ({need})")
        if seg.passing_m < CROSSING_CLEARANCE_M:
            j = between[int(np.argmin(seg.min_d_m[between]))]
            st.fails.add("crossing", where,
                         f"crossing {a}->{b} passes {seg.passing_m * 1000:.1f} mm from {STRING_NAMES[j]} ({need})")
        ends = sum(1 << j for j in seg.ends)
        wrong, _, _ = seg.touches.other(ends)
        st.wrong_s += wrong * dt
        other = seg.touches.union() & ~ends & ~sum(1 << j for j in between)  # in between: reported as a pass
        if other:
            st.fails.add("wrong_string", where, f"crossing {a}->{b} touches {_lowest_string(other)}")
        clearance = seg.closest_m if np.isfinite(seg.closest_m) else seg.lift_m
        st.crossings.append(Crossing(seg.segment(), seg.lift_m, clearance))

    def _idle(self, st: _Run, seg: _Open, before: tuple[str, ...], after: tuple[str, ...], header: ScriptHeader) -> None:
        """Rests, approach and retreat may touch only the strings of the notes either side."""
        allowed = sum(1 << STRING_NAMES.index(s) for s in set(before) | set(after))
        wrong, k, m = seg.touches.other(allowed)
        dt = self.rig.limits.control_period_s
        st.wrong_s += wrong * dt
        if wrong:
            what = header.event(seg.code)
            st.fails.add("wrong_string", self._where(header, seg.note, k * dt),
                         f"{what.label if what else f'event {seg.code}'} touches {_lowest_string(m & ~allowed)}")

    def _collisions(self, st: _Run, tr: Trace, frames: NDArray[np.float64], S: NDArray[np.float64]) -> None:
        """Unwanted contacts as events (a pair touching over consecutive samples counts once).

        Each chunk's scan starts with a check at its first sample, so every sample is covered."""
        scan = self.checker.scan(tr.q_rad, frames)
        st.checks += scan.checks
        hits = [(c.k, c.what1, c.what2, c.depth_m) for c in scan.contacts]
        for k in np.flatnonzero((S < 0).any(axis=1)).tolist():
            j = int(np.argmin(S[k]))
            hits.append((k, "stick", f"string_{STRING_NAMES[j]}", float(-S[k, j])))
        hits.sort()
        # A pair touching again within 50 ms continues the same contact event.
        gap_ticks = max(1, int(0.05 / tr.period_s))
        for k, a, b, depth in hits:
            kg = tr.k0 + k
            prev = st.open_event.get((a, b))
            if prev is not None and kg - prev[0] <= gap_ticks:
                prev[1]["depth_m"] = max(prev[1]["depth_m"], round(depth, 6))
                st.open_event[(a, b)] = (kg, prev[1])
                continue
            ev = {"time_s": float(tr.time_s[k]), "note": int(tr.note_index[k]), "body1": a, "body2": b,
                  "depth_m": round(depth, 6)}
            if len(st.events) < MAX_KEPT_COLLISIONS:
                st.events.append(ev)
            else:
                st.extra_events += 1
            st.open_event[(a, b)] = (kg, ev)

    def _limits(self, st: _Run, tr: Trace, header: ScriptHeader) -> None:
        """Joint positions, speeds, accelerations and TCP speed against the rig's `robot:` limits."""
        lim = self.rig.limits
        q, qd, qdd = tr.q_rad, np.abs(tr.qd_rad_s), np.abs(tr.qdd_rad_s2)
        over_q = np.maximum(lim.joint_position_min_rad - q, q - lim.joint_position_max_rad)
        bound_q = np.where(q < lim.joint_position_min_rad, lim.joint_position_min_rad, lim.joint_position_max_rad)
        v_tcp = np.linalg.norm(tr.tcp_speed[:, :3], axis=1)
        st.max_qd = max(st.max_qd, float(qd.max()))
        st.max_qdd = max(st.max_qdd, float(qdd.max()))
        st.max_tcp = max(st.max_tcp, float(v_tcp.max()))
        st.q_violations += int((over_q > 0).any(axis=1).sum())
        per_joint = (
            ("joint_limit", over_q, q, bound_q, "joint {j} at {v:.3f} rad, beyond its limit {m:.3f} rad"),
            ("joint_speed", qd - lim.joint_speed_max_rad_s * LIMIT_SLACK, qd,
             np.broadcast_to(lim.joint_speed_max_rad_s, qd.shape), "joint {j} at {v:.2f} rad/s exceeds {m:.2f} rad/s"),
            ("joint_accel", qdd - lim.joint_accel_max_rad_s2 * LIMIT_SLACK, qdd,
             np.broadcast_to(lim.joint_accel_max_rad_s2, qdd.shape), "joint {j} at {v:.1f} rad/s^2 exceeds {m:.1f} rad/s^2"),
        )
        for kind, excess, value, limit, fmt in per_joint:
            over = (excess > 0).any(axis=1)
            for k in _first_of_runs(np.flatnonzero(over), st.over.get(kind, False)):
                j = int(np.argmax(excess[k]))
                st.fails.add(kind, self._where(header, int(tr.note_index[k]), tr.time_s[k]),
                             fmt.format(j=JOINT_NAMES[j], v=value[k, j], m=limit[k, j]))
            st.over[kind] = bool(over[-1])
        over = v_tcp > lim.tcp_speed_max_m_s * LIMIT_SLACK
        for k in _first_of_runs(np.flatnonzero(over), st.over.get("tcp_speed", False)):
            st.fails.add("tcp_speed", self._where(header, int(tr.note_index[k]), tr.time_s[k]),
                         f"TCP at {v_tcp[k]:.2f} m/s exceeds {lim.tcp_speed_max_m_s:.2f} m/s")
        st.over["tcp_speed"] = bool(over[-1])

    def _finish(self, st: _Run, error: URScriptRuntimeError | None, last: tuple[int, NDArray[np.int64]] | None,
                header: ScriptHeader, planned: dict[int, float]) -> Measurements:
        """Close the last segment, then the per-note checks, the contact events and the runtime error
        (last: the last chunk's k0 and note registers)."""
        self._close(st, header)
        if st.pending_note is not None:
            self._strings(st, st.pending_note, None, header)
        for idle, before in st.pending_idle:
            self._idle(st, idle, before, (), header)
        fails, dt = st.fails, self.rig.limits.control_period_s
        if error is not None and last is not None:
            k0, notes = last
            k = min(max(int(round(error.time_s / dt)), k0), k0 + len(notes) - 1)
            fails.add("runtime", self._where(header, int(notes[k - k0]), error.time_s),
                      f"the program stops: {error.one_line()}")
        need = self.rig.bowing.min_sounding_fraction
        for row in header.notes:
            if row.index not in st.onsets:
                if error is None:
                    fails.add("missing", Where(row.index, row.bar, row.beat, row.onset_s),
                              "the note never starts (no note-start event for it)")
                continue
            onset = st.onsets[row.index]
            err = onset - planned.get(row.index, row.onset_s)
            if abs(err) > ONSET_TOLERANCE_S:
                fails.add("onset", Where(row.index, row.bar, row.beat, onset),
                          f"note starts {abs(err) * 1000:.0f} ms {'late' if err > 0 else 'early'} "
                          f"(tolerance {ONSET_TOLERANCE_S * 1000:.0f} ms)")
            sound = st.notes.get(row.index)
            if sound is not None and sound.sounding_fraction < need:
                fails.add("sounding", Where(row.index, row.bar, row.beat, onset),
                          f"note sounds {sound.sounding_fraction * 100:.1f} % of its written length (needs {_percent(need)})"
                          + (f": {sound.why_silent}" if sound.why_silent else ""))
        for ev in st.events:
            where = self._where(header, ev["note"], ev["time_s"])
            ev["time_s"] = round(ev["time_s"] - header.program_start_s, 4)
            ev["note"] = where.note
            fails.add("collision", where, f"{ev['body1']} touches {ev['body2']} ({ev['depth_m'] * 1000:.1f} mm deep)")
        if st.extra_events:
            fails.counts["collision"] = fails.counts.get("collision", 0) + st.extra_events
        return Measurements(
            samples=st.samples, period_s=dt, segments=tuple(st.segments), note_onset_s=st.onsets,
            note_end_s=st.ends, notes=st.notes, crossings=tuple(st.crossings),
            wrong_string_contact_s=st.wrong_s, collisions=tuple(st.events),
            collision_events=len(st.events) + st.extra_events, collision_checks=st.checks,
            max_joint_speed_rad_s=st.max_qd, max_joint_accel_rad_s2=st.max_qdd, max_tcp_speed_m_s=st.max_tcp,
            joint_limit_violations=st.q_violations, runtime_error=error)

    # -- reporting ------------------------------------------------------------
    def _report(self, header: ScriptHeader, meas: Measurements, fails: _Failures, planned: dict[int, float],
                elapsed_s: float) -> dict[str, Any]:
        duration = meas.samples * meas.period_s
        onsets, ends = meas.note_onset_s, meas.note_end_s
        vs_plan = [onsets[r.index] - planned.get(r.index, r.onset_s) for r in header.notes if r.index in onsets]
        vs_score = [onsets[r.index] - r.onset_s for r in header.notes if r.index in onsets]
        end_err = [ends[r.index] - r.end_s for r in header.notes if r.index in ends]
        lifts = [c.lift_m for c in meas.crossings]
        clear = [c.clearance_m for c in meas.crossings]
        results = _note_results(header, meas, planned, StringConstants.from_contact(self.contact))
        fractions = [r["sounding_fraction"] for r in results]
        forces = [meas.notes[r.index].force_n for r in header.notes
                  if r.index in meas.notes and meas.notes[r.index].force_n is not None]
        physical = [abs(r["onset_error_s"]) for r in results if r["onset_error_s"] is not None]
        contact = [meas.notes[r.index].contact_fraction for r in header.notes if r.index in meas.notes]
        return {
            "ok": not fails.items,
            "script": header.program_name,
            "target": self.rig.name,
            "notes": len(header.notes),
            "crossings": len(meas.crossings),
            "duration_s": round(duration, 4),
            "collisions": meas.collision_events,
            "first_collisions": list(meas.collisions[:N_REPORTED_COLLISIONS]),
            "wrong_string_contact_s": round(meas.wrong_string_contact_s, 4),
            "min_note_contact_fraction": round(min(contact, default=0.0), 4),
            "min_sounding_fraction": round(min(fractions), 4) if fractions else None,
            "median_sounding_fraction": round(float(np.median(fractions)), 4) if fractions else None,
            "min_force_n": round(min(f.min for f in forces), 4) if forces else None,
            "max_force_n": round(max(f.max for f in forces), 4) if forces else None,
            "max_physical_onset_error_s": round(max(physical), 4) if physical else None,
            "max_register_onset_error_s": round(max(map(abs, vs_plan), default=0.0), 4),
            "min_crossing_lift_m": round(min(lifts), 6) if lifts else None,
            "min_clearance_m": round(min(clear), 6) if clear else None,
            "max_onset_error_s": round(max(map(abs, vs_plan), default=0.0), 4),
            "max_score_onset_error_s": round(max(map(abs, vs_score), default=0.0), 4),
            "max_end_error_s": round(max(map(abs, end_err), default=0.0), 4),
            "max_joint_speed_rad_s": round(meas.max_joint_speed_rad_s, 4),
            "max_joint_accel_rad_s2": round(meas.max_joint_accel_rad_s2, 4),
            "max_tcp_speed_m_s": round(meas.max_tcp_speed_m_s, 4),
            "joint_limit_violations": meas.joint_limit_violations,
            "runtime_error": None if meas.runtime_error is None else meas.runtime_error.one_line(),
            "realtime_factor": round(duration / max(elapsed_s, 1e-9), 1),
            "compute_s": round(elapsed_s, 4),
            "collision_checks": meas.collision_checks,
            "samples": meas.samples,
            "failures": {k: v for k, v in sorted(fails.counts.items())},
            "tolerances": {
                "crossing_clearance_m": CROSSING_CLEARANCE_M,
                "onset_tolerance_s": ONSET_TOLERANCE_S,
                "min_sounding_fraction": self.rig.bowing.min_sounding_fraction,
                "min_bow_speed_m_s": self.contact.min_bow_speed_m_s,
                "force_window_n": {s: self.contact.force_window_n[k].tolist() for k, s in enumerate(STRING_NAMES)},
            },
            "cello_offset_mm": [round(float(x) * 1000, 4) for x in self.cello_offset_m],
            "note_results": results,
            "schelleng": {v: [r["index"] for r in results if r["schelleng"] and r["schelleng"]["verdict"] == v]
                          for v in (SURFACE, RAUCOUS)},
        }


def _first_of_runs(idx: NDArray[np.int64], continues: bool = False) -> list[int]:
    """Indices (sorted) -> the first index of each run of consecutive ones; `continues`: a run
    at index 0 goes on from the chunk before, so it was reported there."""
    if len(idx) == 0:
        return []
    first = idx[np.r_[True, np.diff(idx) > 1]].tolist()
    return first[1:] if continues and first[0] == 0 else first


def _why_silent(acc: _Sound, duration_s: float, dt_s: float, window_n: NDArray[np.float64],
                min_speed_m_s: float) -> str:
    """Why a note is silent for part of its written length: the dominant reason within its event,
    after how much of that length the event covers if less than all of it (the next event, e.g. a
    crossing, takes the rest)."""
    within = acc.reason(duration_s, dt_s, window_n, min_speed_m_s)
    covered = acc.samples * dt_s / duration_s
    if covered >= COVERED_FRACTION:
        return within
    short = f"its note event lasts {_percent(covered)} of it"
    return f"{short}; within it, {within}" if within else short


def _merged(a: NoteSound, b: NoteSound, duration_s: float) -> NoteSound:
    """A note announced in two segments apart: times and counts add, extremes combine; the medians
    and the reason are those of the part that sounded longer (its samples are gone)."""
    longer = a if a.sounding_s >= b.sounding_s else b

    def spread(x: Spread | None, y: Spread | None) -> Spread | None:
        """x: a's, y: b's."""
        if x is None or y is None:
            return x or y
        return Spread(min(x.min, y.min), (x if longer is a else y).median, max(x.max, y.max))

    firsts = [t for t in (a.first_sounding_s, b.first_sounding_s) if t is not None]
    lasts = [t for t in (a.last_sounding_s, b.last_sounding_s) if t is not None]
    sounding = a.sounding_s + b.sounding_s
    return NoteSound(
        index=a.index, strings=a.strings,
        string_sounding_s=tuple(x + y for x, y in zip(a.string_sounding_s, b.string_sounding_s)), sounding_s=sounding,
        sounding_fraction=sounding / duration_s,
        contact_fraction=min(a.contact_fraction, b.contact_fraction),
        first_sounding_s=min(firsts, default=None), last_sounding_s=max(lasts, default=None),
        force_n=spread(a.force_n, b.force_n), bow_speed_m_s=spread(a.bow_speed_m_s, b.bow_speed_m_s),
        sounding_point_m=longer.sounding_point_m, why_silent=longer.why_silent)


def _note_results(header: ScriptHeader, meas: Measurements, planned: dict[int, float],
                  strings: StringConstants) -> list[dict[str, Any]]:
    """One entry per row of the note table (a note that never started: silent, None figures).
    silent_before_s: the silence between the last sounding sample of the notes before and this
    note's first (0: the sound goes on); None for the first note to sound. schelleng: the median
    force against Schelleng's window at the median bow speed and the mean sounding point
    (compiler.schelleng; verdict None inside, "surface sound" below, "raucous" above)."""
    out: list[dict[str, Any]] = []
    last_s: float | None = None
    for row in header.notes:
        snd = meas.notes.get(row.index)
        first = None if snd is None else snd.first_sounding_s
        entry: dict[str, Any] = {
            "index": row.index,
            "strings": list(snd.strings) if snd is not None else list(row.strings),
            # each string's own sounding (a double stop's two: each in the pair, no third string)
            "string_sounding_fractions": {s: (0.0 if snd is None else round(t / row.duration_s, 4))
                                          for s, t in zip(row.strings, snd.string_sounding_s if snd is not None
                                                          else (0.0,) * len(row.strings))},
            "bar": row.bar, "beat": row.beat,
            "sounding_s": 0.0 if snd is None else round(snd.sounding_s, 4),
            "sounding_fraction": 0.0 if snd is None else round(snd.sounding_fraction, 4),
            "silent_before_s": (None if first is None or last_s is None
                                else round(max(first - last_s - meas.period_s, 0.0), 4)),
            "force_n": None if snd is None or snd.force_n is None else snd.force_n.rounded(4),
            "bow_speed_m_s": None if snd is None or snd.bow_speed_m_s is None else snd.bow_speed_m_s.rounded(4),
            "sounding_point_m": (None if snd is None or snd.sounding_point_m is None
                                 else round(snd.sounding_point_m, 5)),
            "onset_error_s": None if first is None else round(first - planned.get(row.index, row.onset_s), 4),
            "silent": "" if snd is None else snd.why_silent,
            "schelleng": _schelleng(strings, row.string, snd),
        }
        out.append(entry)
        if snd is not None and snd.last_sounding_s is not None:
            last_s = snd.last_sounding_s
    return out


def _schelleng(strings: StringConstants, string: str, snd: NoteSound | None) -> dict[str, Any] | None:
    if snd is None or snd.force_n is None or snd.bow_speed_m_s is None or snd.sounding_point_m is None:
        return None
    lo, hi = force_limits_n(strings, STRING_NAMES.index(string), snd.bow_speed_m_s.median, snd.sounding_point_m)
    f = snd.force_n.median
    return {"force_min_n": round(float(lo), 4), "force_max_n": round(float(hi), 4),
            "verdict": SURFACE if f < lo else RAUCOUS if f > hi else None}


def _row(header: ScriptHeader, note: int) -> NoteRow | None:
    if 0 <= note < len(header.notes) and header.notes[note].index == note:
        return header.notes[note]
    return next((r for r in header.notes if r.index == note), None)


def _planned_onsets(header: ScriptHeader) -> dict[int, float]:
    """Where the compiler planned each note to start (score clock), when it differs from the score:
    the note table's `planned_onset_s` column."""
    return {row.index: row.planned_onset_s for row in header.notes
            if row.planned_onset_s is not None and abs(row.planned_onset_s - row.onset_s) > 1e-9}
