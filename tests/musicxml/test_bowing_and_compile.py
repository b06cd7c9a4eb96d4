"""The bowing pass honours the score's marks and slurs; the shipped example compiles end to end; MIDI
velocities map to dynamic levels; music21 is imported only to read MusicXML."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from xmlfix import items, note

from compiler.driver import CompileOptions, compile_score
from compiler.frontend.bowings import parse_bowings
from compiler.frontend.midi import read_midi
from compiler.frontend.midi_build import Track, build_midi
from compiler.frontend.musicxml import read_musicxml
from compiler.ir.common import Bow, BowMark
from compiler.ir.dump import dump_performance
from compiler.ir.performance import Stage
from compiler.ir.score import VELOCITY_LEVELS, Dynamic, dynamic_of_velocity
from compiler.passes.bowing import AssignBowing
from compiler.passes.stroke_sizing import SizeStrokes, stroke_fraction
from compiler.passes.strings import AssignStrings
from compiler.passes.base import PassContext, run_pass

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scores" / "twinkle_bowed.musicxml"
UP, DOWN = "<technical><up-bow/></technical>", "<technical><down-bow/></technical>"


def bowed(score, rig, bowings=None):
    """Bowed with plain alternation where nothing is marked (the bowing search: tests/bowsearch)."""
    rig = replace(rig, bowing=replace(rig.bowing, unmarked="alternate"))
    diags = []
    perf = run_pass(AssignStrings(), score, PassContext(rig, "default"), diags, verify=False)
    perf = run_pass(AssignBowing(parse_bowings(bowings) if bowings else None), perf, PassContext(rig), diags, verify=False)
    perf.verify(Stage.BOWING)
    sized = run_pass(SizeStrokes(), perf, PassContext(rig), diags, verify=False)
    sized.verify(Stage.STROKES)
    return perf, sized, diags


def test_marks_are_honoured_and_unmarked_notes_alternate(xml, shipped_rig):
    score, _ = read_musicxml(xml([[note("D3", notations=UP), note("D3", notations=UP), note("D3"), note("D3")]]))
    perf, sized, _ = bowed(score, shipped_rig)
    assert [pn.bow_mark for pn in perf.notes] == [BowMark.UP, BowMark.UP, BowMark.ALTERNATE, BowMark.ALTERNATE]
    assert [pn.bow_explicit for pn in perf.notes] == [True, True, False, False]
    assert [pn.strokes[0].bow for pn in sized.notes] == [Bow.UP, Bow.UP, Bow.DOWN, Bow.UP]


def test_a_slur_is_one_bow_sized_for_the_whole_slur(xml, shipped_rig):
    m1 = [note("D3", notations='<slur type="start"/>'), note("D3"), note("A3"),
          note("A3", notations='<slur type="stop"/>')]
    score, _ = read_musicxml(xml([m1, items("D3 q, D3 q, D3 h")]))
    perf, sized, _ = bowed(score, shipped_rig)
    assert [pn.bow_mark for pn in perf.notes[:4]] == [BowMark.ALTERNATE] + [BowMark.SLURRED] * 3
    slur = sized.notes[:4]
    assert {st.bow for pn in slur for st in pn.strokes} == {Bow.DOWN}  # no bow change inside the slur
    assert all(len(pn.strokes) == 1 for pn in slur)
    for a, b in zip(slur, slur[1:]):
        assert b.u_start == a.u_end  # one continuous stroke
    # the whole slur (2 s at 120 bpm) gets the bow of one 2 s stroke, shared by its notes
    line = shipped_rig.line(sized.notes[0].string).length_m  # D and A lines differ little; sizes use each
    whole = stroke_fraction(2.0, 2.0, line, "default", shipped_rig.bowing.min_bow_speed_m_s,
                            shipped_rig.bowing.max_bow_accel_m_s2)
    assert sum(pn.u_end - pn.u_start for pn in slur) == pytest.approx(whole, abs=0.01)
    assert sized.notes[4].strokes[0].bow is Bow.UP  # alternation resumes after the slur
    dump = dump_performance(perf)
    assert ("  note 0 D3 on D mark=alternate why=alternate slur=0\n"
            "  note 1 D3 on D mark=slurred fixed why=slur slur=0\n") in dump


def test_a_slur_starts_with_its_written_mark_and_a_mark_inside_it_is_not_followed(xml, shipped_rig):
    m1 = [note("D3", notations=f'{UP}<slur type="start"/>'), note("D3", notations=DOWN),
          note("D3", notations='<slur type="stop"/>'), note("D3")]
    score, _ = read_musicxml(xml([m1]))
    perf, sized, diags = bowed(score, shipped_rig)
    assert [pn.strokes[0].bow for pn in sized.notes] == [Bow.UP, Bow.UP, Bow.UP, Bow.DOWN]
    (d,) = [d for d in diags if d.code == "mark-in-slur"]
    assert d.where.note == 1


def test_a_bowings_file_still_wins_and_splits_a_slur(xml, shipped_rig):
    m1 = [note("D3", notations='<slur type="start"/>'), note("D3"), note("D3", notations='<slur type="stop"/>'),
          note("D3")]
    score, _ = read_musicxml(xml([m1]))
    perf, sized, diags = bowed(score, shipped_rig, bowings="d u - -")
    assert [pn.strokes[0].bow for pn in sized.notes] == [Bow.DOWN, Bow.UP, Bow.UP, Bow.DOWN]
    assert [d.code for d in diags if d.code == "slur-split"] == ["slur-split"]


def test_the_shipped_example_compiles_end_to_end_and_its_dynamics_reach_the_score_ir(tmp_path):
    out, report = tmp_path / "x.script", tmp_path / "x.json"
    run = subprocess.run([sys.executable, "-m", "compiler.cli", str(EXAMPLE), "-o", str(out), "--report",
                          str(report), "-q"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert out.read_text().startswith("def ") and json.loads(report.read_text())["notes"] == 28
    result = compile_score(EXAMPLE, CompileOptions(dump_ir_after="bowing"))
    notes = result.performance.score.notes
    assert [n.dynamic for n in notes[:8]] == [Dynamic.P] * 7 + [Dynamic.MF]
    assert {n.dynamic for n in notes} == {Dynamic.P, Dynamic.MF, Dynamic.F}
    rising = [n.hairpin for n in notes if n.hairpin is not None]
    assert len(rising) == 4 and all(h.end_level > h.start_level for h in rising)
    assert [n.bow for n in notes[:4]] == [Bow.DOWN, Bow.UP, Bow.DOWN, Bow.UP]
    assert notes[-1].fermata and notes[-1].duration_s == pytest.approx(2 * 1.25)
    ((name, text),) = result.dumps
    assert name == "bowing" and "mark=slurred fixed why=slur slur=0" in text
    for pn in result.performance.notes:  # the written marks survive sizing and timing
        if pn.note.bow is not None:
            assert pn.strokes[0].bow is pn.note.bow, pn.note.index


def test_midi_velocity_maps_to_a_dynamic_level_through_the_table(tmp_path):
    assert [d.value for d, _ in VELOCITY_LEVELS] == ["ppp", "pp", "p", "mp", "mf", "f", "ff", "fff"]
    assert all(dynamic_of_velocity(v) is d for d, v in VELOCITY_LEVELS)  # each level's velocity reads back
    assert (dynamic_of_velocity(110), dynamic_of_velocity(30)) == (Dynamic.FF, Dynamic.PP)
    # the boundaries halfway between the table's velocities (ties to the softer)
    assert [dynamic_of_velocity(v).value for v in (1, 24, 25, 41, 42, 56, 57, 72, 73, 88, 89, 104, 105, 119,
                                                  120, 127)] == [
        "ppp", "ppp", "pp", "pp", "p", "p", "mp", "mp", "mf", "mf", "f", "f", "ff", "ff", "fff", "fff"]
    path = tmp_path / "v.mid"
    build_midi([Track("c", ((0, 1, 50, 30), (1, 1, 50, 110), (2, 1, 57, 80)))]).save(str(path))
    score, _ = read_midi(path)
    assert [n.dynamic for n in score.notes] == [Dynamic.PP, Dynamic.FF, Dynamic.MF]


def _modules_after(code: str) -> set[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_music21_is_imported_only_to_read_musicxml():
    midi = _modules_after("from compiler.driver import compile_score\n"
                          "from compiler.frontend.score_file import read_score\n"
                          "read_score('scores/twinkle.mid')")
    assert "compiler.frontend.musicxml" in midi and "music21" not in midi
    xml = _modules_after("from compiler.frontend.score_file import read_score\n"
                         "read_score('scores/twinkle_bowed.musicxml')")
    assert "music21" in xml  # the probe sees it when it is loaded


def test_the_bow_left_is_judged_for_the_whole_slur_at_its_first_note(xml, shipped_rig):
    # a 1 s down-bow leaves 3/4 of the bow for a down-bow and 1/4 for an up-bow; the 2 s slur after it needs
    # about 3/4: its first note alone would fit the up-bow, the whole slur does not, so the slur is flipped whole
    m2 = [note("D3", notations='<slur type="start"/>'), note("D3"), note("D3"),
          note("D3", notations='<slur type="stop"/>')]
    score, _ = read_musicxml(xml([items("D3 h, r h"), m2]))
    _, sized, diags = bowed(score, shipped_rig)
    assert [pn.strokes[0].bow for pn in sized.notes] == [Bow.DOWN] * 5
    # the slur's 3/4 of the bow from u = 1/4: it ends at the tip (the last note finishes there, within a rounding)
    assert [pn.strokes[0].case.value for pn in sized.notes[1:]] == ["flip", "normal", "normal", "finish"]
    assert [d.message for d in diags if d.code == "bow-flipped"] == [
        "up-bow has 118 mm left of the 353 mm needed: played down-bow"]  # the whole slur's 353 mm, not a note's
    assert sized.notes[-1].u_end == 1.0


def test_the_examples_ir_after_the_frontend_and_after_bowing_matches_its_golden_files(monkeypatch):
    import golden_ir

    monkeypatch.chdir(ROOT)
    for name, text in golden_ir.dumps().items():
        assert text == (golden_ir.GOLDEN / name).read_text(), f"{name}: run tests/musicxml/golden_ir.py, review the diff"
