"""Whole-move trajectories, computed when a move starts and then stepped through.

A move's samples are the controller ticks of `motion_model.tick_times`. movej
interpolates the joints linearly along the leading axis' profile. movel puts
the TCP on the straight line (orientation slerped) and solves the IK of every
sample in one batch, following the start configuration's branch like the
controller's incremental IK; a branch change or a joint jump is an error.
movej's joint speeds and accelerations are the profile's, exactly; movel's
are three-point differences of the IK solutions on the tick grid. TCP speeds
(the base frame's [vx, vy, vz, ωx, ωy, ωz]) are exact for movel (the line's
direction times the path speed), central differences of the TCP pose over ±DIFF_STEP_S for movej
(at the peak of a short triangular profile they read up to h / (2 t_accel) low, 0.3 % for a 34 ms
lift: kept, so that verify's reports stay as they were) and J(q)·qd for speedj (the directional
derivative its central differences along qd approximated, to 1e-8 m/s, at half the cost).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler import motion_model as mm
from compiler.kinematics.pose import matrix_to_rotvec, pose_to_matrix, rotvec_to_matrix
from compiler.sim.urscript import twist_native
from compiler.sim.urscript.functions import Wait
from compiler.sim.urscript.speed_control import Frames
from compiler.sim.urscript.values import BuiltinError

# Time step [s] of movej's central differences for the TCP speed.
DIFF_STEP_S = 1e-4
# A joint moving more than this many times its speed limit (π rad/s) within one
# tick is a jump (a configuration flip), not motion the arm can make.
JUMP_FACTOR = 4.0
UR5E_JOINT_SPEED_MAX_RAD_S = np.pi


class IKPath(Protocol):
    q: NDArray[np.float64]  # (n, 6) [rad]
    branch_flips: list[int]


class Kinematics(Protocol):
    """What the controller needs of an arm model (compiler.kinematics.ur5e.UR5eModel has it).

    Transforms are T_base_tcp of the model's own TCP (`T_flange_tcp`)."""

    @property
    def T_flange_tcp(self) -> NDArray[np.float64]: ...
    @property
    def q_min_rad(self) -> NDArray[np.float64]: ...
    @property
    def q_max_rad(self) -> NDArray[np.float64]: ...
    def fk_batch(self, Q: ArrayLike) -> NDArray[np.float64]: ...
    def twist_batch(self, Q: ArrayLike, QD: ArrayLike, T_flange_frame: ArrayLike | None = None) -> NDArray[np.float64]: ...
    def ik_near(self, T_base_tcp: ArrayLike, q_near: ArrayLike) -> NDArray[np.float64]: ...
    def ik_path(self, poses: ArrayLike, q_start: ArrayLike, *, max_step_rad: float, within_limits: bool) -> IKPath: ...


@dataclass(frozen=True, slots=True)
class MoveInfo:
    """The motion command being executed: kind ("movej" / "movel"), script line, target
    (joints (6,) [rad] for movej, TCP pose (6,) for movel), start time and profile."""

    kind: str
    line: int
    target: tuple[float, ...]  # speedj: the joint speeds (6,) [rad/s]
    start_s: float
    profile: mm.MoveProfile | None  # None for speedj (the speed-mode model's, speed_control.py)
    speed_duration_s: float = 0.0  # speedj: its program time

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s if self.profile is not None else self.speed_duration_s


@dataclass(frozen=True, slots=True, eq=False)
class Motion(Wait):
    """A planned move: per-tick samples, each array (n, 6) and read-only. The TCP poses are
    not planned: they are FK of q, which the controller computes only for the ticks it shows."""

    info: MoveInfo
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    tcp_speed: NDArray[np.float64]
    stop: LimitStop | None = None  # the move was cut short at a joint limit
    target_q: NDArray[np.float64] | None = None  # (n, 6) the controller's target where it differs from q (speedj)
    target_qd: NDArray[np.float64] | None = None  # (n, 6) its speed [rad/s], with target_q

    def __post_init__(self) -> None:
        for a in (self.q, self.qd, self.qdd, self.tcp_speed, self.target_q, self.target_qd):
            if a is not None:
                a.flags.writeable = False

    @property
    def n_ticks(self) -> int:
        return len(self.q)


@dataclass(frozen=True, slots=True, eq=False)
class Hold(Wait):
    """The program waits `n_ticks` control periods with the arm still (sleep, sync)."""

    n_ticks: int


