"""Crossings in contact: the bow rolls about the string it is on, through the double stop, onto the next.

Bow coordinates as in `compiler.bow_plan`: a bow fraction b of a string (its own calibration,
hair place u_frog..u_tip of that string) gives hair place, sounding point, penetration for the
force, skew, tilt and the taught inclination. A roll from string F to its neighbour T is a path
in one parameter, phase in [-1, 1]:

- phase -1 .. 0: on F at bow fraction b of F, every coordinate F's planned one (so the rigid
  hair keeps F's planned penetration) but the inclination, which goes linearly from F's planned
  one (-1) to the double stop's (0): the roll toward T at which the rigid hair presses T by what
  the force needs where it meets T (within 1.1 deg of `BowModel.double_stop_deg`, the angle of
  equal penetrations, which near the frog and the tip would press T 0.3-0.6 mm off its need).
- phase 0 .. 1: on T at bow fraction b of T. The double stop, seen from T, has its own bow
  coordinates (hair place on T, penetration, sounding point, inclination, skew, tilt of T in
  that pose); each goes linearly from those (0+) to T's planned ones at b (+1), the hair place
  held at b's. So the path is continuous at 0 when b on T is `crossing_place` of b on F.

The hair pivots on F, then on T: the two sides meet at the double stop at an angle. Within
CORNER_PHASE of 0 the pose blends (quintic, C2) from F's side extended past 0 (pressing T deeper)
to T's extended before 0 (pressing F deeper), so that a trajectory through it need not stop there
(unblended, the pose's tangent in phase turns by 60-77 % there). At -1 and +1 the linear blends
start and stop: a trajectory that joins strokes there should bring the phase's rate to 0.

The double stop does not meet T at the same bow fraction: the hair crosses T where it crosses
it, while b is each string's own calibration (on the shipped rig D->A at b = 0.5 lands at
0.559 of A, at b = 1 at 1.09, off the bow). Nor does it meet T where T's plan bows it: on the
shipped rig (whose strings' taught waypoints differ) the sounding point on T is 2-29 mm and the
skew up to 8 deg off T's planned ones; phase 0 .. 1 takes that up, the hair pressing T by what
the force needs at the sounding point it passes.

Both strings are pressed only in `double_stop_band`, judged with the hair's deflection shared
between the strings (`ContactModel.contact`, as `compiler.sounding` does): rigid, the hair
would touch T over a much wider span of phases than it really does.

A rock (alternating strings) rolls only as far as `rock_phases`: either side of the double stop,
the phase at which the string left is ROCK_CLEARANCE_M clear of the deflected hair.

Every function is vectorised: arrays (n,) broadcast together, a scalar is a batch of one.
`force_n` / `sounding_point_m`, None = the plan's (the rig's defaults), set the penetration
and sounding point of whichever string the hair is on.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.bow_plan import BowCoordinates, BowPlan
from compiler.bow_state import BowState
from compiler.contact_force import Contact
from compiler.ir.common import String
from compiler.kinematics.pose import matrix_to_rotvec, rotvec_to_matrix

# Newton steps (a slope measured once) for the double stop's roll and for inverting crossing_place
# (phase > 0 needs the double stop that lands on b of T): a fixed count, so that a sample's result
# does not depend on its batch; 4 reach 1e-16 m and 1e-15 on the shipped rig (2: 1e-10 m, 1e-9),
# and each result is checked against these: T's penetration [m], the landing [bow fraction].
_PENETRATION_TOLERANCE_M = 1e-10
_SLOPE_STEP_DEG = 1e-3
_SOLVE_STEPS = 4
# Newton steps from a nearby double stop's roll and slope (inverting crossing_place moves the place
# by at most 0.1 of the bow, then by ever less): the inverted landings still reach 2e-16 m, 2e-15
# on the shipped rig, in 16 bow-state evaluations instead of 36.
_WARM_STEPS = 2
_INVERSE_TOLERANCE = 1e-12
# The two sides meet at the double stop at an angle (the hair pivots on from_s, then on to_s):
# within this phase of it the pose goes from one side's (extended past 0) to the other's on a
# quintic blend, C2. Extended, each side keeps its own string's penetration and presses the other
# deeper; blended, the string the hair is on stays within 0.061 mm of its penetration on the
# shipped rig (0.05: 0.015 mm, 0.1: 0.030 mm; the wider, the faster the roll at the arm's limits:
# D->G at mid-bow rest to rest 0.405, 0.395, 0.381 s for 0.05, 0.1, 0.2).
CORNER_PHASE = 0.3
# Bisection steps for the band's edges: 2^-40 of a phase.
_BAND_STEPS = 40
# How far a rock keeps the string it leaves clear (the issue: 0.5 mm) [m].
ROCK_CLEARANCE_M = 0.0005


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
    slope_m_per_deg: NDArray[np.float64]  # d(to_s's penetration excess)/d(inclination), for warm starts
    excess_m: NDArray[np.float64]  # to_s's penetration beyond what the force needs (the solve's residual)


def _double_stop(plan: BowPlan, from_s: String, to_s: String, b_from: NDArray[np.float64],
                 force_n: NDArray[np.float64] | None, sounding_point_m: NDArray[np.float64] | None,
                 near: _DoubleStop | None = None) -> _DoubleStop:
    """The double stops from bow fractions b_from of from_s: from_s's planned coordinates, rolled
    to where the rigid hair presses to_s by what the force needs there (see the module docstring);
    near: the double stops of nearby places, whose roll and slope start fewer Newton steps."""
    k, j = from_s.order, to_s.order
    c = _coordinates(plan, from_s, b_from, force_n, sounding_point_m)
    u0, u1 = plan.hair_place_m[j]

    def excess(theta_deg: NDArray[np.float64]) -> tuple[NDArray[np.float64], BowState]:
        """to_s's rigid penetration beyond what the force needs where the hair meets it [m]."""
        st = plan.bow.state(plan.bow.pose(k, c.hair_place_m, c.penetration_m, c.sounding_point_m, theta_deg,
                                          c.skew_deg, c.tilt_deg))
        need = plan.penetration_at(j, st.hair_place_m[:, j], st.sounding_point_m[:, j], force_n)
        return st.penetration_m[:, j] - need, st

    if near is None:
        sp4 = np.zeros((len(b_from), 4))
        sp4[:, k] = c.sounding_point_m
        theta = plan.bow.double_stop_deg(sp4)[:, k, 0 if j < k else 1]
        r, _ = excess(theta)
        slope = (excess(theta + _SLOPE_STEP_DEG)[0] - r) / _SLOPE_STEP_DEG
        steps = _SOLVE_STEPS
    else:
        theta, slope, steps = near.inclination_deg, near.slope_m_per_deg, _WARM_STEPS
        r, _ = excess(theta)
    for _ in range(steps):  # a fixed count: each sample's result is independent of its batch
        theta = theta - r / slope
        r, st = excess(theta)
    ds = _DoubleStop(c, theta, (st.hair_place_m[:, j] - u0) / (u1 - u0), st, slope, r)
    if near is None:  # warm starts are steps of a search, whose caller checks its result
        _check(ds, from_s, to_s)
    return ds


