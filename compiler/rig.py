"""The rig (target) file: robot limits, tool, the eight taught waypoints, settings.

`load_rig` validates everything on load so that no later stage sees a
malformed or physically implausible rig; errors name the offending key. One
table, `SCHEMA`, says which keys a rig has and what each holds; `ROBOT_MODELS`
says what each robot a rig may name can do. The file is read with
`compiler.strict_yaml` (no aliases, no duplicate keys, nesting no deeper than
SCHEMA), and every taught waypoint must be reachable with margin.
"""
from __future__ import annotations

import dataclasses

import difflib
import enum
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Union

import numpy as np
import yaml

from compiler import strict_yaml
from compiler.contact_force import ContactModel
from compiler.dynamics import LEVEL_NAMES as DYNAMIC_LEVEL_NAMES, DynamicsTable
from compiler.errors import MAX_QUOTED_CHARS, RigError, quoted as quote
from compiler.ir.common import String
from compiler.kinematics import ur_ik
from compiler.kinematics.pose import canonical_rotvec, interpolate_pose, pose_to_matrix, rotation_angle_between
from compiler.kinematics.ur5e_urdf import (JOINT_NAMES, UR5E_Q_MAX_RAD, UR5E_Q_MIN_RAD, UR5E_QD_MAX_RAD_S,
                                           UR5E_TAU_MAX_N_M)


# A stroke shorter than this cannot bow a note; the rig is surely mistaught.
MIN_STROKE_LENGTH_M = 0.05
# crossing.double_stop_tolerance_s where the rig has none (issue 12's 10 ms)
DOUBLE_STOP_TOLERANCE_S = 0.010
# Controller periods: e-Series (2 ms) and CB3 (8 ms).
CONTROL_PERIODS_S = (0.002, 0.008)
ORIENTATION_MODES = ("interpolate", "hold_frog")
# bowing.unmarked: how the notes nothing marks are bowed (passes/bowing.py): auto searches a MusicXML part's
# and alternates a MIDI file's (README, bowing); the paper profile always alternates.
UNMARKED_BOWINGS = ("auto", "search", "alternate")
FORMAT_VERSIONS = (1,)
# A rig file is a few kB (the reference one 7 kB); this bounds the parse to milliseconds.
MAX_RIG_BYTES = 256 * 1024
# T_base_cello's rotation must be orthonormal with det +1, and its bottom row [0 0 0 1], to this.
RIGID_TOLERANCE = 1e-6
# A taught waypoint is reachable with margin when the IK solution nearest the safe pose keeps
# every joint this far inside the rig's joint limits, with |det J| at least MANIPULABILITY_MIN_M3
# (the planner's near-singular threshold). The reference rig's waypoints keep 0.51 rad and 0.022 m^3.
WAYPOINT_JOINT_MARGIN_RAD = 0.05
# The solids of the `cello:` section (boxes in the cello frame, written by compiler/sim/rigfit.py).
CELLO_SOLIDS = ("bridge", "fingerboard", "neck", "scroll", "upper_bout", "c_bout", "lower_bout")


@dataclass(frozen=True, slots=True)
class RobotModel:
    """What a robot can do, as its maker publishes it, per joint (base .. wrist 3): a rig's limits may
    be tighter, never looser."""

    name: str
    joint_position_min_rad: tuple[float, ...]
    joint_position_max_rad: tuple[float, ...]
    joint_speed_max_rad_s: tuple[float, ...]
    joint_accel_max_rad_s2: tuple[float, ...]
    joint_torque_max_n_m: tuple[float, ...]
    tcp_speed_max_m_s: float
    payload_max_kg: float
    sources: Mapping[str, str]  # where each figure (a field name) comes from


# Joint positions, speeds and torques: UR5e user manual v5.8, as transcribed in
# Universal_Robots_ROS2_Description config/ur5e/joint_limits.yaml: ±360°, the elbow ±180°
# (there "the shoulder lift joint gets in the way" beyond about ±π), 180°/s, 150 N m base to
# elbow and 28 N m wrists; the URDF in compiler/kinematics/ur5e_urdf.py carries the same figures.
# UR publishes no joint accelerations: 40 rad/s^2 is ur_rtde's input check, a ceiling rather
# than a capability. 1 m/s is the datasheet's typical TCP speed, 5 kg the payload.
ROBOT_MODELS: Mapping[str, RobotModel] = {
    "ur5e": RobotModel(
        name="UR5e",
        joint_position_min_rad=UR5E_Q_MIN_RAD,
        joint_position_max_rad=UR5E_Q_MAX_RAD,
        joint_speed_max_rad_s=UR5E_QD_MAX_RAD_S,
        joint_accel_max_rad_s2=(40.0,) * 6,
        joint_torque_max_n_m=UR5E_TAU_MAX_N_M,
        tcp_speed_max_m_s=1.0,
        payload_max_kg=5.0,
        sources={
            "joint_position_min_rad": "UR5e user manual v5.8 via UR's ROS2 description",
            "joint_position_max_rad": "UR5e user manual v5.8 via UR's ROS2 description",
            "joint_speed_max_rad_s": "UR5e user manual v5.8 via UR's ROS2 description",
            "joint_accel_max_rad_s2": "UR publishes none; ur_rtde's input check",
            "joint_torque_max_n_m": "UR5e user manual v5.8 via UR's ROS2 description",
            "tcp_speed_max_m_s": "UR5e datasheet's typical TCP speed, as quoted by secondary sources",
            "payload_max_kg": "UR5e hardware manual",
        },
    ),
}
# A published figure written with six decimals (3.141593 for π) still counts as that figure.
PUBLISHED_SLACK = 1e-6


