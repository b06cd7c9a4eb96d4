"""Bow hair and strings as capsules, in pure numpy (no MuJoCo): what the compiler checks.

The geometry comes from the rig file's `cello:` section (fitted by
`compiler.sim.rigfit`). Strings are capsules of their real gauges from the
bridge to the nut, in the base frame; the hair and the stick are capsules in
the tool (TCP) frame. Distances are between capsule surfaces [m], negative
when they overlap (penetration depth of the centre lines' approach).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.errors import RigError

STRING_NAMES = ("A", "D", "G", "C")
# Below this squared length [m²] a segment direction counts as degenerate.
_EPS = 1e-18


def _readonly(a: ArrayLike, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise RigError(f"cello: {what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise RigError(f"cello: {what} must be finite numbers, got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


def _radius(value: Any, what: str) -> float:
    """A capsule radius or gauge [m]: a number between 0.1 mm and 5 cm."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 1e-4 <= float(value) <= 0.05:
        raise RigError(f"cello: {what} must be a number between 0.0001 and 0.05 m, got {value!r}")
    return float(value)


def segment_distances(
    p0: NDArray[np.float64], p1: NDArray[np.float64], q0: NDArray[np.float64], q1: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance [m] between moving segments p0-p1 (n, 3) and fixed segments q0-q1 (m, 3): shape (n, m).

    Ericson, Real-Time Collision Detection §5.1.9, with both parameters
    clamped. Every dot product is an (n, m) einsum, so no (n, m, 3)
    temporaries are made: a few µs per pose for four strings. (Not `@`: a
    BLAS product of n rows is multithreaded and stalls for tens of ms when
    the other cores are busy.)
    """
    origin = q0.mean(axis=0)  # work near the fixed segments: smaller numbers, less cancellation
    p0, p1, q0, q1 = p0 - origin, p1 - origin, q0 - origin, q1 - origin
    d1 = p1 - p0  # (n, 3)
    d2 = q1 - q0  # (m, 3)
    a = np.einsum("ni,ni->n", d1, d1)[:, None]  # (n, 1)
    e = np.einsum("mi,mi->m", d2, d2)[None, :]  # (1, m)
    b = np.einsum("ni,mi->nm", d1, d2)  # (n, m)
    # r = p0 - q0 (n, m, 3) only through its dot products:
    c = np.einsum("ni,ni->n", d1, p0)[:, None] - np.einsum("ni,mi->nm", d1, q0)  # d1·r
    f = np.einsum("ni,mi->nm", p0, d2) - np.einsum("mi,mi->m", q0, d2)[None, :]  # d2·r
    rr = (np.einsum("ni,ni->n", p0, p0)[:, None] - 2.0 * np.einsum("ni,mi->nm", p0, q0)
          + np.einsum("mi,mi->m", q0, q0)[None, :])
    den = a * e - b * b
    ok = den > _EPS
    s = np.where(ok, np.clip((b * f - c * e) / np.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    safe_e = np.where(e > _EPS, e, 1.0)
    t = (b * s + f) / safe_e
    # Where t leaves [0, 1], clamp it and recompute s for that end of q.
    t_c = np.clip(t, 0.0, 1.0)
    safe_a = np.where(a > _EPS, a, 1.0)
    s = np.where(t == t_c, s, np.clip((b * t_c - c) / safe_a, 0.0, 1.0))
    # Degenerate segments (points): the other parameter alone decides.
    point_q, point_p = e <= _EPS, a <= _EPS
    s = np.where(point_q, np.clip(-c / safe_a, 0.0, 1.0), s)
    t_c = np.where(point_q, 0.0, t_c)
    s = np.where(point_p, 0.0, s)
    t_c = np.where(point_p, np.clip(f / safe_e, 0.0, 1.0), t_c)
    # |r + s·d1 - t·d2|², expanded.
    sq = rr + s * s * a + t_c * t_c * e + 2.0 * s * c - 2.0 * t_c * f - 2.0 * s * t_c * b
    return np.sqrt(np.maximum(sq, 0.0))


@dataclass(frozen=True, slots=True)
class CelloGeometry:
    """Hair, stick and strings as capsules.

    hair_frog_tcp_m, hair_tip_tcp_m (3,): ends of the hair's centre line in the tool frame [m].
    hair_normal_tcp (3,): unit normal of the hair ribbon toward the strings (tool frame).
    hair_radius_m: capsule radius of the hair [m].
    stick_frog_tcp_m, stick_tip_tcp_m (3,), stick_radius_m: the stick's capsule (tool frame) [m].
    string_bridge_base_m, string_nut_base_m (4, 3): string centre-line ends, A, D, G, C (base) [m].
    string_radius_m (4,): half the gauges [m].
    string_bowing_point_base_m (4, 3): where the fitted contact lies on each string [m].
    """

    hair_frog_tcp_m: NDArray[np.float64]
    hair_tip_tcp_m: NDArray[np.float64]
    hair_normal_tcp: NDArray[np.float64]
    hair_radius_m: float
    stick_frog_tcp_m: NDArray[np.float64]
    stick_tip_tcp_m: NDArray[np.float64]
    stick_radius_m: float
    string_bridge_base_m: NDArray[np.float64]
    string_nut_base_m: NDArray[np.float64]
    string_radius_m: NDArray[np.float64]
    string_bowing_point_base_m: NDArray[np.float64]

    @classmethod
    def from_rig_dict(cls, rig: Mapping[str, Any]) -> CelloGeometry:
        """From a parsed rig yaml with a `cello:` section; RigError naming what is missing."""
        cello = rig.get("cello") if isinstance(rig, Mapping) else None
        if not isinstance(cello, Mapping):
            raise RigError("rig has no 'cello:' section; run 'cellocc rig check --write' to fit one")
        try:
            hair, stick, strings = cello["hair"], cello["stick"], cello["strings"]
            missing = [s for s in STRING_NAMES if s not in strings]
            if missing:
                raise RigError(f"cello: strings lacks {', '.join(missing)} (need A, D, G, C)")
            return cls(
                hair_frog_tcp_m=_readonly(hair["frog_tcp_m"], (3,), "hair.frog_tcp_m"),
                hair_tip_tcp_m=_readonly(hair["tip_tcp_m"], (3,), "hair.tip_tcp_m"),
                hair_normal_tcp=_readonly(hair["normal_tcp"], (3,), "hair.normal_tcp"),
                hair_radius_m=_radius(hair["radius_m"], "hair.radius_m"),
                stick_frog_tcp_m=_readonly(stick["frog_tcp_m"], (3,), "stick.frog_tcp_m"),
                stick_tip_tcp_m=_readonly(stick["tip_tcp_m"], (3,), "stick.tip_tcp_m"),
                stick_radius_m=_radius(stick["radius_m"], "stick.radius_m"),
                string_bridge_base_m=_readonly([strings[s]["bridge_m"] for s in STRING_NAMES], (4, 3), "strings.*.bridge_m"),
                string_nut_base_m=_readonly([strings[s]["nut_m"] for s in STRING_NAMES], (4, 3), "strings.*.nut_m"),
                string_radius_m=_readonly([_radius(strings[s]["gauge_m"], f"strings.{s}.gauge_m") / 2.0
                                           for s in STRING_NAMES], (4,), "strings.*.gauge_m"),
                string_bowing_point_base_m=_readonly(
                    [strings[s]["bowing_point_m"] for s in STRING_NAMES], (4, 3), "strings.*.bowing_point_m"
                ),
            )
        except KeyError as exc:
            raise RigError(f"cello: missing key {exc}") from None
        except (TypeError, ValueError) as exc:
            raise RigError(f"cello: malformed section ({exc})") from None

    @property
    def hair_length_m(self) -> float:
        return float(np.linalg.norm(self.hair_tip_tcp_m - self.hair_frog_tcp_m))

    def _tool_segment_distances(
        self, T_base_tcp: ArrayLike, p0_tcp: NDArray[np.float64], p1_tcp: NDArray[np.float64], radius_m: float
    ) -> NDArray[np.float64]:
        T = np.asarray(T_base_tcp, dtype=float)
        if T.shape[-2:] != (4, 4):
            raise RigError(f"T_base_tcp must have shape (n, 4, 4), got {T.shape}")
        T = T.reshape(-1, 4, 4)
        R, p = T[:, :3, :3], T[:, :3, 3]
        a0 = R @ p0_tcp + p
        a1 = R @ p1_tcp + p
        d = segment_distances(a0, a1, self.string_bridge_base_m, self.string_nut_base_m)
        return d - radius_m - self.string_radius_m

    def hair_string_distances(self, T_base_tcp: ArrayLike) -> NDArray[np.float64]:
        """Signed surface distance [m] from the hair to each string, T_base_tcp (n, 4, 4) -> (n, 4).

        Columns are A, D, G, C; negative = the hair presses into the string.
        """
        return self._tool_segment_distances(T_base_tcp, self.hair_frog_tcp_m, self.hair_tip_tcp_m, self.hair_radius_m)

    def hair_string_distances_between(self, frog_base_m: ArrayLike, tip_base_m: ArrayLike) -> NDArray[np.float64]:
        """hair_string_distances (n, 4) [m] for the hair's ends already in the base frame, (n, 3) each
        (from UR5eModel.points_batch of hair_frog_tcp_m and hair_tip_tcp_m)."""
        a0, a1 = np.asarray(frog_base_m, dtype=float), np.asarray(tip_base_m, dtype=float)
        d = segment_distances(a0, a1, self.string_bridge_base_m, self.string_nut_base_m)
        return d - self.hair_radius_m - self.string_radius_m

    def stick_string_distances(self, T_base_tcp: ArrayLike) -> NDArray[np.float64]:
        """Signed surface distance [m] from the bow stick to each string, (n, 4, 4) -> (n, 4)."""
        return self._tool_segment_distances(T_base_tcp, self.stick_frog_tcp_m, self.stick_tip_tcp_m, self.stick_radius_m)

    def hair_contact_u(self, T_base_tcp: ArrayLike) -> NDArray[np.float64]:
        """Bow position [m]: where each string's bowing point projects on the hair, 0 at the frog end.

        T_base_tcp (n, 4, 4) -> (n, 4); the stroke variable for plots.
        """
        T = np.asarray(T_base_tcp, dtype=float)
        axis = self.hair_tip_tcp_m - self.hair_frog_tcp_m
        axis = axis / np.linalg.norm(axis)
        R, p = T[..., :3, :3], T[..., :3, 3]
        rel = self.string_bowing_point_base_m[None] - p[..., None, :]  # (n, 4, 3) base
        rel_tcp = np.einsum("nji,nkj->nki", R, rel)
        return (rel_tcp - self.hair_frog_tcp_m) @ axis
