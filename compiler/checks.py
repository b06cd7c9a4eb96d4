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
from compiler.motion_model import MoveProfile, move_profile, movej_distance, movel_distance, stack_profiles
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

    def stroke_peaks(self, u0: np.ndarray, u1: np.ndarray, prof: MoveProfile) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint peak |qd| [rad/s] and |qdd| [rad/s^2] (n, 6) of n strokes u0 -> u1 (n,) run
        with the stacked profiles `prof` (motion_model.stack_profiles).

        qd = dq/ds * sd and qdd = dq/ds * sdd + d2q/ds2 * sd^2, sampled in time on the
        controller's profile (the signs of dq/ds are kept, so terms may cancel)."""
        t = np.linspace(0.0, 1.0, MOVE_SAMPLES)[None, :] * prof.duration_s  # (n, MOVE_SAMPLES)
        sign = np.where(u1 >= u0, 1.0, -1.0)[:, None]
        u = (u0[:, None] + sign * prof.s(t) / self.length_m).ravel()
        grid = np.linspace(0.0, 1.0, LINE_SAMPLES)
        shape = t.shape + (6,)
        d1 = np.stack([np.interp(u, grid, self.dq_ds[:, j]) for j in range(6)], axis=-1).reshape(shape)
        d1 = d1 * sign[..., None]
        d2 = np.stack([np.interp(u, grid, self.d2q_ds2[:, j]) for j in range(6)], axis=-1).reshape(shape)
        sd, sdd = prof.sd(t)[..., None], prof.sdd(t)[..., None]
        return np.abs(d1 * sd).max(1), np.abs(d1 * sdd + d2 * sd ** 2).max(1)


def _line_derivs(pl: Planner, s: String) -> _LineDerivs:
    line = pl.rig.line(s)
    u = np.linspace(0.0, 1.0, LINE_SAMPLES)
    res = pl.model.ik_path(line.pose_at(u), pl.q_ref(s))
    ds = line.length_m / (LINE_SAMPLES - 1)
    d1 = np.gradient(res.q, ds, axis=0)
    d2 = np.gradient(d1, ds, axis=0)
    return _LineDerivs(d1, d2, line.length_m)


@dataclass(frozen=True, slots=True)
class _Line:
    frog_m: np.ndarray  # (3,) TCP position at the frog, base frame
    direction: np.ndarray  # (3,) unit frog -> tip
    length_m: float

    def bow_place(self, position_m: np.ndarray) -> float | None:
        """Bow fraction u of a TCP position (3,) on this taught line, or None if off the line."""
        rel = position_m - self.frog_m
        along = float(rel @ self.direction)
        on = np.linalg.norm(rel - along * self.direction) < 1e-6 and -1e-6 <= along <= self.length_m + 1e-6
        return along / self.length_m if on else None


def _stroke(pose_from: np.ndarray, pose_to: np.ndarray,
            lines: dict[String, _Line]) -> tuple[String, float, float] | None:
    """(string, u_from, u_to) when a movel runs along one string's line (a stroke), else None."""
    for s, line in lines.items():
        u1 = line.bow_place(pose_to[:3])
        if u1 is not None:
            u0 = line.bow_place(pose_from[:3])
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


def _stroke_peaks(prog: MotionProgram, pl: Planner, period_s: float) -> dict[int, tuple[np.ndarray, np.ndarray, float]]:
    """{instruction index: (peak |qd| (6,), peak |qdd| (6,), TCP speed)} of every stroke, computed
    per string in one batch (strokes all lie on their string's line, see _LineDerivs)."""
    lines = {s: _Line(pl.rig.line(s).frog_pose[:3], pl.rig.line(s).direction, pl.rig.line(s).length_m)
             for s in String}
    per_string: dict[String, list[tuple[int, float, float, object]]] = {}
    pose = pl.model.fk(prog.q_start_rad)
    for i, ins in enumerate(prog.instrs):
        if not isinstance(ins, Move):
            continue
        stroke = _stroke(pose, ins.pose_target, lines) if ins.kind is MoveKind.MOVEL else None
        if stroke is not None:
            s, u0, u1 = stroke
            dist, _ = movel_distance(pose, ins.pose_target)
            per_string.setdefault(s, []).append(
                (i, u0, u1, move_profile(dist, ins.accel, ins.speed, ins.duration_ticks * period_s)))
        pose = ins.pose_target if ins.pose_target is not None else pl.model.fk(ins.q_target_rad)
    out = {}
    for s, rows in per_string.items():
        idx, u0, u1, profs = zip(*rows)
        qd, qdd = _line_derivs(pl, s).stroke_peaks(np.array(u0), np.array(u1), stack_profiles(list(profs)))
        out.update({i: (qd[k], qdd[k], profs[k].cruise_speed) for k, i in enumerate(idx)})
    return out


def check_motion(prog: MotionProgram, perf: Performance, pl: Planner, rig: Rig) -> MotionCheck:
    """Peak joint speed/acceleration and TCP speed of every move; raises at the first violation."""
    lim = rig.limits
    qd_max, qdd_max = lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2
    strokes = _stroke_peaks(prog, pl, lim.control_period_s)
    peak_qd = np.zeros(6)
    peak_qdd = np.zeros(6)
    peak_tcp = 0.0
    peak_tau = 0.0
    q = prog.q_start_rad
    pose = pl.model.fk(q)
    note = -1
    for i, ins in enumerate(prog.instrs):
        if isinstance(ins, Mark):
            note = ins.note_index
            continue
        if not isinstance(ins, Move):
            continue
        T = ins.duration_ticks * lim.control_period_s
        if i in strokes:
            qd_m, qdd_m, tcp = strokes[i]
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


