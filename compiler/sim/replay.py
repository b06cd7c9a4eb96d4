"""Run a cellocc script through the URScript interpreter, 2 ms samples a chunk at a time.

The samples are what an RTDE log of the real controller would hold: joint
positions, speeds and accelerations, TCP speed and the two registers the
program writes, one row per control period. No dynamics, no MuJoCo.
`Replay.chunks()` yields them CHUNK_SAMPLES at a time (the last chunk may be
shorter), so verify keeps running figures and its memory does not grow with
the program; `replay()` joins every chunk into one Trace, for short programs
and tests.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from compiler.backend.header import ScriptHeader
from compiler.errors import ScriptError
from compiler.kinematics.ur5e import UR5eModel
from compiler.sim.urscript import (Controller, SpeedControlModel, URScriptRuntimeError, URScriptSyntaxError,
                                   parse_program)

# The replay gives up this long [s] after the program's planned end.
OVERRUN_ALLOWANCE_S = 60.0
# Samples per chunk: 65.5 s of program at 2 ms, some 50 MB of working arrays in verify.
CHUNK_SAMPLES = 1 << 15


@dataclass(frozen=True, slots=True)
class Trace:
    """Samples k = k0..k0+n-1 at time_s = (k + 1)·period_s on the program clock.

    q_rad, qd_rad_s, qdd_rad_s2 (n, 6); tcp_speed (n, 6) [m/s, rad/s] in the
    base frame; note_index, event (n,) the registers after that sample's frame;
    error: the runtime error that stopped the program, in a whole trace from
    `replay()` (a chunk has None: the error is `Replay.error` once all are out).
    """

    period_s: float
    k0: int
    time_s: NDArray[np.float64]
    q_rad: NDArray[np.float64]
    qd_rad_s: NDArray[np.float64]
    qdd_rad_s2: NDArray[np.float64]
    tcp_speed: NDArray[np.float64]
    note_index: NDArray[np.int64]
    event: NDArray[np.int64]
    error: URScriptRuntimeError | None = None
    # the controller's target and its speed (n, 6) (RTDE target_q, target_qd); None: not recorded
    target_q_rad: NDArray[np.float64] | None = None
    target_qd_rad_s: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        return len(self.time_s)


class Replay:
    """One run of a program; `chunks()` steps it to its end (or failure), then `error` and `samples` hold.

    ScriptError if the program cannot be parsed (one line: FILE:line L col C: ...), makes no move
    or does not end within OVERRUN_ALLOWANCE_S of its planned end.
    """

    def __init__(self, text: str, path: str, header: ScriptHeader, model: UR5eModel,
                 q_init_rad: NDArray[np.float64], period_s: float, payload_kg: float,
                 payload_cog_m: NDArray[np.float64], chunk_samples: int = CHUNK_SAMPLES,
                 speed_model: SpeedControlModel = SpeedControlModel()):
        try:
            prog = parse_program(text, path)
        except URScriptSyntaxError as exc:
            raise ScriptError(exc.detail, path=f"{path}:line {exc.line} col {exc.col}") from None
        self._ctl = Controller(prog, kinematics=model, q_init=q_init_rad, period_s=period_s,
                               payload_kg=payload_kg, payload_cog_m=payload_cog_m, speed_model=speed_model)
        self._path = path
        self._header = header
        self._chunk = int(chunk_samples)
        self.period_s = float(period_s)
        self.samples = 0
        self.error: URScriptRuntimeError | None = None

    def chunks(self) -> Iterator[Trace]:
        ctl, header = self._ctl, self._header
        planned_s = float(header.fields.get("program-duration-s", header.program_start_s + header.duration_s))
        max_ticks = int((planned_s + OVERRUN_ALLOWANCE_S) / self.period_s)
        r_note, r_event = header.register_note_index, header.register_event
        regs = ctl.int_registers
        parts: list[tuple] = []
        buffered = 0
        while True:
            block = ctl.step_block()  # a whole move or wait at a time: the registers hold still in it
            if block is None:
                break
            if self.samples + buffered + block.n > max_ticks:
                raise ScriptError(f"the program did not end within {planned_s + OVERRUN_ALLOWANCE_S:.0f} s",
                                  path=self._path)
            note, event = regs[r_note], regs[r_event]
            i = 0
            while i < block.n:  # a long wait or move spans chunks
                take = min(block.n - i, self._chunk - buffered)
                sl = slice(i, i + take)
                parts.append((block.q[sl], block.qd[sl], block.qdd[sl], block.tcp_speed[sl], note, event, take,
                              block.target_q[sl], block.target_qd[sl]))
                buffered += take
                i += take
                if buffered == self._chunk:
                    # the parts (views that keep whole moves alive) are let go before verify measures the chunk
                    chunk, parts, buffered = self._join(parts), [], 0
                    yield chunk
                    del chunk
        if parts:
            chunk, parts = self._join(parts), []
            yield chunk
        if self.samples == 0:
            raise ScriptError("the program makes no move", path=self._path)
        self.error = ctl.error

    def _join(self, parts: list[tuple]) -> Trace:
        k0 = self.samples
        n = sum(p[6] for p in parts)
        self.samples += n
        q, qd, qdd, tw, tq, tqd = (np.concatenate([p[j] for p in parts]) for j in (0, 1, 2, 3, 7, 8))
        note = np.repeat(np.array([p[4] for p in parts], dtype=np.int64), [p[6] for p in parts])
        event = np.repeat(np.array([p[5] for p in parts], dtype=np.int64), [p[6] for p in parts])
        return Trace(self.period_s, k0, np.arange(k0 + 1, k0 + n + 1) * self.period_s, q, qd, qdd, tw, note, event,
                     target_q_rad=tq, target_qd_rad_s=tqd)


def replay(text: str, path: str, header: ScriptHeader, model: UR5eModel, q_init_rad: NDArray[np.float64],
           period_s: float, payload_kg: float, payload_cog_m: NDArray[np.float64]) -> Trace:
    """The whole program as one Trace, with its runtime error (memory grows with the program: for short
    programs and tests; verify takes `Replay.chunks()`)."""
    run = Replay(text, path, header, model, q_init_rad, period_s, payload_kg, payload_cog_m)
    chunks = list(run.chunks())
    cat = [np.concatenate([getattr(c, f) for c in chunks]) for f in
           ("time_s", "q_rad", "qd_rad_s", "qdd_rad_s2", "tcp_speed", "note_index", "event")]
    tq, tqd = (np.concatenate([getattr(c, f) for c in chunks]) for f in ("target_q_rad", "target_qd_rad_s"))
    return Trace(period_s, 0, *cat, error=run.error, target_q_rad=tq, target_qd_rad_s=tqd)
