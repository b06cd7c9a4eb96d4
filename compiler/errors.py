"""One root error for cellocc, a subclass per layer, and diagnostics as data.

Errors stop the compile; diagnostics are collected and reported. Only the CLI
turns either into an exit status.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Where:
    """A musical place: note index, bar and beat (1-based), time on the score's clock [s]."""

    note: int | None = None
    bar: int | None = None
    beat: float | None = None
    time_s: float | None = None

    def describe(self) -> str:
        parts = []
        if self.bar is not None:
            parts.append(f"bar {self.bar} beat {format_beat(self.beat)}")
        inner = []
        if self.note is not None:
            inner.append(f"note {self.note}")
        if self.time_s is not None:
            inner.append(f"{self.time_s:.2f} s")
        if inner:
            parts.append(f"({', '.join(inner)})")
        return " ".join(parts)


def format_beat(beat: float | None) -> str:
    if beat is None:
        return "?"
    if abs(beat - round(beat)) < 1e-6:
        return str(int(round(beat)))
    return f"{beat:.2f}".rstrip("0").rstrip(".")


class CelloccError(Exception):
    """Root of every error cellocc raises on bad input or an impossible request."""

    def __init__(self, message: str, *, path: str | None = None, where: Where | None = None):
        super().__init__(message)
        self.message = message
        self.path = path
        self.where = where

    def one_line(self) -> str:
        prefix = ""
        if self.path:
            prefix = self.path
            if self.where is not None and self.where.describe():
                prefix += ":" + self.where.describe()
            prefix += ": "
        elif self.where is not None and self.where.describe():
            prefix = self.where.describe() + ": "
        return (prefix + self.message).replace("\n", " ")


class MidiError(CelloccError):
    """The MIDI file cannot be read or has no playable line."""


class ScoreError(CelloccError):
    """The score asks for something cellocc cannot play (range, chords, ...)."""


class RigError(CelloccError):
    """The rig (target) file is missing, malformed or physically implausible."""


class BowingsError(CelloccError):
    """The bowings file is malformed or does not match the score."""


class KinematicsError(CelloccError):
    """A pose is unreachable, beyond a joint limit, or near a singularity."""


class TimingError(CelloccError):
    """The music asks for more than the arm can do at this tempo."""


class IRVerificationError(CelloccError):
    """An IR invariant does not hold after a pass: a bug in cellocc, not in the input."""


class BackendError(CelloccError):
    """The URScript program cannot be emitted."""


class ScriptError(CelloccError):
    """An emitted script cannot be parsed or executed (interpreter, verify, upload)."""


class RobotError(CelloccError):
    """Talking to a robot controller (or the emulator) failed."""


class Level(enum.Enum):
    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True, slots=True)
class Diagnostic:
    """A recoverable problem, kept with its musical place for the report and stderr."""

    level: Level
    code: str
    message: str
    where: Where = Where()

    def one_line(self, path: str = "") -> str:
        loc = self.where.describe()
        head = ":".join(p for p in (path, loc) if p)
        return f"{head}: {self.level.value}: {self.message}" if head else f"{self.level.value}: {self.message}"

    def to_json(self) -> dict:
        return {
            "level": self.level.value,
            "code": self.code,
            "note": self.where.note,
            "bar": self.where.bar,
            "beat": self.where.beat,
            "time_s": None if self.where.time_s is None else round(self.where.time_s, 6),
            "message": self.message,
        }
