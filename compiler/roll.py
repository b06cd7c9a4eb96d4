"""Crossings in contact: the bow rolls about the string it is on, through the double stop, onto the next.

Bow coordinates as in `compiler.bow_plan`: a bow fraction b of a string (its own calibration,
hair place u_frog..u_tip of that string) gives hair place, sounding point, penetration for the
force, skew, tilt and the taught inclination. A roll from string F to its neighbour T is a path
in one parameter, phase in [-1, 1]:

- phase -1 .. 0: on F at bow fraction b of F, every coordinate F's planned one (so the rigid
  hair keeps F's planned penetration) but the inclination, which goes linearly from F's planned
  one (-1) to the double-stop angle toward T (0, `BowModel.double_stop_deg`): the pose at 0 is
  `BowModel.double_stop_pose` from F's coordinates.
- phase 0 .. 1: on T at bow fraction b of T. The double stop, seen from T, has its own bow
  coordinates (hair place on T, penetration, sounding point, inclination, skew, tilt of T in
  that pose); each goes linearly from those (0+) to T's planned ones at b (+1), the hair place
  held at b's. So the path is continuous at 0 when b on T is `crossing_place` of b on F.

The double stop does not meet T at the same bow fraction: the hair crosses T where it crosses
it, while b is each string's own calibration (on the shipped rig D->A at b = 0.5 lands at
0.559 of A, at b = 1 at 1.09, off the bow). Where T's planned penetration at that place differs
from F's (which the rigid double stop presses into both) the difference is taken up over phase
0 .. 1 (within 0.1 mm on the shipped rig).

Both strings are pressed only in `double_stop_band`, judged with the hair's deflection shared
between the strings (`ContactModel.contact`, as `compiler.sounding` does): rigid, the hair
would touch T over a much wider span of phases than it really does.

Every function is vectorised: arrays (n,) broadcast together, a scalar is a batch of one.
`force_n` / `sounding_point_m`, None = the plan's (the rig's defaults), set the penetration
and sounding point of whichever string the hair is on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.bow_plan import BowCoordinates, BowPlan
from compiler.bow_state import BowState
from compiler.ir.common import String

# Newton steps (a slope measured once) for the double stop's roll and for inverting crossing_place
# (phase > 0 needs the double stop that lands on b of T): a fixed count, so that a sample's result
# does not depend on its batch; 4 reach 1e-16 m and 1e-15 on the shipped rig (2: 1e-10 m, 1e-9),
# and each result is checked against these: T's penetration [m], the landing [bow fraction].
_PENETRATION_TOLERANCE_M = 1e-10
_SLOPE_STEP_DEG = 1e-3
_SOLVE_STEPS = 4
_INVERSE_TOLERANCE = 1e-12
# Bisection steps for the band's edges: 2^-40 of a phase.
_BAND_STEPS = 40


def _adjacent(from_s: String, to_s: String) -> tuple[int, int]:
    k, j = from_s.order, to_s.order
    if abs(k - j) != 1:
        raise ValueError(f"a roll joins adjacent strings, not {from_s.value} and {to_s.value}")
    return k, j


def _batch(*arrays: ArrayLike | None) -> list[NDArray[np.float64] | None]:
    """The non-None arguments as float arrays broadcast to one shape (n,)."""
    given = [np.atleast_1d(np.asarray(a, float)) for a in arrays if a is not None]
    shaped = iter(np.broadcast_arrays(*given))
    return [None if a is None else np.array(next(shaped)).ravel() for a in arrays]


def _coordinates(plan: BowPlan, s: String, b: NDArray[np.float64], force_n: NDArray[np.float64] | None,
                 sounding_point_m: NDArray[np.float64] | None) -> BowCoordinates:
    """plan.coordinates, with the force and sounding point of this call where given."""
    c = plan.coordinates(s, b)
    if force_n is None and sounding_point_m is None:
        return c
    sp = c.sounding_point_m if sounding_point_m is None else sounding_point_m
    return BowCoordinates(c.hair_place_m, sp, plan.penetration_at(s.order, c.hair_place_m, sp, force_n), c.skew_deg,
                          c.tilt_deg, c.inclination_deg)


@dataclass(frozen=True, slots=True)
class _DoubleStop:
    """The double stops reached from n places on from_s: from_s's coordinates there, the
    inclination on from_s [deg] (n,), the landing's bow fraction on to_s (n,, unclipped), the state."""

    on_from: BowCoordinates
    inclination_deg: NDArray[np.float64]
    b_to: NDArray[np.float64]
    state: BowState


