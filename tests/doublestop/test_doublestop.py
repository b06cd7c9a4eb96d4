"""Double stops (issue 13 item 4): chords read as double stops on adjacent strings, other chords broken by
the rule in compiler/frontend/chords.py, the double stop played at the pair's inclination, and verify
judging both strings."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from refusal import refused

from compiler.cli import main
from compiler.driver import CompileOptions, compile_score
from compiler.errors import ScoreError
from compiler.frontend.chords import BROKEN_FIRST_MAX_S
from compiler.frontend.midi import read_midi
from compiler.frontend.midi_build import Track, build_midi
from compiler.frontend.musicxml import read_musicxml
from compiler.ir.common import String
from compiler.ir.performance import Stage
from compiler.ir.score import Score, ScoreNote
from compiler.passes.strings import AssignStrings
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.sim.verify import Verifier
from compiler.passes.base import PassContext, run_pass

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "double_stop.musicxml"
NEED = 0.9  # the issue: both strings sound for at least 90 % of the note


@pytest.fixture(scope="module")
def rig():
    return load_rig(default_target())


@pytest.fixture(scope="module")
def compiled():
    return compile_score(FIXTURE, CompileOptions(chords="double"))


@pytest.fixture(scope="module")
def verified(compiled, rig):
    return Verifier(rig.raw, str(rig.path)).verify(compiled.script, "double_stop.script")


def _note(pitch: str, dur: int, typ: str, chord: bool = False) -> str:
    step, octave = pitch[0], pitch[-1]
    alter = {"#": 1, "b": -1}.get(pitch[1], 0) if len(pitch) == 3 else 0
    return (f"<note>{'<chord/>' if chord else ''}<pitch><step>{step}</step>"
            f"{f'<alter>{alter}</alter>' if alter else ''}<octave>{octave}</octave></pitch>"
            f"<duration>{dur}</duration><voice>1</voice><type>{typ}</type></note>")


def _chord(*pitches: str, dur: int = 4, typ: str = "quarter") -> str:
    return "".join(_note(p, dur, typ, chord=i > 0) for i, p in enumerate(pitches))


def _xml(tmp_path: Path, *measures: str) -> Path:
    """A one-part MusicXML file at the default 120 quarter notes a minute (a quarter: 0.5 s), 4/4."""
    attrs = ("<attributes><divisions>4</divisions><time><beats>4</beats><beat-type>4</beat-type></time>"
             "<clef><sign>F</sign><line>4</line></clef></attributes>")
    body = "".join(f'<measure number="{k}">{attrs if k == 1 else ""}{m}</measure>' for k, m in enumerate(measures, 1))
    path = tmp_path / "chords.musicxml"
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<score-partwise version="4.0"><part-list>'
                    '<score-part id="P1"><part-name>Violoncello</part-name></score-part></part-list>'
                    f'<part id="P1">{body}</part></score-partwise>\n')
    return path


def _strings(score, rig):
    perf = run_pass(AssignStrings(), score, PassContext(rig, "default"), [], verify=False)
    perf.verify(Stage.STRINGS)
    return [(pn.string, pn.double_stop) for pn in perf.notes]


# -- the fixture, compiled and verified ----------------------------------------------------------------

def test_the_fixture_compiles_and_its_double_stops_sound_on_both_strings(compiled, verified):
    perf = compiled.performance
    assert [(pn.string, pn.double_stop) for pn in perf.notes] == [
        (String.D, None), (String.A, String.D), (String.D, String.G), (String.D, String.G), (String.A, None)]
    assert verified.ok, [f.line("double_stop.script") for f in verified.failures]
    results = {r["index"]: r for r in verified.report["note_results"]}
    for index, pair in ((1, ["A", "D"]), (2, ["D", "G"]), (3, ["D", "G"])):
        r = results[index]
        assert r["strings"] == pair
        # both strings together, no third: the note's fraction; and each string's own
        assert r["sounding_fraction"] >= NEED, r
        assert set(r["string_sounding_fractions"]) == set(pair)
        assert min(r["string_sounding_fractions"].values()) >= NEED, r
    # a single note reports its one string the same way
    assert results[4]["strings"] == ["A"] and list(results[4]["string_sounding_fractions"]) == ["A"]


def test_the_double_stop_is_drawn_at_the_pairs_inclination_with_the_force_shared(compiled, rig):
    """Every stroke move of a double stop ends on a pose of BowPlan.double_stop_transforms: both strings
    pressed, inside their force windows, averaging the note's planned force (its Playing, from the
    dynamics pass), rolled about 10 deg from seated."""
    from compiler.bow_plan import BowPlan
    from compiler.ir.motion import Move
    from compiler.kinematics.pose import pose_to_matrix

    plan = BowPlan.from_rig(rig)
    moves = [i for i in compiled.motion.instrs if isinstance(i, Move) and i.label.startswith("note 1 stroke")]
    assert moves
    T = pose_to_matrix(np.array([m.pose_target for m in moves]))
    st = plan.bow.state(T)
    f = plan.contact.contact(st, plan.bow.hair_length_m).force_n
    a, d = String.A.order, String.D.order
    assert np.all(f[:, [a, d]] > 0.0) and np.all(plan.contact.in_window(f)[:, [a, d]])
    assert np.all(f[:, [String.G.order, String.C.order]] == 0.0)
    note = compiled.performance.notes[1]
    assert np.allclose(f[:, [a, d]].mean(axis=1), note.playing.force_n, rtol=0.02)
    seated_incl = plan.coordinates(String.A, np.linspace(0, 1, 5)).inclination_deg
    assert np.all(np.abs(st.inclination_deg[:, a]) > np.abs(seated_incl).max() + 5.0)


def test_the_script_note_table_names_the_second_string(compiled):
    rows = [line.split(":", 1)[1].split() for line in compiled.script.splitlines() if line.strip().startswith("# note:")]
    assert [r[3] for r in rows] == ["D", "A", "D", "D", "A"]
    assert {len(r) for r in rows} <= {16, 17}  # contract.NOTE_COLUMNS; the 17th in double stops' rows only
    assert [r[16] if len(r) > 16 else None for r in rows] == [None, "D", "G", "G", None]


# -- the frontends --------------------------------------------------------------------------------------

def test_a_two_note_chord_on_adjacent_strings_is_one_double_stop_note(tmp_path, rig):
    path = _xml(tmp_path, _note("D3", 4, "quarter") + _chord("D3", "A3") + _chord("G2", "D3") + _chord("C2", "G2"))
    score, _ = read_musicxml(path, chords="double")
    assert [(n.pitch, n.double_stop_pitch) for n in score.notes] == [(50, None), (57, 50), (50, 43), (43, 36)]
    assert [n.onset_s for n in score.notes] == [0.0, 0.5, 1.0, 1.5]
    assert _strings(score, rig)[1:] == [(String.A, String.D), (String.D, String.G), (String.G, String.C)]


def test_a_three_note_chord_is_broken_lower_pair_then_upper_pair(tmp_path, rig):
    path = _xml(tmp_path, _note("D3", 4, "quarter") + _chord("G2", "D3", "A3", dur=8, typ="half"))
    score, _ = read_musicxml(path, chords="double")
    first, second = score.notes[1:]
    # the chord lasts 1 s: the lower pair min(0.12 s, 1/3 of it), then the upper pair held for the rest
    assert (first.pitch, first.double_stop_pitch) == (50, 43) and (second.pitch, second.double_stop_pitch) == (57, 50)
    assert first.onset_s == pytest.approx(0.5) and first.duration_s == pytest.approx(BROKEN_FIRST_MAX_S)
    assert second.onset_s == pytest.approx(0.5 + BROKEN_FIRST_MAX_S) and second.end_s == pytest.approx(1.5)
    assert (first.bar, first.beat) == (second.bar, second.beat)  # the chord's place, named in any error
    assert first.slur is not None and first.slur == second.slur  # one bow
    assert _strings(score, rig)[1:] == [(String.D, String.G), (String.A, String.D)]


def test_a_short_four_note_chord_takes_a_third_for_its_lower_pair(tmp_path, rig):
    path = _xml(tmp_path, _chord("C2", "G2", "D3", "A3", dur=2, typ="eighth"))  # 0.25 s
    score, _ = read_musicxml(path, chords="double")
    assert [(n.pitch, n.double_stop_pitch) for n in score.notes] == [(43, 36), (57, 50)]
    assert score.notes[0].duration_s == pytest.approx(0.25 / 3) and score.notes[1].end_s == pytest.approx(0.25)
    assert _strings(score, rig) == [(String.G, String.C), (String.A, String.D)]


def test_a_two_note_chord_on_strings_apart_is_broken_lowest_then_top_held(tmp_path, rig):
    path = _xml(tmp_path, _chord("G2", "A3", dur=8, typ="half"))  # G and A: D lies between
    score, _ = read_musicxml(path, chords="double")
    assert [(n.pitch, n.double_stop_pitch) for n in score.notes] == [(43, None), (57, None)]
    assert score.notes[0].duration_s == pytest.approx(BROKEN_FIRST_MAX_S)
    assert score.notes[1].onset_s == pytest.approx(BROKEN_FIRST_MAX_S) and score.notes[1].end_s == pytest.approx(1.0)
    assert _strings(score, rig) == [(String.G, None), (String.A, None)]


def test_chords_top_is_unchanged(tmp_path):
    path = _xml(tmp_path, _note("D3", 4, "quarter") + _chord("G2", "D3", "A3"))
    score, diags = read_musicxml(path, chords="top")
    assert [(n.pitch, n.double_stop_pitch, n.onset_s, n.duration_s) for n in score.notes] == [
        (50, None, 0.0, 0.5), (57, None, 0.5, 0.5)]
    assert [d.code for d in diags] == ["chord-reduced"]


def test_midi_notes_starting_together_are_a_double_stop_or_a_broken_chord(tmp_path, rig):
    path = tmp_path / "chords.mid"
    # at 120 bpm: D3 alone, then D3+A3 (a beat), then G2+D3+A3 (two beats)
    notes = ((0, 1, 50), (1, 1, 50), (1, 1, 57), (2, 2, 43), (2, 2, 50), (2, 2, 57))
    build_midi([Track("Cello", notes)]).save(str(path))
    score, _ = read_midi(path, chords="double")
    assert [(n.pitch, n.double_stop_pitch) for n in score.notes] == [(50, None), (57, 50), (50, 43), (57, 50)]
    assert [round(n.onset_s, 6) for n in score.notes] == [0.0, 0.5, 1.0, round(1.0 + BROKEN_FIRST_MAX_S, 6)]
    assert score.notes[3].end_s == pytest.approx(2.0)
    assert score.notes[2].slur is not None and score.notes[2].slur == score.notes[3].slur
    assert _strings(score, rig) == [(String.D, None), (String.A, String.D), (String.D, String.G), (String.A, String.D)]
    top, _ = read_midi(path, chords="top")
    assert [n.pitch for n in top.notes] == [50, 57, 57]


# -- bad chords -----------------------------------------------------------------------------------------



def test_two_notes_on_one_string_are_the_one_line_error_naming_the_measure(tmp_path, capsys):
    path = _xml(tmp_path, _note("D3", 16, "whole"), _note("D3", 4, "quarter") + _chord("D3", "E3"))
    assert refused(capsys, tmp_path, path, "--chords", "double") == (
        f"cellocc: error: {path}:bar 2 beat 2: chord D3, E3: D3 and E3 both fall on the D string (first position), "
        "and one string sounds one note; rewrite the chord, or use --chords top or --chords bottom to keep one note")


def test_a_midi_chord_on_one_string_names_its_bar(tmp_path, capsys):
    path = tmp_path / "bad.mid"
    build_midi([Track("Cello", ((0, 4, 50), (5, 1, 57), (5, 1, 60)))]).save(str(path))
    err = refused(capsys, tmp_path, path, "--chords", "double")
    assert err.startswith(f"cellocc: error: {path}:bar 2 beat 2") and "A3 and C4 both fall on the A string" in err


def test_without_a_policy_the_chord_error_offers_double(tmp_path, capsys):
    path = _xml(tmp_path, _chord("D3", "A3"))
    err = refused(capsys, tmp_path, path)
    assert "--chords double" in err and "--chords top" in err and f"{path}:bar 1 " in err


def test_the_strings_pass_refuses_a_double_stop_on_strings_apart(rig):
    note = ScoreNote(index=0, pitch=57, velocity=80, onset_s=0.0, duration_s=1.0, onset_beats=0.0, duration_beats=2.0,
                     bar=3, beat=1.0, double_stop_pitch=43)
    score = Score("x.musicxml", "0" * 64, "", 1, "", (note,))
    with pytest.raises(ScoreError, match="G2\\+A3 on the G and A strings, which are not adjacent") as exc:
        run_pass(AssignStrings(), score, PassContext(rig, "default"), [], verify=False)
    assert exc.value.where.bar == 3


def test_the_cli_compiles_the_fixture_with_chords_double(tmp_path):
    out, report = tmp_path / "ds.script", tmp_path / "report.json"
    assert main([str(FIXTURE), "-o", str(out), "--chords", "double", "--report", str(report)]) == 0
    assert json.loads(report.read_text())["notes"] == 5


def test_broken_chords_compile_and_verify_with_each_part_on_its_strings(tmp_path, rig):
    """The broken parts are crossings apart (lifted until rolls exist: the upper pair starts late, planned
    so), including the one between two double stops on one string (D+G -> A+D keeps neither; G+D -> D
    alone keeps D)."""
    path = _xml(tmp_path, _note("D3", 8, "half") + _chord("G2", "D3", "A3", dur=8, typ="half"),
                _chord("C2", "G2", "D3", "A3", dur=16, typ="whole"))
    result = compile_score(path, CompileOptions(chords="double"))
    verified = Verifier(rig.raw, str(rig.path)).verify(result.script, "broken.script")
    assert verified.ok, [f.line("broken.script") for f in verified.failures]
    assert [r["strings"] for r in verified.report["note_results"]] == [
        ["D"], ["D", "G"], ["A", "D"], ["G", "C"], ["A", "D"]]
    assert all(min(r["string_sounding_fractions"].values()) > 0.2 for r in verified.report["note_results"])


def test_a_crossing_between_double_stops_is_judged_with_both_partners_meant_to_be_touched(rig):
    """The planner's clearance of A+D -> D+G: clear with the partners named; the same path judged as if
    only A and D were the strings it leaves and lands on fails (the partner G, pressed at the landing,
    would be another string touched)."""
    from compiler.ir.performance import Transition, TransitionKind
    from compiler.planning import CLEARANCE_SAMPLES, MIN_CLEARANCE_M, Planner, path_clearance
    from compiler.ir.motion import MoveKind
    from compiler.kinematics.pose import interpolate_pose, pose_to_matrix

    pl = Planner(rig, "default")
    tr = Transition(TransitionKind.CROSSING, String.A, String.D, 0.39, 0.39, 2,
                    from_double_stop=String.D, to_double_stop=String.G)
    plan = pl.transition(tr)
    assert plan.min_clearance_m >= MIN_CLEARANCE_M
    q, frames = pl.q_from(tr), []
    pose = pl.model.fk(q)
    u = np.linspace(0.0, 1.0, CLEARANCE_SAMPLES)
    for sg in plan.segments:
        if sg.kind is MoveKind.MOVEL:
            frames.append(pose_to_matrix(interpolate_pose(pose, sg.pose_target, u)))
        else:
            frames.append(pl.model.fk_batch(q + np.outer(u, sg.q_target_rad - q)))
        q, pose = sg.q_target_rad, pl.model.fk(sg.q_target_rad)
    T = np.concatenate(frames)
    dist = pl.geometry.hair_string_distances(T)[None]
    reseat = (len(plan.segments) - 1) * CLEARANCE_SAMPLES

    def judged(p_from, p_to):
        return float(path_clearance(pl.bow_plan, dist, lambda rows, idx: T[idx], np.array([String.A.order]),
                                    np.array([String.D.order]), reseat, p_from, p_to)[0])

    assert judged(np.array([String.D.order]), np.array([String.G.order])) >= MIN_CLEARANCE_M
    assert judged(None, None) < MIN_CLEARANCE_M
