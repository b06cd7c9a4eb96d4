from __future__ import annotations

import pytest

from compiler.resources import default_target
from compiler.rig import load_rig


@pytest.fixture(scope="session")
def rig():
    return load_rig(default_target())


@pytest.fixture
def loose_rig(tmp_path):
    """A copy of the shipped rig whose double-stop tolerance is 50 ms (the shipped 10 ms lets no roll
    within the joint speed limits): its path."""
    import yaml

    data = yaml.safe_load(open(default_target()).read())
    data["crossing"]["double_stop_tolerance_s"] = 0.05
    path = tmp_path / "loose.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def slow_rig(tmp_path):
    """A copy of the shipped rig whose joints accelerate at most 4 rad/s^2 (the approach at 0.5): its path."""
    import yaml

    data = yaml.safe_load(open(default_target()).read())
    data["robot"]["joint_accel_max_rad_s2"] = [4.0] * 6
    data["robot"]["approach_accel_rad_s2"] = 0.5
    path = tmp_path / "slow.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def rig_with(tmp_path):
    """rig_with(**crossing settings) -> the path of a copy of the shipped rig with them set."""
    import yaml

    def make(**crossing):
        data = yaml.safe_load(open(default_target()).read())
        data["crossing"].update(crossing)
        path = tmp_path / f"rig{len(list(tmp_path.glob('rig*.yaml')))}.yaml"
        path.write_text(yaml.safe_dump(data))
        return path
    return make