# -- the schema ------------------------------------------------------------------------------

class Kind(enum.Enum):
    NUMBER = "a number"
    INTEGER = "an integer"
    TEXT = "text"
    NUMBERS = "numbers"  # a list (or a list of lists) of numbers, of Field.shape


@dataclass(frozen=True, slots=True)
class Field:
    """One value of a rig file: its kind, shape (NUMBERS), bounds (inclusive, every element) and choices."""

    kind: Kind
    shape: tuple[int, ...] = ()
    lo: float | None = None
    hi: float | None = None
    positive: bool = False
    choices: tuple[Any, ...] = ()
    required: bool = True


@dataclass(frozen=True, slots=True)
class Section:
    """A mapping of a rig file: its keys, each a Field or a Section."""

    fields: Mapping[str, Union[Field, "Section"]]
    required: bool = True


def _num(lo: float | None = None, hi: float | None = None, *, positive: bool = False, required: bool = True,
         choices: tuple[float, ...] = ()) -> Field:
    return Field(Kind.NUMBER, lo=lo, hi=hi, positive=positive, required=required, choices=choices)


def _vec(*shape: int, positive: bool = False, required: bool = True) -> Field:
    return Field(Kind.NUMBERS, shape=shape, positive=positive, required=required)


_POSE = _vec(6)
_POINT = _vec(3)
SCHEMA = Section({
    "format_version": Field(Kind.INTEGER, choices=FORMAT_VERSIONS),
    "name": Field(Kind.TEXT),
    "description": Field(Kind.TEXT, required=False),
    "robot": Section({
        "model": Field(Kind.TEXT, choices=tuple(ROBOT_MODELS)),
        "joint_position_min_rad": _vec(6),
        "joint_position_max_rad": _vec(6),
        "joint_speed_max_rad_s": _vec(6, positive=True),
        "joint_accel_max_rad_s2": _vec(6, positive=True),
        "joint_jerk_max_rad_s3": _vec(6, positive=True, required=False),
        "joint_torque_max_n_m": _vec(6, positive=True),
        "tcp_speed_max_m_s": _num(lo=1e-3),
        "control_period_s": _num(choices=CONTROL_PERIODS_S),
        "approach_speed_rad_s": _num(lo=0.01),
        "approach_accel_rad_s2": _num(lo=0.01),
    }),
    "tool": Section({
        "tcp_pose": _POSE,
        "payload_kg": _num(lo=0.0),
        "payload_cog_m": _POINT,
    }),
    "strings": Section({s.value: Section({"frog": _POSE, "tip": _POSE}) for s in String}),
    "bowing": Section({
        "orientation": Field(Kind.TEXT, choices=ORIENTATION_MODES),
        "max_frog_tip_rotation_deg": _num(0.0, 90.0),
        "finish_tolerance_m": _num(0.0, 0.2),
        "min_sounding_fraction": _num(0.05, 1.0),
        "highest_pitch": Field(Kind.INTEGER, lo=36, hi=127),
        "min_bow_speed_m_s": _num(0.0, 1.0),
        "max_bow_accel_m_s2": _num(0.01, 20.0),
        "unmarked": Field(Kind.TEXT, choices=UNMARKED_BOWINGS, required=False),
    }),
    "rests": Section({
        "lift_min_s": _num(0.0, 60.0),
        "lift_clearance_m": _num(0.0, 0.3),
        "lift_time_s": _num(0.01, 5.0),
    }),
    "crossing": Section({
        "lift_direction": _POINT,
        "clearance_m": _num(0.002, 0.12),
        "paper_lift_m": _POINT,
        "reach_margin_m": _num(0.0, 0.5),
        # A rolled crossing touches the new string at most this long before the next note's onset and
        # leaves the old one at most this long after it [s] (issue 12: about 10 ms; the double stop heard).
        "double_stop_tolerance_s": _num(0.001, 0.1, required=False),
        # Inside a roll the bow lightens to this force [N] at the double stop; inside every string's
        # contact force window (default: its bottom, 0.3 N on the shipped rig). The band where both
        # strings are pressed narrows with it: at the frog D-A it spans -0.105..0.096 of the roll's
        # phase at 0.3 N, -0.124..0.118 at 0.4 N; crossing it within the 10 ms tolerance then peaks
        # the wrist's acceleration at 92 %, 102 % (0.32 N), 132 % (0.4 N) of its cap (Twinkle).
        "crossing_force_n": _num(0.01, 50.0, required=False),
    }),
    "safe_joints_rad": _vec(6),
    # Read by the frontend (longest note, longest program, most notes); each has a default.
    "score_limits": Section({
        "max_note_s": _num(0.1, 3600.0, required=False),
        "max_program_s": _num(1.0, 86_400.0, required=False),
        "max_notes": Field(Kind.INTEGER, lo=1, hi=1_000_000, required=False),
        "fermata_factor": _num(1.0, 10.0, required=False),  # a fermata's note lasts this many times its length
    }, required=False),
    # The force model (compiler/contact_force.py: values, defaults and sources); every key has a default.
    "contact": Section({
        "source": Field(Kind.TEXT, required=False),
        "hair_tension_n": _num(10.0, 200.0, required=False),
        "default_force_n": _num(0.01, 50.0, required=False),
        "min_bow_speed_m_s": _num(0.0, 1.0, required=False),
        "penetration_tolerance_m": _num(1e-5, 0.005, required=False),
        "strings": Section({s.value: Section({
            "length_m": _num(0.3, 1.2, required=False),
            "tension_n": _num(20.0, 500.0, required=False),
            "force_window_n": Field(Kind.NUMBERS, shape=(2,), lo=0.0, hi=50.0, required=False),
            "sounding_point_m": _num(0.005, 0.3, required=False),
        }, required=False) for s in String}, required=False),
    }, required=False),
    # The controller's speed-mode model (compiler/sim/urscript/speed_control.py, SpeedControlModel): an
    # absent key is the model's default. Written by `cellocc rig fit-motion` (compiler/sim/motion_fit.py).
    "controller": Section({
        "speedj_dead_time_ticks": Field(Kind.INTEGER, lo=0, hi=100, required=False),
        "fitted_by": Field(Kind.TEXT, required=False),
        # What the fit reports about itself; read by no consumer.
        "fit": Section({"residual_rms_rad": _num(required=False), "residual_max_rad": _num(required=False),
                        "dead_time_s": _num(required=False), "rows": Field(Kind.INTEGER, required=False)},
                       required=False),
    }, required=False),
    # The dynamics table (compiler/dynamics.py: values, defaults and sources); every key has a default.
    "dynamics": Section({
        "source": Field(Kind.TEXT, required=False),
        "levels": Section({name: Section({
            "bow_speed_m_s": _num(0.01, 1.0, required=False),  # real cellists: about 0.05-1 m/s
            "sounding_point": _num(0.02, 0.3, required=False),  # beta: fraction of the string length
            "force_d_n": _num(0.05, 10.0, required=False),  # on the D string; the others at its window place
        }, required=False) for name in DYNAMIC_LEVEL_NAMES}, required=False),
        "max_force_n": _num(0.1, 10.0, required=False),
        "max_sounding_point": _num(0.05, 0.3, required=False),
        "usable_bow": _num(0.1, 1.0, required=False),
        "accent_force_factor": _num(1.0, 3.0, required=False),
        "accent_time_s": _num(0.0, 0.5, required=False),
        "staccato_sounding": _num(0.1, 0.75, required=False),  # a staccato note sounds at most 75 %
        "portato_sounding": _num(0.1, 1.0, required=False),
    }, required=False),
    # Fitted by compiler/sim/rigfit.py; the planner and verify refuse a rig without it. Shapes
    # here, values in compiler/sim/cello_geometry.py (hair, stick, strings) and below (T_base_cello).
    "cello": Section({
        "fitted_by": Field(Kind.TEXT, required=False),
        "hair": Section({"frog_tcp_m": _POINT, "tip_tcp_m": _POINT, "normal_tcp": _POINT, "radius_m": _num()}),
        "stick": Section({"frog_tcp_m": _POINT, "tip_tcp_m": _POINT, "radius_m": _num()}),
        "strings": Section({s.value: Section({"gauge_m": _num(), "bowing_point_m": _POINT, "bridge_m": _POINT,
                                              "nut_m": _POINT}) for s in String}),
        "T_base_cello": _vec(4, 4),
        "solids": Section({name: Section({"center_m": _POINT, "half_m": _vec(3, positive=True)})
                           for name in CELLO_SOLIDS}),
        "endpin_base_m": _POINT,
        "stand_base_m": Section({"foot": _POINT, "top": _POINT, "half_width_m": _num(positive=True)}),
        "pedestal_radius_m": _num(positive=True),
        "floor_z_m": _num(),
        # What the fit reports about itself (rigfit.py); read by no consumer. The first three are the
        # eight-waypoint fit's, the others the whole-stroke refit's.
        "fit": Section({"contact_residual_max_m": _num(required=False),
                        "neighbour_clearance_min_m": _num(required=False),
                        "bow_axis_spread_deg": _num(required=False),
                        "arc_radius_m": _num(required=False), "bridge_spacing_m": _vec(3, required=False),
                        "target_penetration_m": _num(required=False), "logs": Field(Kind.TEXT, required=False),
                        "residual_max_m": Section({k: _num(required=False) for k in ("waypoints", "strokes", "logs")},
                                                  required=False)}, required=False),
    }, required=False),
})


