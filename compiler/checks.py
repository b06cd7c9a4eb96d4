"""Prove the emitted motion is within the rig's limits before the script is written.

The check runs on the motion program (what becomes the script), through the
controller's own profile (compiler.motion_model): peak joint speed, joint
acceleration and TCP speed of every move, and the IK branch along every
straight tool move. A trajectory (continuous motion, docs/continuous_motion.md) is checked
for its exact peaks of joint speed, acceleration and jerk and its joint positions (the
quintics' extrema, motion_model.quintic_extrema), its TCP speed and torques (sampled), and its
clearance to the cello's solids (bounded between samples, `trajectories_clearance`). Joint
moves and straight tool moves (strokes among them: chords of the bow-coordinate curve,
`compiler.bow_plan`) are sampled in one batch each. The sizing pass
estimates a stroke's shortest time from the joint-space derivatives along its string's
bow-coordinate curve, computed once per string (`stroke_min_durations_s`).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from compiler.errors import KinematicsError, TimingError, Where
from compiler.ir.common import String
from compiler.ir.motion import MotionProgram, Move, MoveKind, Trajectory
from compiler.ir.performance import Performance
from compiler.kinematics.pose import interpolate_frames, pose_to_matrix
from compiler.kinematics.ur5e_urdf import JOINT_NAMES
from compiler.kinematics.ur_ik import UR5E_DH
from compiler.legato.replay import commanded
from compiler.motion_model import (MoveProfile, SplineExtrema, move_profile, move_profiles, movel_distance,
                                   quintic_extrema, stack_profiles)
from compiler.planning import PLAN_MARGIN, STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S, Planner
from compiler.solids import (REFINE, BodyModel, PathClearance,
                             joint_line, paths_clearance)
from compiler.rig import Rig

# Samples of one non-stroke move when it is checked (enough to resolve the
# trapezoid's phases; the derivatives are analytic in the path parameter).
MOVE_SAMPLES = 41
LINE_SAMPLES = 401


def _instants(duration_s, t_accel_s) -> np.ndarray:
    """Sample times [s] of moves of duration_s and ramps t_accel_s (scalars or (k,)): MOVE_SAMPLES
    evenly spaced, then the end of the speed-up and the start of the slow-down, where the path
    acceleration jumps at full speed and |qdd| peaks (an even grid may land on either side of
    the jump): shape (..., MOVE_SAMPLES + 2), not in order."""
    T, ta = np.asarray(duration_s, dtype=float), np.asarray(t_accel_s, dtype=float)
    even = np.linspace(0.0, T, MOVE_SAMPLES, axis=-1)
    return np.concatenate([even, np.stack([ta * (1.0 - 1e-9), T - ta], axis=-1)], axis=-1)


@dataclass(frozen=True, slots=True)
class MotionCheck:
    max_joint_speed_rad_s: float
    max_joint_accel_rad_s2: float
    max_tcp_speed_m_s: float
    ik_branch_flips: int
    min_clearance_m: float | None
    max_torque_fraction: float  # largest |tau| / tau_max over every move
    # closest approach of the arm and bow to the cello's solids, the stand and the floor [m], at
    # most compiler.solids.CUTOFF_M (nothing nearer); None when the checks are off
    min_body_clearance_m: float | None = None
    # the trajectories' peak |jerk| [rad/s^3] (moves have steps of acceleration: no finite jerk);
    # None when the program has no trajectory
    max_joint_jerk_rad_s3: float | None = None
    trajectories: int = 0
    trajectory_s: float = 0.0  # their total duration


@dataclass(frozen=True, slots=True)
class _LineDerivs:
    """dq/ds and d2q/ds2 along a string's bow-coordinate curve (Planner.pose_on), s in metres of
    hair, sampled at LINE_SAMPLES bow fractions."""

    dq_ds: np.ndarray  # (LINE_SAMPLES, 6) [rad/m], signed, s increasing frog -> tip
    d2q_ds2: np.ndarray  # (LINE_SAMPLES, 6) [rad/m^2]
    length_m: float

    def stroke_peaks(self, u0: np.ndarray, u1: np.ndarray, prof: MoveProfile) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint peak |qd| [rad/s] and |qdd| [rad/s^2] (n, 6) of n strokes u0 -> u1 (n,) run
        with the stacked profiles `prof` (motion_model.stack_profiles).

        qd = dq/ds * sd and qdd = dq/ds * sdd + d2q/ds2 * sd^2, sampled in time on the
        controller's profile (the signs of dq/ds are kept, so terms may cancel)."""
        t = _instants(prof.duration_s[:, 0], prof.t_accel_s[:, 0])  # (n, MOVE_SAMPLES + 2)
        sign = np.where(u1 >= u0, 1.0, -1.0)[:, None]
        u = (u0[:, None] + sign * prof.s(t) / self.length_m).ravel()
        grid = np.linspace(0.0, 1.0, LINE_SAMPLES)
        shape = t.shape + (6,)
        d1 = np.stack([np.interp(u, grid, self.dq_ds[:, j]) for j in range(6)], axis=-1).reshape(shape)
        d1 = d1 * sign[..., None]
        d2 = np.stack([np.interp(u, grid, self.d2q_ds2[:, j]) for j in range(6)], axis=-1).reshape(shape)
        sd, sdd = prof.sd(t)[..., None], prof.sdd(t)[..., None]
        return np.abs(d1 * sd).max(1), np.abs(d1 * sdd + d2 * sd ** 2).max(1)


