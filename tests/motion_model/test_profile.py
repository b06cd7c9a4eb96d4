"""The controller's motion profile, checked from first principles (no reference data needed)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compiler.motion_model import (
    MOVEL_POSITION_EPS_M,
    move_profile,
    movej_distance,
    movej_joint_peaks,
    movel_distance,
    n_ticks,
    tick_times,
)


def test_fastest_trapezoid_uses_a_and_v():
    # 1 rad at 1.4 rad/s², 1.05 rad/s: ramps of 0.75 s, 1/1.05 + 0.75 s in all.
    p = move_profile(1.0, 1.4, 1.05)
    assert (p.cruise_speed, p.accel, p.t_accel_s) == pytest.approx((1.05, 1.4, 0.75))
    assert p.duration_s == pytest.approx(1 / 1.05 + 0.75)
    assert not p.is_triangle


def test_fastest_triangle_when_v_is_not_reached():
    # 30 mm at 1.2 m/s²: v²/a = 52 mm > 30 mm, so a triangle of 2·sqrt(D/a).
    p = move_profile(0.03, 1.2, 0.25)
    assert p.is_triangle
    assert p.duration_s == pytest.approx(2 * math.sqrt(0.025))
    assert p.cruise_speed == pytest.approx(1.2 * math.sqrt(0.025))


def test_t_stretches_the_fastest_shape():
    # Triangle 30 mm stretched to 0.5 s: peak 2D/t = 0.12 m/s, accel 4D/t² = 0.48 m/s².
    p = move_profile(0.03, 1.2, 0.25, t=0.5)
    assert (p.duration_s, p.cruise_speed, p.accel, p.t_accel_s) == pytest.approx((0.5, 0.12, 0.48, 0.25))
    # Trapezoid 120 mm in 1 s: fastest 0.48 + 0.2083 s = 0.68833 s, k = 1.45278.
    p = move_profile(0.12, 1.2, 0.25, t=1.0)
    fastest_s = 0.12 / 0.25 + 0.25 / 1.2
    k = 1.0 / fastest_s  # t / fastest
    assert p.cruise_speed == pytest.approx(0.25 / k)
    assert p.accel == pytest.approx(1.2 / k**2)
    assert p.t_accel_s == pytest.approx(0.25 / 1.2 * k)
    assert p.t_accel_s / p.duration_s == pytest.approx((0.25 / 1.2) / fastest_s)  # same shape as the fastest


def test_t_shorter_than_possible_exceeds_a_and_v():
    p = move_profile(0.12, 1.2, 0.25, t=0.5)
    assert p.duration_s == 0.5 and p.cruise_speed > 0.25 and p.accel > 1.2


def test_zero_distance_holds_for_t():
    p = move_profile(0.0, 1.2, 0.25, t=0.3)
    assert p.duration_s == 0.3 and p.s(0.2) == 0.0 and p.sd(0.2) == 0.0
    assert move_profile(0.0, 1.2, 0.25).duration_s == 0.0


@pytest.mark.parametrize("args", [(-1, 1, 1, 0), (1, 0, 1, 0), (1, 1, 0, 0), (1, 1, 1, -0.1), (math.nan, 1, 1, 0),
                                  (1, math.inf, 1, 0)])
def test_invalid_arguments(args):
    with pytest.raises(ValueError):
        move_profile(*args)


def test_samples_at_phase_boundaries():
    p = move_profile(0.12, 1.2, 0.25, t=1.0)
    ta, T, D = p.t_accel_s, p.duration_s, p.distance
    assert p.s(ta) == pytest.approx(0.5 * p.accel * ta**2)
    assert p.s(T - ta) == pytest.approx(D - 0.5 * p.accel * ta**2)
    assert p.sd(ta) == pytest.approx(p.cruise_speed)
    assert (p.s(-1.0), p.s(T + 1.0), p.sd(-1.0), p.sd(T + 1.0)) == (0.0, D, 0.0, 0.0)
    assert np.asarray(p.s(np.array([0.0, 0.5, 1.0]))).shape == (3,)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    D=st.floats(1e-4, 3.0),
    a=st.floats(0.1, 20.0),
    v=st.floats(0.05, 3.0),
    t=st.one_of(st.just(0.0), st.floats(0.01, 5.0)),
)
def test_profile_is_consistent(D, a, v, t):
    p = move_profile(D, a, v, t)
    # sd is piecewise linear: with the phase boundaries on the grid, the trapezoid rule is exact.
    ts = np.union1d(np.linspace(0.0, p.duration_s, 2001), [p.t_accel_s, p.duration_s - p.t_accel_s])
    s, sd, sdd = (np.asarray(f(ts)) for f in (p.s, p.sd, p.sdd))
    assert s[0] == 0.0 and s[-1] == pytest.approx(D, rel=1e-9)
    assert np.all(np.diff(s) >= -1e-12)
    assert sd.max() <= p.cruise_speed * (1 + 1e-9) and sd.min() >= 0.0
    assert np.all(np.abs(sdd) <= p.accel * (1 + 1e-9))
    assert np.trapezoid(sd, ts) == pytest.approx(D, rel=1e-9)
    if t == 0.0:
        assert p.cruise_speed <= v * (1 + 1e-9) and p.accel == pytest.approx(a)
    else:
        assert p.duration_s == t
        # Same shape as the fastest profile: ramp fraction unchanged.
        fastest = move_profile(D, a, v)
        assert p.t_accel_s / p.duration_s == pytest.approx(fastest.t_accel_s / fastest.duration_s)


def test_distances():
    assert movej_distance([0, 0, 0, 0, 0, 0], [0.1, -0.5, 0.2, 0, 0, 0]) == pytest.approx(0.5)
    d, rot = movel_distance([0, 0, 0, 0, 0, 0], [0.03, 0.04, 0, 0, 0, 1.0])
    assert (d, rot) == (pytest.approx(0.05), False)
    d, rot = movel_distance([0, 0, 0, 0, 0, 0], [MOVEL_POSITION_EPS_M / 2, 0, 0, 0, 0, 0.5])
    assert (d, rot) == (pytest.approx(0.5), True)


def test_movej_joint_peaks_scale_with_displacement():
    q0, q1 = np.zeros(6), np.array([0.5, -1.0, 0.25, 0, 0, 0])
    p = move_profile(movej_distance(q0, q1), 1.4, 1.05, t=2.0)
    speed, accel = movej_joint_peaks(q0, q1, p)
    assert speed == pytest.approx([0.5 * p.cruise_speed, p.cruise_speed, 0.25 * p.cruise_speed, 0, 0, 0])
    assert accel == pytest.approx([0.5 * p.accel, p.accel, 0.25 * p.accel, 0, 0, 0])
    assert movej_joint_peaks(q0, q0, move_profile(0.0, 1.4, 1.05))[0] == pytest.approx(np.zeros(6))


def test_control_ticks():
    assert n_ticks(0.5, 0.002) == 250
    assert n_ticks(0.025, 0.002) == 13
    assert n_ticks(0.0, 0.002) == 0
    assert n_ticks(0.5000001, 0.002) == 251
    ts = tick_times(0.005, 0.002)
    assert ts == pytest.approx([0.002, 0.004, 0.005])
