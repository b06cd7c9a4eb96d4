"""Prove the emitted motion is within the rig's limits before the script is written.

The check runs on the motion program (what becomes the script), through the
controller's own profile (compiler.motion_model): peak joint speed, joint
acceleration and TCP speed of every move, and the IK branch along every
straight tool move. Joint moves and straight tool moves (strokes among them: chords of the
bow-coordinate curve, `compiler.bow_plan`) are sampled in one batch each. The sizing pass
estimates a stroke's shortest time from the joint-space derivatives along its string's
bow-coordinate curve, computed once per string (`stroke_min_durations_s`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.errors import KinematicsError, TimingError, Where
from compiler.ir.common import String
from compiler.ir.motion import Mark, MotionProgram, Move, MoveKind
from compiler.ir.performance import Performance
from compiler.kinematics.pose import interpolate_frames, pose_to_matrix
from compiler.motion_model import MoveProfile, move_profile, move_profiles, movel_distance, stack_profiles
from compiler.planning import PLAN_MARGIN, STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S, Planner
from compiler.solids import joint_line, paths_clearance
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
    if key not in pl._cache:
        u = np.linspace(0.0, 1.0, LINE_SAMPLES)
        res = pl.model.ik_path(pl.bow_plan.poses(s, u, *contact), pl.q_ref(s))
        length = pl.bow_length_m(s)
        ds = length / (LINE_SAMPLES - 1)
        d1 = np.gradient(res.q, ds, axis=0)
        d2 = np.gradient(d1, ds, axis=0)
        pl._cache[key] = _LineDerivs(d1, d2, length)
    return pl._cache[key]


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
    if key not in pl._cache:
        d = _line_derivs(pl, s, contact)
        pl._cache[key] = (np.abs(d.dq_ds).max(axis=0).tolist(), np.abs(d.d2q_ds2).max(axis=0).tolist())
    g1, g2 = pl._cache[key]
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
    return out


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
    """Peak joint speed/acceleration and TCP speed of every move; raises at the first violation."""
    lim = rig.limits
    qd_max, qdd_max = lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2
    starts = _starts(prog, pl)
    joint_moves = _joint_move_peaks(prog, pl, lim.control_period_s, starts)
    tool_moves = _tool_move_peaks(prog, pl, lim.control_period_s, starts)
    peak_qd = np.zeros(6)
    peak_qdd = np.zeros(6)
    peak_tcp = 0.0
    peak_tau = 0.0
    note = -1
    for i, ins in enumerate(prog.instrs):
        if isinstance(ins, Mark):
            note = ins.note_index
            continue
        if not isinstance(ins, Move):
            continue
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
    clearances = [c for c in (pl.checked(t).min_clearance_m for t in perf.transitions) if c is not None]
    body = check_collisions(prog, perf, pl, starts)
    # a flip anywhere raised above: a script that is written has none
    return MotionCheck(float(peak_qd.max()), float(peak_qdd.max()), peak_tcp, 0,
                       min(clearances) if clearances else None, peak_tau, body)


def check_collisions(prog: MotionProgram, perf: Performance, pl: Planner, starts: dict) -> float:
    """The closest approach [m] of the arm and the bow to the cello's solids, the stand and the floor
    over every move of the program (compiler.solids, the geometry verify's scene is built from);
    raises KinematicsError at the first move that could touch, with its note.

    Each transition's moves were measured, and re-planned where too near, by the planner
    (Planner.body_clearance); every other move (approach, seat, strokes, rest lifts, lift off,
    retreat) is measured here along its path, all in one batch."""
    for t in perf.transitions:
        try:
            pl.body_clearance(t)
        except KinematicsError as exc:
            raise KinematicsError(exc.message, path=perf.score.source_path,
                                  where=_where(perf, t.before_note)) from None
    closest = min((pl.body_clearance(t).min_m for t in perf.transitions), default=np.inf)
    note, others = -1, []
    for i, ins in enumerate(prog.instrs):
        if isinstance(ins, Mark):
            note = ins.note_index
            continue
        if not isinstance(ins, Move) or ins.label.startswith(("crossing ", "retake ")):
            continue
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