def _line_derivs(pl: Planner, s: String, contact=(None, None)) -> _LineDerivs:
    """The derivatives along string s's bow curve at a note's (force, sounding point) (None: the
    defaults; memoised in the planner: the curve never changes)."""
    key = ("line-derivs", s, *contact)
    if key not in pl.curves:
        u = np.linspace(0.0, 1.0, LINE_SAMPLES)
        res = pl.model.ik_path(pl.bow_plan.poses(s, u, *contact), pl.q_ref(s))
        length = pl.bow_length_m(s)
        ds = length / (LINE_SAMPLES - 1)
        d1 = np.gradient(res.q, ds, axis=0)
        d2 = np.gradient(d1, ds, axis=0)
        pl.curves[key] = _LineDerivs(d1, d2, length)
    return pl.curves[key]


def stroke_profiles(distance_m: np.ndarray, duration_s: np.ndarray) -> MoveProfile:
    """The controller's stacked profiles (motion_model.stack_profiles) of strokes of distance_m (n,)
    [m] lowered to last duration_s (n,) [s]: ramps of STROKE_RAMP_FRACTION of the time, at most
    STROKE_RAMP_MAX_S, as the lowering writes them (trapezoid_av)."""
    d = np.maximum(np.asarray(distance_m, dtype=float), 1e-12)
    T = np.asarray(duration_s, dtype=float)
    ramp = np.minimum(STROKE_RAMP_FRACTION * T, STROKE_RAMP_MAX_S)
    v = d / (T - ramp)
    return move_profiles(d, v / ramp, v, T)


def stroke_line_bound(pl: Planner, s: String, distance_m: float, duration_s: float,
                      margin: float = PLAN_MARGIN, pieces: int = 1, contact=(None, None)) -> float:
    """An upper bound on a stroke's peak joint speed, joint acceleration and TCP speed, as a
    fraction of the rig's limits x `margin` (1: at the limit), for a stroke of distance_m [m]
    anywhere on string s's curve lowered to last duration_s [s] as `pieces` equal moves (each
    distance_m / pieces in duration_s / pieces): |qd| <= max|dq/ds| v and
    |qdd| <= max|dq/ds| a + max|d2q/ds2| v^2 with the profile's cruise speed v and ramp
    acceleration a. Cheap: the sizing pass screens strokes with it before the exact check."""
    key = ("line-bound", s, *contact)
    if key not in pl.curves:
        d = _line_derivs(pl, s, contact)
        pl.curves[key] = (np.abs(d.dq_ds).max(axis=0).tolist(), np.abs(d.d2q_ds2).max(axis=0).tolist())
    g1, g2 = pl.curves[key]
    lim = pl.rig.limits
    distance_m, duration_s = distance_m / pieces, duration_s / pieces
    ramp = min(STROKE_RAMP_FRACTION * duration_s, STROKE_RAMP_MAX_S)
    v = distance_m / (duration_s - ramp)
    a = v / ramp
    worst = v / (lim.tcp_speed_max_m_s * margin)
    for j in range(6):
        worst = max(worst, g1[j] * v / (lim.joint_speed_max_rad_s[j] * margin),
                    (g1[j] * a + g2[j] * v * v) / (lim.joint_accel_max_rad_s2[j] * margin))
    return worst


def stroke_min_durations_s(pl: Planner, s: String, u0: np.ndarray, u1: np.ndarray,
                           margin: float = PLAN_MARGIN, contact=(None, None)) -> np.ndarray:
    """Shortest durations [s] (n,) in which strokes u0 -> u1 (n,) on string s, lowered as the
    lowering writes them (Planner.stroke_pieces equal moves of equal time, rest to rest), keep
    every joint's speed and acceleration and the TCP speed within the rig's limits x `margin`,
    by the peaks along the string's bow curve (_LineDerivs.stroke_peaks): the number of moves
    times the longest of their own shortest times (`_piece_min_durations_s`)."""
    u0, u1 = np.asarray(u0, dtype=float), np.asarray(u1, dtype=float)
    k = pl.stroke_pieces(s, u0, u1, *contact)
    owner = np.repeat(np.arange(len(u0)), k)
    f0 = np.concatenate([np.arange(n) / n for n in k]) if len(k) else np.zeros(0)
    f1 = np.concatenate([np.arange(1, n + 1) / n for n in k]) if len(k) else np.zeros(0)
    a = u0[owner] + f0 * (u1 - u0)[owner]
    b = u0[owner] + f1 * (u1 - u0)[owner]
    piece = _piece_min_durations_s(pl, s, a, b, margin, contact)
    out = np.zeros(len(u0))
    np.maximum.at(out, owner, piece)
    return out * k


