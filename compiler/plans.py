"""The planner's data and rules: its constants, a planned move (Segment), a transition's plan
(TransitionPlan) and the sampled hair-string clearance of a path (path_clearance).

Shared by the one-by-one Planner (compiler.planning) and its numpy batches
(compiler.batch_planning), which import this module and not each other's rules.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from compiler.bow_plan import BowPlan
from compiler.errors import KinematicsError
from compiler.ir.common import String
from compiler.ir.motion import MoveKind
from compiler.ir.performance import Transition
from compiler.timing.limits import JointLimits
from compiler.timing.topp import min_duration_s

# Samples per metre when a straight tool path is checked for reach and IK branch.
PATH_SAMPLES_PER_M = 400
# Fraction of a stroke's time spent speeding up (and again slowing down), at
# most STROKE_RAMP_MAX_S: the bow speed is constant over half the note or more.
STROKE_RAMP_FRACTION = 0.25
STROKE_RAMP_MAX_S = 0.25
# Ramp fractions tried for a straight tool move across the strings (the fastest is kept).
TOOL_RAMP_FRACTIONS = (0.5, 0.4, 1.0 / 3.0, 0.25, 0.2)
# A movej with `t=` given: ramp time as a fraction of the move (trapezoid 1/3-1/3-1/3).
JOINT_RAMP_FRACTION = 1.0 / 3.0
# Every string keeps at least this distance from the bow hair while a transition
# moves across; lifts grow by LIFT_STEP_M until it holds.
MIN_CLEARANCE_M = 0.005
# Paths are sampled, not solved: plan for this much more so the clearance also
# holds between the samples (the replay checks every 2 ms tick).
CLEARANCE_SAMPLING_MARGIN_M = 0.0003
# Leaving or landing, a neighbour string may come this much closer than it is to a seated bow
# (both measured on the deflected hair, ContactModel.contact).
SEATED_TOLERANCE_M = 0.0005
LIFT_STEP_M = 0.004
MAX_LIFT_M = 0.12
CLEARANCE_SAMPLES = 97
# Width of the bow's cells (a fraction of the bow, at both ends of a transition): every transition
# in a cell takes the path family and lift of a full search at the cell's centre (its anchor),
# and the sizing rounds time it as the anchor's plan.
ANCHOR_CELL = 0.05
TOOL_PATH_SAMPLES = 61
# Planned motions use this fraction of the rig's speed and acceleration limits.
PLAN_MARGIN = 0.95
# Samples of a straight joint move at which its TCP speed per joint speed is evaluated.
TCP_GAIN_SAMPLES = 11
# Samples of a planned joint move at which the torques are screened (RNEA).
TORQUE_SAMPLES = 15
MIN_DISTANCE = 1e-7  # [m] or [rad]: below this a move is a wait
# A transition's path keeps the arm and the bow at least this far from the cello's solids, the
# stand and the floor (compiler.solids; verify's scene); else it is re-planned.
MIN_BODY_CLEARANCE_M = 0.001


def trapezoid_av(distance: float, duration_s: float, ramp_s: float) -> tuple[float, float]:
    """(a, v) of a trapezoid covering `distance` in exactly `duration_s` with ramps of `ramp_s`."""
    ramp_s = min(ramp_s, duration_s / 2.0)
    v = distance / (duration_s - ramp_s)
    return v / ramp_s, v


@dataclass(frozen=True, slots=True)
class Segment:
    """One move of a planned motion."""

    kind: MoveKind
    q_target_rad: np.ndarray
    pose_target: np.ndarray | None
    duration_s: float  # on the controller's tick grid
    label: str
    ramp_fraction: float  # of duration_s spent accelerating (and again decelerating)
    # minimum time of the segment's path at the full limits: the closed form of the straight joint
    # line (TCP speed limit included) for a movej; for a movel TOPP-RA's, found from its IK path
    # path_rad (n, 6) only when a plan's bound is asked for (the sizing rounds never ask)
    min_time_s: float | None = None
    path_rad: np.ndarray | None = None


@dataclass(frozen=True)
class TransitionPlan:
    """A transition's segments; its lower bound is completed (TOPP-RA on its straight tool moves)
    the first time it is read."""

    segments: tuple[Segment, ...]
    duration_s: float
    known_bound_s: float  # the segments' minimum times known when planned
    lift_m: float
    min_clearance_m: float | None  # hair to strings while moving across (None: no cello geometry)
    limits: JointLimits | None = None
    solves: list | None = None  # the planner's TOPP-RA count, [int]

    @cached_property
    def lower_bound_s(self) -> float:
        """Minimum time [s] of the transition's path at the full limits."""
        bound = self.known_bound_s
        for sg in self.segments:
            if sg.min_time_s is None and sg.path_rad is not None:
                bound += min_duration_s(sg.path_rad, self.limits)
                self.solves[0] += 1
        if self.duration_s < bound - 1e-9:
            raise KinematicsError(f"internal: a transition planned in {self.duration_s:.3f} s, below its bound "
                                  f"{bound:.3f} s")
        return bound