def _check(ds: _DoubleStop, from_s: String, to_s: String) -> None:
    if not np.all(np.abs(ds.excess_m) <= _PENETRATION_TOLERANCE_M):
        raise ValueError(f"no double stop {from_s.value}-{to_s.value} presses both strings as planned here")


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
    st = ds.state
    # the inclination goes linearly; the rest (sounding point, skew, tilt) starts with zero slope, so
    # that leaving the double stop the bow only rolls, as it arrives (the corner stays a pivot's)
    lin, slow = phase, phase * phase * phase

    def blend(at_ds: NDArray[np.float64], planned: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
        return (1.0 - w) * at_ds + w * planned

    sounding = blend(st.sounding_point_m[:, j], c.sounding_point_m, slow)
    return plan.bow.pose(j, c.hair_place_m, plan.penetration_at(j, c.hair_place_m, sounding, force_n), sounding,
                         blend(st.inclination_deg[:, j], c.inclination_deg, lin),
                         blend(st.skew_deg[:, j], c.skew_deg, slow), blend(st.tilt_deg[:, j], c.tilt_deg, slow))


def _landing_on(plan: BowPlan, from_s: String, to_s: String, b_to: NDArray[np.float64],
                force_n: NDArray[np.float64] | None, sp: NDArray[np.float64] | None) -> _DoubleStop:
    """The double stops landing on bow fractions b_to (n,) of to_s: crossing_place inverted by Newton steps."""
    x = b_to.copy()
    ds = _double_stop(plan, from_s, to_s, x, force_n, sp)
    step = 1e-4
    slope = (_double_stop(plan, from_s, to_s, x + step, force_n, sp, ds).b_to - ds.b_to) / step
    for _ in range(_SOLVE_STEPS):
        x = x - (ds.b_to - b_to) / slope
        ds = _double_stop(plan, from_s, to_s, x, force_n, sp, ds)
    _check(ds, from_s, to_s)
    if not np.all(np.abs(ds.b_to - b_to) <= _INVERSE_TOLERANCE):
        raise ValueError(f"no double stop from {from_s.value} lands on these places of {to_s.value}")
    return ds


def departure_place(plan: BowPlan, from_s: String, to_s: String, b_to: ArrayLike, *,
                    force_n: ArrayLike | None = None, sounding_point_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """crossing_place inverted: the bow fractions (n,) on from_s whose double stops land on b_to (n,) of to_s."""
    _adjacent(from_s, to_s)
    b, f, sp = _batch(b_to, force_n, sounding_point_m)
    u0, u1 = plan.hair_place_m[from_s.order]
    return (_landing_on(plan, from_s, to_s, b, f, sp).on_from.hair_place_m - u0) / (u1 - u0)


def _part(a: NDArray[np.float64] | None, m: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    return None if a is None else a[m]


def _subset(ds: _DoubleStop, m: NDArray[np.bool_]) -> _DoubleStop:
    c = BowCoordinates(*(getattr(ds.on_from, name)[m] for name in BowCoordinates.__slots__))
    st = BowState(*(getattr(ds.state, name)[m] for name in BowState.__slots__))
    return _DoubleStop(c, ds.inclination_deg[m], ds.b_to[m], st, ds.slope_m_per_deg[m], ds.excess_m[m])


def _blend_frames(T_a: NDArray[np.float64], T_b: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Frames a fraction w (n,) of the way from T_a to T_b (n, 4, 4): position linear, rotation on the shortest arc."""
    R_a = T_a[:, :3, :3]
    delta = matrix_to_rotvec(np.swapaxes(R_a, 1, 2) @ T_b[:, :3, :3])
    out = T_a.copy()
    out[:, :3, :3] = R_a @ rotvec_to_matrix(w[:, None] * delta)
    out[:, :3, 3] += w[:, None] * (T_b[:, :3, 3] - T_a[:, :3, 3])
    return out


def _poses(plan: BowPlan, from_s: String, to_s: String, ds: _DoubleStop, b_to: NDArray[np.float64],
           phase: NDArray[np.float64], force_n: NDArray[np.float64] | None,
           sp_to: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The roll's poses at phases (n,) through the double stops ds landing on b_to (n,) of to_s, toward
    to_s's planned coordinates at sounding points sp_to (None: the plan's)."""
    T = np.empty((len(phase), 4, 4))
    on_from, on_to = phase < CORNER_PHASE, phase > -CORNER_PHASE
    T_from = _from_side(plan, from_s, _subset(ds, on_from), phase[on_from])
    T_to = _to_side(plan, to_s, b_to[on_to], phase[on_to], _subset(ds, on_to), _part(force_n, on_to),
                    _part(sp_to, on_to))
    both = on_from & on_to
    T[on_from], T[on_to] = T_from, T_to
    x = (phase[both] + CORNER_PHASE) / (2.0 * CORNER_PHASE)
    T[both] = _blend_frames(T_from[both[on_from]], T_to[both[on_to]], x * x * x * (10.0 - 15.0 * x + 6.0 * x * x))
    return T


def roll_transforms(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, phase: ArrayLike,
                    force_n: ArrayLike | None = None, sounding_point_m: ArrayLike | None = None,
                    to_sounding_point_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """T_base_tcp (n, 4, 4) of a roll from from_s to its neighbour to_s at phases (n,) in [-1, 1]:
    phase <= 0 on from_s at bow fraction b (of from_s), > 0 on to_s at bow fraction b (of to_s);
    see the module docstring. Continuous at 0 where b on to_s = crossing_place(b on from_s).
    sounding_point_m is from_s's (the double stop's, as in crossing_place); to_sounding_point_m
    the one to_s's side goes to (None: the same), so that notes at different sounding points roll
    without a jump at the double stop."""
    _adjacent(from_s, to_s)
    b, ph, f, sp, sp_to = _batch(b, phase, force_n, sounding_point_m,
                                 sounding_point_m if to_sounding_point_m is None else to_sounding_point_m)
    if np.any(~(np.abs(ph) <= 1.0)):
        raise ValueError("a roll's phase lies in [-1, 1]")
    T = np.empty((len(b), 4, 4))
    for m, landed in ((ph <= 0.0, False), (ph > 0.0, True)):
        if m.any():
            bm, fm, spm = b[m], _part(f, m), _part(sp, m)
            ds = _landing_on(plan, from_s, to_s, bm, fm, spm) if landed else _double_stop(plan, from_s, to_s, bm, fm, spm)
            T[m] = _poses(plan, from_s, to_s, ds, bm if landed else ds.b_to, ph[m], fm, _part(sp_to, m))
    return T


def _edges(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, force_n: ArrayLike | None,
           sounding_point_m: ArrayLike | None, touching: Callable[[Contact, int, int], NDArray[np.bool_]],
           what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The phases either side of the double stop (n,) where `touching(contact, k, j)` (true at the
    double stop) ends, bisected on the still bow's roll; -1 or 1 where it holds to the roll's end."""
    k, j = _adjacent(from_s, to_s)
    b, f, sp = _batch(b, force_n, sounding_point_m)
    ds = _double_stop(plan, from_s, to_s, b, f, sp)

    def holds(phase: NDArray[np.float64]) -> NDArray[np.bool_]:
        T = _poses(plan, from_s, to_s, ds, ds.b_to, phase, f, sp)
        return touching(plan.contact.contact(plan.bow.state(T), plan.bow.hair_length_m), k, j)

    if not holds(np.zeros(len(b))).all():
        raise ValueError(f"the double stop {from_s.value}-{to_s.value} does not {what}")

    # both sides bisected in one batch (rows n.. are the side toward +1): each step is one contact call
    n = len(b)
    twice = np.r_[np.arange(n), np.arange(n)]
    ds, f, sp = _subset(ds, twice), _part(f, twice), _part(sp, twice)  # what holds() reads
    outer = np.r_[np.full(n, -1.0), np.full(n, 1.0)]
    inside, outside = np.zeros(2 * n), outer.copy()
    to_the_end = holds(outside)
    for _ in range(_BAND_STEPS):
        mid = 0.5 * (inside + outside)
        hit = holds(mid)
        inside, outside = np.where(hit, mid, inside), np.where(hit, outside, mid)
    edges = np.where(to_the_end, outer, outside)  # the side where it no longer holds
    return edges[:n], edges[n:]


def double_stop_band(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, *, force_n: ArrayLike | None = None,
                     sounding_point_m: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(phase_lo, phase_hi), arrays (n,): the phases around 0 in which the hair presses both strings
    (the deflection-shared contact, `ContactModel.contact`), for the roll at bow fractions b (n,) of
    from_s and, past the double stop, at their landing (the unclipped crossing place) on to_s: the
    bow held still. -1 or 1 where both stay pressed to the roll's end."""

    def both_pressed(c: Contact, k: int, j: int) -> NDArray[np.bool_]:
        return (c.force_n[:, k] > 0.0) & (c.force_n[:, j] > 0.0)

    return _edges(plan, from_s, to_s, b, force_n, sounding_point_m, both_pressed, "press both strings")


def rock_phases(plan: BowPlan, from_s: String, to_s: String, b: ArrayLike, clearance_m: float = ROCK_CLEARANCE_M, *,
                force_n: ArrayLike | None = None, sounding_point_m: ArrayLike | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(phase_from, phase_to), arrays (n,): the phases nearest the double stop at which the hair, on
    from_s (phase <= 0) or on to_s (> 0), keeps the other string clearance_m clear once the hair and
    strings have deflected (`Contact.deflected_gap_m`): how far a rock must roll either side; the
    still bow at b of from_s and its landing on to_s, as `double_stop_band`. -1 or 1 where the roll
    never clears it (the plan's own inclination keeps the neighbours about 1 mm clear)."""

    def near(c: Contact, k: int, j: int) -> NDArray[np.bool_]:
        return (c.deflected_gap_m[:, j] < clearance_m) & (c.deflected_gap_m[:, k] < clearance_m)

    return _edges(plan, from_s, to_s, b, force_n, sounding_point_m, near, "press both strings")
