"""Motion IR: the robot program, on the program clock in controller ticks.

Times are integer ticks of the controller period (2 ms on a UR5e) so that
rounding never accumulates: every start tick is computed from the score's
absolute times, and durations are differences of start ticks.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from collections.abc import Iterator
from typing import Union

import numpy as np

from compiler.errors import IRVerificationError


class MoveKind(enum.Enum):
    MOVEJ = "movej"  # linear in joint space to a joint target
    MOVEL = "movel"  # linear in tool space to a pose target


@dataclass(frozen=True, slots=True)
class Move:
    """One motion command with `t=` its duration: a (joint [rad/s^2] or tool [m/s^2]) and v likewise."""

    kind: MoveKind
    start_tick: int
    duration_ticks: int
    q_target_rad: np.ndarray  # (6,) the joint configuration reached (movel: the compiler's IK of the pose)
    pose_target: np.ndarray | None  # (6,) T_base_tcp for movel
    accel: float
    speed: float
    label: str

    def __post_init__(self) -> None:
        if self.duration_ticks <= 0:
            raise IRVerificationError(f"{self.label}: move of {self.duration_ticks} ticks")
        if self.q_target_rad.shape != (6,) or not np.all(np.isfinite(self.q_target_rad)):
            raise IRVerificationError(f"{self.label}: joint target must be 6 finite numbers")
        if (self.kind is MoveKind.MOVEL) != (self.pose_target is not None):
            raise IRVerificationError(f"{self.label}: movel needs a pose target (and only movel has one)")
        if not (self.accel > 0 and self.speed > 0 and np.isfinite(self.accel) and np.isfinite(self.speed)):
            raise IRVerificationError(f"{self.label}: a={self.accel}, v={self.speed} must be positive")

    @property
    def end_tick(self) -> int:
        return self.start_tick + self.duration_ticks


@dataclass(frozen=True, slots=True)
class Wait:
    """Stand still (the bow on the string, or lifted) for a rest."""

    start_tick: int
    duration_ticks: int
    label: str

    @property
    def end_tick(self) -> int:
        return self.start_tick + self.duration_ticks


@dataclass(frozen=True, slots=True)
class Mark:
    """Write the note index and event code registers (takes no time)."""

    tick: int
    note_index: int
    event: int
    label: str


@dataclass(frozen=True, slots=True)
class Comment:
    text: str  # sanitised by the backend before it reaches the script


# -- continuous motion: piecewise quintic joint splines (issue 12, item 3) -------------------------
# A knot's joint speed or acceleration this close to zero counts as rest (the ends of a trajectory).
REST_TOL = 1e-9
# q at a trajectory's first knot may differ from where the previous instruction leaves the arm by this [rad].
CONTINUITY_TOL_RAD = 1e-9


def quintic_coefficients(T_s: np.ndarray, q0: np.ndarray, qd0: np.ndarray, qdd0: np.ndarray,
                         q1: np.ndarray, qd1: np.ndarray, qdd1: np.ndarray) -> np.ndarray:
    """Coefficients c0..c5 (..., 6 joints, 6) of q(t) = sum c_k t^k, t in [0, T_s], of the quintic with
    position, speed and acceleration q0/qd0/qdd0 at 0 and q1/qd1/qdd1 at T_s [rad, rad/s, rad/s^2].
    T_s has the leading shape (...,); the rest (..., 6). The formulas are URCL's quinticSplineRun's."""
    T = np.asarray(T_s, dtype=float)[..., None]
    T2 = T * T
    c3 = (-20.0 * q0 + 20.0 * q1 - 3.0 * qdd0 * T2 + qdd1 * T2 - 12.0 * qd0 * T - 8.0 * qd1 * T) / (2.0 * T**3)
    c4 = (30.0 * q0 - 30.0 * q1 + 3.0 * qdd0 * T2 - 2.0 * qdd1 * T2 + 16.0 * qd0 * T + 14.0 * qd1 * T) / (2.0 * T**4)
    c5 = (-12.0 * q0 + 12.0 * q1 - qdd0 * T2 + qdd1 * T2 - 6.0 * qd0 * T - 6.0 * qd1 * T) / (2.0 * T**5)
    return np.stack([q0, qd0, 0.5 * qdd0, c3, c4, c5], axis=-1)


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A continuous joint motion: piecewise quintic splines between knots on the tick grid, which the
    backend follows with one speedj per tick (URCL's MODE_FORWARD pattern, docs/continuous_motion.md).

    Knot i sits at tick start_tick + knot_ticks[i] (knot_ticks[0] == 0, strictly increasing: every
    segment lasts whole ticks). Each segment is the one quintic with the knots' q, qd, qdd at its ends,
    so the path is C2 by construction. It starts and ends at rest (the instructions around it are
    moves and waits from a standstill). `marks` are register writes at ticks inside it
    (start_tick <= tick < end_tick, in order); a mark at end_tick is an ordinary Mark after it.
    """

    start_tick: int
    knot_ticks: np.ndarray  # (n + 1,) int, ticks from start_tick
    q_rad: np.ndarray  # (n + 1, 6) at the knots
    qd_rad_s: np.ndarray  # (n + 1, 6)
    qdd_rad_s2: np.ndarray  # (n + 1, 6)
    marks: tuple[Mark, ...]
    label: str

    def __post_init__(self) -> None:
        ticks = np.asarray(self.knot_ticks)
        if ticks.ndim != 1 or len(ticks) < 2 or not np.issubdtype(ticks.dtype, np.integer):
            raise IRVerificationError(f"{self.label}: knot_ticks must be at least two integers (whole ticks), "
                                      f"got {ticks.dtype} of shape {ticks.shape}")
        if ticks[0] != 0 or np.any(np.diff(ticks) <= 0):
            raise IRVerificationError(f"{self.label}: knot ticks must start at 0 and increase (every segment "
                                      f"at least one tick), got {ticks[:8].tolist()}...")
        n = len(ticks)
        for name in ("q_rad", "qd_rad_s", "qdd_rad_s2"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n, 6):
                raise IRVerificationError(f"{self.label}: {name} must have shape ({n}, 6), got {a.shape}")
            if not np.all(np.isfinite(a)):
                k = int(np.argmax(~np.isfinite(a).all(axis=1)))
                raise IRVerificationError(f"{self.label}: {name} at knot {k} is not finite")
            a = a.copy()
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        ticks = ticks.astype(np.int64)
        ticks.flags.writeable = False
        object.__setattr__(self, "knot_ticks", ticks)
        for end, k in (("start", 0), ("end", n - 1)):
            if np.abs(self.qd_rad_s[k]).max() > REST_TOL or np.abs(self.qdd_rad_s2[k]).max() > REST_TOL:
                raise IRVerificationError(f"{self.label}: the trajectory must {end} at rest (qd = qdd = 0 at "
                                          f"knot {k})")
        last = self.start_tick - 1
        for m in self.marks:
            if not isinstance(m, Mark):
                raise IRVerificationError(f"{self.label}: marks must be Mark, got {type(m).__name__}")
            if not self.start_tick <= m.tick < self.end_tick or m.tick < last:
                raise IRVerificationError(f"{self.label}: mark {m.label!r} at tick {m.tick} is not inside "
                                          f"[{self.start_tick}, {self.end_tick}) in order")
            last = m.tick

    @property
    def duration_ticks(self) -> int:
        return int(self.knot_ticks[-1])

    @property
    def end_tick(self) -> int:
        return self.start_tick + self.duration_ticks

    @property
    def n_segments(self) -> int:
        return len(self.knot_ticks) - 1

    def coefficients(self, period_s: float) -> np.ndarray:
        """(n_segments, 6, 6): c0..c5 per segment and joint, t [s] from the segment's start."""
        T = np.diff(self.knot_ticks) * period_s
        return quintic_coefficients(T, self.q_rad[:-1], self.qd_rad_s[:-1], self.qdd_rad_s2[:-1],
                                    self.q_rad[1:], self.qd_rad_s[1:], self.qdd_rad_s2[1:])

    def sample(self, t_s: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd (m, 6) at times t_s (m,) [s] from start_tick, clipped to the trajectory."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_ticks * period_s)
        knots_s = self.knot_ticks * period_s
        seg = np.clip(np.searchsorted(knots_s, t, side="right") - 1, 0, self.n_segments - 1)
        c = self.coefficients(period_s)[seg]  # (m, 6, 6)
        u = (t - knots_s[seg])[:, None]
        q = c[..., 0] + u * (c[..., 1] + u * (c[..., 2] + u * (c[..., 3] + u * (c[..., 4] + u * c[..., 5]))))
        qd = c[..., 1] + u * (2 * c[..., 2] + u * (3 * c[..., 3] + u * (4 * c[..., 4] + u * 5 * c[..., 5])))
        qdd = 2 * c[..., 2] + u * (6 * c[..., 3] + u * (12 * c[..., 4] + u * 20 * c[..., 5]))
        return q, qd, qdd


Instr = Union[Move, Wait, Mark, Comment, Trajectory]


@dataclass(frozen=True, slots=True)
class MotionProgram:
    """The whole robot program: setup, approach, the piece, retreat."""

    name: str
    period_s: float
    q_start_rad: np.ndarray  # where the program expects the arm (the rig's safe pose)
    tcp_pose: np.ndarray
    payload_kg: float
    payload_cog_m: np.ndarray
    program_start_tick: int  # the tick at which score time 0 is played
    instrs: tuple[Instr, ...]
    header: dict = field(default_factory=dict)

    @property
    def end_tick(self) -> int:
        return max((i.end_tick for i in self.instrs if isinstance(i, (Move, Wait, Trajectory))), default=0)

    @property
    def moves(self) -> tuple[Move, ...]:
        return tuple(i for i in self.instrs if isinstance(i, Move))

    def marks(self) -> Iterator[Mark]:
        """Every mark of the program in tick order: the ordinary ones and those inside trajectories
        (where two share a tick, in the order the script writes them). Whatever reads marks reads
        them here."""
        for ins in self.instrs:
            if isinstance(ins, Mark):
                yield ins
            elif isinstance(ins, Trajectory):
                yield from ins.marks

    def verify(self) -> None:
        """Timed instructions are back to back from tick 0, marks sit on the timeline, and a trajectory
        starts where the arm is (the last move's target, or q_start)."""
        tick = 0
        q_here = np.asarray(self.q_start_rad, dtype=float)
        for ins in self.instrs:
            if isinstance(ins, (Move, Wait, Trajectory)):
                if ins.start_tick != tick:
                    raise IRVerificationError(f"{ins.label}: starts at tick {ins.start_tick}, the previous "
                                              f"instruction ends at {tick}")
                tick = ins.end_tick
                if isinstance(ins, Move):
                    q_here = ins.q_target_rad
                elif isinstance(ins, Trajectory):
                    gap = float(np.abs(ins.q_rad[0] - q_here).max())
                    if gap > CONTINUITY_TOL_RAD:
                        raise IRVerificationError(f"{ins.label}: starts {gap:.3g} rad away from where the "
                                                  "previous instruction leaves the arm")
                    q_here = ins.q_rad[-1]
            elif isinstance(ins, Mark) and ins.tick != tick:
                raise IRVerificationError(f"{ins.label}: mark at tick {ins.tick} is not at the current tick {tick}")
