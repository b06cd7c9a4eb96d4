"""One root error for cellocc, a subclass per layer, and diagnostics as data.

Errors stop the compile; diagnostics are collected and reported. Only the CLI
turns either into an exit status.
"""
from __future__ import annotations

import enum
import re
from collections import Counter
from dataclasses import dataclass

# A value quoted from an input file in a message is cut to this many characters.
MAX_QUOTED_CHARS = 200
# A whole diagnostic line is cut to this many characters: no input makes a megabyte of stderr.
MAX_LINE_CHARS = 2000
# Diagnostics of one code printed in full before the rest are counted in one line.
REPEATS_SHOWN = 5


def sanitise_line(text, max_chars: int = MAX_QUOTED_CHARS) -> str:
    """Printable ASCII, one line, whitespace runs collapsed, at most max_chars.

    The one sanitiser for text from input files: script comments and header fields
    (compiler.backend.urscript.sanitise_comment), track names, and file names in
    diagnostics, so no input can start a new line of code or of stderr."""
    s = "".join(c if 32 <= ord(c) < 127 else " " for c in str(text))
    s = re.sub(r"\s+", " ", s).strip()
    return s[:max_chars]


def quoted(value, max_chars: int = MAX_QUOTED_CHARS) -> str:
    """repr() of a bad value from an input (an array as its list), cut to max_chars with the full
    length said."""
    try:
        text = repr(value.tolist() if hasattr(value, "tolist") else value)
    except ValueError:  # an int beyond sys.get_int_max_str_digits()
        return "<too long to show>"
    if len(text) <= max_chars:
        return text
    return f"{text[:max_chars]}... ({len(text)} characters)"


def bounded_line(line: str) -> str:
    """A message as one bounded line: it keeps its printable Unicode; control characters and
    line separators (U+2028 ...) become spaces."""
    line = "".join(c if c.isprintable() else " " for c in line)
    if len(line) > MAX_LINE_CHARS:
        line = f"{line[:MAX_LINE_CHARS]}... ({len(line) - MAX_LINE_CHARS} more characters)"
    return line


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
            prefix = sanitise_line(self.path)
            if self.where is not None and self.where.describe():
                prefix += ":" + self.where.describe()
            prefix += ": "
        elif self.where is not None and self.where.describe():
            prefix = self.where.describe() + ": "
        return bounded_line(prefix + self.message)


class MidiError(CelloccError):
    """The MIDI file cannot be read or has no playable line."""


class MusicXmlError(CelloccError):
    """The MusicXML file cannot be read (not XML, a damaged .mxl, too large)."""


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


class LogError(CelloccError):
    """A run log (`upload --log`) cannot be read or lacks what a command needs from it."""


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
        head = ":".join(p for p in (sanitise_line(path), loc) if p)
        return bounded_line(f"{head}: {self.level.value}: {self.message}" if head
                            else f"{self.level.value}: {self.message}")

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


def summarise_repeats(diags: list[Diagnostic], shown: int = REPEATS_SHOWN) -> list[Diagnostic]:
    """What to print: the first `shown` diagnostics of each code, then one line per code
    saying how many more there were (a report keeps them all)."""
    seen: Counter = Counter()
    kept: list[Diagnostic] = []
    last: dict[str, Diagnostic] = {}
    for d in diags:
        seen[d.code] += 1
        if seen[d.code] <= shown:
            kept.append(d)
        else:
            last[d.code] = d
    return kept + [Diagnostic(d.level, d.code, f"{seen[code] - shown} more '{code}' diagnostics like the above "
                                               "(--report lists every one)") for code, d in last.items()]
