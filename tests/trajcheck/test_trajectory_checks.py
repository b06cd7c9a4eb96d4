"""check_motion on Trajectory instructions: trajectories built directly (tests/spline, tests/trajcheck/
programs.py) in Twinkle's compiled program. Each limit is exceeded once and must be named; the
expected joint and value come from dense sampling (Trajectory.sample, every 0.1 ms), not from the
check's own extrema."""
from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
import yaml

from compiler.checks import (TRAJECTORY_BODY_TICKS, _note_at, _point_accel_bound, _starts, check_motion,
                             check_trajectory, reach_bounds_m, trajectory_clearance)
from compiler.solids import dh_frames
from compiler.driver import CompileOptions, build_report
from compiler.errors import KinematicsError, TimingError
from compiler.ir.motion import Move, Trajectory, quintic_coefficients
from compiler.kinematics.ur5e_urdf import JOINT_NAMES
from compiler.motion_model import quintic_extrema
from compiler.resources import default_target
from compiler.rig import DEFAULT_JERK_RAMP_S, rig_from_dict
from tests.spline.trajectories import toppra_trajectory
from tests.trajcheck.conftest import TWINKLE
from tests.trajcheck.programs import insert_trajectory, stroke_as_trajectory, stroke_index, there_and_back

PERIOD_S = 0.002


def _dense(tr: Trajectory, step_s: float = 1e-4):
    """q, qd, qdd every step_s, and jerk by central differences of qdd at points inside each segment
    (as many, and 1 us from both its knots, where the jerk of a C2 spline jumps)."""
    t = np.arange(0.0, tr.duration_ticks * PERIOD_S, step_s)
    q, qd, qdd = tr.sample(t, PERIOD_S)
    knots = tr.knot_ticks * PERIOD_S
    per = max(2, int(np.ceil(np.diff(knots).max() / step_s)))
    inner = knots[:-1, None] + 1e-6 + (np.diff(knots)[:, None] - 2e-6) * np.linspace(0.0, 1.0, per)
    h = 1e-7
    jerk = (tr.sample(inner.ravel() + h, PERIOD_S)[2] - tr.sample(inner.ravel() - h, PERIOD_S)[2]) / (2 * h)
    return t, q, qd, qdd, jerk


