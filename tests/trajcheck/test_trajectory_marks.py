"""Marks inside trajectories are marks: MotionProgram.marks(), the planned onsets (driver._onsets_s,
the note table, the report) and verify, which replays the spline and measures the note's onset."""
from __future__ import annotations

import pytest
import yaml

from compiler import contract
from compiler.checks import check_motion
from compiler.driver import CompileOptions, _onsets_s, build_report
from compiler.ir.motion import Mark, Trajectory
from compiler.resources import default_target
from compiler.sim.verify import Verifier
from tests.trajcheck.conftest import TWINKLE
from tests.trajcheck.programs import script, stroke_as_trajectory, stroke_index


@pytest.fixture(scope="module")
def two_strokes_as_splines(twinkle, planner):
    """Twinkle with notes 3 and 4 bowed by trajectories, their note-start marks inside them."""
    prog = stroke_as_trajectory(twinkle.motion, planner.model, stroke_index(twinkle.motion, 3))
    return stroke_as_trajectory(prog, planner.model, stroke_index(prog, 4))


def test_marks_come_from_instructions_and_trajectories_in_tick_order(twinkle, two_strokes_as_splines):
    prog = two_strokes_as_splines
    inside = [m for ins in prog.instrs if isinstance(ins, Trajectory) for m in ins.marks]
    assert {(m.note_index, m.event) for m in inside} == {(3, 1), (4, 1)}  # note starts on A
    marks = list(prog.marks())
    assert len(marks) == sum(isinstance(i, Mark) for i in prog.instrs) + len(inside)
    assert [m.tick for m in marks] == sorted(m.tick for m in marks)
    assert marks == list(twinkle.motion.marks())  # the same marks, at the same ticks, in the same order


def test_onsets_read_marks_inside_trajectories(twinkle, two_strokes_as_splines, shipped_rig, planner):
    prog = two_strokes_as_splines
    assert not any(isinstance(i, Mark) and i.note_index in (3, 4) and i.event in contract.NOTE_START_CODES
                   for i in prog.instrs)  # only inside the trajectories
    onsets = _onsets_s(prog)
    assert onsets == _onsets_s(twinkle.motion) and 3 in onsets and 4 in onsets
    check = check_motion(prog, twinkle.performance, planner, shipped_rig)
    report = build_report(TWINKLE, twinkle.performance.score, shipped_rig, twinkle.performance, prog, check, [],
                          CompileOptions(), 1.0, planner)
    assert report["max_onset_error_s"] == twinkle.report["max_onset_error_s"]


def test_verify_replays_trajectories_and_measures_their_onsets(twinkle, two_strokes_as_splines, shipped_rig):
    verifier = Verifier(yaml.safe_load(open(default_target())), default_target())
    text = script(twinkle, two_strokes_as_splines, TWINKLE, shipped_rig, CompileOptions())
    assert text.count("cellocc_spline(") >= 3  # the helper and one call per trajectory
    r = verifier.verify(text, "twinkle_splines.script")
    assert r.ok, [f.line("twinkle_splines.script") for f in r.failures]
    base = verifier.verify(twinkle.script, "twinkle.script")
    notes = {n["index"]: n for n in r.report["note_results"]}
    before = {n["index"]: n for n in base.report["note_results"]}
    for k in (3, 4):
        # heard: the register onset holds, the physical onset is measured and later than the move's
        # (the quintic time law starts slower than the trapezoid, and the dead time of speed mode)
        assert notes[k]["onset_error_s"] is not None
        assert before[k]["onset_error_s"] < notes[k]["onset_error_s"] <= 0.06
        assert notes[k]["sounding_fraction"] >= shipped_rig.bowing.min_sounding_fraction
    for k in (2, 5, 6):
        assert notes[k]["onset_error_s"] == before[k]["onset_error_s"]
    assert r.report["max_register_onset_error_s"] == base.report["max_register_onset_error_s"]
    assert r.report["notes"] == base.report["notes"] == 42
