"""TOPP-RA wrappers: minimum time against the closed-form bounds, limits, torque, fixed durations."""
import math

import numpy as np
import pytest

from compiler.errors import TimingError
from compiler.timing.bounds import bang_bang_time, straight_line_time
from compiler.timing.topp import FixedDurationMethod, TimingStatus, fixed_duration, min_time

PAIRS = [("A_frog", "C_frog"), ("A_frog", "D_frog"), ("G_tip", "C_frog"), ("D_tip", "A_tip"), ("C_tip", "A_frog")]


def crossing(q0, q1, n=10, lift=(0.0, -0.3, -0.3, 0.2, 0.0, 0.0)):
    """A curved path q0 -> q1 through n waypoints: a joint-space arc standing in for a lift."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    return q0 + u * (q1 - q0) + np.sin(np.pi * u) * np.asarray(lift)


@pytest.mark.parametrize("a,b", PAIRS)
def test_straight_line_min_time_matches_the_closed_form(waypoints_q, limits, a, b):
    q0, q1 = waypoints_q[a], waypoints_q[b]
    res = min_time(np.stack([q0, q1]), limits)
    assert res.ok, res.message
    assert res.duration_s >= bang_bang_time(q1 - q0, limits.qd_max, limits.qdd_max)
    m = limits.scaled(0.95)
    assert res.duration_s == pytest.approx(straight_line_time(q1 - q0, m.qd_max, m.qdd_max), rel=2e-3)


def test_min_time_equals_bang_bang_without_margin_when_one_joint_binds(waypoints_q, limits):
    q0, q1 = waypoints_q["A_frog"], waypoints_q["C_frog"]
    bound = bang_bang_time(q1 - q0, limits.qd_max, limits.qdd_max)
    assert straight_line_time(q1 - q0, limits.qd_max, limits.qdd_max) == pytest.approx(bound)
    res = min_time(np.stack([q0, q1]), limits, margin=1.0)
    assert bound <= res.duration_s <= bound * 1.01


def test_min_time_result_keeps_the_limits_and_starts_and_ends_at_rest(waypoints_q, limits):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    res = min_time(Q, limits)
    assert res.ok and res.status == "ok"
    assert res.gridpoints >= 100
    assert np.all(res.peak_qd <= limits.qd_max) and np.all(res.peak_qdd <= limits.qdd_max)
    assert res.peak_tau is None
    q, qd, qdd = res.sample(np.array([0.0, res.duration_s]))
    assert q.shape == qd.shape == qdd.shape == (2, 6)
    assert np.allclose(q, Q[[0, -1]], atol=1e-9)
    assert np.allclose(qd, 0.0, atol=1e-9)
    # Scalar time -> (6,); the path passes every waypoint.
    assert res.sample(0.5 * res.duration_s)[0].shape == (6,)
    qs = res.sample(np.linspace(0.0, res.duration_s, 4001))[0]
    for w in Q:
        assert np.min(np.linalg.norm(qs - w, axis=1)) < 2e-3
    # Path velocity is consistent with positions.
    t = np.linspace(0.1, 0.6, 50) * res.duration_s
    h = 1e-6
    fd = (res.sample(t + h)[0] - res.sample(t - h)[0]) / (2 * h)
    assert np.allclose(fd, res.sample(t)[1], atol=1e-4)


def test_torque_constraint_binds_when_the_shoulder_is_weak(waypoints_q, limits, model):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    free = min_time(Q, limits, model=model)
    assert free.ok and free.peak_tau.shape == (6,)
    assert np.all(free.peak_tau <= limits.tau_max)
    # A shoulder limit between gravity (~50 N m) and what the free solution used.
    tau = limits.tau_max.copy()
    tau[1] = 0.5 * (60.0 + free.peak_tau[1])
    weak = type(limits)(limits.q_min, limits.q_max, limits.qd_max, limits.qdd_max, tau)
    res = min_time(Q, weak, model=model)
    assert res.ok, res.message
    assert res.duration_s > free.duration_s * 1.01
    assert res.peak_tau[1] <= tau[1]


def test_infeasible_torque_is_a_status_not_none(waypoints_q, limits, model):
    tau = limits.tau_max.copy()
    tau[1] = 10.0  # below the shoulder's gravity load
    weak = type(limits)(limits.q_min, limits.q_max, limits.qd_max, limits.qdd_max, tau)
    res = min_time(crossing(waypoints_q["A_frog"], waypoints_q["C_frog"]), weak, model=model)
    assert res.status is TimingStatus.INFEASIBLE
    assert math.isinf(res.duration_s)
    assert res.return_code == "FailUncontrollable"
    assert "not controllable" in res.message
    with pytest.raises(TimingError, match="no trajectory to sample: infeasible"):
        res.sample(0.0)


def test_overshoot_between_gridpoints_is_reported(waypoints_q, limits):
    # No margin and a coarse grid: the dense re-check finds the overshoot.
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    res = min_time(Q, limits, margin=1.0, gridpoints=12)
    assert res.status is TimingStatus.OVER_LIMIT
    assert "acceleration" in res.message
    assert res.sample(0.0)[0].shape == (6,)


def test_start_and_end_path_speed(waypoints_q, limits):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    res = min_time(Q, limits, sd_start=0.5)
    assert res.ok
    qd0 = res.sample(0.0)[1]
    assert np.linalg.norm(qd0) > 0.1
    assert np.allclose(res.sample(res.duration_s)[1], 0.0, atol=1e-9)
    assert min_time(Q, limits, sd_start=1e3).status is TimingStatus.INFEASIBLE


def test_standstill(waypoints_q, limits, model):
    q = waypoints_q["D_frog"]
    res = min_time(np.stack([q, q, q]), limits, model=model)
    assert res.ok and res.duration_s == 0.0
    assert np.allclose(res.sample(1.0)[0], q)
    assert res.peak_tau[1] > 20.0  # gravity


@pytest.mark.parametrize("method", list(FixedDurationMethod))
def test_fixed_duration_meets_a_feasible_request(waypoints_q, limits, model, method):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    fastest = min_time(Q, limits, model=model)
    for factor in (1.001, 1.5, 3.0):
        res = fixed_duration(Q, limits, fastest.duration_s * factor, model=model, method=method)
        assert res.ok, res.message
        assert res.duration_s == pytest.approx(fastest.duration_s * factor, rel=1e-4)
        q, qd, _ = res.sample(np.array([0.0, res.duration_s]))
        assert np.allclose(q, Q[[0, -1]], atol=1e-9) and np.allclose(qd, 0, atol=1e-9)
        assert np.all(res.peak_qdd <= limits.qdd_max) and np.all(res.peak_tau <= limits.tau_max)
        if factor == 3.0:
            assert np.all(res.peak_qd < fastest.peak_qd)


def test_slow_down_scales_speed_and_acceleration(waypoints_q, limits):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    fastest = min_time(Q, limits)
    res = fixed_duration(Q, limits, 2 * fastest.duration_s, method="slow_down")
    assert "slowed" in res.message
    assert np.allclose(res.peak_qd, fastest.peak_qd / 2, rtol=1e-2)
    assert np.allclose(res.peak_qdd, fastest.peak_qdd / 4, rtol=1e-2)


def test_fixed_duration_too_short_reports_the_minimum(waypoints_q, limits):
    Q = crossing(waypoints_q["A_frog"], waypoints_q["C_frog"])
    fastest = min_time(Q, limits)
    res = fixed_duration(Q, limits, 0.5 * fastest.duration_s)
    assert res.status is TimingStatus.TOO_SHORT
    assert res.duration_s == pytest.approx(fastest.duration_s)
    assert f"{fastest.duration_s:.4f} s" in res.message
    assert np.allclose(res.sample(res.duration_s)[0], Q[-1], atol=1e-9)


def test_bad_inputs_raise_timing_error(waypoints_q, limits):
    q = waypoints_q["D_frog"]
    with pytest.raises(TimingError, match=r"shape \(n >= 2, 6\)"):
        min_time(q[None], limits)
    far = q.copy()
    far[2] = 4.0
    with pytest.raises(TimingError, match="waypoint 1 .* outside the joint limits"):
        min_time(np.stack([q, far]), limits)
    with pytest.raises(TimingError, match="waypoints 0 and 1 coincide"):
        min_time(np.stack([q, q + 0.1]), limits, ss=[0.0, 0.0])
    with pytest.raises(TimingError, match="one value per waypoint"):
        min_time(np.stack([q, q + 0.1]), limits, ss=[0.0, 0.5, 1.0])
    with pytest.raises(TimingError, match="gridpoints must be >= 2"):
        min_time(np.stack([q, q + 0.1]), limits, gridpoints=1)
    with pytest.raises(TimingError, match="positive number of seconds"):
        fixed_duration(np.stack([q, q + 0.1]), limits, 0.0)
    with pytest.raises(TimingError, match="toppra_sd, slow_down"):
        fixed_duration(np.stack([q, q + 0.1]), limits, 1.0, method="fast")
