"""The bow's time law over a phrase: how far along each stroke the bow is at each instant.

Each stroke covers its length h = 0..L [m of hair] in its planned time T. Its speed is a cruise
V with a ramp at each end, chosen by what is there:

- REST (the phrase starts or ends): speed and acceleration 0, then an S-curve: the acceleration
  rises linearly over REST_JERK_SHARE of the ramp to A = V / (r - tau), holds, and falls the same
  way, covering V r / 2. Against a raised cosine (whose acceleration peaks at pi V / (2 r)) it
  needs 0.57 of the peak for the same start: the bow reaches contact.min_bow_speed_m_s (the sound's
  start) tau / 2 + v_min / A after rest, 15 ms at r = 0.12 s, V = 0.13 m/s;
- CHANGE (a bow change): speed 0 at a non-zero acceleration, quarter-sine ramp
  v = V sin(pi t / (2 r)), covering 2 V r / pi. The bow is slower than v_min only for about
  2 r v_min / (pi V) either side: 3 ms at r = 50 ms, V = 0.1 m/s, v_min = 0.01 m/s;
- CONT (a slur, the bow goes on in the same direction): from the speed v_in shared with the
  neighbour to V, raised-cosine blend, covering r (v_in + V) / 2.

The length fixes V. The speed is continuous everywhere and so is the acceleration, except at a
bow change whose two sides cruise at different speeds (both sides' ramps are as long, so their
accelerations differ as their speeds do); the joint spline through the samples smooths that.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

# Ramp lengths [s], at most this share of the stroke (a ramp from rest: REST_SHARE). A bow change's
# acceleration goes as V / r: at 0.25 the fast etude's eighths (0.25 s, 0.12 m/s, r = 62 ms) needed
# 106 % of the shoulder's cap at the frog's bow changes; at 0.4 (r = 0.1 s) about 80 %.
RAMP_SHARE = 0.4
REST_SHARE = 0.3
# A phrase's last stroke may slow to rest over more of itself (no onset waits on it): the fast
# etude's last eighth at 0.3 needed 154 % of the shoulder's jerk cap.
REST_END_SHARE = 0.5
# A bow change's ramp: with 50 ms, Twinkle at mf (the dynamics pass's 0.15 m/s) needs 110-127 % of
# the wrist's 30 rad/s^2 at its bow changes and rolls; with 100 ms every roll fits (27.5 rad/s^2),
# the bow below 0.01 m/s about 6 ms either side of the change.
CHANGE_RAMP_S = 0.1
# A ramp from or to rest (a phrase's ends). As a raised cosine of 60 ms (0.15 of the stroke),
# lightly_row's first stroke (0.13 m/s from the frog) needed 163 % of the shoulder's acceleration
# cap; a longer raised cosine starts the sound later (0.18 r at 0.13 m/s: 27 ms at 150 ms).
REST_RAMP_S = 0.12
REST_JERK_SHARE = 0.125
CONT_RAMP_S = 0.05


class End(enum.Enum):
    REST = "rest"
    CHANGE = "change"
    CONT = "cont"


@dataclass(frozen=True, slots=True)
class StrokeLaw:
    """One stroke's h(t) [m] for t in [0, duration_s]: ramps r0, r1 [s] at its ends, cruise V [m/s]."""

    duration_s: float
    length_m: float
    start: End
    end: End
    v_in_m_s: float  # the speed at a CONT start (else 0)
    v_out_m_s: float  # at a CONT end
    r0_s: float
    r1_s: float
    cruise_m_s: float

    def change_accel_m_s2(self, at_end: bool) -> float:
        """The bow's acceleration at a CHANGE end's zero speed (quarter sine: pi V / (2 r))."""
        return math.pi * self.cruise_m_s / (2.0 * (self.r1_s if at_end else self.r0_s))

    @classmethod
    def make(cls, duration_s: float, length_m: float, start: End, end: End, v_in: float = 0.0,
             v_out: float = 0.0, ramps_s: tuple[float | None, float | None] = (None, None)) -> StrokeLaw:
        """ramps_s: a ramp's length where given (at most its share of the stroke), else its default."""
        T = duration_s
        r0, r1 = (min((share if e is End.REST else RAMP_SHARE) * T,
                      {End.REST: REST_RAMP_S, End.CHANGE: CHANGE_RAMP_S, End.CONT: CONT_RAMP_S}[e] if r is None else r)
                  for e, share, r in ((start, REST_SHARE, ramps_s[0]), (end, REST_END_SHARE, ramps_s[1])))
        c0, d0 = _ramp_area(start, r0, v_in)
        c1, d1 = _ramp_area(end, r1, v_out)
        V = (length_m - d0 - d1) / (T - r0 - r1 + c0 + c1)
        if V < 0.0:  # the neighbours' speeds alone go too far: this stroke is drawn from rest
            return cls.make(T, length_m, End.CHANGE if start is End.CONT else start,
                            End.CHANGE if end is End.CONT else end)
        return cls(T, length_m, start, end, v_in if start is End.CONT else 0.0,
                   v_out if end is End.CONT else 0.0, r0, r1, V)

    def distance_m(self, t_s: np.ndarray) -> np.ndarray:
        """h(t) [m], t clipped to the stroke."""
        T, V = self.duration_s, self.cruise_m_s
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, T)
        h0 = _ramp_distance(self.start, self.r0_s, V, self.v_in_m_s, np.minimum(t, self.r0_s))
        h = h0 + V * np.clip(t - self.r0_s, 0.0, T - self.r0_s - self.r1_s)
        back = np.clip(T - t, 0.0, self.r1_s)  # time left, within the end ramp
        full_end = _ramp_distance(self.end, self.r1_s, V, self.v_out_m_s, np.asarray(self.r1_s))
        h_end = full_end - _ramp_distance(self.end, self.r1_s, V, self.v_out_m_s, back)
        return np.where(t > T - self.r1_s, h + h_end, h)

    def rest_start_time_to_s(self, v_m_s: float) -> float:
        """When a stroke from REST first slides at v_m_s (< the cruise) [s]: the S-curve's inverse."""
        tau = REST_JERK_SHARE * self.r0_s
        A = self.cruise_m_s / (self.r0_s - tau)
        if v_m_s <= 0.5 * A * tau:  # in the jerk phase, v = A x^2 / (2 tau)
            return math.sqrt(2.0 * tau * v_m_s / A)
        if v_m_s <= self.cruise_m_s - 0.5 * A * tau:  # the constant acceleration, v = A (x - tau / 2)
            return 0.5 * tau + v_m_s / A
        return self.r0_s - math.sqrt(2.0 * tau * (self.cruise_m_s - v_m_s) / A)

    def slow_s(self, min_speed_m_s: float, period_s: float) -> float:
        """How long [s] the bow slides slower than min_speed_m_s (verify's silent bow) in this stroke, as
        a replay sampling once a period sees it: the slow samples of each end's ramp, rounded up to whole
        periods, plus one period for where the grid falls (as the moves floor counts it)."""
        T, V = self.duration_s, self.cruise_m_s
        if V <= min_speed_m_s:
            return T
        slow = 0.0
        for kind, r, v_edge, at_end in ((self.start, self.r0_s, self.v_in_m_s, False),
                                        (self.end, self.r1_s, self.v_out_m_s, True)):
            if r <= 0.0 or v_edge >= min_speed_m_s:
                continue
            x = np.arange(0.0, r + period_s, period_s / 8.0)  # from the ramp's slow edge
            below = x[_ramp_speed(kind, r, V, v_edge, np.minimum(x, r)) < min_speed_m_s]
            last = float(below.max()) if below.size else 0.0
            slow += (math.ceil(last / period_s - 1e-9) + 1) * period_s
        return min(slow, T)

    def speed_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """h'(t) [m/s] (for tests and reports)."""
        T, V = self.duration_s, self.cruise_m_s
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, T)
        v = np.full_like(t, V)
        a = t < self.r0_s
        v[a] = _ramp_speed(self.start, self.r0_s, V, self.v_in_m_s, t[a])
        b = t > T - self.r1_s
        v[b] = _ramp_speed(self.end, self.r1_s, V, self.v_out_m_s, T - t[b])
        return v


