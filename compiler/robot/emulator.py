"""A UR controller on loopback: a 500 Hz simulated clock running one program at a time.

`Emulator` owns the simulated robot (the clock thread steps the current
Engine and publishes the state) and the three servers in
`emulator_servers` (30002 program upload, 30004 RTDE, 29999 dashboard).
Controller time (RTDE `timestamp`) advances 2 ms per frame; `speed` only
changes how fast frames are computed against the wall clock. Every frame is
held to the factory's safety limits (joint positions, speeds, accelerations,
TCP speed): a sample beyond one is a protective stop, as on a UR controller, and
so is a move the interpreter stopped at its arm model's joint limits.

`actual_TCP_force` is the rig's contact model (`compiler.robot.contact_wrench`:
what the strings exert on the bow, base frame, about the TCP; zero in the air).
One pose costs 1-3 ms of numpy, more than a frame, so frames are stepped in
chunks of `_CHUNK_WALL_S` of wall time, the chunk's forces computed in one batch,
then its frames published in order: every packet's force belongs to its own
pose; RTDE clients receive the 500 Hz stream in bursts of that period.
"""
from __future__ import annotations

import dataclasses
import enum
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from compiler.errors import CelloccError, RobotError, ScriptError
from compiler.robot import rtde_protocol as rp
from compiler.robot.engine import CONTROL_PERIOD_S, N_REGISTERS, Engine, EngineFactory
from compiler.robot.safety import SampleGuard
from compiler.sim.urscript import JointLimitError

# Wall-clock sleep between chunks of frames; frames due meanwhile run back to back, then are published.
_CHUNK_WALL_S = 0.02
# If the clock thread falls this far behind the wall clock it stops trying to catch up.
_MAX_LAG_S = 0.1
_JOINTS = 6


class RuntimeState(enum.IntEnum):
    """RTDE `runtime_state`."""

    STOPPING = 0
    STOPPED = 1
    PLAYING = 2


class RobotMode(enum.IntEnum):
    """RTDE `robot_mode`."""

    RUNNING = 7


class SafetyMode(enum.IntEnum):
    """RTDE `safety_mode`."""

    NORMAL = 1
    PROTECTIVE_STOP = 3


class FaultKind(enum.Enum):
    PROTECTIVE_STOP = "protective-stop"
    DROP_RTDE = "drop-rtde"
    SPEED_SCALING = "speed-scaling"


@dataclass(frozen=True, slots=True)
class Fault:
    """Something to go wrong when the running (or next) program reaches `at_program_s`."""

    kind: FaultKind
    at_program_s: float
    value: float = 0.0  # SPEED_SCALING: the new fraction in (0, 1]

    def __post_init__(self) -> None:
        if self.at_program_s < 0:
            raise RobotError(f"fault time must be >= 0 s, got {self.at_program_s}")
        if self.kind is FaultKind.SPEED_SCALING and not 0.0 < self.value <= 1.0:
            raise RobotError(f"speed scaling must be in (0, 1], got {self.value}")


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    bind: str = "127.0.0.1"
    secondary_port: int = 30002
    rtde_port: int = 30004
    dashboard_port: int = 29999
    speed: float = 1.0  # frames computed this many times faster than real time
    remote_control: bool = True  # answer of `is in remote control`; programs are refused when False
    max_clients_per_port: int = 64
    max_script_bytes: int = 8 * 1024 * 1024
    idle_timeout_s: float = 30.0  # a client silent this long is disconnected
    version: tuple[int, int, int, int] = (5, 15, 0, 0)

    def __post_init__(self) -> None:
        if not self.speed > 0:
            raise RobotError(f"--speed must be > 0, got {self.speed}")


