"""Fewer knots for a trajectory where one quintic between two of its knots stays on it.

A phrase's spline has a knot every 16 ms (4 ms in a roll: legato.trajectory); each is 19 numbers of
script (about 210 bytes). `thinned` keeps a subset of the knots, unchanged (q, qd, qdd), such that
each new segment, the quintic with its two knots' states (as the script evaluates it), is within
TOLERANCE_RAD of the original at every tick, and no joint's peak speed, acceleration or jerk in it
passes the original's largest over the segments it replaces: the checks then judge the thinned
trajectory (which is what is emitted) and find it no nearer any limit.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from compiler.ir.motion import Trajectory, quintic_coefficients
from compiler.motion_model import quintic_extrema

# Largest joint deviation [rad] from the original at a tick: about 0.01 mm at the bow (reaches of
# 0.7-1.9 m about the joints, the wrists' the shortest).
TOLERANCE_RAD = 5e-6
# A thinned segment is at most this long [ticks] (100 ms: marks and the script's chunking stay
# as fine-grained as before).
MAX_SEGMENT_TICKS = 50
# and spans at most this many of the original segments (bounds the candidates a knot is tried with).
MAX_SEGMENT_KNOTS = 12
# Rounding of the peaks' comparison [fraction].
_SLACK = 1e-9


def thinned(tr: Trajectory, period_s: float, tolerance_rad: float = TOLERANCE_RAD) -> Trajectory:
    """tr with the knots it does not need left out: every candidate segment (from each knot to each
    later one within MAX_SEGMENT_TICKS and MAX_SEGMENT_KNOTS) judged for closeness in batches, greedy
    from the start (from each kept knot, the farthest close one whose peaks are no nearer a limit)."""
    ticks = tr.knot_ticks
    n = len(ticks) - 1
    if n < 2:
        return tr
    q_ref = tr.sample(np.arange(ticks[-1] + 1) * period_s, period_s)[0]  # the original at every tick
    ext = quintic_extrema(tr.coefficients(period_s), np.diff(ticks) * period_s)
    peaks = np.stack([ext.qd_peak, ext.qdd_peak, ext.jerk_peak], axis=1)  # (n, 3, 6)
    # candidates (i, j), j >= i + 2 (i + 1 is the original segment: always fine)
    reach = np.minimum(np.searchsorted(ticks, ticks + MAX_SEGMENT_TICKS, side="right") - 1,
                       np.arange(n + 1) + MAX_SEGMENT_KNOTS)  # farthest j per i
    i = np.repeat(np.arange(n + 1), np.maximum(reach - np.arange(n + 1) - 1, 0))
    if not i.size:
        return tr
    first = np.r_[0, np.cumsum(np.maximum(reach - np.arange(n + 1) - 1, 0))[:-1]]
    j = i + 2 + (np.arange(i.size) - first[i])
    T = (ticks[j] - ticks[i]) * period_s
    c = quintic_coefficients(T, tr.q_rad[i], tr.qd_rad_s[i], tr.qdd_rad_s2[i], tr.q_rad[j], tr.qd_rad_s[j],
                             tr.qdd_rad_s2[j])  # (m, 6, 6)
    # each candidate at the ticks inside it: one product per length (ticks) of candidate
    lengths = ticks[j] - ticks[i]
    close = np.ones(i.size, dtype=bool)
    for L in np.unique(lengths):
        sel = np.flatnonzero(lengths == L)
        off = np.arange(1, L)
        q = c[sel] @ ((off * period_s)[None, :] ** np.arange(6)[:, None])  # (k, 6, L - 1)
        ref = q_ref[ticks[i[sel]][:, None] + off].transpose(0, 2, 1)
        close[sel] = (np.abs(q - ref) <= tolerance_rad).all(axis=(1, 2))
    # per knot, the farthest close candidate no nearer a limit than the segments it replaces (i .. j - 1,
    # per joint): judged for the knots the walk reaches, all of a knot's candidates at once, the walk
    # made again until it reaches no knot not judged
    order = np.lexsort((-j, i))
    order = order[close[order]]
    start = np.searchsorted(i[order], np.arange(n + 2))
    far = np.arange(1, n + 2)  # i + 1 at least: the original segment
    judged = np.zeros(n + 1, dtype=bool)
    while True:
        keep = [0]
        while keep[-1] < n:
            keep.append(int(far[keep[-1]]))
        todo = [x for x in keep[:-1] if not judged[x]]
        judged[todo] = True
        rows = np.concatenate([order[start[x]:start[x + 1]] for x in todo]) if todo else np.zeros(0, int)
        if not rows.size:
            break
        x_, y_ = i[rows], j[rows]
        e = quintic_extrema(c[rows], T[rows])
        new = np.stack([e.qd_peak, e.qdd_peak, e.jerk_peak], axis=1)  # (k, 3, 6)
        most = np.stack([peaks[x:y].max(axis=0) for x, y in zip(x_, y_)])
        ok = (new <= most * (1.0 + _SLACK)).all(axis=(1, 2))
        np.maximum.at(far, x_[ok], y_[ok])
    if len(keep) == n + 1:
        return tr
    k = np.array(keep)
    return replace(tr, knot_ticks=ticks[k], q_rad=tr.q_rad[k], qd_rad_s=tr.qd_rad_s[k], qdd_rad_s2=tr.qdd_rad_s2[k])