def _ramp_area(kind: End, r: float, v_edge: float) -> tuple[float, float]:
    """(c, d): a ramp of length r covers c V + d."""
    if kind is End.REST:
        return 0.5 * r, 0.0
    if kind is End.CHANGE:
        return 2.0 * r / math.pi, 0.0
    return 0.5 * r, 0.5 * r * v_edge


def _ramp_distance(kind: End, r: float, V: float, v_edge: float, x: np.ndarray) -> np.ndarray:
    """Distance covered x [s] into a ramp (from its slow edge)."""
    x = np.asarray(x, dtype=float)
    if r <= 0.0:
        return np.zeros_like(x)
    if kind is End.REST:
        tau = REST_JERK_SHARE * r
        A = V / (r - tau)
        back = r - x
        return np.where(x < tau, A * x ** 3 / (6.0 * tau),
                        np.where(back > tau, A * tau * tau / 6.0 + 0.5 * A * ((x - 0.5 * tau) ** 2 - 0.25 * tau * tau),
                                 0.5 * V * r - V * back + A * back ** 3 / (6.0 * tau)))
    if kind is End.CHANGE:
        return V * (2.0 * r / math.pi) * (1.0 - np.cos(math.pi * x / (2.0 * r)))
    return v_edge * x + 0.5 * (V - v_edge) * (x - r / math.pi * np.sin(math.pi * x / r))


def _ramp_speed(kind: End, r: float, V: float, v_edge: float, x: np.ndarray) -> np.ndarray:
    if kind is End.REST:
        tau = REST_JERK_SHARE * r
        A = V / (r - tau)
        back = r - x
        return np.where(x < tau, A * x * x / (2.0 * tau),
                        np.where(back > tau, A * (x - 0.5 * tau), V - A * back * back / (2.0 * tau)))
    if kind is End.CHANGE:
        return V * np.sin(math.pi * x / (2.0 * r))
    return v_edge + 0.5 * (V - v_edge) * (1.0 - np.cos(math.pi * x / r))
