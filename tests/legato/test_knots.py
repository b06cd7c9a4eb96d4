"""legato.knots.thinned: fewer knots, every tick within the tolerance, no joint nearer a limit."""
from __future__ import annotations

import numpy as np
import pytest

from compiler.legato.knots import MAX_SEGMENT_TICKS, TOLERANCE_RAD, thinned
from compiler.motion_model import quintic_extrema
from compiler.planning import Planner
from compiler.resources import default_target
from compiler.rig import load_rig
from tests.spline.trajectories import PERIOD_S, rig_joint_path, toppra_trajectory


@pytest.fixture(scope="module")
def original():
    rig = load_rig(default_target())
    return toppra_trajectory(rig_joint_path(rig, Planner(rig, "default").model), 1.0, 4.0,
                             marks_at_s=(0.1, 0.5, 1.2))


def _peaks(tr):
    e = quintic_extrema(tr.coefficients(PERIOD_S), np.diff(tr.knot_ticks) * PERIOD_S)
    return np.stack([e.qd_peak.max(axis=0), e.qdd_peak.max(axis=0), e.jerk_peak.max(axis=0)])


def test_thinned_keeps_to_the_trajectory_at_every_tick_with_fewer_knots(original):
    th = thinned(original, PERIOD_S)
    assert th.n_segments < original.n_segments
    assert set(th.knot_ticks.tolist()) <= set(original.knot_ticks.tolist())  # knots kept, not moved
    assert np.diff(th.knot_ticks).max() <= MAX_SEGMENT_TICKS
    kept = np.searchsorted(original.knot_ticks, th.knot_ticks)
    assert np.array_equal(th.q_rad, original.q_rad[kept]) and np.array_equal(th.qdd_rad_s2, original.qdd_rad_s2[kept])
    t = np.arange(original.duration_ticks + 1) * PERIOD_S
    assert np.abs(th.sample(t, PERIOD_S)[0] - original.sample(t, PERIOD_S)[0]).max() <= TOLERANCE_RAD + 1e-12
    assert np.all(_peaks(th) <= _peaks(original) * (1 + 1e-9))  # no joint nearer its limits
    assert th.marks == original.marks


def test_a_tighter_tolerance_keeps_more_knots(original):
    loose, tight = thinned(original, PERIOD_S, 1e-4), thinned(original, PERIOD_S, 1e-8)
    assert loose.n_segments < tight.n_segments <= original.n_segments
    t = np.arange(original.duration_ticks + 1) * PERIOD_S
    assert np.abs(tight.sample(t, PERIOD_S)[0] - original.sample(t, PERIOD_S)[0]).max() <= 1e-8 + 1e-12
