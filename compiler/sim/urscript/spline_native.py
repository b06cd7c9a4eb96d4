"""A native run of the spline helper `cellocc_spline(d, m)` (docs/continuous_motion.md).

Interpreted statement by statement, the helper costs about 60 statements and a speedj a tick:
roughly real time. This runs the same computation, in the same floating-point order, as one loop
compiled with numba (each frame depends on the one before: the speed-mode model's ramp), and
hands the controller one speedj Motion per stretch between register writes, so the frames,
registers, errors and their times are those of the interpreted run (tests/spline compares the two
frame by frame). It is used only where it cannot differ (and numba is there):
- the program's helper text (cellocc_amax and cellocc_spline, with their comments) is byte-identical
  to the backend's (compiler/backend/spline_source.py), found at the functions' own lines;
- the call is `cellocc_spline(d, m)` with two positional lists the helper reads without error:
  d of finite numbers, knots of 19 with positive tick counts; m of int32 ints, ticks >= 0, ending -1;
- the speed-mode model has no speed scaling (each speedj is then one frame).
Anything else runs interpreted, so an edited or unusual script is checked as written.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Generator
from typing import TYPE_CHECKING

import numpy as np

from compiler import contract
from compiler.backend.spline_source import KNOT_ITEMS, MARK_ITEMS, helper_source
from compiler.sim.urscript import nodes as n
from compiler.sim.urscript import twist_native
from compiler.sim.urscript.errors import JointLimitError
from compiler.sim.urscript.moves import plan_speedj
from compiler.sim.urscript.speed_control import Frames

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
            first = amax.line - _AMAX  # 1-based
            prog = interp.program
            ok = (first >= 1 and first + len(HELPER_LINES) - 1 <= prog.n_lines
                  and fdef.line == amax.line + _SPLINE - _AMAX
                  and all(prog.source_line(first + k) == ln for k, ln in enumerate(HELPER_LINES)))
            self._checked[key] = ok
        return ok

    def run(self, interp: "Interpreter", fdef: n.FuncDef, call: n.Call, args: list, kwargs: dict
            ) -> Generator | None:
        if (fdef.name != "cellocc_spline" or kwargs or len(args) != 2 or self.ctl.speed_model.speed_scaling != 1.0
                or not self._helpers_intact(interp, fdef)):
            return None
        d, m = args
        if not _valid_data(d) or not _valid_marks(m) or _kernel() is None:
            return None
        return self._run(interp, fdef, np.array(d, dtype=float), m)

    def _run(self, interp: "Interpreter", fdef: n.FuncDef, d: np.ndarray, m: list) -> Generator:
        ctl = self.ctl
        write = interp.functions["write_output_integer_register"].fn
        reg_note, reg_event = contract.REGISTER_NOTE_INDEX, contract.REGISTER_EVENT  # HELPER_LINES' own
        line = fdef.line + _SPEEDJ - _SPLINE
        col = HELPER_LINES[_SPEEDJ].index("speedj(") + 1
        dt = ctl.period_s
        knots = d.reshape(-1, KNOT_ITEMS)
        total = int(knots[1:, 0].sum())  # ticks of the call (the knots' tick counts are whole, > 0)
        # the first knot's q0 is get_target_joint_positions(): the speed state's target, or at rest the arm
        st = ctl.enter_speed_mode()
        # the speed-mode state as arrays the kernel steps in place: target q, speed, the last command,
        # the dead time's delay line (a ring from pos[2]); pos = (knot row, tick in it, ring head)
        q_t, v, last = st.q_rad.copy(), st.v_rad_s.copy(), knots[0, 7:13].copy()
        ring = np.array([np.stack(x) for x in st.pending]).reshape(len(st.pending), 3, 6)
        coef = np.zeros((5, 6))
        pos = np.zeros(3, dtype=np.int64)  # row 0 holds only the first v0, a0: the kernel starts row 1
        kernel = _kernel()
        tick = mi = 0
        while tick < total:
            while m[mi] == tick:
                write(reg_note, m[mi + 1])
                write(reg_event, m[mi + 2])
                mi += MARK_ITEMS
            nxt = m[mi] if m[mi] > tick else total  # -1 ends the marks
            count = min(total, nxt, tick + MAX_RUN_FRAMES) - tick
            out = np.empty((6, count, 6))
            kernel(knots, pos, coef, q_t, v, last, ring, dt, MIN_A, out)
            tick += count
            st.q_rad, st.v_rad_s = q_t.copy(), v.copy()
            h = int(pos[2])
            st.pending = deque((ring[j, 0].copy(), ring[j, 1].copy(), ring[j, 2].copy())
                               for j in (list(range(h, len(ring))) + list(range(h))))
            frames = Frames(out[0], out[1], out[2], out[3], out[4])
            motion = plan_speedj(ctl.kinematics, ctl.tcp_correction, frames, out[5, -1].copy(), count * dt,
                                 ctl.frame_start_s, line)
            interp.statements_this_tick = 0
            yield motion
            interp.statements_this_tick = 0
            if motion.stop is not None:
                s = motion.stop
                raise JointLimitError(s.message, kind="speedj", joint=s.joint, value_rad=s.value_rad,
                                      bound_rad=s.bound_rad, path=interp.program.path, line=line, col=col,
                                      source_line=interp.program.source_line(line), time_s=interp.now_s())
        return None


def _frames(knots: np.ndarray, pos: np.ndarray, coef: np.ndarray, q_t: np.ndarray, v: np.ndarray,
            last: np.ndarray, ring: np.ndarray, dt: float, min_a: float, out: np.ndarray) -> None:
    """out.shape[1] ticks of the helper from pos (row, tick in the row, ring head), each the helper's
    command (cellocc_amax's a) run through speed_control.speedj_frames for one frame without speed
    scaling, in its operations' order; the state (pos, coef, q_t, v, last, ring) is stepped in place.
    out (6, n, 6): the arm's q, qd, qdd, the target q and qd, the command."""
    qd = np.empty(6)
    delta = np.empty(6)
    v1 = np.empty(6)
    dead = ring.shape[0]
    row, k, head = pos[0], pos[1], pos[2]
    for i in range(out.shape[1]):
        if row == 0 or k == knots[row, 0]:  # the next knot: its q0 is the target where the last one ended
            # v0, a0 and the helper's e3, e4, e5, operation by operation as the helper computes them
            # (scalars per joint: IEEE gives numpy's vector results to the bit)
            T = knots[row + 1, 0] * dt
            T2 = T * T
            for j in range(6):
                v0, a0 = knots[row, 7 + j], knots[row, 13 + j]
                q1, v1j, a1 = knots[row + 1, 1 + j], knots[row + 1, 7 + j], knots[row + 1, 13 + j]
                coef[0, j] = v0
                coef[1, j] = a0
                coef[2, j] = 3.0 * (20.0 * (q1 - q_t[j]) - 3.0 * a0 * T2 + a1 * T2 - 12.0 * v0 * T
                                    - 8.0 * v1j * T) / (2.0 * T2 * T)
                coef[3, j] = 4.0 * (30.0 * (q_t[j] - q1) + 3.0 * a0 * T2 - 2.0 * a1 * T2 + 16.0 * v0 * T
                                    + 14.0 * v1j * T) / (2.0 * T2 * T2)
                coef[4, j] = 5.0 * (12.0 * (q1 - q_t[j]) - a0 * T2 + a1 * T2 - 6.0 * v0 * T
                                    - 6.0 * v1j * T) / (2.0 * T2 * T2 * T)
            row += 1
            k = 0
        k += 1
        t = k * dt
        lead_cmd = 0.0
        for j in range(6):
            qd[j] = coef[0, j] + t * (coef[1, j] + t * (coef[2, j] + t * (coef[3, j] + t * coef[4, j])))
            lead_cmd = max(lead_cmd, abs(qd[j] - last[j]))
        a = max(min_a, lead_cmd) / dt
        lead = 0.0
        for j in range(6):
            delta[j] = qd[j] - v[j]
            lead = max(lead, abs(delta[j]))
        hk = dt
        ramp_s = lead / a
        for j in range(6):
            v0j = v[j]
            if ramp_s >= hk:
                v1[j] = v0j + delta[j] * (hk / ramp_s) if ramp_s > 0 else v0j
                dq = hk * (v0j + v1[j]) / 2
            else:
                v1[j] = qd[j]
                dq = ramp_s * (v0j + v1[j]) / 2 + (hk - ramp_s) * v1[j]
            q_t[j] = q_t[j] + dq
        f = hk / dt
        for j in range(6):
            new_qd, new_qdd = f * v1[j], f * (v1[j] - v[j]) / dt
            if dead:
                out[0, i, j], out[1, i, j], out[2, i, j] = ring[head, 0, j], ring[head, 1, j], ring[head, 2, j]
                ring[head, 0, j], ring[head, 1, j], ring[head, 2, j] = q_t[j], new_qd, new_qdd
            else:
                out[0, i, j], out[1, i, j], out[2, i, j] = q_t[j], new_qd, new_qdd
            out[3, i, j], out[4, i, j], out[5, i, j] = q_t[j], f * v1[j], qd[j]
            v[j] = v1[j]
            last[j] = qd[j]
        if dead:
            head = (head + 1) % dead
    pos[0], pos[1], pos[2] = row, k, head


_compiled: list = []


def _kernel():
    """_frames compiled with numba (cached on disk: compiled once per install, about 10 s; loading it
    costs about 1 s of CPU and 100 MB, once per process), or None without numba. The emulator loads
    it before it serves (`warm`): compiled inside a running program, it would stall the controller's
    clock."""
    if not _compiled:
        try:
            import numba
        except ModuleNotFoundError:  # a dependency; without it the helper is interpreted as written
            return None
        kernel = numba.njit(cache=True, nogil=True, fastmath=False)(_frames)
        knots = np.zeros((2, KNOT_ITEMS))
        knots[1, 0] = 1.0
        # the first call loads it from the cache (or compiles it): once, here
        kernel(knots, np.zeros(3, dtype=np.int64), np.zeros((5, 6)), np.zeros(6), np.zeros(6), np.zeros(6),
               np.zeros((2, 3, 6)), 0.002, MIN_A, np.empty((6, 1, 6)))
        _compiled.append(kernel)
    return _compiled[0]


def _valid_data(d: object) -> bool:
    if not isinstance(d, list) or len(d) < 2 * KNOT_ITEMS or len(d) % KNOT_ITEMS:
        return False
    if not set(map(type, d)) <= {int, float} or not np.all(np.isfinite(np.array(d, dtype=float))):
        return False
    return all(d[i] > 0 for i in range(KNOT_ITEMS, len(d), KNOT_ITEMS))


def _valid_marks(m: object) -> bool:
    if not isinstance(m, list) or not m or (len(m) - 1) % MARK_ITEMS or m[-1] != -1:
        return False
    if not all(type(x) is int and -_INT32 <= x < _INT32 for x in m):
        return False
    return all(m[j] >= 0 for j in range(0, len(m) - 1, MARK_ITEMS))


def warm() -> None:
    """Load (or compile) the native kernels now: this one and speedj's TCP twist (twist_native)."""
    _kernel()
    twist_native.warm()
