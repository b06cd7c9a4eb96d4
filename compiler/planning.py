"""Geometry of the performance: poses on the strings, joint targets, lifts, transition paths.

Shared by the timing pass (which needs each transition's duration) and the
lowering pass (which emits its moves), so both use one path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from compiler.errors import Diagnostic, KinematicsError, Level, Where
from compiler.ir.common import String
from compiler.ir.motion import MoveKind
from compiler.ir.performance import Transition
from compiler.kinematics.pose import interpolate_pose, pose_to_matrix
from compiler.kinematics.ur5e import MANIPULABILITY_MIN_M3, UR5eModel
from compiler.rig import Rig
from compiler.timing.limits import JointLimits
from compiler.timing.bounds import straight_line_time
from compiler.timing.topp import min_time

# Samples per metre when a straight tool path is checked for reach and IK branch.
PATH_SAMPLES_PER_M = 400
# Fraction of a stroke's time spent speeding up (and again slowing down), at
# most STROKE_RAMP_MAX_S: the bow speed is constant over half the note or more.
STROKE_RAMP_FRACTION = 0.25
STROKE_RAMP_MAX_S = 0.25
# A movej with `t=` given: ramp time as a fraction of the move (trapezoid 1/3-1/3-1/3).
JOINT_RAMP_FRACTION = 1.0 / 3.0
# Planned motions use this fraction of the rig's speed and acceleration limits.
PLAN_MARGIN = 0.95
# A movel's tool-space trapezoid is slower than TOPP-RA's profile on the same path.
TOOL_MOVE_SLACK = 1.25
# TOPP-RA's torque check runs at this fraction of the limits (it enforces them at gridpoints only).
TORQUE_CHECK_MARGIN = 0.95
MIN_DISTANCE = 1e-7  # [m] or [rad]: below this a move is a wait


def trapezoid_av(distance: float, duration_s: float, ramp_s: float) -> tuple[float, float]:
    """(a, v) of a trapezoid covering `distance` in exactly `duration_s` with ramps of `ramp_s`."""
    ramp_s = min(ramp_s, duration_s / 2.0)
    v = distance / (duration_s - ramp_s)
    return v / ramp_s, v


def trapezoid_time(distance: float, a: float, v: float) -> float:
    """Rest-to-rest time [s] of a trapezoid (or triangle) profile with accel a and cruise v."""
    if distance <= 0:
        return 0.0
    if distance >= v * v / a:
        return distance / v + v / a
    return 2.0 * math.sqrt(distance / a)


@dataclass(frozen=True, slots=True)
class Segment:
    """One move of a planned motion."""

    kind: MoveKind
    q_target_rad: np.ndarray
    pose_target: np.ndarray | None
    duration_s: float  # on the controller's tick grid
    label: str
    ramp_fraction: float  # of duration_s spent accelerating (and again decelerating)


@dataclass(frozen=True, slots=True)
class TransitionPlan:
    segments: tuple[Segment, ...]
    duration_s: float
    lower_bound_s: float | None
    lift_m: float


@dataclass
class Planner:
    """Poses and joint targets on the rig; memoises per string and per transition."""

    rig: Rig
    profile: str
    model: UR5eModel = field(init=False)
    diags: list[Diagnostic] = field(default_factory=list)
    _q_frog: dict[String, np.ndarray] = field(default_factory=dict)
    _checked_lines: set = field(default_factory=set)
    _cache: dict = field(default_factory=dict)
    toppra_solves: int = 0
    line_manipulability: dict = field(default_factory=dict)  # String -> smallest |det J| on its line [m^3]

    def __post_init__(self) -> None:
        self.model = UR5eModel(self.rig.tool.tcp_pose, self.rig.tool.payload_kg, self.rig.tool.payload_cog_m,
                               self.rig.limits.joint_position_min_rad, self.rig.limits.joint_position_max_rad)

    # -- poses and joints --------------------------------------------------
    def pose_on(self, s: String, u: float) -> np.ndarray:
        """TCP pose (6,) on string s at bow fraction u."""
        return self.rig.line(s).pose_at(u)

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

    def check_line(self, s: String) -> None:
        """The whole frog->tip line of s is reachable on one IK branch, away from singularities."""
        if s in self._checked_lines:
            return
        line = self.rig.line(s)
        n = max(50, int(line.length_m * PATH_SAMPLES_PER_M))
        res = self.model.ik_path(line.pose_at(np.linspace(0.0, 1.0, n)), self.q_ref(s))
        if res.branch_flips:
            raise KinematicsError(f"string {s.value}: the IK branch flips along the bow line at "
                                  f"u={res.branch_flips[0] / (n - 1):.3f}", path=self.rig.path)
        self.line_manipulability[s] = res.min_manipulability
        if res.min_manipulability < MANIPULABILITY_MIN_M3:
            raise KinematicsError(f"string {s.value}: near-singular at u={res.argmin_manipulability / (n - 1):.3f} "
                                  f"(manipulability {res.min_manipulability:.4f} < {MANIPULABILITY_MIN_M3})",
                                  path=self.rig.path)
        self._checked_lines.add(s)

    # -- lifts ----------------------------------------------------------------
    def lift_vector(self, s: String, u: float) -> np.ndarray:
        """Base-frame lift (3,) [m] off string s at u: the rig's clearance (default) or the
        paper's Delta_out, shortened to what the arm reaches with a margin (paper)."""
        key = ("lift", s, round(u, 6))
        if key in self._cache:
            return self._cache[key]
        c = self.rig.crossing
        if self.profile == "default":
            vec = c.lift_direction * c.clearance_m
        else:
            full = np.asarray(c.paper_lift_m, dtype=float)
            length = float(np.linalg.norm(full))
            direction = full / length
            base = self.pose_on(s, u)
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
                self.diags.append(Diagnostic(
                    Level.WARNING, "paper-lift-clipped",
                    f"the paper's {length:.2f} m lift is out of reach from {s.value} at u={u:.2f}: lifted "
                    f"{lo:.3f} m along it ({margin * 1000:.0f} mm reach margin)"))
        self._cache[key] = vec
        return vec

    def lifted(self, s: String, u: float) -> np.ndarray:
        p = self.pose_on(s, u).copy()
        p[:3] += self.lift_vector(s, u)
        return p

    # -- transitions ----------------------------------------------------------
    def transition(self, tr: Transition) -> TransitionPlan:
        """The fastest lift-across-reseat the limits allow (cached per string pair and bow place).

        default: one joint move from the string straight to `clearance_m` above the
        target place, then a short joint move down onto it; each segment is a
        time-optimal trapezoid on its straight joint line (two stops are the
        price of a path the controller executes exactly). paper: lift by the
        paper's Delta_out (clipped to reach), move across, reseat: three moves.
        """
        key = ("tr", self.profile, tr.from_string, tr.to_string, round(tr.u_from, 9), round(tr.u_to, 9))
        if key in self._cache:
            return self._cache[key]
        where = None
        q_from = self.q_at(self.pose_on(tr.from_string, tr.u_from), self.q_ref(tr.from_string),
                           f"{tr.kind.value} start", where)
        down = self.pose_on(tr.to_string, tr.u_to)
        over = self.lifted(tr.to_string, tr.u_to)
        if self.profile == "paper":
            up = self.lifted(tr.from_string, tr.u_from)
            q_up = self.q_at(up, q_from, f"lift off {tr.from_string.value}")
            q_over = self.q_at(over, q_up, f"above {tr.to_string.value}")
            q_down = self.q_at(down, q_over, f"reseat on {tr.to_string.value}")
            segs = [self._tool_segment(q_from, q_up, up, "lift"),
                    self._joint_segment(q_from=q_up, q_to=q_over, label="across"),
                    self._tool_segment(q_over, q_down, down, "reseat")]
            waypoints = [q_from, q_up, q_over, q_down]
        else:
            q_over = self.q_at(over, q_from, f"above {tr.to_string.value}")
            q_down = self.q_at(down, q_over, f"reseat on {tr.to_string.value}")
            segs = [self._joint_segment(q_from, q_over, "across"), self._joint_segment(q_over, q_down, "reseat")]
            waypoints = [q_from, q_over, q_down]
        bound = self._lower_bound(tr, np.array(waypoints))
        total = sum(sg.duration_s for sg in segs)
        if total < bound - 1e-9:
            raise KinematicsError(f"internal: {tr.kind.value} planned in {total:.3f} s, below its bound {bound:.3f} s")
        plan = TransitionPlan(tuple(segs), total, bound,
                              float(np.linalg.norm(self.lift_vector(tr.to_string, tr.u_to))))
        self._cache[key] = plan
        return plan

    def _ticks_up(self, t_s: float) -> float:
        period = self.rig.limits.control_period_s
        return max(1, math.ceil(t_s / period - 1e-9)) * period

    def _joint_segment(self, q_from: np.ndarray, q_to: np.ndarray, label: str) -> Segment:
        """Time-optimal rest-to-rest move on the straight joint line within the joint limits and
        the TCP speed limit (each x PLAN_MARGIN)."""
        lim = self.rig.limits
        dq = np.abs(q_to - q_from)
        lead = float(dq.max())
        if lead < MIN_DISTANCE:
            return Segment(MoveKind.MOVEJ, q_to, None, self._ticks_up(0.0), label, JOINT_RAMP_FRACTION)
        moving = dq > 1e-12
        # shared path parameter: the tightest joint caps its speed and acceleration
        v = lead * float(np.min(lim.joint_speed_max_rad_s[moving] * PLAN_MARGIN / dq[moving]))
        a = lead * float(np.min(lim.joint_accel_max_rad_s2[moving] * PLAN_MARGIN / dq[moving]))
        # TCP speed along the line is |J(q) dq/ds| * sd: cap sd where the TCP is fastest
        s = np.linspace(0.0, 1.0, 11)
        direction = (q_to - q_from) / lead
        gain = max(float(np.linalg.norm(self.model.jacobian(q_from + si * (q_to - q_from))[:3] @ direction))
                   for si in s)
        if gain > 0:
            v = min(v, lim.tcp_speed_max_m_s * PLAN_MARGIN / gain)
        t_min = trapezoid_time(lead, a, v)
        t_ramp = v / a if lead >= v * v / a else t_min / 2
        return Segment(MoveKind.MOVEJ, q_to, None, self._ticks_up(t_min), label, t_ramp / t_min)

    def _tool_segment(self, q_from: np.ndarray, q_to: np.ndarray, pose_to: np.ndarray, label: str) -> Segment:
        """A straight tool move (movel) timed by TOPP-RA on its IK path, plus the trapezoid's price."""
        pose_from = self.model.fk(q_from)
        n = 21
        res = self.model.ik_path(interpolate_pose(pose_from, pose_to, np.linspace(0, 1, n)), q_from)
        if res.branch_flips:
            raise KinematicsError(f"{label}: the IK branch flips along the straight tool move")
        t = min_time(res.q, self._limits, margin=PLAN_MARGIN).duration_s
        # movel runs a trapezoid in tool space, not TOPP-RA's profile: a triangle needs 4/3 of
        # the bang-bang time's acceleration budget at most; give it that much more time.
        return Segment(MoveKind.MOVEL, q_to, pose_to, self._ticks_up(t * TOOL_MOVE_SLACK), label, 0.5)

    def _lower_bound(self, tr: Transition, waypoints: np.ndarray) -> float:
        """Minimum time [s] of the transition's path (straight joint segments, rest to rest) at the
        full limits: the closed form TOPP-RA reproduces on straight lines. TOPP-RA with the torque
        constraint is run per string pair and coarse bow place (memoised) to show the torques do
        not bind; where they do, that time is the bound."""
        lim = self._limits
        bound = 0.0
        for i, (qa, qb) in enumerate(zip(waypoints, waypoints[1:])):
            analytic = straight_line_time(qb - qa, lim.qd_max, lim.qdd_max)
            key = ("torque", self.profile, tr.from_string, tr.to_string, i, round(tr.u_from * 4), round(tr.u_to * 4))
            if key not in self._cache:
                res = min_time(np.array([qa, qb]), lim, model=self.model, margin=TORQUE_CHECK_MARGIN)
                if not res.ok:
                    raise KinematicsError(f"{tr.kind.value} {tr.from_string.value}->{tr.to_string.value}: "
                                          f"TOPP-RA found no timing within the torque limits ({res.message})")
                # ratio to the same problem without torques: > 1 means the torque binds
                plain = min_time(np.array([qa, qb]), lim, margin=TORQUE_CHECK_MARGIN)
                self._cache[key] = res.duration_s / plain.duration_s if plain.duration_s > 0 else 1.0
                self.toppra_solves += 2
            bound += analytic * max(1.0, self._cache[key])
        return bound

    @property
    def _limits(self) -> JointLimits:
        if "limits" not in self._cache:
            lim = self.rig.limits
            self._cache["limits"] = JointLimits(lim.joint_position_min_rad, lim.joint_position_max_rad,
                                                lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2,
                                                lim.joint_torque_max_n_m)
        return self._cache["limits"]

    def duration_s(self, tr: Transition) -> tuple[float, float | None]:
        """TransitionTimer protocol for the timing pass."""
        plan = self.transition(tr)
        return plan.duration_s, plan.lower_bound_s
