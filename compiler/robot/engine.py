"""What the emulator needs from a program executor, and the URScript interpreter behind it.

The emulator only steps an `Engine` one 2 ms controller frame at a time and
reads its state; `EngineFactory` turns program text into one (or raises
ScriptError as the controller's compiler would).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from compiler.errors import ScriptError
from compiler.kinematics.ur5e import UR5eModel
from compiler.rig import Rig, RobotLimits
from compiler.robot.contact_wrench import ContactWrench
from compiler.sim.urscript import Controller, SpeedControlModel, parse_program

CONTROL_PERIOD_S = 0.002
N_REGISTERS = 48


class Engine(Protocol):
    """A running program (the shape of `compiler.sim.urscript.Controller`)."""

    time_s: float  # program clock [s], 0 at the program's start
    q: Sequence[float]  # [rad]
    qd: Sequence[float]  # [rad/s]
    qdd: Sequence[float]  # [rad/s^2]
    target_q: Sequence[float]  # [rad] the controller's target (RTDE target_q); the arm trails it in speed mode
    target_qd: Sequence[float]  # [rad/s] its speed (RTDE target_qd)
    tcp_pose: Sequence[float]  # base-frame TCP pose [m, rad axis-angle]
    tcp_speed: Sequence[float]  # [m/s, rad/s]
    tcp_offset: Sequence[float]  # active flange->TCP pose (set_tcp) [m, rad]
    int_registers: Sequence[int]  # output integer registers 0..47
    double_registers: Sequence[float]  # output float registers 0..47
    finished: bool
    error: ScriptError | None  # why the program stopped early (runtime error, limit)
    messages: Sequence[tuple[float, str]]  # (program time [s], text) from textmsg/popup so far

    def step(self) -> bool:
        """Advance one control frame; False once the program has ended."""
        ...


class EngineFactory(Protocol):
    """Builds engines for one robot and tool."""

    tcp_offset: tuple[float, ...]  # active TCP, flange frame [m, rad]
    limits: RobotLimits  # the safety limits a program is held to (protective stop)

    def load(self, text: str, q_init: Sequence[float]) -> Engine:
        """Parse `text` and prepare to run it from joints `q_init`; raises ScriptError."""
        ...

    def tcp_pose_at(self, q: Sequence[float]) -> tuple[float, ...]:
        """Forward kinematics of the TCP for joints `q`."""
        ...

    def tcp_wrench(self, tcp_pose: NDArray[np.float64], tcp_offset: NDArray[np.float64]) -> NDArray[np.float64]:
        """RTDE actual_TCP_force (n, 6) [N, N m] of consecutive frames' TCP poses and active TCPs (n, 6)."""
        ...


class UrscriptEngineFactory:
    """Engines backed by the project's URScript interpreter and UR5e kinematics."""

    def __init__(self, rig: Rig):
        self._tool = rig.tool
        self.limits = rig.limits
        self.tcp_offset = tuple(float(v) for v in rig.tool.tcp_pose)
        self._model = UR5eModel.from_rig(rig.tool.tcp_pose, rig.tool.payload_kg, rig.tool.payload_cog_m)
        self._contact = ContactWrench.from_rig(rig)  # None: no cello to press
        self._speed_model = SpeedControlModel.of_rig(rig)
        from compiler.sim.urscript.spline_native import warm

        warm()  # the spline programs' native kernel, loaded before any program runs (its clock must not stall)

    def load(self, text: str, q_init: Sequence[float]) -> Engine:
        program = parse_program(text, "<port 30002>")
        return Controller(program, kinematics=self._model, q_init=list(q_init), period_s=CONTROL_PERIOD_S,
                          payload_kg=self._tool.payload_kg, payload_cog_m=self._tool.payload_cog_m,
                          speed_model=self._speed_model)

    def tcp_pose_at(self, q: Sequence[float]) -> tuple[float, ...]:
        return tuple(float(v) for v in self._model.fk(q))

    def tcp_wrench(self, tcp_pose: NDArray[np.float64], tcp_offset: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._contact is None:
            return np.zeros((len(tcp_pose), 6))
        return self._contact.wrench_base(tcp_pose, tcp_offset, CONTROL_PERIOD_S)
