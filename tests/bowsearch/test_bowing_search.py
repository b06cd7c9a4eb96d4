"""The bowing search (compiler/bowing_search.py) where nothing is marked: down-bows on strong beats, an
up-bow on a pickup, marks kept, slurs one bow, no more retakes than plain alternation, deterministic."""
from __future__ import annotations

from pathlib import Path

import pytest

from xmlfix import note

from compiler.driver import CompileOptions, compile_score
from compiler.frontend.bowings import parse_bowings
from compiler.frontend.score_file import read_score
from compiler.ir.common import Bow, BowMark
from compiler.ir.dump import dump_performance
from compiler.ir.performance import BowReason, Stage
from compiler.passes.bowing import AssignBowing
from compiler.passes.stroke_sizing import SizeStrokes
from compiler.passes.strings import AssignStrings
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.passes.base import PassContext, run_pass

ROOT = Path(__file__).resolve().parents[2]
D, A, G, C = 50, 57, 43, 36
UP, DOWN = "<technical><up-bow/></technical>", "<technical><down-bow/></technical>"


def bowed(path, rig, bowings=None, profile="default"):
    """(the performance after bowing, after stroke sizing)."""
    score, _ = read_score(path, limits=rig.score_limits)
    diags: list = []
    perf = run_pass(AssignStrings(), score, PassContext(rig, profile), diags, verify=False)
    perf = run_pass(AssignBowing(parse_bowings(bowings) if bowings else None), perf, PassContext(rig), diags, verify=False)
    perf.verify(Stage.BOWING)
    sized = run_pass(SizeStrokes(), perf, PassContext(rig), diags, verify=False)
    sized.verify(Stage.STROKES)
    return perf, sized


def first_bows(perf):
    return [pn.strokes[0].bow for pn in perf.notes]


def on_beat(perf, beat):
    return [pn for pn in perf.notes if abs(pn.note.beat - beat) < 1e-9]


def xml_score(measures: list[str], time=(4, 4), pickup: list[str] | None = None) -> str:
    """A one-part file; `pickup` is an incomplete measure 0 (implicit) before measure 1."""
    attrs = (f"<attributes><divisions>4</divisions><time><beats>{time[0]}</beats><beat-type>{time[1]}</beat-type>"
             "</time><clef><sign>F</sign><line>4</line></clef></attributes>")
    ms = []
    if pickup is not None:
        ms.append(f'<measure number="0" implicit="yes">{attrs}{"".join(pickup)}</measure>')
    for k, m in enumerate(measures, start=1):
        ms.append(f'<measure number="{k}">{attrs if k == 1 and pickup is None else ""}{"".join(m)}</measure>')
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<score-partwise version="4.0"><part-list>'
            '<score-part id="P1"><part-name>Cello</part-name></score-part></part-list>'
            f'<part id="P1">{"".join(ms)}</part></score-partwise>\n')


def test_bars_of_4_4_quarters_start_each_bar_down_bow(midi, rig):
    path = midi([(k, 1, D if k % 2 else A) for k in range(16)], tempi=[(0, 90)])
    _, sized = bowed(path, rig)
    assert all(pn.strokes[0].bow is Bow.DOWN for pn in on_beat(sized, 1))
    assert all(pn.strokes[0].bow is Bow.DOWN for pn in on_beat(sized, 3))


def test_bars_of_3_4_quarters_start_down_where_alternation_does_not(midi, rig):
    path = midi([(k, 1, D) for k in range(12)], tempi=[(0, 90)], time_signatures=[(0, 3, 4)])
    perf, sized = bowed(path, rig)
    _, alternated = bowed(path, rig, profile="paper")
    downbeats = [pn.note.index for pn in on_beat(sized, 1)]
    assert len(downbeats) == 4
    assert all(first_bows(sized)[k] is Bow.DOWN for k in downbeats)
    # plain alternation puts every second bar's downbeat up
    assert [first_bows(alternated)[k] for k in downbeats] == [Bow.DOWN, Bow.UP, Bow.DOWN, Bow.UP]
    assert {perf.bow_reasons[k] for k in downbeats} == {BowReason.STRONG_BEAT}
    # the note before each later downbeat is an up-bow, the pickup into it
    assert all(first_bows(sized)[k - 1] is Bow.UP and perf.bow_reasons[k - 1] is BowReason.PICKUP
               for k in downbeats[1:])


def test_a_midi_anacrusis_is_an_up_bow(midi, rig):
    # one quarter on beat 4, then bars of 4/4: the first note is the pickup, started at the tip
    path = midi([(3 + k, 1, D) for k in range(9)], tempi=[(0, 90)])
    perf, sized = bowed(path, rig)
    assert perf.notes[0].note.beat == 4 and perf.notes[1].note.beat == 1
    assert first_bows(sized)[:2] == [Bow.UP, Bow.DOWN]
    assert perf.bow_reasons[0] is BowReason.PICKUP
    # it starts where it ends at the frog: the downbeat after it has the whole bow
    assert sized.notes[0].strokes[0].u_start > 0 and sized.notes[0].u_end == 0.0
    _, paper = bowed(path, rig, profile="paper")
    assert first_bows(paper)[:2] == [Bow.DOWN, Bow.UP]  # the paper's alternation, down first


