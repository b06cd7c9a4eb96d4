from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from compiler.resources import default_target
from compiler.rig import load_rig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "musicxml"))  # xmlfix, the MusicXML writer


@pytest.fixture(scope="session")
def rig():
    """The shipped rig with bowing.unmarked: search (its default, auto, alternates a MIDI file's notes)."""
    shipped = load_rig(default_target())
    return replace(shipped, bowing=replace(shipped.bowing, unmarked="search"))


@pytest.fixture(scope="session")
def rig_file(tmp_path_factory):
    """rig_file(unmarked) -> path of the shipped rig file with bowing.unmarked set."""
    def make(unmarked: str) -> str:
        data = yaml.safe_load(Path(default_target()).read_text())
        data["bowing"]["unmarked"] = unmarked
        out = tmp_path_factory.mktemp("rig") / f"rig_{unmarked}.yaml"
        out.write_text(yaml.safe_dump(data, sort_keys=False))
        return str(out)
    return make


@pytest.fixture
def xml(tmp_path):
    """xml(text) -> path of a MusicXML file holding `text`."""
    def make(text, name="score.musicxml"):
        path = tmp_path / name
        path.write_text(text)
        return path
    return make
