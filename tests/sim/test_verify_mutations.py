"""Mutation tests: the same compiled Twinkle against the cello moved along the strings' mean contact
normal. The motion is the same; only what the hair meets changes, so verify must hear the difference."""
import pytest

from compiler.sim.verify import Verifier


def _moved(verifier, rig, mm):
    """mm > 0: away from the bow (along the contact normal, from the hair into the strings)."""
    return Verifier(rig, "rig", mm / 1000 * verifier.contact_normal_base)


@pytest.fixture(scope="module")
def unmoved(verifier, twinkle_script):
    return verifier.verify(twinkle_script, "twinkle.script")


def _silent(result):
    """Notes sounding less than the rig's minimum, from the report (every note)."""
    need = result.report["tolerances"]["min_sounding_fraction"]
    return {n["index"] for n in result.report["note_results"] if n["sounding_fraction"] < need}


def test_twinkle_unmoved_presses_every_note_at_the_planned_force(verifier, unmoved):
    r = unmoved.report
    assert r["collisions"] == 0 and r["wrong_string_contact_s"] == 0.0 and r["min_note_contact_fraction"] == 1.0
    # the strokes press with each note's planned force (the dynamics pass; the script's note table:
    # mf, 1.45 N on A and 2.1 N on D; the 0.17 s notes before a crossing at the speed their stroke
    # reaches, 0.81 and 1.26 N, pressed at their bow change) to the lowering tolerance
    plan = {row.index: row.force_n for row in unmoved.header.notes}
    assert sorted(set(plan.values())) == pytest.approx([0.8135, 1.26, 1.453, 2.1], abs=0.001)
    assert 0.9 * min(plan.values()) < r["min_force_n"] <= r["max_force_n"] < 2.2
    assert r["median_sounding_fraction"] > 0.9
    for note in r["note_results"]:
        f = plan[note["index"]]
        assert 0.9 * f < note["force_n"]["min"] and note["force_n"]["max"] < 1.05 * f, note
        # onsets: the bow reverses through 0 m/s at a bow change, a crossing lands from rest
        assert 0.0 <= note["onset_error_s"] < 0.025, note


def test_four_mm_away_fails_naming_silent_notes(verifier, rig, twinkle_script, unmoved):
    # at mf D presses 2.1 N since the dynamics pass: 3 mm away silences only 2 notes, 4 mm 18
    r = _moved(verifier, rig, 4.0).verify(twinkle_script, "twinkle.script")
    new = _silent(r) - _silent(unmoved)
    assert len(new) >= 10 and r.report["failures"]["sounding"] == len(_silent(r)), r.report["failures"]
    lines = [f.line("twinkle.script") for f in r.failures if f.kind == "sounding"]
    assert any("note sounds 0.0 % of its written length" in ln and "mm above D" in ln for ln in lines), lines
    assert all(ln.startswith("twinkle.script: bar ") and "(note " in ln for ln in lines), lines
    assert r.report["max_force_n"] < 0.3 * unmoved.report["max_force_n"] + 0.2


def test_three_mm_toward_presses_harder_but_inside_the_window(verifier, rig, twinkle_script, unmoved):
    """The issue asked for a force failure at 3 mm toward; the shipped model does not give one.
    Pressing 3 mm further takes the force from 1.5 N to 2.4-3.4 N (compliance 0.9-2.9 mm/N along
    the strokes): inside the 6 N window, and the hair does not reach a neighbour. So the moved
    cello fails exactly where the unmoved one does, no more (see test_eight_mm_toward...)."""
    r = _moved(verifier, rig, -3.0).verify(twinkle_script, "twinkle.script")
    for moved, still in zip(r.report["note_results"], unmoved.report["note_results"]):
        assert moved["force_n"]["median"] > still["force_n"]["median"] + 0.5, (moved, still)
    assert r.report["max_force_n"] < 6.0
    assert set(r.report["failures"]) <= {"sounding"}
    assert _silent(r) == _silent(unmoved)


def test_eight_mm_away_is_silent(verifier, rig, twinkle_script):
    r = _moved(verifier, rig, 8.0).verify(twinkle_script, "twinkle.script")
    assert len(_silent(r)) == r.report["failures"]["sounding"] == 42 and r.report["max_force_n"] is None
    assert r.report["median_sounding_fraction"] == 0.0


def test_eight_mm_toward_presses_the_neighbours(verifier, rig, twinkle_script):
    r = _moved(verifier, rig, -8.0).verify(twinkle_script, "twinkle.script")
    assert not r.ok and r.report["failures"]["wrong_string"] > 10
    lines = [f.line("twinkle.script") for f in r.failures]
    assert "twinkle.script: bar 1 beat 1 (note 0, 0.00 s): bow on A while note wants D" in lines, lines
    assert r.report["median_sounding_fraction"] < 0.3
