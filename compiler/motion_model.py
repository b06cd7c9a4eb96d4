"""How the UR controller times `movej` and `movel`: one model, shared by the
compiler's timing pass and the URScript interpreter.

Each move follows a path parameter s from 0 to `distance` with a trapezoid
speed profile (a triangle when the cruise speed is never reached):
accelerate at `accel`, cruise at `cruise_speed`, decelerate at `accel`,
symmetric. The path parameter is the leading joint's angle for movej [rad]
(all joints move in proportion, so they start and stop together) and the
TCP's path length for movel [m] (the rotation angle [rad] if the position
does not change).

With t = 0 the profile is the fastest one within `a` and `v`. With t > 0 the
controller keeps the *shape* of that profile and stretches it in time to
last exactly t: every phase is scaled by k = t / T_fastest, so the speed
scales by 1/k and the acceleration by 1/k². This holds whether t is longer
than the fastest move (k > 1: gentler than a, v) or shorter (k < 1: faster
than a and v, as the controller's "t takes priority" says). The real UR5e's
RTDE logs bear this out, not the alternative that keeps `a` and lowers the
cruise speed (docs/interpreter.md, tests/motion_model/test_reference_log.py).

Time is on the move's clock: 0 at the start, `duration_s` at the end. The
controller samples a move on its 2 ms grid, see `tick_times`.

Continuous trajectories (piecewise quintic joint splines, compiler.ir.motion.Trajectory) are
followed per tick with speedj (docs/continuous_motion.md); `quintic_extrema` gives their exact
per-segment peaks, which bound what that following commands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from compiler.kinematics.pose import rotation_angle_between

# movel's path is its rotation angle when the TCP moves less than this [m].
MOVEL_POSITION_EPS_M = 1e-5
# Slack [s] when cutting a duration into control periods, so that 0.5 s is 250 periods of 2 ms, not 251.
_TICK_SLACK_S = 1e-9


@dataclass(frozen=True, slots=True)
class MoveProfile:
    """Speed profile of one move along a path of length `distance`.

    distance: path length [rad] (movej) or [m] (movel). duration_s: total [s].
    cruise_speed: peak path speed [rad/s or m/s]. accel: path acceleration
    magnitude in the ramps [rad/s² or m/s²]. t_accel_s: length of each ramp [s]
    (duration_s / 2 for a triangle).
    """

    distance: float
    duration_s: float
    cruise_speed: float
    accel: float
    t_accel_s: float

    @property
    def is_triangle(self) -> bool:
        return 2.0 * self.t_accel_s >= self.duration_s - 1e-12

    def s(self, t_s: ArrayLike) -> NDArray[np.float64] | float:
        """Path position at move time t_s [s] (any shape), clipped to [0, distance]."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        ta, T, a = self.t_accel_s, self.duration_s, self.accel
        ramp_up = 0.5 * a * t**2
        cruise = 0.5 * a * ta**2 + self.cruise_speed * (t - ta)
        ramp_down = self.distance - 0.5 * a * (T - t) ** 2
        out = np.where(t <= ta, ramp_up, np.where(t < T - ta, cruise, ramp_down))
        out = np.clip(out, 0.0, self.distance)
        return float(out) if out.ndim == 0 else out

    def sd(self, t_s: ArrayLike) -> NDArray[np.float64] | float:
        """Path speed at move time t_s [s]; 0 outside [0, duration_s]."""
        t = np.asarray(t_s, dtype=float)
        ta, T, a = self.t_accel_s, self.duration_s, self.accel
        out = np.where(t <= ta, a * t, np.where(t < T - ta, self.cruise_speed, a * (T - t)))
        out = np.where((t < 0.0) | (t > T), 0.0, np.clip(out, 0.0, self.cruise_speed))
        return float(out) if out.ndim == 0 else out

    def sdd(self, t_s: ArrayLike) -> NDArray[np.float64] | float:
        """Path acceleration at move time t_s [s] (+accel, 0, -accel by phase; 0 outside the move)."""
        t = np.asarray(t_s, dtype=float)
        ta, T, a = self.t_accel_s, self.duration_s, self.accel
        out = np.where(t < ta, a, np.where(t < T - ta, 0.0, -a))
        out = np.where((t < 0.0) | (t > T) | (self.distance == 0.0), 0.0, out)
        return float(out) if out.ndim == 0 else out