@dataclass(slots=True)
class RobotState:
    """The published state after a frame (mutable; copied under the lock)."""

    timestamp_s: float = 0.0
    q: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    qd: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    target_q: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    target_qd: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    tcp_pose: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    tcp_speed: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    tcp_offset: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)
    runtime_state: RuntimeState = RuntimeState.STOPPED
    safety_mode: SafetyMode = SafetyMode.NORMAL
    speed_scaling: float = 1.0
    int_registers: list[int] = field(default_factory=lambda: [0] * N_REGISTERS)
    double_registers: list[float] = field(default_factory=lambda: [0.0] * N_REGISTERS)
    tcp_force: list[float] = field(default_factory=lambda: [0.0] * _JOINTS)  # actual_TCP_force [N, N m]


@dataclass(frozen=True, slots=True)
class _Frame:
    """A stepped frame waiting to be published: the state after it, text messages, sessions to drop after it."""

    frame: int
    state: RobotState
    texts: list[bytes]
    drops: list["Subscriber"]


def _vector(attr: str) -> Callable[[RobotState], object]:
    return lambda s: getattr(s, attr)


# RTDE output name -> (type, getter). Unknown names are answered NOT_FOUND.
OUTPUTS: dict[str, tuple[str, Callable[[RobotState], object]]] = {
    "timestamp": ("DOUBLE", lambda s: s.timestamp_s),
    "actual_q": ("VECTOR6D", _vector("q")),
    "actual_qd": ("VECTOR6D", _vector("qd")),
    "target_q": ("VECTOR6D", _vector("target_q")),
    "target_qd": ("VECTOR6D", _vector("target_qd")),
    "actual_TCP_pose": ("VECTOR6D", _vector("tcp_pose")),
    "actual_TCP_speed": ("VECTOR6D", _vector("tcp_speed")),
    "actual_TCP_force": ("VECTOR6D", _vector("tcp_force")),
    "tcp_offset": ("VECTOR6D", _vector("tcp_offset")),
    "runtime_state": ("UINT32", lambda s: int(s.runtime_state)),
    "robot_mode": ("INT32", lambda s: int(RobotMode.RUNNING)),
    "safety_mode": ("INT32", lambda s: int(s.safety_mode)),
    "speed_scaling": ("DOUBLE", lambda s: s.speed_scaling),
    "target_speed_fraction": ("DOUBLE", lambda s: 1.0),
}
for _i in range(N_REGISTERS):
    OUTPUTS[f"output_int_register_{_i}"] = ("INT32", lambda s, i=_i: s.int_registers[i])
    OUTPUTS[f"output_double_register_{_i}"] = ("DOUBLE", lambda s, i=_i: s.double_registers[i])
INPUTS: dict[str, str] = {f"input_int_register_{i}": "INT32" for i in range(N_REGISTERS)} | {
    f"input_double_register_{i}": "DOUBLE" for i in range(N_REGISTERS)
}


class Subscriber(Protocol):
    """An RTDE session as the clock sees it (compiler.robot.emulator_servers.RtdeSession)."""

    def on_frame(self, frame: int, state: RobotState) -> None: ...
    def send(self, packet: bytes) -> None: ...
    def close(self) -> None: ...


