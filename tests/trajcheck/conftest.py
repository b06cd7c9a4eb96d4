"""The shipped rig, its planner (arm model, solids), Twinkle compiled, and the TOPP-RA path of tests/spline."""
from __future__ import annotations

import pytest

from compiler.driver import CompileOptions, compile_score
from compiler.planning import Planner
from compiler.resources import default_target
from compiler.rig import load_rig
from tests.spline.trajectories import rig_joint_path

TWINKLE = "scores/twinkle.mid"


@pytest.fixture(scope="session")
def shipped_rig():
    return load_rig(default_target())


@pytest.fixture(scope="session")
def planner(shipped_rig) -> Planner:
    return Planner(shipped_rig, "default")


@pytest.fixture(scope="session")
def twinkle():
    return compile_score(TWINKLE, CompileOptions())


@pytest.fixture(scope="session")
def waypoints(shipped_rig, planner):
    return rig_joint_path(shipped_rig, planner.model)
