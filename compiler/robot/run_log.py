"""The run log: RTDE samples labelled from the robot's own registers, in the paper's CSV schema.

Labels come from what the robot wrote (note-index and event registers, on the
robot clock) joined with the script's note table; nothing is timed on the PC.
Program time of a sample is `timestamp - t0`, t0 being the timestamp of the
program's first sample (see compiler.robot.onsets for the exact definition).
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from typing import TextIO

from compiler.backend.header import NoteRow, ScriptHeader
from compiler.errors import ScriptError

JOINT_NAMES = ("base", "shoulder", "elbow", "wrist1", "wrist2", "wrist3")
POSE_NAMES = ("x", "y", "z", "rx", "ry", "rz")
# The paper's released dataset schema, in order.
PAPER_COLUMNS = (
    "timestamp_robot", "time_elapsed_sec", "event_flag", "event_label", "current_event_type",
    "current_note_number", "current_note_name", "current_string", "current_bowing", "remaining_duration_sec",
    *(f"TCP_pose_{p}" for p in POSE_NAMES), *(f"q_{j}" for j in JOINT_NAMES),
)
EXTRA_COLUMNS = (*(f"qd_{j}" for j in JOINT_NAMES), "note_index", "speed_scaling")
COLUMNS = PAPER_COLUMNS + EXTRA_COLUMNS

# RTDE outputs the log and the run follower need besides the two registers.
STATE_FIELDS = ("timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "runtime_state", "safety_mode", "speed_scaling")
RUNTIME_PLAYING = 2
SAFETY_NORMAL = 1
EVENT_PROGRAM_END = 399


# `current_event_type` by the event kind named in the header's `# event:` lines.
_EVENT_TYPES = {
    "program_start": "Start", "approach_start": "Approach", "note_start": "Note", "bow_change": "Note",
    "retake_start": "Retake", "crossing_start": "Transition", "rest_start": "Rest", "retreat_start": "Retreat",
    "program_end": "End",
}
NOTE_START_KIND = "note_start"


def event_type(kind: str) -> str:
    return _EVENT_TYPES.get(kind, kind)


def register_fields(header: ScriptHeader) -> tuple[str, str]:
    return (f"output_int_register_{header.register_note_index}", f"output_int_register_{header.register_event}")


def check_recipe(header: ScriptHeader, path: str) -> None:
    """The header's RTDE recipe must carry what the log and the follower read."""
    missing = [f for f in STATE_FIELDS + register_fields(header) if f not in header.rtde_fields]
    if missing:
        raise ScriptError(f"the header's rtde-fields lack {', '.join(missing)}, needed to follow and log the run", path=path)
    if not 0 < header.rtde_frequency_hz <= 500:
        raise ScriptError(f"rtde-frequency-hz must be in (0, 500], got {header.rtde_frequency_hz:g}", path=path)


@dataclass(frozen=True, slots=True)
class Sample:
    """One RTDE data package, reduced to what the log and the follower use."""

    timestamp_s: float
    q_rad: tuple[float, ...]
    qd_rad_s: tuple[float, ...]
    tcp_pose: tuple[float, ...]
    runtime_state: int
    safety_mode: int
    speed_scaling: float
    note_index: int
    event_code: int

    @classmethod
    def from_values(cls, values: dict[str, object], note_field: str, event_field: str) -> "Sample":
        return cls(values["timestamp"], values["actual_q"], values["actual_qd"], values["actual_TCP_pose"],  # type: ignore[arg-type]
                   values["runtime_state"], values["safety_mode"], values["speed_scaling"],  # type: ignore[arg-type]
                   values[note_field], values[event_field])  # type: ignore[arg-type]

    @property
    def playing(self) -> bool:
        return self.runtime_state == RUNTIME_PLAYING


class Labeller:
    """Turns samples into CSV rows for one script."""

    def __init__(self, header: ScriptHeader):
        self.header = header
        self._notes = {n.index: n for n in header.notes}
        self._labels = {e.code: _label(e.kind, e.detail) for e in header.events}
        self._types = {e.code: event_type(e.kind) for e in header.events}
        self._crossings = {e.code: _string_pair(e.detail) for e in header.events if event_type(e.kind) == "Transition"}

    def event_type(self, code: int) -> str:
        return self._types.get(code, "Unknown")

    def note(self, index: int) -> NoteRow | None:
        return self._notes.get(index)

    def row(self, s: Sample, first_timestamp_s: float, t0_s: float | None) -> list[str]:
        """The CSV row; before the program's first sample (t0 None) the registers are stale, so unlabelled."""
        f6 = _f6
        labelled = t0_s is not None and s.timestamp_s >= t0_s
        note = self._notes.get(s.note_index) if labelled else None
        if labelled:
            kind = self.event_type(s.event_code)
            flag, label = str(s.event_code), self._labels.get(s.event_code, f"event {s.event_code}")
        else:
            kind, flag, label = "None", "", "before program"
        number = name = string = bowing = remaining = ""
        if note is not None:
            number, name, string, bowing = str(note.pitch), note.name, note.string, note.bowing
            scheduled_end_s = self.header.program_start_s + note.end_s
            remaining = f6(scheduled_end_s - (s.timestamp_s - t0_s))  # type: ignore[operator]
            if kind == "Transition" and s.event_code in self._crossings:
                string = self._crossings[s.event_code]
        return [
            f6(s.timestamp_s), f6(s.timestamp_s - first_timestamp_s), flag, label, kind,
            number, name, string, bowing, remaining,
            *map(f6, s.tcp_pose), *map(f6, s.q_rad), *map(f6, s.qd_rad_s),
            str(s.note_index) if labelled else "", f6(s.speed_scaling),
        ]


class CsvLog:
    """Writes rows as they come and flushes after each batch, so any ending leaves a valid file."""

    def __init__(self, stream: TextIO):
        self._stream = stream
        self._writer = csv.writer(stream, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self.rows = 0

    def write(self, rows: list[list[str]]) -> None:
        self._writer.writerows(rows)
        self.rows += len(rows)
        self._stream.flush()


def _f6(v: float) -> str:
    return f"{v:.6f}"


def _string_pair(detail: str) -> str:
    letters = re.findall(r"\b[ADGC]\b", detail)
    return "-".join(letters[:2]) if len(letters) >= 2 else detail


def _label(kind: str, detail: str) -> str:
    """Event label in the paper's style for notes and crossings ("START d_bow", "START a_to_d")."""
    letters = re.findall(r"\b[ADGC]\b", detail)
    if kind == "note_start" and len(letters) == 1:
        return f"START {letters[0].lower()}_bow"
    if kind.startswith("crossing") and len(letters) >= 2:
        return f"START {letters[0].lower()}_to_{letters[1].lower()}"
    return f"{kind} {detail}".strip()
