"""A round's transitions planned as numpy batches, by the Planner's own rules.

The timing pass meets hundreds of transitions per round, and most are a direct
joint move above the target string and a reseat: on the 2,000-note benchmark
92 % of the searched choices, most of them clear at the rig's own lift. Those
(a neighbour's direct choice, with one lift step lower tried as in
`Planner._reuse_choice`, and a fresh search's first candidate, direct at the
rig's lift) are solved, checked for clearance and timed here for the whole
round at once. Everything else (other path families, higher lifts to search,
moves the torque screen slows, errors) is left to the Planner one by one, in
the round's order; errors are raised there, when the timing pass asks for that
transition, so they keep their musical place.

The one difference from planning one by one: which searched transition is a
later one's neighbour is decided before any of the round is searched, so a
neighbour whose choice falls back to a fresh search is not replaced by it.
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from compiler.errors import CelloccError
from compiler.ir.motion import MoveKind
from compiler.ir.performance import Transition
from compiler.kinematics.pose import pose_to_matrix
from compiler.motion_model import move_profile, n_ticks
from compiler.planning import (CLEARANCE_SAMPLES, CLEARANCE_SAMPLING_MARGIN_M, JOINT_RAMP_FRACTION, LIFT_STEP_M,
                               MAX_LIFT_M, MIN_CLEARANCE_M, MIN_DISTANCE, PLAN_MARGIN, REUSE_RADIUS,
                               SEATED_TOLERANCE_M, TCP_GAIN_SAMPLES, TORQUE_SAMPLES, Planner, Segment, trapezoid_av)
from compiler.timing.bounds import capped_line_time, trapezoid_time


# Families whose moves are all joint moves, planned here; "cartesian" (a straight tool move
# across, timed by TOPP-RA) is planned one by one.
BATCHED = ("direct", "lift_first")
LABELS = {"direct": ("across", "reseat"), "lift_first": ("lift", "across", "reseat")}


def plan_batch(pl: Planner, transitions: Iterable[Transition]) -> None:
    """Plan (into pl's memo) every one of `transitions` not planned yet, in their order: the
    batchable steps together, the rest one by one. A transition that fails is left unplanned,
    for its caller to meet again (and raise, with its musical place)."""
    if pl.profile != "default":
        return  # the paper's path is one movel-movej-movel: planned one by one
    todo: dict[tuple, Transition] = {}
    for tr in transitions:
        key = pl._key(tr)
        if key not in pl._cache and key not in todo:
            todo[key] = tr
    if not todo:
        return
    items = list(todo.values())
    q_from, reached = _seated(pl, [(tr.from_string, tr.u_from) for tr in items],
                              np.array([pl.q_ref(tr.from_string) for tr in items]))
    # per item: ("choice", family, lift), ("pending", index of the search), ("search",), or None
    near: list = []
    pending: dict[tuple, list] = {}
    for i, tr in enumerate(items):
        if not reached[i]:
            near.append(None)
            continue
        pair = (pl.profile, tr.from_string, tr.to_string)
        best, gap = None, REUSE_RADIUS
        for u_from, u_to, family, lift in pl._choices.get(pair, ()):
            d = max(abs(u_from - tr.u_from), abs(u_to - tr.u_to))
            if d <= gap:
                best, gap = ("choice", family, lift), d
        for u_from, u_to, j in pending.get(pair, ()):
            d = max(abs(u_from - tr.u_from), abs(u_to - tr.u_to))
            if d <= gap:
                best, gap = ("pending", j), d
        if best is None:
            pending.setdefault(pair, []).append((tr.u_from, tr.u_to, i))
            best = ("search",)
        near.append(best)

    _search(pl, items, q_from, [i for i, b in enumerate(near) if b == ("search",)])
    _reuse(pl, items, q_from, near)
    for i, tr in enumerate(items):  # what is left (other families, failures), one by one, in order
        if near[i] is not None and pl._key(tr) not in pl._cache:
            _one_by_one(pl, lambda tr=tr: pl.transition(tr))


def _search(pl: Planner, items: list[Transition], q_from: np.ndarray, idx: list[int]) -> None:
    """`Planner._search` for items[idx], in order, the lift searches of BATCHED families batched."""
    base = pl.rig.crossing.clearance_m
    found = {"direct": _lift_search(pl, items, q_from, idx, "direct")}
    # a direct path clear at the rig's own lift ends the search, as one by one
    harder = [i for i in idx if i not in found["direct"] or found["direct"][i][0] > base + 1e-9]
    found["lift_first"] = _lift_search(pl, items, q_from, harder, "lift_first")
    timed = {family: _timed(pl, items, q_from, found[family], family) for family in BATCHED}
    for i in idx:
        tr = items[i]

        def search(tr=tr, i=i):
            best = None
            for family in ("direct", "lift_first", "cartesian"):
                cand = found[family].get(i) if family in found else pl._clear_lift(tr, q_from[i], family)
                if cand is None:
                    continue
                lift, moves, clearance = cand
                if best is None or pl._analytic_time([q_from[i]] + [m[1] for m in moves]) < best[0]:
                    t = timed[family].get(i) if family in timed else None
                    if t is None:
                        t = _time_one(pl, tr, q_from[i], cand, family)
                    if best is None or t[0] < best[0]:
                        best = t
                if best is not None and best[4] <= base + 1e-9:
                    break
            if best is not None:
                pl.remember_choice(tr, best[5], best[4])
                for family in BATCHED:
                    if i in found[family]:
                        pl._cache.setdefault(("lifts", pl.profile, tr.from_string, tr.to_string, family), {})[
                            round(tr.u_from, 3)] = found[family][i][0]
            return best

        _one_by_one(pl, lambda tr=tr, search=search: pl._finish(tr, search()))


def _reuse(pl: Planner, items: list[Transition], q_from: np.ndarray, near: list) -> None:
    """`Planner._reuse_choice` for the items whose neighbour chose a BATCHED family: its lift, or one
    LIFT_STEP_M lower where that is clear too, or else the smallest clear lift of that family
    (from the rig's lift; the rest is left to the Planner)."""
    base = pl.rig.crossing.clearance_m
    for family in BATCHED:
        idx, lifts = [], []
        for i, b in enumerate(near):
            if b is None or b[0] == "search":
                continue
            choice = b[1:] if b[0] == "choice" else _choice_of(pl, items[b[1]])
            if choice is not None and choice[0] == family:
                idx.append(i)
                lifts.append(choice[1])
        lift_m = dict(zip(idx, lifts))
        at = _attempt(pl, items, q_from, idx, np.array(lifts, dtype=float), family)
        step = [i for i in idx if i in at and lift_m[i] > base + 1e-9]
        at.update(_attempt(pl, items, q_from, step, np.array([max(base, lift_m[i] - LIFT_STEP_M) for i in step]),
                           family))
        # not clear at the neighbour's lift here: the smallest clear lift of that family
        at.update(_lift_search(pl, items, q_from, [i for i in idx if i not in at], family))
        for i, best in _timed(pl, items, q_from, at, family).items():
            _one_by_one(pl, lambda tr=items[i], best=best: pl._finish(tr, best))


def _choice_of(pl: Planner, tr: Transition) -> tuple[str, float] | None:
    """The (family, lift) a searched transition chose, if its search found one."""
    for u_from, u_to, family, lift in reversed(pl._choices.get((pl.profile, tr.from_string, tr.to_string), ())):
        if u_from == tr.u_from and u_to == tr.u_to:
            return family, lift
    return None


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
    poses = np.array([pl.pose_on(s, u) for s, u in places])
    if lift_m is not None:
        poses[:, :3] += lift_m[:, None] * pl.rig.crossing.lift_direction[None, :]
    return pl.model.ik_near_batch(pose_to_matrix(poses), q_near)


def _lift_search(pl: Planner, items: list[Transition], q_from: np.ndarray, idx: list[int], family: str) -> dict:
    """`Planner._clear_lift` (from the rig's lift, no warm start) for items[idx] in lockstep:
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
    the path is reachable and keeps the hair clear."""
    if not idx:
        return {}
    trs = [items[i] for i in idx]
    qa = q_from[idx]
    ways, ok = [qa], np.ones(len(idx), dtype=bool)
    if family == "lift_first":
        q_up, reached = _seated(pl, [(tr.from_string, tr.u_from) for tr in trs], qa, lift_m)
        ways.append(q_up)
        ok &= reached
    q_over, reached = _seated(pl, [(tr.to_string, tr.u_to) for tr in trs], _finite(ways[-1], qa), lift_m)
    ways.append(q_over)
    ok &= reached
    q_down, reached = _seated(pl, [(tr.to_string, tr.u_to) for tr in trs], _finite(q_over, qa))
    ways.append(q_down)
    ok &= reached
    if pl.checks:
        clearance = _clearance(pl, trs, [_finite(w, qa) for w in ways])
        ok &= clearance >= MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M
    else:
        clearance = [None] * len(idx)
    labels = LABELS[family]
    return {i: (float(lift_m[k]), [(MoveKind.MOVEJ, w[k], None, label) for w, label in zip(ways[1:], labels)],
                None if clearance[k] is None else float(clearance[k]))
            for k, i in enumerate(idx) if ok[k]}


def _finite(q: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of q (n, 6), fallback's where q is unreached (NaN): any finite path, rejected later."""
    return np.where(np.isnan(q).any(axis=1, keepdims=True), fallback, q)


def _clearance(pl: Planner, trs: list[Transition], ways: list[np.ndarray]) -> np.ndarray:
    """`Planner._clearance` (n,) [m] of the joint paths through waypoints `ways` (k+1 arrays (n, 6))."""
    n, moves, samples = len(trs), len(ways) - 1, CLEARANCE_SAMPLES
    u = np.linspace(0.0, 1.0, samples)
    lines = [qa[:, None, :] + u[None, :, None] * (qb - qa)[:, None, :] for qa, qb in zip(ways, ways[1:])]
    g = pl.geometry
    frog, tip = pl.model.points_batch(np.concatenate(lines, axis=1).reshape(-1, 6), [g.hair_frog_tcp_m, g.hair_tip_tcp_m])
    dist = g.hair_string_distances_between(frog, tip).reshape(n, moves * samples, 4)
    d, last = dist[:, :(moves - 1) * samples], dist[:, (moves - 1) * samples:]  # the reseat is last
    i_from = np.array([tr.from_string.order for tr in trs])
    i_to = np.array([tr.to_string.order for tr in trs])
    rows, strings = np.arange(n), np.arange(4)
    clear_of_from = d[rows, :, i_from] >= MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M  # (n, samples)
    left = np.argmax(clear_of_from, axis=1)
    after = np.arange(d.shape[1])[None, :] >= left[:, None]
    free = np.where(after, d.min(axis=2), np.inf).min(axis=1)
    # before leaving and while landing, the other strings keep their seated distance (or 5 mm)
    others_start = strings[None, :] != i_from[:, None]
    start_floor = np.minimum(d[:, 0, :], MIN_CLEARANCE_M)
    early = np.where(~after[:, :, None] & others_start[:, None, :], d - start_floor[:, None, :], np.inf).min(axis=(1, 2))
    others_end = strings[None, :] != i_to[:, None]
    end_floor = np.minimum(last[:, -1, :], MIN_CLEARANCE_M)
    late = np.where(others_end[:, None, :], last - end_floor[:, None, :], np.inf).min(axis=(1, 2))
    dip = np.minimum(early, late)
    out = np.where(dip < -SEATED_TOLERANCE_M, np.minimum(free, MIN_CLEARANCE_M + dip), free)
    return np.where(clear_of_from.any(axis=1), out, d[rows, :, i_from].max(axis=1))


def _timed(pl: Planner, items: list[Transition], q_from: np.ndarray, found: dict, family: str) -> dict:
    """{i: (total, segments, bound, clearance, lift, family)} of found joint-move paths, as
    `Planner._time`: vectorised where the torque screen passes, else one by one (where that
    fails, the item is left out)."""
    if not found:
        return {}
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
                out[i] = _time_one(pl, items[i], q_from[i], found[i], family)
            except CelloccError:
                pass
            continue
        row = [s[k] for s in segs]
        bound = 0.0
        for sg in row:
            bound += sg.min_time_s
        out[i] = (sum(sg.duration_s for sg in row), row, bound, clearance, lift, family)
    return out


def _time_one(pl: Planner, tr: Transition, q_from: np.ndarray, cand, family: str):
    lift, moves, clearance = cand
    segs, bound = pl._time(tr, moves, [q_from] + [m[1] for m in moves])
    return (sum(sg.duration_s for sg in segs), segs, bound, clearance, lift, family)


def _joint_segments(pl: Planner, qa: np.ndarray, qb: np.ndarray, label: str) -> list[Segment]:
    """`Planner._joint_segment` for rows of qa -> qb (n, 6) [rad]."""
    lim = pl.rig.limits
    period = lim.control_period_s
    delta = qb - qa
    dq = np.abs(delta)
    lead = dq.max(axis=1)
    moving = dq > 1e-12
    safe_dq = np.where(moving, dq, 1.0)
    v_per = np.where(moving, lim.joint_speed_max_rad_s / safe_dq, np.inf).min(axis=1)  # of the path parameter
    a_per = np.where(moving, lim.joint_accel_max_rad_s2 / safe_dq, np.inf).min(axis=1)
    v_joint, a_joint = lead * v_per, lead * a_per
    s = np.linspace(0.0, 1.0, TCP_GAIN_SAMPLES)
    direction = delta / np.where(lead < MIN_DISTANCE, 1.0, lead)[:, None]
    Q = qa[:, None, :] + s[None, :, None] * delta[:, None, :]
    gain = np.linalg.norm(pl.model.tcp_velocity_batch(Q.reshape(-1, 6), np.repeat(direction, len(s), axis=0)),
                          axis=1).reshape(len(qa), len(s))
    v_tcp = lim.tcp_speed_max_m_s / np.maximum(gain, 1e-12)  # per sample, in lead rad/s
    v_tcp_min = v_tcp.min(axis=1)
    v = np.minimum(v_joint, v_tcp_min) * PLAN_MARGIN
    a = a_joint * PLAN_MARGIN
    out = []
    for k in range(len(qa)):
        if lead[k] < MIN_DISTANCE:
            out.append(Segment(MoveKind.MOVEJ, qb[k], None, pl._ticks_up(0.0), label, JOINT_RAMP_FRACTION, 0.0))
            continue
        t_min = float(trapezoid_time(lead[k], v[k], a[k]))
        t_ramp = v[k] / a[k] if lead[k] >= v[k] * v[k] / a[k] else t_min / 2
        if v_tcp_min[k] >= v_joint[k]:
            bound = float(trapezoid_time(1.0, v_per[k], a_per[k]))  # straight_line_time
        else:
            bound = capped_line_time(np.minimum(v_tcp[k], v_joint[k]) / lead[k], a_joint[k] / lead[k])
        duration = max(1, n_ticks(t_min, period)) * period
        out.append(Segment(MoveKind.MOVEJ, qb[k], None, duration, label, float(t_ramp / t_min), bound))
    return out


def _torque_ok(pl: Planner, qa: np.ndarray, segs: list[Segment]) -> np.ndarray:
    """Whether each planned joint move's torques stay within the limits x margin (`Planner._torque_ratio`)."""
    qs, qds, qdds, rows = [], [], [], []
    for k, seg in enumerate(segs):
        lead = float(np.max(np.abs(seg.q_target_rad - qa[k])))
        if lead < MIN_DISTANCE:
            continue
        acc, vel = trapezoid_av(lead, seg.duration_s, seg.ramp_fraction * seg.duration_s)
        prof = move_profile(lead, acc, vel, seg.duration_s)
        t = np.linspace(0.0, seg.duration_s, TORQUE_SAMPLES)
        direction = (seg.q_target_rad - qa[k]) / lead
        qs.append(qa[k] + np.outer(prof.s(t), direction))
        qds.append(np.outer(prof.sd(t), direction))
        qdds.append(np.outer(prof.sdd(t), direction))
        rows.append(k)
    ok = np.ones(len(segs), dtype=bool)
    if rows:
        tau = pl.model.rnea_batch(np.concatenate(qs), np.concatenate(qds), np.concatenate(qdds))
        ratio = np.max(np.abs(tau) / pl.rig.limits.joint_torque_max_n_m, axis=1).reshape(len(rows), TORQUE_SAMPLES)
        ok[rows] = ratio.max(axis=1) <= PLAN_MARGIN
    return ok
