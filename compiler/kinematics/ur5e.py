"""The project's UR5e model: Pinocchio for FK, Jacobians and dynamics, closed-form IK.

Frames: `base` is the controller's base frame (the frame of `actual_TCP_pose`
and of every pose in a rig file), `flange` the tool flange, `tcp` the rig's
TCP (flange->TCP pose as set with `set_tcp`). Joint vectors are [rad],
ordered base, shoulder, elbow, wrist 1, wrist 2, wrist 3. Gravity is -z of the
base frame (the arm stands upright).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from compiler.errors import KinematicsError, RigError
from compiler.kinematics import ur_ik
from compiler.kinematics.pose import matrix_to_pose, pose_to_matrix
from compiler.kinematics.ur5e_urdf import TCP_FRAME, UR5E_Q_MAX_RAD, UR5E_Q_MIN_RAD, ur5e_urdf
from compiler.kinematics.ur_ik import MANIPULABILITY_MIN_M3, manipulability_batch  # noqa: F401 (re-exported)

# Largest joint step [rad] (any joint) between adjacent samples of a dense
# path that still counts as continuous: a flip jumps by ~1 rad or more.
DEFAULT_MAX_STEP_RAD = 0.2
# Slack [rad] on ik_path's proof that no other branch is nearer: far above the
# rounding of the closed form and of the distances (~1e-15 rad).
_SEPARATION_MARGIN_RAD = 1e-9
_UNIT_WEIGHTS = np.ones(6)
# Samples from which rnea_batch's numpy Newton-Euler beats a Pinocchio call per sample (measured).
_RNEA_BATCH_MIN = 500


def _as_T(x: ArrayLike, what: str) -> NDArray[np.float64]:
    """A pose (..., 6) or a transform (..., 4, 4) -> transforms (..., 4, 4)."""
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] == (6,):
        return pose_to_matrix(a)
    if a.shape[-2:] == (4, 4):
        return a
    raise KinematicsError(f"{what} must be a pose (..., 6) or a transform (..., 4, 4), got shape {a.shape}")


def _as_q(q: ArrayLike, what: str = "q") -> NDArray[np.float64]:
    a = np.asarray(q, dtype=float)
    if a.shape[-1:] != (6,):
        raise KinematicsError(f"{what} must have shape (..., 6), got {a.shape}")
    return a


@dataclass(frozen=True, slots=True)
class IKPathResult:
    """Joint path for a densely sampled tool path.

    q: (n, 6) [rad] solutions continuous with q_start. branch_flips: sample
    indices i where sample i is not reached continuously from sample i-1
    (branch change, or a step above the threshold). max_step_rad: largest
    joint change between adjacent samples. min_manipulability: smallest
    |det J| [m^3] along the path, at sample argmin_manipulability.
    """

    q: NDArray[np.float64]
    branch_flips: list[int]
    max_step_rad: float
    min_manipulability: float
    argmin_manipulability: int

    def __post_init__(self) -> None:
        self.q.flags.writeable = False

    @property
    def ok(self) -> bool:
        return not self.branch_flips and self.min_manipulability >= MANIPULABILITY_MIN_M3


class UR5eModel:
    """A UR5e with a TCP and payload. Not thread-safe (one Pinocchio Data)."""

    __slots__ = ("_model", "_data", "_tcp_id", "_T_flange_tcp", "_T_tcp_flange", "_q_min", "_q_max", "_tcp_pose",
                 "_chain")

    def __init__(
        self,
        tcp_pose: ArrayLike,
        payload_kg: float,
        payload_cog_m: ArrayLike,
        q_min_rad: ArrayLike = UR5E_Q_MIN_RAD,
        q_max_rad: ArrayLike = UR5E_Q_MAX_RAD,
    ):
        tcp = np.asarray(tcp_pose, dtype=float)
        cog = np.asarray(payload_cog_m, dtype=float)
        q_min = np.asarray(q_min_rad, dtype=float)
        q_max = np.asarray(q_max_rad, dtype=float)
        if tcp.shape != (6,) or cog.shape != (3,) or q_min.shape != (6,) or q_max.shape != (6,):
            raise KinematicsError("tcp_pose must be (6,), payload_cog_m (3,), joint limits (6,)")
        if not 0.0 <= payload_kg <= 5.0:
            raise KinematicsError(f"payload {payload_kg} kg outside the UR5e's 0..5 kg")
        if np.any(q_min >= q_max):
            raise KinematicsError(f"joint limits need q_min < q_max, got {q_min} / {q_max}")
        self._model = pin.buildModelFromXML(ur5e_urdf(tcp, payload_kg, cog))
        self._data = self._model.createData()
        self._tcp_id = self._model.getFrameId(TCP_FRAME)
        self._tcp_pose = tcp
        self._T_flange_tcp = pose_to_matrix(tcp)
        self._T_tcp_flange = np.linalg.inv(self._T_flange_tcp)
        self._q_min = q_min
        self._q_max = q_max
        for a in (self._tcp_pose, self._T_flange_tcp, self._T_tcp_flange, self._q_min, self._q_max):
            a.flags.writeable = False
        self._chain = _Chain.of(self._model)

    @classmethod
    def from_rig(cls, tcp_pose: ArrayLike, payload_kg: float, payload_cog_m: ArrayLike) -> UR5eModel:
        """Model with the flange->TCP pose [m, rad], payload mass [kg] and CoG in the flange frame [m]."""
        return cls(tcp_pose, payload_kg, payload_cog_m)

    @classmethod
    def from_rig_dict(cls, rig: Mapping[str, Any]) -> UR5eModel:
        """Model from a parsed rig yaml: `tool:` (tcp_pose, payload_kg, payload_cog_m) and,
        if present, `robot:` joint_position_min_rad / joint_position_max_rad."""
        try:
            tool = rig["tool"]
            args = (tool["tcp_pose"], float(tool["payload_kg"]), tool["payload_cog_m"])
            robot = rig.get("robot", {}) or {}
            q_min = robot.get("joint_position_min_rad", UR5E_Q_MIN_RAD)
            q_max = robot.get("joint_position_max_rad", UR5E_Q_MAX_RAD)
        except (KeyError, TypeError) as e:
            raise RigError(f"rig needs tool: tcp_pose, payload_kg, payload_cog_m (missing {e})") from None
        return cls(*args, q_min_rad=q_min, q_max_rad=q_max)

    # -- properties ---------------------------------------------------------
    @property
    def pin_model(self) -> pin.Model:
        return self._model

    @property
    def tcp_pose(self) -> NDArray[np.float64]:
        """flange->TCP pose (6,) [m, rad]."""
        return self._tcp_pose

    @property
    def T_flange_tcp(self) -> NDArray[np.float64]:
        return self._T_flange_tcp

    @property
    def q_min_rad(self) -> NDArray[np.float64]:
        return self._q_min

    @property
    def q_max_rad(self) -> NDArray[np.float64]:
        return self._q_max

    # -- forward kinematics --------------------------------------------------
    def fk_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """T_base_tcp (4, 4) for joints (6,) [rad] (Pinocchio)."""
        q = _as_q(q)
        pin.framesForwardKinematics(self._model, self._data, q)
        return self._data.oMf[self._tcp_id].homogeneous.copy()

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """TCP pose (6,) [m, rad] in the base frame for joints (6,) [rad], |r| <= π, as `get_actual_tcp_pose()`."""
        return matrix_to_pose(self.fk_matrix(q))

    def fk_batch(self, Q: ArrayLike) -> NDArray[np.float64]:
        """T_base_tcp (n, 4, 4) for joints (n, 6) [rad] (vectorised DH, equal to fk_matrix)."""
        return ur_ik.fk_flange(_as_q(Q, "Q")) @ self._T_flange_tcp

    def points_batch(self, Q: ArrayLike, points_tcp_m: ArrayLike) -> NDArray[np.float64]:
        """Base-frame positions (k, n, 3) [m] of points (k, 3) fixed in the TCP frame, for joints
        Q (n, 6) [rad]: fk_batch(Q) applied to each point, with the DH chain written out per
        component (a fifth of the cost of stacked 4x4 products)."""
        Q = _as_q(Q, "Q").reshape(-1, 6)
        pts = np.asarray(points_tcp_m, dtype=float).reshape(-1, 3)
        dh = ur_ik.UR5E_DH
        n = len(Q)
        x, y, z = (np.repeat(np.eye(3)[:, k:k + 1], n, axis=1) for k in range(3))  # columns of R, (3, n)
        pos = np.zeros((3, n))
        for i in range(6):
            c, s = np.cos(Q[:, i]), np.sin(Q[:, i])
            ca, sa = np.cos(dh.alpha_rad[i]), np.sin(dh.alpha_rad[i])
            x, y = c * x + s * y, c * y - s * x  # R Rz(q)
            pos = pos + dh.a_m[i] * x + dh.d_m[i] * z
            y, z = ca * y + sa * z, ca * z - sa * y  # R Rz(q) Rx(alpha)
        flange = self._T_flange_tcp[:3, :3] @ pts.T + self._T_flange_tcp[:3, 3:4]  # (3, k) in the flange frame
        out = np.empty((len(pts), n, 3))
        for j in range(len(pts)):
            out[j] = (pos + flange[0, j] * x + flange[1, j] * y + flange[2, j] * z).T
        return out

    # -- differential kinematics ---------------------------------------------
    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """TCP Jacobian (6, 6) at joints (6,) [rad]: rows [v; ω] [m/s, rad/s] per joint rate, in base-frame axes."""
        q = _as_q(q)
        return pin.computeFrameJacobian(
            self._model, self._data, q, self._tcp_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        ).copy()

    def tcp_velocity_batch(self, Q: ArrayLike, QD: ArrayLike) -> NDArray[np.float64]:
        """TCP linear velocity (n, 3) [m/s] in base axes, J_v(q)·qd, for joints Q (n, 6) [rad] and
        rates QD (n, 6) [rad/s] (vectorised DH, equal to `jacobian(q)[:3] @ qd`)."""
        return self.twist_batch(Q, QD, angular=False)

    def twist_batch(self, Q: ArrayLike, QD: ArrayLike, T_flange_frame: ArrayLike | None = None,
                    angular: bool = True) -> NDArray[np.float64]:
        """Twist (n, 6) [m/s, rad/s] in base axes of a frame fixed to the flange (T_flange_frame (4, 4);
        None: the TCP), J(q)·qd, for joints Q (n, 6) [rad] and rates QD (n, 6) [rad/s]; (n, 3), its
        linear velocity alone, without `angular`.

        Joint i turns about z of DH frame i-1, so its column is [z_{i-1} × (p - o_{i-1}); z_{i-1}]."""
        Q, QD = _as_q(Q, "Q"), _as_q(QD, "QD")
        dh = ur_ik.UR5E_DH
        T = np.broadcast_to(np.eye(4), Q.shape[:-1] + (4, 4))
        frames = [T]
        for i in range(6):
            T = T @ ur_ik._dh(Q[..., i], dh.d_m[i], dh.a_m[i], dh.alpha_rad[i])
            frames.append(T)
        F = self._T_flange_tcp if T_flange_frame is None else np.asarray(T_flange_frame, dtype=float)
        p_tcp = (T @ F)[..., :3, 3]
        out = np.zeros(Q.shape[:-1] + ((6,) if angular else (3,)))
        v, w = out[..., :3], out[..., 3:]
        zxr = np.empty(Q.shape[:-1] + (3,))
        for i in range(6):
            z, o = frames[i][..., :3, 2], frames[i][..., :3, 3]
            r = p_tcp - o
            # z × r component by component, as np.cross computes it (without its axis handling)
            zxr[..., 0] = z[..., 1] * r[..., 2] - z[..., 2] * r[..., 1]
            zxr[..., 1] = z[..., 2] * r[..., 0] - z[..., 0] * r[..., 2]
            zxr[..., 2] = z[..., 0] * r[..., 1] - z[..., 1] * r[..., 0]
            v += QD[..., i:i + 1] * zxr
            if angular:
                w += QD[..., i:i + 1] * z
        return out

    def manipulability(self, q: ArrayLike) -> float:
        """Yoshikawa's sqrt(det(J Jᵀ)) = |det J| [m^3] of the full 6x6 Jacobian.

        The full Jacobian catches the elbow, wrist and shoulder singularities
        (the position Jacobian misses the wrist one) and its determinant does
        not depend on the TCP offset. Compare with MANIPULABILITY_MIN_M3.
        """
        return float(manipulability_batch(_as_q(q)[None])[0])

    # -- inverse kinematics --------------------------------------------------
    def _wrap_into_limits(self, q: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pick each angle's 2π-equivalent nearest q_ref inside the limits; NaN if none is."""
        return ur_ik.wrap_into_limits(q, q_ref, self._q_min, self._q_max)

    def ik_all_batch(
        self, T_base_tcp: ArrayLike, q_ref: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """All 8 branches for poses (n, 6) or transforms (n, 4, 4).

        Returns q (n, 8, 6) [rad], each joint the 2π-equivalent nearest
        q_ref [rad] ((6,) or (n, 6); default zeros) within the joint limits, and
        valid (n, 8). Branch k has signs ur_ik.BRANCH_SIGNS[k] (shoulder, wrist, elbow).
        """
        T = _as_T(T_base_tcp, "T_base_tcp")
        if T.ndim != 3:
            raise KinematicsError(f"ik_all_batch takes (n, 4, 4) or (n, 6), got {T.shape}")
        n = T.shape[0]
        q_ref = np.zeros((n, 6)) if q_ref is None else np.broadcast_to(_as_q(q_ref, "q_ref"), (n, 6))
        raw, valid = ur_ik.ik_flange(T @ self._T_tcp_flange, q_ref[:, 5])
        q = self._wrap_into_limits(raw, q_ref[:, None, :])
        valid = valid & ~np.isnan(q).any(-1)
        return q, valid

    def _solve_one(self, T_base_tcp: NDArray[np.float64], q_ref: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """ik_all_batch for one pose (4, 4): q (8, 6), valid (8,), in scalar maths."""
        raw, valid = ur_ik.ik_flange_one(T_base_tcp @ self._T_tcp_flange, float(q_ref[5]))
        q = self._wrap_into_limits(raw, q_ref)
        return q, valid & ~np.isnan(q).any(-1)

    def ik_all(self, T_base_tcp: ArrayLike, q_ref: ArrayLike | None = None) -> NDArray[np.float64]:
        """All valid solutions (k, 6) [rad], k <= 8, for one pose (6,) or T_base_tcp (4, 4); see ik_all_batch."""
        T = _as_T(T_base_tcp, "T_base_tcp")
        if T.shape != (4, 4):
            raise KinematicsError(f"ik_all takes one pose; use ik_all_batch for shape {T.shape}")
        q, valid = self._solve_one(T, np.zeros(6) if q_ref is None else _as_q(q_ref, "q_ref"))
        return q[valid]

    def ik_near_batch(
        self, T_base_tcp: ArrayLike, q_near: ArrayLike, weights: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Solutions (n, 6) nearest q_near ((6,) or (n, 6)) in weighted squared joint
        distance (the controller's `get_inverse_kin` rule), and reached (n,); NaN rows where not."""
        T = _as_T(T_base_tcp, "T_base_tcp")
        q_near = _as_q(q_near, "q_near")
        q, valid = self.ik_all_batch(T, q_near)
        w = _UNIT_WEIGHTS if weights is None else np.asarray(weights, dtype=float)
        dist = np.where(valid, np.sum(w * (q - np.broadcast_to(q_near, (len(T), 6))[:, None]) ** 2, -1), np.inf)
        best = np.argmin(dist, axis=1)
        out = q[np.arange(len(T)), best]
        ok = valid.any(1)
        out[~ok] = np.nan
        return out, ok

    def ik_raw_batch(self, T_base_tcp: ArrayLike, q6_ref_rad: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The closed form's 8 branches (n, 8, 6) [rad] in [-π, π] and valid (n, 8) for poses (n, 6)
        or (n, 4, 4), before any wrapping: with `ik_near_raw`, ik_near for many poses whose
        reference joints are known only one at a time. q6_ref_rad (n,) is used where the wrist
        is singular."""
        T = _as_T(T_base_tcp, "T_base_tcp").reshape(-1, 4, 4)
        return ur_ik.ik_flange(T @ self._T_tcp_flange, q6_ref_rad)

    def ik_near_raw(self, raw: NDArray[np.float64], valid: NDArray[np.bool_], q_near: ArrayLike) -> NDArray[np.float64]:
        """ik_near from one pose's ik_raw_batch row, raw (8, 6) and valid (8,); KinematicsError if
        no branch is within the joint limits. Equal to ik_near where the wrist is not singular
        (there ik_near takes q_near's wrist 3)."""
        q_near = _as_q(q_near, "q_near")
        q = self._wrap_into_limits(raw, q_near)
        best = self._nearest(q, valid & ~np.isnan(q).any(-1), q_near, None)
        if best is None:
            raise KinematicsError("pose out of reach within the joint limits")
        return best

    @staticmethod
    def _nearest(q: NDArray[np.float64], valid: NDArray[np.bool_], q_near: NDArray[np.float64],
                 weights: ArrayLike | None) -> NDArray[np.float64] | None:
        """The valid row of q (8, 6) nearest q_near in weighted squared joint distance, or None."""
        if not valid.any():
            return None
        dist = (q - q_near) ** 2 @ (_UNIT_WEIGHTS if weights is None else np.asarray(weights, dtype=float))
        dist[~valid] = np.inf
        return q[int(np.argmin(dist))]

    def ik_near(self, T_base_tcp: ArrayLike, q_near: ArrayLike, weights: ArrayLike | None = None) -> NDArray[np.float64]:
        """The solution (6,) [rad] nearest q_near (6,) [rad] in weighted squared joint distance;
        KinematicsError if the pose (6,) or T (4, 4) is unreachable within the joint limits."""
        T = _as_T(T_base_tcp, "T_base_tcp")
        if T.shape != (4, 4):
            raise KinematicsError(f"ik_near takes one pose; use ik_near_batch for shape {T.shape}")
        q_near = _as_q(q_near, "q_near")
        best = self._nearest(*self._solve_one(T, q_near), q_near, weights)
        if best is None:
            raise KinematicsError(f"pose {np.round(matrix_to_pose(T), 4).tolist()} is out of reach ({self._reach_note(T)})")
        return best

    def _reach_note(self, T: NDArray[np.float64]) -> str:
        p05 = (T @ self._T_tcp_flange)[:3, 3] - ur_ik.UR5E_DH.d_m[5] * (T @ self._T_tcp_flange)[:3, 2]
        return f"wrist centre {np.linalg.norm(p05 - [0, 0, ur_ik.UR5E_DH.d_m[0]]):.3f} m from the shoulder, max ~0.85 m"

    def branch_of(self, q: ArrayLike) -> int:
        """Index 0..7 of the IK branch (signs ur_ik.BRANCH_SIGNS) that joints (6,) [rad] lie on."""
        q = _as_q(q)
        raw, valid = ur_ik.ik_flange(ur_ik.fk_flange(q)[None], q[5])
        d = np.where(valid[0], np.sum(np.angle(np.exp(1j * (raw[0] - q))) ** 2, -1), np.inf)
        return int(np.argmin(d))

    def reachable(self, T_base_tcp: ArrayLike) -> bool:
        """Whether any branch reaches the pose (6,) or T (4, 4) within the joint limits."""
        return bool(self.ik_all(T_base_tcp).shape[0])

    def ik_path(
        self,
        poses: ArrayLike,
        q_start: ArrayLike,
        *,
        max_step_rad: float = DEFAULT_MAX_STEP_RAD,
        within_limits: bool = True,
    ) -> IKPathResult:
        """Joint path for a dense tool path (n, 6) or (n, 4, 4), continuous with q_start (6,) [rad].

        Sample 0 takes the solution nearest q_start; each later sample stays
        on that branch, unwrapped against the previous sample, the way the
        controller's incremental IK follows a movel. Sample i is a flip when
        the branch loses the pose, when another branch is nearer the previous
        joints (a singularity was crossed), or when a joint steps more than
        max_step_rad. After a lost branch, samples take the nearest valid
        solution. Raises KinematicsError when a sample is out of reach or (within_limits) outside
        the joint limits.
        Only the start branch is solved where the other seven provably are
        not nearer; the result is that of solving all eight everywhere.
        """
        T = _as_T(poses, "poses")
        if T.ndim != 3 or T.shape[0] < 1:
            raise KinematicsError(f"ik_path takes poses (n, 6) or (n, 4, 4), got {T.shape}")
        q_start = _as_q(q_start, "q_start")
        T_flange = T @ self._T_tcp_flange
        followed = self._follow_start_branch(T_flange, q_start)
        q, flips = followed if followed is not None else self._follow_all_branches(T, T_flange, q_start)
        step = np.abs(np.diff(q, axis=0))
        flips |= step.max(-1, initial=0.0) > max_step_rad
        outside = ((q < self._q_min) | (q > self._q_max)).any(-1)
        if within_limits and outside.any():
            i = int(np.argmax(outside))
            raise KinematicsError(
                f"path sample {i} needs joints {np.round(q[i], 3).tolist()} outside the limits "
                f"{np.round(self._q_min, 3).tolist()}..{np.round(self._q_max, 3).tolist()} rad"
            )
        manip = manipulability_batch(q)
        i_min = int(np.argmin(manip))
        return IKPathResult(
            q=q,
            branch_flips=[int(i) + 1 for i in np.flatnonzero(flips)],
            max_step_rad=float(step.max()) if step.size else 0.0,
            min_manipulability=float(manip[i_min]),
            argmin_manipulability=i_min,
        )

    def ik_paths_batch(
        self,
        T_base_tcp: ArrayLike,
        q_start: ArrayLike,
        *,
        max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """`ik_path` for p tool paths of m samples at once, T_base_tcp (p, m, 4, 4), each continuous
        with its row of q_start (p, 6) [rad]: joints (p, m, 6), flips (p, m - 1) (True at sample
        i + 1 where ik_path lists i + 1 in branch_flips), and done (p,).

        As ik_path, only each path's start branch is solved, and all eight only where the others
        may be nearer. A path is not done (its rows are NaN) where ik_path would solve all eight
        everywhere: the start branch losing a pose (or sample 0 out of reach); and not where a
        sample is outside the joint limits (ik_path raises). ik_path gives the answer there."""
        T = _as_T(T_base_tcp, "T_base_tcp")
        q_start = _as_q(q_start, "q_start").reshape(-1, 6)
        if T.ndim != 4 or T.shape[0] != len(q_start) or T.shape[1] < 1:
            raise KinematicsError(f"ik_paths_batch takes poses (p, m, 4, 4) and q_start (p, 6), got "
                                  f"{T.shape}, {q_start.shape}")
        p, m = T.shape[:2]
        T_flange = T @ self._T_tcp_flange
        raw0, valid0 = ur_ik.ik_flange(T_flange[:, 0], q_start[:, 5])
        q0 = self._wrap_into_limits(raw0, q_start[:, None, :])  # (p, 8, 6)
        d0 = np.where(valid0 & ~np.isnan(q0).any(-1), np.sum((q0 - q_start[:, None, :]) ** 2, -1), np.inf)
        k0 = np.argmin(d0, axis=1)
        rows = np.arange(p)
        done = np.isfinite(d0[rows, k0])
        branch = np.zeros((p, m, 6))
        separation = np.zeros((p, m))
        for k in np.unique(k0[done]):
            mine = np.flatnonzero(done & (k0 == k))
            q_k, valid, sep = ur_ik.ik_flange_branch(T_flange[mine].reshape(-1, 4, 4), int(k),
                                                     np.repeat(q_start[mine, 5], m))
            branch[mine], separation[mine] = q_k.reshape(-1, m, 6), sep.reshape(-1, m)
            done[mine] &= valid.reshape(-1, m).all(-1)
        branch = np.where(done[:, None, None], branch, 0.0)
        steps = np.angle(np.exp(1j * np.diff(branch, axis=1)))
        q = q0[rows, k0][:, None, :] + np.concatenate([np.zeros((p, 1, 6)), np.cumsum(steps, axis=1)], axis=1)
        own = np.sum(np.diff(q, axis=1) ** 2, -1)  # (p, m - 1)
        flips = np.zeros((p, m - 1), dtype=bool)
        # as _follow_start_branch: another branch can be nearer only where separation < 2 sqrt(own)
        near = done[:, None] & (separation[:, 1:] < 2.0 * np.sqrt(own) + _SEPARATION_MARGIN_RAD)
        pi, si = np.nonzero(near)
        if pi.size:
            raw, valid8 = ur_ik.ik_flange(T_flange[pi, si + 1], q_start[pi, 5])
            flips[pi, si] = self._nearer_branch(raw, valid8, q[pi, si], own[pi, si])
        flips |= np.abs(np.diff(q, axis=1)).max(-1, initial=0.0) > max_step_rad
        done &= ~((q < self._q_min) | (q > self._q_max)).any((1, 2))
        q[~done] = np.nan
        return q, flips & done[:, None], done

    def _start_branch(
        self, raw0: NDArray[np.float64], valid0: NDArray[np.bool_], q_start: NDArray[np.float64]
    ) -> tuple[int, NDArray[np.float64]] | None:
        """The branch (index, joints (6,)) of sample 0's solutions raw0 (8, 6) nearest q_start within
        the limits; None if none is."""
        q0 = self._wrap_into_limits(raw0, q_start)
        d0 = np.where(valid0 & ~np.isnan(q0).any(-1), np.sum((q0 - q_start) ** 2, -1), np.inf)
        if not np.isfinite(d0).any():
            return None
        k0 = int(np.argmin(d0))
        return k0, q0[k0]

    def _follow_start_branch(
        self, T_flange: NDArray[np.float64], q_start: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]] | None:
        """_follow_all_branches' joints and flips, solving the start branch alone wherever the
        other seven provably cannot be nearer; None where the branch loses a pose (or sample 0 has
        no solution), which the full solve handles and reports."""
        raw0, valid0 = ur_ik.ik_flange(T_flange[:1], q_start[5])
        start = self._start_branch(raw0[0], valid0[0], q_start)
        if start is None:
            return None
        k0, q0 = start
        branch, valid, separation = ur_ik.ik_flange_branch(T_flange, k0, q_start[5])
        if not valid.all():
            return None
        q = self._unwrap(branch, q0)
        own = np.sum(np.diff(q, axis=0) ** 2, -1)
        flips = np.zeros(len(own), dtype=bool)
        # A branch at least `separation` from this sample is at least separation - √own from the
        # previous one (triangle inequality on the joint torus), so it can be nearer than this
        # branch's √own only where separation < 2√own: solve all eight there.
        near = np.flatnonzero(separation[1:] < 2.0 * np.sqrt(own) + _SEPARATION_MARGIN_RAD)
        if near.size:
            raw, valid8 = ur_ik.ik_flange(T_flange[near + 1], q_start[5])
            flips[near] = self._nearer_branch(raw, valid8, q[near], own[near])
        return q, flips

    def _follow_all_branches(
        self, T: NDArray[np.float64], T_flange: NDArray[np.float64], q_start: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """All 8 branches at every sample: joints (n, 6) and flips (n - 1,) for samples 1.. (lost or
        a nearer branch), raising KinematicsError for a sample out of reach."""
        raw, valid = ur_ik.ik_flange(T_flange, q_start[5])
        unreachable = ~valid.any(1)
        if unreachable.any():
            i = int(np.argmax(unreachable))
            raise KinematicsError(f"path sample {i} of {len(T)} is out of reach ({self._reach_note(T[i])})")
        start = self._start_branch(raw[0], valid[0], q_start)
        if start is None:
            raise KinematicsError("path sample 0 has no solution within the joint limits")
        k0, q0 = start
        # Follow branch k0: unwrap each joint along the path from its start value.
        branch = raw[:, k0, :]
        lost = np.isnan(branch).any(-1)
        q = self._follow(branch, q0, lost, raw, valid)
        own = np.sum(np.diff(q, axis=0) ** 2, -1)
        return q, lost[1:] | self._nearer_branch(raw[1:], valid[1:], q[:-1], own)

    @staticmethod
    def _nearer_branch(
        raw: NDArray[np.float64], valid: NDArray[np.bool_], q_prev: NDArray[np.float64], own: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """Whether a valid solution of raw (m, 8, 6) is nearer q_prev (m, 6) than the followed one, which
        is own (m,) [rad²] away: a singularity was crossed."""
        cand = raw + 2 * np.pi * np.round((q_prev[:, None, :] - raw) / (2 * np.pi))
        dist = np.where(valid, np.sum((cand - q_prev[:, None, :]) ** 2, -1), np.inf)
        return dist.min(-1) < own - 1e-12

    @staticmethod
    def _unwrap(branch: NDArray[np.float64], q0: NDArray[np.float64]) -> NDArray[np.float64]:
        """Solutions of one branch (n, 6), each joint unwrapped along the path from q0 (6,)."""
        steps = np.angle(np.exp(1j * np.diff(branch, axis=0)))
        return q0 + np.vstack([np.zeros(6), np.cumsum(steps, axis=0)])

    @classmethod
    def _follow(
        cls,
        branch: NDArray[np.float64],
        q0: NDArray[np.float64],
        lost: NDArray[np.bool_],
        raw: NDArray[np.float64],
        valid: NDArray[np.bool_],
    ) -> NDArray[np.float64]:
        """Unwrap the followed branch (n, 6) from q0; fill lost samples with the nearest valid solution."""
        if not lost.any():
            return cls._unwrap(branch, q0)
        q = np.empty_like(branch)
        q[0] = q0
        for i in range(1, len(branch)):
            cand = raw[i] + 2 * np.pi * np.round((q[i - 1] - raw[i]) / (2 * np.pi))
            if lost[i]:
                d = np.where(valid[i], np.sum((cand - q[i - 1]) ** 2, -1), np.inf)
                q[i] = cand[int(np.argmin(d))]
            else:
                q[i] = q[i - 1] + np.angle(np.exp(1j * (branch[i] - q[i - 1])))
        return q

    # -- dynamics --------------------------------------------------------------
    def rnea(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray[np.float64]:
        """Joint torques (6,) [N m] for q [rad], qd [rad/s], qdd [rad/s^2] (6,), with gravity and the payload."""
        return pin.rnea(self._model, self._data, _as_q(q), _as_q(qd, "qd"), _as_q(qdd, "qdd")).copy()

    def rnea_batch(self, Q: ArrayLike, QD: ArrayLike, QDD: ArrayLike) -> NDArray[np.float64]:
        """Joint torques (n, 6) [N m] along a trajectory: Q [rad], QD [rad/s], QDD [rad/s^2], each (n, 6);
        equal to `rnea` per sample (the same model's links, in vectorised Newton-Euler from
        _RNEA_BATCH_MIN samples on: below that Pinocchio's per-sample call is faster)."""
        Q, QD, QDD = (np.ascontiguousarray(_as_q(x)).reshape(-1, 6) for x in (Q, QD, QDD))
        if len(Q) >= _RNEA_BATCH_MIN:
            return self._chain.rnea(Q, QD, QDD)
        return np.array([pin.rnea(self._model, self._data, q, v, a) for q, v, a in zip(Q, QD, QDD)]).reshape(-1, 6)


@dataclass(frozen=True)
class _Chain:
    """The Pinocchio model's serial chain of z-axis revolute joints, for vectorised inverse dynamics.

    Per joint i: placement in its parent (rotation R (3, 3), translation p (3,)), link mass [kg],
    centre of mass c (3,) [m] and rotational inertia about it (3, 3) [kg m^2], in the joint's frame."""

    R: NDArray[np.float64]  # (6, 3, 3)
    p: NDArray[np.float64]  # (6, 3)
    mass: NDArray[np.float64]  # (6,)
    com: NDArray[np.float64]  # (6, 3)
    inertia: NDArray[np.float64]  # (6, 3, 3)
    gravity: NDArray[np.float64]  # (3,) [m/s^2]

    @classmethod
    def of(cls, model: pin.Model) -> _Chain:
        if model.njoints != 7 or any(model.joints[i].shortname() != "JointModelRZ" or model.parents[i] != i - 1
                                     for i in range(1, 7)):
            raise KinematicsError("the UR5e model must be a chain of six z-axis revolute joints")
        ids = range(1, 7)
        return cls(np.array([model.jointPlacements[i].rotation for i in ids]),
                   np.array([model.jointPlacements[i].translation for i in ids]),
                   np.array([model.inertias[i].mass for i in ids]),
                   np.array([model.inertias[i].lever for i in ids]),
                   np.array([model.inertias[i].inertia for i in ids]),
                   np.array(model.gravity.linear))

    def rnea(self, Q: NDArray[np.float64], QD: NDArray[np.float64], QDD: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torques (n, 6) [N m]: outward velocities and accelerations (the base accelerating against
        gravity), inward forces and moments, each joint's torque their z component. A vector is a
        tuple of its three (n,) components and every product is written out: numpy's cross,
        einsum and stacking cost more than the maths."""
        n = len(Q)
        zero = np.zeros(n)
        w = dw = (zero, zero, zero)
        a = tuple(np.full(n, -g) for g in self.gravity)
        c, s = np.cos(Q).T, np.sin(Q).T
        F, N = [], []
        for i in range(6):
            p = self.p[i]
            a = _add(a, _cross(dw, p), _cross(w, _cross(w, p)))  # at the child's origin, parent axes
            # into the child's axes: R = R_placement Rz(q), so R^T x = Rz^T (R_placement^T x)
            w, dw, a = (_rot_z_t(_mat_t(self.R[i], x), c[i], s[i]) for x in (w, dw, a))
            qd, qdd = QD[:, i], QDD[:, i]
            dw = (dw[0] + w[1] * qd, dw[1] - w[0] * qd, dw[2] + qdd)  # + w x (z qd) + z qdd
            w = (w[0], w[1], w[2] + qd)
            com, inertia = self.com[i], self.inertia[i]
            a_com = _add(a, _cross(dw, com), _cross(w, _cross(w, com)))
            F.append(tuple(self.mass[i] * x for x in a_com))
            N.append(_add(_mat(inertia, dw), _cross(w, _mat(inertia, w))))
        tau = np.empty((n, 6))
        f = m = (zero, zero, zero)
        for i in range(5, -1, -1):
            if i < 5:  # the child's force and moment, in this frame's axes, about this origin
                f_c = _mat(self.R[i + 1], _rot_z(f, c[i + 1], s[i + 1]))
                m = _add(_mat(self.R[i + 1], _rot_z(m, c[i + 1], s[i + 1])), _cross(self.p[i + 1], f_c))
                f = f_c
            m = _add(m, N[i], _cross(self.com[i], F[i]))
            f = _add(f, F[i])
            tau[:, i] = m[2]
        return tau


def _add(*vs):
    return tuple(sum(c) for c in zip(*vs))


def _cross(x, y):
    """x × y, each a vector (three (n,) arrays or floats)."""
    return (x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0])


def _mat(R: NDArray[np.float64], x):
    """R (3, 3) times the vector x."""
    return tuple(R[r, 0] * x[0] + R[r, 1] * x[1] + R[r, 2] * x[2] for r in range(3))


def _mat_t(R: NDArray[np.float64], x):
    """R^T x."""
    return tuple(R[0, r] * x[0] + R[1, r] * x[1] + R[2, r] * x[2] for r in range(3))


def _rot_z(x, c: NDArray[np.float64], s: NDArray[np.float64]):
    """Rz(q) x, c = cos q, s = sin q (n,)."""
    return (c * x[0] - s * x[1], s * x[0] + c * x[1], x[2])


def _rot_z_t(x, c: NDArray[np.float64], s: NDArray[np.float64]):
    """Rz(q)^T x."""
    return (c * x[0] + s * x[1], -s * x[0] + c * x[1], x[2])
