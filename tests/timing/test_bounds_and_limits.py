"""Joint limits from the rig and the closed-form time bounds."""
import numpy as np
import pytest

from compiler.errors import RigError, TimingError
from compiler.timing.bounds import bang_bang_time, capped_line_time, straight_line_time, trapezoid_time
from compiler.timing.limits import JointLimits


def test_limits_from_rig_are_read_only_arrays(limits, rig):
    assert np.allclose(limits.qdd_max, rig["robot"]["joint_accel_max_rad_s2"])
    assert np.allclose(limits.tau_max, [150, 150, 150, 28, 28, 28])
    assert limits.q_max[2] == pytest.approx(np.pi, abs=1e-5)
    with pytest.raises(ValueError):
        limits.qd_max[0] = 10.0
    with pytest.raises(AttributeError):
        limits.qd_max = np.ones(6)


def test_scaled_limits_keep_positions(limits):
    half = limits.scaled(0.5)
    assert np.allclose(half.qd_max, limits.qd_max / 2)
    assert np.allclose(half.tau_max, limits.tau_max / 2)
    assert np.array_equal(half.q_min, limits.q_min)
    with pytest.raises(TimingError, match=r"\(0, 1\]"):
        limits.scaled(1.5)


def test_bad_limits_are_refused(limits):
    ok = dict(q_min=limits.q_min, q_max=limits.q_max, qd_max=limits.qd_max, qdd_max=limits.qdd_max, tau_max=limits.tau_max)
    with pytest.raises(TimingError, match="qdd_max must be 6 finite numbers"):
        JointLimits(**{**ok, "qdd_max": [1.0] * 5})
    with pytest.raises(TimingError, match="tau_max must be > 0"):
        JointLimits(**{**ok, "tau_max": [0.0] * 6})
    with pytest.raises(TimingError, match="q_min < q_max"):
        JointLimits(**{**ok, "q_min": limits.q_max})
    with pytest.raises(RigError, match="joint_accel_max_rad_s2"):
        JointLimits.from_rig_dict({"robot": {"joint_position_min_rad": [0] * 6}})


def test_trapezoid_time_triangle_and_trapezoid():
    assert trapezoid_time(1.0, 10.0, 4.0) == pytest.approx(1.0)  # triangle: 2·sqrt(1/4)
    assert trapezoid_time(10.0, 1.0, 1.0) == pytest.approx(11.0)  # 10/1 + 1/1
    assert trapezoid_time(0.25, 1.0, 4.0) == pytest.approx(0.5)  # just reaches the cap
    with pytest.raises(TimingError, match="> 0"):
        trapezoid_time(1.0, 0.0, 1.0)


def test_bang_bang_is_the_slowest_joint_alone():
    dq = np.array([1.0, -0.25, 0, 0, 0, 0])
    v = np.array([10.0, 1.0, 1, 1, 1, 1])
    a = np.array([4.0, 4.0, 1, 1, 1, 1])
    assert bang_bang_time(dq, v, a) == pytest.approx(1.0)
    assert bang_bang_time(np.zeros(6), v, a) == 0.0


def test_straight_line_time_is_at_least_bang_bang_and_equal_when_one_joint_binds():
    v = np.full(6, np.pi)
    a = np.array([15.0, 15, 20, 25, 25, 25])
    one = np.array([1.0, 0.2, -0.3, 0.1, 0, 0])  # joint 0 binds speed and acceleration
    assert straight_line_time(one, v, a) == pytest.approx(bang_bang_time(one, v, a))
    # Joint 0 is speed-bound (far, slow cap), joint 1 acceleration-bound (low accel):
    # sharing one path parameter costs more than either alone.
    v2, a2 = np.array([1.0, 10, 10, 10, 10, 10]), np.array([100.0, 1, 10, 10, 10, 10])
    two = np.array([2.0, 1.0, 0, 0, 0, 0])
    assert straight_line_time(two, v2, a2) > bang_bang_time(two, v2, a2) * 1.05
    assert straight_line_time(np.zeros(6), v, a) == 0.0


def test_capped_line_time_equals_the_trapezoid_for_a_constant_cap():
    for cap, a in ((2.0, 4.0), (1.0, 4.0), (10.0, 4.0), (0.5, 10.0)):
        assert capped_line_time(np.full(11, cap), a) == pytest.approx(float(trapezoid_time(1.0, cap, a)), rel=1e-12)


def test_capped_line_time_is_toppras_time_under_a_varying_speed_cap():
    """A straight joint line whose path speed cap varies (as the TCP speed limit makes it):
    the closed form's forward-backward passes agree with TOPP-RA and stay below it."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as cons

    dq = np.array([1.0, -0.5, 0.25, 0.0, 0.0, 0.0])
    s = np.linspace(0.0, 1.0, 201)
    cap = 1.0 + 0.8 * np.sin(3.0 * s) ** 2  # [1/s] on s in [0, 1]
    sdd_max = 4.0
    path = ta.SplineInterpolator([0.0, 1.0], np.array([np.zeros(6), dq]), bc_type="natural")
    lim = np.abs(dq)

    def vlim(x: float) -> np.ndarray:
        c = float(np.interp(x, s, cap))
        return np.c_[-lim * c - 1e-9, lim * c + 1e-9]

    constraints = [cons.JointVelocityConstraintVarying(vlim),
                   cons.JointAccelerationConstraint(np.c_[-lim * sdd_max - 1e-9, lim * sdd_max + 1e-9])]
    traj = algo.TOPPRA(constraints, path, gridpoints=np.linspace(0.0, 1.0, 801),
                       parametrizer="ParametrizeConstAccel").compute_trajectory(0.0, 0.0)
    bound = capped_line_time(cap, sdd_max)
    assert bound <= traj.duration * (1 + 1e-3)
    assert bound == pytest.approx(traj.duration, rel=0.01)
    with pytest.raises(TimingError):
        capped_line_time([1.0], 1.0)