def _depth(spec: Field | Section) -> int:
    """Collections nested in a value of this spec, itself included."""
    if isinstance(spec, Section):
        return 1 + max(_depth(f) for f in spec.fields.values())
    return len(spec.shape)


def _size(spec: Field | Section) -> int:
    """YAML nodes of a value of this spec at its largest: collections, scalars, keys."""
    if isinstance(spec, Section):
        return 1 + sum(1 + _size(f) for f in spec.fields.values())
    n = 1
    for k in reversed(spec.shape):
        n = 1 + k * n
    return n


# The YAML loader refuses anything nested deeper than the schema (cello.strings.A.nut_m: 5)
# or four times larger than it: a few stray keys still
# get their "unknown key" message, a 40,000-number list is refused in milliseconds.
MAX_DEPTH = _depth(SCHEMA)
MAX_NODES = 4 * _size(SCHEMA)


def _check_section(node: Any, spec: Section, key: str, path: str) -> None:
    """Raise RigError for the first unknown, missing or ill-formed key of node (at dotted `key`)."""
    where = f"'{key}'" if key else "a rig file"
    if not isinstance(node, Mapping):
        raise RigError(f"{where} must be a mapping of {', '.join(spec.fields)}; got {quote(node)}", path=path)
    for k in node:
        if not isinstance(k, str) or k not in spec.fields:
            near = difflib.get_close_matches(str(k), list(spec.fields), n=1)
            hint = (f"did you mean '{_join(key, near[0])}'?" if near
                    else f"known keys{' of ' + where if key else ''}: {', '.join(spec.fields)}")
            raise RigError(f"unknown key {quote(_join(key, str(k)))}; {hint}", path=path)
    for k, sub in spec.fields.items():
        dotted = _join(key, k)
        if k not in node:
            if sub.required:
                raise RigError(f"missing key '{dotted}'", path=path)
        elif isinstance(sub, Section):
            _check_section(node[k], sub, dotted, path)
        else:
            _check_field(node[k], sub, dotted, path)


