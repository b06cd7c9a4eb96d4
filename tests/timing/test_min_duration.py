"""min_duration_s: the duration-only solve agrees with min_time on the same path."""
import numpy as np

from compiler.timing.limits import JointLimits
from compiler.timing.topp import min_duration_s, min_time


def test_min_duration_matches_min_time(rig):
    limits = JointLimits.from_rig_dict(rig)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = np.cumsum(rng.normal(0.0, 0.3, (5, 6)), axis=0) * 0.5
        assert abs(min_duration_s(q, limits) - min_time(q, limits, margin=1.0).duration_s) < 1e-9
    assert min_duration_s(np.zeros((2, 6)), limits) == 0.0