def _piece_min_durations_s(pl: Planner, s: String, u0: np.ndarray, u1: np.ndarray, margin: float,
                           contact=(None, None)) -> np.ndarray:
    """Shortest durations [s] (n,) of single stroke moves u0 -> u1 (n,) on s within the limits x margin.

    Up to STROKE_RAMP_MAX_S / STROKE_RAMP_FRACTION (1 s) the profile keeps its shape as it is
    stretched, so speeds scale with 1/T and accelerations with 1/T^2 (as in
    Planner._shortest_tool_time): the peaks at 1 s give every limit's least T. Longer moves
    keep 0.25 s ramps: their durations are confirmed at the peaks there and stretched until
    they hold."""
    out = np.zeros(len(u0))
    lim = pl.rig.limits
    derivs = _line_derivs(pl, s, contact)
    dist = np.abs(u1 - u0) * derivs.length_m
    rows = np.flatnonzero(dist > 1e-9)
    if not rows.size:
        return out
    qd_lim, qdd_lim = lim.joint_speed_max_rad_s * margin, lim.joint_accel_max_rad_s2 * margin

    def need(k: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Per stroke rows[k] run in T [s]: the factor on T that its tightest limit asks for."""
        prof = stroke_profiles(dist[k], T)
        qd, qdd = derivs.stroke_peaks(u0[k], u1[k], prof)
        return np.maximum.reduce([(qd / qd_lim).max(axis=1), np.sqrt((qdd / qdd_lim).max(axis=1)),
                                  prof.cruise_speed[:, 0] / (lim.tcp_speed_max_m_s * margin)])

    T = need(rows, np.ones(rows.size))  # exact where <= 1 s
    long = np.flatnonzero(T > STROKE_RAMP_MAX_S / STROKE_RAMP_FRACTION)
    for _ in range(20):
        if not long.size:
            break
        f = need(rows[long], T[long])
        T[long] *= np.maximum(f, 1.0)
        long = long[f > 1.0 + 1e-9]
    out[rows] = T
    return out


def _starts(prog: MotionProgram, pl: Planner) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{instruction index: (joints (6,), TCP pose (6,))} where each move starts."""
    q, pose = prog.q_start_rad, pl.model.fk(prog.q_start_rad)
    out = {}
    for i, ins in enumerate(prog.instrs):
        if isinstance(ins, Move):
            out[i] = (q, pose)
            q = ins.q_target_rad
            pose = ins.pose_target if ins.pose_target is not None else pl.model.fk(q)
        elif isinstance(ins, Trajectory):
            q = ins.q_rad[-1]
            pose = pl.model.fk(q)
    return out


def _note_at(prog: MotionProgram):
    """tick -> the note index of the last mark at or before it (-1 before the first): the note a
    move starting at that tick, or a trajectory's instant in that tick, belongs to."""
    marks = list(prog.marks())
    ticks = np.array([m.tick for m in marks], dtype=np.int64)
    notes = [m.note_index for m in marks]

    def at(tick: int) -> int:
        k = int(np.searchsorted(ticks, tick, side="right")) - 1
        return notes[k] if k >= 0 else -1

    return at


def _joint_move_peaks(prog: MotionProgram, pl: Planner, period_s: float,
                      starts: dict) -> dict[int, tuple[np.ndarray, np.ndarray, float, np.ndarray]]:
    """{instruction index: (peak |qd| (6,), peak |qdd| (6,), TCP speed, peak |tau| (6,))} of every
    movej, all sampled in one batch at MOVE_SAMPLES times through the profile (TCP speed at every
    fourth), torques by RNEA."""
    idx = [i for i in starts if prog.instrs[i].kind is MoveKind.MOVEJ]
    if not idx:
        return {}
    q0 = np.array([starts[i][0] for i in idx])
    q1 = np.array([prog.instrs[i].q_target_rad for i in idx])
    dist = np.abs(q1 - q0).max(axis=1)
    profs = [move_profile(float(d), prog.instrs[i].accel, prog.instrs[i].speed,
                          prog.instrs[i].duration_ticks * period_s) for i, d in zip(idx, dist)]
    prof = stack_profiles(profs)
    t = np.linspace(0.0, prof.duration_s[:, 0], MOVE_SAMPLES, axis=1)  # (k, MOVE_SAMPLES)
    dq = (q1 - q0) / dist[:, None]
    q = q0[:, None, :] + prof.s(t)[..., None] * dq[:, None, :]
    qd, qdd = prof.sd(t)[..., None] * dq[:, None, :], prof.sdd(t)[..., None] * dq[:, None, :]
    every = max(1, MOVE_SAMPLES // 10)
    v = pl.model.tcp_velocity_batch(q[:, ::every].reshape(-1, 6), qd[:, ::every].reshape(-1, 6))
    tcp = np.linalg.norm(v, axis=1).reshape(len(idx), -1).max(axis=1)
    tau = np.abs(pl.model.rnea_batch(q.reshape(-1, 6), qd.reshape(-1, 6), qdd.reshape(-1, 6)))
    tau = tau.reshape(len(idx), MOVE_SAMPLES, 6).max(axis=1)
    qd_m, qdd_m = np.abs(qd).max(axis=1), np.abs(qdd).max(axis=1)
    return {i: (qd_m[k], qdd_m[k], float(tcp[k]), tau[k]) for k, i in enumerate(idx)}


def _tool_move_peaks(prog: MotionProgram, pl: Planner, period_s: float,
                     starts: dict) -> dict[int, tuple[np.ndarray, np.ndarray, float, np.ndarray, int]]:
    """{instruction index: (peak |qd| (6,), peak |qdd| (6,), TCP speed, peak |tau| (6,), branch flips)}
    of the straight tool moves (strokes, seats, lifts), all sampled in one batch: the IK path along
    each straight line (ik_path where the batch cannot follow it; where that raises, the error),
    then the controller's profile along it at `_instants`."""
    idx = [i for i in starts if prog.instrs[i].kind is MoveKind.MOVEL]
    if not idx:
        return {}
    moves = [prog.instrs[i] for i in idx]
    pose0 = np.array([starts[i][1] for i in idx])
    target = np.array([m.pose_target for m in moves])
    dist = np.array([movel_distance(p0, m.pose_target)[0] for p0, m in zip(pose0, moves)])
    u = np.linspace(0.0, 1.0, MOVE_SAMPLES)
    T = interpolate_frames(pose_to_matrix(pose0), pose_to_matrix(target), u)
    q, flips, done = pl.model.ik_paths_batch(T, np.array([starts[i][0] for i in idx]))
    out = {}
    n_flips = flips.sum(axis=1)
    for k in np.flatnonzero(~done):  # one by one, as ik_path decides there
        try:
            res = pl.model.ik_path(T[k], starts[idx[k]][0])
        except KinematicsError as exc:  # raised by check_motion at this move, with its place
            out[idx[k]] = exc
            continue
        q[k], n_flips[k], done[k] = res.q, len(res.branch_flips), True
    rows = np.flatnonzero(done)
    if not rows.size:
        return out
    q, n_flips, dist = q[rows], n_flips[rows], dist[rows]
    profs = [move_profile(float(d), moves[k].accel, moves[k].speed, moves[k].duration_ticks * period_s)
             for k, d in zip(rows, dist)]
    prof = stack_profiles(profs)
    t = _instants(prof.duration_s[:, 0], prof.t_accel_s[:, 0])
    per_m = np.where(dist > 0, (MOVE_SAMPLES - 1) / np.where(dist > 0, dist, 1.0), 0.0)[:, None, None]
    d1 = np.gradient(q, axis=1) * per_m  # dq/ds along the uniform path samples
    d2 = np.gradient(d1, axis=1) * per_m
    # the profile's s(t) at the path samples: linear interpolation, as np.interp
    x = np.where(dist[:, None] > 0, prof.s(t) / np.where(dist > 0, dist, 1.0)[:, None], 0.0) * (MOVE_SAMPLES - 1)
    lo = np.clip(np.floor(x).astype(int), 0, MOVE_SAMPLES - 2)
    w = (x - lo)[..., None]
    r = np.arange(len(rows))[:, None]

    def at(a: np.ndarray) -> np.ndarray:
        return a[r, lo] * (1.0 - w) + a[r, lo + 1] * w

    sd, sdd = prof.sd(t)[..., None], prof.sdd(t)[..., None]
    q1 = at(d1)
    qt, qd, qdd = at(q), q1 * sd, at(d2) * sd ** 2 + q1 * sdd
    tau = np.abs(pl.model.rnea_batch(qt.reshape(-1, 6), qd.reshape(-1, 6), qdd.reshape(-1, 6)))
    tau = tau.reshape(len(rows), t.shape[1], 6).max(axis=1)
    qd_m, qdd_m = np.abs(qd).max(axis=1), np.abs(qdd).max(axis=1)
    for j, k in enumerate(rows):
        out[idx[k]] = (qd_m[j], qdd_m[j], profs[j].cruise_speed, tau[j], int(n_flips[j]))
    return out


def check_motion(prog: MotionProgram, perf: Performance, pl: Planner, rig: Rig) -> MotionCheck:
    """Peak joint speed/acceleration and TCP speed of every move, and every trajectory's limits
    (`check_trajectories`); raises at the first violation."""
    lim = rig.limits
    qd_max, qdd_max = lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2
    starts = _starts(prog, pl)
    joint_moves = _joint_move_peaks(prog, pl, lim.control_period_s, starts)
    tool_moves = _tool_move_peaks(prog, pl, lim.control_period_s, starts)
    peak_qd = np.zeros(6)
    peak_qdd = np.zeros(6)
    peak_tcp = 0.0
    peak_tau = 0.0
    note_at = _note_at(prog)
    trajectories = [ins for ins in prog.instrs if isinstance(ins, Trajectory)]
    exts = trajectories_extrema(trajectories, prog.period_s)
    peak_jerk = np.zeros(6)
    for p in check_trajectories(trajectories, prog.period_s, pl, rig, note_at, perf, exts):
        peak_qd, peak_qdd = np.maximum(peak_qd, p.qd), np.maximum(peak_qdd, p.qdd)
        peak_jerk = np.maximum(peak_jerk, p.jerk)
        peak_tcp, peak_tau = max(peak_tcp, p.tcp_m_s), max(peak_tau, p.torque_fraction)
    for i, ins in enumerate(prog.instrs):
        if not isinstance(ins, Move):
            continue
        note = note_at(ins.start_tick)
        T = ins.duration_ticks * lim.control_period_s
        if i in joint_moves:
            qd_m, qdd_m, tcp, tau = joint_moves[i]
        else:
            if isinstance(tool_moves[i], KinematicsError):
                raise KinematicsError(f"{ins.label}: {tool_moves[i].message}", where=_where(perf, note))
            qd_m, qdd_m, tcp, tau, flips = tool_moves[i]
            if flips:
                raise KinematicsError(f"{ins.label}: the IK branch flips along this straight move",
                                      where=_where(perf, note))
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
    clearances = [c for c in (t.path.min_clearance_m for t in perf.lifts) if c is not None]
    body = check_collisions(prog, perf, pl, starts, exts)
    # a flip anywhere raised above: a script that is written has none
    return MotionCheck(float(peak_qd.max()), float(peak_qdd.max()), peak_tcp, 0,
                       min(clearances) if clearances else None, peak_tau, body,
                       float(peak_jerk.max()) if trajectories else None, len(trajectories),
                       sum(tr.duration_ticks for tr in trajectories) * prog.period_s)


def check_collisions(prog: MotionProgram, perf: Performance, pl: Planner, starts: dict,
                     exts: list[SplineExtrema] | None = None) -> float:
    """The closest approach [m] of the arm and the bow to the cello's solids, the stand and the floor
    over every move of the program (compiler.solids, the geometry verify's scene is built from);
    raises KinematicsError at the first move that could touch, with its note.

    Each transition's moves were measured, and re-planned where too near, by the planner
    (Planner.body_clearance, read from the transition's LiftPlan); every other move (approach, seat, strokes, rest lifts, lift off,
    retreat) is measured here along its path, all in one batch, and every trajectory along its
    spline (`trajectories_clearance`, another batch)."""
    # a transition's path was measured, and re-planned where too near, when the timing pass planned it
    # (it refuses one that no path keeps clear): its LiftPlan holds the clearance
    closest = min((t.path.body_clearance_m for t in perf.lifts), default=np.inf)
    note_at, others = _note_at(prog), []
    trs = [ins for ins in prog.instrs if isinstance(ins, Trajectory)]
    for tr, (c, at_s) in zip(trs, trajectories_clearance(pl.body, trs, prog.period_s, exts=exts)):
        closest = min(closest, c.min_m)
        if c.lower_m < 0.0:
            raise KinematicsError(f"{tr.label}, {at_s:.3f} s into it: {pl.contact_text(c)}",
                                  path=perf.score.source_path,
                                  where=_where(perf, note_at(tr.start_tick + int(at_s / prog.period_s))))
    for i, ins in enumerate(prog.instrs):
        if not isinstance(ins, Move) or ins.label.startswith(("crossing ", "retake ")):
            continue
        note = note_at(ins.start_tick)
        q0, pose0 = starts[i]
        # a straight tool move's IK path is found below, with the others' in one batch
        path = None if ins.kind is MoveKind.MOVEL else joint_line(q0, ins.q_target_rad)
        others.append((i, note, ins, path))
    tool = [k for k, o in enumerate(others) if o[3] is None]
    if tool:
        q0 = np.array([starts[others[k][0]][0] for k in tool])
        T = interpolate_frames(pose_to_matrix(np.array([starts[others[k][0]][1] for k in tool])),
                               pose_to_matrix(np.array([others[k][2].pose_target for k in tool])),
                               np.linspace(0.0, 1.0, TOOL_BODY_SAMPLES))
        q, _, done = pl.model.ik_paths_batch(T, q0)
        for j, k in enumerate(tool):  # ik_path where the batch cannot follow (check_motion raised on flips)
            path = q[j] if done[j] else pl.model.ik_path(T[j], q0[j]).q
            others[k] = others[k][:3] + (path,)
    found = paths_clearance(pl.body, [p for *_, p in others])
    for (i, n, ins, _), c in zip(others, found):
        closest = min(closest, c.min_m)
        if c.lower_m < 0.0:
            raise KinematicsError(f"{ins.label}: {pl.contact_text(c)}", path=perf.score.source_path, where=_where(perf, n))
    return float(closest)


# Samples of a straight tool move measured against the cello's solids.
TOOL_BODY_SAMPLES = 21


def _where(perf: Performance, note: int) -> Where | None:
    if 0 <= note < len(perf.score.notes):
        return perf.score.notes[note].where
    return None




# -- trajectories: continuous motion (docs/continuous_motion.md) ---------------------------------
# A trajectory's TCP speed and torques are sampled every this many ticks (10 ms), and in every
# segment where its leading joint (by the fraction of its limit) peaks in speed and in acceleration.
TRAJECTORY_SAMPLE_TICKS = 5
# Samples of a trajectory evaluated at once (bounds the temporaries: Trajectory.sample holds each
# sample's segment coefficients).
_TRAJECTORY_CHUNK = 20_000
# A trajectory's collision samples start this many ticks apart (24 ms: a 0.5 s stroke gets about
# the 21 samples a straight move gets), and are refined where the bound needs it.
TRAJECTORY_BODY_TICKS = 12
# Rounds of refining a trajectory's collision samples where the bound between two clear samples
# is not (each REFINE times finer).
_CLEARANCE_ROUNDS = 3
# Rounding of the exact peaks (the roots and the polynomials in floating point) [fraction of a limit].
_PEAK_SLACK = 1e-9


@dataclass(frozen=True, slots=True)
class TrajectoryPeaks:
    """A trajectory's peaks per joint (6,): |qd| [rad/s], |qdd| [rad/s^2] and |jerk| [rad/s^3], exact
    (the quintics' extrema); the TCP speed [m/s] and the largest |tau| / tau_max, sampled."""

    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray
    tcp_m_s: float
    torque_fraction: float


def _sampled(tr: Trajectory, t_s: np.ndarray, period_s: float):
    """Trajectory.sample in chunks of _TRAJECTORY_CHUNK: q, qd, qdd (m, 6)."""
    parts = [tr.sample(t_s[i:i + _TRAJECTORY_CHUNK], period_s) for i in range(0, len(t_s), _TRAJECTORY_CHUNK)]
    return tuple(np.concatenate(x) for x in zip(*parts)) if parts else (np.zeros((0, 6)),) * 3


def trajectories_extrema(trs: list[Trajectory], period_s: float) -> list[SplineExtrema]:
    """quintic_extrema of every segment of trs, in one batch, per trajectory."""
    if not trs:
        return []
    ext = quintic_extrema(np.concatenate([tr.coefficients(period_s) for tr in trs]),
                          np.concatenate([np.diff(tr.knot_ticks) * period_s for tr in trs]))
    cuts = np.cumsum([tr.n_segments for tr in trs])[:-1]
    parts = [np.split(getattr(ext, f.name), cuts) for f in fields(SplineExtrema)]
    return [SplineExtrema(*x) for x in zip(*parts)]


def check_trajectories(trs: list[Trajectory], period_s: float, pl: Planner, rig: Rig, note_at, perf: Performance,
                       exts: list[SplineExtrema] | None = None) -> list[TrajectoryPeaks]:
    """Check trajectories against the rig's limits, as the moves are (the same limits, no margin):
    joint positions, speeds, accelerations and jerks at the quintics' exact extrema
    (motion_model.quintic_extrema), then the speeds and accelerations the controller is commanded
    per tick as the script follows it (legato.replay.commanded: each segment refitted from where the
    last ended, from the knots as written; what verify measures, up to 1 % above the quintics'
    peaks in a roll's short segments), then the TCP speed (FK) and the
    torques (RNEA, with the payload) sampled every TRAJECTORY_SAMPLE_TICKS ticks and where each
    segment's leading joint peaks in speed and in acceleration (all trajectories in one batch). Raises at a
    trajectory's worst violation, naming the note (the last mark at or before it, `note_at`), the
    joint, the value and the limit."""
    lim = rig.limits
    exts = trajectories_extrema(trs, period_s) if exts is None else exts
    path = perf.score.source_path

    def where(tr: Trajectory, t_s: float) -> Where | None:
        return _where(perf, note_at(tr.start_tick + int(np.floor(t_s / period_s + 1e-9))))

    times = []
    for tr, ext in zip(trs, exts):
        seg_s = tr.knot_ticks[:-1] * period_s
        lo, hi = lim.joint_position_min_rad, lim.joint_position_max_rad
        out = (ext.q_min_rad < lo - 1e-9) | (ext.q_max_rad > hi + 1e-9)
        if out.any():
            k, j = (int(x) for x in np.argwhere(out)[0])  # the first segment
            value = ext.q_min_rad[k, j] if ext.q_min_rad[k, j] < lo[j] else ext.q_max_rad[k, j]
            raise KinematicsError(f"{tr.label}: joint {j + 1} ({JOINT_NAMES[j]}) reaches {value:.3f} rad in its "
                                  f"segment from {seg_s[k]:.3f} s, outside its limits [{lo[j]:g}, {hi[j]:g}]",
                                  path=path, where=where(tr, seg_s[k]))
        for what, peak, at, cap, unit in (
                ("speed", ext.qd_peak, ext.qd_at_s, lim.joint_speed_max_rad_s, "rad/s"),
                ("acceleration", ext.qdd_peak, ext.qdd_at_s, lim.joint_accel_max_rad_s2, "rad/s^2"),
                ("jerk", ext.jerk_peak, ext.jerk_at_s, lim.joint_jerk_max_rad_s3, "rad/s^3")):
            ratio = peak / cap
            if ratio.max() > 1.0 + _PEAK_SLACK:
                k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
                t = seg_s[k] + at[k, j]
                raise TimingError(f"{tr.label} exceeds the rig's limits {t:.3f} s into it: joint {j + 1} "
                                  f"({JOINT_NAMES[j]}) {what} {peak[k, j]:.2f} {unit} (max {cap[j]:g})",
                                  path=path, where=where(tr, t))
        # what the controller is commanded as the script follows it (legato.replay), which verify measures:
        # each segment refitted from where the last one ended, the knots as written
        qd_cmd, qdd_cmd = commanded(tr, period_s)
        for what, x, cap, unit in (("speed", np.abs(qd_cmd), lim.joint_speed_max_rad_s, "rad/s"),
                                   ("acceleration", np.abs(qdd_cmd), lim.joint_accel_max_rad_s2, "rad/s^2")):
            ratio = x / cap
            if ratio.max() > 1.0:
                k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
                t = (k + 1) * period_s
                raise TimingError(f"{tr.label} exceeds the rig's limits {t:.3f} s into it as the controller follows "
                                  f"it: joint {j + 1} ({JOINT_NAMES[j]}) {what} {x[k, j]:.2f} {unit} (max {cap[j]:g})",
                                  path=path, where=where(tr, t))
        grid = np.arange(0, tr.duration_ticks, TRAJECTORY_SAMPLE_TICKS) * period_s
        rows = np.arange(len(seg_s))
        fastest = np.argmax(ext.qd_peak / lim.joint_speed_max_rad_s, axis=1)  # per segment, its leading joint's
        hardest = np.argmax(ext.qdd_peak / lim.joint_accel_max_rad_s2, axis=1)
        times.append(np.unique(np.concatenate([grid, [tr.duration_ticks * period_s],
                                               seg_s + ext.qd_at_s[rows, fastest],
                                               seg_s + ext.qdd_at_s[rows, hardest]])))
    if not trs:
        return []
    q, qd, qdd = (np.concatenate(x) for x in zip(*(_sampled(tr, t, period_s) for tr, t in zip(trs, times))))
    tcp = np.zeros(len(q))
    tau = np.zeros((len(q), 6))
    for i in range(0, len(q), _TRAJECTORY_CHUNK):
        c = slice(i, i + _TRAJECTORY_CHUNK)
        tcp[c] = np.linalg.norm(pl.model.tcp_velocity_batch(q[c], qd[c]), axis=1)
        tau[c] = np.abs(pl.model.rnea_batch(q[c], qd[c], qdd[c]))
    frac = tau / lim.joint_torque_max_n_m
    peaks = []
    start = 0
    for tr, ext, t in zip(trs, exts, times):
        rows = slice(start, start + len(t))
        start += len(t)
        v, f = tcp[rows], frac[rows]
        k = int(np.argmax(v))
        if v[k] > lim.tcp_speed_max_m_s * (1.0 + _PEAK_SLACK):
            raise TimingError(f"{tr.label} exceeds the rig's limits {t[k]:.3f} s into it: TCP {v[k]:.3f} m/s "
                              f"(max {lim.tcp_speed_max_m_s:g})", path=path, where=where(tr, t[k]))
        k, j = np.unravel_index(int(np.argmax(f)), f.shape)
        if f[k, j] > 1.0:
            raise TimingError(f"{tr.label} needs {tau[rows][k, j]:.0f} N m on joint {j + 1} ({JOINT_NAMES[j]}) "
                              f"{t[k]:.3f} s into it (max {lim.joint_torque_max_n_m[j]:g})", path=path,
                              where=where(tr, t[k]))
        peaks.append(TrajectoryPeaks(ext.qd_peak.max(axis=0), ext.qdd_peak.max(axis=0), ext.jerk_peak.max(axis=0),
                                     float(v.max()), float(f.max())))
    return peaks


def check_trajectory(tr: Trajectory, period_s: float, pl: Planner, rig: Rig, note_at,
                     perf: Performance) -> TrajectoryPeaks:
    """check_trajectories of one."""
    return check_trajectories([tr], period_s, pl, rig, note_at, perf)[0]


def reach_bounds_m(body: BodyModel) -> np.ndarray:
    """Per joint (6,): a bound [m] on how far any point of the arm or bow can be from joint j's
    origin, and so from its axis, in any configuration: by the triangle inequality along the DH
    chain, the offsets of the frames from joint j's on (|(a_k, d_k)|) plus the farthest piece end
    (with its radius) from its own frame's origin. (solids.JOINT_REACH_M, which spaces the moves'
    samples, is not such a bound: on the shipped rig points reach 1.49 m from the shoulder's axis,
    against its 1.4.)"""
    offset = np.hypot(np.array(UR5E_DH.a_m), np.array(UR5E_DH.d_m))  # frame k+1's origin from frame k's
    frames = np.r_[body._frame, body._frame]
    ends = np.r_[np.linalg.norm(body._a, axis=1), np.linalg.norm(body._b, axis=1)] + np.r_[body._r, body._r]
    out = np.zeros(6)
    for j in range(6):  # joint j + 1 moves the pieces of DH frames j + 1 .. 6 (indices j .. 5)
        moved = frames >= j
        out[j] = np.max(np.cumsum(offset)[frames[moved]] - (np.cumsum(offset)[j - 1] if j else 0.0) + ends[moved])
    return out


def _point_accel_bound(ext: SplineExtrema, reach_m: np.ndarray) -> np.ndarray:
    """Per segment (n,): a bound [m/s^2] on the acceleration of any point of the arm or bow,
    sum_j R_j |qdd_j| + sum_j,k R_max(j,k) |qd_j| |qd_k| from the segment's peaks, R = reach_bounds_m.
    A point's velocity is sum_k qd_k z_k x (x - o_k), so its acceleration is sum_k qdd_k z_k x (x - o_k)
    plus sum_j,k qd_j qd_k d^2x / dq_j dq_k; for j <= k joint j turns z_k, o_k and x together, and
    by Jacobi's identity d^2x / dq_j dq_k = z_j x (z_k x (x - o_k)), at most |x - o_k| <= R_k long."""
    qd, qdd = ext.qd_peak, ext.qdd_peak
    later = reach_m[np.maximum.outer(np.arange(6), np.arange(6))]  # R of the later joint of each pair
    return qdd @ reach_m + np.einsum("nj,jk,nk->n", qd, later, qd)


def _bound_between(tr: Trajectory, t: np.ndarray, d: np.ndarray, moved: np.ndarray, accel: np.ndarray,
                   period_s: float) -> np.ndarray:
    """Per interval between samples t (m,): a lower bound [m] on the clearance along the spline,
    (d_k + d_k+1 - moved_k+1) / 2 - h^2 / 8 * A: every point is within h^2 / 8 * A of the chord
    between its places at the samples (A: `_point_accel_bound` over the segments the interval
    touches), and along that chord the distance is 1-Lipschitz (moved: BodyModel.clearance's bound
    on how far any point moved from sample to sample, the one the moves are checked with)."""
    knots = tr.knot_ticks * period_s
    last = len(knots) - 2
    a = np.clip(np.searchsorted(knots, t[:-1], side="right") - 1, 0, last)
    b = np.clip(np.searchsorted(knots, t[1:], side="left") - 1, 0, last)
    A = np.maximum(accel[a], accel[b])
    for k in np.flatnonzero(b - a > 1):  # an interval over several segments (rare: they are short)
        A[k] = accel[a[k]:b[k] + 1].max()
    h = np.diff(t)
    return (d[:-1] + d[1:] - moved[1:]) / 2 - h * h / 8 * A


def trajectories_clearance(body: BodyModel, trs: list[Trajectory], period_s: float, need_m: float = 0.0,
                           exts: list[SplineExtrema] | None = None) -> list[tuple[PathClearance, float]]:
    """Per trajectory, its PathClearance to the cello's solids, the stand and the floor, bounded
    between its samples (`_bound_between`: the moves' bound, plus how far the spline may bow away
    from the chord), and the time [s] into it of the least bound; all measured in one batch.

    Samples every TRAJECTORY_BODY_TICKS ticks and at both ends; intervals whose bound is below
    need_m [m] while both ends are not are sampled REFINE times finer (only they are measured
    again), up to _CLEARANCE_ROUNDS times."""
    exts = trajectories_extrema(trs, period_s) if exts is None else exts
    reach = reach_bounds_m(body)
    accel = [_point_accel_bound(ext, reach) for ext in exts]
    ts = [np.unique(np.r_[np.arange(0, tr.duration_ticks, TRAJECTORY_BODY_TICKS), tr.duration_ticks]) * period_s
          for tr in trs]
    qs = [_sampled(tr, t, period_s)[0] for tr, t in zip(trs, ts)]
    ds, pairs, moves = _measured(body, qs)
    for _ in range(_CLEARANCE_ROUNDS):
        fine, vagues = [], []
        for k, (tr, t, d, mv) in enumerate(zip(trs, ts, ds, moves)):
            lb = _bound_between(tr, t, d, mv, accel[k], period_s)
            v = np.flatnonzero((lb < need_m) & (np.minimum(d[:-1], d[1:]) >= need_m))
            if v.size:  # each such interval again, REFINE times finer, with its ends (for the travel)
                f = t[v, None] + np.linspace(0.0, 1.0, REFINE + 1) * (t[v + 1] - t[v])[:, None]
                fine.append(_sampled(tr, f.ravel(), period_s)[0])
                vagues.append((k, v, f))
        if not fine:
            break
        for (k, v, f), q_f, d_f, p_f, m_f in zip(vagues, fine, *_measured(body, fine, REFINE + 1)):
            shape = f.shape
            d_f, p_f, m_f, q_f = d_f.reshape(shape), p_f.reshape(shape), m_f.reshape(shape), q_f.reshape(shape + (6,))
            mv = moves[k].copy()
            mv[v + 1] = m_f[:, -1]  # the old right ends are now reached from the last fine sample
            t_all = np.concatenate([ts[k], f[:, 1:-1].ravel()])
            order = np.argsort(t_all, kind="stable")
            ts[k] = t_all[order]
            qs[k] = np.concatenate([qs[k], q_f[:, 1:-1].reshape(-1, 6)])[order]
            ds[k] = np.concatenate([ds[k], d_f[:, 1:-1].ravel()])[order]
            pairs[k] = np.concatenate([pairs[k], p_f[:, 1:-1].ravel()])[order]
            moves[k] = np.concatenate([mv, m_f[:, 1:-1].ravel()])[order]
    out = []
    for tr, t, d, pair, mv, A in zip(trs, ts, ds, pairs, moves, accel):
        lb = _bound_between(tr, t, d, mv, A, period_s) if len(t) > 1 else d.copy()
        k = int(np.argmin(d))
        at = k
        if lb.min() < d.min():  # the least bound is between samples: its nearer end names the pair
            i = int(np.argmin(lb))
            at = i + int(d[i + 1] < d[i])
        out.append((PathClearance(float(d[k]), min(float(lb.min()), float(d.min())), int(pair[at])), float(t[at])))
    return out


def trajectory_clearance(body: BodyModel, tr: Trajectory, period_s: float,
                         need_m: float = 0.0) -> tuple[PathClearance, float]:
    """trajectories_clearance of one."""
    return trajectories_clearance(body, [tr], period_s, need_m)[0]


def _measured(body: BodyModel, qs: list[np.ndarray], chain: int = 0):
    """BodyModel.clearance of joint samples qs (each (m_i, 6)) in one call: per path, its distances,
    pairs and travel bounds from sample to sample; the first of each path, or of each run of
    `chain` samples, is 0 (not from a sample of another run)."""
    if not qs:
        return [], [], []
    c, moved = body.clearance(np.concatenate(qs))
    cuts = np.cumsum([len(q) for q in qs])[:-1]
    moved = np.split(moved, cuts)
    for m in moved:
        m[::chain or len(m)] = 0.0
    return np.split(c.distance_m, cuts), np.split(c.pair, cuts), moved


def _split(t: np.ndarray, more: np.ndarray) -> np.ndarray:
    """Times t (m,) with more[k] (m - 1,) evenly spaced times added inside each interval k."""
    if not more.any():
        return t
    k = np.repeat(np.arange(len(more)), more)
    frac = np.concatenate([np.arange(1, n + 1) / (n + 1) for n in more[more > 0]])
    return np.sort(np.concatenate([t, t[k] + frac * (t[k + 1] - t[k])]))