def _join(key: str, k: str) -> str:
    return f"{key}.{k}" if key else k


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float))


def _has_shape(v: Any, shape: tuple[int, ...]) -> bool:
    if not shape:
        return _is_number(v)
    return isinstance(v, list) and len(v) == shape[0] and all(_has_shape(x, shape[1:]) for x in v)


def _finite(v: Any) -> np.ndarray | None:
    """v's numbers as floats, flat; None if one is infinite, NaN or an integer beyond float."""
    try:
        values = np.ravel(np.asarray(v, dtype=float))
    except OverflowError:
        return None
    return values if np.all(np.isfinite(values)) else None


def _check_field(v: Any, f: Field, key: str, path: str) -> None:
    if f.kind is Kind.TEXT:
        if not isinstance(v, str):
            raise RigError(f"'{key}' must be text, got {quote(v)}", path=path)
        if f.choices and v not in f.choices:
            raise RigError(f"'{key}' = {quote(v)}; valid: {', '.join(f.choices)}", path=path)
        return
    if f.kind is Kind.INTEGER and (isinstance(v, bool) or not isinstance(v, int)):
        raise RigError(f"'{key}' must be an integer, got {quote(v)}", path=path)
    if f.kind is Kind.NUMBER and not _is_number(v):
        raise RigError(f"'{key}' must be a number, got {quote(v)}", path=path)
    if f.kind is Kind.NUMBERS and not _has_shape(v, f.shape):
        what = f"{f.shape[0]} lists of {f.shape[1]}" if len(f.shape) == 2 else f"a list of {f.shape[0]}"
        raise RigError(f"'{key}' must be {what} numbers, got {quote(v)}", path=path)
    values = _finite(v)
    if values is None:
        what = f"hold {math.prod(f.shape)} finite numbers" if f.shape else "be finite"
        raise RigError(f"'{key}' must {what}, got {quote(v)}", path=path)
    if f.choices and not any(abs(float(v) - c) < 1e-12 for c in f.choices):
        raise RigError(f"'{key}' = {quote(v)}; valid: {', '.join(str(c) for c in f.choices)}", path=path)
    if ((f.lo is not None and np.any(values < f.lo)) or (f.hi is not None and np.any(values > f.hi))
            or (f.positive and np.any(values <= 0))):
        bounds = "must be positive" if f.positive else f"is outside [{f.lo}, {f.hi}]"
        raise RigError(f"'{key}' = {quote(v)} {bounds}", path=path)


