"""Run a cellocc script through the URScript interpreter and keep every 2 ms sample.

The trace is what an RTDE log of the real controller would hold: joint
positions, speeds and accelerations, TCP speed and the two registers the
program writes, one row per control period. No dynamics, no MuJoCo.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from compiler.backend.header import ScriptHeader
from compiler.errors import ScriptError
from compiler.kinematics.ur5e import UR5eModel
from compiler.sim.urscript import Controller, URScriptRuntimeError, parse_program

# The replay gives up this long [s] after the program's planned end.
OVERRUN_ALLOWANCE_S = 60.0


@dataclass(frozen=True, slots=True)
class Trace:
    """Samples k = 0..n-1 at time_s[k] = (k + 1)·period_s on the program clock.

    q_rad, qd_rad_s, qdd_rad_s2 (n, 6); tcp_speed (n, 6) [m/s, rad/s] in the
    base frame; note_index, event (n,) the registers after that sample's frame;
    error: the runtime error that stopped the program, if any.
    """

    period_s: float
    time_s: NDArray[np.float64]
    q_rad: NDArray[np.float64]
    qd_rad_s: NDArray[np.float64]
    qdd_rad_s2: NDArray[np.float64]
    tcp_speed: NDArray[np.float64]
    note_index: NDArray[np.int64]
    event: NDArray[np.int64]
    error: URScriptRuntimeError | None

    @property
    def n(self) -> int:
        return len(self.time_s)


def replay(
    text: str, path: str, header: ScriptHeader, model: UR5eModel, q_init_rad: NDArray[np.float64],
    period_s: float, payload_kg: float, payload_cog_m: NDArray[np.float64],
) -> Trace:
    """Step the program until it ends (or fails); ScriptError if it cannot be parsed or never ends."""
    prog = parse_program(text, path)
    ctl = Controller(prog, kinematics=model, q_init=q_init_rad, period_s=period_s,
                     payload_kg=payload_kg, payload_cog_m=payload_cog_m)
    planned_s = float(header.fields.get("program-duration-s", header.program_start_s + header.duration_s))
    max_ticks = int((planned_s + OVERRUN_ALLOWANCE_S) / period_s)
    r_note, r_event = header.register_note_index, header.register_event
    regs = ctl.int_registers
    q, qd, qdd, tw, note, event = [], [], [], [], [], []
    ticks = 0
    while not ctl.finished:
        block = ctl.step_block()  # a whole move or wait at a time: the registers hold still in it
        if block is None:
            break
        q.append(block.q)
        qd.append(block.qd)
        qdd.append(block.qdd)
        tw.append(block.tcp_speed)
        note.append(np.full(block.n, regs[r_note], dtype=np.int64))
        event.append(np.full(block.n, regs[r_event], dtype=np.int64))
        ticks += block.n
        if ticks > max_ticks:
            raise ScriptError(f"the program did not end within {planned_s + OVERRUN_ALLOWANCE_S:.0f} s", path=path)
    if not q:
        raise ScriptError("the program makes no move", path=path)
    q, qd, qdd, tw = (np.concatenate(a) for a in (q, qd, qdd, tw))
    note, event = np.concatenate(note), np.concatenate(event)
    n = len(q)
    return Trace(
        period_s=period_s,
        time_s=np.arange(1, n + 1) * period_s,
        q_rad=q,
        qd_rad_s=qd,
        qdd_rad_s2=qdd,
        tcp_speed=tw,
        note_index=note,
        event=event,
        error=ctl.error,
    )
