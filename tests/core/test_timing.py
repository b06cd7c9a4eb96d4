"""The timing policy on the shipped scores and on a passage the arm cannot hold."""
from __future__ import annotations

import numpy as np
import pytest

from compiler.checks import check_motion
from compiler.driver import CompileOptions, compile_score
from compiler.errors import TimingError
from compiler.ir.motion import Move, MoveKind
from compiler.ir.performance import TransitionKind
from compiler.plans import CellKey
from compiler.planning import Planner, trapezoid_av
from compiler.resources import default_target
from compiler.rig import load_rig

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# On the refitted (contact-true) cello, lifted crossings take 0.34-0.52 s between adjacent strings, and the
# note before a crossing keeps enough time to *sound* 30 % of its length (timing.sounding_floor_s): LATE
# scores lose this many onsets at the written tempo (rolled crossings, issue #12, are what wins them back)
# and keep every onset at the tempo scale the compiler proposes.
# With the dynamics pass (mf: 0.15 m/s, each note at its own force and sounding point, crossings
# between them) etude_tempo, lightly_row and long_long_ago keep every onset, twinkle loses 1 (was 4).
LATE = {"etude_crossings": (1, 0.87), "minuet_g": (1, 0.96), "twinkle": (1, 0.99)}
ON_TIME = sorted(p for p in (ROOT / "scores").glob("*.mid") if p.stem not in LATE and p.stem != "etude_fast")
FAST = ROOT / "scores" / "etude_fast.mid"


@pytest.mark.parametrize("mid", ON_TIME, ids=[p.stem for p in ON_TIME])
def test_shipped_scores_keep_every_onset(mid):
    r = compile_score(mid, CompileOptions()).report
    assert r["late_notes"] == 0
    assert r["max_onset_error_s"] <= 0.001  # the 2 ms tick grid
    assert r["performance_duration_s"] == pytest.approx(r["score"]["duration_s"], abs=0.001)
    assert r["ik_branch_flips"] == 0


@pytest.mark.parametrize("stem", sorted(LATE))
def test_scores_with_a_late_note_name_it_and_play_on_time_at_the_proposed_tempo(stem):
    mid = ROOT / "scores" / f"{stem}.mid"
    late, scale = LATE[stem]
    r = compile_score(mid, CompileOptions()).report
    assert r["late_notes"] == late
    assert r["max_tempo_scale"] == pytest.approx(scale)
    assert any(d["code"] == "tempo" and f"--tempo-scale {scale:g}" in d["message"] for d in r["diagnostics"])
    held = compile_score(mid, CompileOptions(tempo_scale=scale)).report
    assert held["late_notes"] == 0 and held["max_onset_error_s"] <= 0.001


def test_crossings_are_within_15_percent_of_their_lower_bound():
    result = compile_score(ROOT / "scores" / "etude_crossings.mid", CompileOptions())
    crossings = [t for t in result.performance.transitions if t.kind is TransitionKind.CROSSING]
    assert len(crossings) == 33
    for t in crossings:
        assert t.lower_bound_s > 0
        assert t.span.duration_s <= 1.15 * t.lower_bound_s, (t, t.span.duration_s)
    # the smallest step of a C<->A crossing's leading joint alone takes longer than any adjacent one
    r = result.report
    assert r["crossing_time_s"]["adjacent_max"] < r["crossing_time_s"]["max"]


@pytest.fixture(scope="module")
def fast_report():
    return compile_score(FAST, CompileOptions()).report


def test_default_policy_says_which_tempo_holds_and_that_tempo_plays_on_time(fast_report):
    r = fast_report
    scale = r["max_tempo_scale"]
    assert r["late_notes"] > 0 and 0.1 <= scale < 1
    assert any(d["code"] == "tempo" and f"--tempo-scale {scale:g}" in d["message"] for d in r["diagnostics"])
    held = compile_score(FAST, CompileOptions(tempo_scale=scale)).report
    assert held["late_notes"] == 0 and held["max_onset_error_s"] <= 0.001
    assert held["score"]["duration_s"] == pytest.approx(r["score"]["duration_s"] / scale, rel=1e-6)
    # the proposal is the highest such scale to the hundredth
    faster = compile_score(FAST, CompileOptions(tempo_scale=scale + 0.01)).report
    assert faster["late_notes"] > 0


def test_fast_passage_is_refused_under_strict_with_a_tempo_that_works(fast_report):
    with pytest.raises(TimingError) as exc:
        compile_score(FAST, CompileOptions(timing="strict"))
    msg = exc.value.message
    assert "cannot start on time" in msg and "note 2 (bar 1 beat 2)" in msg
    assert f"--tempo-scale {fast_report['max_tempo_scale']:g}" in msg
    assert exc.value.where.note == 2


