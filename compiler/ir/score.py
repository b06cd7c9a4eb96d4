"""Score IR: the written music, monophonic, on the score's clock.

Times are in seconds after the tempo map (and any tempo scale, and fermatas), with 0 at the
first note's onset; beats are quarter notes from the start of the file (of the played order,
after repeats are unfolded).

What a part says beyond pitch and time (bow marks, slurs, articulations, dynamics, hairpins,
fermatas) has defaults that mean "nothing written", so a MIDI score leaves them unset except
its dynamic, which the frontend reads from the velocity (VELOCITY_LEVELS).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

from compiler.errors import IRVerificationError, Where
from compiler.ir.common import Bow, ScoreSeconds, note_name


class Dynamic(enum.Enum):
    """A written dynamic level. sf and fp act on their note only (fp leaves p behind it)."""

    PPP = "ppp"
    PP = "pp"
    P = "p"
    MP = "mp"
    MF = "mf"
    F = "f"
    FF = "ff"
    FFF = "fff"
    SF = "sf"  # sforzando (sfz, fz, rfz, rf too): an accent on one note, played ff
    FP = "fp"  # forte then at once piano

    @property
    def level(self) -> float:
        """Loudness step on the ppp (1) .. fff (8) scale; sf counts as ff (MuseScore plays it at ff's
        velocity, so an sf stands out of an f passage too), fp as its attack, f."""
        return _LEVEL[self]

    @property
    def velocity(self) -> int:
        """The MIDI velocity MuseScore gives the mark (see VELOCITY_LEVELS)."""
        return _VELOCITY[self]


# MIDI velocity <-> dynamic level. MuseScore's default velocities for its dynamic marks
# (ppp 16, pp 33, p 49, mp 64, mf 80, f 96, ff 112, fff 126; sf/sfz/fz/rfz 112, fp 96),
# as listed in the MuseScore handbook and reproduced by the CRAN package gm (R/1-construct-
# dynamic-dynamics.R, "According to MuseScore"). A file exported by a notation program carries
# these velocities, so reading a velocity back gives the mark it was written with. A velocity
# maps to the level whose velocity is nearest (ties go to the softer): 1-24 ppp, 25-41 pp,
# 42-56 p, 57-72 mp, 73-88 mf, 89-104 f, 105-119 ff, 120-127 fff.
_LADDER = (Dynamic.PPP, Dynamic.PP, Dynamic.P, Dynamic.MP, Dynamic.MF, Dynamic.F, Dynamic.FF, Dynamic.FFF)
_VELOCITY = {Dynamic.PPP: 16, Dynamic.PP: 33, Dynamic.P: 49, Dynamic.MP: 64, Dynamic.MF: 80, Dynamic.F: 96,
             Dynamic.FF: 112, Dynamic.FFF: 126, Dynamic.SF: 112, Dynamic.FP: 96}
_LEVEL = {**{d: float(i + 1) for i, d in enumerate(_LADDER)}, Dynamic.SF: 7.0, Dynamic.FP: 6.0}
VELOCITY_LEVELS = tuple((d, _VELOCITY[d]) for d in _LADDER)


def dynamic_of_velocity(velocity: int) -> Dynamic:
    """The ladder level (ppp..fff) whose MuseScore velocity is nearest `velocity` (1..127)."""
    return min(_LADDER, key=lambda d: (abs(_VELOCITY[d] - velocity), _VELOCITY[d]))


class Articulation(enum.Enum):
    STACCATO = "staccato"  # staccatissimo and spiccato are read as staccato
    ACCENT = "accent"  # strong accent (marcato) too
    TENUTO = "tenuto"
    PORTATO = "portato"  # staccato under a slur, or the written detached-legato mark


class HairpinKind(enum.Enum):
    CRESCENDO = "crescendo"
    DIMINUENDO = "diminuendo"


@dataclass(frozen=True, slots=True)
class Hairpin:
    """A note's share of a hairpin: the level where the note starts and where it ends (1 ppp .. 8 fff)."""

    kind: HairpinKind
    start_level: float
    end_level: float

    def __post_init__(self) -> None:
        for name, lv in (("start_level", self.start_level), ("end_level", self.end_level)):
            if not 1.0 <= lv <= 8.0:
                raise IRVerificationError(f"hairpin {name} {lv} outside 1 (ppp) .. 8 (fff)")


