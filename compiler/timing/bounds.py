"""Closed-form minimum times, used to screen cases before TOPP-RA and to check it."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.errors import TimingError


def _limits(delta_q: ArrayLike, qd_max: ArrayLike, qdd_max: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    d = np.abs(np.asarray(delta_q, dtype=float))
    v = np.broadcast_to(np.asarray(qd_max, dtype=float), d.shape)
    a = np.broadcast_to(np.asarray(qdd_max, dtype=float), d.shape)
    if np.any(v <= 0) or np.any(a <= 0):
        raise TimingError(f"speed and acceleration limits must be > 0, got {v.tolist()} / {a.tolist()}")
    return d, v, a


def trapezoid_time(distance: ArrayLike, v_max: ArrayLike, a_max: ArrayLike) -> NDArray[np.float64]:
    """Rest-to-rest time [s] over `distance` with speed cap v_max and acceleration a_max (elementwise).

    Triangle profile 2·sqrt(d/a) when the cap is not reached, else d/v + v/a.
    """
    d, v, a = _limits(distance, v_max, a_max)
    return np.where(d * a < v * v, 2.0 * np.sqrt(d / a), d / v + v / a)


def bang_bang_time(delta_q: ArrayLike, qd_max: ArrayLike, qdd_max: ArrayLike) -> float:
    """Lower bound [s] on any rest-to-rest motion by delta_q (6,) [rad]: the slowest joint
    moving alone, time-optimally, within qd_max [rad/s] and qdd_max [rad/s^2]."""
    return float(np.max(trapezoid_time(delta_q, qd_max, qdd_max)))


def straight_line_time(delta_q: ArrayLike, qd_max: ArrayLike, qdd_max: ArrayLike) -> float:
    """Minimum time [s] of the straight joint-space line by delta_q (6,), rest to rest.

    All joints share one path parameter s in [0, 1], so s is capped by the
    tightest joint for speed (min qd_max/|Δq|) and, maybe another, for
    acceleration (min qdd_max/|Δq|). Equals bang_bang_time when one joint binds both.
    """
    d, v, a = _limits(delta_q, qd_max, qdd_max)
    moving = d > 0
    if not moving.any():
        return 0.0
    return float(trapezoid_time(1.0, np.min(v[moving] / d[moving]), np.min(a[moving] / d[moving])))
