"""Motion IR: the robot program, on the program clock in controller ticks.

Times are integer ticks of the controller period (2 ms on a UR5e) so that
rounding never accumulates: every start tick is computed from the score's
absolute times, and durations are differences of start ticks.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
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


Instr = Union[Move, Wait, Mark, Comment]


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
        return max((i.end_tick for i in self.instrs if isinstance(i, (Move, Wait))), default=0)

    @property
    def moves(self) -> tuple[Move, ...]:
        return tuple(i for i in self.instrs if isinstance(i, Move))

    def verify(self) -> None:
        """Timed instructions are back to back from tick 0 and marks sit on the timeline."""
        tick = 0
        for ins in self.instrs:
            if isinstance(ins, (Move, Wait)):
                if ins.start_tick != tick:
                    raise IRVerificationError(f"{ins.label}: starts at tick {ins.start_tick}, the previous "
                                              f"instruction ends at {tick}")
                tick = ins.end_tick
            elif isinstance(ins, Mark) and ins.tick != tick:
                raise IRVerificationError(f"{ins.label}: mark at tick {ins.tick} is not at the current tick {tick}")
