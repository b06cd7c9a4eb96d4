"""Issue 14's goal: in a fixture, MIDI velocity 110 renders at least 6 dB louder than velocity 30.

The fixture: eight half-second notes on the open D (no crossing, no fingered note), four at velocity
110 (ff) then four at 30 (pp), compiled with the shipped rig, replayed as verify does and rendered.
Each note's level is its RMS over the middle half of its span (`hear_notes`); the groups' levels
are the mean power of their notes, in dB.

The loudness comes from the motion: bow speed, force and sounding point per note are the dynamics
pass's (issue 13 item 3: `PerfNote.playing`). Without it, 110 and 30 compiled to the same motion
(0.39 dB apart); with it, 9.3 dB (ff: 2.5 N at 0.22 m/s, 78 mm; pp: 0.68 N at 0.07 m/s, 86 mm).

Until session 7 the notes were a quarter second long (half a beat), not the half second this text
meant: a 0.25 s stroke reaches only 0.125 m/s within the bow's 2 m/s^2, and ff's 2.5 N pressed
0.95 F_max there (6.5 dB, raucous-edged). With the force chosen for the speed reached (0.55 F_max,
2.05 N at 62 mm) those quarter-second notes are 5.95 dB apart.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from compiler.driver import compile_score
from compiler.frontend.midi_build import Track, build_midi
from compiler.listen.render import Instrument, listen

REPO = Path(__file__).resolve().parents[2]
RIG_PATH = REPO / "targets" / "ur5e_cello.yaml"
LOUD, SOFT = 110, 30
NOTES = tuple((1.0 * i, 1.0, 50, LOUD if i < 4 else SOFT) for i in range(8))  # a beat each at 120 bpm: 0.5 s


def _group_db(levels_dbfs: list[float]) -> float:
    return float(10.0 * np.log10(np.mean(10.0 ** (np.asarray(levels_dbfs) / 10.0))))


@pytest.fixture(scope="module")
def heard(tmp_path_factory):
    d = tmp_path_factory.mktemp("velocity")
    mid = d / "loud_soft.mid"
    build_midi([Track("cello", NOTES)]).save(str(mid))
    script = compile_score(mid).script
    instrument = Instrument.from_rig_dict(yaml.safe_load(RIG_PATH.read_text()), str(RIG_PATH))
    return listen(script, "loud_soft.script", instrument)


def test_the_fixture_is_heard_whole_at_its_open_strings_pitch(heard):
    """What the loudness comparison stands on: every note heard, on D, in pitch."""
    assert [ns.note for ns in heard.notes] == list(range(8))
    for ns in heard.notes:
        assert ns.string == "D"
        assert abs(ns.pitch_hz / ns.expected_hz - 1.0) < 0.02, (ns.note, ns.pitch_hz)


def test_velocity_110_renders_at_least_6_db_louder_than_velocity_30(heard):
    levels = [ns.rms_dbfs for ns in heard.notes]
    loud, soft = _group_db(levels[:4]), _group_db(levels[4:])
    print(f"velocity {LOUD}: {loud:.2f} dBFS, velocity {SOFT}: {soft:.2f} dBFS, difference {loud - soft:.2f} dB")
    assert loud - soft >= 6.0, (loud, soft, levels)
