"""Transitions planned in numpy batches are the transitions planned one by one.

A plan depends on its transition alone (the anchor of its bucket chooses the path family and
lift), so batches of any make-up, in any order, and the one-by-one Planner give the same plans:
a tempo search's trial plans are those of a fresh compile at that tempo.
"""
from __future__ import annotations

import random

import numpy as np
import pytest

from compiler import batch_planning as bp
from compiler.ir.common import String
from compiler.ir.motion import MoveKind
from compiler.ir.performance import Transition, TransitionKind
from compiler.planning import LIFT_STEP_M, MIN_CLEARANCE_M, Planner
from compiler.plans import CellKey


def _transitions(n: int, seed: int) -> list[Transition]:
    """Crossings between any two strings and retakes to the frog or tip, at random bow places."""
    rng = random.Random(seed)
    out = []
    for k in range(n):
        u = round(rng.random(), 3)
        if rng.random() < 0.8:
            a, b = rng.sample(list(String), 2)
            out.append(Transition(TransitionKind.CROSSING, a, b, u, u, k + 1))
        else:
            s = rng.choice(list(String))
            out.append(Transition(TransitionKind.RETAKE, s, s, u, rng.choice((0.0, 1.0)), k + 1))
    return out


def _same(x, y, atol: float = 0.0) -> bool:
    def eq(a, b):
        return a == b if atol == 0.0 else (a is None and b is None) or abs(a - b) <= atol

    return (len(x.segments) == len(y.segments) and x.duration_s == y.duration_s and x.lift_m == y.lift_m
            and eq(x.lower_bound_s, y.lower_bound_s) and eq(x.min_clearance_m, y.min_clearance_m)
            and all(s.kind is t.kind and s.label == t.label and s.duration_s == t.duration_s
                    and np.allclose(s.q_target_rad, t.q_target_rad, rtol=0.0, atol=atol)
                    for s, t in zip(x.segments, y.segments)))


def test_batches_give_the_plans_of_planning_one_by_one(rig):
    trs = _transitions(150, seed=3)
    batched = Planner(rig, "default")
    batched.prepare(trs)
    alone = Planner(rig, "default")
    for tr in trs:
        x, y = batched.transition(tr), alone.transition(tr)
        assert _same(batched.checked(tr), alone.checked(tr), atol=1e-9), tr  # and re-planned clear of the cello alike
        assert _same(x, y, atol=1e-9), tr  # the same decisions; arithmetic vectorised differs in ulps
        assert x.min_clearance_m >= MIN_CLEARANCE_M and x.duration_s >= x.lower_bound_s
    families = {tuple(s.kind for s in batched.transition(tr).segments) for tr in trs}
    assert (MoveKind.MOVEJ, MoveKind.MOVEJ) in families  # direct
    assert (MoveKind.MOVEJ, MoveKind.MOVEL, MoveKind.MOVEJ) in families  # cartesian, one by one


def test_a_plan_does_not_depend_on_what_was_planned_before(rig):
    trs = _transitions(120, seed=5)
    first = Planner(rig, "default")
    first.prepare(trs[:40])
    first.prepare(trs[40:])
    second = Planner(rig, "default")
    second.prepare(_transitions(60, seed=11))  # other places first
    second.prepare(list(reversed(trs)))
    for tr in trs:
        assert _same(first.transition(tr), second.transition(tr)), tr


def test_batched_clearance_and_timing_equal_the_planners(rig):
    """The vectorised clearance and joint-segment timing against Planner._clearance and
    _joint_segment on the same direct and lift-first paths."""
    pl = Planner(rig, "default")
    items = _transitions(40, seed=7)
    q_from = np.array([pl.q_from(tr) for tr in items])
    idx = list(range(len(items)))
    for family in bp.BATCHED:
        lifts = np.array([rig.crossing.clearance_m + 3 * LIFT_STEP_M * (k % 5) for k in idx])
        ways = bp._attempt(pl, items, q_from, idx, lifts, family)  # only reachable, clear paths
        assert len(ways) >= 10
        for i in set(idx) - set(ways):  # the same paths are refused one by one
            assert pl._attempt(items[i], q_from[i], float(lifts[i]), family) is None
        for i, (lift, moves, clearance) in ways.items():
            assert clearance == pytest.approx(pl._clearance(items[i], q_from[i], moves), abs=1e-12)
            scalar = pl._attempt(items[i], q_from[i], lift, family)
            assert scalar is not None and all(np.allclose(m[1], n[1], rtol=0.0, atol=1e-9)
                                              for m, n in zip(moves, scalar[1]))
            qa = q_from[i]
            for (_, q_to, _, label) in moves:
                batch = bp._joint_segments(pl, qa[None], q_to[None], label)[0]
                one = pl._joint_segment(qa, q_to, label)
                assert (batch.duration_s, batch.label) == (one.duration_s, one.label)
                assert batch.ramp_fraction == pytest.approx(one.ramp_fraction, rel=1e-12)
                assert batch.min_time_s == pytest.approx(one.min_time_s, rel=1e-12)
                assert bp._torque_ok(pl, qa[None], [batch])[0] == (pl._torque_ratio(qa, one) <= 0.95)
                qa = q_to


def test_tool_moves_together_equal_one_by_one(rig):
    """Rest lifts (straight up off the string) planned in one batch, as the lowering does."""
    pl = Planner(rig, "default")
    q, poses = [], []
    for k, s in enumerate(String):
        for u in (0.0, 0.35, 0.7, 1.0):
            q.append(pl.q_at(pl.pose_on(s, u), pl.q_ref(s), "seated"))
            up = pl.pose_on(s, u).copy()
            up[:3] += rig.crossing.lift_direction * rig.rests.lift_clearance_m * (1 + k)
            poses.append(up)
    labels = [f"lift {i}" for i in range(len(q))]
    batch = pl.tool_moves(np.array(q), np.array(poses), labels, rig.rests.lift_time_s)
    for qa, pose, label, sg in zip(q, poses, labels, batch):
        one = pl.tool_move(qa, pose, label, rig.rests.lift_time_s)
        assert (sg.kind, sg.duration_s, sg.ramp_fraction, sg.label) == (one.kind, one.duration_s, one.ramp_fraction,
                                                                           one.label)
        assert np.allclose(sg.q_target_rad, one.q_target_rad, rtol=0.0, atol=1e-9)
        assert np.array_equal(sg.pose_target, one.pose_target)


def test_places_within_the_memos_rounding_share_one_plan_in_either_order(rig):
    """u = 0.025 and 0.025 + 1e-10 share a memo key; they must share the bucket and anchor too,
    or whichever is planned first decides the other's plan."""
    a = Transition(TransitionKind.CROSSING, String.G, String.C, 0.025, 0.025, 1)
    b = Transition(TransitionKind.CROSSING, String.G, String.C, 0.025 + 1e-10, 0.025 + 1e-10, 2)
    first, second = Planner(rig, "default"), Planner(rig, "default")
    first.prepare([a, b])
    second.prepare([b, a])
    assert CellKey.of(a) == CellKey.of(b)
    for tr in (a, b):
        assert _same(first.transition(tr), second.transition(tr))
    alone = Planner(rig, "default")
    assert _same(alone.transition(b), first.transition(a), atol=1e-9)  # one by one: vectorised ulps aside
