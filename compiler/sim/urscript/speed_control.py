"""How the simulated controller follows `speedj`: the model of a UR controller in speed mode.

Per 2 ms frame, the commanded joint speed is reached by a linear ramp, all joints together, at the
call's acceleration `a` for the leading joint (so URCL's `a = max|qd - last_qd| / steptime` spreads
the change over exactly one frame); the target position integrates that speed exactly; the arm
(`actual_q`) follows the target `dead_time_ticks` frames late; speed scaling stretches time.
docs/continuous_motion.md says what in this is unconfirmed on real hardware.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from compiler.rig import Rig

# A speed below this [rad/s] on every joint is rest: a move or sleep may follow.
REST_SPEED_RAD_S = 1e-6


@dataclass(frozen=True, slots=True)
class SpeedControlModel:
    """Parameters of the speed-mode model (defaults: the model as documented, not fitted to a UR5e).

    dead_time_ticks: frames by which the arm's position (RTDE actual_q) trails the controller's target
        (target_q) in speed mode. 2 (4 ms) is a guess of the order of a joint servo's lag: UNCONFIRMED;
        `cellocc rig fit-motion` (issue 12, not built yet) is to fit it from a logged run.
    speed_scaling: the speed slider times any safety slowdown, in (0, 1]. Below 1 every speedj lasts
        t / speed_scaling and runs at speed_scaling times its speed, so the path is kept and time
        stretches (FACTS.md: "Speed scaling stretches servoj/speedj time too"); the exact rule a UR
        controller applies is UNCONFIRMED.
    The acceleration is the call's own `a` [rad/s^2, leading joint], as in UR's script manual; that
    the joints ramp together (synchronised) rather than each at `a` is UNCONFIRMED.
    """

    dead_time_ticks: int = 2
    speed_scaling: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.dead_time_ticks, int) and 0 <= self.dead_time_ticks <= 100):
            raise ValueError(f"dead_time_ticks must be an int in 0..100, got {self.dead_time_ticks!r}")
        if not (0.0 < self.speed_scaling <= 1.0):
            raise ValueError(f"speed_scaling must be in (0, 1], got {self.speed_scaling!r}")

    @classmethod
    def of_rig(cls, rig: "Rig") -> "SpeedControlModel":
        """The model of the rig's `controller:` section (an absent key: the default above). Speed scaling
        is the run's (the pendant's slider), never the rig's."""
        return cls() if rig.speedj_dead_time_ticks is None else cls(dead_time_ticks=rig.speedj_dead_time_ticks)


@dataclass(slots=True)
class SpeedState:
    """The controller in speed mode: target position q_rad and program-time speed v_rad_s (6,) and the
    targets not yet reached by the arm (the dead time's delay line, oldest first)."""

    q_rad: NDArray[np.float64]
    v_rad_s: NDArray[np.float64]
    pending: deque = field(default_factory=deque)

    @classmethod
    def at_rest(cls, q: NDArray[np.float64], model: SpeedControlModel) -> "SpeedState":
        zero = np.zeros(6)
        return cls(q.copy(), zero, deque((q.copy(), zero, zero) for _ in range(model.dead_time_ticks)))

    @property
    def at_rest_now(self) -> bool:
        return float(np.abs(self.v_rad_s).max()) <= REST_SPEED_RAD_S


@dataclass(frozen=True, slots=True)
class Frames:
    """n frames of speed mode, each array (n, 6): the arm's q, qd, qdd (after the dead time) and the
    controller's target_q, target_qd (RTDE's fields of those names; qd per real second)."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    target_q: NDArray[np.float64]
    target_qd: NDArray[np.float64]


def speedj_frames(state: SpeedState, model: SpeedControlModel, qd_cmd: NDArray[np.float64], a: float,
                  t_s: float | None, period_s: float) -> Frames:
    """Run `speedj(qd_cmd, a, t_s)` from `state` (updated in place): t_s [s] of program time, or None to
    return once the speed is reached. At least one frame."""
    s = model.speed_scaling
    h = s * period_s  # program time a frame covers
    if t_s is None:
        lead = float(np.abs(qd_cmd - state.v_rad_s).max())
        t_s = max(lead / a, h)
    n = max(1, math.ceil(t_s / h - 1e-9))
    out_q, out_qd, out_qdd, out_tq, out_tqd = (np.empty((n, 6)) for _ in range(5))
    remaining = t_s
    for k in range(n):
        hk = min(h, remaining) if k < n - 1 else remaining
        remaining -= hk
        v0 = state.v_rad_s
        delta = qd_cmd - v0
        lead = float(np.abs(delta).max())
        ramp_s = lead / a  # program time to reach qd_cmd
        if ramp_s >= hk:
            v1 = v0 + delta * (hk / ramp_s) if ramp_s > 0 else v0
            dq = hk * (v0 + v1) / 2
        else:
            v1 = qd_cmd
            dq = ramp_s * (v0 + v1) / 2 + (hk - ramp_s) * v1
        state.q_rad = state.q_rad + dq
        state.v_rad_s = v1
        # per real second: scaling slows the speed by hk / period_s, the acceleration by its square
        f = hk / period_s
        state.pending.append((state.q_rad, f * v1, f * (v1 - v0) / period_s))
        q, qd, qdd = state.pending.popleft()
        out_q[k], out_qd[k], out_qdd[k], out_tq[k], out_tqd[k] = q, qd, qdd, state.q_rad, f * v1
    return Frames(out_q, out_qd, out_qdd, out_tq, out_tqd)