def _double_stop(plan: BowPlan, from_s: String, to_s: String, b_from: NDArray[np.float64],
                 force_n: NDArray[np.float64] | None, sounding_point_m: NDArray[np.float64] | None) -> _DoubleStop:
    """The double stops from bow fractions b_from of from_s: from_s's planned coordinates, rolled
    to where the rigid hair presses to_s by what the force needs there (see the module docstring)."""
    k, j = from_s.order, to_s.order
    c = _coordinates(plan, from_s, b_from, force_n, sounding_point_m)
    sp4 = np.zeros((len(b_from), 4))
    sp4[:, k] = c.sounding_point_m
    theta = plan.bow.double_stop_deg(sp4)[:, k, 0 if j < k else 1]
    u0, u1 = plan.hair_place_m[j]

    def excess(theta_deg: NDArray[np.float64]) -> tuple[NDArray[np.float64], BowState]:
        """to_s's rigid penetration beyond what the force needs where the hair meets it [m]."""
        st = plan.bow.state(plan.bow.pose(k, c.hair_place_m, c.penetration_m, c.sounding_point_m, theta_deg,
                                          c.skew_deg, c.tilt_deg))
        need = plan.penetration_at(j, st.hair_place_m[:, j], st.sounding_point_m[:, j], force_n)
        return st.penetration_m[:, j] - need, st

    first, _ = excess(theta)
    slope = (excess(theta + _SLOPE_STEP_DEG)[0] - first) / _SLOPE_STEP_DEG
    r = first
    for _ in range(_SOLVE_STEPS):  # a fixed count: each sample's result is independent of its batch
        theta = theta - r / slope
        r, st = excess(theta)
    if not np.all(np.abs(r) <= _PENETRATION_TOLERANCE_M):
        raise ValueError(f"no double stop {from_s.value}-{to_s.value} presses both strings as planned here")
    return _DoubleStop(c, theta, (st.hair_place_m[:, j] - u0) / (u1 - u0), st)


