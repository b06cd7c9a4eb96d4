"""Score IR: the written music, monophonic, on the score's clock.

Times are in seconds after the tempo map (and any tempo scale), with 0 at the
first note's onset; beats are quarter notes from the start of the file.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from compiler.errors import IRVerificationError, Where
from compiler.ir.common import ScoreSeconds, note_name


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
    bar: int  # 1-based
    beat: float  # 1-based, in the time signature's beat unit

    def __post_init__(self) -> None:
        if not 0 <= self.pitch <= 127:
            raise IRVerificationError(f"note {self.index}: pitch {self.pitch} outside 0..127")
        if not 0 < self.velocity <= 127:
            raise IRVerificationError(f"note {self.index}: velocity {self.velocity} outside 1..127")
        if not self.duration_s > 0:
            raise IRVerificationError(f"note {self.index}: duration {self.duration_s} s is not positive")

    @property
    def end_s(self) -> float:
        return self.onset_s + self.duration_s

    @property
    def name(self) -> str:
        return note_name(self.pitch)

    @property
    def where(self) -> Where:
        return Where(note=self.index, bar=self.bar, beat=self.beat, time_s=self.onset_s)


@dataclass(frozen=True, slots=True)
class TimeSignature:
    onset_beats: float
    numerator: int
    denominator: int


@dataclass(frozen=True, slots=True)
class Score:
    """A monophonic line read from a MIDI file."""

    source_path: str
    source_sha256: str
    title: str  # from the file (sanitised before it reaches a script)
    track: int
    track_name: str
    notes: tuple[ScoreNote, ...]
    tempo_scale: float = 1.0
    time_signatures: tuple[TimeSignature, ...] = field(default=())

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
