from __future__ import annotations

import pytest

from compiler.resources import default_target
from compiler.rig import load_rig


@pytest.fixture(scope="session")
def rig():
    return load_rig(default_target())


def _rig_copy(path, **sections) -> object:
    """A copy of the shipped rig at `path`, each section's keys updated from sections[name] (a dict)."""
    import yaml

    data = yaml.safe_load(open(default_target()).read())
    for name, keys in sections.items():
        data[name].update(keys)
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def loose_rig(tmp_path):
    """A copy of the shipped rig whose double-stop tolerance is 50 ms (the shipped 10 ms lets no roll
    within the joint speed limits): its path."""
    return _rig_copy(tmp_path / "loose.yaml", crossing={"double_stop_tolerance_s": 0.05})


@pytest.fixture
def slow_rig(tmp_path):
    """A copy of the shipped rig whose joints accelerate at most 4 rad/s^2 (the approach at 0.5): its path."""
    return _rig_copy(tmp_path / "slow.yaml", robot={"joint_accel_max_rad_s2": [4.0] * 6, "approach_accel_rad_s2": 0.5})


@pytest.fixture
def rig_with(tmp_path):
    """rig_with(**crossing settings) -> the path of a copy of the shipped rig with them set."""
    def make(**crossing):
        return _rig_copy(tmp_path / f"rig{len(list(tmp_path.glob('rig*.yaml')))}.yaml", crossing=crossing)
    return make