def crossing_place(plan: BowPlan, from_s: String, to_s: String, b_from: ArrayLike, *,
                   force_n: ArrayLike | None = None, sounding_point_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """The bow fraction (n,) on to_s of the double-stop pose reached from bow fractions b_from (n,) on
    from_s: where the roll lands; NaN where that lies off to_s's bow (outside 0..1)."""
    _adjacent(from_s, to_s)
    b, f, sp = _batch(b_from, force_n, sounding_point_m)
    b_to = _double_stop(plan, from_s, to_s, b, f, sp).b_to
    return np.where((b_to >= 0.0) & (b_to <= 1.0), b_to, np.nan)


def _from_side(plan: BowPlan, from_s: String, ds: _DoubleStop, phase: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses on from_s at phases in [-1, 0]: its planned coordinates, rolled toward the double stop ds."""
    c, w = ds.on_from, phase + 1.0
    inclination = (1.0 - w) * c.inclination_deg + w * ds.inclination_deg
    return plan.bow.pose(from_s.order, c.hair_place_m, c.penetration_m, c.sounding_point_m, inclination, c.skew_deg,
                         c.tilt_deg)


def _to_side(plan: BowPlan, to_s: String, b_to: NDArray[np.float64], phase: NDArray[np.float64], ds: _DoubleStop,
             force_n: NDArray[np.float64] | None, sp: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Poses on to_s at b_to, phases in (0, 1]: from the double stop ds (as seen from to_s) to the plan,
    pressing with the force wherever the sounding point is on the way."""
    j = to_s.order
    c = _coordinates(plan, to_s, b_to, force_n, sp)
    st, w = ds.state, phase

    def blend(at_ds: NDArray[np.float64], planned: NDArray[np.float64]) -> NDArray[np.float64]:
        return (1.0 - w) * at_ds + w * planned

    sounding = blend(st.sounding_point_m[:, j], c.sounding_point_m)
    return plan.bow.pose(j, c.hair_place_m, plan.penetration_at(j, c.hair_place_m, sounding, force_n), sounding,
                         blend(st.inclination_deg[:, j], c.inclination_deg), blend(st.skew_deg[:, j], c.skew_deg),
                         blend(st.tilt_deg[:, j], c.tilt_deg))


def _landing_on(plan: BowPlan, from_s: String, to_s: String, b_to: NDArray[np.float64],
                force_n: NDArray[np.float64] | None, sp: NDArray[np.float64] | None) -> _DoubleStop:
    """The double stops landing on bow fractions b_to (n,) of to_s: crossing_place inverted by Newton steps."""
    x = b_to.copy()
    ds = _double_stop(plan, from_s, to_s, x, force_n, sp)
    step = 1e-4
    slope = (_double_stop(plan, from_s, to_s, x + step, force_n, sp).b_to - ds.b_to) / step
    for _ in range(_SOLVE_STEPS):
        x = x - (ds.b_to - b_to) / slope
        ds = _double_stop(plan, from_s, to_s, x, force_n, sp)
    if not np.all(np.abs(ds.b_to - b_to) <= _INVERSE_TOLERANCE):
        raise ValueError(f"no double stop from {from_s.value} lands on these places of {to_s.value}")
    return ds


def _part(a: NDArray[np.float64] | None, m: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    return None if a is None else a[m]


def _subset(ds: _DoubleStop, m: NDArray[np.bool_]) -> _DoubleStop:
    c = BowCoordinates(*(getattr(ds.on_from, name)[m] for name in BowCoordinates.__slots__))
    st = BowState(*(getattr(ds.state, name)[m] for name in BowState.__slots__))
    return _DoubleStop(c, ds.inclination_deg[m], ds.b_to[m], st)


def roll_transforms(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, phase: ArrayLike,
                    force_n: ArrayLike | None = None, sounding_point_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """T_base_tcp (n, 4, 4) of a roll from from_s to its neighbour to_s at phases (n,) in [-1, 1]:
    phase <= 0 on from_s at bow fraction b (of from_s), > 0 on to_s at bow fraction b (of to_s);
    see the module docstring. Continuous at 0 where b on to_s = crossing_place(b on from_s)."""
    _adjacent(from_s, to_s)
    b, ph, f, sp = _batch(b, phase, force_n, sounding_point_m)
    if np.any(~(np.abs(ph) <= 1.0)):
        raise ValueError("a roll's phase lies in [-1, 1]")
    T = np.empty((len(b), 4, 4))
    neg, pos = ph <= 0.0, ph > 0.0
    if neg.any():
        ds = _double_stop(plan, from_s, to_s, b[neg], _part(f, neg), _part(sp, neg))
        T[neg] = _from_side(plan, from_s, ds, ph[neg])
    if pos.any():
        ds = _landing_on(plan, from_s, to_s, b[pos], _part(f, pos), _part(sp, pos))
        T[pos] = _to_side(plan, to_s, b[pos], ph[pos], ds, _part(f, pos), _part(sp, pos))
    return T


def double_stop_band(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, *, force_n: ArrayLike | None = None,
                     sounding_point_m: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(phase_lo, phase_hi), arrays (n,): the phases around 0 in which the hair presses both strings
    (the deflection-shared contact, `ContactModel.contact`), for the roll at bow fractions b (n,) of
    from_s and, past the double stop, at their landing (the unclipped crossing place) on to_s: the
    bow held still. -1 or 1 where both stay pressed to the roll's end."""
    k, j = _adjacent(from_s, to_s)
    b, f, sp = _batch(b, force_n, sounding_point_m)
    ds = _double_stop(plan, from_s, to_s, b, f, sp)

    def both_pressed(phase: NDArray[np.float64]) -> NDArray[np.bool_]:
        T = np.empty((len(b), 4, 4))
        neg, pos = phase <= 0.0, phase > 0.0
        if neg.any():
            T[neg] = _from_side(plan, from_s, _subset(ds, neg), phase[neg])
        if pos.any():
            T[pos] = _to_side(plan, to_s, ds.b_to[pos], phase[pos], _subset(ds, pos), _part(f, pos), _part(sp, pos))
        force = plan.contact.contact(plan.bow.state(T), plan.bow.hair_length_m).force_n
        return (force[:, k] > 0.0) & (force[:, j] > 0.0)

    if not both_pressed(np.zeros(len(b))).all():
        raise ValueError(f"the double stop {from_s.value}-{to_s.value} does not press both strings")

    def edge(outer: float) -> NDArray[np.float64]:
        inside, outside = np.zeros(len(b)), np.full(len(b), outer)
        to_the_end = both_pressed(outside)
        for _ in range(_BAND_STEPS):
            mid = 0.5 * (inside + outside)
            hit = both_pressed(mid)
            inside, outside = np.where(hit, mid, inside), np.where(hit, outside, mid)
        return np.where(to_the_end, outer, 0.5 * (inside + outside))

    return edge(-1.0), edge(1.0)
