"""Pass tests from readable note tuples: (onset_beats, duration_beats, pitch); at 60 bpm a beat is 1 s."""
from __future__ import annotations

import math

import pytest

from compiler import contract
from compiler.bow_plan import BowPlan
from compiler.driver import CompileOptions, compile_score
from compiler.errors import ScoreError
from compiler.frontend.bowings import parse_bowings
from compiler.frontend.midi import read_midi
from compiler.ir.common import Bow, String
from compiler.ir.dump import dump_performance
from compiler.ir.performance import SizingCase, Stage, TransitionKind
from compiler.passes.bowing import AssignBowing
from compiler.passes.crossings import InsertTransitions
from compiler.passes.stroke_sizing import SizeStrokes, alpha
from compiler.passes.strings import AssignStrings, string_for_pitch
from compiler.passes.base import PassContext, run_pass

D, A, G, C = 50, 57, 43, 36


def bow_length(rig, s):
    """The bow's length on s: the hair between the taught frog's and tip's contact (BowPlan)."""
    return BowPlan.from_rig(rig).length_m(s)


# bow places are kept on a grid of 1/1000 of the bow (stroke_sizing.U_GRID)
U_TOL = 1e-3


def strokes_of(midi, rig, notes, bowings=None, profile="paper"):
    score, _ = read_midi(midi(notes, tempi=[(0, 60)]))
    diags = []
    perf = run_pass(AssignStrings(), score, PassContext(rig, profile), diags, verify=False)
    perf = run_pass(AssignBowing(parse_bowings(bowings) if bowings else None), perf, PassContext(rig), diags, verify=False)
    perf = run_pass(SizeStrokes(), perf, PassContext(rig), diags, verify=False)
    perf.verify(Stage.STROKES)
    return perf, diags


def test_alpha_matches_the_paper():
    assert alpha(0.25) == pytest.approx(0.017, abs=5e-4)
    assert alpha(1.0) == pytest.approx(0.25)
    assert alpha(3.0) == pytest.approx(1.0)
    assert alpha(5.0) == pytest.approx(1.0)  # d capped at 3 s
    assert alpha(0.0) == 0.0


@pytest.mark.parametrize("pitch, string, fingered", [
    (36, String.C, False), (43, String.G, False), (50, String.D, False), (57, String.A, False),
    (40, String.C, True), (47, String.G, True), (52, String.D, True), (60, String.A, True), (83, String.A, True),
])
def test_string_assignment_first_position(pitch, string, fingered):
    assert string_for_pitch(pitch) == (string, fingered)


def test_out_of_range_pitches_are_errors_with_location(midi, rig):
    for pitch in (35, 84):
        score, _ = read_midi(midi([(0, 1, D), (1, 1, pitch)], tempi=[(0, 60)]))
        with pytest.raises(ScoreError) as exc:
            run_pass(AssignStrings(), score, PassContext(rig, "default"), [], verify=False)
        assert exc.value.where.note == 1 and exc.value.where.bar == 1 and exc.value.where.beat == 2


def test_fingered_notes_are_reported(midi, rig):
    score, _ = read_midi(midi([(0, 1, D), (1, 1, 52)], tempi=[(0, 60)]))
    diags = []
    perf = run_pass(AssignStrings(), score, PassContext(rig, "default"), diags, verify=False)
    assert [pn.fingered for pn in perf.notes] == [False, True]
    assert [d.code for d in diags] == ["fingered-note"] and diags[0].where.note == 1


def test_normal_stroke_uses_alpha_of_the_bow(rig, midi):
    perf, _ = strokes_of(midi, rig, [(0, 1, D)])
    (st,) = perf.notes[0].strokes
    assert st.bow is Bow.DOWN and st.case is SizingCase.NORMAL
    assert st.u_start == 0.0 and st.u_end == pytest.approx(0.25)
    assert st.length_m == pytest.approx(0.25 * bow_length(rig, String.D))