def test_a_musicxml_pickup_measure_is_an_up_bow(xml, rig):
    path = xml(xml_score([[note("D3", "h"), note("A3", "h")], [note("D3", "w")]], pickup=[note("A3", "q")]))
    perf, sized = bowed(path, rig)
    assert [(pn.note.bar, pn.note.beat) for pn in perf.notes][:2] == [(0, 4), (1, 1)]
    assert first_bows(sized) == [Bow.UP, Bow.DOWN, Bow.UP, Bow.DOWN]
    assert perf.bow_reasons[0] is BowReason.PICKUP


def test_marks_are_kept_and_the_search_bows_around_them(xml, rig):
    # an up-bow marked on a downbeat, a down-bow on beat 4: kept, fixed; the rest searched
    m1 = [note("D3", notations=UP), note("D3"), note("D3"), note("D3", notations=DOWN)]
    path = xml(xml_score([m1, [note("D3")] * 4]))
    perf, sized = bowed(path, rig)
    assert [pn.bow_explicit for pn in perf.notes[:4]] == [True, False, False, True]
    assert perf.bow_reasons[0] is BowReason.MARK and perf.bow_reasons[3] is BowReason.MARK
    bows = first_bows(sized)
    assert bows[0] is Bow.UP and bows[3] is Bow.DOWN
    # bar 2 follows the marked down-bow: a hooked down-bow on its downbeat beats an up-bow there
    assert bows == [Bow.UP, Bow.DOWN, Bow.UP, Bow.DOWN, Bow.DOWN, Bow.UP, Bow.DOWN, Bow.UP]
    assert perf.bow_reasons[4] is BowReason.STRONG_BEAT
    r = compile_score(path, CompileOptions()).report["bowing"]
    assert r["marks"] == 2 and r["marks_kept"] == 2


def test_a_bowings_file_is_kept(midi, rig):
    path = midi([(k, 1, D) for k in range(8)], tempi=[(0, 90)])
    perf, sized = bowed(path, rig, bowings="u u - - - - - -")
    assert first_bows(sized)[:2] == [Bow.UP, Bow.UP]
    assert perf.bow_reasons[:2] == (BowReason.FILE, BowReason.FILE)
    assert first_bows(sized)[4] is Bow.DOWN  # bar 2's downbeat, searched


def test_a_slur_has_no_bow_change_inside_and_is_searched_as_one_bow(xml, rig):
    slur = [note("D3", notations='<slur type="start"/>'), note("D3"), note("A3"),
            note("A3", notations='<slur type="stop"/>')]
    # 3/4: a slurred bar of three then a bar starting with a three-note slur
    m1 = [note("D3", notations='<slur type="start"/>'), note("D3"), note("D3", notations='<slur type="stop"/>')]
    path = xml(xml_score([m1, slur[:2] + [note("A3", notations='<slur type="stop"/>')], [note("D3")] * 3],
                         time=(3, 4)))
    perf, sized = bowed(path, rig)
    for sid in {pn.note.slur for pn in sized.notes if pn.note.slur is not None}:
        inside = [pn for pn in sized.notes if pn.note.slur == sid]
        assert {st.bow for pn in inside for st in pn.strokes} == {inside[0].strokes[0].bow}
        assert all(b.u_start == a.u_end for a, b in zip(inside, inside[1:]))
        assert all(perf.bow_reasons[pn.note.index] is BowReason.SLUR for pn in inside[1:])
        assert all(pn.bow_mark is BowMark.SLURRED for pn in perf.notes if pn.note.slur == sid
                   and pn.note.index != inside[0].note.index)
    # each bar starts down: the slurred bars are one bow each, so they alternate down, up... and
    # the search hooks or retakes nothing it need not
    assert [pn.strokes[0].bow for pn in on_beat(sized, 1)][0] is Bow.DOWN


def test_a_long_forte_note_gets_bow_saved_for_it(midi, rig):
    # quick notes then two 2.4 s forte notes that want most of the bow
    notes = [(0, 1, D), (1, 1, D), (2, 1, D), (3, 0.5, D), (3.5, 0.5, D), (4, 4, D, 110), (8, 4, D, 110)]
    path = midi(notes, tempi=[(0, 100)])
    perf, sized = bowed(path, rig)
    _, paper = bowed(path, rig, profile="paper")
    cases = [st.case.value for pn in sized.notes for st in pn.strokes]
    paper_cases = [st.case.value for pn in paper.notes for st in pn.strokes]
    # alternation reaches the long note (bar 2's downbeat) with the bow near the frog on an up-bow:
    # stroke sizing flips it, two down-bows; the search plays the eighths up, up (budget, pickup)
    # and starts the long note at the frog, on a down-bow with the whole bow before it
    assert "flip" in paper_cases and paper.notes[5].strokes[0].bow is Bow.DOWN
    assert not {"reset", "flip"} & set(cases)
    assert first_bows(sized)[3:6] == [Bow.UP, Bow.UP, Bow.DOWN] and sized.notes[5].u_start == 0.0
    assert perf.bow_reasons[3:6] == (BowReason.BUDGET, BowReason.PICKUP, BowReason.STRONG_BEAT)


