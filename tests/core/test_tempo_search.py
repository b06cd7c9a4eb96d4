"""The tempo search: the highest hundredth that holds, found without assuming monotone
feasibility, bounded, and honest about where it stopped; the local alternative; rests."""
from __future__ import annotations

from pathlib import Path

import pytest

import compiler.driver as driver
import compiler.tempo_search as tempo_search
from compiler.driver import CompileOptions, compile_score
from compiler.tempo_search import crossing_floors_s
from compiler.errors import TimingError
from compiler.ir.performance import TransitionKind
from compiler.planning import Planner
from compiler.resources import default_target
from compiler.rig import load_rig

ROOT = Path(__file__).resolve().parents[2]
FAST = ROOT / "scores" / "etude_fast.mid"
ETUDE_CROSSINGS = ROOT / "scores" / "etude_crossings.mid"


TWINKLE = ROOT / "scores" / "twinkle.mid"


@pytest.fixture(scope="module")
def twinkle_report():
    # one late note at the written tempo since the dynamics pass (tests/core/test_timing.py LATE)
    return compile_score(TWINKLE, CompileOptions()).report


def test_feasibility_is_not_monotone_and_the_search_finds_the_highest_hundredth_below():
    # etude_crossings holds at 0.84 (below its proposal at the written tempo, 0.87, tests/core/
    # test_timing.py LATE), yet has a late note at 0.83 and 0.82, and holds again at 0.81 (with
    # the dynamics pass; Lightly Row showed the same at 0.86 before it)
    assert compile_score(ETUDE_CROSSINGS, CompileOptions(tempo_scale=0.84)).report["late_notes"] == 0
    r = compile_score(ETUDE_CROSSINGS, CompileOptions(tempo_scale=0.83)).report
    assert r["late_notes"] == 1
    scale, search = r["max_tempo_scale"], r["tempo_search"]
    assert search["scale"] == scale and search["top"] == 0.82 and search["not_tried"] == []
    assert search["exact_replans"] <= tempo_search.MAX_TEMPO_REPLANS
    assert compile_score(ETUDE_CROSSINGS, CompileOptions(tempo_scale=scale)).report["late_notes"] == 0
    # every hundredth between the proposal and the requested scale is late in the compile it makes
    for k in range(round(scale * 100) + 1, 83):
        assert compile_score(ETUDE_CROSSINGS, CompileOptions(tempo_scale=k / 100)).report["late_notes"] > 0, k


def test_a_few_late_notes_are_offered_as_the_local_alternative(twinkle_report):
    msg = next(d["message"] for d in twinkle_report["diagnostics"] if d["code"] == "tempo")
    assert f"every onset holds at --tempo-scale {twinkle_report['max_tempo_scale']:g}" in msg
    assert "or keep this tempo and let note 23 (bar 7 beat 3) start" in msg
    with pytest.raises(TimingError) as exc:
        compile_score(TWINKLE, CompileOptions(timing="strict"))
    assert "or let note 23 (bar 7 beat 3) start" in exc.value.message and "(--timing recover)" in exc.value.message


def test_many_late_notes_get_no_local_alternative():
    r = compile_score(FAST, CompileOptions()).report
    msg = next(d["message"] for d in r["diagnostics"] if d["code"] == "tempo")
    assert r["late_notes"] > driver.LOCAL_LATE_NOTES and "keep this tempo" not in msg
    # the search starts below its proven ceiling and names the crossing that sets it
    search = r["tempo_search"]
    assert search["first"] < search["top"] and "cannot fit: it takes at least" in msg
    assert search["scale"] is not None and search["first"] >= search["scale"]


def test_the_crossing_floor_is_below_every_crossing_the_planner_makes():
    rig = load_rig(default_target())
    planner = Planner(rig, "default")
    for mid, scale in ((ROOT / "scores" / "etude_crossings.mid", 1.0), (FAST, 1.0), (FAST, 0.25)):
        perf = compile_score(mid, CompileOptions(tempo_scale=scale)).performance
        crossings = [t for t in perf.transitions if t.kind is TransitionKind.CROSSING]
        floors = crossing_floors_s(planner, {(t.from_string, t.to_string) for t in crossings})
        assert crossings and set(floors) == {(t.from_string, t.to_string) for t in crossings}
        for t in crossings:
            assert 0 < floors[(t.from_string, t.to_string)] <= t.span.duration_s, (mid.stem, t)


def test_a_search_out_of_rounds_and_re_plans_says_where_it_stopped(monkeypatch):
    monkeypatch.setattr(tempo_search, "MAX_SCAN_NOTE_ROUNDS", 0)
    monkeypatch.setattr(tempo_search, "MAX_TEMPO_REPLANS", 1)
    r = compile_score(FAST, CompileOptions()).report
    search = r["tempo_search"]
    msg = next(d["message"] for d in r["diagnostics"] if d["code"] == "tempo")
    assert search["estimates"] == 0 and search["exact_replans"] == 1 and search["not_tried"]
    assert "not tried: " in msg
    if search["scale"] is None:
        assert search["stopped"] and "no tempo scale from 0.99 down to" in msg
    else:  # the one exact round held: it is the compile at that scale
        assert compile_score(FAST, CompileOptions(tempo_scale=search["scale"])).report["late_notes"] == 0


def test_articulation_gaps_are_not_rests_at_any_tempo(midi):
    # 4 ms articulation gaps (4 ticks at 480 per beat, 120 bpm) and one written rest of a beat
    notes = [(i * 1.0, 0.992, 50) for i in range(4)] + [(5.0, 1.0, 50)]
    path = midi(notes)
    for scale in (1.0, 0.5, 0.3):
        assert compile_score(path, CompileOptions(tempo_scale=scale)).report["rests"] == 1, scale


def test_check_says_when_no_scale_was_found(monkeypatch, capsys):
    from compiler.cli import main

    monkeypatch.setattr(tempo_search, "MAX_SCAN_NOTE_ROUNDS", 0)
    monkeypatch.setattr(tempo_search, "MAX_TEMPO_REPLANS", 0)
    assert main(["check", str(FAST)]) == 0
    out = capsys.readouterr().out
    assert "tempo scale that holds every onset: none found" in out