def tcp_twist(T_minus: NDArray[np.float64], T_plus: NDArray[np.float64], h_s: float) -> NDArray[np.float64]:
    """Central-difference TCP velocity (n, 6) [m/s, rad/s] from transforms (n, 4, 4) at t∓h."""
    v = (T_plus[:, :3, 3] - T_minus[:, :3, 3]) / (2 * h_s)
    w = matrix_to_rotvec(T_plus[:, :3, :3] @ np.swapaxes(T_minus[:, :3, :3], -1, -2)) / (2 * h_s)
    return np.concatenate([v, w], axis=1)


@dataclass(frozen=True, slots=True)
class LimitStop:
    """Why a move was cut short: its path leaves the joint limits on `joint` (0-based), whose extreme
    over the planned move is value_rad, beyond bound_rad. The program stops once the cut move ends."""

    joint: int
    value_rad: float
    bound_rad: float
    message: str


def _cut_at_joint_limits(kin: Kinematics, m: Motion, q_end: NDArray[np.float64] | None, what: str) -> Motion:
    """`m` up to the sample before its path first leaves the model's joint limits, carrying a LimitStop
    (as a controller protective-stops before the limit rather than refusing the move); else `m`.
    q_end (6,) is checked too: a move of no tick can still aim beyond a limit. A Motion with a target
    (speedj) is cut where its target leaves them, ahead of the arm by the dead time (q_end None)."""
    lo, hi = kin.q_min_rad, kin.q_max_rad
    Q = m.target_q if m.target_q is not None else np.concatenate([m.q, q_end[None]])
    bad = (Q < lo) | (Q > hi)
    rows = bad.any(axis=1)
    if not rows.any():
        return m
    k = int(np.argmax(rows))
    j = int(np.argmax(bad[k]))
    at_low = bool(Q[k, j] < lo[j])
    value = float(Q[:, j].min() if at_low else Q[:, j].max())
    stop = LimitStop(j, value, float(lo[j] if at_low else hi[j]),
                     f"{what}: joint {j} at {value:.4f} rad is outside its limits [{lo[j]:.4f}, {hi[j]:.4f}]")
    k = min(k, m.n_ticks)
    return Motion(m.info, m.q[:k], m.qd[:k], m.qdd[:k], m.tcp_speed[:k], stop,
                  None if m.target_q is None else m.target_q[:k], None if m.target_qd is None else m.target_qd[:k])


def plan_movej(
    kin: Kinematics, C: NDArray[np.float64], q0: NDArray[np.float64], q1: NDArray[np.float64],
    profile_args: tuple[float, float, float], period_s: float, start_s: float, line: int,
) -> Motion:
    """movej from joints q0 to q1 (6,) [rad]; C = T_modeltcp_activetcp (4, 4); profile_args (a, v, t)."""
    D = mm.movej_distance(q0, q1)
    prof = mm.move_profile(D, *profile_args)
    ts = mm.tick_times(prof.duration_s, period_s)
    info = MoveInfo("movej", line, tuple(float(x) for x in q1), start_s, prof)
    if len(ts) == 0:
        return _cut_at_joint_limits(kin, _empty(info), q1, "movej target")
    direction = (q1 - q0) / D if D > 0 else np.zeros(6)

    def joints(t: NDArray[np.float64]) -> NDArray[np.float64]:
        return q0 + np.asarray(prof.s(t))[:, None] * direction

    q = joints(ts)
    q[-1:] = q1  # land exactly on the target
    qd = np.asarray(prof.sd(ts))[:, None] * direction
    qdd = np.asarray(prof.sdd(ts))[:, None] * direction
    # t ∓ h in one batch: most movej are short, where the per-call cost dominates.
    T = kin.fk_batch(joints(np.concatenate([ts - DIFF_STEP_S, ts + DIFF_STEP_S]))) @ C
    speed = tcp_twist(T[:len(ts)], T[len(ts):], DIFF_STEP_S)
    return _cut_at_joint_limits(kin, Motion(info, q, qd, qdd, speed), q1, "movej target")


