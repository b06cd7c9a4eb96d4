"""Geometry of the performance: poses on the strings, joint targets, lifts, transition paths.

Shared by the timing pass (which needs each transition's duration) and the
lowering pass (which emits its moves), so both use one path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from compiler.batch_planning import plan_batch
from compiler.bow_plan import BowPlan
from compiler.errors import CelloccError, Diagnostic, KinematicsError, Level, RigError, Where
from compiler.ir.common import String
from compiler.ir.motion import MoveKind
from compiler.ir.performance import LiftMove, LiftPlan, Transition
from compiler.kinematics.pose import interpolate_frames, interpolate_pose, pose_to_matrix
from compiler.kinematics.ur5e import MANIPULABILITY_MIN_M3, UR5eModel
from compiler.motion_model import move_profile, movel_distance, n_ticks
# the rules and data the batches share (importers of these names from here keep working)
from compiler.plans import (ANCHOR_CELL, CLEARANCE_SAMPLES, AnchorChoice, Candidate, CellKey, TransitionKey, CLEARANCE_SAMPLING_MARGIN_M,  # noqa: F401
                            JOINT_RAMP_FRACTION, LIFT_STEP_M, MAX_LIFT_M, MIN_BODY_CLEARANCE_M, MIN_CLEARANCE_M,
                            MIN_DISTANCE, PATH_SAMPLES_PER_M, PLAN_MARGIN, STROKE_RAMP_FRACTION,
                            STROKE_RAMP_MAX_S, TCP_GAIN_SAMPLES, TOOL_PATH_SAMPLES, TOOL_RAMP_FRACTIONS,
                            TORQUE_SAMPLES, Segment, TransitionPlan, double_stop_orders, path_clearance,
                            trapezoid_av)
from compiler.rig import Rig
from compiler.sim.cello_geometry import CelloGeometry
from compiler.solids import BodyModel, PathClearance, joint_line, paths_clearance
from compiler.timing.bounds import bang_bang_time, capped_line_time, straight_line_time, trapezoid_time
from compiler.timing.limits import JointLimits
from compiler.timing.topp import min_time


@dataclass
class Planner:
    """Poses and joint targets on the rig; memoises per string and per transition."""

    rig: Rig
    profile: str
    checks: bool = True  # False only for benchmarks: no clearance or torque verification
    model: UR5eModel = field(init=False)
    geometry: CelloGeometry | None = field(init=False)
    bow_plan: BowPlan = field(init=False)
    _limits: JointLimits = field(init=False)  # the rig's, for TOPP-RA
    _q_frog: dict[String, np.ndarray] = field(default_factory=dict)
    _checked_lines: set = field(default_factory=set)
    # memos, each with one key shape
    _poses: dict = field(default_factory=dict)  # (string, u, *contact, partner?) -> TCP pose (6,)
    _pieces: dict = field(default_factory=dict)  # (string, u_lo, u_hi, force, sounding point, partner) -> moves
    _lifts: dict = field(default_factory=dict)  # (string, u rounded to 1e-6, partner?) -> lift (3,) [m] (paper)
    _clipped: dict = field(default_factory=dict)  # (string, u rounded to 1e-6) -> Diagnostic of a clipped lift
    _plans: dict = field(default_factory=dict)  # TransitionKey -> TransitionPlan (the first plan)
    _choices: dict = field(default_factory=dict)  # CellKey -> AnchorChoice, or None: nothing clear at the anchor
    curves: dict = field(default_factory=dict)  # the checks' memo of the strings' bow curves (compiler.checks)
    _solves: list = field(default_factory=lambda: [0])
    line_manipulability: dict = field(default_factory=dict)  # String -> smallest |det J| on its line [m^3]
    body: BodyModel = field(init=False)
    _body: dict = field(default_factory=dict)  # TransitionKey -> PathClearance of its plan (first measured)
    _refused: dict = field(default_factory=dict)  # TransitionKey -> why no path keeps clear of the solids
    _body_notes: dict = field(default_factory=dict)  # TransitionKey -> Diagnostic of its re-plan
    _clear: dict = field(default_factory=dict)  # TransitionKey -> its plan re-planned clear of the solids
    roll_geometry: object = None  # compiler.legato.rolls.geometry_of: the rolls' geometry on this bow plan

    def __post_init__(self) -> None:
        # without the fitted string geometry no crossing can be proven clear: refuse
        try:
            self.geometry = CelloGeometry.from_rig_dict(self.rig.raw)
        except RigError as exc:
            raise RigError(f"{exc.message} (crossing clearance cannot be checked without it; fit it with "
                           f"'cellocc rig check --target {self.rig.path} --write')", path=self.rig.path) from None
        self.bow_plan = BowPlan.from_rig(self.rig)
        lim = self.rig.limits
        self._limits = JointLimits(lim.joint_position_min_rad, lim.joint_position_max_rad, lim.joint_speed_max_rad_s,
                                   lim.joint_accel_max_rad_s2, lim.joint_torque_max_n_m)
        self.model = UR5eModel(self.rig.tool.tcp_pose, self.rig.tool.payload_kg, self.rig.tool.payload_cog_m,
                               self.rig.limits.joint_position_min_rad, self.rig.limits.joint_position_max_rad)
        try:
            self.body = BodyModel(self.rig.raw["cello"], self.geometry, self.model.T_flange_tcp)
        except RigError as exc:
            raise RigError(f"{exc.message} (no move can be proven clear of the cello without it)",
                           path=self.rig.path) from None

    # -- poses and joints --------------------------------------------------
    def pose_on(self, s: String, u: float, force_n: float | None = None, sounding_point_m: float | None = None,
                partner: String | None = None) -> np.ndarray:
        """TCP pose (6,) on string s at bow fraction u, planned in bow coordinates (`BowPlan`; a
        note's force and sounding point, None: the defaults; a double stop with the adjacent
        `partner`: BowPlan.double_stop_poses; memoised; callers must not modify it)."""
        return self.poses_on(s, [u], force_n, sounding_point_m, partner)[0]

    def poses_on(self, s: String, u, force_n: float | None = None, sounding_point_m: float | None = None,
                 partner: String | None = None) -> np.ndarray:
        """`pose_on` for bow fractions u (n,): (n, 6), the ones not memoised yet in one batch."""
        u = [float(x) for x in u]
        at = (() if force_n is None and sounding_point_m is None else (force_n, sounding_point_m)) + \
            (() if partner is None else (partner,))
        todo = sorted({x for x in u if (s, x, *at) not in self._poses})
        if todo:
            b = np.array(todo)
            poses = (self.bow_plan.poses(s, b, force_n, sounding_point_m) if partner is None else
                     self.bow_plan.double_stop_poses(s, partner, b, force_n, sounding_point_m))
            for x, pose in zip(todo, poses):
                pose.flags.writeable = False
                self._poses[(s, x, *at)] = pose
        return np.array([self._poses[(s, x, *at)] for x in u]).reshape(-1, 6)

    def stroke_pieces(self, s: String, u0, u1, force_n: float | None = None,
                      sounding_point_m: float | None = None, partner: String | None = None) -> np.ndarray:
        """The number of straight tool moves (n,) each stroke u0 -> u1 (n,) on s (a double stop with
        `partner`) is lowered to (`BowPlan.pieces`, at a note's force and sounding point; memoised,
        the ones not known yet in one batch)."""
        # a stroke and its reverse run the same chords
        at = (force_n, sounding_point_m, partner)
        keys = [(s, float(min(a, b)), float(max(a, b)), *at)
                for a, b in zip(np.atleast_1d(u0), np.atleast_1d(u1))]
        todo = sorted({k for k in keys if k not in self._pieces}, key=lambda k: k[1:3])
        if todo:
            found = self.bow_plan.pieces(s, np.array([k[1] for k in todo]), np.array([k[2] for k in todo]),
                                         force_n, sounding_point_m, partner)
            self._pieces.update(zip(todo, found.tolist()))
        return np.array([self._pieces[k] for k in keys], dtype=np.int64)

    def bow_length_m(self, s: String) -> float:
        """The length of the bow on s [m of hair]: what a bow fraction of 1 draws."""
        return self.bow_plan.length_m(s)

    def q_ref(self, s: String) -> np.ndarray:
        """The configuration at the frog of s on the branch of the rig's safe pose."""
        if s not in self._q_frog:
            T = pose_to_matrix(self.pose_on(s, 0.0))
            try:
                self._q_frog[s] = self.model.ik_near(T, self.rig.safe_joints_rad)
            except KinematicsError as exc:
                raise KinematicsError(f"string {s.value} frog: {exc.message}", path=self.rig.path) from None
        return self._q_frog[s]

    def q_at(self, pose: np.ndarray, q_near: np.ndarray, what: str, where: Where | None = None) -> np.ndarray:
        try:
            return self.model.ik_near(pose_to_matrix(pose), q_near)
        except KinematicsError as exc:
            raise KinematicsError(f"{what}: {exc.message}", where=where) from None

    def check_line(self, s: String, partner: String | None = None) -> None:
        """The whole frog->tip stroke of s (a double stop with `partner`) is reachable on one IK branch,
        away from singularities."""
        if (s, partner) in self._checked_lines:
            return
        line = s.value + ("" if partner is None else f"+{partner.value} (double stop)")
        n = max(50, int(self.bow_length_m(s) * PATH_SAMPLES_PER_M))
        res = self.model.ik_path(self.poses_on(s, np.linspace(0.0, 1.0, n), partner=partner), self.q_ref(s))
        if res.branch_flips:
            raise KinematicsError(f"string {line}: the IK branch flips along the bow line at "
                                  f"u={res.branch_flips[0] / (n - 1):.3f}", path=self.rig.path)
        if partner is None:
            self.line_manipulability[s] = res.min_manipulability
        if res.min_manipulability < MANIPULABILITY_MIN_M3:
            raise KinematicsError(f"string {line}: near-singular at u={res.argmin_manipulability / (n - 1):.3f} "
                                  f"(manipulability {res.min_manipulability:.4f} < {MANIPULABILITY_MIN_M3})",
                                  path=self.rig.path)
        self._checked_lines.add((s, partner))

    # -- lifts ----------------------------------------------------------------
    def lift_vector(self, s: String, u: float, clearance_m: float | None = None,
                    partner: String | None = None) -> np.ndarray:
        """Base-frame lift (3,) [m] off string s at u: `clearance_m` (default: the rig's) along the
        rig's lift direction (default profile) or the paper's Delta_out, shortened to what the arm
        reaches with a margin (paper)."""
        c = self.rig.crossing
        if self.profile == "default":
            return c.lift_direction * (c.clearance_m if clearance_m is None else clearance_m)
        key = (s, round(u, 6)) + (() if partner is None else (partner,))
        if key in self._lifts:
            return self._lifts[key]
        full = np.asarray(c.paper_lift_m, dtype=float)
        length = float(np.linalg.norm(full))
        direction = full / length
        base = self.pose_on(s, u, partner=partner)
        margin = c.reach_margin_m

        def ok(dist: float) -> bool:
            p = base.copy()
            p[:3] += direction * (dist + margin)
            return self.model.reachable(pose_to_matrix(p))

        if ok(length):
            vec = full
        else:
            lo, hi = 0.0, length
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if ok(mid) else (lo, mid)
            vec = direction * lo
            self._clipped[(s, round(u, 6))] = Diagnostic(
                Level.WARNING, "paper-lift-clipped",
                f"the paper's {length:.2f} m lift is out of reach from {s.value} at u={u:.2f}: lifted "
                f"{lo:.3f} m along it ({margin * 1000:.0f} mm reach margin)")
        self._lifts[key] = vec
        return vec

    def lift_diagnostics(self, transitions) -> list[Diagnostic]:
        """The clipped lifts (profile paper) at the places these transitions leave and land, once
        each: the sizing rounds and trial plans lift at places the program never visits."""
        out, seen = [], set()
        for tr in transitions:
            key = TransitionKey.of(tr)
            note = self._body_notes.get(key)
            if note is not None and key not in seen:
                seen.add(key)
                out.append(note)
            for place in ((tr.from_string, round(tr.u_from, 6)), (tr.to_string, round(tr.u_to, 6))):
                d = self._clipped.get(place)
                if d is not None and place not in seen:
                    seen.add(place)
                    out.append(d)
        return out

    def lifted(self, s: String, u: float, clearance_m: float | None = None, contact=(None, None),
               partner: String | None = None) -> np.ndarray:
        p = self.pose_on(s, u, *contact, partner=partner).copy()
        p[:3] += self.lift_vector(s, u, clearance_m, partner)
        return p

    # -- transitions ----------------------------------------------------------
    def transition(self, tr: Transition) -> TransitionPlan:
        """The fastest lift-across-reseat that keeps the hair clear of the strings (memoised).

        A transition takes the path family and lift found by a full search at the centre of its
        bucket of the bow (`anchor`, `anchor_choice`), planned for its own place (`_from_choice`);
        only where that family cannot clear the strings here is it searched afresh (`_search`:
        every family, with growing lifts). The geometry is checked for clearance first, and
        only clear candidates are timed. Each joint segment is the time-optimal trapezoid on
        its straight joint line (the stops between segments are the price of a path the
        controller executes exactly), slowed where the joint torques would exceed the limits.

        A plan depends on the transition alone, not on what was planned before: a tempo
        search's trial plans are those a fresh compile at that tempo makes. `prepare` plans a
        round's transitions at once by the same rules.
        """
        key = TransitionKey.of(tr)
        if key in self._plans:
            return self._plans[key]
        tr = self.canonical(tr)
        if self.profile != "default":  # one path family, whatever the lift: nothing to choose
            return self._finish(tr, self._search(tr, self.q_from(tr)))
        choice = self.anchor_choice(tr)
        if key in self._plans:  # the anchor itself: planned by its search
            return self._plans[key]
        if TransitionKey.of(self.anchor(tr)) == key:  # the anchor, whose full search found nothing
            return self._finish(tr, None)
        q_from = self.q_from(tr)
        best = None if choice is None else self._from_choice(tr, q_from, choice)
        if best is None:
            best = self._search(tr, q_from)
        return self._finish(tr, best)

    @staticmethod
    def canonical(tr: Transition) -> Transition:
        """tr with its bow places rounded as the memo's key rounds them: transitions that share a
        plan are planned (and bucketed) at the same places, whichever comes first."""
        u_from, u_to = round(tr.u_from, 9), round(tr.u_to, 9)
        return tr if (u_from, u_to) == (tr.u_from, tr.u_to) else tr.at(u_from, u_to)

    def prepare(self, transitions, body: bool = True) -> None:
        """Plan every transition of a round not planned yet, the common cases as numpy batches;
        body: and check their paths against the cello's solids (`check_bodies`)."""
        transitions = list(transitions)
        plan_batch(self, transitions)
        if body:
            self.check_bodies(transitions)

    # -- the cello's solids ---------------------------------------------------
    def move_paths(self, q_from: np.ndarray, segments) -> list[np.ndarray]:
        """Joint samples of each segment's path from q_from: a joint move's straight line, a tool
        move's IK path (the controller's incremental IK)."""
        paths, q = [], q_from
        for sg in segments:
            if sg.kind is MoveKind.MOVEJ:
                paths.append(joint_line(q, sg.q_target_rad))
            else:
                paths.append(sg.path_rad if sg.path_rad is not None
                             else self._tool_path(q, sg.pose_target, sg.label).q)
            q = sg.q_target_rad
        return paths

    def _plans_clearance(self, plans: list[tuple[np.ndarray, tuple]]) -> list[PathClearance]:
        """The PathClearance of whole transitions, each (q_from, segments), in one batch."""
        paths, owner = [], []
        for i, (q_from, segs) in enumerate(plans):
            for p in self.move_paths(q_from, segs):
                paths.append(p)
                owner.append(i)
        found = paths_clearance(self.body, paths, MIN_BODY_CLEARANCE_M)
        out = [PathClearance(np.inf, np.inf, -1)] * len(plans)
        for i, c in zip(owner, found):
            o = out[i]
            out[i] = PathClearance(min(o.min_m, c.min_m), min(o.lower_m, c.lower_m),
                                   c.pair if c.min_m < o.min_m else o.pair)
        return out

    def check_bodies(self, transitions) -> None:
        """Check the plans of these transitions against the cello's solids, the stand and the floor
        (one batch); re-plan those that come closer than MIN_BODY_CLEARANCE_M (`_replan_clear`)."""
        if not self.checks:
            return
        todo: dict[tuple, Transition] = {}
        for tr in transitions:
            key = TransitionKey.of(tr)
            if key not in self._body and key not in todo and key in self._plans:
                todo[key] = self.canonical(tr)
        if not todo:
            return
        trs = list(todo.values())
        q_from = [self.q_from(tr) for tr in trs]
        found = self._plans_clearance([(q, self._plans[k].segments) for q, k in zip(q_from, todo)])
        for (key, tr), q, c in zip(todo.items(), q_from, found):
            self._body[key] = c
            if c.lower_m < MIN_BODY_CLEARANCE_M:
                self._replan_clear(tr, q, c)

    def checked(self, tr: Transition) -> TransitionPlan:
        """tr's plan as the program runs it: checked against the cello's solids and re-planned where
        too near (`transition` stays the first plan, which the estimating rounds read)."""
        self.body_clearance(tr)
        return self._clear.get(TransitionKey.of(tr)) or self.transition(tr)

    def joint_move_clear(self, q_from: np.ndarray, q_to: np.ndarray) -> bool:
        """Whether the straight joint move keeps the arm and bow MIN_BODY_CLEARANCE_M from the cello's
        solids (always, with the checks off)."""
        if not self.checks:
            return True
        return paths_clearance(self.body, [joint_line(q_from, q_to)], MIN_BODY_CLEARANCE_M)[0].lower_m \
            >= MIN_BODY_CLEARANCE_M

    def body_clearance(self, tr: Transition) -> PathClearance:
        """The PathClearance of tr's plan (checked, and re-planned, first if need be); KinematicsError
        where no path keeps clear."""
        key = TransitionKey.of(tr)
        if not self.checks:
            return PathClearance(np.inf, np.inf, -1)
        if key not in self._body:
            self.transition(tr)
            self.check_bodies([tr])
        if key in self._refused:
            raise KinematicsError(self._refused[key])
        return self._body[key]

    def contact_text(self, c: PathClearance) -> str:
        """Which part comes how near which solid, for diagnostics."""
        part, solid = self.body.pair_names[c.pair] if c.pair >= 0 else ("bow", "cello")
        depth = (f"{-c.min_m * 1000:.1f} mm inside" if c.min_m < 0 else
                 f"within {max(c.lower_m, 0.0) * 1000:.1f} mm of")
        return f"the {part} {depth} the {solid}"

    def _replan_clear(self, tr: Transition, q_from: np.ndarray, was: PathClearance) -> None:
        """Another lift or path family for a transition whose plan comes too near the cello's solids:
        each family's lifts from the rig's up to MAX_LIFT_M, the first clear of strings and solids
        kept, the fastest family's plan taken. Where none is clear the refusal is kept, for
        body_clearance to raise (with the note, by the timing pass)."""
        key = TransitionKey.of(tr)
        families = ("direct", "lift_first", "cartesian") if self.profile == "default" else ("paper",)
        best = None
        for family in families:
            lift = self.rig.crossing.clearance_m
            while True:
                try:
                    found = self._attempt(tr, q_from, lift, family)
                    timed = None if found is None else self.timed(q_from, found, family)
                except CelloccError:
                    timed = None
                if timed is not None:
                    c = self._plans_clearance([(q_from, timed.segments)])[0]
                    if c.lower_m >= MIN_BODY_CLEARANCE_M:
                        if best is None or timed.total_s < best[0].total_s:
                            best = (timed, c)
                        break
                if lift >= MAX_LIFT_M - 1e-9 or self.profile != "default":
                    break
                lift = min(MAX_LIFT_M, lift * 1.25)
        where = f"{tr.kind.value} {tr.from_string.value}->{tr.to_string.value} at u={tr.u_from:.2f}"
        if best is None:
            self._refused[key] = (f"{where}: {self.contact_text(was)}; no path family with a lift up to "
                                  f"{MAX_LIFT_M * 1000:.0f} mm keeps the arm and bow clear of the cello")
            return
        timed, c = best
        first = self._plans[key]
        self._clear[key] = self._finish(tr, timed)
        self._plans[key] = first  # the estimates keep the first plan: what they return never depends on the checks' order
        self._body[key] = c
        self._body_notes[key] = Diagnostic(
            Level.INFO, "replanned-clear",
            f"{where}: the planned path took {self.contact_text(was)}: re-planned as {timed.family} with a "
            f"{timed.lift_m * 1000:.0f} mm lift, {c.lower_m * 1000:.1f} mm clear")

    def anchor(self, tr: Transition) -> Transition:
        """The transition between the same strings at the centres of tr's bucket."""
        cell = CellKey.of(tr)
        return tr.at(min(1.0, cell.i_from * ANCHOR_CELL), min(1.0, cell.i_to * ANCHOR_CELL))

    def anchor_choice(self, tr: Transition) -> AnchorChoice | None:
        """(family, lift) of the full search at tr's anchor (memoised per bucket, the anchor's plan
        with it), or None where nothing clears the strings there."""
        key = CellKey.of(tr)
        if key not in self._choices:
            a = self.anchor(tr)
            try:
                best = self._search(a, self.q_from(a))
            except CelloccError:
                best = None
            self.set_anchor_choice(a, best)
        return self._choices[key]

    def set_anchor_choice(self, anchor: Transition, best) -> None:
        """Memoise an anchor's search result (a Candidate) or None."""
        self._choices[CellKey.of(anchor)] = None if best is None else AnchorChoice(best.family, best.lift_m)
        if best is not None and TransitionKey.of(anchor) not in self._plans:
            try:
                self._finish(anchor, best)
            except CelloccError:
                pass

    def q_from(self, tr: Transition) -> np.ndarray:
        """Joints (6,) [rad] of the seated bow a transition leaves."""
        return self.q_at(self.pose_on(tr.from_string, tr.u_from, *tr.from_contact, partner=tr.from_double_stop),
                         self.q_ref(tr.from_string),
                         f"{tr.kind.value} start")

    def _search(self, tr: Transition, q_from: np.ndarray):
        """Every path family at its smallest clear lift, the fastest kept:
        a Candidate, or None."""
        best = None
        families = ("direct", "lift_first", "cartesian") if self.profile == "default" else ("paper",)
        for family in families:
            found = self._clear_lift(tr, q_from, family)
            if found is None:
                continue
            # the closed-form bound screens out candidates that cannot beat the best one
            if best is None or self._analytic_time([q_from] + [m[1] for m in found[1]]) < best.total_s:
                timed = self.timed(q_from, found, family)
                if best is None or timed.total_s < best.total_s:
                    best = timed
            if best is not None and best.lift_m <= self.rig.crossing.clearance_m + 1e-9:
                break  # cleared at the rig's own lift: a path with more stops is not faster
        return best

    def _finish(self, tr: Transition, best) -> TransitionPlan:
        """The memoised plan of a found Candidate."""
        if best is None:
            raise KinematicsError(
                f"{tr.kind.value} {tr.from_string.value}->{tr.to_string.value} at u={tr.u_from:.2f}: no path "
                f"keeps the hair {MIN_CLEARANCE_M * 1000:.0f} mm from every string with a lift up to "
                f"{MAX_LIFT_M * 1000:.0f} mm")
        total, segs, bound, clearance, lift, _ = best
        if total < bound - 1e-9:
            raise KinematicsError(f"internal: {tr.kind.value} planned in {total:.3f} s, below its bound {bound:.3f} s")
        plan = TransitionPlan(tuple(segs), total, bound, lift, clearance, self._limits, self._solves)
        self._plans[TransitionKey.of(tr)] = plan
        return plan

    def _from_choice(self, tr: Transition, q_from: np.ndarray, choice: AnchorChoice):
        """The anchor's path family and lift, planned for tr exactly (one LIFT_STEP_M lower where that
        is clear too); if that lift is not clear here, the smallest clear lift of that family.
        None: nothing of that family is clear here.

        The best family and lift change slowly along the bow: on the 2,000-note benchmark an
        anchor's choice is as fast as a fresh search in the median, at a fraction of its cost."""
        family, lift = choice
        found = self._attempt(tr, q_from, lift, family)
        # the lift needed changes along the bow: take a step less where that is clear too
        lower = (self._attempt(tr, q_from, max(self.rig.crossing.clearance_m, lift - LIFT_STEP_M), family)
                 if found is not None and lift > self.rig.crossing.clearance_m + 1e-9 else None)
        found = lower or found or self._clear_lift(tr, q_from, family)
        return None if found is None else self.timed(q_from, found, family)

    def timed(self, q_from: np.ndarray, found, family: str):
        """A found (lift, moves, clearance) timed: a Candidate."""
        lift, moves, clearance = found
        segs, bound = self._time(moves, [q_from] + [m[1] for m in moves])
        return Candidate(sum(sg.duration_s for sg in segs), segs, bound, clearance, lift, family)

    def _attempt(self, tr: Transition, q_from: np.ndarray, lift: float, family: str):
        """(lift, moves, clearance) if `family` at `lift` keeps the hair clear, else None."""
        try:
            moves = self._transition_path(tr, q_from, lift, family)
        except KinematicsError:
            if self.profile == "paper":
                raise
            return None  # out of reach or a branch flip at this lift
        clearance = self._clearance(tr, q_from, moves)
        ok = (clearance is None or clearance >= MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M
              or self.profile == "paper")
        return (lift, moves, clearance) if ok else None

    def _clear_lift(self, tr: Transition, q_from: np.ndarray, family: str):
        """(lift, moves, clearance) with the smallest lift (to LIFT_STEP_M) at which `family` keeps
        the hair clear, or None. Lifts grow geometrically from the rig's, then the last step is
        bisected."""
        lo, lift = 0.0, self.rig.crossing.clearance_m
        while True:
            found = self._attempt(tr, q_from, lift, family)
            if found is not None or lift >= MAX_LIFT_M - 1e-9:
                break
            lo, lift = lift, min(MAX_LIFT_M, lift * 1.5)
        if found is not None and lo > 0.0:
            hi = lift
            while hi - lo > LIFT_STEP_M:
                mid = 0.5 * (lo + hi)
                trial = self._attempt(tr, q_from, mid, family)
                if trial is not None:
                    found, hi = trial, mid
                else:
                    lo = mid
        return found

    def _transition_path(self, tr: Transition, q_from: np.ndarray, lift_m: float, family: str):
        """The moves [(kind, q_target, pose_target or None, label)] of a transition lifting `lift_m`.

        direct: one joint move straight to above the target, then down (fastest);
        lift_first: up off the string, across, down (where swinging the bow from the
        string would sweep the hair through another string, near the tip);
        cartesian: up, across as a straight tool move (the bow turns about its own
        place, as a cellist's does), down; paper: the paper's lift, across, reseat."""
        down = self.pose_on(tr.to_string, tr.u_to, *tr.to_contact, partner=tr.to_double_stop)
        if family == "paper":
            up = self.lifted(tr.from_string, tr.u_from, contact=tr.from_contact, partner=tr.from_double_stop)
            over = self.lifted(tr.to_string, tr.u_to, contact=tr.to_contact, partner=tr.to_double_stop)
            q_up = self._tool_path_end(q_from, up, "lift")
            q_over = self.q_at(over, q_up, f"above {tr.to_string.value}")
            q_down = self._tool_path_end(q_over, down, "reseat")
            return [(MoveKind.MOVEL, q_up, up, "lift"), (MoveKind.MOVEJ, q_over, None, "across"),
                    (MoveKind.MOVEL, q_down, down, "reseat")]
        over = self.lifted(tr.to_string, tr.u_to, lift_m, tr.to_contact, tr.to_double_stop)
        if family == "direct":
            q_over = self.q_at(over, q_from, f"above {tr.to_string.value}")
            q_down = self.q_at(down, q_over, f"reseat on {tr.to_string.value}")
            return [(MoveKind.MOVEJ, q_over, None, "across"), (MoveKind.MOVEJ, q_down, None, "reseat")]
        up = self.lifted(tr.from_string, tr.u_from, lift_m, tr.from_contact, tr.from_double_stop)
        q_up = self.q_at(up, q_from, f"lift off {tr.from_string.value}")
        if family == "lift_first":
            q_over = self.q_at(over, q_up, f"above {tr.to_string.value}")
            across = (MoveKind.MOVEJ, q_over, None, "across")
        else:
            q_over = self._tool_path_end(q_up, over, "across")
            across = (MoveKind.MOVEL, q_over, over, "across")
        q_down = self.q_at(down, q_over, f"reseat on {tr.to_string.value}")
        return [(MoveKind.MOVEJ, q_up, None, "lift"), across, (MoveKind.MOVEJ, q_down, None, "reseat")]

    def _tool_path(self, q_from: np.ndarray, pose_to: np.ndarray, label: str):
        """The controller's incremental IK along a straight tool move; KinematicsError on a flip."""
        res = self.model.ik_path(interpolate_pose(self.model.fk(q_from), pose_to, np.linspace(0, 1, TOOL_PATH_SAMPLES)),
                                 q_from)
        if res.branch_flips:
            raise KinematicsError(f"{label}: the IK branch flips along the straight tool move")
        return res

    def _tool_path_end(self, q_from: np.ndarray, pose_to: np.ndarray, label: str) -> np.ndarray:
        return self._tool_path(q_from, pose_to, label).q[-1]

    def _analytic_time(self, waypoints: list[np.ndarray]) -> float:
        """A lower bound on any rest-to-rest path through the waypoints: each joint alone, bang-bang."""
        lim = self.rig.limits
        return sum(bang_bang_time(qb - qa, lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2)
                   for qa, qb in zip(waypoints, waypoints[1:]))

    def _time(self, moves, waypoints: list[np.ndarray]) -> tuple[list[Segment], float]:
        segs = []
        for (kind, q_to, pose_to, label), q_a in zip(moves, waypoints):
            if kind is MoveKind.MOVEJ:
                segs.append(self._joint_segment(q_a, q_to, label))
            else:
                segs.append(self._tool_segment(q_a, q_to, pose_to, label))
        return self._lower_bound(segs, np.array(waypoints))

    def _clearance(self, tr: Transition, q_from: np.ndarray, moves) -> float | None:
        """Smallest hair-string distance [m] while the bow is off the strings (`path_clearance`)."""
        if self.geometry is None or not self.checks:
            return None
        u = np.linspace(0.0, 1.0, CLEARANCE_SAMPLES)
        frames = []
        q_a, pose_a = q_from, self.model.fk(q_from)
        for kind, q_b, pose_b, _ in moves:
            if kind is MoveKind.MOVEL:  # straight in tool space
                frames.append(pose_to_matrix(interpolate_pose(pose_a, pose_b, u)))
            else:  # straight in joint space
                frames.append(self.model.fk_batch(q_a + np.outer(u, q_b - q_a)))
            q_a, pose_a = q_b, (pose_b if pose_b is not None else self.model.fk(q_b))
        T = np.concatenate(frames)
        dist = self.geometry.hair_string_distances(T)[None]  # one call for the whole path
        return float(path_clearance(self.bow_plan, dist, lambda rows, idx: T[idx], np.array([tr.from_string.order]),
                                    np.array([tr.to_string.order]), (len(moves) - 1) * CLEARANCE_SAMPLES,
                                    *double_stop_orders([tr]))[0])

    def _ticks_up(self, t_s: float) -> float:
        """t_s rounded up to whole controller ticks, at least one."""
        period = self.rig.limits.control_period_s
        return max(1, n_ticks(t_s, period)) * period

    def _joint_segment(self, q_from: np.ndarray, q_to: np.ndarray, label: str) -> Segment:
        """Time-optimal rest-to-rest move on the straight joint line within the joint limits and
        the TCP speed limit (each x PLAN_MARGIN); its min_time_s is the line's minimum time at
        the full limits, the TCP limit included."""
        lim = self.rig.limits
        dq = np.abs(q_to - q_from)
        lead = float(dq.max())
        if lead < MIN_DISTANCE:
            return Segment(MoveKind.MOVEJ, q_to, None, self._ticks_up(0.0), label, JOINT_RAMP_FRACTION, 0.0)
        moving = dq > 1e-12
        # shared path parameter: the tightest joint caps its speed and acceleration
        v_joint = lead * float(np.min(lim.joint_speed_max_rad_s[moving] / dq[moving]))
        a_joint = lead * float(np.min(lim.joint_accel_max_rad_s2[moving] / dq[moving]))
        # TCP speed along the line is |J(q) dq/ds| * sd: cap sd where the TCP is fastest
        direction = (q_to - q_from) / lead
        gain = np.array([np.linalg.norm(self.model.jacobian(q_from + si * (q_to - q_from))[:3] @ direction)
                         for si in np.linspace(0.0, 1.0, TCP_GAIN_SAMPLES)])
        v_tcp = lim.tcp_speed_max_m_s / np.maximum(gain, 1e-12)  # per sample, in lead rad/s
        v, a = min(v_joint, float(v_tcp.min())) * PLAN_MARGIN, a_joint * PLAN_MARGIN
        t_min = float(trapezoid_time(lead, v, a))
        t_ramp = v / a if lead >= v * v / a else t_min / 2
        bound = (straight_line_time(q_to - q_from, lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2)
                 if v_tcp.min() >= v_joint
                 else capped_line_time(np.minimum(v_tcp, v_joint) / lead, a_joint / lead))
        return Segment(MoveKind.MOVEJ, q_to, None, self._ticks_up(t_min), label, t_ramp / t_min, bound)

    def tool_move(self, q_from: np.ndarray, pose_to: np.ndarray, label: str, min_s: float) -> Segment:
        """A straight tool move (a seat, lift or reseat) with half-time ramps that takes at least
        `min_s`, longer if the joint limits need it (no lower bound is reported for these)."""
        res = self._tool_path(q_from, pose_to, label)
        T = self._shortest_tool_time(q_from, res.q, pose_to, (0.5,), self._ticks_up(min_s), label)[0]
        return Segment(MoveKind.MOVEL, res.q[-1], pose_to, self._ticks_up(T), label, 0.5)

    def tool_moves(self, q_from: np.ndarray, poses_to: np.ndarray, labels: list[str], min_s: float) -> list[Segment]:
        """`tool_move` for k moves at once, q_from (k, 6) [rad] to poses_to (k, 6): the IK paths in
        one batch (UR5eModel.ik_paths_batch), and one by one where the batch cannot follow them."""
        if not len(q_from):
            return []
        u = np.linspace(0.0, 1.0, TOOL_PATH_SAMPLES)
        T = interpolate_frames(self.model.fk_batch(q_from), pose_to_matrix(poses_to), u)
        path, flips, done = self.model.ik_paths_batch(T, q_from)
        start = self._ticks_up(min_s)
        out = []
        for k, label in enumerate(labels):
            if not done[k] or flips[k].any():  # raises there, or follows what the batch cannot
                out.append(self.tool_move(q_from[k], poses_to[k], label, min_s))
                continue
            t = self._shortest_tool_time(q_from[k], path[k], poses_to[k], (0.5,), start, label)[0]
            out.append(Segment(MoveKind.MOVEL, path[k][-1], poses_to[k], self._ticks_up(t), label, 0.5))
        return out

    def _tool_segment(self, q_from: np.ndarray, q_to: np.ndarray | None, pose_to: np.ndarray, label: str) -> Segment:
        """A straight tool move (movel): the shortest trapezoid in tool space whose joint speeds,
        joint accelerations and TCP speed stay within the limits x margin on its IK path.
        q_to: the joint target, or None for the end of the controller's incremental IK path."""
        res = self._tool_path(q_from, pose_to, label)
        # TOPP-RA's minimum time (the bound) waits until a plan's bound is read: no trapezoid beats
        # it, and on the benchmark's 157 tool moves the closed form was 1.07-1.49x of it
        period = self.rig.limits.control_period_s
        T, ramp = min(zip(self._shortest_tool_time(q_from, res.q, pose_to, TOOL_RAMP_FRACTIONS, period, label),
                          TOOL_RAMP_FRACTIONS))
        q_end = res.q[-1] if q_to is None else q_to
        return Segment(MoveKind.MOVEL, q_end, pose_to, self._ticks_up(T), label, ramp, None, res.q)

    def _shortest_tool_time(self, q_from: np.ndarray, q_path: np.ndarray, pose_to: np.ndarray,
                            ramps: tuple[float, ...], start_s: float, label: str) -> list[float]:
        """Shortest duration >= start_s [s], for each ramp fraction in `ramps`, of a trapezoid along
        the IK path q_path (n, 6) that keeps joint speeds, accelerations and the TCP speed within
        the limits x margin, at 4n samples of the move.

        Closed form: stretched to last T, the profile's speeds scale with 1/T and its
        accelerations with 1/T^2 (motion_model), so each limit gives its own least T."""
        lim = self.rig.limits
        dist, _ = movel_distance(self.model.fk(q_from), pose_to)
        u = np.linspace(0.0, 1.0, len(q_path))
        d1 = np.gradient(q_path, u, axis=0)  # dq/du
        d2 = np.gradient(d1, u, axis=0)
        tau = np.linspace(0.0, 1.0, 4 * len(u))
        out = []
        for ramp in ramps:
            a, v = trapezoid_av(1.0, 1.0, ramp)  # the profile of a unit-duration move, in u per second
            prof = move_profile(1.0, a, v, 1.0)
            uu, ud, udd = prof.s(tau), prof.sd(tau)[:, None], prof.sdd(tau)[:, None]
            g1 = np.stack([np.interp(uu, u, d1[:, j]) for j in range(6)], axis=1)
            g2 = np.stack([np.interp(uu, u, d2[:, j]) for j in range(6)], axis=1)
            t_speed = float(np.max(np.abs(g1 * ud) / (lim.joint_speed_max_rad_s * PLAN_MARGIN)))
            t_accel = math.sqrt(float(np.max(np.abs(g1 * udd + g2 * ud ** 2)
                                             / (lim.joint_accel_max_rad_s2 * PLAN_MARGIN))))
            t_tcp = v * dist / (lim.tcp_speed_max_m_s * PLAN_MARGIN)
            T = max(start_s, t_speed, t_accel, t_tcp)
            if not math.isfinite(T) or T > 60.0:
                raise KinematicsError(f"{label}: no timing of the straight tool move keeps the joints in their limits")
            out.append(T)
        return out

    def _torque_ratio(self, q_from: np.ndarray, seg: Segment) -> float:
        """Largest |tau| / tau_max (RNEA, gravity and payload) along a planned joint move."""
        lead = float(np.max(np.abs(seg.q_target_rad - q_from)))
        if lead < MIN_DISTANCE:
            return 0.0
        a, v = trapezoid_av(lead, seg.duration_s, seg.ramp_fraction * seg.duration_s)
        prof = move_profile(lead, a, v, seg.duration_s)
        t = np.linspace(0.0, seg.duration_s, TORQUE_SAMPLES)
        direction = (seg.q_target_rad - q_from) / lead
        q = q_from + np.outer(prof.s(t), direction)
        tau = self.model.rnea_batch(q, np.outer(prof.sd(t), direction), np.outer(prof.sdd(t), direction))
        return float(np.max(np.abs(tau) / self.rig.limits.joint_torque_max_n_m))

    def _torque_safe(self, q_from: np.ndarray, seg: Segment) -> tuple[Segment, bool]:
        """The segment, slowed until its torques are within the limits x margin; (segment, slowed)."""
        slowed = False
        for _ in range(8):
            ratio = self._torque_ratio(q_from, seg)
            if ratio <= PLAN_MARGIN:
                return seg, slowed
            slowed = True
            seg = replace(seg, duration_s=self._ticks_up(seg.duration_s * math.sqrt(ratio / PLAN_MARGIN) * 1.02))
        raise KinematicsError(f"{seg.label}: the joint torques stay above the limits however slowly it moves "
                              f"({ratio:.2f} of the limit): gravity alone is too much here")

    def _lower_bound(self, segs: list[Segment], waypoints: np.ndarray) -> tuple[list[Segment], float]:
        """(segments made torque-safe, minimum time [s] of the transition's path as far as known
        here: straight tool moves add theirs in TransitionPlan.lower_bound_s).

        The path is straight joint (or tool) segments, rest to rest; each segment's minimum time
        at the full limits comes with it (see Segment.min_time_s).
        Torques are screened on the planned trapezoids (RNEA); where they bind, TOPP-RA with the
        torque constraint gives that segment's bound."""
        lim = self._limits
        bound = 0.0
        out = []
        for seg, qa, qb in zip(segs, waypoints, waypoints[1:]):
            analytic = seg.min_time_s
            if seg.kind is MoveKind.MOVEJ and self.checks:
                seg, slowed = self._torque_safe(qa, seg)
                if slowed:
                    res = min_time(np.array([qa, qb]), lim, model=self.model, margin=1.0)
                    self._solves[0] += 1
                    analytic = max(analytic, res.duration_s if res.ok else analytic)
            if analytic is not None:  # a straight tool move's is found with the plan's bound
                bound += analytic
            out.append(seg)
        return out, bound

    @property
    def toppra_solves(self) -> int:
        return self._solves[0]

    def duration_s(self, tr: Transition) -> tuple[float, float | None]:
        """TransitionTimer protocol for the timing pass: the plan, checked against the cello's solids."""
        plan = self.checked(tr)
        return plan.duration_s, plan.lower_bound_s

    def lift_plan(self, tr: Transition) -> LiftPlan:
        """TransitionTimer protocol: tr's plan as the program runs it (`checked`), as IR data."""
        plan = self.checked(tr)
        return LiftPlan(tuple(LiftMove(sg.kind, sg.q_target_rad, sg.pose_target, sg.duration_s, sg.label,
                                       sg.ramp_fraction) for sg in plan.segments),
                        plan.duration_s, plan.lift_m, plan.min_clearance_m,
                        self.body_clearance(tr).min_m if self.checks else None)


@dataclass(frozen=True)
class EstimatingTimer:
    """A TransitionTimer for the sizing rounds and the tempo search: a transition takes the time
    planned for its anchor (the same strings at the centres of its ANCHOR_CELL bucket of the
    bow; its own, where the anchor has no path). The final round of every compile is timed by
    the Planner itself, exactly."""

    planner: Planner

    def prepare(self, transitions) -> None:
        """Plan, as one batch, the anchors not planned yet."""
        self.planner.prepare({CellKey.of(tr): self.planner.anchor(tr) for tr in transitions}.values(),
                             body=False)

    def lift_plan(self, tr: Transition) -> None:
        """None: an estimating round is never lowered."""
        return None

    def duration_s(self, tr: Transition) -> tuple[float, float | None]:
        """(the anchor's duration, None): an estimate has no bound."""
        try:
            return self.planner.transition(self.planner.anchor(tr)).duration_s, None
        except CelloccError:
            return self.planner.transition(tr).duration_s, None