def test_strokes_alternate_down_up(rig, midi):
    perf, _ = strokes_of(midi, rig, [(0, 1, D), (1, 1, D), (2, 1, D)])
    assert [pn.strokes[0].bow for pn in perf.notes] == [Bow.DOWN, Bow.UP, Bow.DOWN]
    assert perf.notes[1].u_end == pytest.approx(0.0)


def test_finish_case_ends_at_the_tip(rig, midi):
    # 2.5 s down leaves 1 - alpha(2.5) = 0.067 of the bow; a 0.6 s down-bow wants
    # alpha(0.6) = 0.095: short by 0.029 of 0.470 m = 13.6 mm < 25 mm -> finish at the tip.
    perf, diags = strokes_of(midi, rig, [(0, 2.5, D), (2.5, 0.6, D)], bowings="d d")
    st = perf.notes[1].strokes[0]
    assert st.case is SizingCase.FINISH and st.bow is Bow.DOWN and st.u_end == 1.0
    assert (1 - alpha(2.5)) * bow_length(rig, String.D) == pytest.approx(st.length_m, abs=U_TOL * 0.5)


def test_flip_case_reverses_the_direction(rig, midi):
    # 0.5 s down to u=0.067; the alternating up-bow of 1 s needs 0.25 -> flipped to down.
    perf, diags = strokes_of(midi, rig, [(0, 0.5, D), (0.5, 1, D)])
    st = perf.notes[1].strokes[0]
    assert st.case is SizingCase.FLIP and st.bow is Bow.DOWN
    assert st.u_start == pytest.approx(alpha(0.5), abs=U_TOL)
    assert st.u_end == pytest.approx(alpha(0.5) + 0.25, abs=U_TOL)
    assert any(d.code == "bow-flipped" and d.where.note == 1 for d in diags)
    # the next note alternates from the flipped direction
    perf, _ = strokes_of(midi, rig, [(0, 0.5, D), (0.5, 1, D), (1.5, 0.5, D)])
    assert perf.notes[2].strokes[0].bow is Bow.UP


def test_reset_case_retakes_the_bow_when_the_direction_is_fixed(rig, midi):
    # 2.5 s down to u=0.933, then a 1 s down-bow fixed by the bowings file: no flip -> reset to the frog.
    perf, diags = strokes_of(midi, rig, [(0, 2.5, D), (2.5, 1, D)], bowings="d d")
    st = perf.notes[1].strokes[0]
    assert st.case is SizingCase.RESET and st.u_start == 0.0 and st.u_end == pytest.approx(0.25)
    assert any(d.code == "bow-reset" for d in diags)
    perf = run_pass(InsertTransitions(), perf, PassContext(rig), diags, verify=False)
    (tr,) = perf.transitions
    assert tr.kind is TransitionKind.RETAKE and tr.u_from == pytest.approx(alpha(2.5), abs=U_TOL) and tr.u_to == 0.0


def test_long_note_takes_several_bows(rig, midi):
    perf, diags = strokes_of(midi, rig, [(0, 6, D)])
    strokes = perf.notes[0].strokes
    assert [s.bow for s in strokes] == [Bow.DOWN, Bow.UP]
    assert [s.case for s in strokes] == [SizingCase.NORMAL, SizingCase.MULTI]
    assert strokes[0].u_end == pytest.approx(1.0) and strokes[1].u_end == pytest.approx(0.0)
    assert sum(s.share for s in strokes) == pytest.approx(1.0)


def test_bowings_file_is_honoured(rig, midi):
    perf, _ = strokes_of(midi, rig, [(0, 1, D), (1, 1, D), (2, 1, D)], bowings="u u d")
    assert [pn.strokes[0].bow for pn in perf.notes] == [Bow.UP, Bow.UP, Bow.DOWN]


def test_crossing_inserted_at_every_string_change(rig, midi):
    perf, diags = strokes_of(midi, rig, [(0, 1, D), (1, 1, A), (2, 1, A), (3, 1, G)])
    perf = run_pass(InsertTransitions(), perf, PassContext(rig), diags, verify=False)
    perf.verify(Stage.TRANSITIONS)
    trs = perf.transitions
    assert [(t.from_string, t.to_string, t.before_note) for t in trs] == [(String.D, String.A, 1), (String.A, String.G, 3)]
    # the bow keeps its place on the bow across a crossing (the paper's projection)
    assert all(t.u_from == t.u_to for t in trs)


