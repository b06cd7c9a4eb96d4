"""Prove the emitted motion is within the rig's limits before the script is written.

The check runs on the motion program (what becomes the script), through the
controller's own profile (compiler.motion_model): peak joint speed, joint
acceleration and TCP speed of every move, and the IK branch along every
straight tool move. Strokes all lie on a string's taught line, so their
joint-space derivatives along the line are computed once per string and
bound every stroke on it; transitions and lifts are sampled one by one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.errors import KinematicsError, TimingError, Where
from compiler.ir.common import String
from compiler.ir.motion import Mark, MotionProgram, Move, MoveKind
from compiler.ir.performance import Performance
from compiler.kinematics.pose import interpolate_pose
from compiler.motion_model import move_profile, movej_distance, movel_distance
from compiler.planning import Planner
from compiler.rig import Rig

# Samples of one non-stroke move when it is checked (enough to resolve the
# trapezoid's phases; the derivatives are analytic in the path parameter).
MOVE_SAMPLES = 41
LINE_SAMPLES = 401


@dataclass(frozen=True, slots=True)
class MotionCheck:
    max_joint_speed_rad_s: float
    max_joint_accel_rad_s2: float
    max_tcp_speed_m_s: float
    ik_branch_flips: int
    min_clearance_m: float | None
    max_torque_fraction: float  # largest |tau| / tau_max over the moves that are not strokes


@dataclass(frozen=True, slots=True)
class _LineDerivs:
    """dq/ds and d2q/ds2 along a string's line, s in metres, sampled at LINE_SAMPLES u values."""

    dq_ds: np.ndarray  # (LINE_SAMPLES, 6) [rad/m], signed, s increasing frog -> tip
    d2q_ds2: np.ndarray  # (LINE_SAMPLES, 6) [rad/m^2]
    length_m: float

    def stroke_peaks(self, u0: float, u1: float, prof, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint peak |qd| [rad/s] and |qdd| [rad/s^2] (6,) of a stroke u0 -> u1 run with `prof`.

        qd = dq/ds * sd and qdd = dq/ds * sdd + d2q/ds2 * sd^2, sampled in time on the
        controller's profile (the signs of dq/ds are kept, so terms may cancel)."""
        t = np.linspace(0.0, duration_s, MOVE_SAMPLES)
        sign = 1.0 if u1 >= u0 else -1.0
        u = u0 + sign * prof.s(t) / self.length_m
        grid = np.linspace(0.0, 1.0, LINE_SAMPLES)
        d1 = np.stack([np.interp(u, grid, self.dq_ds[:, j]) for j in range(6)], axis=1) * sign
        d2 = np.stack([np.interp(u, grid, self.d2q_ds2[:, j]) for j in range(6)], axis=1)
        sd, sdd = prof.sd(t)[:, None], prof.sdd(t)[:, None]
        return np.abs(d1 * sd).max(0), np.abs(d1 * sdd + d2 * sd ** 2).max(0)


def _line_derivs(pl: Planner, s: String) -> _LineDerivs:
    line = pl.rig.line(s)
    u = np.linspace(0.0, 1.0, LINE_SAMPLES)
    res = pl.model.ik_path(line.pose_at(u), pl.q_ref(s))
    ds = line.length_m / (LINE_SAMPLES - 1)
    d1 = np.gradient(res.q, ds, axis=0)
    d2 = np.gradient(d1, ds, axis=0)
    return _LineDerivs(d1, d2, line.length_m)


def _bow_place(position_m: np.ndarray, pl: Planner, s: String) -> float | None:
    """Bow fraction u of a TCP position (3,) on string s's taught line, or None if off the line."""
    line = pl.rig.line(s)
    rel = position_m - line.frog_pose[:3]
    along = float(rel @ line.direction)
    on = np.linalg.norm(rel - along * line.direction) < 1e-6 and -1e-6 <= along <= line.length_m + 1e-6
    return along / line.length_m if on else None


def _stroke(pose_from: np.ndarray, pose_to: np.ndarray, pl: Planner) -> tuple[String, float, float] | None:
    """(string, u_from, u_to) when a movel runs along one string's line (a stroke), else None."""
    for s in String:
        u1 = _bow_place(pose_to[:3], pl, s)
        if u1 is not None:
            u0 = _bow_place(pose_from[:3], pl, s)
            return (s, u0, u1) if u0 is not None else None
    return None


@dataclass(frozen=True, slots=True)
class _Sampled:
    """One move sampled at MOVE_SAMPLES times through the controller's profile: (n, 6) arrays."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tcp_speed_m_s: float
    branch_flips: int


def _sample_move(move: Move, q0: np.ndarray, pose0: np.ndarray, pl: Planner) -> _Sampled:
    T = move.duration_ticks * pl.rig.limits.control_period_s
    t = np.linspace(0.0, T, MOVE_SAMPLES)
    if move.kind is MoveKind.MOVEJ:
        dist = movej_distance(q0, move.q_target_rad)
        prof = move_profile(dist, move.accel, move.speed, T)
        dq = (move.q_target_rad - q0) / dist
        q, qd, qdd = q0 + np.outer(prof.s(t), dq), np.outer(prof.sd(t), dq), np.outer(prof.sdd(t), dq)
        every = max(1, MOVE_SAMPLES // 10)
        J = np.stack([pl.model.jacobian(qi)[:3] for qi in q[::every]])
        tcp = float(np.linalg.norm(np.einsum("nij,nj->ni", J, qd[::every]), axis=1).max())
        return _Sampled(q, qd, qdd, tcp, 0)
    # movel: the IK path along the straight tool line, then the profile along it
    dist, _ = movel_distance(pose0, move.pose_target)
    prof = move_profile(dist, move.accel, move.speed, T)
    u = np.linspace(0.0, 1.0, MOVE_SAMPLES)
    res = pl.model.ik_path(interpolate_pose(pose0, move.pose_target, u), q0)
    s_grid = u * dist
    d1 = np.gradient(res.q, s_grid, axis=0) if dist > 0 else np.zeros_like(res.q)
    d2 = np.gradient(d1, s_grid, axis=0) if dist > 0 else np.zeros_like(res.q)
    s_t = prof.s(t)

    def at(a: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(s_t, s_grid, a[:, j]) for j in range(6)], axis=1)

    sd, sdd = prof.sd(t)[:, None], prof.sdd(t)[:, None]
    q1 = at(d1)
    return _Sampled(at(res.q), q1 * sd, at(d2) * sd ** 2 + q1 * sdd, prof.cruise_speed, len(res.branch_flips))


def check_motion(prog: MotionProgram, perf: Performance, pl: Planner, rig: Rig) -> MotionCheck:
    """Peak joint speed/acceleration and TCP speed of every move; raises at the first violation."""
    lim = rig.limits
    qd_max, qdd_max = lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2
    derivs: dict[String, _LineDerivs] = {}
    peak_qd = np.zeros(6)
    peak_qdd = np.zeros(6)
    peak_tcp = 0.0
    peak_tau = 0.0
    q = prog.q_start_rad
    pose = pl.model.fk(q)
    note = -1
    for ins in prog.instrs:
        if isinstance(ins, Mark):
            note = ins.note_index
            continue
        if not isinstance(ins, Move):
            continue
        T = ins.duration_ticks * lim.control_period_s
        stroke = _stroke(pose, ins.pose_target, pl) if ins.kind is MoveKind.MOVEL else None
        if stroke is not None:
            s, u0, u1 = stroke
            if s not in derivs:
                derivs[s] = _line_derivs(pl, s)
            dist, _ = movel_distance(pose, ins.pose_target)
            prof = move_profile(dist, ins.accel, ins.speed, T)
            qd_m, qdd_m = derivs[s].stroke_peaks(u0, u1, prof, T)
            tcp = prof.cruise_speed
        else:
            sm = _sample_move(ins, q, pose, pl)
            if sm.branch_flips:
                raise KinematicsError(f"{ins.label}: the IK branch flips along this straight move",
                                      where=_where(perf, note))
            qd_m, qdd_m, tcp = np.abs(sm.qd).max(0), np.abs(sm.qdd).max(0), sm.tcp_speed_m_s
            tau = np.abs(pl.model.rnea_batch(sm.q, sm.qd, sm.qdd)).max(0)
            peak_tau = max(peak_tau, float(np.max(tau / lim.joint_torque_max_n_m)))
            if np.any(tau > lim.joint_torque_max_n_m):
                j = int(np.argmax(tau / lim.joint_torque_max_n_m))
                raise TimingError(f"{ins.label} ({T:.3f} s) needs {tau[j]:.0f} N m on joint {j + 1} "
                                  f"(max {lim.joint_torque_max_n_m[j]:g})", path=perf.score.source_path,
                                  where=_where(perf, note))
        over_v = qd_m > qd_max * (1 + 1e-9)
        over_a = qdd_m > qdd_max * (1 + 1e-9)
        if over_v.any() or over_a.any() or tcp > lim.tcp_speed_max_m_s * (1 + 1e-9):
            j = int(np.argmax(np.r_[qd_m / qd_max, qdd_m / qdd_max]) % 6)
            raise TimingError(
                f"{ins.label} ({T:.3f} s) exceeds the rig's limits: joint {j + 1} at "
                f"{qd_m[j]:.2f} rad/s (max {qd_max[j]:g}) and {qdd_m[j]:.1f} rad/s^2 (max {qdd_max[j]:g}), "
                f"TCP {tcp:.3f} m/s (max {lim.tcp_speed_max_m_s:g})", path=perf.score.source_path,
                where=_where(perf, note))
        peak_qd = np.maximum(peak_qd, qd_m)
        peak_qdd = np.maximum(peak_qdd, qdd_m)
        peak_tcp = max(peak_tcp, tcp)
        q = ins.q_target_rad
        if ins.pose_target is not None:
            pose = ins.pose_target
        else:
            pose = pl.model.fk(q)
    clearances = [c for c in (pl.transition(t).min_clearance_m for t in perf.transitions) if c is not None]
    # a flip anywhere raised above: a script that is written has none
    return MotionCheck(float(peak_qd.max()), float(peak_qdd.max()), peak_tcp, 0,
                       min(clearances) if clearances else None, peak_tau)


def _where(perf: Performance, note: int) -> Where | None:
    if 0 <= note < len(perf.score.notes):
        return perf.score.notes[note].where
    return None