def _get(data: Mapping[str, Any], key: str) -> Any:
    """The value at a dotted key of a rig already checked against SCHEMA (None if optional and absent)."""
    node: Any = data
    for part in key.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    return node


# (rig key, the RobotModel figure, +1: the rig's may not exceed it, -1: may not be below it)
_PUBLISHED: tuple[tuple[str, str, int], ...] = (
    ("robot.joint_position_min_rad", "joint_position_min_rad", -1),
    ("robot.joint_position_max_rad", "joint_position_max_rad", +1),
    ("robot.joint_speed_max_rad_s", "joint_speed_max_rad_s", +1),
    ("robot.joint_accel_max_rad_s2", "joint_accel_max_rad_s2", +1),
    ("robot.joint_torque_max_n_m", "joint_torque_max_n_m", +1),
    ("robot.tcp_speed_max_m_s", "tcp_speed_max_m_s", +1),
    # movej's speed and acceleration apply to the leading joint, which may be any: the slowest's
    ("robot.approach_speed_rad_s", "joint_speed_max_rad_s", +1),
    ("robot.approach_accel_rad_s2", "joint_accel_max_rad_s2", +1),
    ("tool.payload_kg", "payload_max_kg", +1),
)


def _check_published(data: Mapping[str, Any], model: RobotModel, path: str) -> None:
    for key, figure, sign in _PUBLISHED:
        value = np.atleast_1d(np.asarray(_get(data, key), dtype=float))
        published = np.atleast_1d(np.asarray(getattr(model, figure), dtype=float))
        limit = np.broadcast_to(published if value.size == published.size else published.min(), value.shape)
        over = np.flatnonzero(sign * (value - limit) > PUBLISHED_SLACK)
        if over.size:
            j = int(over[0])
            joint = f" joint {j + 1} ({JOINT_NAMES[j]})" if value.size == 6 else ""
            word = "exceeds" if sign > 0 else "is below"
            raise RigError(f"'{key}'{joint} = {value[j]:.7g} {word} what a {model.name} can do: {limit[j]:.7g} "
                           f"({model.sources[figure]}); use a value within it", path=path)


def _check_rigid(T: np.ndarray, key: str, path: str) -> None:
    """T (4, 4) is a rigid transform: bottom row [0 0 0 1], rotation orthonormal with det +1."""
    fix = "refit it with 'cellocc rig check --write'"
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOLERANCE:
        raise RigError(f"'{key}' must end with the row [0, 0, 0, 1], got {quote(T[3])}; {fix}", path=path)
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > RIGID_TOLERANCE:
        raise RigError(f"'{key}' is not a rigid transform: its rotation is {off:.2g} off orthonormal (at most "
                       f"{RIGID_TOLERANCE:g}); {fix}", path=path)
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > RIGID_TOLERANCE:
        raise RigError(f"'{key}' is not a rigid transform: its rotation has determinant {det:.6g}, not +1 "
                       f"(a reflection); {fix}", path=path)


def _ro(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True)
class StringLine:
    """A string's taught bow line: T_base_tcp at the frog (u=0) and at the tip (u=1)."""

    string: String
    frog_pose: np.ndarray  # (6,) [m, rad], rotation canonicalised
    tip_pose: np.ndarray  # (6,) rotation near the frog's (or equal to it with hold_frog)

    @property
    def length_m(self) -> float:
        """Positional frog->tip distance [m] (never a norm mixing metres and radians)."""
        return float(np.linalg.norm(self.tip_pose[:3] - self.frog_pose[:3]))

    def pose_at(self, u: float | np.ndarray) -> np.ndarray:
        """TCP pose at bow fraction u in [0, 1] (0 = frog): (6,) or (n, 6)."""
        return interpolate_pose(self.frog_pose, self.tip_pose, u)

    @property
    def direction(self) -> np.ndarray:
        """Unit frog->tip direction in the base frame, (3,)."""
        d = self.tip_pose[:3] - self.frog_pose[:3]
        return d / np.linalg.norm(d)


