"""The bow's time law (compiler.legato.time_law) and the roll's phase (compiler.legato.rolls)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from compiler.legato.rolls import plan_roll, roll_phase, roll_room_s
from compiler.legato.time_law import End, StrokeLaw


@pytest.mark.parametrize("start,end", [(End.REST, End.CHANGE), (End.CHANGE, End.CHANGE), (End.CHANGE, End.REST),
                                       (End.REST, End.REST)])
def test_a_stroke_covers_its_length_in_its_time(start, end):
    law = StrokeLaw.make(0.5, 0.04, start, end)
    t = np.linspace(0.0, 0.5, 5001)
    h = law.distance_m(t)
    assert h[0] == pytest.approx(0.0, abs=1e-12) and h[-1] == pytest.approx(0.04, abs=1e-12)
    assert np.all(np.diff(h) >= -1e-15)  # never backwards
    v = law.speed_m_s(t)
    assert np.allclose(np.gradient(h, t), v, atol=2e-3)  # speed_m_s is h's derivative
    assert v[0] == pytest.approx(0.0, abs=1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)


def test_a_bow_change_passes_zero_speed_at_a_non_zero_acceleration_and_is_silent_only_briefly():
    law = StrokeLaw.make(0.5, 0.04, End.CHANGE, End.CHANGE)
    dt = 1e-5
    t = np.arange(0.0, 0.5 + dt / 2, dt)
    v = law.speed_m_s(t)
    assert (v[1] - v[0]) / dt > 1.0  # m/s^2: it goes through zero, it does not stop there
    slow = t[v < 0.01]  # contact.min_bow_speed_m_s on the shipped rig
    # each side a few ms: the two sides of a bow change together within issue 12's 20 ms of silence
    assert np.sum(slow < 0.25) * dt < 0.010 and np.sum(slow > 0.25) * dt < 0.010


def test_a_rest_end_starts_at_rest_with_no_acceleration():
    law = StrokeLaw.make(0.5, 0.04, End.REST, End.CHANGE)
    dt = 1e-6
    assert law.speed_m_s(np.array([dt]))[0] / dt < 0.05  # acceleration ~ 0 at the start


def test_a_slur_keeps_the_speed_across_the_note_boundary():
    a = StrokeLaw.make(0.5, 0.05, End.REST, End.CONT, v_out=0.09)
    b = StrokeLaw.make(0.5, 0.04, End.CONT, End.REST, v_in=0.09)
    assert a.speed_m_s(np.array([0.5]))[0] == pytest.approx(0.09)
    assert b.speed_m_s(np.array([0.0]))[0] == pytest.approx(0.09)
    assert a.distance_m(np.array([0.5]))[0] == pytest.approx(0.05)


def test_the_roll_phase_crosses_the_double_stop_band_within_the_tolerance():
    band, tol = (-0.3, 0.25), 0.010
    plan = plan_roll(band, tol, 0.5, 0.5)
    assert roll_phase(plan, np.array([-plan.lead_s - 1e-3]))[0] == -1.0
    assert roll_phase(plan, np.array([plan.trail_s + 1e-3]))[0] == 1.0
    assert roll_phase(plan, np.array([0.0]))[0] == pytest.approx(0.0, abs=1e-12)  # the double stop at the onset
    # the new string is touched (phase band_lo) no earlier than tol before the onset, the old one
    # left (band_hi) no later than tol after
    assert roll_phase(plan, np.array([-tol]))[0] <= band[0] + 1e-12
    assert roll_phase(plan, np.array([tol]))[0] >= band[1] - 1e-12
    t = np.linspace(-plan.lead_s, plan.trail_s, 20001)
    ph = roll_phase(plan, t)
    assert np.all(np.diff(ph) >= 0.0)
    d = np.gradient(ph, t)
    assert d[0] == pytest.approx(0.0, abs=0.05 * plan.speed_per_s) and d[-1] == pytest.approx(0.0, abs=0.05 * plan.speed_per_s)
    assert d.max() == pytest.approx(plan.speed_per_s, rel=1e-3)


def test_the_roll_keeps_inside_its_share_of_the_notes():
    # the note before shares its length with another roll (0.45 of it), the one after does not (0.9)
    before, after = roll_room_s(0.2, True), roll_room_s(0.3, False)
    assert (before, after) == pytest.approx((0.45 * 0.2, 0.9 * 0.3))
    plan = plan_roll((-0.05, 0.05), 0.010, before, after)
    assert plan.lead_s <= before + 1e-12 and plan.trail_s <= after + 1e-12
    assert math.isclose(max(plan.lead_s / before, plan.trail_s / after), 1.0)


def test_a_roll_with_room_is_gentler():
    # the peak rate (and with it the deceleration, w^2 / 2 per unit of phase) falls as the room grows
    tight = plan_roll((-0.05, 0.05), 0.010, roll_room_s(0.25, True), roll_room_s(0.25, True))
    roomy = plan_roll((-0.05, 0.05), 0.010, roll_room_s(0.25, False), roll_room_s(0.25, False))
    assert roomy.speed_per_s == pytest.approx(tight.speed_per_s / 2.0)


def test_a_bow_change_between_strokes_at_different_speeds_meets_zero_speed_at_one_acceleration():
    from compiler.legato.trajectory import _matched_changes, _Piece
    slow = StrokeLaw.make(0.5, 0.05, End.REST, End.CHANGE)
    fast = StrokeLaw.make(0.5, 0.09, End.CHANGE, End.REST)
    assert fast.change_accel_m_s2(False) > 1.5 * slow.change_accel_m_s2(True)  # equal ramps: a step
    pieces = [_Piece(None, 0, None, 0.0, 0.2, 0.0, 0.5, slow), _Piece(None, 0, None, 0.2, 0.0, 0.5, 1.0, fast)]
    a, b = (p.law for p in _matched_changes(pieces))
    assert b.change_accel_m_s2(False) == pytest.approx(a.change_accel_m_s2(True), rel=0.01)
    assert b.r0_s > fast.r0_s and a == slow  # the faster side ramps longer
    assert b.distance_m(np.array([0.5]))[0] == pytest.approx(0.09)  # and still covers its stroke
