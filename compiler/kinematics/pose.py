"""UR poses: [x, y, z, rx, ry, rz] with an axis-angle rotation vector, as numpy.

Positions are in metres, rotation vectors in radians (URScript `p[...]`, not RPY).
Every function accepts a leading batch shape where it says "(..., k)".
A rotation has infinitely many rotation vectors (r + 2πk·r̂, and the flipped
axis); `canonical_rotvec` picks one so that neighbouring poses stay close,
which matters on the A string where |r| ≈ π.
"""
from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.errors import KinematicsError

_TWO_PI = 2.0 * np.pi
# Below this angle [rad] the Rodrigues terms use their Taylor series.
_SMALL_ANGLE_RAD = 1e-6


class RotationMode(str, enum.Enum):
    """How the tool rotation moves along a straight stroke."""

    INTERPOLATE = "interpolate"  # slerp from the start's to the end's rotation (what movel does)
    HOLD_FROM = "hold_from"  # keep the start's rotation along the whole line


def _as_vec(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] != (n,):
        raise KinematicsError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def _skew(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2
    )


def _rotvec_to_matrix_one(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """rotvec_to_matrix for one (3,) vector in scalar maths (numpy is slow on tiny arrays)."""
    x, y, z = r.tolist()
    theta2 = x * x + y * y + z * z
    theta = math.sqrt(theta2)
    if theta < _SMALL_ANGLE_RAD:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    return np.array(
        [
            [1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
            [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
            [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)],
        ]
    )


def rotvec_to_matrix(r: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (..., 3) [rad] -> rotation matrix (..., 3, 3) (Rodrigues)."""
    r = _as_vec(r, 3, "rotation vector")
    if r.shape == (3,):
        return _rotvec_to_matrix_one(r)
    theta = np.linalg.norm(r, axis=-1)
    small = theta < _SMALL_ANGLE_RAD
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    K = _skew(r)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _matrix_to_quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) -> unit quaternions (..., 4) [w, x, y, z] with w >= 0 (Shepperd's method)."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four candidate formulas; each is well conditioned when its pivot is largest.
    cand = np.stack(
        [
            np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - tr, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - tr, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - tr], -1),
        ],
        -2,
    )
    pivots = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _matrix_to_rotvec_one(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """matrix_to_rotvec for one (3, 3) matrix in scalar maths: the same Shepperd pivoting."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    tr = m00 + m11 + m22
    pivot = max(tr, m00, m11, m22)
    if pivot == tr:
        w, x, y, z = 1.0 + tr, m21 - m12, m02 - m20, m10 - m01
    elif pivot == m00:
        w, x, y, z = m21 - m12, 1.0 + 2.0 * m00 - tr, m01 + m10, m02 + m20
    elif pivot == m11:
        w, x, y, z = m02 - m20, m01 + m10, 1.0 + 2.0 * m11 - tr, m12 + m21
    else:
        w, x, y, z = m10 - m01, m02 + m20, m12 + m21, 1.0 + 2.0 * m22 - tr
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    s = math.sqrt(x * x + y * y + z * z) / norm
    scale = 2.0 / norm if s < 1e-12 else 2.0 * math.atan2(s, w / norm) / s / norm
    return np.array([x * scale, y * scale, z * scale])


def matrix_to_rotvec(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (..., 3, 3) -> rotation vector (..., 3) [rad] with |r| <= π.

    Goes through a quaternion, so it is accurate at small angles and near π
    (where arccos of the trace is not). At exactly π the axis sign is arbitrary.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise KinematicsError(f"rotation matrix must have shape (..., 3, 3), got {R.shape}")
    if R.shape == (3, 3):
        return _matrix_to_rotvec_one(R)
    q = _matrix_to_quat(R)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    theta = 2.0 * np.arctan2(s, q[..., 0])
    small = s < 1e-12
    scale = np.where(small, 2.0, theta / np.where(small, 1.0, s))
    return q[..., 1:] * scale[..., None]


def pose_to_matrix(p: ArrayLike) -> NDArray[np.float64]:
    """UR pose (..., 6) [m, rad] -> homogeneous transform (..., 4, 4)."""
    p = _as_vec(p, 6, "pose")
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = rotvec_to_matrix(p[..., 3:])
    T[..., :3, 3] = p[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose(T: ArrayLike, near_rotvec: ArrayLike | None = None) -> NDArray[np.float64]:
    """Homogeneous transform (..., 4, 4) -> UR pose (..., 6).

    The rotation vector is canonical (|r| <= π), or the equivalent one closest
    to `near_rotvec` (..., 3) when given.
    """
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise KinematicsError(f"transform must have shape (..., 4, 4), got {T.shape}")
    r = matrix_to_rotvec(T[..., :3, :3])
    if near_rotvec is not None:
        r = canonical_rotvec(r, near_rotvec)
    return np.concatenate([T[..., :3, 3], r], axis=-1)


def canonical_rotvec(r: ArrayLike, near: ArrayLike | None = None) -> NDArray[np.float64]:
    """The rotation vector equivalent to `r` (..., 3) that is closest to `near` (..., 3).

    Equivalent vectors are (|r| + 2πk)·r̂ for integer k (negative k flips the axis).
    With `near=None` the result has |r| <= π. The family lies on a line through
    the origin, so the member nearest `near` is the one nearest near's
    projection on that line. The identity (r = 0) takes near's direction.
    """
    r = _as_vec(r, 3, "rotation vector")
    theta = np.linalg.norm(r, axis=-1)
    if near is None:
        # Wrap the angle into (-π, π] along the same axis.
        wrapped = theta - _TWO_PI * np.round(theta / _TWO_PI)
        wrapped = np.where(wrapped <= -np.pi, wrapped + _TWO_PI, wrapped)
        scale = np.where(theta < _SMALL_ANGLE_RAD, 1.0, wrapped / np.where(theta < _SMALL_ANGLE_RAD, 1.0, theta))
        return r * scale[..., None]
    near = _as_vec(near, 3, "near rotation vector")
    r, near = np.broadcast_arrays(r, near)
    theta = np.linalg.norm(r, axis=-1)
    identity = theta < _SMALL_ANGLE_RAD
    near_norm = np.linalg.norm(near, axis=-1)
    fallback = np.where((near_norm > 0)[..., None], near / np.where(near_norm > 0, near_norm, 1.0)[..., None], [1.0, 0.0, 0.0])
    axis = np.where(identity[..., None], fallback, r / np.where(identity, 1.0, theta)[..., None])
    angle = np.where(identity, 0.0, theta)
    t_star = np.sum(axis * near, axis=-1)
    k = np.round((t_star - angle) / _TWO_PI)
    return axis * (angle + _TWO_PI * k)[..., None]


def rotation_angle_between(r1: ArrayLike, r2: ArrayLike) -> NDArray[np.float64] | float:
    """Angle [rad] in [0, π] of the rotation taking rotation vector r1 (..., 3) to r2."""
    R1 = rotvec_to_matrix(r1)
    R2 = rotvec_to_matrix(r2)
    rel = np.swapaxes(R1, -1, -2) @ R2
    angle = np.linalg.norm(matrix_to_rotvec(rel), axis=-1)
    return float(angle) if angle.ndim == 0 else angle


def interpolate_pose(
    p_from: ArrayLike, p_to: ArrayLike, u: ArrayLike, mode: RotationMode | str = RotationMode.INTERPOLATE
) -> NDArray[np.float64]:
    """Pose at fraction `u` of the straight line from p_from (6,) to p_to (6,).

    Position is linear in u; rotation is a slerp along the shortest rotation
    (INTERPOLATE) or p_from's rotation throughout (HOLD_FROM). The rotation
    vectors returned are the equivalents closest to p_from's, so they are
    continuous along the line. u: scalar -> (6,), shape (n,) -> (n, 6).
    """
    try:
        mode = RotationMode(mode)
    except ValueError:
        choices = ", ".join(m.value for m in RotationMode)
        raise KinematicsError(f"unknown rotation mode {mode!r}; choose one of: {choices}") from None
    p_from = _as_vec(p_from, 6, "p_from")
    p_to = _as_vec(p_to, 6, "p_to")
    u_arr = np.asarray(u, dtype=float)
    uu = u_arr[..., None]
    pos = p_from[:3] + uu * (p_to[:3] - p_from[:3])
    if mode is RotationMode.HOLD_FROM:
        rot = np.broadcast_to(p_from[3:], pos.shape).copy()
    else:
        R_from = rotvec_to_matrix(p_from[3:])
        delta = matrix_to_rotvec(R_from.T @ rotvec_to_matrix(p_to[3:]))
        R = R_from @ rotvec_to_matrix(uu * delta)
        rot = canonical_rotvec(matrix_to_rotvec(R), p_from[3:])
    return np.concatenate([pos, rot], axis=-1)


def interpolate_frames(T_from: ArrayLike, T_to: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """Frames (n, k, 4, 4) at fractions u (k,) of the straight lines T_from -> T_to (n, 4, 4):
    position linear, rotation along the shortest arc (`interpolate_pose` as transforms, for many
    lines at once)."""
    T_a, T_b = np.asarray(T_from, dtype=float), np.asarray(T_to, dtype=float)
    u = np.asarray(u, dtype=float)
    R_a = T_a[:, :3, :3]
    delta = matrix_to_rotvec(np.swapaxes(R_a, 1, 2) @ T_b[:, :3, :3])  # (n, 3)
    out = np.zeros((len(T_a), len(u), 4, 4))
    out[..., :3, :3] = R_a[:, None] @ rotvec_to_matrix(u[None, :, None] * delta[:, None, :])
    out[..., :3, 3] = T_a[:, None, :3, 3] + u[None, :, None] * (T_b[:, None, :3, 3] - T_a[:, None, :3, 3])
    out[..., 3, 3] = 1.0
    return out


def pose_trans(p_from: ArrayLike, p_from_to: ArrayLike) -> NDArray[np.float64]:
    """URScript pose_trans: the pose T_from · T_from_to (..., 6); rotation vector near p_from's."""
    p_from = _as_vec(p_from, 6, "p_from")
    T = pose_to_matrix(p_from) @ pose_to_matrix(p_from_to)
    return matrix_to_pose(T, near_rotvec=p_from[..., 3:])


def pose_inv(p: ArrayLike) -> NDArray[np.float64]:
    """URScript pose_inv: the inverse transform of pose p (..., 6)."""
    T = pose_to_matrix(p)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    t = -(R_t @ T[..., :3, 3:])[..., 0]
    return np.concatenate([t, matrix_to_rotvec(R_t)], axis=-1)


def pose_add_position(p: ArrayLike, dxyz_m: ArrayLike) -> NDArray[np.float64]:
    """Pose p (..., 6) moved by dxyz_m (..., 3) [m] in the base frame, rotation unchanged."""
    p = _as_vec(p, 6, "pose")
    d = _as_vec(dxyz_m, 3, "dxyz_m")
    out = np.array(np.broadcast_to(p, np.broadcast_shapes(p.shape, d.shape[:-1] + (6,))), dtype=float)
    out[..., :3] += d
    return out