def plan_movel(
    kin: Kinematics, C: NDArray[np.float64], q0: NDArray[np.float64], p0: NDArray[np.float64],
    p1: NDArray[np.float64], profile_args: tuple[float, float, float], period_s: float, start_s: float, line: int,
) -> Motion:
    """movel from joints q0 (TCP pose p0) to TCP pose p1 (6,) of the active TCP; C as plan_movej."""
    D, _ = mm.movel_distance(p0, p1)
    prof = mm.move_profile(D, *profile_args)
    ts = mm.tick_times(prof.duration_s, period_s)
    n = len(ts)
    info = MoveInfo("movel", line, tuple(float(x) for x in p1), start_s, prof)
    if n == 0:
        return _empty(info)
    u = np.asarray(prof.s(ts)) / D if D > 0 else np.zeros(n)
    # The line as transforms: interpolate_pose's position and slerp, without its round trip
    # through rotation vectors.
    R0 = pose_to_matrix(p0)[:3, :3]
    delta = matrix_to_rotvec(R0.T @ pose_to_matrix(p1)[:3, :3])
    T_active = np.zeros((n, 4, 4))
    T_active[:, :3, :3] = R0 @ rotvec_to_matrix(u[:, None] * delta)
    T_active[:, :3, 3] = p0[:3] + u[:, None] * (p1[:3] - p0[:3])
    T_active[:, 3, 3] = 1.0
    max_step = JUMP_FACTOR * UR5E_JOINT_SPEED_MAX_RAD_S * period_s
    # The joint limits are the cut's (below): the arm stops before them rather than refusing the move.
    path = kin.ik_path(T_active @ np.linalg.inv(C), q0, max_step_rad=max_step, within_limits=False)
    inside = ((path.q >= kin.q_min_rad) & (path.q <= kin.q_max_rad)).all(axis=1)
    n_inside = n if inside.all() else int(np.argmin(inside))
    flips = [i for i in path.branch_flips if i < n_inside]  # past the cut the arm never goes
    if flips:
        i = flips[0]
        raise BuiltinError(
            f"movel: the inverse kinematics leaves the start configuration at t={ts[i]:.3f} s "
            f"into the move (sample {i + 1} of {n}): a joint flip or jump near a singularity"
        )
    q = path.q
    qd, qdd = grid_derivatives(ts, q, q0, period_s)
    # The tool's twist is the line's: position and the slerp's fixed axis, scaled by du/dt.
    du = (np.asarray(prof.sd(ts)) / D if D > 0 else np.zeros(n))[:, None]
    speed = np.concatenate([du * (p1[:3] - p0[:3]), du * (R0 @ delta)], axis=1)
    return _cut_at_joint_limits(kin, Motion(info, q, qd, qdd, speed), q[-1], "movel path")


def plan_speedj(kin: Kinematics, C: NDArray[np.float64], frames: "Frames", qd_cmd: NDArray[np.float64],
                t_s: float, start_s: float, line: int) -> Motion:
    """A speedj's frames (speed_control.Frames) as a Motion, with the TCP's speed at the arm's joint
    speed, cut at the joint limits like a move."""
    info = MoveInfo("speedj", line, tuple(float(x) for x in qd_cmd), start_s, None, t_s)
    q, qd = frames.q, frames.qd
    speed = twist_native.twist(kin, q, qd, kin.T_flange_tcp @ C)  # the active TCP's
    m = Motion(info, q, qd, frames.qdd, speed, None, frames.target_q, frames.target_qd)
    return _cut_at_joint_limits(kin, m, None, "speedj")


def grid_derivatives(
    ts: NDArray[np.float64], q: NDArray[np.float64], q0: NDArray[np.float64], period_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Speed and acceleration (n, 6) of samples q (n, 6) at move times ts (n,) [s].

    Three-point differences on the (possibly uneven) grid, padded with the
    start q0 at t = 0 and the arm at rest at the end one period after the
    last sample (what an RTDE log differentiated per sample shows).
    """
    t = np.concatenate([[0.0], ts, [ts[-1] + period_s]])
    x = np.concatenate([q0[None], q, q[-1:]])
    h1 = (t[1:-1] - t[:-2])[:, None]
    h2 = (t[2:] - t[1:-1])[:, None]
    xm, x0, xp = x[:-2], x[1:-1], x[2:]
    qd = (h1**2 * xp - h2**2 * xm + (h2**2 - h1**2) * x0) / (h1 * h2 * (h1 + h2))
    qdd = 2.0 * (h1 * xp - (h1 + h2) * x0 + h2 * xm) / (h1 * h2 * (h1 + h2))
    return qd, qdd


def _empty(info: MoveInfo) -> Motion:
    """A move that takes no tick (zero distance, t = 0)."""
    z = np.zeros((0, 6))
    return Motion(info, z, z.copy(), z.copy(), z.copy())
