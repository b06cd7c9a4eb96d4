"""What the controller is commanded when the script follows a Trajectory: the speed-mode model's run.

The script's spline helper (compiler/backend/spline_source.py) starts each segment from the
controller's target position, not the planned knot, and the target integrates the commanded
speed with a linear ramp per tick, not the quintic: so every segment is refitted to the knot it
reaches from where the last one really ended, and the knots are written with 6 decimals (5e-7 rad;
over a roll's 4 ms segment that alone is up to 0.18 rad/s^2). verify measures the joint
acceleration of that run (long_long_ago: 30.13 rad/s^2 on wrist 1 where the quintics' exact peak
was 29.87). `commanded` runs the helper's own computation (compiler.sim.urscript.spline_native, the
kernel verify runs) on the knots as the backend writes them, so that the compile judges the
speeds and accelerations verify will measure.
"""
from __future__ import annotations

import numpy as np

from compiler.ir.motion import Trajectory


def written(a: np.ndarray) -> np.ndarray:
    """a as the script holds it: the backend's text of each number, read back."""
    from compiler.backend.urscript import fmt_floats

    return np.array([float(x) for x in fmt_floats(a)]).reshape(np.shape(a))


def commanded(tr: Trajectory, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(qd, qdd), each (ticks, 6): the speed the controller reaches at the end of each tick of tr and
    its acceleration over that tick (the change over the tick / the period), as verify replays it,
    from rest at the first knot (the script starts from the controller's target there)."""
    from compiler.backend.spline_source import KNOT_ITEMS
    from compiler.sim.urscript.spline_native import MIN_A, _frames, _kernel

    n = len(tr.knot_ticks)
    knots = np.empty((n, KNOT_ITEMS))
    knots[:, 0] = np.diff(tr.knot_ticks, prepend=0)
    knots[:, 1:] = written(np.concatenate([tr.q_rad, tr.qd_rad_s, tr.qdd_rad_s2], axis=1))
    ticks = int(tr.knot_ticks[-1])
    out = np.empty((6, ticks, 6))
    step = _kernel() or _frames  # numba's, or the same Python without it
    q_t = knots[0, 1:7].copy()
    step(knots, np.zeros(3, dtype=np.int64), np.zeros((5, 6)), q_t, np.zeros(6), knots[0, 7:13].copy(),
         np.zeros((0, 3, 6)), period_s, MIN_A, out)
    return out[4], out[2]


def segment_peaks(tr: Trajectory, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(|qd| peak, |qdd| peak), each (segments, 6): commanded's, per segment of tr (its ticks)."""
    qd, qdd = commanded(tr, period_s)
    seg = np.repeat(np.arange(tr.n_segments), np.diff(tr.knot_ticks))
    v = np.zeros((tr.n_segments, 6))
    a = np.zeros((tr.n_segments, 6))
    np.maximum.at(v, seg, np.abs(qd))
    np.maximum.at(a, seg, np.abs(qdd))
    return v, a