class Emulator:
    """The simulated controller. `start()` binds and serves; `close()` stops everything."""

    def __init__(self, config: EmulatorConfig, factory: EngineFactory, q_init: Sequence[float]):
        from compiler.robot.emulator_servers import Servers  # servers call back into this class

        self.config = config
        self.factory = factory
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.state = RobotState(q=list(q_init), target_q=list(q_init), tcp_pose=list(factory.tcp_pose_at(q_init)),
                                tcp_offset=list(factory.tcp_offset))
        self._engine: Engine | None = None
        self._next: tuple[Engine, str] | None = None  # uploaded, starts at the next frame
        self._program_name = "<unnamed>"
        self._loaded = "<none>"  # the last program received: name, size, sender (dashboard `get loaded program`)
        self._messages_seen = 0
        self._faults: list[Fault] = []
        self._guard = SampleGuard(factory.limits)  # the controller's safety limits, every frame
        self._scaling_credit = 0.0
        self._frame = 0
        self._subscribers: list[Subscriber] = []  # started RTDE sessions, fed by the clock thread
        self._wrench_at: tuple[np.ndarray, np.ndarray] | None = None  # (pose and offset, wrench) last computed
        self._clock_thread = threading.Thread(target=self._run_clock, name="emulator-clock", daemon=True)
        self.servers = Servers(self)

    # --- lifecycle --------------------------------------------------------------

    def start(self) -> None:
        self.servers.start()
        self._clock_thread.start()

    def close(self) -> None:
        self._stop.set()
        self.servers.close()
        if self._clock_thread.is_alive():
            self._clock_thread.join(timeout=5.0)

    def __enter__(self) -> "Emulator":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def listening_line(self) -> str:
        p = self.servers.ports
        return f"listening on {self.config.bind} secondary={p.secondary} rtde={p.rtde} dashboard={p.dashboard}"

    # --- called by the servers ----------------------------------------------------

    def subscribe(self, session: Subscriber) -> None:
        with self._lock:
            if session not in self._subscribers:
                self._subscribers.append(session)

    def unsubscribe(self, session: Subscriber) -> None:
        with self._lock:
            if session in self._subscribers:
                self._subscribers.remove(session)

    def run_program(self, text: str, source: str = "?") -> None:
        """Compile `text` (received from `source`, "ip:port") and start it at the next frame, replacing
        a running program; errors become text messages. A replaced program is stopped for one frame
        first, so clients see STOPPED between two programs as on the controller, and a warning says
        what replaced it (name, size, sender)."""
        name = _program_name(text)
        if not self.config.remote_control:
            self.broadcast(f"program {name} refused: the robot is in local control", rp.MessageLevel.ERROR)
            return
        if self.safety_mode() is not SafetyMode.NORMAL:
            self.broadcast(f"program {name} refused: protective stop; unlock it first", rp.MessageLevel.ERROR)
            return
        size = len(text.encode("latin-1", "replace"))
        with self._lock:
            replaced = self._next[1] if self._next is not None else self._program_name if self._engine else None
            self._loaded = f"{name} ({size} bytes from {source} on the secondary port)"
        if replaced is not None:
            self.broadcast(f"program {replaced} is replaced by program {self._loaded}", rp.MessageLevel.WARNING)
        with self._lock:
            q_now = list(self.state.q)
        try:
            engine = self.factory.load(text, q_now)
        except ScriptError as exc:
            with self._lock:
                self._next = None
                self._stop_program_locked(name)
            self.broadcast(f"compile error in {name}: {exc.one_line()}", rp.MessageLevel.ERROR)
            return
        with self._lock:
            self._next = (engine, name)

    def stop_program(self) -> bool:
        """Dashboard `stop`: True if a program was running (or about to start)."""
        with self._lock:
            running = self._engine is not None or self._next is not None
            self._next = None
            self._stop_program_locked(self._program_name)
            return running

    def program_state(self) -> tuple[RuntimeState, str]:
        with self._lock:
            return self.state.runtime_state, self._program_name

    def loaded_program(self) -> str:
        with self._lock:
            return self._loaded

    def safety_mode(self) -> SafetyMode:
        with self._lock:
            return self.state.safety_mode

    def unlock_protective_stop(self) -> None:
        with self._lock:
            self.state.safety_mode = SafetyMode.NORMAL

    def arm_fault(self, fault: Fault) -> None:
        with self._lock:
            self._faults.append(fault)

    def hold_joints(self, q: Sequence[float]) -> None:
        """Put the idle arm at joints `q` (test hook standing in for Freedrive)."""
        if len(q) != _JOINTS:
            raise RobotError(f"hold-joints needs {_JOINTS} joint angles, got {len(q)}")
        pose = self.factory.tcp_pose_at(q)
        with self._lock:
            if self._engine is not None:
                raise RobotError("cannot move the arm by hand while a program is running")
            self.state.q, self.state.target_q, self.state.tcp_pose = list(q), list(q), list(pose)
            self.state.qd, self.state.target_qd = [0.0] * _JOINTS, [0.0] * _JOINTS
            self.state.tcp_speed = [0.0] * _JOINTS

    # --- the clock ------------------------------------------------------------

    def _run_clock(self) -> None:
        frame_wall_s = CONTROL_PERIOD_S / self.config.speed
        next_wall = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - next_wall > _MAX_LAG_S:
                next_wall = now  # overloaded: controller time slows down rather than bursting
            chunk: list[_Frame] = []
            while next_wall <= now and not self._stop.is_set():
                try:
                    chunk.append(self._step_frame())
                except Exception:  # a bug must cost the program, not the controller
                    traceback.print_exc(file=sys.stderr)
                    with self._lock:
                        self._stop_program_locked(self._program_name)
                next_wall += frame_wall_s
            if chunk:
                self._publish(chunk)
            time.sleep(_CHUNK_WALL_S)

    def _step_frame(self) -> _Frame:
        drops: list[Subscriber] = []
        notices: list[tuple[str, rp.MessageLevel]] = []
        with self._lock:
            self._frame += 1
            self.state.timestamp_s = self._frame * CONTROL_PERIOD_S
            if self._next is not None:
                self._start_next_locked(self._next)
            engine = self._engine
            if engine is not None:
                drops, notices = self._fire_faults_locked(engine)
            if self._engine is not None:
                notices += self._step_locked(self._engine)
            # Messages go out before the frame's data, so a client sees why before it sees the stop.
            texts = [rp.text_message(message, "Controller", level) for message, level in notices]
            return _Frame(self._frame, dataclasses.replace(self.state), texts, drops)

    def _publish(self, chunk: list[_Frame]) -> None:
        try:
            wrench = self._wrenches(chunk)
        except Exception:  # a bug in the force model must not stop the stream: zero force, said on stderr
            traceback.print_exc(file=sys.stderr)
            wrench = np.zeros((len(chunk), _JOINTS))
        dropped: list[Subscriber] = []
        with self._lock:
            for f, w in zip(chunk, wrench):
                f.state.tcp_force = [float(v) for v in w]
                for session in self._subscribers:
                    if session in dropped:
                        continue
                    for packet in f.texts:
                        session.send(packet)
                    session.on_frame(f.frame, f.state)
                dropped += [d for d in f.drops if d not in dropped]
            self.state.tcp_force = chunk[-1].state.tcp_force
        for session in dropped:
            session.close()

    def _wrenches(self, chunk: list[_Frame]) -> np.ndarray:
        """actual_TCP_force of the chunk's frames (n, 6); an arm at rest reuses the last one."""
        at = np.array([f.state.tcp_pose + f.state.tcp_offset for f in chunk])
        last = self._wrench_at
        if last is not None and np.all(at == last[0]):
            return np.broadcast_to(last[1], (len(chunk), _JOINTS))
        wrench = self.factory.tcp_wrench(at[:, :_JOINTS], at[:, _JOINTS:])
        self._wrench_at = (at[-1], wrench[-1])
        return wrench

    def _start_next_locked(self, upload: tuple[Engine, str]) -> None:
        if self._engine is not None:
            self._stop_program_locked(self._program_name)  # this frame shows STOPPED
            return
        self._engine, self._program_name = upload
        self._next = None
        self._messages_seen = 0
        self._scaling_credit = 0.0
        self.state.speed_scaling = 1.0  # an injected slow-down lasts one program
        self.state.runtime_state = RuntimeState.PLAYING

    def _fire_faults_locked(self, engine: Engine) -> tuple[list[Subscriber], list[tuple[str, rp.MessageLevel]]]:
        drops: list[Subscriber] = []
        notices: list[tuple[str, rp.MessageLevel]] = []
        due = [f for f in self._faults if engine.time_s >= f.at_program_s]
        self._faults = [f for f in self._faults if f not in due]
        for fault in due:
            if fault.kind is FaultKind.PROTECTIVE_STOP:
                self.state.safety_mode = SafetyMode.PROTECTIVE_STOP
                self._stop_program_locked(self._program_name)
                notices.append((f"C153A1: protective stop at program time {engine.time_s:.3f} s", rp.MessageLevel.ERROR))
            elif fault.kind is FaultKind.DROP_RTDE:
                drops = list(self._subscribers)
            else:
                self.state.speed_scaling = fault.value
        return drops, notices

    def _step_locked(self, engine: Engine) -> list[tuple[str, rp.MessageLevel]]:
        # Speed scaling < 1 runs the program's frames on only that fraction of controller frames.
        self._scaling_credit += self.state.speed_scaling
        if self._scaling_credit < 1.0:
            self.state.qd, self.state.target_qd = [0.0] * _JOINTS, [0.0] * _JOINTS
            self.state.tcp_speed = [0.0] * _JOINTS
            return []
        self._scaling_credit -= 1.0
        notices: list[tuple[str, rp.MessageLevel]] = []
        try:
            alive = engine.step()
        except CelloccError as exc:
            alive = False
            notices.append((f"runtime error in {self._program_name}: {exc.one_line()}", rp.MessageLevel.ERROR))
        except Exception as exc:  # an interpreter bug must not take the controller down
            traceback.print_exc(file=sys.stderr)
            alive = False
            notices.append((f"internal error running {self._program_name}: {exc!r}", rp.MessageLevel.EXCEPTION))
        s = self.state
        s.q, s.qd = list(engine.q), list(engine.qd)
        s.target_q, s.target_qd = list(engine.target_q), list(engine.target_qd)
        s.tcp_pose, s.tcp_speed, s.tcp_offset = list(engine.tcp_pose), list(engine.tcp_speed), list(engine.tcp_offset)
        s.int_registers = [int(v) for v in engine.int_registers]
        s.double_registers = [float(v) for v in engine.double_registers]
        new_messages = engine.messages[self._messages_seen :]
        self._messages_seen += len(new_messages)
        notices += [(text, rp.MessageLevel.INFO) for _, text in new_messages]
        over = [v.describe() for v in self._guard.check(engine.q, engine.qd, engine.qdd, engine.tcp_speed)]
        if isinstance(engine.error, JointLimitError):  # the move stopped on the sample before the limit
            over.append(engine.error.describe())
        if over:
            self.state.safety_mode = SafetyMode.PROTECTIVE_STOP
            self._stop_program_locked(self._program_name)
            notices.append((f"protective stop in {self._program_name} at program time {engine.time_s:.3f} s: "
                            + "; ".join(over), rp.MessageLevel.ERROR))
            return notices
        if not alive or engine.finished:
            if engine.error is not None:
                notices.append((f"runtime error in {self._program_name}: {engine.error.one_line()}", rp.MessageLevel.ERROR))
            self._stop_program_locked(self._program_name)
        return notices

    def _stop_program_locked(self, name: str) -> None:
        self._engine = None
        self._program_name = name
        self.state.runtime_state = RuntimeState.STOPPED
        self.state.qd, self.state.target_qd = [0.0] * _JOINTS, [0.0] * _JOINTS
        self.state.tcp_speed = [0.0] * _JOINTS

    def broadcast(self, message: str, level: rp.MessageLevel) -> None:
        packet = rp.text_message(message, "Controller", level)
        with self._lock:
            subscribers = list(self._subscribers)
        for session in subscribers:
            session.send(packet)


def _program_name(text: str) -> str:
    first = text.split("\n", 1)[0].strip()
    if first.startswith(("def ", "sec ")) and "(" in first:
        return first[4 : first.index("(")].strip() or "<unnamed>"
    return "<unnamed>"
