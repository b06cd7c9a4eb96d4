"""Strokes in bow coordinates: where each bow fraction puts the hair on its string, and how a
stroke is cut into straight tool moves that keep the planned penetration.

The taught frog and tip waypoints of a string are the calibration: their bow state
(`BowModel.state`) gives the hair places u_frog, u_tip [m from the frog end of the hair], the
sounding points and the skew and tilt there. A bow fraction b in 0..1 (0 = frog) plays

- hair place u = u_frog + b·(u_tip - u_frog): the hair slides along itself;
- sounding point: the rig's `contact.strings.X.sounding_point_m`, else the taught ones
  interpolated in b;
- inclination: the taught frog's and tip's roll about the string, interpolated in b (-3 to
  +2° on the reference rig). The taught roll is part of the calibration: seated (0°) instead,
  Twinkle's D<->A crossings take 0.35-0.36 s against 0.34 s and three of its notes start 2-10 ms
  late, while the taught roll still keeps the deflected hair 1.03 mm (seated: 1.52 mm) from the
  neighbours. The roll no longer lifts the hair: the penetration is planned at every place;
- skew and tilt: the taught ones interpolated in b (the frog's throughout with
  `bowing.orientation: hold_frog`);
- penetration: what presses with `contact.default_force_n` there (or the note's force, from the
  dynamics pass), `ContactModel.penetration_m` (quadratic in u: the hair is a tensioned string).

A note's own force and sounding point (`force_n`, `sounding_point_m` of `coordinates`,
`transforms`, `poses` and the chord measures; None = the defaults above) replace the default
force and the planned sounding point: the note is bowed that far from the bridge at every bow
fraction.

`poses` turns these into TCP poses with `BowModel.pose` (one call for any number of places).

A `movel` between two such poses is a straight line with slerped rotation: its hair leaves the
planned curve in between. `pieces` finds the fewest equal parts of a stroke whose chords keep
the hair within `contact.penetration_tolerance_m` of the planned penetration at the hair place
it passes (measured with `BowModel.state` at PIECE_SAMPLES points of each chord). The
penetration's second derivative along the hair is constant (2F/(T_h·L_h)), so a chord's error
depends on its length alone and equal parts are the fewest: at 1.5 N on a 0.6 m hair at 60 N,
one chord may span about 0.17 m of hair.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.bow_state import BowModel, readonly
from compiler.contact_force import ContactModel
from compiler.ir.common import String
from compiler.kinematics.pose import interpolate_frames, matrix_to_pose
from compiler.rig import Rig

# Points of each chord at which the penetration error is measured (the error is a smooth,
# parabola-like bump, zero at both ends: 8 intervals find its top within 1/64 of it, 4.7 µm at
# the tolerance, inside PIECE_SAMPLING_MARGIN_M).
PIECE_SAMPLES = 9
# Measured chords keep this much inside the tolerance, for what falls between the samples.
PIECE_SAMPLING_MARGIN_M = 0.00001
# No stroke is cut into more pieces than this (a full bow needs about 4).
MAX_PIECES = 64


@dataclass(frozen=True, slots=True)
class BowCoordinates:
    """Planned bow coordinates of n places on one string, arrays (n,)."""

    hair_place_m: NDArray[np.float64]
    sounding_point_m: NDArray[np.float64]
    penetration_m: NDArray[np.float64]
    skew_deg: NDArray[np.float64]
    tilt_deg: NDArray[np.float64]
    inclination_deg: NDArray[np.float64]


@dataclass(frozen=True)
class BowPlan:
    """Per string A, D, G, C (arrays (4, 2): frog, tip): the taught waypoints in bow coordinates.

    hair_place_m, sounding_point_m [m], skew_deg, tilt_deg; near_rotvec (4, 3): the taught
    frog's rotation vector, so that planned poses keep its branch (|r| near π on A).
    """

    bow: BowModel
    contact: ContactModel
    force_n: float
    hair_place_m: NDArray[np.float64]
    sounding_point_m: NDArray[np.float64]
    skew_deg: NDArray[np.float64]
    tilt_deg: NDArray[np.float64]
    inclination_deg: NDArray[np.float64]
    near_rotvec: NDArray[np.float64]

    @classmethod
    def from_rig(cls, rig: Rig) -> BowPlan:
        bow = BowModel.from_rig_dict(rig.raw)
        contact = rig.contact
        ends = np.array([[rig.line(s).frog_pose, rig.line(s).tip_pose] for s in String])  # (4, 2, 6)
        st = bow.state(ends.reshape(-1, 6))
        k = np.repeat(np.arange(4), 2)
        rows = np.arange(8)

        def pick(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return a[rows, k].reshape(4, 2)

        sounding = pick(st.sounding_point_m)
        fixed = ~np.isnan(contact.sounding_point_m)
        sounding[fixed] = contact.sounding_point_m[fixed, None]
        skew, tilt = pick(st.skew_deg), pick(st.tilt_deg)
        if rig.bowing.orientation == "hold_frog":
            skew[:, 1], tilt[:, 1] = skew[:, 0], tilt[:, 0]
        return cls(bow, contact, contact.default_force_n, readonly(pick(st.hair_place_m)), readonly(sounding),
                   readonly(skew), readonly(tilt), readonly(pick(st.inclination_deg)), readonly(ends[:, 0, 3:]))

    def length_m(self, s: String) -> float:
        """The bow's length on s: the hair between the taught frog's and tip's contact [m]."""
        return float(abs(self.hair_place_m[s.order, 1] - self.hair_place_m[s.order, 0]))

    def coordinates(self, s: String, b: ArrayLike, force_n: float | None = None,
                    sounding_point_m: float | None = None) -> BowCoordinates:
        """The planned bow coordinates at bow fractions b (n,) on s (a note's force [N] and sounding
        point [m from the bridge]; None: the defaults)."""
        b = np.atleast_1d(np.asarray(b, dtype=float))
        k = s.order

        def lerp(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return a[k, 0] + b * (a[k, 1] - a[k, 0])

        u = lerp(self.hair_place_m)
        sp = lerp(self.sounding_point_m) if sounding_point_m is None else np.full(b.shape, float(sounding_point_m))
        return BowCoordinates(u, sp, self._penetration(k, u, sp, force_n), lerp(self.skew_deg), lerp(self.tilt_deg),
                              lerp(self.inclination_deg))

    def planned_penetration_m(self, s: String, hair_place_m: ArrayLike, force_n: float | None = None,
                              sounding_point_m: float | None = None) -> NDArray[np.float64]:
        """The planned penetration [m] wherever the hair meets s at these places (n,) [m]: the
        force's penetration there, at the sounding point the plan has for that place."""
        k = s.order
        u = np.asarray(hair_place_m, dtype=float)
        if sounding_point_m is None:
            b = (u - self.hair_place_m[k, 0]) / (self.hair_place_m[k, 1] - self.hair_place_m[k, 0])
            sp = self.sounding_point_m[k, 0] + b * (self.sounding_point_m[k, 1] - self.sounding_point_m[k, 0])
        else:
            sp = np.full(u.shape, float(sounding_point_m))
        return self._penetration(k, u, sp, force_n)

    def _penetration(self, k: int, u: NDArray[np.float64], sp: NDArray[np.float64],
                     force_n: float | None = None) -> NDArray[np.float64]:
        sp4 = np.zeros(u.shape + (4,))
        sp4[..., k] = sp
        f = self.force_n if force_n is None else float(force_n)
        return self.contact.penetration_m(f, u[..., None], self.bow.hair_length_m, sp4)[..., k]

    def transforms(self, s: String, b: ArrayLike, force_n: float | None = None,
                   sounding_point_m: float | None = None) -> NDArray[np.float64]:
        """T_base_tcp (n, 4, 4) at bow fractions b (n,) on s."""
        c = self.coordinates(s, b, force_n, sounding_point_m)
        return self.bow.pose(s.order, c.hair_place_m, c.penetration_m, c.sounding_point_m, c.inclination_deg, c.skew_deg,
                             c.tilt_deg)

    def poses(self, s: String, b: ArrayLike, force_n: float | None = None,
              sounding_point_m: float | None = None) -> NDArray[np.float64]:
        """TCP poses (n, 6) [m, rad] at bow fractions b (n,) on s, rotation vectors near the taught frog's."""
        return matrix_to_pose(self.transforms(s, b, force_n, sounding_point_m), self.near_rotvec[s.order])

    def chord_errors_m(self, s: String, b0: ArrayLike, b1: ArrayLike, force_n: float | None = None,
                       sounding_point_m: float | None = None) -> NDArray[np.float64]:
        """Largest |penetration - planned penetration| [m] (n,) along the straight tool moves
        (position linear, rotation slerped, as movel runs them) from bow fraction b0 to b1 (n,) on s,
        at PIECE_SAMPLES points each."""
        b0, b1 = np.atleast_1d(np.asarray(b0, float)), np.atleast_1d(np.asarray(b1, float))
        T = interpolate_frames(self.transforms(s, b0, force_n, sounding_point_m),
                               self.transforms(s, b1, force_n, sounding_point_m), np.linspace(0.0, 1.0, PIECE_SAMPLES))
        return self.penetration_errors_m(s, T.reshape(-1, 4, 4), force_n,
                                         sounding_point_m).reshape(len(b0), PIECE_SAMPLES).max(axis=1)

    def penetration_errors_m(self, s: String, T_base_tcp: ArrayLike, force_n: float | None = None,
                             sounding_point_m: float | None = None) -> NDArray[np.float64]:
        """|penetration - planned penetration at the same hair place| [m] (n,) of TCP poses on s."""
        st = self.bow.state(T_base_tcp)
        k = s.order
        return np.abs(st.penetration_m[:, k] - self.planned_penetration_m(s, st.hair_place_m[:, k], force_n,
                                                                           sounding_point_m))

    def span_m(self, force_n: float | None = None) -> float:
        """The hair span [m] over which a chord of the pure hair-compliance parabola strays the
        tolerance: F·span²/(4·T_h·L_h) = tolerance (the planned penetration's own curvature)."""
        c = self.contact
        return float(np.sqrt(4.0 * c.hair_tension_n * self.bow.hair_length_m * c.penetration_tolerance_m
                             / (self.force_n if force_n is None else float(force_n))))

    def pieces_estimate(self, s: String, b0: ArrayLike, b1: ArrayLike, error_factor: float = 1.0,
                        force_n: float | None = None) -> NDArray[np.int64]:
        """The parts (n,) strokes b0 -> b1 (n,) on s need if each chord strayed error_factor times the
        parabola's sagitta (`span_m`): where `pieces` starts its search (on the reference rig the
        measured chords stray 0.88-1.09 times it)."""
        dh = np.abs(np.atleast_1d(np.asarray(b1, float)) - np.atleast_1d(np.asarray(b0, float))) * self.length_m(s)
        return np.maximum(1, np.ceil(dh * np.sqrt(error_factor) / self.span_m(force_n) - 1e-12)).astype(np.int64)

    def pieces(self, s: String, b0: ArrayLike, b1: ArrayLike, force_n: float | None = None,
               sounding_point_m: float | None = None) -> NDArray[np.int64]:
        """The fewest equal parts (n,) of the strokes b0 -> b1 (n,) on s whose chords each keep the
        hair within the tolerance of the planned penetration (see the module docstring): searched
        from `pieces_estimate`, each count measured (`chord_errors_m`) until n parts hold and
        n - 1 do not; at a note's force and sounding point (None: the defaults)."""
        b0, b1 = np.atleast_1d(np.asarray(b0, float)), np.atleast_1d(np.asarray(b1, float))
        limit = self.contact.penetration_tolerance_m - PIECE_SAMPLING_MARGIN_M
        fails = np.zeros(len(b0), dtype=np.int64)  # the most parts known to stray
        holds = np.full(len(b0), MAX_PIECES + 1, dtype=np.int64)  # the fewest known to hold
        holds[b0 == b1] = 1
        trial = np.where(b0 == b1, 1, np.minimum(self.pieces_estimate(s, b0, b1, force_n=force_n), MAX_PIECES))
        while True:
            todo = np.flatnonzero(holds - fails > 1)
            if not todo.size:
                break
            n = trial[todo]
            if np.any(n > MAX_PIECES):
                raise ValueError(f"a stroke on {s.value} needs more than {MAX_PIECES} moves to keep its penetration")
            owner = np.repeat(np.arange(len(todo)), n)
            f0 = np.concatenate([np.arange(k) / k for k in n])
            f1 = np.concatenate([np.arange(1, k + 1) / k for k in n])
            span = (b1 - b0)[todo][owner]
            err = self.chord_errors_m(s, b0[todo][owner] + f0 * span, b0[todo][owner] + f1 * span, force_n,
                                      sounding_point_m)
            worst = np.zeros(len(todo))
            np.maximum.at(worst, owner, err)
            ok = worst <= limit
            holds[todo[ok]] = n[ok]
            fails[todo[~ok]] = n[~ok]
            trial[todo] = np.where(ok, n - 1, n + 1)
        return holds
