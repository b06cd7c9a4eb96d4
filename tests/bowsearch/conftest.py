from __future__ import annotations

import sys
from pathlib import Path

import pytest

from compiler.frontend.midi_build import Track, build_midi
from compiler.resources import default_target
from compiler.rig import load_rig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "musicxml"))  # xmlfix, the MusicXML writer


@pytest.fixture(scope="session")
def rig():
    return load_rig(default_target())


@pytest.fixture
def midi(tmp_path):
    """midi(notes, time_signatures=..., tempi=...) -> path of a one-track file; notes (onset, length, pitch[, vel])."""
    def make(notes, name="score.mid", **kw):
        path = tmp_path / name
        build_midi([Track("line", tuple(notes))], **kw).save(str(path))
        return path
    return make


@pytest.fixture
def xml(tmp_path):
    """xml(text) -> path of a MusicXML file holding `text`."""
    def make(text, name="score.musicxml"):
        path = tmp_path / name
        path.write_text(text)
        return path
    return make