def double_stop_orders(transitions) -> tuple[np.ndarray, np.ndarray]:
    """The second strings (0 A .. 3 C; -1: none) of the double stops transitions leave and land on (n,) each."""
    return (np.array([-1 if t.from_double_stop is None else t.from_double_stop.order for t in transitions]),
            np.array([-1 if t.to_double_stop is None else t.to_double_stop.order for t in transitions]))


def path_clearance(plan: BowPlan, dist: np.ndarray, frames, i_from: np.ndarray, i_to: np.ndarray,
                   reseat_start: int, p_from: np.ndarray | None = None, p_to: np.ndarray | None = None) -> np.ndarray:
    """Smallest hair-string distance [m] (n,) of n transition paths sampled at S poses each, while
    the bow is off the strings, with a penalty where the strings it leaves and lands next to come
    nearer than they are to the seated bow.

    dist (n, S, 4): the rigid hair's capsule distances to the strings; frames(rows, idx): the
    T_base_tcp (m, 4, 4) of samples (rows[j], idx[j]); i_from, i_to (n,): the strings left and
    landed on; the samples from reseat_start on are the final reseat.

    Free part: from the first sample at which the hair is MIN_CLEARANCE_M (plus the sampling
    margin) off the string it leaves to the start of the reseat, every string, rigid distances.
    Before that (leaving) and during the reseat (landing) the hair presses a string, and a
    pressed hair's rigid line passes through its neighbours on the refitted cello (the arc drops
    about 3 mm over one spacing; a hair 4 mm into D passes 1-2 mm through A and G) while the
    deflected hair clears them: there the other strings are judged on ContactModel.contact's
    deflected gaps (their rigid gaps where the hair touches them), and none may come more than
    SEATED_TOLERANCE_M closer than it is to the seated bow (or to MIN_CLEARANCE_M). A path that
    breaks this scores MIN_CLEARANCE_M plus the (negative) excess, so it is never clear.
    Rows whose hair never leaves its string score their largest distance to it.

    p_from, p_to (n,): the second strings of double stops left and landed on (-1: none), which the
    hair is meant to touch there as it touches i_from and i_to: it has left once clear of both."""
    n, S, _ = dist.shape
    rows = np.arange(n)
    p_from = np.full(n, -1) if p_from is None else np.asarray(p_from)
    p_to = np.full(n, -1) if p_to is None else np.asarray(p_to)
    d = dist[:, :reseat_start]
    d_from = d[rows, :, i_from]  # (n, reseat_start): to the strings it leaves (a double stop's nearer one)
    d_from = np.where((p_from < 0)[:, None], d_from, np.minimum(d_from, d[rows, :, np.maximum(p_from, 0)]))
    # the capsule distance is unsigned beyond the radii: a hair pressed deeper (a double stop's 7-8 mm) reads
    # as clear until it rises through the strings; it has left only once it was near them first
    was_near = np.maximum.accumulate(d_from < MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M, axis=1)
    clear_of_from = (d_from >= MIN_CLEARANCE_M + CLEARANCE_SAMPLING_MARGIN_M) & was_near
    left = np.argmax(clear_of_from, axis=1)
    has_left = clear_of_from.any(axis=1)
    after = np.arange(reseat_start)[None, :] >= left[:, None]
    free = np.where(after, d.min(axis=2), np.inf).min(axis=1)
    strings = np.arange(4)
    others_start = ((strings[None, :] != i_from[:, None]) & (strings[None, :] != p_from[:, None]))[:, None, :]
    others_end = ((strings[None, :] != i_to[:, None]) & (strings[None, :] != p_to[:, None]))[:, None, :]
    # leaving and landing samples where another string is within MIN_CLEARANCE_M (rigid): the
    # rest need no deflection, their rigid distance already clears every floor (a deflected gap
    # is never below the rigid one of a string the hair does not press)
    near = np.zeros((n, S), dtype=bool)
    near[:, :reseat_start] = ~after & (np.where(others_start, d, np.inf).min(axis=2) < MIN_CLEARANCE_M)
    near[:, reseat_start:] = np.where(others_end, dist[:, reseat_start:], np.inf).min(axis=2) < MIN_CLEARANCE_M
    near[:, 0] = near[:, -1] = True  # the seated bows give the floors
    near &= has_left[:, None]
    gaps = np.where(near[..., None], np.inf, dist)
    r_idx, s_idx = np.nonzero(near)
    if r_idx.size:
        st = plan.bow.state(frames(r_idx, s_idx))
        c = plan.contact.contact(st, plan.bow.hair_length_m)
        eff = np.where(c.force_n > 0.0, st.gap_m, c.deflected_gap_m)
        gaps[r_idx, s_idx] = np.where(st.on_hair & st.on_string, eff, dist[r_idx, s_idx])
    start_floor = np.minimum(gaps[:, :1], MIN_CLEARANCE_M)
    end_floor = np.minimum(gaps[:, -1:], MIN_CLEARANCE_M)
    leaving = np.zeros((n, S, 1), dtype=bool)
    leaving[:, :reseat_start, 0] = ~after
    landing = np.zeros((n, S, 1), dtype=bool)
    landing[:, reseat_start:] = True
    early = np.where(leaving & others_start, gaps - start_floor, np.inf).min(axis=(1, 2))
    late = np.where(landing & others_end, gaps - end_floor, np.inf).min(axis=(1, 2))
    dip = np.minimum(early, late)
    out = np.where(dip < -SEATED_TOLERANCE_M, np.minimum(free, MIN_CLEARANCE_M + dip), free)
    return np.where(has_left, out, np.where(was_near, d_from, -np.inf).max(axis=1))