# UR publishes no joint jerk, and neither URCL (its spline forwarding checks nothing) nor ur_rtde
# (speed and acceleration only) limits one. Without `robot.joint_jerk_max_rad_s3` a rig's
# trajectories may reach each joint's acceleration cap in this time [s] from zero: 5 ticks, so a
# tick's speedj changes the acceleration by at most a fifth of the cap (targets/ur5e_cello.yaml).
DEFAULT_JERK_RAMP_S = 0.010
# A sample may exceed the speed and acceleration limits by this factor of numerical noise: the
# interpreter's movel speeds are finite differences of IK solutions (verify, re-check, emulator).
LIMIT_SLACK = 1.0 + 1e-6


@dataclass(frozen=True, slots=True)
class RobotLimits:
    joint_position_min_rad: np.ndarray
    joint_position_max_rad: np.ndarray
    joint_speed_max_rad_s: np.ndarray
    joint_accel_max_rad_s2: np.ndarray
    joint_torque_max_n_m: np.ndarray
    tcp_speed_max_m_s: float
    control_period_s: float
    approach_speed_rad_s: float
    approach_accel_rad_s2: float
    # trajectories only (moves step their acceleration): robot.joint_jerk_max_rad_s3, or
    # joint_accel_max_rad_s2 / DEFAULT_JERK_RAMP_S
    joint_jerk_max_rad_s3: np.ndarray


@dataclass(frozen=True, slots=True)
class Tool:
    tcp_pose: np.ndarray  # T_flange_tcp (6,)
    payload_kg: float
    payload_cog_m: np.ndarray  # (3,) in the flange frame


@dataclass(frozen=True, slots=True)
class BowingSettings:
    orientation: str
    max_frog_tip_rotation_deg: float
    finish_tolerance_m: float
    min_sounding_fraction: float
    highest_pitch: int
    min_bow_speed_m_s: float
    max_bow_accel_m_s2: float
    unmarked: str = "auto"  # UNMARKED_BOWINGS


@dataclass(frozen=True, slots=True)
class RestSettings:
    lift_min_s: float
    lift_clearance_m: float
    lift_time_s: float


@dataclass(frozen=True, slots=True)
class CrossingSettings:
    lift_direction: np.ndarray  # (3,) unit, base frame
    clearance_m: float
    paper_lift_m: np.ndarray  # (3,) the paper's Delta_out position part [m]
    reach_margin_m: float
    double_stop_tolerance_s: float
    crossing_force_n: float


@dataclass(frozen=True, slots=True)
class Rig:
    """A validated rig file."""

    path: str
    sha256: str
    name: str
    limits: RobotLimits
    tool: Tool
    strings: Mapping[String, StringLine]
    bowing: BowingSettings
    rests: RestSettings
    crossing: CrossingSettings
    safe_joints_rad: np.ndarray
    raw: Mapping[str, Any]  # the parsed YAML, for consumers with sections of their own (sim: `cello`)
    score_limits: ScoreLimits
    contact: ContactModel  # the force model of the `contact:` section (its defaults without one)
    dynamics: DynamicsTable  # the `dynamics:` section (its defaults without one)
    # `controller.speedj_dead_time_ticks`; None: the model's default (SpeedControlModel.of_rig builds the model)
    speedj_dead_time_ticks: int | None = None

    def line(self, s: String) -> StringLine:
        return self.strings[s]


def _check_reach(strings: Mapping[String, StringLine], tool: Tool, limits: RobotLimits, safe: np.ndarray,
                 path: str) -> None:
    """Every taught waypoint reachable with margin (WAYPOINT_JOINT_MARGIN_RAD, MANIPULABILITY_MIN_M3)."""
    keys = [f"strings.{s.value}.{end}" for s in strings for end in ("frog", "tip")]
    poses = np.array([p for line in strings.values() for p in (line.frog_pose, line.tip_pose)])
    T_flange = pose_to_matrix(poses) @ np.linalg.inv(pose_to_matrix(tool.tcp_pose))
    raw, valid = ur_ik.ik_flange(T_flange, safe[5])
    margin = WAYPOINT_JOINT_MARGIN_RAD
    q = ur_ik.wrap_into_limits(raw, safe, limits.joint_position_min_rad + margin,
                               limits.joint_position_max_rad - margin)
    inside = valid & ~np.isnan(q).any(-1)
    for i, key in enumerate(keys):
        if not valid[i].any():
            raise RigError(f"'{key}' is out of the arm's reach (no inverse kinematics solution); re-teach it",
                           path=path)
        if not inside[i].any():
            raise RigError(f"'{key}': no inverse kinematics solution keeps every joint {margin:g} rad inside "
                           f"robot.joint_position_min_rad/max_rad; re-teach it or widen the limits", path=path)
        dist = np.where(inside[i], np.sum((q[i] - safe) ** 2, -1), np.inf)
        best = q[i, int(np.argmin(dist))]
        manip = float(ur_ik.manipulability_batch(best))
        if manip < ur_ik.MANIPULABILITY_MIN_M3:
            raise RigError(f"'{key}' is near a singularity: manipulability {manip:.4f} m^3 < "
                           f"{ur_ik.MANIPULABILITY_MIN_M3} on the solution nearest safe_joints_rad "
                           f"{quote(np.round(best, 3))}; re-teach it", path=path)


