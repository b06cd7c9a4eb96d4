"""Joint limits of the arm, as the timing pass uses them."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from compiler.errors import RigError, TimingError

_RIG_KEYS = {
    "q_min": "joint_position_min_rad",
    "q_max": "joint_position_max_rad",
    "qd_max": "joint_speed_max_rad_s",
    "qdd_max": "joint_accel_max_rad_s2",
    "tau_max": "joint_torque_max_n_m",
}


@dataclass(frozen=True, slots=True)
class JointLimits:
    """Per-joint limits, each a read-only (6,) array.

    q_min, q_max [rad]; qd_max [rad/s]; qdd_max [rad/s^2]; tau_max [N m]
    (symmetric: |qd| <= qd_max, |qdd| <= qdd_max, |tau| <= tau_max).
    """

    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    qd_max: NDArray[np.float64]
    qdd_max: NDArray[np.float64]
    tau_max: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in _RIG_KEYS:
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (6,) or not np.all(np.isfinite(a)):
                raise TimingError(f"joint limit {name} must be 6 finite numbers, got {getattr(self, name)!r}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        for name in ("qd_max", "qdd_max", "tau_max"):
            if np.any(getattr(self, name) <= 0):
                raise TimingError(f"joint limit {name} must be > 0 on every joint, got {getattr(self, name).tolist()}")
        if np.any(self.q_min >= self.q_max):
            raise TimingError(f"joint limits need q_min < q_max, got {self.q_min.tolist()} / {self.q_max.tolist()}")

    @classmethod
    def from_rig_dict(cls, rig: Mapping[str, Any]) -> JointLimits:
        """Limits from a parsed rig yaml's `robot:` section (joint_*_min/max_rad, _speed_, _accel_, _torque_)."""
        try:
            robot = rig["robot"]
            return cls(**{field: robot[key] for field, key in _RIG_KEYS.items()})
        except (KeyError, TypeError) as e:
            need = ", ".join(_RIG_KEYS.values())
            raise RigError(f"rig robot: section needs {need} (missing {e})") from None

    def scaled(self, factor: float) -> JointLimits:
        """Speed, acceleration and torque limits times factor (0, 1]; positions unchanged."""
        if not 0.0 < factor <= 1.0:
            raise TimingError(f"limit factor must be in (0, 1], got {factor}")
        return JointLimits(self.q_min, self.q_max, self.qd_max * factor, self.qdd_max * factor, self.tau_max * factor)