def test_the_profile_check_catches_a_too_short_move():
    result = compile_score(ROOT / "scores" / "twinkle.mid", CompileOptions())
    prog, perf = result.motion, result.performance
    rig = load_rig(default_target())
    planner = Planner(rig, "default")
    check_motion(prog, perf, planner, rig)  # as compiled: within the limits
    instrs = list(prog.instrs)
    i = next(k for k, m in enumerate(instrs) if isinstance(m, Move) and m.kind is MoveKind.MOVEJ
             and m.label == "crossing across")
    m = instrs[i]
    prev_q = next(x.q_target_rad for x in reversed(instrs[:i]) if isinstance(x, Move))
    ticks = int(m.duration_ticks * 0.7)
    a, v = trapezoid_av(float(np.max(np.abs(m.q_target_rad - prev_q))), ticks * 0.002, ticks * 0.002 / 3)
    instrs[i] = Move(m.kind, m.start_tick, ticks, m.q_target_rad, None, a, v, m.label)
    with pytest.raises(TimingError, match="exceeds the rig's limits"):
        check_motion(type(prog)(**{**{f: getattr(prog, f) for f in prog.__dataclass_fields__},
                                   "instrs": tuple(instrs)}), perf, planner, rig)


def test_near_singular_a_frog_is_measured_against_the_threshold():
    r = compile_score(ROOT / "scores" / "twinkle.mid", CompileOptions()).report
    manip = r["min_manipulability_m3"]
    assert manip["A"] < manip["D"]  # the A frog puts the elbow near full extension
    assert manip["A"] > r["manipulability_threshold_m3"] == 0.01


def test_paper_profile_lifts_by_delta_out_where_the_arm_reaches():
    paper = compile_score(ROOT / "scores" / "twinkle.mid", CompileOptions(profile="paper"))
    default = compile_score(ROOT / "scores" / "twinkle.mid", CompileOptions())
    clipped = [d for d in paper.diagnostics if d.code == "paper-lift-clipped"]
    assert clipped and "0.51 m lift is out of reach" in clipped[0].message
    # only where the program leaves or lands on a string (not where the sizing rounds looked)
    places = {f"from {s.value} at u={u:.2f}:" for t in paper.performance.transitions
              for s, u in ((t.from_string, t.u_from), (t.to_string, t.u_to))}
    assert all(any(p in d.message for p in places) for d in clipped)
    assert len({d.message for d in clipped}) == len(clipped)
    assert paper.report["crossing_time_s"]["median"] > 2 * default.report["crossing_time_s"]["median"]
    assert paper.report["late_notes"] > 0 and paper.report["max_tempo_scale"] < 1
    assert paper.report["profile"] == "paper" and "# profile: paper" in paper.script


def test_an_anchors_path_choice_is_close_to_a_fresh_search():
    """Transitions in one bucket of the bow take the path family and lift searched at its centre
    (ANCHOR_CELL): each is planned and checked exactly, and is within a few ms of what its own
    full search finds."""
    from compiler.ir.common import String
    from compiler.ir.performance import Transition
    from compiler.planning import ANCHOR_CELL, MIN_CLEARANCE_M

    rig = load_rig(default_target())
    pl = Planner(rig, "default")
    for a, b in ((String.A, String.D), (String.D, String.G), (String.G, String.C), (String.C, String.A)):
        for u in (0.30 - 0.49 * ANCHOR_CELL, 0.29, 0.30, 0.31, 0.30 + 0.49 * ANCHOR_CELL):
            tr = Transition(TransitionKind.CROSSING, a, b, u, u, 1)
            assert CellKey.of(tr) == CellKey.of(pl.anchor(tr)) and pl.anchor(tr).u_from == pytest.approx(0.30)
            planned = pl.transition(tr)
            fresh = pl._search(tr, pl.q_from(tr))[0]
            assert planned.min_clearance_m >= MIN_CLEARANCE_M
            assert planned.duration_s >= planned.lower_bound_s
            assert abs(planned.duration_s - fresh) <= 0.01, (a, b, u)


def test_every_crossing_is_within_15_percent_of_its_bound_anywhere_on_the_bow():
    """Between adjacent strings and C<->A, with the bow at eleven places, the planned crossing
    (with the TCP speed limit in its bound) is within 15 % of its path's lower bound and clear
    by 5 mm. Crossings that skip one string get 20 %: C->D at the tip crosses on a straight
    tool move, one trapezoid where TOPP-RA varies the speed along the path (1.157). On the refitted
    cello four plans lift first and cross on such straight tool moves, and are further from their
    bound (measured 1.21-1.34): they are named here, so that a fifth, or one of them mended, fails."""
    from compiler.ir.common import String
    from compiler.ir.performance import Transition
    from compiler.planning import MIN_CLEARANCE_M

    rig = load_rig(default_target())
    planner = Planner(rig, "default")
    worst, slow = {}, {}
    for a in String:
        for b in String:
            if a is b:
                continue
            gap = abs(a.order - b.order)
            for k in range(11):
                plan = planner.transition(Transition(TransitionKind.CROSSING, a, b, k / 10, k / 10, 1))
                assert plan.min_clearance_m >= MIN_CLEARANCE_M
                ratio = plan.duration_s / plan.lower_bound_s
                assert ratio >= 1.0
                if ratio > (1.20 if gap == 2 else 1.15):
                    slow[(a.value, b.value, k)] = ratio
                else:
                    worst[gap] = max(worst.get(gap, 0.0), ratio)
    assert set(slow) == {("A", "C", 10), ("C", "A", 10), ("D", "C", 8), ("C", "D", 8)}, slow
    assert max(slow.values()) <= 1.35
    assert worst[1] > 1.0 and worst[3] > 1.0  # the plans run at 95 % of the limits, never at the bound
