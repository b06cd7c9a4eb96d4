"""A simulated UR controller running one URScript program, one 2 ms tick at a time.

Frame rule: each `step()` is one control period [t, t + period). If the
program is not blocked, it runs first, at time t, until it blocks (a move,
sleep or sync) or ends; the statements in between take no time. Then the
arm advances one period and the state is that at t + period (the RTDE
sample). So a register written just before a move shows in the move's
first sample; the statement after a move runs in the frame that starts when
the move has arrived, and shows one period later. A move of duration T, or
a sleep of T, occupies ceil(T / period) frames. `stopj`/`stopl` find the arm
at rest (every move runs to its end, there are no blends or threads) and
return at once. In moves the arm tracks perfectly (target_q == q); under speedj it follows the
speed-mode model (speed_control.py: the call's acceleration, a dead time, speed scaling).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.errors import ScriptError
from compiler.kinematics.pose import matrix_to_pose, pose_to_matrix
from compiler.sim.urscript.errors import URScriptRuntimeError
from compiler.sim.urscript.interpreter import Interpreter
from compiler.sim.urscript.moves import Hold, Kinematics, MoveInfo, Motion
from compiler.sim.urscript.nodes import Program
from compiler.sim.urscript.robot_functions import robot_functions
from compiler.sim.urscript.speed_control import SpeedControlModel, SpeedState
from compiler.sim.urscript.spline_native import SplineNative
from compiler.sim.urscript.values import BuiltinError

N_INT_REGISTERS = 48
N_DOUBLE_REGISTERS = 48
N_BOOL_REGISTERS = 128
# Statements one frame may run without blocking before the program is stopped.
MAX_STATEMENTS_PER_TICK = 100_000


class Controller:
    """Runs `program` on an arm model `kinematics` starting at joints q_init (6,) [rad].

    State after each tick (arrays (6,), read-only): time_s, q, qd, qdd, target_q, target_qd
    [rad, rad/s, rad/s², rad, rad/s], tcp_pose [m, rad] and tcp_speed [m/s, rad/s] of the
    active TCP in the base frame; int/double/bool output registers; tcp_offset
    (flange->TCP pose set by set_tcp, initially the model's TCP), payload_kg,
    payload_cog_m (3,); messages [(time_s, text)] from textmsg and popup;
    current_move (the MoveInfo whose sample this tick is, or None); finished;
    error (a URScriptRuntimeError with line and time, or None; a JointLimitError when a move was cut
    short on the sample before a joint limit).
    """

    def __init__(
        self,
        program: Program,
        kinematics: Kinematics,
        q_init: ArrayLike,
        period_s: float = 0.002,
        *,
        payload_kg: float = 0.0,
        payload_cog_m: ArrayLike = (0.0, 0.0, 0.0),
        max_statements_per_tick: int = MAX_STATEMENTS_PER_TICK,
        speed_model: SpeedControlModel = SpeedControlModel(),
        native_splines: bool = True,
    ):
        q0 = np.array(q_init, dtype=float)
        if q0.shape != (6,) or not np.isfinite(q0).all():
            raise ScriptError(f"q_init must be 6 finite joint angles [rad], got {q_init!r}")
        if not period_s > 0:
            raise ScriptError(f"period_s must be > 0, got {period_s}")
        cog = np.array(payload_cog_m, dtype=float)
        if cog.shape != (3,) or not np.isfinite(cog).all() or not np.isfinite(payload_kg):
            raise ScriptError(f"payload_cog_m must be 3 finite numbers [m], got {payload_cog_m!r}")
        self.program = program
        self.kinematics = kinematics
        self.period_s = float(period_s)
        self._tick = 0
        self.time_s = 0.0
        self.int_registers = [0] * N_INT_REGISTERS
        self.double_registers = [0.0] * N_DOUBLE_REGISTERS
        self.bool_registers = [False] * N_BOOL_REGISTERS
        self.tcp_offset = _frozen(matrix_to_pose(np.asarray(kinematics.T_flange_tcp, dtype=float)))
        self._T_model_tcp_inv = np.linalg.inv(kinematics.T_flange_tcp)
        self._C = np.eye(4)  # T_modeltcp_activetcp
        self.payload_kg = float(payload_kg)
        self.payload_cog_m = _frozen(cog)
        self.messages: list[tuple[float, str]] = []
        self.current_move: MoveInfo | None = None
        self.finished = False
        self.error: URScriptRuntimeError | None = None
        self._zero = _frozen(np.zeros(6))
        self.q = _frozen(q0)
        self.target_q = self.q
        self.qd = self.qdd = self.tcp_speed = self.target_qd = self._zero
        self._tcp_pose: NDArray[np.float64] | None = None  # FK of q, computed when first read (tcp_pose)
        self._tcp_pose_batched = False  # computed as a batch of one (a block's last frame, as a move's frames)
        self._motion: Motion | None = None
        self._motion_tcp_pose: NDArray[np.float64] | None = None  # (n, 6), once step() shows the move
        self._k = 0
        self._hold_ticks = 0
        self._program_done = False
        self.speed_model = speed_model
        self.speed_state: SpeedState | None = None  # in speed mode (speedj) since the last move or wait
        natives = {"cellocc_spline": SplineNative(self).run} if native_splines else {}
        self._interp = Interpreter(program, robot_functions(self), lambda: self.frame_start_s, max_statements_per_tick,
                                   natives)
        self._thread = self._interp.run()

    # -- clock and kinematics helpers (also used by the robot functions) --------
    @property
    def frame_start_s(self) -> float:
        """Program clock [s] at which statements run in the current frame."""
        return self._tick * self.period_s

    @property
    def statement_line(self) -> int:
        """Script line of the statement being executed (or last executed)."""
        return self._interp.line

    def _pose_of(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        return _frozen(matrix_to_pose(self.kinematics.fk_batch(q[None])[0] @ self._C))

    def _poses_of(self, Q: NDArray[np.float64]) -> NDArray[np.float64]:
        """TCP poses (n, 6) of joints Q (n, 6). A move's are computed here rather than planned,
        as whole-move stepping shows only the last; set_tcp cannot run while it moves."""
        return _frozen(matrix_to_pose(self.kinematics.fk_batch(Q) @ self._C))

    def active_to_model(self, T_base_active: NDArray[np.float64]) -> NDArray[np.float64]:
        """T_base_tcp of the active TCP (4, 4) -> T_base_tcp of the model's TCP."""
        return T_base_active @ np.linalg.inv(self._C)

    @property
    def tcp_pose(self) -> NDArray[np.float64]:
        """The active TCP's pose (6,) after the last tick: FK of q, once asked for (a replay stepping
        whole speedj stretches reads it only where a move starts)."""
        if self._tcp_pose is None:
            # the arithmetic of where it was left (a batch of one is not always the single pose to the bit,
            # and the next movel starts from it: the emulator's tick-by-tick run must match the replay's)
            self._tcp_pose = self._poses_of(self.q[None])[0] if self._tcp_pose_batched else self._pose_of(self.q)
        return self._tcp_pose

    def set_active_tcp(self, tcp_pose: NDArray[np.float64]) -> None:
        self.tcp_offset = _frozen(tcp_pose.copy())
        self._C = self._T_model_tcp_inv @ pose_to_matrix(tcp_pose)
        self._tcp_pose, self._tcp_pose_batched = None, False

    def enter_speed_mode(self) -> SpeedState:
        if self.speed_state is None:
            self.speed_state = SpeedState.at_rest(np.array(self.q), self.speed_model)
        return self.speed_state

    def leave_speed_mode(self, fn: str) -> None:
        """Before a move or wait: the arm must be at rest; it is put on the target, which it trails by
        the dead time (at rest, by what the last dead_time_ticks frames of the stop moved)."""
        st = self.speed_state
        if st is None:
            return
        if not st.at_rest_now:
            raise BuiltinError(f"{fn}() while speedj still moves the arm ({float(np.abs(st.v_rad_s).max()):.3g} "
                               "rad/s): end speed motion at rest (speedj to zero, or stopj) first")
        self.speed_state = None
        self.q = self.target_q = _frozen(st.q_rad.copy())
        self._tcp_pose, self._tcp_pose_batched = None, False

    @property
    def tcp_correction(self) -> NDArray[np.float64]:
        """T_modeltcp_activetcp (4, 4)."""
        return self._C

    # -- running ------------------------------------------------------------------
    def step(self) -> bool:
        """Advance one control period. Returns False once the program has finished (or failed)."""
        if self.finished:
            return False
        if self._motion is None and self._hold_ticks == 0 and not self._program_done:
            self._resume()
        self._tick += 1
        self.time_s = self._tick * self.period_s
        m = self._motion
        if m is not None:
            k = self._k
            if self._motion_tcp_pose is None:
                self._motion_tcp_pose = self._poses_of(m.q)
            self.q = m.q[k]
            self.target_q = m.q[k] if m.target_q is None else m.target_q[k]
            self.qd, self.qdd = m.qd[k], m.qdd[k]
            self.target_qd = m.qd[k] if m.target_qd is None else m.target_qd[k]
            self._tcp_pose, self.tcp_speed = self._motion_tcp_pose[k], m.tcp_speed[k]
            self.current_move = m.info
            self._k = k + 1
            if self._k == m.n_ticks:
                self._motion = None
        else:
            self.qd = self.qdd = self.tcp_speed = self.target_qd = self._zero
            self.current_move = None
            if self._hold_ticks:
                self._hold_ticks -= 1
        if self._program_done and self._motion is None and self._hold_ticks == 0:
            self.finished = True
        return not self.finished

    def step_block(self) -> "Block | None":
        """Advance through the rest of the current move or wait at once (what `step` does tick by
        tick, with the same end state); None once finished. Registers cannot change inside a
        block: statements run only between blocking commands."""
        if self.finished:
            return None
        if self._motion is None and self._hold_ticks == 0 and not self._program_done:
            self._resume()
        m = self._motion
        if m is not None:
            k0, n = self._k, m.n_ticks - self._k
            block = Block(n, m.q[k0:], m.qd[k0:], m.qdd[k0:], m.tcp_speed[k0:],
                          (m.q if m.target_q is None else m.target_q)[k0:],
                          (m.qd if m.target_qd is None else m.target_qd)[k0:])
            self.q = m.q[-1]
            self.target_q = m.q[-1] if m.target_q is None else m.target_q[-1]
            self.qd, self.qdd = m.qd[-1], m.qdd[-1]
            self.target_qd = m.qd[-1] if m.target_qd is None else m.target_qd[-1]
            self._tcp_pose, self._tcp_pose_batched, self.tcp_speed = None, True, m.tcp_speed[-1]
            self.current_move = m.info
            self._motion = None
        else:
            n = max(1, self._hold_ticks)
            self.qd = self.qdd = self.tcp_speed = self.target_qd = self._zero
            self.current_move = None
            still = np.broadcast_to(self.q, (n, 6))
            zero = np.broadcast_to(self._zero, (n, 6))
            block = Block(n, still, zero, zero, zero, still, zero)
            self._hold_ticks = 0
        self._tick += n
        self.time_s = self._tick * self.period_s
        if self._program_done and self._motion is None and self._hold_ticks == 0:
            self.finished = True
        return block

    def _resume(self) -> None:
        """Run the program thread until it blocks for at least one tick, ends or fails."""
        try:
            while True:
                wait = next(self._thread)
                if isinstance(wait, Motion):
                    if wait.n_ticks:
                        self._motion, self._motion_tcp_pose, self._k = wait, None, 0
                        return
                elif isinstance(wait, Hold):
                    if wait.n_ticks:
                        self._hold_ticks = wait.n_ticks
                        return
        except StopIteration:
            self._program_done = True
        except URScriptRuntimeError as err:
            self.error = err
            self._program_done = True

    def run(self, max_time_s: float | None = None, on_step: Callable[[Controller], None] | None = None) -> None:
        """Step until the program finishes or time_s reaches max_time_s; on_step(self) after every tick."""
        while not self.finished:
            if max_time_s is not None and self.time_s >= max_time_s - 1e-9:
                return
            self.step()
            if on_step is not None:
                on_step(self)


@dataclass(frozen=True, slots=True)
class Block:
    """n ticks of a move or wait: q, qd, qdd, tcp_speed, target_q, target_qd (n, 6) after each tick's frame."""

    n: int
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    tcp_speed: NDArray[np.float64]
    target_q: NDArray[np.float64]
    target_qd: NDArray[np.float64]


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.flags.writeable = False
    return a
