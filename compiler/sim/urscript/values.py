"""URScript run-time values and the checks on them.

int, float, bool and str are Python's; a list is a Python list; a pose is a
`Pose` (six floats [m, rad]), a type of its own as in URScript, so a joint
vector and a pose stay distinguishable when passed to movej / movel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Value = object  # int | float | bool | str | list[Value] | Pose


class BuiltinError(Exception):
    """A bad value seen while evaluating; the interpreter adds the script location."""


@dataclass(frozen=True, slots=True)
class Pose:
    """`p[x, y, z, rx, ry, rz]`: position [m] and rotation vector [rad]."""

    values: tuple[float, ...]

    @classmethod
    def of(cls, a: NDArray[np.float64] | list[float] | tuple[float, ...]) -> Pose:
        return cls(tuple(float(x) for x in a))

    def array(self) -> NDArray[np.float64]:
        return np.array(self.values)


def is_number(x: Value) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def type_name(x: Value) -> str:
    if isinstance(x, bool):
        return "bool"
    if isinstance(x, Pose):
        return "pose"
    return {int: "int", float: "float", str: "string", list: "list"}.get(type(x), type(x).__name__)


def to_str(x: Value) -> str:
    """URScript's rendering of a value (textmsg, to_str): floats in Python's shortest form."""
    if isinstance(x, bool):
        return "True" if x else "False"
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, Pose):
        return "p[" + ", ".join(repr(v) for v in x.values) + "]"
    if isinstance(x, list):
        return "[" + ", ".join(to_str(v) for v in x) + "]"
    return str(x)


def number(x: Value, what: str) -> float:
    """A finite number, else BuiltinError naming `what`."""
    if not is_number(x):
        raise BuiltinError(f"{what} must be a number, got {type_name(x)} {to_str(x)}")
    f = float(x)
    if not math.isfinite(f):
        raise BuiltinError(f"{what} must be finite, got {to_str(x)}")
    return f


def integer(x: Value, what: str) -> int:
    if not isinstance(x, int) or isinstance(x, bool):
        raise BuiltinError(f"{what} must be an int, got {type_name(x)} {to_str(x)}")
    return x


def boolean(x: Value, what: str) -> bool:
    if not isinstance(x, bool):
        raise BuiltinError(f"{what} must be a bool, got {type_name(x)} {to_str(x)}")
    return x


def vector(x: Value, n: int, what: str) -> NDArray[np.float64]:
    """A list or pose of n finite numbers -> (n,) array."""
    items = x.values if isinstance(x, Pose) else x
    if not isinstance(items, (list, tuple)):
        raise BuiltinError(f"{what} must be a list of {n} numbers, got {type_name(x)} {to_str(x)}")
    if len(items) != n:
        raise BuiltinError(f"{what} must have {n} elements, got {len(items)}")
    return np.array([number(v, f"{what}[{i}]") for i, v in enumerate(items)])


def pose(x: Value, what: str) -> NDArray[np.float64]:
    """A pose p[...] -> (6,) array; a plain list is refused (URScript keeps the types apart)."""
    if not isinstance(x, Pose):
        raise BuiltinError(f"{what} must be a pose p[...], got {type_name(x)} {to_str(x)}")
    return vector(x, 6, what)
