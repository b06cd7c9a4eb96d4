"""The run log: RTDE samples labelled from the robot's own registers, in the paper's CSV schema.

Labels come from what the robot wrote (note-index and event registers, on the
robot clock) joined with the script's note table; nothing is timed on the PC.
Program time of a sample is `timestamp - t0`, t0 being the timestamp of the
program's first sample (see compiler.robot.onsets for the exact definition).
Columns (compiler.contract.LOG_COLUMNS): the paper's released-dataset fields in
their order, then TCP_force_x..rz as in the group's real-robot logs, then cellocc's,
then the motion `cellocc rig fit-motion` fits (target_q_0..5, actual_q_0..5,
target_qd_0..5, actual_qd_0..5).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from typing import TextIO

from compiler import contract
from compiler.backend.header import NoteRow, ScriptHeader
from compiler.errors import ScriptError

RUNTIME_PLAYING = 2
SAFETY_NORMAL = 1


def register_fields(header: ScriptHeader) -> tuple[str, str]:
    return contract.register_field(header.register_note_index), contract.register_field(header.register_event)


def check_recipe(header: ScriptHeader, path: str) -> None:
    """The header's RTDE recipe must carry what the log and the follower read."""
    missing = [f for f in contract.FOLLOW_FIELDS + register_fields(header) if f not in header.rtde_fields]
    if missing:
        raise ScriptError(f"the header's rtde-fields lack {', '.join(missing)}, needed to follow and log the run", path=path)
    if not 0 < header.rtde_frequency_hz <= contract.MAX_RTDE_FREQUENCY_HZ:
        raise ScriptError(f"rtde-frequency-hz must be in (0, {contract.MAX_RTDE_FREQUENCY_HZ}], "
                          f"got {header.rtde_frequency_hz:g}", path=path)


def missing_motion_fields(header: ScriptHeader) -> list[str]:
    """The motion fields (contract.MOTION_FIELDS) the header's recipe lacks: their log columns stay empty."""
    return [f for f in contract.MOTION_FIELDS if f not in header.rtde_fields]


@dataclass(frozen=True, slots=True)
class Sample:
    """One RTDE data package, reduced to what the log and the follower use."""

    timestamp_s: float
    q_rad: tuple[float, ...]
    qd_rad_s: tuple[float, ...]
    tcp_pose: tuple[float, ...]
    tcp_force: tuple[float, ...]  # actual_TCP_force [N, N m]
    runtime_state: int
    safety_mode: int
    speed_scaling: float
    note_index: int
    event_code: int
    target_q_rad: tuple[float, ...] | None = None  # None: not in the recipe (an older script's header)
    target_qd_rad_s: tuple[float, ...] | None = None

    @classmethod
    def from_values(cls, values: dict[str, object], note_field: str, event_field: str) -> "Sample":
        return cls(values["timestamp"], values["actual_q"], values["actual_qd"], values["actual_TCP_pose"],  # type: ignore[arg-type]
                   values["actual_TCP_force"], values["runtime_state"], values["safety_mode"],  # type: ignore[arg-type]
                   values["speed_scaling"], values[note_field], values[event_field],  # type: ignore[arg-type]
                   values.get("target_q"), values.get("target_qd"))  # type: ignore[arg-type]

    @property
    def playing(self) -> bool:
        return self.runtime_state == RUNTIME_PLAYING


class Labeller:
    """Turns samples into CSV rows for one script: flags and labels from the contract table."""

    def __init__(self, header: ScriptHeader):
        self.header = header
        self._notes = {n.index: n for n in header.notes}

    @staticmethod
    def event_type(code: int) -> str:
        e = contract.BY_CODE.get(code)
        return e.log_type if e else "Unknown"

    def note(self, index: int) -> NoteRow | None:
        return self._notes.get(index)

    def row(self, s: Sample, first_timestamp_s: float, t0_s: float | None) -> list[str]:
        """The CSV row; before the program's first sample (t0 None) the registers are stale, so unlabelled."""
        f6 = _f6
        labelled = t0_s is not None and s.timestamp_s >= t0_s
        note = self._notes.get(s.note_index) if labelled else None
        event = contract.BY_CODE.get(s.event_code) if labelled else None
        if labelled:
            kind = event.log_type if event else "Unknown"
            flag, label = str(s.event_code), event.label if event else f"event {s.event_code}"
        else:
            kind, flag, label = "None", "", "before program"
        number = name = string = bowing = remaining = ""
        if note is not None:
            number, name, string, bowing = str(note.pitch), note.name, note.string, note.bowing
            scheduled_end_s = self.header.program_start_s + note.end_s
            remaining = f6(scheduled_end_s - (s.timestamp_s - t0_s))  # type: ignore[operator]
            if event is not None and event.kind is contract.EventKind.CROSSING:
                string = "-".join(x.value for x in event.strings)  # as the group's logs: "D-A"
        return [
            f6(s.timestamp_s), f6(s.timestamp_s - first_timestamp_s), flag, label, kind,
            number, name, string, bowing, remaining,
            *map(f6, s.tcp_pose), *map(f6, s.q_rad), *map(f6, s.tcp_force), *map(f6, s.qd_rad_s),
            str(s.note_index) if labelled else "", f6(s.speed_scaling),
            *_joints(s.target_q_rad), *map(f6, s.q_rad), *_joints(s.target_qd_rad_s), *map(f6, s.qd_rad_s),
        ]


class CsvLog:
    """Writes rows as they come and flushes after each batch, so any ending leaves a valid file."""

    def __init__(self, stream: TextIO):
        self._stream = stream
        self._writer = csv.writer(stream, lineterminator="\n")
        self._writer.writerow(contract.LOG_COLUMNS)
        self.rows = 0

    def write(self, rows: list[list[str]]) -> None:
        self._writer.writerows(rows)
        self.rows += len(rows)
        self._stream.flush()


def _f6(v: float) -> str:
    return f"{v:.6f}"


def _joints(v: tuple[float, ...] | None) -> list[str]:
    return [""] * len(contract.JOINT_NAMES) if v is None else [f"{x:.6f}" for x in v]
