"""Closed-form minimum times, used to screen cases before TOPP-RA and to check it."""
from __future__ import annotations

import math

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


def capped_line_time(sd_cap: ArrayLike, sdd_max: float) -> float:
    """Minimum time [s] of a rest-to-rest motion along s in [0, 1] with |s̈| <= sdd_max [1/s^2]
    and ṡ <= sd_cap (n,) [1/s], the cap sampled at n >= 2 evenly spaced s.

    Between two samples the larger of their caps is assumed, so the result is a lower bound
    for any cap that stays below that between samples (the linear interpolation, for one);
    a cap peaking between samples can make it exceed the true minimum (on the reference
    rig's joint lines, 11 samples never gave more than 2,001 did). Forward and backward
    passes give the fastest speed at each sample; each interval is then the exact
    bang-cruise-bang between them."""
    cap = np.asarray(sd_cap, dtype=float)
    if cap.ndim != 1 or cap.size < 2 or np.any(cap <= 0) or sdd_max <= 0:
        raise TimingError(f"capped_line_time needs n >= 2 positive caps and sdd_max > 0, got {cap.size}, {sdd_max}")
    a = float(sdd_max)
    ds = 1.0 / (cap.size - 1)
    c = np.maximum(cap[:-1], cap[1:])  # per interval
    node = np.minimum(np.r_[c[0], c], np.r_[c, c[-1]])
    v = np.empty(cap.size)
    v[0] = 0.0
    for i in range(1, cap.size):
        v[i] = min(node[i], math.sqrt(v[i - 1] ** 2 + 2.0 * a * ds))
    v[-1] = 0.0
    for i in range(cap.size - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * a * ds))
    v0, v1 = v[:-1], v[1:]
    peak = np.sqrt(0.5 * (v0 ** 2 + v1 ** 2) + a * ds)
    free = (2.0 * peak - v0 - v1) / a
    capped = (2.0 * c - v0 - v1) / a + (ds - (2.0 * c ** 2 - v0 ** 2 - v1 ** 2) / (2.0 * a)) / c
    return float(np.sum(np.where(peak <= c, free, capped)))
