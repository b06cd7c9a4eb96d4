"""Read the machine-readable header of an emitted cellocc script.

This is the only part of the compiler that verification, upload and logging
use: they consume the script, not the compiler's internals.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

from compiler import contract
from compiler.contract import HEADER_VERSION, NOTE_COLUMNS, NOTE_COLUMNS_BEFORE_DYNAMICS
from compiler.errors import ScriptError


@dataclass(frozen=True, slots=True)
class NoteRow:
    """One row of the script's note table (score clock, seconds)."""

    index: int
    pitch: int
    name: str
    string: str
    bowing: str
    onset_s: float
    duration_s: float
    bar: int
    beat: float
    planned_onset_s: float | None = None  # where the program starts the note, if not on the score's onset
    # what the score wrote and how the note is bowed (contract.NOTE_COLUMNS; None in older scripts)
    dynamic: str | None = None
    slur: int | None = None
    articulation: str | None = None
    bow_speed_m_s: float | None = None
    force_n: float | None = None
    sounding_point_m: float | None = None

    @property
    def end_s(self) -> float:
        return self.onset_s + self.duration_s


@dataclass(frozen=True, slots=True)
class ScriptHeader:
    """What a cellocc script says about itself."""

    program_name: str
    fields: dict[str, str]
    notes: tuple[NoteRow, ...]
    events: tuple[contract.Event, ...]  # the contract's, as the script lists them

    @property
    def rtde_frequency_hz(self) -> float:
        return float(self.fields["rtde-frequency-hz"])

    @property
    def rtde_fields(self) -> tuple[str, ...]:
        return tuple(f for f in self.fields["rtde-fields"].split(",") if f)

    @property
    def register_note_index(self) -> int:
        return int(self.fields["register-note-index"])

    @property
    def register_event(self) -> int:
        return int(self.fields["register-event"])

    @property
    def duration_s(self) -> float:
        return float(self.fields["duration-s"])

    @property
    def program_start_s(self) -> float:
        return float(self.fields["program-start-s"])

    def event(self, code: int) -> contract.Event | None:
        for e in self.events:
            if e.code == code:
                return e
        return None


HASH_KEY = "script-sha256"
_END_HEADER = "  # end-header"


def _hash_line(line: str) -> bool:
    return line.strip().startswith(f"# {HASH_KEY}:")


def _script_digest(text: str) -> str:
    """sha256 of the whole script but its `# script-sha256:` header line(s): header and body."""
    lines = text.splitlines(keepends=True)
    end = next((i for i, l in enumerate(lines) if l.rstrip("\r\n") == _END_HEADER), None)
    if end is None:
        raise ScriptError("header has no '# end-header' line")
    kept = [l for i, l in enumerate(lines) if i > end or not _hash_line(l)]
    return hashlib.sha256("".join(kept).encode("utf-8")).hexdigest()


def seal(text: str) -> str:
    """The script with a `# script-sha256:` header line (added before `# end-header`, or updated):
    the digest of everything else, header and body, so that any edit no longer matches.
    Integrity, not authentication: anyone can re-seal an edited script (upload re-checks it)."""
    lines = text.split("\n")
    end = lines.index(_END_HEADER)
    lines = [l for i, l in enumerate(lines) if i > end or not _hash_line(l)]
    lines.insert(lines.index(_END_HEADER), f"  # {HASH_KEY}: {_script_digest(text)}")
    return "\n".join(lines)


def hash_matches(text: str, header: "ScriptHeader") -> bool:
    """True if the header's one script-sha256 line is the digest of the rest of the script."""
    own = [l for l in text.split(_END_HEADER, 1)[0].splitlines() if _hash_line(l)]
    return len(own) == 1 and header.fields.get(HASH_KEY) == _script_digest(text)


def is_cellocc_script(text: str) -> bool:
    lines = text.splitlines()
    return len(lines) > 2 and lines[0].startswith("def ") and lines[1].strip() == f"# cellocc-header: {HEADER_VERSION}"


def parse_header(text: str, path: str = "<script>") -> ScriptHeader:
    """Parse the `# key: value` header of a cellocc script; raises ScriptError naming the line."""
    lines = text.splitlines()
    if not lines or not lines[0].startswith("def ") or not lines[0].rstrip().endswith("():"):
        raise ScriptError("not a URScript program: the first line must be 'def <name>():'", path=path)
    name = lines[0][4:].rstrip()[:-3].strip()
    if len(lines) < 2 or lines[1].strip() != f"# cellocc-header: {HEADER_VERSION}":
        raise ScriptError(f"not a cellocc script (line 2 must be '# cellocc-header: {HEADER_VERSION}')", path=path)
    fields: dict[str, str] = {}
    notes: list[NoteRow] = []
    events: list[contract.Event] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if line == "# end-header":
            break
        if not line.startswith("# ") or ":" not in line:
            raise ScriptError(f"line {lineno}: malformed header line {line!r}", path=path)
        key, _, value = line[2:].partition(":")
        key, value = key.strip(), value.strip()
        try:
            if key == "note":
                cols = value.split()
                short = NOTE_COLUMNS_BEFORE_DYNAMICS
                if len(cols) not in (short - 1, short, len(NOTE_COLUMNS)):
                    raise ValueError(f"expected {len(NOTE_COLUMNS)} columns, got {len(cols)}")
                planned = float(cols[9]) if len(cols) >= short else None
                more = ()
                if len(cols) == len(NOTE_COLUMNS):
                    def word(x: str) -> str | None:
                        return None if x == "-" else x
                    more = (word(cols[10]), None if cols[11] == "-" else int(cols[11]), word(cols[12]),
                            float(cols[13]), float(cols[14]), float(cols[15]))
                notes.append(NoteRow(int(cols[0]), int(cols[1]), cols[2], cols[3], cols[4],
                                     float(cols[5]), float(cols[6]), int(cols[7]), float(cols[8]), planned, *more))
            elif key == "event":
                events.append(_event(value))
            else:
                fields[key] = value
        except ValueError as exc:
            raise ScriptError(f"line {lineno}: bad {key!r} header line: {exc}", path=path) from None
    else:
        raise ScriptError("header has no '# end-header' line", path=path)
    for required in contract.REQUIRED_HEADER_KEYS:
        if required not in fields:
            raise ScriptError(f"header lacks '{required}'", path=path)
    return ScriptHeader(name, fields, tuple(notes), tuple(events))


def _event(value: str) -> contract.Event:
    """An `# event: CODE LABEL` line, which must be the contract's: every reader decodes the register
    with the contract table, so a script that means something else by a code must not be read."""
    code_text, _, label = value.partition(" ")
    code = int(code_text)
    event = contract.BY_CODE.get(code)
    if event is None or event.label != label.strip():
        want = f"'{event.label}'" if event else "no such code"
        raise ValueError(f"event {code} {label.strip()[:60]!r} is not this cellocc's ({want}; docs/script-format.md); "
                         "recompile the score with this cellocc")
    return event
