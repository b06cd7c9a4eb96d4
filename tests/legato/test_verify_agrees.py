"""The compile judges a legato script by what verify will measure: the sounding floor of a note before
a lift is its phrase's time law's, a lift lands early enough for the bow to sound at the onset, and
the joint accelerations are the controller's as it follows the script's knots (legato.replay), not
only the quintics' exact peaks."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from compiler.driver import CompileOptions, compile_score
from compiler.ir.motion import Trajectory
from compiler.legato.replay import commanded, segment_peaks
from compiler.legato.time_law import End, StrokeLaw
from compiler.legato.trajectory import limit_fractions
from compiler.motion_model import quintic_extrema
from compiler.sim.verify import Verifier

C2, D3, A3 = 36, 50, 57  # open strings
PERIOD_S = 0.002
# Quarters at 120 bpm on D, a rest, two more: two phrases with bow changes, no lift.
SAME_STRING = [(0, 1, D3), (1, 1, D3), (2, 1, D3), (3, 1, D3), (5, 1, D3), (6, 2, D3)]
# Eighths at 120 bpm across skipped strings: every crossing is lifted, the notes before them kept at their
# sounding floor (and the notes after late).
SKIPS = [(0, 0.5, D3), (0.5, 0.5, D3), (1, 0.5, C2), (1.5, 0.5, C2), (2, 0.5, A3), (2.5, 1.5, A3)]
# Half notes at 120 bpm, D D A A: with --crossings lift, one lift, with time for it.
HALVES = [(0, 2, D3), (2, 2, D3), (4, 2, A3), (6, 2, A3)]


def test_slow_s_counts_every_slow_sample_of_a_stroke_from_and_to_rest():
    for T, L in ((0.09, 0.004), (0.2, 0.02), (0.5, 0.08)):
        law = StrokeLaw.make(T, L, End.REST, End.REST)
        t = np.arange(0.0, T + 1e-12, PERIOD_S)
        slow = (law.speed_m_s(t) < 0.01).sum() * PERIOD_S  # as a replay sampling once a period sees it
        assert slow <= law.slow_s(0.01, PERIOD_S) <= slow + 4 * PERIOD_S, (T, L)


def test_the_legato_floor_of_a_short_note_between_lifts_is_above_the_moves_one():
    """The S-curve out of rest is slower than the moves' trapezoid: a 0.09 s note at 0.04 m/s is silent
    about 20 ms with legato against the 15 ms the moves floor allows."""
    from compiler.passes.timing import sounding_floor_s

    class _Note:  # a PerfNote's fields the floor reads
        def __init__(self, duration_s, strokes):
            self.note = type("N", (), {"duration_s": duration_s})()
            self.strokes = strokes

    st = type("S", (), {"share": 1.0, "length_m": 0.0035})()
    pn = _Note(0.25, [st])
    moves = sounding_floor_s(pn, 0.3, 0.01, PERIOD_S)
    legato = sounding_floor_s(pn, 0.3, 0.01, PERIOD_S, (True, True, 0.004, 0.0))
    assert legato > moves
    law = StrokeLaw.make(legato, 0.0035, End.REST, End.REST)
    # what verify hears of it: the event less its END flag's period, the slow samples and the dead time
    assert legato - PERIOD_S - law.slow_s(0.01, PERIOD_S) - 0.004 >= 0.3 * 0.25 - 1e-9


def test_notes_before_lifts_at_their_floor_sound_the_rigs_fraction_in_verify(midi, rig):
    res = compile_score(midi(SKIPS), CompileOptions(motion="legato"))
    assert len(res.performance.lifts) == 2 and res.report["late_notes"] >= 1  # the floor binds
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    assert out.report["min_sounding_fraction"] >= rig.bowing.min_sounding_fraction


def test_a_lift_lands_early_enough_for_the_note_after_it_to_sound_at_its_onset(midi, rig):
    """Half notes on D then A, lifted: the note before has room, so the lift lands before the onset and the
    phrase after it starts from rest in time (it sounded 14-18 ms late when the landing ended at the onset)."""
    res = compile_score(midi(HALVES), CompileOptions(motion="legato", crossings="lift"))
    (lift,) = res.performance.lifts
    after = res.performance.notes[lift.before_note]
    assert res.report["late_notes"] == 0 and lift.span.end_s < after.sounding.start_s
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    errors = {n["index"]: n["onset_error_s"] for n in out.report["note_results"]}
    assert abs(errors[lift.before_note]) <= 0.005, errors


def test_the_replay_is_what_verify_measures_and_the_build_judges_it(midi, rig):
    res = compile_score(midi(SAME_STRING), CompileOptions(motion="legato"))
    trajs = [i for i in res.motion.instrs if isinstance(i, Trajectory)]
    assert len(trajs) == 2
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    # the approach and the retreat are gentler than the phrases: verify's peak is a trajectory's, replayed
    replayed = max(float(np.abs(commanded(tr, PERIOD_S)[1]).max()) for tr in trajs)
    assert abs(out.report["max_joint_accel_rad_s2"] - replayed) <= 1e-3
    # the controller's refits differ from the quintics' exact peaks (the knots are written to 6 decimals and
    # each segment starts where the last one really ended)
    tr = trajs[0]
    exact = quintic_extrema(tr.coefficients(PERIOD_S), np.diff(tr.knot_ticks) * PERIOD_S).qdd_peak
    _, per_segment = segment_peaks(tr, PERIOD_S)
    assert np.abs(per_segment - exact).max() > 1e-6
    # a cap between the exact peak and the commanded one: the build's fractions say it is over
    j = int(np.argmax(per_segment.max(axis=0) - exact.max(axis=0)))
    hi, lo = per_segment[:, j].max(), exact[:, j].max()
    assert hi > lo
    caps = rig.limits.joint_accel_max_rad_s2.copy()
    caps[:] = np.maximum(caps, 1e3)
    caps[j] = 0.5 * (hi + lo)
    tight = replace(rig, limits=replace(rig.limits, joint_accel_max_rad_s2=caps))
    assert limit_fractions(tr, tight)[:, 1].max() > 1.0


def test_a_lifted_rest_reseats_early_enough_for_the_note_after_it_to_sound_at_its_onset(midi, rig):
    """A 1.5 s rest on D, lifted: the reseat ends before the onset and the phrase after it starts from rest
    in time (it sounded 20 ms late when the reseat ended at the onset)."""
    res = compile_score(midi([(0, 1, D3), (1, 1, D3), (4, 1, D3), (5, 2, D3)]), CompileOptions(motion="legato"))
    assert [r.lifted for r in res.performance.rests] == [True]
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    assert abs(out.report["note_results"][2]["onset_error_s"]) <= 0.005