def move_profile(distance: float, a: float, v: float, t: float = 0.0) -> MoveProfile:
    """The controller's profile for a move of `distance` >= 0 with accel `a` > 0, speed `v` > 0
    (units of the path: rad or m) and, if `t` > 0, a fixed duration t [s]."""
    for name, x in (("distance", distance), ("a", a), ("v", v), ("t", t)):
        if not math.isfinite(x):
            raise ValueError(f"move_profile: {name} must be finite, got {x}")
    if distance < 0 or a <= 0 or v <= 0 or t < 0:
        raise ValueError(f"move_profile needs distance >= 0, a > 0, v > 0, t >= 0; got {distance}, {a}, {v}, {t}")
    if distance == 0.0:
        return MoveProfile(0.0, float(t), 0.0, 0.0, 0.0)
    if distance * a >= v * v:  # cruise speed is reached
        t_accel, peak = v / a, v
        fastest = distance / v + v / a
    else:
        t_accel = math.sqrt(distance / a)
        peak = a * t_accel
        fastest = 2.0 * t_accel
    if t == 0.0:
        return MoveProfile(float(distance), fastest, peak, float(a), t_accel)
    k = t / fastest
    return MoveProfile(float(distance), float(t), peak / k, a / (k * k), t_accel * k)


def stack_profiles(profiles: list[MoveProfile]) -> MoveProfile:
    """n profiles as one whose fields are (n, 1) arrays: its s, sd and sdd then take (n, k)
    times, row i on profile i (for checking many moves in one numpy call). Only s, sd and sdd
    are meant for it: `is_triangle` would return an array."""
    def col(name: str) -> NDArray[np.float64]:
        return np.array([getattr(p, name) for p in profiles], dtype=float)[:, None]

    return MoveProfile(col("distance"), col("duration_s"), col("cruise_speed"), col("accel"), col("t_accel_s"))


def move_profiles(distance: ArrayLike, a: ArrayLike, v: ArrayLike, t: ArrayLike) -> MoveProfile:
    """move_profile for n fixed-duration moves at once (distance > 0, a, v, t > 0, each (n,)),
    stacked as stack_profiles stacks them: the same arithmetic, element by element."""
    d, a, v, t = (np.asarray(x, dtype=float).reshape(-1, 1) for x in (distance, a, v, t))
    if not (np.all(np.isfinite(d) & np.isfinite(a) & np.isfinite(v) & np.isfinite(t))
            and np.all(d > 0) and np.all(a > 0) and np.all(v > 0) and np.all(t > 0)):
        raise ValueError("move_profiles needs finite distance, a, v, t > 0")
    cruise = d * a >= v * v
    t_accel = np.where(cruise, v / a, np.sqrt(d / a))
    peak = np.where(cruise, v, a * t_accel)
    fastest = np.where(cruise, d / v + v / a, 2.0 * t_accel)
    k = t / fastest
    return MoveProfile(d, t, peak / k, a / (k * k), t_accel * k)


def movej_distance(q_from_rad: ArrayLike, q_to_rad: ArrayLike) -> float:
    """movej's path length: the leading (largest) joint displacement [rad] between (6,) vectors."""
    dq = np.asarray(q_to_rad, dtype=float) - np.asarray(q_from_rad, dtype=float)
    return float(np.max(np.abs(dq)))


