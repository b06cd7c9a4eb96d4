"""Fixtures shared by every test folder: the shipped rig (as parsed YAML), its arm model, MIDI files written
on the fly, and scores compiled once per run."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.frontend.midi_build import Track, build_midi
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


@pytest.fixture
def midi(tmp_path):
    """midi(notes, name="x.mid", **build_midi options) -> path of a one-track file."""
    def make(notes, name="score.mid", track_name="line", **kw):
        path = tmp_path / name
        build_midi([Track(track_name, tuple(notes))], **kw).save(str(path))
        return path
    return make


@pytest.fixture(scope="session")
def compile_once():
    """(path, **options) -> CompileResult, each (path, options) compiled once per run."""
    from compiler.driver import CompileOptions, compile_score
    cache = {}

    def get(path: Path, **opts):
        key = (Path(path), tuple(sorted(opts.items())))
        if key not in cache:
            cache[key] = compile_score(path, CompileOptions(**opts))
        return cache[key]
    return get
