"""Upload's re-check: run the script as the controller will, before it is sent, and refuse it if it
would pass a limit or does not play the notes its header lists when the header says.

The script hash is integrity, not authentication (anyone can re-seal an edited script), so this is
what keeps a script that violates a limit off the robot, `--force` or not. The script runs through
the project's URScript interpreter on the simulated 2 ms controller clock from the rig's safe joints
(as `verify` replays it); every sample is held to the rig's `robot:` limits (`compiler.robot.safety`,
the same test as the emulator's protective stop), and the note-index and event registers the program
writes are compared with the header's note table: each note must start, with a note-start event of
its string, within ONSET_TOLERANCE_S of its planned onset, and no other note index may be announced.
Memory is bounded: a move is checked as it is stepped and only register changes are kept.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from compiler.backend.header import NoteRow, ScriptHeader
from compiler.errors import ScriptError, Where
from compiler.kinematics.ur5e import UR5eModel
from compiler.rig import Rig
from compiler import contract
from compiler.robot.safety import violations
from compiler.robot.script_check import CheckedScript
from compiler.sim.urscript import Controller, JointLimitError, SpeedControlModel, parse_program

# As verify's: a note starting further than this from its planned onset is refused.
ONSET_TOLERANCE_S = 0.010
# The replay gives up this long after the header's planned end.
OVERRUN_ALLOWANCE_S = 60.0
# A script without a header (sent with --force) may run at most this long [s].
MAX_HEADERLESS_PROGRAM_S = 2 * 3600.0


@dataclass(frozen=True, slots=True)
class Recheck:
    """What the re-check ran: program time simulated [s], control ticks, notes compared, wall time [s]."""

    program_s: float
    ticks: int
    notes: int
    elapsed_s: float


def recheck_script(script: CheckedScript, rig: Rig, path: str, q_start_rad: Sequence[float] | None = None) -> Recheck:
    """Run from joints q_start_rad (6,) [rad] (default the rig's safe joints); raise ScriptError naming
    the place and the limit (or the note and what is wrong), else the summary."""
    t_start = time.perf_counter()
    header = script.header
    if header is not None and header.fields.get("target") not in (None, rig.name):
        raise ScriptError(f"the script was compiled for target {header.fields['target']!r}, not {rig.name!r}; "
                          "pass --target", path=path)
    lim = rig.limits
    model = UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
    q0 = rig.safe_joints_rad if q_start_rad is None else np.asarray(q_start_rad, dtype=float)
    ctl = Controller(parse_program(script.text, path), kinematics=model, q_init=q0,
                     period_s=lim.control_period_s, payload_kg=rig.tool.payload_kg,
                     payload_cog_m=rig.tool.payload_cog_m, speed_model=SpeedControlModel.of_rig(rig))
    if header is not None:
        planned_s = float(header.fields.get("program-duration-s", header.program_start_s + header.duration_s))
        max_s = planned_s + OVERRUN_ALLOWANCE_S
        r_note, r_event = header.register_note_index, header.register_event
    else:
        max_s, r_note, r_event = MAX_HEADERLESS_PROGRAM_S, None, None
    marks: list[tuple[float, int, int]] = []  # (program time the registers changed [s], note, event)
    regs = ctl.int_registers
    ticks = 0
    while True:
        t0 = ctl.time_s
        block = ctl.step_block()  # a whole move or wait: the registers hold still in it
        if block is None:
            break
        if r_note is not None and (not marks or marks[-1][1:] != (regs[r_note], regs[r_event])):
            marks.append((t0, int(regs[r_note]), int(regs[r_event])))
        over = violations(lim, block.q, block.qd, block.qdd, block.tcp_speed)
        if over:
            t = t0 + (over[0].k + 1) * lim.control_period_s
            raise ScriptError(f"at program time {t:.3f} s (line {_line(ctl)}) the "
                              + "; ".join(v.describe() for v in over) + ": a controller would protective-stop; "
                              "not sent (recompile the score)", path=path, where=_where(header, marks, t))
        ticks += block.n
        if ctl.time_s > max_s:
            raise ScriptError(f"the program did not end within {max_s:.0f} s of program time; not sent", path=path)
    if isinstance(ctl.error, JointLimitError):  # the interpreter stopped the arm before the limit
        raise ScriptError(f"at program time {ctl.error.time_s:.3f} s {ctl.error.describe()}: a controller would "
                          "protective-stop; not sent (recompile the score)", path=path,
                          where=_where(header, marks, ctl.error.time_s))
    if ctl.error is not None:
        raise ScriptError(f"the program stops early: {ctl.error.one_line()}; not sent", path=path,
                          where=_where(header, marks, ctl.error.time_s))
    if header is not None:
        _compare_notes(header, marks, path)
    return Recheck(ctl.time_s, ticks, len(header.notes) if header else 0, time.perf_counter() - t_start)


def _line(ctl: Controller) -> int:
    return ctl.current_move.line if ctl.current_move is not None else ctl.statement_line


def _compare_notes(header: ScriptHeader, marks: list[tuple[float, int, int]], path: str) -> None:
    """Every note of the table starts once, on its planned onset, with its string's note-start event."""
    rows = {r.index: r for r in header.notes}
    started: dict[int, tuple[float, int]] = {}
    for t, note, code in marks:
        if code not in contract.NOTE_START_CODES:
            continue
        if note not in rows:
            raise ScriptError(f"the program announces note {note} (event {code}) at program time {t:.3f} s, "
                              "but the header's note table has no such note; not sent", path=path,
                              where=Where(time_s=t - header.program_start_s))
        started.setdefault(note, (t, code))
    for row in header.notes:
        place = Where(row.index, row.bar, row.beat, row.onset_s)
        if row.planned_onset_s is not None and row.planned_onset_s < row.onset_s - ONSET_TOLERANCE_S:
            # the compiler starts a note late when it must, never early: the table was edited
            raise ScriptError(f"the header's note table plans note {row.index} ({row.name}) "
                              f"{(row.onset_s - row.planned_onset_s) * 1000:.0f} ms before its score onset "
                              f"{row.onset_s:.3f} s, which cellocc never writes; not sent", path=path, where=place)
        if row.index not in started:
            raise ScriptError(f"note {row.index} ({row.name}) never starts: the program writes no note-start "
                              f"event for it; not sent", path=path, where=place)
        t, code = started[row.index]
        if contract.BY_CODE[code].strings[0].value != row.string:
            raise ScriptError(f"note {row.index} ({row.name}) is in the table on the {row.string} string, but the "
                              f"program starts it with event {code} ({contract.BY_CODE[code].label}); "
                              "not sent", path=path, where=place)
        planned = row.planned_onset_s if row.planned_onset_s is not None else row.onset_s
        err = t - header.program_start_s - planned
        if abs(err) > ONSET_TOLERANCE_S:
            raise ScriptError(f"note {row.index} ({row.name}) starts {abs(err) * 1000:.0f} ms "
                              f"{'late' if err > 0 else 'early'} against the header's note table (planned "
                              f"{planned:.3f} s, tolerance {ONSET_TOLERANCE_S * 1000:.0f} ms); not sent",
                              path=path, where=place)


def _where(header: ScriptHeader | None, marks: list[tuple[float, int, int]], t_program_s: float) -> Where | None:
    """The note the registers announced last before program time t, and t on the score clock."""
    if header is None:
        return None
    t_score = t_program_s - header.program_start_s
    row = _row(header, marks[-1][1]) if marks else None
    if row is None:
        return Where(time_s=t_score)
    return Where(row.index, row.bar, row.beat, t_score)


def _row(header: ScriptHeader, note: int) -> NoteRow | None:
    return next((r for r in header.notes if r.index == note), None)
