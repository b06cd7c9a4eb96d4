from __future__ import annotations

from pathlib import Path

import pytest

from compiler.resources import default_target
from compiler.rig import load_rig

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def rig():
    return load_rig(default_target())