@dataclass(frozen=True, slots=True)
class ScoreNote:
    """One written note of the line that the robot plays."""

    index: int
    pitch: int  # MIDI note number
    velocity: int  # 1..127 (dynamics come later; kept)
    onset_s: ScoreSeconds
    duration_s: float
    onset_beats: float  # quarter notes from the file's start
    duration_beats: float
    bar: int  # 1-based, the written measure number (repeated bars repeat it)
    beat: float  # 1-based, in the time signature's beat unit
    dynamic: Dynamic | None = None  # MIDI: from the velocity; MusicXML: the prevailing mark (mf before any)
    bow: Bow | None = None  # a written up-bow or down-bow mark
    slur: int | None = None  # slur group id (notes of one slur share it; a slur has at least two notes)
    articulations: tuple[Articulation, ...] = ()
    hairpin: Hairpin | None = None
    fermata: bool = False  # its duration already holds the rig's fermata factor
    # a double stop: the lower note, played with `pitch` on the adjacent string (compiler/frontend/chords.py)
    double_stop_pitch: int | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.pitch <= 127:
            raise IRVerificationError(f"note {self.index}: pitch {self.pitch} outside 0..127")
        if not 0 < self.velocity <= 127:
            raise IRVerificationError(f"note {self.index}: velocity {self.velocity} outside 1..127")
        if not self.duration_s > 0:
            raise IRVerificationError(f"note {self.index}: duration {self.duration_s} s is not positive")
        if self.double_stop_pitch is not None and not 0 <= self.double_stop_pitch < self.pitch:
            raise IRVerificationError(f"note {self.index}: double-stop pitch {self.double_stop_pitch} is not "
                                      f"below its pitch {self.pitch}")

    @property
    def end_s(self) -> float:
        return self.onset_s + self.duration_s

    @property
    def name(self) -> str:
        return note_name(self.pitch)

    @property
    def pitches(self) -> tuple[int, ...]:
        """The pitches sounding, lowest first (two for a double stop)."""
        return (self.pitch,) if self.double_stop_pitch is None else (self.double_stop_pitch, self.pitch)

    @property
    def where(self) -> Where:
        return Where(note=self.index, bar=self.bar, beat=self.beat, time_s=self.onset_s)


@dataclass(frozen=True, slots=True)
class TimeSignature:
    onset_beats: float
    numerator: int
    denominator: int


@dataclass(frozen=True, slots=True)
class TempoChange:
    """From `onset_beats` (quarter notes, played order) the tempo is `quarter_bpm` quarter notes a minute."""

    onset_beats: float
    quarter_bpm: float


@dataclass(frozen=True, slots=True)
class Score:
    """A monophonic line read from a MIDI file or one part of a MusicXML file."""

    source_path: str
    source_sha256: str
    title: str  # from the file (sanitised before it reaches a script)
    track: int  # MIDI track or channel; MusicXML: the part's number, from 1
    track_name: str
    notes: tuple[ScoreNote, ...]
    tempo_scale: float = 1.0
    time_signatures: tuple[TimeSignature, ...] = field(default=())
    tempo_map: tuple[TempoChange, ...] = field(default=())  # MusicXML: metronome marks and <sound tempo>

    @property
    def duration_s(self) -> float:
        return max((n.end_s for n in self.notes), default=0.0)

    def verify(self) -> None:
        if not self.notes:
            raise IRVerificationError("score has no notes")
        for i, n in enumerate(self.notes):
            if n.index != i:
                raise IRVerificationError(f"note {i} carries index {n.index}")
            if i and n.onset_s < self.notes[i - 1].end_s - 1e-9:
                raise IRVerificationError(f"note {i} starts before note {i - 1} ends (not monophonic)")
        sizes: dict[int, int] = {}
        for i, n in enumerate(self.notes):
            if n.slur is None:
                continue
            if n.slur in sizes and self.notes[i - 1].slur != n.slur:
                raise IRVerificationError(f"note {i}: slur {n.slur} resumes after other notes")
            sizes[n.slur] = sizes.get(n.slur, 0) + 1
        for sid, size in sizes.items():
            if size < 2:
                raise IRVerificationError(f"slur {sid} holds one note")
