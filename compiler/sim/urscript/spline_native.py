"""A native run of the spline helper `cellocc_spline(d, m)` (docs/continuous_motion.md).

Interpreted statement by statement, the helper costs about 60 statements and a speedj a tick:
roughly real time. This runs the same computation in Python with numpy, in the same floating-point
order, and hands the controller one speedj Motion per stretch between register writes, so the
frames, registers, errors and their times are those of the interpreted run (tests/spline compares
the two frame by frame). It is used only where it cannot differ:
- the program's helper text (cellocc_amax and cellocc_spline, with their comments) is byte-identical
  to the backend's (compiler/backend/spline_source.py), found at the functions' own lines;
- the call is `cellocc_spline(d, m)` with two positional lists the helper reads without error:
  d of finite numbers, knots of 19 with positive tick counts; m of int32 ints, ticks >= 0, ending -1;
- the speed-mode model has no speed scaling (each speedj is then one frame).
Anything else runs interpreted, so an edited or unusual script is checked as written.
"""
from __future__ import annotations

from collections.abc import Generator
from typing import TYPE_CHECKING

import numpy as np

from compiler import contract
from compiler.backend.spline_source import KNOT_ITEMS, MARK_ITEMS, helper_source
from compiler.sim.urscript import nodes as n
from compiler.sim.urscript.errors import JointLimitError
from compiler.sim.urscript.moves import plan_speedj
from compiler.sim.urscript.speed_control import Frames, speedj_frames
from compiler.sim.urscript.values import is_number

if TYPE_CHECKING:
    from compiler.sim.urscript.controller import Controller
    from compiler.sim.urscript.interpreter import Interpreter

HELPER_LINES = tuple(helper_source().splitlines())
_AMAX = HELPER_LINES.index("  def cellocc_amax(v):")
_SPLINE = HELPER_LINES.index("  def cellocc_spline(d, m):")
_SPEEDJ = next(i for i, ln in enumerate(HELPER_LINES) if ln.strip().startswith("speedj("))
_INT32 = 2**31
# Frames in one Motion at most (a long stretch without marks is handed over in pieces).
MAX_RUN_FRAMES = 5000
MIN_A = 0.000001  # cellocc_amax's floor, as the helper writes it


class SplineNative:
    """`run(interp, fdef, call, args, kwargs)`: a generator of the call's Waits, or None to interpret."""

    def __init__(self, ctl: "Controller"):
        self.ctl = ctl
        self._checked: dict[tuple[int, int], bool] = {}

    def _helpers_intact(self, interp: "Interpreter", fdef: n.FuncDef) -> bool:
        amax = interp.user_functions.get("cellocc_amax")
        if amax is None:
            return False
        key = (id(amax), id(fdef))
        ok = self._checked.get(key)
        if ok is None:
            first = amax.line - 1 - _AMAX
            lines = interp.program.source_lines
            ok = (first >= 0 and fdef.line == amax.line + _SPLINE - _AMAX
                  and tuple(lines[first:first + len(HELPER_LINES)]) == HELPER_LINES)
            self._checked[key] = ok
        return ok

    def run(self, interp: "Interpreter", fdef: n.FuncDef, call: n.Call, args: list, kwargs: dict
            ) -> Generator | None:
        if (fdef.name != "cellocc_spline" or kwargs or len(args) != 2 or self.ctl.speed_model.speed_scaling != 1.0
                or not self._helpers_intact(interp, fdef)):
            return None
        d, m = args
        if not _valid_data(d) or not _valid_marks(m):
            return None
        return self._run(interp, fdef, np.array(d, dtype=float), m)

    def _run(self, interp: "Interpreter", fdef: n.FuncDef, d: np.ndarray, m: list) -> Generator:
        ctl = self.ctl
        write = interp.functions["write_output_integer_register"].fn
        target = interp.functions["get_target_joint_positions"].fn
        reg_note, reg_event = contract.REGISTER_NOTE_INDEX, contract.REGISTER_EVENT  # HELPER_LINES' own
        line = fdef.line + _SPEEDJ - _SPLINE
        col = HELPER_LINES[_SPEEDJ].index("speedj(") + 1
        dt = ctl.period_s
        v0, a0 = d[7:13], d[13:19]
        last = v0
        tick = mi = 0
        frames: list[Frames] = []
        cmds: list[np.ndarray] = []

        def flush() -> Generator:
            if not frames:
                return
            joined = Frames(*(np.concatenate([getattr(f, k) for f in frames])
                              for k in ("q", "qd", "qdd", "target_q", "target_qd")))
            motion = plan_speedj(ctl.kinematics, ctl.tcp_correction, joined, cmds[-1], len(frames) * dt,
                                 ctl.frame_start_s, line)
            frames.clear()
            cmds.clear()
            interp.statements_this_tick = 0
            yield motion
            interp.statements_this_tick = 0
            if motion.stop is not None:
                s = motion.stop
                raise JointLimitError(s.message, kind="speedj", joint=s.joint, value_rad=s.value_rad,
                                      bound_rad=s.bound_rad, path=interp.program.path, line=line, col=col,
                                      source_line=interp.program.source_line(line), time_s=interp.now_s())

        for i in range(KNOT_ITEMS, len(d), KNOT_ITEMS):
            nk = d[i]
            T = nk * dt
            T2 = T * T
            q0 = np.array(target(), dtype=float)
            q1, v1, a1 = d[i + 1:i + 7], d[i + 7:i + 13], d[i + 13:i + 19]
            # the helper's expressions, operation by operation
            e3 = 3.0 * (20.0 * (q1 - q0) - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * T - 8.0 * v1 * T) / (2.0 * T2 * T)
            e4 = 4.0 * (30.0 * (q0 - q1) + 3.0 * a0 * T2 - 2.0 * a1 * T2 + 16.0 * v0 * T + 14.0 * v1 * T) / (2.0 * T2 * T2)
            e5 = 5.0 * (12.0 * (q1 - q0) - a0 * T2 + a1 * T2 - 6.0 * v0 * T - 6.0 * v1 * T) / (2.0 * T2 * T2 * T)
            k = 0
            while k < nk:
                if m[mi] == tick:
                    yield from flush()
                    while m[mi] == tick:
                        write(reg_note, m[mi + 1])
                        write(reg_event, m[mi + 2])
                        mi += MARK_ITEMS
                k += 1
                tick += 1
                t = k * dt
                qd = v0 + t * (a0 + t * (e3 + t * (e4 + t * e5)))
                a = max(MIN_A, float(np.abs(qd - last).max())) / dt
                frames.append(speedj_frames(ctl.enter_speed_mode(), ctl.speed_model, qd, a, dt, dt))
                cmds.append(qd)
                last = qd
                if len(frames) >= MAX_RUN_FRAMES:
                    yield from flush()
            v0, a0 = v1, a1
        yield from flush()
        return None


def _valid_data(d: object) -> bool:
    if not isinstance(d, list) or len(d) < 2 * KNOT_ITEMS or len(d) % KNOT_ITEMS:
        return False
    if not all(is_number(x) for x in d) or not np.all(np.isfinite(np.array(d, dtype=float))):
        return False
    return all(d[i] > 0 for i in range(KNOT_ITEMS, len(d), KNOT_ITEMS))


def _valid_marks(m: object) -> bool:
    if not isinstance(m, list) or not m or (len(m) - 1) % MARK_ITEMS or m[-1] != -1:
        return False
    if not all(type(x) is int and -_INT32 <= x < _INT32 for x in m):
        return False
    return all(m[j] >= 0 for j in range(0, len(m) - 1, MARK_ITEMS))
