"""A round's transitions planned as numpy batches, by the Planner's own rules.

The timing pass meets hundreds of transitions per round. The anchors' searches
(every family's lift search in lockstep over the anchors still searching) and
each transition planned from its anchor's choice are solved, checked for
clearance and timed here for the whole round at once: IK on all eight
branches, the incremental IK of straight tool moves (UR5eModel.ik_paths_batch),
the sampled clearance, joint-segment timing and the torque screen. Left to the
Planner one by one: timing the cartesian family's straight tool move, moves the
torque screen slows, tool paths the batch cannot follow, and errors. A plan
depends only on its transition (see `Planner.transition`), so planning in
batches gives the plans of planning one by one (tests/core/test_batch_planning.py).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from compiler.errors import CelloccError
from compiler.ir.motion import MoveKind
from compiler.ir.performance import Transition
from compiler.kinematics.pose import interpolate_frames, pose_to_matrix
from compiler.motion_model import move_profiles, n_ticks
from compiler.plans import (CLEARANCE_SAMPLES, CLEARANCE_SAMPLING_MARGIN_M, JOINT_RAMP_FRACTION, LIFT_STEP_M,
                            MAX_LIFT_M, MIN_CLEARANCE_M, MIN_DISTANCE, PLAN_MARGIN, TCP_GAIN_SAMPLES,
                            TOOL_PATH_SAMPLES, TORQUE_SAMPLES, Candidate, CellKey, Segment, TransitionKey,
                            path_clearance)
from compiler.timing.bounds import capped_line_time, trapezoid_time

if TYPE_CHECKING:  # the Planner calls in here; this module calls back only the Planner it is handed
    from compiler.planning import Planner


# Families whose moves are all joint moves, timed here; "cartesian" (a straight tool move
# across) is found here but timed one by one (Planner.timed).
BATCHED = ("direct", "lift_first")
FAMILIES = BATCHED + ("cartesian",)
LABELS = {"direct": ("across", "reseat"), "lift_first": ("lift", "across", "reseat"),
          "cartesian": ("lift", "across", "reseat")}


def plan_batch(pl: Planner, transitions: Iterable[Transition]) -> None:
    """Plan (into pl's memo) every one of `transitions` not planned yet, as `Planner.transition`
    would one by one: the anchors' searches first, then each transition from its anchor's
    choice, the batchable steps together. A transition that fails is left unplanned, for its
    caller to meet again (and raise, with its musical place)."""
    if pl.profile != "default":
        return  # the paper's path is one movel-movej-movel: planned one by one
    todo: dict[TransitionKey, Transition] = {}
    for tr in transitions:
        if tr.from_double_stop is not None or tr.to_double_stop is not None:
            _one_by_one(pl, lambda tr=tr: pl.transition(tr))  # the batches place the bow on one string
            continue
        key = TransitionKey.of(tr)
        if key not in pl._plans and key not in todo:
            todo[key] = pl.canonical(tr)
    if not todo:
        return
    anchors: dict[CellKey, Transition] = {}
    for tr in todo.values():
        cell = CellKey.of(tr)
        if cell not in pl._choices:
            anchors.setdefault(cell, pl.anchor(tr))
    _search_anchors(pl, list(anchors.values()))
    items = [tr for key, tr in todo.items() if key not in pl._plans]  # the anchors are planned
    q_from, reached = _seated(pl, [(tr.from_string, tr.u_from, *tr.from_contact) for tr in items],
                              np.array([pl.q_ref(tr.from_string) for tr in items]).reshape(-1, 6))
    choices = [pl._choices[CellKey.of(tr)] if reached[i] else None for i, tr in enumerate(items)]
    _from_choices(pl, items, q_from, choices)
    for tr in items:  # what is left (the cartesian family, failures), one by one, in order
        if TransitionKey.of(tr) not in pl._plans:
            _one_by_one(pl, lambda tr=tr: pl.transition(tr))


def _search_anchors(pl: Planner, anchors: list[Transition]) -> None:
    """`Planner._search` at each anchor, its result memoised (`Planner.set_anchor_choice`), with
    each family's lift search batched over the anchors still searching."""
    if not anchors:
        return
    q_from, reached = _seated(pl, [(a.from_string, a.u_from, *a.from_contact) for a in anchors],
                              np.array([pl.q_ref(a.from_string) for a in anchors]))
    idx = [i for i in range(len(anchors)) if reached[i]]
    base = pl.rig.crossing.clearance_m
    best: dict[int, Candidate | str | None] = dict.fromkeys(idx)  # "failed": timing failed
    searching = idx
    for family in FAMILIES:  # each family where the ones before have not cleared at the rig's lift
        found = _lift_search(pl, anchors, q_from, searching, family)
        screened = {i: cand for i, cand in found.items()
                    if best[i] is None or pl._analytic_time([q_from[i]] + [m[1] for m in cand[1]]) < best[i].total_s}
        timed = _timed(pl, q_from, screened, family)
        for i in searching:
            t = timed.get(i)
            if t is not None and (best[i] is None or t.total_s < best[i].total_s):
                best[i] = t
            elif i in screened and t is None:  # timing failed: as one by one, no choice here
                best[i] = "failed"
        searching = [i for i in searching if best[i] != "failed" and (best[i] is None or best[i].lift_m > base + 1e-9)]
    for i, a in enumerate(anchors):
        if not reached[i]:
            pl.anchor_choice(a)  # its own error, memoised as no choice
        else:
            pl.set_anchor_choice(a, None if best[i] == "failed" else best[i])


def _from_choices(pl: Planner, items: list[Transition], q_from: np.ndarray, choices: list) -> None:
    """`Planner._from_choice` for the items with an anchor's choice: its lift, or one LIFT_STEP_M
    lower where that is clear too, or else the smallest clear lift of that family (the rest is
    left to the Planner)."""
    base = pl.rig.crossing.clearance_m
    for family in FAMILIES:
        idx = [i for i, c in enumerate(choices) if c is not None and c.family == family]
        lift_m = {i: choices[i].lift_m for i in idx}
        at = _attempt(pl, items, q_from, idx, np.array([lift_m[i] for i in idx], dtype=float), family)
        step = [i for i in idx if i in at and lift_m[i] > base + 1e-9]
        at.update(_attempt(pl, items, q_from, step, np.array([max(base, lift_m[i] - LIFT_STEP_M) for i in step]),
                           family))
        # not clear at the anchor's lift here: the smallest clear lift of that family
        at.update(_lift_search(pl, items, q_from, [i for i in idx if i not in at], family))
        for i, best in _timed(pl, q_from, at, family).items():
            _one_by_one(pl, lambda tr=items[i], best=best: pl._finish(tr, best))


def _one_by_one(pl: Planner, plan) -> None:
    try:
        plan()
    except CelloccError:
        pass  # met again, with its location, when the timing pass asks for it


def _seated(pl: Planner, places: list, q_near: np.ndarray, lift_m: np.ndarray | None = None):
    """Joints (n, 6) nearest q_near (n, 6) of the bow on (string, u) places, `lift_m` (n,) above
    them along the rig's lift direction if given, and reached (n,)."""
    if not places:
        return np.zeros((0, 6)), np.zeros(0, dtype=bool)
    return pl.model.ik_near_batch(pose_to_matrix(_poses(pl, places, lift_m)), q_near)


def _lift_search(pl: Planner, items: list[Transition], q_from: np.ndarray, idx: list[int], family: str) -> dict:
    """`Planner._clear_lift` for items[idx] in lockstep:
    {i: (lift, moves, clearance)} where a clear lift up to MAX_LIFT_M exists."""
    lo = dict.fromkeys(idx, 0.0)
    lift = dict.fromkeys(idx, pl.rig.crossing.clearance_m)
    found: dict = {}
    active = list(idx)
    while active:  # lifts grow geometrically...
        res = _attempt(pl, items, q_from, active, np.array([lift[i] for i in active]), family)
        found.update(res)
        active = [i for i in active if i not in res and lift[i] < MAX_LIFT_M - 1e-9]
        for i in active:
            lo[i], lift[i] = lift[i], min(MAX_LIFT_M, lift[i] * 1.5)
    hi = {i: lift[i] for i in found}
    active = [i for i in found if lo[i] > 0.0]
    while True:  # ...then the last step is bisected
        active = [i for i in active if hi[i] - lo[i] > LIFT_STEP_M]
        if not active:
            return found
        mid = {i: 0.5 * (lo[i] + hi[i]) for i in active}
        res = _attempt(pl, items, q_from, active, np.array([mid[i] for i in active]), family)
        for i in active:
            if i in res:
                found[i], hi[i] = res[i], mid[i]
            else:
                lo[i] = mid[i]


def _attempt(pl: Planner, items: list[Transition], q_from: np.ndarray, idx: list[int], lift_m: np.ndarray,
             family: str) -> dict:
    """`Planner._attempt` for items[idx] at lifts lift_m (n,): {i: (lift, moves, clearance)} where
    the path is reachable, keeps the IK branch along a straight tool move, and keeps the hair
    clear. Tool paths the batch cannot follow (see UR5eModel.ik_paths_batch) are tried one by one."""
    if not idx:
        return {}
    trs = [items[i] for i in idx]
    qa = q_from[idx]
    ok = np.ones(len(idx), dtype=bool)
    ways = [qa]  # joints after each move
    if family in ("lift_first", "cartesian"):
        q_up, reached = _seated(pl, [(tr.from_string, tr.u_from, *tr.from_contact) for tr in trs], qa, lift_m)
        ways.append(_finite(q_up, qa))
        ok &= reached
    over = None
    if family == "cartesian":  # across as the controller's incremental IK runs the straight tool move
        over = _poses(pl, [(tr.to_string, tr.u_to, *tr.to_contact) for tr in trs], lift_m)
        T_up = pl.model.fk_batch(ways[-1])
        T = interpolate_frames(T_up, pose_to_matrix(over), np.linspace(0.0, 1.0, TOOL_PATH_SAMPLES))
        path, flips, done = pl.model.ik_paths_batch(T, ways[-1])
        ok &= done & ~flips.any(axis=1)
        ways.append(_finite(path[:, -1], qa))
    else:
        q_over, reached = _seated(pl, [(tr.to_string, tr.u_to, *tr.to_contact) for tr in trs], ways[-1], lift_m)
        ways.append(_finite(q_over, qa))
        ok &= reached
    q_down, reached = _seated(pl, [(tr.to_string, tr.u_to, *tr.to_contact) for tr in trs], ways[-1])
    ways.append(_finite(q_down, qa))
    ok &= reached
    if pl.checks:
        clearance = _clearance(pl, trs, ways, over)
        ok &= clearance >= MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M
    else:
        clearance = [None] * len(idx)
    out = {}
    for k, i in enumerate(idx):
        if ok[k]:
            moves = [(MoveKind.MOVEJ, w[k], None, label) for w, label in zip(ways[1:], LABELS[family])]
            if over is not None:
                moves[1] = (MoveKind.MOVEL, ways[2][k], over[k], "across")
            out[i] = (float(lift_m[k]), moves, None if clearance[k] is None else float(clearance[k]))
        elif family == "cartesian" and not done[k]:
            found = pl._attempt(items[i], q_from[i], float(lift_m[k]), family)
            if found is not None:
                out[i] = found
    return out


def _poses(pl: Planner, places: list, lift_m: np.ndarray | None = None) -> np.ndarray:
    """TCP poses (n, 6) of the bow on (string, u, force, sounding point) places, `lift_m` (n,) above
    them if given."""
    poses = np.zeros((len(places), 6))
    for s, *contact in {(p[0], *p[2:]) for p in places}:
        idx = [i for i, p in enumerate(places) if p[0] is s and list(p[2:]) == contact]
        poses[idx] = pl.poses_on(s, [places[i][1] for i in idx], *contact)
    if lift_m is not None:
        poses[:, :3] += lift_m[:, None] * pl.rig.crossing.lift_direction[None, :]
    return poses


def _finite(q: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of q (n, 6), fallback's where q is unreached (NaN): any finite path, rejected later."""
    return np.where(np.isnan(q).any(axis=1, keepdims=True), fallback, q)


def _clearance(pl: Planner, trs: list[Transition], ways: list[np.ndarray], over: np.ndarray | None) -> np.ndarray:
    """`Planner._clearance` (n,) [m] of the paths through joints `ways` (k+1 arrays (n, 6)): joint
    moves, but the second a straight tool move to the poses `over` (n, 6) where given.

    Rows are independent: they go in chunks of about CLEARANCE_CHUNK poses, whose arrays stay in
    the processor's cache (a third faster than one pass over a whole round)."""
    n = len(trs)
    rows = max(1, CLEARANCE_CHUNK // ((len(ways) - 1) * CLEARANCE_SAMPLES))
    if n <= rows:
        return _clearance_rows(pl, trs, ways, over)
    return np.concatenate([_clearance_rows(pl, trs[i:i + rows], [w[i:i + rows] for w in ways],
                                           None if over is None else over[i:i + rows]) for i in range(0, n, rows)])


CLEARANCE_CHUNK = 8192


def _clearance_rows(pl: Planner, trs: list[Transition], ways: list[np.ndarray], over: np.ndarray | None) -> np.ndarray:
    n, moves, samples = len(trs), len(ways) - 1, CLEARANCE_SAMPLES
    u = np.linspace(0.0, 1.0, samples)
    g = pl.geometry
    hair = np.array([g.hair_frog_tcp_m, g.hair_tip_tcp_m])
    parts, lines, cartesian = [], [], None
    for m, (qa, qb) in enumerate(zip(ways, ways[1:])):
        if m == 1 and over is not None:
            cartesian = interpolate_frames(pl.model.fk_batch(qa), pose_to_matrix(over), u)
            parts.append(np.einsum("nkij,pj->pnki", cartesian[..., :3, :3], hair) + cartesian[None, ..., :3, 3])
            lines.append(np.full((n, samples, 6), np.nan))
        else:
            line = qa[:, None, :] + u[None, :, None] * (qb - qa)[:, None, :]
            parts.append(pl.model.points_batch(line.reshape(-1, 6), hair).reshape(2, n, samples, 3))
            lines.append(line)
    pts = np.concatenate(parts, axis=2).reshape(2, -1, 3)  # hair frog and tip, (2, n * moves * samples, 3)
    dist = g.hair_string_distances_between(pts[0], pts[1]).reshape(n, moves * samples, 4)
    q = np.concatenate(lines, axis=1)  # (n, moves * samples, 6), NaN on a straight tool move

    def frames(rows: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """T_base_tcp of the samples (rows, idx): FK of the joint moves', the tool move's own."""
        T = np.empty((len(rows), 4, 4))
        tool = np.isnan(q[rows, idx, 0])
        if (~tool).any():
            T[~tool] = pl.model.fk_batch(q[rows[~tool], idx[~tool]])
        if tool.any():
            T[tool] = cartesian[rows[tool], idx[tool] - samples]
        return T

    return path_clearance(pl.bow_plan, dist, frames, np.array([tr.from_string.order for tr in trs]),
                          np.array([tr.to_string.order for tr in trs]), (moves - 1) * samples)


def _timed(pl: Planner, q_from: np.ndarray, found: dict, family: str) -> dict:
    """{i: Candidate} of found joint-move paths, as
    `Planner._time`: vectorised where the torque screen passes, else one by one (where that
    fails, the item is left out)."""
    if not found:
        return {}
    if family == "cartesian":  # its straight tool move is timed one by one
        out = {}
        for i, cand in found.items():
            try:
                out[i] = pl.timed(q_from[i], cand, family)
            except CelloccError:
                pass
        return out
    idx = list(found)
    ways = [q_from[idx]] + [np.array([found[i][1][m][1] for i in idx]) for m in range(len(LABELS[family]))]
    segs = [_joint_segments(pl, qa, qb, label) for qa, qb, label in zip(ways, ways[1:], LABELS[family])]
    safe = np.ones(len(idx), dtype=bool)
    if pl.checks:
        for qa, ss in zip(ways, segs):
            safe &= _torque_ok(pl, qa, ss)
    out = {}
    for k, i in enumerate(idx):
        lift, _, clearance = found[i]
        if not safe[k]:  # slowed for torque, and bounded by TOPP-RA
            try:
                out[i] = pl.timed(q_from[i], found[i], family)
            except CelloccError:
                pass
            continue
        row = [s[k] for s in segs]
        bound = 0.0
        for sg in row:
            bound += sg.min_time_s
        out[i] = Candidate(sum(sg.duration_s for sg in row), row, bound, clearance, lift, family)
    return out


def _joint_segments(pl: Planner, qa: np.ndarray, qb: np.ndarray, label: str) -> list[Segment]:
    """`Planner._joint_segment` for rows of qa -> qb (n, 6) [rad]."""
    lim = pl.rig.limits
    period = lim.control_period_s
    delta = qb - qa
    dq = np.abs(delta)
    lead = dq.max(axis=1)
    moving = dq > 1e-12
    moving[~moving.any(axis=1)] = True  # a row that stands still
    safe_dq = np.where(moving, np.maximum(dq, 1e-12), 1.0)
    v_per = np.where(moving, lim.joint_speed_max_rad_s / safe_dq, np.inf).min(axis=1)  # of the path parameter
    a_per = np.where(moving, lim.joint_accel_max_rad_s2 / safe_dq, np.inf).min(axis=1)
    still = lead < MIN_DISTANCE  # a wait: its numbers below are finite and unused
    lead_s = np.where(still, 1.0, lead)
    v_joint, a_joint = lead_s * v_per, lead_s * a_per
    s = np.linspace(0.0, 1.0, TCP_GAIN_SAMPLES)
    direction = delta / lead_s[:, None]
    Q = qa[:, None, :] + s[None, :, None] * delta[:, None, :]
    gain = np.linalg.norm(pl.model.tcp_velocity_batch(Q.reshape(-1, 6), np.repeat(direction, len(s), axis=0)),
                          axis=1).reshape(len(qa), len(s))
    v_tcp = lim.tcp_speed_max_m_s / np.maximum(gain, 1e-12)  # per sample, in lead rad/s
    v_tcp_min = v_tcp.min(axis=1)
    v = np.minimum(v_joint, v_tcp_min) * PLAN_MARGIN
    a = a_joint * PLAN_MARGIN
    t_min = trapezoid_time(lead_s, v, a)
    t_ramp = np.where(lead_s >= v * v / a, v / a, t_min / 2)
    capped = v_tcp_min < v_joint
    bound = trapezoid_time(np.ones_like(v_per), v_per, a_per)  # straight_line_time, where the TCP limit does not bind
    out = []
    for k in range(len(qa)):
        if still[k]:
            out.append(Segment(MoveKind.MOVEJ, qb[k], None, pl._ticks_up(0.0), label, JOINT_RAMP_FRACTION, 0.0))
            continue
        b_k = (capped_line_time(np.minimum(v_tcp[k], v_joint[k]) / lead[k], a_joint[k] / lead[k]) if capped[k]
               else float(bound[k]))
        duration = max(1, n_ticks(float(t_min[k]), period)) * period
        out.append(Segment(MoveKind.MOVEJ, qb[k], None, duration, label, float(t_ramp[k] / t_min[k]), b_k))
    return out


def _torque_ok(pl: Planner, qa: np.ndarray, segs: list[Segment]) -> np.ndarray:
    """Whether each planned joint move's torques stay within the limits x margin (`Planner._torque_ratio`)."""
    ok = np.ones(len(segs), dtype=bool)
    if not segs:
        return ok
    qb = np.array([sg.q_target_rad for sg in segs])
    lead = np.abs(qb - qa).max(axis=1)
    rows = np.flatnonzero(lead >= MIN_DISTANCE)
    if not rows.size:
        return ok
    T = np.array([segs[k].duration_s for k in rows])
    ramp = np.minimum(np.array([segs[k].ramp_fraction for k in rows]) * T, T / 2.0)  # trapezoid_av
    vel = lead[rows] / (T - ramp)
    prof = move_profiles(lead[rows], vel / ramp, vel, T)
    t = np.linspace(0.0, T, TORQUE_SAMPLES, axis=1)  # (k, TORQUE_SAMPLES)
    direction = ((qb - qa)[rows] / lead[rows, None])[:, None, :]
    q = qa[rows][:, None, :] + prof.s(t)[..., None] * direction
    tau = pl.model.rnea_batch(q.reshape(-1, 6), (prof.sd(t)[..., None] * direction).reshape(-1, 6),
                              (prof.sdd(t)[..., None] * direction).reshape(-1, 6))
    ratio = np.max(np.abs(tau) / pl.rig.limits.joint_torque_max_n_m, axis=1).reshape(len(rows), TORQUE_SAMPLES)
    ok[rows] = ratio.max(axis=1) <= PLAN_MARGIN
    return ok