def test_dump_after_strokes_is_readable(rig, midi):
    perf, _ = strokes_of(midi, rig, [(0, 1, D), (1, 2, A)])
    # the 2 s up-bow wants alpha(2) = 0.75 but has 0.25 left: flipped to a down-bow
    assert dump_performance(perf) == (
        "performance profile=paper timing=recover items=2\n"
        "  note 0 D3 on D mark=alternate why=alternate\n"
        "    stroke down u 0.0000->0.2500 length_m=0.1176 share=1.000 normal\n"
        "  note 1 A3 on A mark=alternate why=alternate\n"
        "    stroke down u 0.2500->1.0000 length_m=0.3318 share=1.000 flip\n"
    )


def test_default_profile_gives_short_notes_more_bow(rig, midi):
    paper, _ = strokes_of(midi, rig, [(0, 0.25, D)], profile="paper")
    default, _ = strokes_of(midi, rig, [(0, 0.25, D)], profile="default")
    assert paper.notes[0].strokes[0].length_m == pytest.approx(alpha(0.25) * bow_length(rig, String.D),
                                                               abs=U_TOL * 0.5)
    assert paper.notes[0].strokes[0].length_m < 0.009
    assert default.notes[0].strokes[0].length_m == pytest.approx(rig.bowing.min_bow_speed_m_s * 0.25,
                                                                 abs=U_TOL * 0.5)


def test_crossing_takes_its_time_from_the_note_before(midi):
    path = midi([(0, 2, D), (2, 2, A)], tempi=[(0, 60)])
    result = compile_score(path, CompileOptions())
    perf = result.performance
    (tr,) = perf.transitions
    n0, n1 = perf.notes
    assert n1.sounding.start_s == pytest.approx(2.0)
    assert tr.span.end_s == pytest.approx(2.0) and tr.span.start_s == pytest.approx(n0.sounding.end_s)
    assert n0.sounding.end_s == pytest.approx(2.0 - tr.span.duration_s)
    assert result.report["late_notes"] == 0 and result.report["shortened_notes"] == 1


def test_lateness_is_recovered_within_the_next_notes(midi):
    # A short note before a C->A crossing cannot give the crossing its time: the A
    # note starts late, then ends at its written end, and the next onset is on time.
    path = midi([(0, 0.25, C), (0.25, 2, A), (2.25, 1, A)], tempi=[(0, 60)])
    result = compile_score(path, CompileOptions())
    n0, n1, n2 = result.performance.notes
    assert n1.sounding.start_s > 0.25 + 0.3
    assert n1.sounding.end_s == pytest.approx(2.25)
    assert n2.sounding.start_s == pytest.approx(2.25)
    late = [d for d in result.diagnostics if d.code == "late"]
    assert [d.where.note for d in late] == [1]
    assert result.report["late_notes"] == 1


def test_rests_are_kept_and_long_ones_lift(midi):
    path = midi([(0, 1, D), (2, 1, D), (3.2, 1, D)], tempi=[(0, 60)])
    result = compile_score(path, CompileOptions())
    rests = result.performance.rests
    assert [r.lifted for r in rests] == [True, False]
    assert [round(r.written.duration_s, 3) for r in rests] == [1.0, 0.2]
    assert f"write_output_integer_register(25, {contract.REST_LIFTED.code})" in result.script
    assert f"write_output_integer_register(25, {contract.REST.code})" in result.script


def test_every_pass_leaves_verified_ir(midi):
    result = compile_score(midi([(0, 1, D), (1, 1, A), (2, 0.5, G), (3, 2, C)], tempi=[(0, 60)]))
    result.performance.verify(Stage.TIMING)
    result.motion.verify()
    assert math.isclose(result.report["performance_duration_s"], 5.0, abs_tol=1e-9)