def test_the_dump_after_bowing_says_why(midi, rig_file):
    path = midi([(k, 1, D) for k in range(7)], tempi=[(0, 90)], time_signatures=[(0, 3, 4)])
    res = compile_score(path, CompileOptions(dump_ir_after="bowing", target=rig_file("search")))
    (name, text), = res.dumps
    lines = [ln for ln in text.splitlines() if ln.startswith("  note")]
    assert lines[0].endswith("mark=down why=strong-beat")
    assert "mark=up why=pickup" in lines[2] and "mark=down why=strong-beat" in lines[3]
    b = res.report["bowing"]
    assert b["unmarked"] == "search" and b["downbeats"] == 3 and b["down_on_downbeats"] == 3
    assert b["reasons"]["strong-beat"] == 3


def test_plain_alternation_stays_available_and_is_the_midi_default(midi, xml, rig_file):
    path = midi([(k, 1, D) for k in range(7)], tempi=[(0, 90)], time_signatures=[(0, 3, 4)])
    alternating = [Bow.DOWN, Bow.UP] * 3 + [Bow.DOWN]
    for opts in (CompileOptions(target=rig_file("alternate")), CompileOptions(profile="paper"), CompileOptions()):
        res = compile_score(path, opts)
        assert [pn.strokes[0].bow for pn in res.performance.notes] == alternating, opts
        assert res.report["bowing"]["unmarked"] == "alternate"
    assert load_rig(rig_file("alternate")).bowing.unmarked == "alternate"
    assert load_rig(default_target()).bowing.unmarked == "auto"
    # a MusicXML part is searched by default: its 3/4 bars each start down
    part = xml(xml_score([[note("D3")] * 3] * 3, time=(3, 4)))
    res = compile_score(part, CompileOptions())
    assert res.report["bowing"]["unmarked"] == "search"
    assert [pn.strokes[0].bow for pn in res.performance.notes][::3] == [Bow.DOWN] * 3


def test_the_search_is_deterministic(midi, rig):
    lengths = [0.5 + (k % 3) * 0.5 for k in range(60)]
    onsets = [sum(lengths[:k]) for k in range(60)]
    path = midi([(t, d, [D, A, G][k % 3]) for k, (t, d) in enumerate(zip(onsets, lengths))], tempi=[(0, 100)],
                time_signatures=[(0, 3, 4)])
    a = dump_performance(bowed(path, rig)[1])
    b = dump_performance(bowed(path, rig)[1])
    assert a == b


SHIPPED = sorted(p for p in (ROOT / "scores").iterdir() if p.suffix in (".mid", ".musicxml"))
TEMPO = {"etude_fast": 0.22}  # compiled at the tempo the compiler proposes for it (tests/golden/regenerate.py)
CHORDS = {"etude_open_strings": "double"}  # its double stops (tests/golden/regenerate.py)


def planned(path, rig):
    """The plan a compile makes (every pass up to timing), with the rig's bowing.unmarked."""
    from compiler import pipeline
    from compiler.planning import Planner
    opts = CompileOptions(tempo_scale=TEMPO.get(path.stem, 1.0), chords=CHORDS.get(path.stem, "error"))
    return pipeline.plan(path, opts, rig, None, Planner(rig, opts.profile), [], None)[1]


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_the_search_never_retakes_more_than_plain_alternation_on_the_shipped_scores(path, rig):
    from dataclasses import replace

    from compiler.bowing_search import summary
    alternating = replace(rig, bowing=replace(rig.bowing, unmarked="alternate"))
    searched, plain = summary(planned(path, rig), True), summary(planned(path, alternating), False)
    assert searched["retakes"] <= plain["retakes"], (searched, plain)
    assert searched["marks_kept"] == searched["marks"]
    DOWNBEATS[path.stem] = (searched["down_on_downbeats"], plain["down_on_downbeats"])


DOWNBEATS: dict[str, tuple[int, int]] = {}  # score -> downbeats bowed down (search, alternation)


def test_the_search_bows_more_downbeats_down_than_alternation_over_the_shipped_scores():
    if len(DOWNBEATS) < len(SHIPPED):
        pytest.skip("needs the retake test's measurements of every shipped score (run the module whole)")
    assert sum(s for s, _ in DOWNBEATS.values()) > sum(a for _, a in DOWNBEATS.values()), DOWNBEATS
