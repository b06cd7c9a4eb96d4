from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.kinematics.ur5e import UR5eModel
from compiler.timing.limits import JointLimits

RIG_PATH = Path(__file__).resolve().parents[2] / "targets" / "ur5e_cello.yaml"


@pytest.fixture(scope="session")
def rig() -> dict:
    return yaml.safe_load(RIG_PATH.read_text())


@pytest.fixture(scope="session")
def limits(rig) -> JointLimits:
    return JointLimits.from_rig_dict(rig)


@pytest.fixture(scope="session")
def model(rig) -> UR5eModel:
    return UR5eModel.from_rig_dict(rig)


@pytest.fixture(scope="session")
def waypoints_q(rig, model) -> dict[str, np.ndarray]:
    """Joints of the eight taught waypoints ("A_frog", ...), solved near the safe pose."""
    safe = np.array(rig["safe_joints_rad"])
    return {f"{s}_{e}": model.ik_near(p[e], safe) for s, p in rig["strings"].items() for e in ("frog", "tip")}