def _worst(values: np.ndarray, caps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: peak |value| and its fraction of the cap."""
    peak = np.abs(values).max(axis=0)
    return peak, peak / caps


def _named(message: str, what: str) -> tuple[int, float]:
    m = re.search(rf"joint (\d) \((\w+)\) {what} ([\d.]+)", message)
    assert m, message
    assert m.group(2) == JOINT_NAMES[int(m.group(1)) - 1]
    return int(m.group(1)) - 1, float(m.group(3))


def _assert_names_the_worst(message: str, what: str, values: np.ndarray, caps: np.ndarray) -> None:
    j, value = _named(message, what)
    peak, frac = _worst(values, caps)
    assert frac[j] >= 0.99 * frac.max(), (message, frac)  # the joint named is (within 1 %) the worst
    assert value == pytest.approx(peak[j], rel=0.01)
    assert peak[j] > caps[j]


# -- the exact extrema ---------------------------------------------------------------------------------

def test_quintic_extrema_bound_dense_sampling_and_are_reached():
    rng = np.random.default_rng(12)
    n = 300
    T = rng.uniform(0.002, 0.5, n)
    q0, qd0, qdd0, q1, qd1, qdd1 = (rng.normal(size=(n, 6)) * s for s in (1, 1, 10, 1, 1, 10))
    c = quintic_coefficients(T, q0, qd0, qdd0, q1, qd1, qdd1)
    ext = quintic_extrema(c, T)
    t = T[:, None] * np.linspace(0.0, 1.0, 20001)
    fact = [math.factorial(k) for k in range(6)]

    def deriv(d):
        return sum(c[..., k][..., None] * fact[k] / fact[k - d] * t[:, None, :] ** (k - d) for k in range(d, 6))

    for d, peak in ((1, ext.qd_peak), (2, ext.qdd_peak), (3, ext.jerk_peak)):
        dense = np.abs(deriv(d)).max(axis=-1)
        assert np.all(dense <= peak * (1 + 1e-12) + 1e-12)  # never below what the spline reaches
        assert np.all(peak <= dense * (1 + 1e-6) + 1e-9)  # and reached (the grid's resolution)
    q = deriv(0)
    assert np.allclose(ext.q_max_rad, q.max(axis=-1), atol=1e-7)
    assert np.allclose(ext.q_min_rad, q.min(axis=-1), atol=1e-7)
    turns = (np.diff(np.sign(deriv(1)), axis=-1) != 0).sum(axis=-1)
    assert np.array_equal(np.isfinite(ext.turns_s).sum(axis=-1), turns)


# -- each limit -----------------------------------------------------------------------------------------

def test_too_fast_in_speed_is_refused_naming_the_joint(shipped_rig, planner, twinkle, waypoints):
    tr = toppra_trajectory(waypoints, 6.0, 40.0)
    prog = insert_trajectory(twinkle.motion, 3, tr)
    with pytest.raises(TimingError) as err:
        check_motion(prog, twinkle.performance, planner, shipped_rig)
    assert err.value.message.startswith("test trajectory exceeds the rig's limits")
    _, _, qd, _, _ = _dense(tr)
    _assert_names_the_worst(err.value.message, "speed", qd, shipped_rig.limits.joint_speed_max_rad_s)


def test_too_fast_in_acceleration_is_refused_naming_the_joint_and_the_note(shipped_rig, planner, twinkle):
    prog = stroke_as_trajectory(twinkle.motion, planner.model, stroke_index(twinkle.motion, 3), speed_up=3.0)
    tr = next(i for i in prog.instrs if isinstance(i, Trajectory))
    _, _, qd, qdd, _ = _dense(tr)
    assert (np.abs(qd).max(axis=0) < shipped_rig.limits.joint_speed_max_rad_s).all()  # only acceleration
    with pytest.raises(TimingError) as err:
        check_motion(prog, twinkle.performance, planner, shipped_rig)
    _assert_names_the_worst(err.value.message, "acceleration", qdd, shipped_rig.limits.joint_accel_max_rad_s2)
    assert err.value.where is not None and err.value.where.note == 3


def test_too_fast_in_jerk_is_refused_naming_the_joint(shipped_rig, planner, twinkle, waypoints):
    tr = toppra_trajectory(waypoints, 3.0, 14.0)
    _, _, qd, qdd, jerk = _dense(tr)
    lim = shipped_rig.limits
    assert (np.abs(qd).max(axis=0) < lim.joint_speed_max_rad_s).all()
    assert (np.abs(qdd).max(axis=0) < lim.joint_accel_max_rad_s2).all()  # only jerk
    with pytest.raises(TimingError) as err:
        check_motion(insert_trajectory(twinkle.motion, 3, tr), twinkle.performance, planner, shipped_rig)
    _assert_names_the_worst(err.value.message, "jerk", jerk, lim.joint_jerk_max_rad_s3)


def test_the_jerk_limit_is_the_rigs(waypoints, planner, twinkle):
    """robot.joint_jerk_max_rad_s3 is read; without it, the acceleration caps over DEFAULT_JERK_RAMP_S."""
    data = yaml.safe_load(open(default_target()))
    accel = data["robot"]["joint_accel_max_rad_s2"]
    assert data["robot"]["joint_jerk_max_rad_s3"] == [a / DEFAULT_JERK_RAMP_S for a in accel]
    del data["robot"]["joint_jerk_max_rad_s3"]
    default = rig_from_dict(data)
    lim = default.limits
    assert np.allclose(lim.joint_jerk_max_rad_s3, lim.joint_accel_max_rad_s2 / DEFAULT_JERK_RAMP_S)
    tr = toppra_trajectory(waypoints, 1.0, 4.0)
    note_at = _note_at(twinkle.motion)
    check_trajectory(tr, PERIOD_S, planner, default, note_at, twinkle.performance)  # within the default
    data["robot"]["joint_jerk_max_rad_s3"] = [100.0, 100.0, 100.0, 1000.0, 1000.0, 1000.0]
    tight = rig_from_dict(data)
    with pytest.raises(TimingError) as err:
        check_trajectory(tr, PERIOD_S, planner, tight, note_at, twinkle.performance)
    _assert_names_the_worst(err.value.message, "jerk", _dense(tr)[4], tight.limits.joint_jerk_max_rad_s3)


def _with_limits(rig, **kw):
    return replace(rig, limits=replace(rig.limits, **kw))


def test_torque_tcp_speed_and_joint_positions_are_checked(shipped_rig, planner, twinkle, waypoints):
    tr = toppra_trajectory(waypoints, 1.0, 4.0)
    note_at, perf = _note_at(twinkle.motion), twinkle.performance
    peaks = check_trajectory(tr, PERIOD_S, planner, shipped_rig, note_at, perf)
    t, q, qd, qdd, _ = _dense(tr, 1e-3)
    tau = np.abs(planner.model.rnea_batch(q, qd, qdd)).max(axis=0)
    tcp = np.linalg.norm(planner.model.tcp_velocity_batch(q, qd), axis=1).max()
    assert peaks.tcp_m_s == pytest.approx(tcp, rel=0.01)
    assert peaks.torque_fraction == pytest.approx((tau / shipped_rig.limits.joint_torque_max_n_m).max(), rel=0.01)
    # the shoulder holds the arm up against gravity: a cap below what it needs
    cap = shipped_rig.limits.joint_torque_max_n_m.copy()
    cap[1] = 0.8 * tau[1]
    with pytest.raises(TimingError, match=r"needs \d+ N m on joint 2 \(shoulder_lift\)"):
        check_trajectory(tr, PERIOD_S, planner, _with_limits(shipped_rig, joint_torque_max_n_m=cap), note_at, perf)
    with pytest.raises(TimingError) as err:
        check_trajectory(tr, PERIOD_S, planner, _with_limits(shipped_rig, tcp_speed_max_m_s=0.9 * tcp), note_at, perf)
    m = re.search(r"TCP ([\d.]+) m/s \(max ([\d.]+)\)", err.value.message)
    assert m and float(m.group(1)) == pytest.approx(tcp, abs=1e-3) and float(m.group(2)) == pytest.approx(0.9 * tcp)
    hi = shipped_rig.limits.joint_position_max_rad.copy()
    hi[2] = q[:, 2].max() - 0.01  # the elbow's highest point on the path, less 10 mrad
    with pytest.raises(KinematicsError, match=r"joint 3 \(elbow\) reaches [-\d.]+ rad .* outside its limits"):
        check_trajectory(tr, PERIOD_S, planner, _with_limits(shipped_rig, joint_position_max_rad=hi), note_at, perf)


# -- the cello's solids ---------------------------------------------------------------------------------

def test_a_trajectory_through_the_cello_is_refused_naming_the_parts(shipped_rig, planner, twinkle):
    prog = twinkle.motion
    i = stroke_index(prog, 3)
    q0 = next(ins.q_target_rad for ins in reversed(prog.instrs[:i]) if hasattr(ins, "q_target_rad"))
    down = -0.05 * shipped_rig.crossing.lift_direction  # 5 cm into the strings and the body
    tr = there_and_back(planner.model, q0, down, 200, PERIOD_S, "push into the cello")
    bad = insert_trajectory(prog, i, tr)
    with pytest.raises(KinematicsError) as err:
        check_motion(bad, twinkle.performance, planner, shipped_rig)
    m = re.search(r"push into the cello, [\d.]+ s into it: "
                  r"the (\w+) (?:[\d.]+ mm inside|within [\d.]+ mm of) the (\w+)", err.value.message)
    assert m, err.value.message
    # every tick, measured on its own: the named pair does touch
    t = np.arange(tr.duration_ticks + 1) * PERIOD_S
    c, _ = planner.body.clearance(tr.sample(t, PERIOD_S)[0])
    touching = {planner.body.pair_names[p] for p, d in zip(c.pair, c.distance_m) if d < 0}
    assert (m.group(1), m.group(2)) in touching, touching
    assert err.value.where is not None


def test_the_bound_between_samples_is_below_every_ticks_clearance(planner, twinkle, waypoints):
    """The lower bound is a bound: never above what any tick of the spline measures (a chord bound
    or a bound that ignored the joints' turns could be)."""
    prog = stroke_as_trajectory(twinkle.motion, planner.model, stroke_index(twinkle.motion, 3))
    stroke = next(i for i in prog.instrs if isinstance(i, Trajectory))
    for tr in (toppra_trajectory(waypoints, 1.0, 4.0), stroke):
        c, at_s = trajectory_clearance(planner.body, tr, PERIOD_S)
        t = np.linspace(0.0, tr.duration_ticks * PERIOD_S, 4 * tr.duration_ticks + 1)
        dense = planner.body.clearance(tr.sample(t, PERIOD_S)[0])[0].distance_m
        assert c.lower_m <= dense.min() + 1e-12
        assert c.min_m >= dense.min() - 1e-3  # the samples do find the near places
        assert 0.0 <= at_s <= tr.duration_ticks * PERIOD_S


def test_the_reach_bounds_hold_in_any_configuration(planner):
    """reach_bounds_m bounds every piece end's distance (plus radius) from each joint's origin, and so
    from its axis, over random configurations (the bound on the points' accelerations rests on it)."""
    body = planner.body
    bound = reach_bounds_m(body)
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (3000, 6))
    W = dh_frames(q)
    far = np.zeros(6)
    for f, e, r in zip(np.r_[body._frame, body._frame], np.r_[body._a, body._b], np.r_[body._r, body._r]):
        p = np.einsum("nij,j->ni", W[f, :, :3, :3], e) + W[f, :, :3, 3]
        for j in range(f + 1):
            o = np.zeros(3) if j == 0 else W[j - 1, :, :3, 3]
            far[j] = max(far[j], float((np.linalg.norm(p - o, axis=1) + r).max()))
    assert np.all(far <= bound)
    assert np.all(far >= 0.6 * bound)  # and not needlessly loose


def test_the_point_acceleration_bound_holds_along_trajectories(planner, waypoints):
    """_point_accel_bound bounds the acceleration of every piece end of the arm and bow (by second
    differences of their positions, every 0.5 ms) in each segment: along the TOPP-RA transfer path and
    a fast dip; and its largest is within 10x of the largest one found (not needlessly loose: the
    bound before, 3 R_max (sum_j |qd_j|)^2 for the second term, was 25x and 8x the largest found; this
    one is 8.5x and 5.9x)."""
    body = planner.body
    reach = reach_bounds_m(body)
    q0 = waypoints[len(waypoints) // 2]
    for tr in (toppra_trajectory(waypoints, 1.0, 4.0),
               there_and_back(planner.model, q0, np.array([0.0, 0.0, -0.05]), 10, PERIOD_S, "dip")):
        bound = _point_accel_bound(quintic_extrema(tr.coefficients(PERIOD_S), np.diff(tr.knot_ticks) * PERIOD_S),
                                   reach)
        h = 1e-4
        t = np.arange(h, tr.duration_ticks * PERIOD_S - h, 5e-4)
        W = [dh_frames(tr.sample(t + d, PERIOD_S)[0]) for d in (-h, 0.0, h)]
        worst = np.zeros(len(t))
        for f, e in zip(np.r_[body._frame, body._frame], np.r_[body._a, body._b]):
            x = [np.einsum("nij,j->ni", w[f, :, :3, :3], e) + w[f, :, :3, 3] for w in W]
            worst = np.maximum(worst, np.linalg.norm(x[0] - 2 * x[1] + x[2], axis=1) / h ** 2)
        seg = np.clip(np.searchsorted(tr.knot_ticks * PERIOD_S, t, side="right") - 1, 0, tr.n_segments - 1)
        # a second difference over +-h averages the acceleration there: within the segment's bound, or
        # its neighbour's across a knot
        near = np.maximum(bound[seg], bound[np.clip(seg + 1, 0, tr.n_segments - 1)])
        near = np.maximum(near, bound[np.clip(seg - 1, 0, tr.n_segments - 1)])
        assert np.all(worst <= near * (1 + 1e-6) + 1e-6)
        assert worst.max() >= bound.max() / 10


def test_a_dip_between_two_samples_is_found(shipped_rig, planner, twinkle):
    """Into the cello and back within one sampling interval (24 ms): both samples are the same pose,
    so the chord bound the moves use sees no motion; the spline's bow away from the chord does."""
    prog = twinkle.motion
    i = stroke_index(prog, 3)
    q0 = next(ins.q_target_rad for ins in reversed(prog.instrs[:i]) if hasattr(ins, "q_target_rad"))
    tr = there_and_back(planner.model, q0, -0.05 * shipped_rig.crossing.lift_direction, TRAJECTORY_BODY_TICKS // 2,
                        PERIOD_S, "dip")
    assert tr.duration_ticks == TRAJECTORY_BODY_TICKS and np.allclose(tr.q_rad[0], tr.q_rad[-1])
    ends = planner.body.clearance(tr.q_rad[[0, -1]])[0].distance_m
    assert (ends > 0).all()
    c, at_s = trajectory_clearance(planner.body, tr, PERIOD_S)
    assert c.lower_m < 0.0 and c.min_m < 0.0  # refined until a sample is inside
    assert 0.0 < at_s < tr.duration_ticks * PERIOD_S


# -- a good one ---------------------------------------------------------------------------------------

def test_a_good_trajectory_passes_and_its_peaks_are_reported(shipped_rig, planner, twinkle, waypoints):
    tr = toppra_trajectory(waypoints, 1.0, 4.0)
    prog = insert_trajectory(stroke_as_trajectory(twinkle.motion, planner.model, stroke_index(twinkle.motion, 3)),
                             3, tr)
    check = check_motion(prog, twinkle.performance, planner, shipped_rig)
    moves_only = check_motion(twinkle.motion, twinkle.performance, planner, shipped_rig)
    assert check.trajectories == 2 and moves_only.trajectories == 0 and moves_only.max_joint_jerk_rad_s3 is None
    trs = [i for i in prog.instrs if isinstance(i, Trajectory)]
    assert check.trajectory_s == pytest.approx(sum(x.duration_ticks for x in trs) * PERIOD_S)
    jerk = max(np.abs(_dense(x)[4]).max() for x in trs)
    assert check.max_joint_jerk_rad_s3 == pytest.approx(jerk, rel=0.01)
    # the TOPP-RA path passes 3 mm from a string with the stick: nearer than any move of Twinkle
    assert check.min_body_clearance_m < moves_only.min_body_clearance_m
    assert check.min_body_clearance_m == pytest.approx(trajectory_clearance(planner.body, tr, PERIOD_S)[0].min_m)
    report = build_report(TWINKLE, twinkle.performance.score, shipped_rig, twinkle.performance, prog, check, [],
                          CompileOptions(), 1.0, planner)
    assert report["trajectories"] == {"count": 2, "duration_s": round(check.trajectory_s, 6),
                                      "max_joint_jerk_rad_s3": round(check.max_joint_jerk_rad_s3, 6)}
    assert report["min_body_clearance_m"] == round(check.min_body_clearance_m, 6)


def test_the_move_after_a_trajectory_starts_where_it_ends(planner, twinkle, waypoints):
    """A trajectory that does not come back leaves the arm elsewhere: the next move is checked from there."""
    tr = toppra_trajectory(waypoints[:3], 1.0, 4.0)  # the safe pose to a place on A, no return
    prog = insert_trajectory(twinkle.motion, 3, tr)
    approach = next(i for i, ins in enumerate(prog.instrs) if isinstance(ins, Move) and ins.label == "approach")
    q, pose = _starts(prog, planner)[approach]
    assert np.array_equal(q, tr.q_rad[-1]) and np.allclose(pose, planner.model.fk(tr.q_rad[-1]))
    q_seat, _ = _starts(prog, planner)[approach + 1]
    assert np.array_equal(q_seat, prog.instrs[approach].q_target_rad)
