"""The TCP twist J(q)·qd of a speedj stretch, one sample at a time in a numba loop.

`UR5eModel.twist_batch` (numpy, 4x4 products per joint) is most of a replay's cost for a legato
script: every 2 ms frame of the spline helper needs one. This is the same DH chain and the same
Jacobian columns, [z_{i-1} × (p - o_{i-1}); z_{i-1}], written out per sample (equal to it within
rounding, about 1e-15 m/s: tests/spline/test_twist_native.py). It stands in only for a UR5eModel
(whose chain is ur_ik.UR5E_DH) and when numba is there; else `twist_batch` runs.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from compiler.kinematics import ur_ik


def _twists(q: np.ndarray, qd: np.ndarray, dh: np.ndarray, F: np.ndarray, out: np.ndarray) -> None:
    """out (n, 6) the twist of the frame F (4, 4) fixed to the flange, for joints q and rates qd (n, 6);
    dh (6, 4): d, a, cos α, sin α per joint."""
    T = np.empty((4, 4))
    M = np.empty((4, 4))
    Z = np.empty((6, 3))
    O = np.empty((6, 3))
    for s in range(q.shape[0]):
        for r in range(4):
            for c in range(4):
                T[r, c] = 1.0 if r == c else 0.0
        for k in range(6):
            Z[k, 0], Z[k, 1], Z[k, 2] = T[0, 2], T[1, 2], T[2, 2]
            O[k, 0], O[k, 1], O[k, 2] = T[0, 3], T[1, 3], T[2, 3]
            ct, st = np.cos(q[s, k]), np.sin(q[s, k])
            d, a, ca, sa = dh[k, 0], dh[k, 1], dh[k, 2], dh[k, 3]
            # T · A_k, A_k = [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d], [0, 0, 0, 1]]
            for r in range(3):
                t0, t1, t2, t3 = T[r, 0], T[r, 1], T[r, 2], T[r, 3]
                M[r, 0] = t0 * ct + t1 * st
                M[r, 1] = -t0 * st * ca + t1 * ct * ca + t2 * sa
                M[r, 2] = t0 * st * sa - t1 * ct * sa + t2 * ca
                M[r, 3] = t0 * a * ct + t1 * a * st + t2 * d + t3
            for r in range(3):
                for c in range(4):
                    T[r, c] = M[r, c]
        p0 = T[0, 0] * F[0, 3] + T[0, 1] * F[1, 3] + T[0, 2] * F[2, 3] + T[0, 3]
        p1 = T[1, 0] * F[0, 3] + T[1, 1] * F[1, 3] + T[1, 2] * F[2, 3] + T[1, 3]
        p2 = T[2, 0] * F[0, 3] + T[2, 1] * F[1, 3] + T[2, 2] * F[2, 3] + T[2, 3]
        v0 = v1 = v2 = w0 = w1 = w2 = 0.0
        for k in range(6):
            r0, r1, r2 = p0 - O[k, 0], p1 - O[k, 1], p2 - O[k, 2]
            z0, z1, z2 = Z[k, 0], Z[k, 1], Z[k, 2]
            u = qd[s, k]
            v0 += u * (z1 * r2 - z2 * r1)
            v1 += u * (z2 * r0 - z0 * r2)
            v2 += u * (z0 * r1 - z1 * r0)
            w0 += u * z0
            w1 += u * z1
            w2 += u * z2
        out[s, 0], out[s, 1], out[s, 2], out[s, 3], out[s, 4], out[s, 5] = v0, v1, v2, w0, w1, w2


_DH = np.array([[d, a, np.cos(al), np.sin(al)] for d, a, al in
                zip(ur_ik.UR5E_DH.d_m, ur_ik.UR5E_DH.a_m, ur_ik.UR5E_DH.alpha_rad)])
_compiled: list = []


def _kernel():
    """_twists compiled with numba (cached on disk, as spline_native's kernel), or None without numba."""
    if not _compiled:
        try:
            import numba
        except ModuleNotFoundError:
            _compiled.append(None)
            return None
        kernel = numba.njit(cache=True, nogil=True, fastmath=False)(_twists)
        kernel(np.zeros((1, 6)), np.zeros((1, 6)), _DH, np.eye(4), np.empty((1, 6)))
        _compiled.append(kernel)
    return _compiled[0]


def twist(kin, q: NDArray[np.float64], qd: NDArray[np.float64], T_flange_frame: NDArray[np.float64]
          ) -> NDArray[np.float64]:
    """kin.twist_batch(q, qd, T_flange_frame) (n, 6) [m/s, rad/s], natively for a UR5eModel."""
    from compiler.kinematics.ur5e import UR5eModel

    kernel = _kernel() if type(kin) is UR5eModel else None
    if kernel is None:
        return kin.twist_batch(q, qd, T_flange_frame)
    out = np.empty((len(q), 6))
    kernel(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qd, dtype=float), _DH,
           np.ascontiguousarray(T_flange_frame, dtype=float), out)
    return out


def warm() -> None:
    """Load (or compile) the kernel now."""
    _kernel()
