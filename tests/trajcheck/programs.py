"""Compiled programs with trajectories put in by hand (lowering does not emit them yet): a stroke
replayed as a spline along its own straight line, or a TOPP-RA trajectory (tests/spline) inserted
where the arm stands still, with the later instructions moved on."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from compiler.backend import urscript
from compiler.driver import CompileResult, _header, note_table
from compiler.ir.motion import Mark, MotionProgram, Move, MoveKind, Trajectory, Wait
from compiler.kinematics.pose import interpolate_frames, pose_to_matrix
from compiler.kinematics.ur5e import UR5eModel

KNOT_EVERY_TICKS = 10


def _smoothstep(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dtau, d2s/dtau2 of the rest-to-rest quintic 10 t^3 - 15 t^4 + 6 t^5."""
    return (tau ** 3 * (10 - 15 * tau + 6 * tau ** 2), 30 * tau ** 2 * (1 - tau) ** 2,
            60 * tau * (1 - tau) * (1 - 2 * tau))


def where_arm_is(prog: MotionProgram, model: UR5eModel, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(joints, TCP pose) where instruction i starts."""
    q = np.asarray(prog.q_start_rad, dtype=float)
    pose = model.fk(q)
    for ins in prog.instrs[:i]:
        if isinstance(ins, Move):
            q = ins.q_target_rad
            pose = ins.pose_target if ins.pose_target is not None else model.fk(q)
        elif isinstance(ins, Trajectory):
            q = ins.q_rad[-1]
            pose = model.fk(q)
    return q, pose


def line_knots(model: UR5eModel, q0: np.ndarray, pose0, pose1, n_ticks: int, period_s: float,
               knot_every: int = KNOT_EVERY_TICKS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Knots (ticks, q, qd, qdd) of a rest-to-rest motion along the straight tool line pose0 -> pose1
    (as movel interpolates it) in n_ticks, on a quintic time law: IK at the knots, the joint-space
    derivatives along the line from a dense IK path."""
    ticks = np.unique(np.r_[np.arange(0, n_ticks, knot_every), n_ticks])
    D = n_ticks * period_s
    s, s1, s2 = _smoothstep(ticks / n_ticks)
    A, B = pose_to_matrix(np.asarray(pose0))[None], pose_to_matrix(np.asarray(pose1))[None]
    q = model.ik_path(interpolate_frames(A, B, s)[0], q0).q.copy()
    dense_u = np.linspace(0.0, 1.0, 801)
    dense = model.ik_path(interpolate_frames(A, B, dense_u)[0], q0).q
    d1 = np.gradient(dense, dense_u, axis=0)
    d2 = np.gradient(d1, dense_u, axis=0)
    dq = np.stack([np.interp(s, dense_u, d1[:, j]) for j in range(6)], axis=1)
    ddq = np.stack([np.interp(s, dense_u, d2[:, j]) for j in range(6)], axis=1)
    qd = dq * (s1 / D)[:, None]
    qdd = ddq * (s1 / D)[:, None] ** 2 + dq * (s2 / D ** 2)[:, None]
    q[0] = q0
    qd[[0, -1]] = qdd[[0, -1]] = 0.0
    return ticks, q, qd, qdd


def stroke_as_trajectory(prog: MotionProgram, model: UR5eModel, i: int, speed_up: float = 1.0) -> MotionProgram:
    """prog with its straight tool move instrs[i] replaced by a Trajectory along the same line, in the
    move's own ticks (speed_up > 1: that many times faster, the rest of the program moved
    earlier); the marks at its start tick (the note's start) move inside it."""
    ins = prog.instrs[i]
    assert isinstance(ins, Move) and ins.kind is MoveKind.MOVEL
    q0, pose0 = where_arm_is(prog, model, i)
    n_ticks = max(2, int(round(ins.duration_ticks / speed_up)))
    ticks, q, qd, qdd = line_knots(model, q0, pose0, ins.pose_target, n_ticks, prog.period_s)
    q[-1] = ins.q_target_rad
    before = list(prog.instrs[:i])
    inside = []
    while before and isinstance(before[-1], Mark) and before[-1].tick == ins.start_tick:
        inside.insert(0, before.pop())
    tr = Trajectory(ins.start_tick, ticks, q, qd, qdd, tuple(inside), f"{ins.label} as a trajectory")
    return _spliced(prog, before, tr, i + 1, n_ticks - ins.duration_ticks)


def there_and_back(model: UR5eModel, q0: np.ndarray, offset_m: np.ndarray, n_ticks: int, period_s: float,
                   label: str = "there and back") -> Trajectory:
    """A loop from q0 (at tick 0): the TCP straight by offset_m [m] (base frame) and back, each leg
    rest to rest in n_ticks."""
    pose0 = model.fk(q0)
    pose1 = pose0.copy()
    pose1[:3] += offset_m
    t1, q1, qd1, qdd1 = line_knots(model, q0, pose0, pose1, n_ticks, period_s)
    t2, q2, qd2, qdd2 = line_knots(model, q1[-1], pose1, pose0, n_ticks, period_s)
    q2[-1] = q0
    return Trajectory(0, np.r_[t1, t2[1:] + n_ticks], np.r_[q1, q2[1:]], np.r_[qd1, qd2[1:]], np.r_[qdd1, qdd2[1:]],
                      (), label)


def insert_trajectory(prog: MotionProgram, i: int, tr: Trajectory) -> MotionProgram:
    """prog with tr (which must start and end where the arm is before instrs[i]: a loop) inserted
    before instrs[i], its ticks moved to start there, every later instruction moved on."""
    tick = max((ins.end_tick for ins in prog.instrs[:i] if isinstance(ins, (Move, Wait, Trajectory))), default=0)
    shift = tick - tr.start_tick
    tr = replace(tr, start_tick=tick, marks=tuple(replace(m, tick=m.tick + shift) for m in tr.marks))
    return _spliced(prog, list(prog.instrs[:i]), tr, i, tr.duration_ticks)


def _spliced(prog: MotionProgram, before: list, tr: Trajectory, rest_from: int, shift: int) -> MotionProgram:
    """before + [tr] + prog.instrs[rest_from:] with every tick of the rest moved by shift."""
    rest = []
    for ins in prog.instrs[rest_from:]:
        if isinstance(ins, (Move, Wait)):
            ins = replace(ins, start_tick=ins.start_tick + shift)
        elif isinstance(ins, Mark):
            ins = replace(ins, tick=ins.tick + shift)
        elif isinstance(ins, Trajectory):
            ins = replace(ins, start_tick=ins.start_tick + shift,
                          marks=tuple(replace(m, tick=m.tick + shift) for m in ins.marks))
        rest.append(ins)
    out = replace(prog, instrs=tuple(before + [tr] + rest))
    out.verify()
    return out


def stroke_index(prog: MotionProgram, note: int) -> int:
    """The instruction index of note's first stroke move."""
    return next(i for i, ins in enumerate(prog.instrs)
                if isinstance(ins, Move) and ins.label == f"note {note} stroke 0")


def script(res: CompileResult, prog: MotionProgram, score_path, rig, opts) -> str:
    """The script of prog with the compile's header and note table (planned onsets from prog's marks)."""
    from compiler.planning import Planner

    table = note_table(res.performance, prog, Planner(rig, opts.profile))
    header, notes = _header(score_path, res.performance.score, rig, res.performance, prog, opts, table)
    return urscript.render(prog, header, urscript.event_lines(), notes, [])

