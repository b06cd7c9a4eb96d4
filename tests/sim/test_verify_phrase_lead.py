"""A legato phrase after a wait (the approach, a rest without a lift) starts from rest early enough
that the bow sounds at its onset: the trajectory begins before the first note's mark, at rest, and
verify hears the first note within 5 ms of its onset; the note after the rest too. Moves are
unchanged (the stroke cannot start before its register: README, Physical onsets)."""
from __future__ import annotations

import numpy as np

from compiler import contract
from compiler.driver import CompileOptions, compile_score
from compiler.ir.motion import Trajectory
from compiler.legato.time_law import End, StrokeLaw
from compiler.legato.trajectory import start_lead_s
from compiler.rig import load_rig
from compiler.sim.verify import Verifier
from tests.conftest import RIG_PATH

D3 = 50
# Quarters at 120 bpm on D, a rest, two more: two phrases, each from rest.
SAME_STRING = [(0, 1, D3), (1, 1, D3), (2, 1, D3), (3, 1, D3), (5, 1, D3), (6, 2, D3)]


def test_the_lead_is_the_lag_and_the_ramp_to_the_sounding_speed():
    law = StrokeLaw.make(0.5, 0.07, End.REST, End.CHANGE)
    lead = start_lead_s(law, 0.01, 0.006)
    t = lead - 0.006  # the law's time at which the bow is to reach 0.01 m/s
    assert abs(float(law.speed_m_s(np.array([t]))[0]) - 0.01) < 1e-12
    assert float(law.speed_m_s(np.array([t - 1e-4]))[0]) < 0.01
    assert start_lead_s(StrokeLaw.make(0.5, 0.07, End.CHANGE, End.CHANGE), 0.01, 0.006) == 0.0


def test_a_phrase_after_a_wait_sounds_at_its_onset(midi):
    rig = load_rig(RIG_PATH)
    res = compile_score(midi(SAME_STRING), CompileOptions(motion="legato"))
    prog = res.motion
    trajs = [i for i in prog.instrs if isinstance(i, Trajectory)]
    assert len(trajs) == 2
    for traj in trajs:
        first = next(m for m in traj.marks if m.event in contract.NOTE_START_CODES)
        assert first.tick > traj.start_tick  # it starts before the note's mark, from rest
        assert not traj.qd_rad_s[0].any()
    out = Verifier(rig.raw, rig.path).verify(res.script, "score.script")
    assert out.ok, [f.line("score.script") for f in out.failures]
    notes = {n["index"]: n for n in out.report["note_results"]}
    assert abs(notes[0]["onset_error_s"]) <= 0.005  # after the approach
    assert abs(notes[4]["onset_error_s"]) <= 0.005  # after the rest
    assert out.report["max_physical_onset_error_s"] <= 0.005
    assert out.report["max_onset_error_s"] == 0.0  # the registers stay on the score's ticks