@dataclass(frozen=True, slots=True)
class ScoreLimits:
    """What one score may ask of the compiler: refused with the note named, before any planning."""

    max_note_s: float = 60.0
    max_program_s: float = 7200.0
    max_notes: int = 20_000
    fermata_factor: float = 2.0  # MusicXML fermatas (compiler/frontend/musicxml.py)


def read_score_limits(data: Mapping[str, Any]) -> ScoreLimits:
    """The optional `score_limits` section (already checked against SCHEMA), defaults for what is absent."""
    given, d = _get(data, "score_limits") or {}, ScoreLimits()
    return ScoreLimits(max_note_s=float(given.get("max_note_s", d.max_note_s)),
                       max_program_s=float(given.get("max_program_s", d.max_program_s)),
                       max_notes=int(given.get("max_notes", d.max_notes)),
                       fermata_factor=float(given.get("fermata_factor", d.fermata_factor)))


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file; raises RigError naming the file and the key."""
    data, data_bytes = read_rig_yaml(path)
    return rig_from_dict(data, path=str(path), sha256=hashlib.sha256(data_bytes).hexdigest())


def read_rig_yaml(path: str | Path) -> tuple[Any, bytes]:
    """A rig file's parsed YAML (not yet checked against SCHEMA) and its bytes; RigError in one line
    for a file that cannot be read, is too large, is not YAML or uses what strict_yaml refuses."""
    p = str(path)
    try:
        with open(path, "rb") as f:
            data_bytes = f.read(MAX_RIG_BYTES + 1)
    except OSError as exc:
        raise RigError(f"cannot read rig file: {exc.strerror}", path=p) from None
    if len(data_bytes) > MAX_RIG_BYTES:
        raise RigError(f"larger than {MAX_RIG_BYTES // 1024} KiB: not a rig file (the reference one is 7 KiB)",
                       path=p)
    try:
        data = strict_yaml.load(data_bytes.decode("utf-8"), max_depth=MAX_DEPTH, max_nodes=MAX_NODES)
    except strict_yaml.YamlRefused as exc:
        raise RigError(f"line {exc.line}, column {exc.column}: {exc.message}", path=p) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise RigError(f"not valid YAML{where}: {problem[:MAX_QUOTED_CHARS]}", path=p) from None
    except UnicodeDecodeError:
        raise RigError("not valid YAML: the file is not UTF-8 text", path=p) from None
    return data, data_bytes


def _contact(data: Mapping[str, Any], path: str) -> ContactModel:
    """The `contact:` section as the force model reads it: what the schema's per-key ranges cannot
    see (an empty force window, a default force outside a window) is a RigError naming the key."""
    try:
        return ContactModel.from_rig_dict(data)
    except RigError as exc:
        raise RigError(exc.message, path=path) from None


def rig_from_dict(data: Mapping[str, Any], *, path: str = "<rig>", sha256: str = "") -> Rig:
    _check_section(data, SCHEMA, "", path)
    model = ROBOT_MODELS[_get(data, "robot.model")]
    _check_published(data, model, path)

    def vec(key: str) -> np.ndarray:
        return np.array(_get(data, key), dtype=float)

    def num(key: str) -> float:
        return float(_get(data, key))

    qmin, qmax = vec("robot.joint_position_min_rad"), vec("robot.joint_position_max_rad")
    if np.any(qmin >= qmax):
        raise RigError("'robot.joint_position_min_rad' must be below joint_position_max_rad", path=path)
    limits = RobotLimits(
        joint_position_min_rad=_ro(qmin),
        joint_position_max_rad=_ro(qmax),
        joint_speed_max_rad_s=_ro(vec("robot.joint_speed_max_rad_s")),
        joint_accel_max_rad_s2=_ro(vec("robot.joint_accel_max_rad_s2")),
        joint_torque_max_n_m=_ro(vec("robot.joint_torque_max_n_m")),
        tcp_speed_max_m_s=num("robot.tcp_speed_max_m_s"),
        control_period_s=num("robot.control_period_s"),
        approach_speed_rad_s=num("robot.approach_speed_rad_s"),
        approach_accel_rad_s2=num("robot.approach_accel_rad_s2"),
        joint_jerk_max_rad_s3=_ro(vec("robot.joint_jerk_max_rad_s3") if _get(data, "robot.joint_jerk_max_rad_s3")
                                  is not None else vec("robot.joint_accel_max_rad_s2") / DEFAULT_JERK_RAMP_S),
    )
    tool = Tool(
        tcp_pose=_ro(vec("tool.tcp_pose")),
        payload_kg=num("tool.payload_kg"),
        payload_cog_m=_ro(vec("tool.payload_cog_m")),
    )
    bowing = BowingSettings(
        orientation=_get(data, "bowing.orientation"),
        max_frog_tip_rotation_deg=num("bowing.max_frog_tip_rotation_deg"),
        finish_tolerance_m=num("bowing.finish_tolerance_m"),
        min_sounding_fraction=num("bowing.min_sounding_fraction"),
        highest_pitch=int(_get(data, "bowing.highest_pitch")),
        min_bow_speed_m_s=num("bowing.min_bow_speed_m_s"),
        max_bow_accel_m_s2=num("bowing.max_bow_accel_m_s2"),
        unmarked=_get(data, "bowing.unmarked") or "auto",
    )
    strings: dict[String, StringLine] = {}
    for s in String:
        key = f"strings.{s.value}"
        frog = vec(f"{key}.frog")
        tip = vec(f"{key}.tip")
        frog[3:] = canonical_rotvec(frog[3:])
        tip[3:] = canonical_rotvec(tip[3:], frog[3:])
        rot_deg = math.degrees(float(rotation_angle_between(frog[3:], tip[3:])))
        if rot_deg > bowing.max_frog_tip_rotation_deg:
            raise RigError(
                f"'{key}': the taught rotations differ by {rot_deg:.1f} deg frog->tip, more than "
                f"bowing.max_frog_tip_rotation_deg = {bowing.max_frog_tip_rotation_deg:g}", path=path)
        if bowing.orientation == "hold_frog":
            tip[3:] = frog[3:]
        line = StringLine(s, _ro(frog), _ro(tip))
        if line.length_m < MIN_STROKE_LENGTH_M:
            raise RigError(f"'{key}': frog and tip are {line.length_m * 1000:.1f} mm apart, "
                           f"less than the {MIN_STROKE_LENGTH_M * 1000:.0f} mm a stroke needs", path=path)
        strings[s] = line
    rests = RestSettings(
        lift_min_s=num("rests.lift_min_s"),
        lift_clearance_m=num("rests.lift_clearance_m"),
        lift_time_s=num("rests.lift_time_s"),
    )
    direction = vec("crossing.lift_direction")
    if np.linalg.norm(direction) < 1e-9:
        raise RigError("'crossing.lift_direction' must not be zero", path=path)
    crossing = CrossingSettings(
        lift_direction=_ro(direction / np.linalg.norm(direction)),
        clearance_m=num("crossing.clearance_m"),
        paper_lift_m=_ro(vec("crossing.paper_lift_m")),
        reach_margin_m=num("crossing.reach_margin_m"),
        double_stop_tolerance_s=(DOUBLE_STOP_TOLERANCE_S if _get(data, "crossing.double_stop_tolerance_s") is None
                                 else num("crossing.double_stop_tolerance_s")),
        crossing_force_n=(np.nan if _get(data, "crossing.crossing_force_n") is None
                          else num("crossing.crossing_force_n")),
    )
    safe = vec("safe_joints_rad")
    if np.any(safe < qmin) or np.any(safe > qmax):
        raise RigError("'safe_joints_rad' is outside the joint position limits", path=path)
    _check_reach(strings, tool, limits, safe, path)
    if _get(data, "cello") is not None:
        _check_rigid(vec("cello.T_base_cello"), "cello.T_base_cello", path)
    contact = _contact(data, path)
    lo, hi = contact.force_window_n[:, 0].max(), contact.force_window_n[:, 1].min()
    if np.isnan(crossing.crossing_force_n):  # none set: the least force every string sounds at
        crossing = dataclasses.replace(crossing, crossing_force_n=float(lo))
    if not lo <= crossing.crossing_force_n <= hi:
        raise RigError(f"crossing.crossing_force_n = {crossing.crossing_force_n:g} N lies outside a string's "
                       f"contact force window (every string plays {lo:g}-{hi:g} N): the notes must keep sounding",
                       path=path)
    return Rig(path=path, sha256=sha256, name=_get(data, "name"), limits=limits, tool=tool, strings=strings,
               bowing=bowing, rests=rests, crossing=crossing, safe_joints_rad=_ro(safe), raw=data,
               score_limits=read_score_limits(data), contact=contact,
               speedj_dead_time_ticks=_get(data, "controller.speedj_dead_time_ticks"),
               dynamics=DynamicsTable.from_rig_dict(data, contact, path))