class TransitionKey(NamedTuple):
    """What a transition's plan depends on (Planner's memo of plans): its strings, the second strings
    of the double stops it leaves and lands on, its bow places rounded to 1e-9 and its contacts
    ((force, sounding point) at each end)."""

    from_string: String
    to_string: String
    u_from: float
    u_to: float
    from_double_stop: String | None
    to_double_stop: String | None
    from_contact: tuple
    to_contact: tuple

    @classmethod
    def of(cls, tr: Transition) -> TransitionKey:
        return cls(tr.from_string, tr.to_string, round(tr.u_from, 9), round(tr.u_to, 9),
                   tr.from_double_stop, tr.to_double_stop, tr.from_contact, tr.to_contact)


class CellKey(NamedTuple):
    """The ANCHOR_CELL-wide cells of the bow both ends of a transition fall in (i_from, i_to), with
    what else its plan depends on: every transition of a cell takes its anchor's AnchorChoice."""

    from_string: String
    to_string: String
    i_from: int
    i_to: int
    from_double_stop: String | None
    to_double_stop: String | None
    from_contact: tuple
    to_contact: tuple

    @classmethod
    def of(cls, tr: Transition) -> CellKey:
        return cls(tr.from_string, tr.to_string, round(round(tr.u_from, 9) / ANCHOR_CELL),
                   round(round(tr.u_to, 9) / ANCHOR_CELL), tr.from_double_stop, tr.to_double_stop,
                   tr.from_contact, tr.to_contact)


class AnchorChoice(NamedTuple):
    """The path family and lift [m] a full search chose at a cell's anchor."""

    family: str
    lift_m: float


class Candidate(NamedTuple):
    """A timed path: its total time [s], segments, lower bound as far as known [s], hair-string
    clearance [m] (None: not checked), lift [m] and path family."""

    total_s: float
    segments: list
    bound_s: float
    clearance_m: float | None
    lift_m: float
    family: str
