from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.kinematics.ur5e import UR5eModel
from compiler.sim.urscript import Controller, parse_program
from script_text import body

RIG_PATH = Path(__file__).resolve().parents[2] / "targets" / "ur5e_cello.yaml"


@pytest.fixture(scope="session")
def rig() -> dict:
    return yaml.safe_load(RIG_PATH.read_text())


@pytest.fixture(scope="session")
def model(rig) -> UR5eModel:
    return UR5eModel.from_rig_dict(rig)


@pytest.fixture(scope="session")
def safe_q(rig) -> np.ndarray:
    return np.array(rig["safe_joints_rad"])


@pytest.fixture
def run(model, safe_q):
    """Run a program body to its end; returns the finished Controller."""

    def _run(*lines: str, max_time_s: float = 60.0) -> Controller:
        ctl = Controller(parse_program(body(*lines), path="t.script"), model, safe_q)
        ctl.run(max_time_s=max_time_s)
        return ctl

    return _run
