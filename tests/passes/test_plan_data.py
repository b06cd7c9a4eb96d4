"""A lifted transition's chosen path is IR data (Transition.path, set by the timing pass's exact round):
lowering emits it move for move, the checks read its clearances, and lowering refuses a
transition without one rather than asking the planner."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compiler.driver import CompileOptions, compile_score
from compiler.errors import IRVerificationError
from compiler.ir.motion import Move, MoveKind
from compiler.ir.common import String
from compiler.ir.performance import LiftMove, LiftPlan, Transition, TransitionKind
from compiler.passes.base import PassContext, run_pass
from compiler.passes.lowering import Lower
from compiler.planning import Planner

CROSSINGS = [(0.0, 1.0, 50), (1.0, 0.5, 57), (1.5, 0.5, 50), (2.0, 1.0, 43)]


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    from compiler.frontend.midi_build import Track, build_midi

    path = tmp_path_factory.mktemp("plan") / "crossings.mid"
    build_midi([Track("line", tuple(CROSSINGS))]).save(str(path))
    return compile_score(path, CompileOptions(motion="moves"))


def test_every_lifted_transition_carries_its_path_and_lowering_emits_it(compiled):
    perf, prog = compiled.performance, compiled.motion
    lifts = perf.lifts
    assert lifts and all(t.path is not None for t in lifts)
    for t in lifts:
        moves = [ins for ins in prog.instrs if isinstance(ins, Move)
                 and ins.label.startswith(f"{t.kind.value} ") and ins.start_tick * prog.period_s
                 >= t.span.start_s + prog.program_start_tick * prog.period_s - 1e-9
                 and ins.end_tick * prog.period_s <= t.span.end_s + prog.program_start_tick * prog.period_s + 1e-9]
        assert [m.label for m in moves] == [f"{t.kind.value} {lm.label}" for lm in t.path.moves]
        for m, lm in zip(moves, t.path.moves):
            assert m.kind is lm.kind and np.array_equal(m.q_target_rad, lm.q_target_rad)
            assert m.duration_ticks * prog.period_s == pytest.approx(lm.duration_s, abs=1e-9)


def test_the_checks_report_the_paths_clearances(compiled):
    lifts = compiled.performance.lifts
    assert compiled.report["min_clearance_m"] == round(min(t.path.min_clearance_m for t in lifts), 6)
    assert compiled.report["min_body_clearance_m"] <= round(min(t.path.body_clearance_m for t in lifts), 6)


def test_lowering_refuses_a_transition_without_a_path(compiled):
    perf = compiled.performance
    items = tuple(replace(i, path=None) if isinstance(i, Transition) else i for i in perf.items)
    rig_planner = Planner(_rig(), "default")
    with pytest.raises(IRVerificationError, match="no planned path to lower"):
        run_pass(Lower(rig_planner, "moves"), replace(perf, items=items), PassContext(rig_planner.rig))


def test_a_lift_plan_is_read_only_and_consistent():
    q = np.zeros(6)
    move = LiftMove(MoveKind.MOVEJ, q, None, 0.1, "across", 1 / 3)
    q[0] = 1.0  # the plan keeps its own copy
    assert move.q_target_rad[0] == 0.0 and not move.q_target_rad.flags.writeable
    with pytest.raises(IRVerificationError):
        LiftMove(MoveKind.MOVEL, q, None, 0.1, "across", 0.5)  # a tool move needs its pose
    with pytest.raises(IRVerificationError):
        LiftPlan((move,), 0.2, 0.012, None, None)  # the moves' time is the plan's
    plan = LiftPlan((move,), 0.1, 0.012, None, None)
    with pytest.raises(IRVerificationError, match="lift's path"):  # a roll stays in contact: no lift
        Transition(TransitionKind.ROLL, String.D, String.A, 0.5, 0.5, 1, path=plan)
    assert Transition(TransitionKind.CROSSING, String.D, String.A, 0.5, 0.5, 1, path=plan).path is plan


def _rig():
    from compiler.resources import default_target
    from compiler.rig import load_rig

    return load_rig(default_target())
