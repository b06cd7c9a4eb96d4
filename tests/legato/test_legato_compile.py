"""--motion legato end to end: one Trajectory per phrase, on the score's clock, verified; rolls in the
IR as zero-length transitions; the fallback to moves (and to lifts) named where the arm is too slow;
--motion moves unchanged."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compiler import contract
from compiler.driver import CompileOptions, compile_score
from compiler import pipeline
from compiler.ir.motion import Mark, Trajectory
from compiler.ir.performance import TransitionKind
from compiler.legato.rolls import RollGeometry, roll_phase, roll_room_s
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
    assert not [d for d in res.diagnostics if d.code == "legato-fallback"]  # no roll lifted, no phrase in moves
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
    _, perf = pipeline.plan(path, CompileOptions(motion="legato"), rig, None, pl, [], None)
    rolls = [t for t in perf.transitions if t.kind is TransitionKind.ROLL]
    assert len(rolls) == 1 and not perf.lifts
    roll = rolls[0]
    before, after = perf.notes[1], perf.notes[2]
    assert roll.span.duration_s == 0.0 and roll.span.start_s == after.note.onset_s == after.sounding.start_s
    assert before.sounding.end_s == before.note.end_s  # the note before keeps its whole length
    # the next note starts where the double stop lands, not at the same bow fraction
    geo = RollGeometry(pl.bow_plan, rig.crossing.crossing_force_n)
    sp = roll.from_contact[1]  # the double stop at the note's own sounding point (the dynamics pass's)
    assert after.u_start == geo.landing_place(roll.from_string, roll.to_string, before.u_end, sp) != before.u_end
    # the double stop lies within the rig's tolerance either side of the onset
    lo, hi = geo.band(roll.from_string, roll.to_string, roll.u_from, sp)
    tol = rig.crossing.double_stop_tolerance_s
    assert tol == 0.05
    assert roll_phase(roll.roll, np.array([-tol]))[0] <= lo + 1e-12
    assert roll_phase(roll.roll, np.array([tol]))[0] >= hi - 1e-12
    # the only roll: each half within the room of a note no other roll shares
    assert roll.roll.lead_s <= roll_room_s(before.sounding.duration_s, False)
    assert roll.roll.trail_s <= roll_room_s(after.sounding.duration_s, False)


def test_moves_and_lifts_choose_no_roll(midi, rig):
    pl = Planner(rig, "default")
    for opts in (CompileOptions(), CompileOptions(motion="moves"), CompileOptions(motion="legato", crossings="lift"),
                 CompileOptions(motion="legato", profile="paper")):
        _, perf = pipeline.plan(midi(CROSSING), opts, rig, None, pl, [], None)
        assert [t.kind for t in perf.transitions] == [TransitionKind.CROSSING], opts


def test_a_roll_on_the_shipped_rig_survives_and_verifies(midi, rig):
    """At the shipped 10 ms tolerance the bow lightens to crossing.crossing_force_n (0.3 N) at the
    double stop, which narrows the band where both strings are pressed enough for the joints'
    speed and acceleration limits; the roll is played, and verify hears the double stop as a
    short silence, not a wrong string."""
    assert rig.crossing.double_stop_tolerance_s == 0.010 and rig.crossing.crossing_force_n == 0.3
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato"))
    assert not [d for d in res.diagnostics if d.code == "legato-fallback"]  # no roll lifted, no phrase in moves
    assert [t.kind for t in res.performance.transitions] == [TransitionKind.ROLL] and res.report["rolls"] == 1
    assert sum(isinstance(i, Trajectory) for i in res.motion.instrs) == 1 and res.report["late_notes"] == 0
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    assert out.report["wrong_string_contact_s"] == 0.0
    notes = out.report["note_results"]
    # both strings pressed for at most the tolerance either side of the onset: silence, at most twice it
    assert 0.0 < notes[2]["silent_before_s"] <= 2 * rig.crossing.double_stop_tolerance_s + 1e-9
    assert min(n["sounding_fraction"] for n in notes) >= 0.9


def test_the_roll_crosses_the_double_stop_band_at_the_crossing_force_within_the_tolerance(midi, rig):
    from compiler.roll import double_stop_band

    pl = Planner(rig, "default")
    _, perf = pipeline.plan(midi(CROSSING), CompileOptions(motion="legato"), rig, None, pl, [], None)
    roll = next(t for t in perf.transitions if t.kind is TransitionKind.ROLL)
    f, tol = rig.crossing.crossing_force_n, rig.crossing.double_stop_tolerance_s
    sp = roll.from_contact[1]  # the note's own sounding point (the dynamics pass's)
    lo, hi = (float(x[0]) for x in double_stop_band(pl.bow_plan, roll.from_string, roll.to_string, [roll.u_from],
                                                     force_n=f, sounding_point_m=sp))
    wide = double_stop_band(pl.bow_plan, roll.from_string, roll.to_string, [roll.u_from],
                            force_n=roll.from_contact[0], sounding_point_m=sp)  # at the note's force
    assert float(wide[1][0]) - float(wide[0][0]) > 1.5 * (hi - lo)  # the lighter bow narrows the band
    assert (roll.roll.band_lo, roll.roll.band_hi) == pytest.approx((lo, hi))
    assert roll_phase(roll.roll, np.array([-tol]))[0] <= lo + 1e-12
    assert roll_phase(roll.roll, np.array([tol]))[0] >= hi - 1e-12


def test_the_force_tapers_to_the_crossing_force_inside_the_strings_window(midi, rig):
    from compiler.legato.rolls import roll_force

    pl = Planner(rig, "default")
    _, perf = pipeline.plan(midi(CROSSING), CompileOptions(motion="legato"), rig, None, pl, [], None)
    plan = next(t for t in perf.transitions if t.kind is TransitionKind.ROLL).roll
    t = np.linspace(-plan.lead_s, plan.trail_s, 2001)
    phase = roll_phase(plan, t)
    for note_force in (pl.bow_plan.force_n, 0.8, 4.0):  # the rig's default, and a note's own (dynamics)
        f = roll_force(plan, phase, np.full(len(t), note_force), rig.crossing.crossing_force_n)
        assert f[0] == pytest.approx(note_force) and f[-1] == pytest.approx(note_force)
        assert np.all(f[np.abs(phase) <= max(-plan.band_lo, plan.band_hi)] == rig.crossing.crossing_force_n)
        window = rig.contact.force_window_n
        assert np.all(f >= window[:, 0].max()) and np.all(f <= window[:, 1].min())
        assert np.all(np.abs(np.diff(f)) <= abs(note_force - rig.crossing.crossing_force_n) * 0.01)  # smooth


def test_a_double_stop_longer_than_the_tolerance_is_a_wrong_string(midi, rig, rig_with):
    """The same rolled script, judged with a tolerance of a third of the one it was planned for:
    its double stop lasts about 3 times that, and is a wrong string again."""
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato"))
    assert res.report["rolls"] == 1
    tight = load_rig(rig_with(double_stop_tolerance_s=rig.crossing.double_stop_tolerance_s / 3))
    out = Verifier(tight.raw, tight.path).verify(res.script, "score.script")
    lines = [f.line("score.script") for f in out.failures]
    assert not out.ok and {f.kind for f in out.failures} == {"wrong_string"}, lines
    assert any("bow on A while note wants D" in x for x in lines) or any("bow on D while note wants A" in x
                                                                        for x in lines)


def test_a_roll_too_fast_for_the_joint_speeds_is_lifted_and_named(midi, rig_with):
    """Without the lighter bow (crossing force = the note's 1.5 N) the double-stop band spans about
    0.3-0.45 of the roll's phase either side of the double stop: within 10 ms the joints would have
    to turn several times faster than their limits. The roll is lifted instead, and named."""
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato", target=str(rig_with(crossing_force_n=1.5))))
    named = [d for d in res.diagnostics if d.code == "legato-fallback" and "roll to" in d.message]
    assert len(named) == 1 and named[0].where.note == 2
    assert "lifted instead" in named[0].message and "rad/s (max 3.14159)" in named[0].message
    assert [t.kind for t in res.performance.transitions] == [TransitionKind.CROSSING]
    assert res.report["rolls"] == 0
    # the phrases either side: a trajectory each, or moves where one is over a limit (named)
    moved = [d for d in res.diagnostics if d.code == "legato-fallback" and "played with moves" in d.message]
    assert sum(isinstance(i, Trajectory) for i in res.motion.instrs) + len(moved) == 2


def test_a_roll_whose_trajectory_passes_the_limits_is_lifted_and_named(midi, rig_with):
    """At a 0.4 N crossing force the roll passes the speed screen, but its trajectory does not: the
    wider band needs a faster roll, whose deceleration after the onset takes the wrist's
    acceleration or jerk over its cap. Lowering refuses it, the driver plans again with that roll lifted,
    and names it."""
    res = compile_score(midi(CROSSING), CompileOptions(motion="legato", target=str(rig_with(crossing_force_n=0.4))))
    named = [d for d in res.diagnostics if d.code == "legato-fallback" and "roll to" in d.message]
    assert len(named) == 1 and named[0].where.note == 2
    assert "lifted instead" in named[0].message and ("acceleration" in named[0].message or "jerk" in named[0].message)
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


def test_a_crossing_force_outside_a_strings_window_is_refused(rig_with):
    from compiler.errors import RigError

    with pytest.raises(RigError, match=r"crossing.crossing_force_n = 0.2 N lies outside a string's contact force window"):
        load_rig(rig_with(crossing_force_n=0.2))
    assert load_rig(rig_with(crossing_force_n=0.5)).crossing.crossing_force_n == 0.5


def test_a_roll_between_notes_at_different_dynamics_stays_within_the_limits_and_verifies(midi, rig):
    # mp on D, then mf on A: the notes' forces, sounding points and bow speeds differ either side of the
    # roll and its bow change (a step of the pose there cost 100x the acceleration cap before each side
    # kept its own note's; equal ramps at the bow change, 105 % of the jerk cap). p to f there (24 mm of
    # sounding point) still needs 113 % and is lifted.
    notes = [(0, 1, D3, 64), (1, 1, D3, 64), (2, 1, A3, 90), (3, 1, A3, 90)]
    res = compile_score(midi(notes), CompileOptions(motion="legato"))
    plays = [pn.playing for pn in res.performance.notes]
    assert plays[1].sounding_point_m != plays[2].sounding_point_m and plays[1].force_n != plays[2].force_n
    assert res.report["rolls"] == 1  # kept: lowering lifts a roll whose trajectory passes any joint limit
    assert not [d for d in res.diagnostics if d.code == "legato-fallback"]
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    assert out.report["note_results"][2]["silent_before_s"] <= 0.02
