"""--motion legato end to end: one Trajectory per phrase, on the score's clock, verified; rolls in the
IR as zero-length transitions; the fallback to moves (and to lifts) named where the arm is too slow;
--motion moves unchanged."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from compiler import contract
from compiler.driver import CompileOptions, _plan, compile_score
from compiler.ir.motion import Mark, Trajectory
from compiler.ir.performance import TransitionKind
from compiler.legato.rolls import RollGeometry, roll_phase
from compiler.planning import Planner
from compiler.rig import load_rig
from compiler.sim.verify import Verifier

ROOT = Path(__file__).resolve().parents[2]
D3, A3 = 50, 57  # open strings
# Quarters at 120 bpm on D, a rest, two more: two phrases with bow changes.
SAME_STRING = [(0, 1, D3), (1, 1, D3), (2, 1, D3), (3, 1, D3), (5, 1, D3), (6, 2, D3)]
# D, D, A, A: an adjacent crossing inside a phrase.
CROSSING = [(0, 1, D3), (1, 1, D3), (2, 1, A3), (3, 1, A3)]


def _marks(prog):
    for ins in prog.instrs:
        yield from (ins.marks if isinstance(ins, Trajectory) else (ins,) if isinstance(ins, Mark) else ())


def test_a_legato_compile_plays_each_phrase_as_one_trajectory_on_the_score_clock_and_verifies(midi, rig):
    path = midi(SAME_STRING)
    res = compile_score(path, CompileOptions(motion="legato"))
    trajs = [i for i in res.motion.instrs if isinstance(i, Trajectory)]
    assert len(trajs) == 2  # the rest ends the first phrase
    assert res.report["motion"] == "legato" and res.report["trajectories"]["count"] == 2
    assert not [d for d in res.diagnostics if d.code == "legato-fallback"]
    # every note starts on its written onset's tick, its START mark inside a trajectory
    prog, period = res.motion, res.motion.period_s
    starts = {m.note_index: m.tick for m in _marks(prog) if m.event in contract.NOTE_START_CODES}
    for pn in res.performance.notes:
        assert starts[pn.note.index] == prog.program_start_tick + round(pn.note.onset_s / period)
    assert res.report["max_onset_error_s"] == 0.0 and res.report["late_notes"] == 0
    # no stop inside a phrase: the arm's speed along the first trajectory is zero only at its ends
    t = np.arange(1, trajs[0].duration_ticks) * period
    _, qd, _ = trajs[0].sample(t, period)
    assert np.linalg.norm(qd, axis=1).min() > 0.0
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    notes = out.report["note_results"]
    # the bow changes inside a phrase cost a few ms of sound, not a stop
    assert min(n["sounding_fraction"] for n in notes[1:4]) >= 0.9
    assert max(n["silent_before_s"] for n in notes[1:4]) <= 0.02
    assert out.report["max_physical_onset_error_s"] <= 0.02


def test_a_roll_takes_no_time_on_the_score_clock_and_the_onset_holds(midi, loose_rig):
    path = midi(CROSSING)
    rig = load_rig(loose_rig)
    pl = Planner(rig, "default")
    _, perf = _plan(path, CompileOptions(motion="legato"), rig, None, pl, [], lambda *a: None)
    rolls = [t for t in perf.transitions if t.kind is TransitionKind.ROLL]
    assert len(rolls) == 1 and not perf.lifts
    roll = rolls[0]
    before, after = perf.notes[1], perf.notes[2]
    assert roll.span.duration_s == 0.0 and roll.span.start_s == after.note.onset_s == after.sounding.start_s
    assert before.sounding.end_s == before.note.end_s  # the note before keeps its whole length
    # the next note starts where the double stop lands, not at the same bow fraction
    geo = RollGeometry(pl.bow_plan)
    assert after.u_start == geo.landing_place(roll.from_string, roll.to_string, before.u_end) != before.u_end
    # the double stop lies within the rig's tolerance either side of the onset
    lo, hi = geo.band(roll.from_string, roll.to_string, roll.u_from)
    tol = rig.crossing.double_stop_tolerance_s
    assert tol == 0.05
    assert roll_phase(roll.roll, np.array([-tol]))[0] <= lo + 1e-12
    assert roll_phase(roll.roll, np.array([tol]))[0] >= hi - 1e-12
    assert roll.roll.lead_s <= 0.45 * before.sounding.duration_s and roll.roll.trail_s <= 0.45 * after.sounding.duration_s


def test_moves_and_lifts_choose_no_roll(midi, rig):
    pl = Planner(rig, "default")
    for opts in (CompileOptions(), CompileOptions(motion="moves"), CompileOptions(motion="legato", crossings="lift"),
                 CompileOptions(motion="legato", profile="paper")):
        _, perf = _plan(midi(CROSSING), opts, rig, None, pl, [], lambda *a: None)
        assert [t.kind for t in perf.transitions] == [TransitionKind.CROSSING], opts


def test_a_roll_too_fast_for_the_joint_speeds_is_lifted_and_named(midi, rig):
    """On the shipped rig the double-stop band (both strings pressed) spans about 0.3-0.45 of the roll's
    phase either side of the double stop, and the tolerance is 10 ms: the joints would have to turn
    several times faster than their limits. The roll is lifted instead, and the diagnostic says so."""
    assert rig.crossing.double_stop_tolerance_s == 0.010  # the default: the shipped rig sets none
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato"))
    named = [d for d in res.diagnostics if d.code == "legato-fallback" and "roll to" in d.message]
    assert len(named) == 1 and named[0].where.note == 2
    assert "lifted instead" in named[0].message and "rad/s (max 3.14159)" in named[0].message
    assert [t.kind for t in res.performance.transitions] == [TransitionKind.CROSSING]
    assert res.report["rolls"] == 0
    # the phrases either side: a trajectory each, or moves where one is over a limit (named)
    moved = [d for d in res.diagnostics if d.code == "legato-fallback" and "played with moves" in d.message]
    assert sum(isinstance(i, Trajectory) for i in res.motion.instrs) + len(moved) == 2


def test_a_roll_whose_trajectory_passes_the_limits_is_lifted_and_named(midi, loose_rig):
    """At a 50 ms tolerance the roll passes the speed screen, but its trajectory does not: the roll's
    path turns a corner at the double stop (compiler.roll: the inclination alone moves before it,
    all the coordinates after), so the joint speeds jump there. Lowering refuses it, the driver
    plans again with that roll lifted, and names it."""
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato", target=str(loose_rig)))
    named = [d for d in res.diagnostics if d.code == "legato-fallback" and "roll to" in d.message]
    assert len(named) == 1 and named[0].where.note == 2
    assert "lifted instead" in named[0].message and "of the rig's limit" in named[0].message
    assert [t.kind for t in res.performance.transitions] == [TransitionKind.CROSSING]


def test_a_phrase_too_fast_for_a_trajectory_is_played_with_moves_and_named(midi, slow_rig):
    """Quarters on one string at 120 bpm, on an arm whose joints accelerate at most 4 rad/s^2: the
    bow changes of the continuous motion need more; the moves (which stop at each) fit."""
    notes = [(i, 1, D3) for i in range(8)]
    res = compile_score(midi(notes), CompileOptions(motion="legato", target=str(slow_rig)))
    named = [d for d in res.diagnostics if d.code == "legato-fallback"]
    assert len(named) == 1 and "notes 0-7 played with moves" in named[0].message
    assert "of the rig's limit" in named[0].message
    assert not [i for i in res.motion.instrs if isinstance(i, Trajectory)]


def test_motion_moves_is_the_default_and_writes_the_golden_script():
    golden = (ROOT / "tests/golden/twinkle.script").read_text()
    default = compile_score(ROOT / "scores/twinkle.mid", CompileOptions()).script
    moves = compile_score(ROOT / "scores/twinkle.mid", CompileOptions(motion="moves", crossings="roll")).script
    assert default == moves == golden
    assert "cellocc_spline" not in default
