"""Fixtures shared by every test folder: the shipped rig (as parsed YAML) and its arm model."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.kinematics.ur5e import UR5eModel

RIG_PATH = Path(__file__).resolve().parents[1] / "targets" / "ur5e_cello.yaml"


@pytest.fixture(scope="session")
def rig() -> dict:
    return yaml.safe_load(RIG_PATH.read_text())


@pytest.fixture(scope="session")
def model(rig) -> UR5eModel:
    return UR5eModel.from_rig_dict(rig)


@pytest.fixture(scope="session")
def safe_q(rig) -> np.ndarray:
    return np.array(rig["safe_joints_rad"])
