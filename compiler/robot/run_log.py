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
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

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


@dataclass(frozen=True, slots=True)
class Samples:
    """Many samples as arrays, one row each (a Sample is a batch of one: `Samples.stack`)."""

    timestamp_s: NDArray[np.float64]  # (n,)
    q_rad: NDArray[np.float64]  # (n, 6)
    qd_rad_s: NDArray[np.float64]
    tcp_pose: NDArray[np.float64]
    tcp_force: NDArray[np.float64]
    speed_scaling: NDArray[np.float64]  # (n,)
    note_index: NDArray[np.int64]  # (n,)
    event_code: NDArray[np.int64]
    target_q_rad: NDArray[np.float64] | None = None  # None: not in the recipe (every row's column empty)
    target_qd_rad_s: NDArray[np.float64] | None = None

    @classmethod
    def stack(cls, samples: Sequence[Sample]) -> "Samples":
        """Samples of one recipe (all with the target fields, or all without)."""
        def a(field: str, dtype=float):
            v = [getattr(s, field) for s in samples]
            return None if v[0] is None else np.array(v, dtype=dtype)

        return cls(a("timestamp_s"), a("q_rad"), a("qd_rad_s"), a("tcp_pose"), a("tcp_force"), a("speed_scaling"),
                   a("note_index", np.int64), a("event_code", np.int64), a("target_q_rad"), a("target_qd_rad_s"))


class Labeller:
    """Turns samples into CSV lines for one script: flags and labels from the contract table.

    Each line is one `%` format of its numbers into a template per (note, event) pair, the
    label columns already in it: the numbers are written as `f"{v:.6f}"` writes them (the same
    C conversion), the text fields quoted as csv.writer quotes them (tests/batch/test_log_lines.py
    holds the line byte for byte against csv.writer of the fields)."""

    def __init__(self, header: ScriptHeader):
        self.header = header
        self._notes = {n.index: n for n in header.notes}
        self._templates: dict[tuple, tuple[str, float | None]] = {}

    @staticmethod
    def event_type(code: int) -> str:
        e = contract.BY_CODE.get(code)
        return e.log_type if e else "Unknown"

    def note(self, index: int) -> NoteRow | None:
        return self._notes.get(index)

    def line(self, s: Sample, first_timestamp_s: float, t0_s: float | None) -> str:
        """One sample's CSV line."""
        return self.lines(Samples.stack([s]), first_timestamp_s, t0_s)[0]

    def lines_of(self, pending: Sequence[tuple[Sample, float, float | None]]) -> list[str]:
        """The lines of (sample, first timestamp, t0) as a follower collects them: a run of samples
        with the same clock and recipe is formatted at once."""
        out: list[str] = []
        for (first_s, t0_s, _, _), group in itertools.groupby(
                pending, key=lambda p: (p[1], p[2], p[0].target_q_rad is None, p[0].target_qd_rad_s is None)):
            out += self.lines(Samples.stack([s for s, _, _ in group]), first_s, t0_s)
        return out

    def row(self, s: Sample, first_timestamp_s: float, t0_s: float | None) -> list[str]:
        """One sample's CSV fields (its line, read back)."""
        return next(csv.reader([self.line(s, first_timestamp_s, t0_s)]))

    def lines(self, s: Samples, first_timestamp_s: float, t0_s: float | None) -> list[str]:
        """The CSV lines (each ending in a newline); before the program's first sample (t0 None, or
        a sample before it) the registers are stale, so unlabelled."""
        n = len(s.timestamp_s)
        labelled = np.zeros(n, dtype=bool) if t0_s is None else s.timestamp_s >= t0_s
        # (n, 50) in the order the templates take them; remaining_duration_sec where a row has no
        # note is a placeholder its template drops
        cols = [s.timestamp_s[:, None], (s.timestamp_s - first_timestamp_s)[:, None], None,
                s.tcp_pose, s.q_rad, s.tcp_force, s.qd_rad_s, s.speed_scaling[:, None],
                s.target_q_rad, s.q_rad, s.target_qd_rad_s, s.qd_rad_s]
        keys = list(zip(labelled.tolist(), s.note_index.tolist(), s.event_code.tolist()))
        found = [self._template(k, s.target_q_rad is not None, s.target_qd_rad_s is not None) for k in keys]
        end_s = np.array([0.0 if e is None else e for _, e in found])
        # the same arithmetic as the scheduled end minus program time, sample by sample
        cols[2] = (end_s - (s.timestamp_s - (0.0 if t0_s is None else t0_s)))[:, None]
        numbers = np.concatenate([c for c in cols if c is not None], axis=1).tolist()
        return [t % tuple(v) for (t, _), v in zip(found, numbers)]

    def _template(self, key: tuple[bool, int, int], target_q: bool, target_qd: bool) -> tuple[str, float | None]:
        """The line's `%` template and its note's scheduled end (None: remaining_duration_sec empty)."""
        full = (*key, target_q, target_qd)
        if (hit := self._templates.get(full)) is not None:
            return hit
        labelled, note_index, event_code = key
        note = self._notes.get(note_index) if labelled else None
        event = contract.BY_CODE.get(event_code) if labelled else None
        if labelled:
            kind = event.log_type if event else "Unknown"
            flag, label = str(event_code), event.label if event else f"event {event_code}"
        else:
            kind, flag, label = "None", "", "before program"
        number = name = string = bowing = ""
        end_s = None
        if note is not None:
            number, name, string, bowing = str(note.pitch), note.name, note.string, note.bowing
            end_s = self.header.program_start_s + note.end_s
            if event is not None and event.kind is contract.EventKind.CROSSING:
                string = "-".join(x.value for x in event.strings)  # as the group's logs: "D-A"
        text = ",".join(_field(x).replace("%", "%%") for x in (flag, label, kind, number, name, string, bowing))
        six = ",".join(["%.6f"] * len(contract.JOINT_NAMES))
        blank = "," * (len(contract.JOINT_NAMES) - 1)
        template = ",".join([
            "%.6f", "%.6f", text, "%.6f" if end_s is not None else "%.0s",  # %.0s: takes the placeholder, writes nothing
            six, six, six, six, str(note_index) if labelled else "", "%.6f",
            six if target_q else blank, six, six if target_qd else blank, six]) + "\n"
        self._templates[full] = hit = (template, end_s)
        return hit


class CsvLog:
    """Writes rows as they come and flushes after each batch, so any ending leaves a valid file."""

    def __init__(self, stream: TextIO):
        self._stream = stream
        self._writer = csv.writer(stream, lineterminator="\n")
        self._writer.writerow(contract.LOG_COLUMNS)
        self.rows = 0

    def write(self, lines: list[str]) -> None:
        """Lines as Labeller.lines makes them."""
        self._stream.write("".join(lines))
        self.rows += len(lines)
        self._stream.flush()


def _field(text: str) -> str:
    """A text field as csv.writer (QUOTE_MINIMAL, `,`, `"`) writes it."""
    return f'"{text.replace(chr(34), chr(34) * 2)}"' if any(c in text for c in ',"\r\n') else text
