import numpy as np
import pytest

from compiler.timing.limits import JointLimits

# `rig` (the shipped rig as parsed YAML) and `model` come from tests/conftest.py.


@pytest.fixture(scope="session")
def limits(rig) -> JointLimits:
    return JointLimits.from_rig_dict(rig)


@pytest.fixture(scope="session")
def waypoints_q(rig, model) -> dict[str, np.ndarray]:
    """Joints of the eight taught waypoints ("A_frog", ...), solved near the safe pose."""
    safe = np.array(rig["safe_joints_rad"])
    return {f"{s}_{e}": model.ik_near(p[e], safe) for s, p in rig["strings"].items() for e in ("frog", "tip")}