def movej_joint_peaks(
    q_from_rad: ArrayLike, q_to_rad: ArrayLike, profile: MoveProfile
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each joint's peak speed [rad/s] and acceleration [rad/s²], (6,) each, in a movej with `profile`
    (joints move in proportion to their displacement, the leading one at the profile's rates)."""
    dq = np.abs(np.asarray(q_to_rad, dtype=float) - np.asarray(q_from_rad, dtype=float))
    share = dq / profile.distance if profile.distance > 0 else np.zeros_like(dq)
    return share * profile.cruise_speed, share * profile.accel


def movel_distance(p_from: ArrayLike, p_to: ArrayLike) -> tuple[float, bool]:
    """movel's path length between TCP poses (6,): (distance, is_rotation).

    The TCP's travel [m]; below MOVEL_POSITION_EPS_M the rotation angle [rad]
    instead, and is_rotation is True (a, v then act as rad/s², rad/s).
    """
    p0 = np.asarray(p_from, dtype=float)
    p1 = np.asarray(p_to, dtype=float)
    d = float(np.linalg.norm(p1[:3] - p0[:3]))
    if d >= MOVEL_POSITION_EPS_M:
        return d, False
    return float(rotation_angle_between(p0[3:], p1[3:])), True


def n_ticks(duration_s: float, period_s: float) -> int:
    """Number of control periods a blocking command of duration_s [s] occupies (ceil, with slack)."""
    return max(0, math.ceil(duration_s / period_s - _TICK_SLACK_S / period_s))


def tick_times(duration_s: float, period_s: float) -> NDArray[np.float64]:
    """Move times [s] of the controller's samples: period, 2·period, ..., clipped to duration_s.

    Shape (n_ticks,): the last sample is the end of the move.
    """
    n = n_ticks(duration_s, period_s)
    return np.minimum(np.arange(1, n + 1) * period_s, duration_s)


# -- continuous motion: exact extrema of piecewise quintic joint splines ---------------------------
# Bisection steps per root of a derivative (to 2^-20 of the segment; a last secant step then
# takes a simple root to about 2^-40): a peak at a root is off by the square of that fraction.
_BISECTIONS = 20


@dataclass(frozen=True, slots=True)
class SplineExtrema:
    """Exact extrema, per segment and joint (n, 6), of piecewise quintic joint splines
    (`quintic_extrema`): positions [rad], and the peaks of |qd| [rad/s], |qdd| [rad/s^2] and
    |jerk| [rad/s^3] with their times [s] from the segment's start; `turns_s` (n, 6, 4) are the
    instants inside the segment where a joint stops and may turn (roots of qd), NaN where none:
    between them every joint moves one way, so the path of any point is bounded by the joints'
    displacements (compiler.checks)."""

    q_min_rad: NDArray[np.float64]
    q_max_rad: NDArray[np.float64]
    qd_peak: NDArray[np.float64]
    qd_at_s: NDArray[np.float64]
    qdd_peak: NDArray[np.float64]
    qdd_at_s: NDArray[np.float64]
    jerk_peak: NDArray[np.float64]
    jerk_at_s: NDArray[np.float64]
    turns_s: NDArray[np.float64]


def _roots_between(c: NDArray[np.float64], crit: NDArray[np.float64]) -> NDArray[np.float64]:
    """Roots in [0, 1] of the polynomials sum_k c[k] u^k (c (d + 1, N), degree d), (d, N), NaN where
    none, given the roots in [0, 1] of their derivatives, crit (d - 1, N), NaN where none. Between
    consecutive roots of its derivative a polynomial is monotone, so each such bracket holds at
    most one root, found by bisection where the ends differ in sign: no complex arithmetic, no
    root missed."""
    edges = np.sort(np.nan_to_num(crit, nan=1.0), axis=0)
    edges = np.concatenate([np.zeros((1, c.shape[1])), edges, np.ones((1, c.shape[1]))])
    lo, hi = edges[:-1].copy(), edges[1:].copy()
    f_lo, f_hi = _horner(c, lo), _horner(c, hi)
    has = ((f_lo * f_hi <= 0.0) & (hi > lo)) | (f_lo == 0.0)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        f_mid = _horner(c, mid)
        left = f_lo * f_mid <= 0.0  # a root in [lo, mid]
        np.copyto(hi, mid, where=left)
        np.copyto(f_hi, f_mid, where=left)
        right = ~left
        np.copyto(lo, mid, where=right)
        np.copyto(f_lo, f_mid, where=right)
    gap = f_lo - f_hi
    secant = np.clip(lo + f_lo * (hi - lo) / np.where(gap != 0.0, gap, 1.0), lo, hi)
    return np.where(has, np.where(gap != 0.0, secant, 0.5 * (lo + hi)), np.nan)


def _horner(c: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """sum_k c[k] u^k for c (d + 1, N) and u (m, N): (m, N)."""
    out = np.empty_like(u)
    out[...] = c[-1]
    for k in range(c.shape[0] - 2, -1, -1):
        out *= u
        out += c[k]
    return out


def _peak(c: NDArray[np.float64], roots: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """max |p| over [0, 1] of the polynomials c (d + 1, N), from the ends and the derivative's roots
    (k, N): (peak (N,), u of the peak (N,))."""
    n = c.shape[1]
    u = np.concatenate([np.zeros((1, n)), np.ones((1, n)), np.nan_to_num(roots, nan=0.0)])
    v = np.abs(_horner(c, u))
    k = np.argmax(v, axis=0)
    cols = np.arange(n)
    return v[k, cols], u[k, cols]


def quintic_extrema(coefficients: ArrayLike, duration_s: ArrayLike) -> SplineExtrema:
    """SplineExtrema of quintic segments q(t) = sum c_k t^k, t in [0, T], from their coefficients
    (n, 6, 6) (Trajectory.coefficients) and durations T (n,) [s]. Each derivative is a polynomial,
    so its extrema are at the segment's ends or at the roots of the next derivative: exact, not
    sampled (to the roots' rounding)."""
    c = np.asarray(coefficients, dtype=float)
    n = len(c)
    T = np.asarray(duration_s, dtype=float)
    Tj = np.repeat(T, 6)
    # in u = t / T on [0, 1], coefficients first: (6, n * 6) for joint j of segment i at column 6 i + j
    a = (c * T[:, None, None] ** np.arange(6)).reshape(-1, 6).T.copy()
    k = np.arange(1, 6)[:, None]
    d1 = a[1:] * k  # dq/du, quartic
    d2 = d1[1:] * k[:-1]  # cubic
    d3 = d2[1:] * k[:-2]  # quadratic
    d4 = d3[1:] * k[:-3]  # linear
    # the roots of each derivative, from the next one's: linear, then by bisection in brackets
    slope = np.where(d4[1] != 0.0, d4[1], 1.0)
    r4 = np.where(d4[1] != 0.0, -d4[0] / slope, np.nan)[None]
    r4 = np.where((r4 >= 0.0) & (r4 <= 1.0), r4, np.nan)
    r3 = _roots_between(d3, r4)
    r2 = _roots_between(d2, r3)
    turns = _roots_between(d1, r2)
    q = _horner(a, np.concatenate([np.zeros((1, 6 * n)), np.ones((1, 6 * n)), np.nan_to_num(turns, nan=0.0)]))
    qd, qd_u = _peak(d1, r2)
    qdd, qdd_u = _peak(d2, r3)
    jerk, jerk_u = _peak(d3, r4)
    inside = (turns > 0.0) & (turns < 1.0)

    def per(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return x.reshape(n, 6)

    return SplineExtrema(per(q.min(axis=0)), per(q.max(axis=0)), per(qd / Tj), per(qd_u * Tj), per(qdd / Tj ** 2),
                         per(qdd_u * Tj), per(jerk / Tj ** 3), per(jerk_u * Tj),
                         np.where(inside, turns * Tj, np.nan).T.reshape(n, 6, 4))
