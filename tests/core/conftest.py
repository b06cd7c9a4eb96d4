from __future__ import annotations

from pathlib import Path

import pytest

from compiler.frontend.midi_build import Track, build_midi
from compiler.resources import default_target
from compiler.rig import load_rig

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def rig():
    return load_rig(default_target())


@pytest.fixture
def midi(tmp_path):
    """midi(notes, name="x.mid", **build_midi options) -> path of a one-track file."""
    def make(notes, name="score.mid", track_name="line", **kw):
        path = tmp_path / name
        build_midi([Track(track_name, tuple(notes))], **kw).save(str(path))
        return path
    return make
