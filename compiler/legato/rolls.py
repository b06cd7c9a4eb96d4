"""Which string changes roll, where the next note starts after one, and the roll's time plan.

A string change rolls (TransitionKind.ROLL) when rolls are on (`--motion legato`, `--crossings
roll`, not profile `paper`), the strings are adjacent, no rest lies between the notes, the roll
is not forbidden (a phrase whose trajectory was too fast, compiler.driver) and its landing place
(compiler.roll.crossing_place) is on the bow. Everything else lifts, as before.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from compiler.bow_plan import BowPlan
from compiler.ir.common import String
from compiler.ir.performance import RollPlan

# A roll takes at most this share of a note it lies in with another roll (so the roll out of a note
# and the roll into it never overlap), and LONE_NOTE_SHARE of a note it alone lies in: its deceleration
# goes as the square of its peak rate, so the longer the gentler (the fast etude's eighths: 17.8/s and
# about 3x the wrist's acceleration cap at 0.45 of each note, 8.9/s at 0.9).
ROLL_NOTE_SHARE = 0.45
LONE_NOTE_SHARE = 0.9
# The roll's peak rate is at least this [phase/s]: slower, the instants the strings are touched and
# left are the more sensitive to a small error of the arm's pose (etude_crossings at 4.3/s: the new
# string touched 12 ms before the onset, planned 10).
MIN_RATE_PER_S = 8.0
# The band is planned to be crossed this much inside the tolerance [s]: verify samples every control
# period, and a touch planned exactly at the tolerance fell on its sample (Twinkle's D->A at the frog).
TOUCH_MARGIN_S = 0.00025


@dataclass(frozen=True)
class RollPolicy:
    """Whether rolls are on, and before which notes they are forbidden (lifted instead)."""

    enabled: bool = False
    forbidden: frozenset[int] = frozenset()

    def allows(self, from_s: String, to_s: String, before_note: int, after_rest: bool) -> bool:
        return (self.enabled and not after_rest and before_note not in self.forbidden
                and abs(from_s.order - to_s.order) == 1)


# The places of the bow (fractions) at which a pair of strings' rolls are screened against the
# joint speed limits, and the phases sampled across the double-stop band there.
SCREEN_PLACES = 11
SCREEN_PHASES = 41


@dataclass
class RollGeometry:
    """compiler.roll's geometry on one bow plan, memoised by place (the sizing rounds ask again and again).

    `too_fast` screens rolls before they are planned: crossing the double-stop band within the
    tolerance needs the roll phase to move at least max(-lo, hi) / tolerance per second, and the
    joints at that rate times their travel per unit of phase (the IK along the roll at
    SCREEN_PHASES phases across the band). Where that passes a joint's speed limit at the nearest
    of SCREEN_PLACES places of the bow, no trajectory can play the roll and it is lifted."""

    plan: BowPlan
    force_n: float | None = None  # at the double stop (rig.crossing.crossing_force_n); None: the plan's
    model: object = None  # UR5eModel: the IK of the screen
    speed_max_rad_s: np.ndarray | None = None
    q_near: dict = field(default_factory=dict)  # String -> joints to start the screen's IK near
    _places: dict = field(default_factory=dict)
    _bands: dict = field(default_factory=dict)
    _screens: dict = field(default_factory=dict)

    def too_fast(self, from_s: String, to_s: String, b_from: float, tolerance_s: float,
                 sounding_point_m: float | None = None) -> str | None:
        """Why the roll from b_from on from_s (at the note's sounding point; None: the plan's) cannot meet
        the tolerance within the joint speed limits, or None."""
        key = (from_s, to_s, round(float(b_from) * (SCREEN_PLACES - 1)), tolerance_s, sounding_point_m)
        if key not in self._screens:
            self._screens[key] = self._screen(from_s, to_s, key[2] / (SCREEN_PLACES - 1), tolerance_s,
                                              sounding_point_m)
        return self._screens[key]

    def _screen(self, from_s: String, to_s: String, b: float, tolerance_s: float,
                sounding_point_m: float | None) -> str | None:
        if self.model is None:
            return None
        from compiler.roll import roll_transforms
        landing = self.landing_place(from_s, to_s, b, sounding_point_m)
        if landing is None:
            return None  # lifted anyway: the landing is off the bow
        lo, hi = self.band(from_s, to_s, b, sounding_point_m)
        rate = max(-lo, hi) / (tolerance_s - TOUCH_MARGIN_S)  # plan_roll's least rate at the onset
        phase = np.linspace(lo, hi, SCREEN_PHASES)
        T = roll_transforms(self.plan, from_s, to_s, np.where(phase <= 0.0, b, landing), phase, force_n=self.force_n,
                            sounding_point_m=sounding_point_m)
        from compiler.errors import KinematicsError
        try:
            q = self.model.ik_path(T, self.model.ik_near(T[0], self.q_near[from_s])).q
        except KinematicsError:
            return None  # the trajectory's own IK says where
        per_phase = np.abs(np.diff(q, axis=0)).max(axis=0) / (phase[1] - phase[0])
        need = rate * per_phase
        j = int(np.argmax(need / self.speed_max_rad_s))
        if need[j] <= self.speed_max_rad_s[j]:
            return None
        return (f"its double stop (both strings pressed over {hi - lo:.2f} of the roll's phase) within "
                f"{tolerance_s * 1000:.0f} ms of the onset needs joint {j + 1} at {need[j]:.1f} rad/s "
                f"(max {self.speed_max_rad_s[j]:g})")

    def landing_place(self, from_s: String, to_s: String, b_from: float,
                      sounding_point_m: float | None = None) -> float | None:
        """The bow fraction on to_s where the double stop from b_from on from_s (at that sounding point;
        None: the plan's) lands, or None off the bow."""
        key = (from_s, to_s, float(b_from), sounding_point_m)
        if key not in self._places:
            from compiler.roll import crossing_place
            b = float(np.asarray(crossing_place(self.plan, from_s, to_s, np.array([b_from]), force_n=self.force_n,
                                                sounding_point_m=sounding_point_m)).reshape(-1)[0])
            self._places[key] = b if math.isfinite(b) and 0.0 <= b <= 1.0 else None
        return self._places[key]

    def band(self, from_s: String, to_s: String, b_from: float,
             sounding_point_m: float | None = None) -> tuple[float, float]:
        """(phase_lo, phase_hi): the roll phases in which both strings are pressed."""
        return self.bands([(from_s, to_s, b_from, sounding_point_m)])[0]

    def bands(self, rolls: list[tuple]) -> list[tuple[float, float]]:
        """`band` of each (from, to, b_from, sounding point or None), the ones not known yet in one batch
        per pair of strings and sounding point."""
        keys = [(a, b, float(u), sp) for a, b, u, sp in rolls]
        todo: dict[tuple, list[float]] = {}
        for a, b, u, sp in keys:
            if (a, b, u, sp) not in self._bands:
                todo.setdefault((a, b, sp), []).append(u)
        if todo:
            from compiler.roll import double_stop_band
            for (a, b, sp), us in todo.items():
                us = sorted(set(us))
                lo, hi = double_stop_band(self.plan, a, b, np.array(us), force_n=self.force_n, sounding_point_m=sp)
                self._bands.update({(a, b, u, sp): (float(x), float(y)) for u, x, y in zip(us, lo, hi)})
        return [self._bands[k] for k in keys]


def geometry_of(planner) -> RollGeometry:
    """The planner's RollGeometry, screening with its arm and limits: made once per planner (a compile's
    sizing rounds and its tempo search's trial plans all ask about the same places), kept on it."""
    if planner.roll_geometry is None:
        planner.roll_geometry = RollGeometry(planner.bow_plan, planner.rig.crossing.crossing_force_n, planner.model,
                                             planner.rig.limits.joint_speed_max_rad_s,
                                             {s: planner.q_ref(s) for s in String})
    return planner.roll_geometry


# The roll's rate over each half, g(x) for x = t / h in [0, 1]: 1 at the onset, 0 at the end, with
# zero slope at both; its deceleration is flat but for raised-cosine ramps over RAMP_SHARE of the half
# at each end (the peak deceleration 1 / (1 - RAMP_SHARE) times the least, w^2 / (2 |end|); a raised
# cosine rate, cos^2, would need pi / 2 times it). The covered share of the half, G(x) = int g, by table.
RAMP_SHARE = 0.1
_X = np.linspace(0.0, 1.0, 4097)
_DG = np.where(_X < RAMP_SHARE, 0.5 * (1.0 - np.cos(np.pi * _X / RAMP_SHARE)),
               np.where(_X > 1.0 - RAMP_SHARE, 0.5 * (1.0 - np.cos(np.pi * (1.0 - _X) / RAMP_SHARE)), 1.0))
_G_RATE = 1.0 - np.concatenate(([0.0], np.cumsum(0.5 * (_DG[1:] + _DG[:-1]) * np.diff(_X)))) / np.trapezoid(_DG, _X)
_G_COVER = np.concatenate(([0.0], np.cumsum(0.5 * (_G_RATE[1:] + _G_RATE[:-1]) * np.diff(_X))))
_AREA = float(_G_COVER[-1])  # 1/2: the rate is symmetric about the half's middle


def _reached(w: float, half_s: float, t_s: float) -> float:
    """|phase| t_s from the onset under the law of `roll_phase` (peak rate w, half-length half_s)."""
    return float(w * half_s * np.interp(min(t_s, half_s) / half_s, _X, _G_COVER))


def roll_room_s(sounding_s: float, shared: bool) -> float:
    """The longest half of a roll [s] in a note sounding sounding_s, shared with another roll or not."""
    return (ROLL_NOTE_SHARE if shared else LONE_NOTE_SHARE) * sounding_s


def plan_roll(band: tuple[float, float], tolerance_s: float, before_s: float, after_s: float,
              phase_from: float = -1.0, phase_to: float = 1.0) -> RollPlan:
    """The gentlest roll from phase_from to phase_to whose double stop lies within tolerance_s
    either side of the onset.

    The phase's rate peaks at w at the onset (the double stop, phase 0: the band is passed fast)
    and falls to 0 at the roll's ends: w g(t / h) over each half of length h (g: see RAMP_SHARE),
    which covers w h / 2; so h = 2 |end| / w, the acceleration is 0 at the onset and at the ends.
    w is the least that crosses the band within the
    tolerance either side and keeps each half within before_s, after_s (the room in the notes either
    side, `roll_room_s`), and at least MIN_RATE_PER_S; the trajectory checks the joint limits it
    leads to."""
    lo, hi = band
    c_lo, c_hi = min(lo, 0.0), max(hi, 0.0)
    tolerance_s -= TOUCH_MARGIN_S
    ends = (-phase_from, phase_to)
    w = max(MIN_RATE_PER_S, ends[0] / (_AREA * before_s), ends[1] / (_AREA * after_s))
    for end, edge in zip(ends, (-c_lo, c_hi)):
        if _reached(w, end / (_AREA * w), tolerance_s) < edge:  # faster, by bisection on the monotone reach
            a, b = w, max(w, 2.0 * edge / tolerance_s) * 2.0
            for _ in range(60):
                m = 0.5 * (a + b)
                a, b = (m, b) if _reached(m, end / (_AREA * m), tolerance_s) < edge else (a, m)
            w = b
    return RollPlan(lead_s=ends[0] / (_AREA * w), trail_s=ends[1] / (_AREA * w), band_lo=c_lo, band_hi=c_hi, speed_per_s=w,
                    phase_from=phase_from, phase_to=phase_to)


def roll_phase(plan: RollPlan, t_s: np.ndarray) -> np.ndarray:
    """The roll phase at times t_s [s] from the onset (phase_from before the roll, phase_to after)."""
    t = np.asarray(t_s, dtype=float)
    w = plan.speed_per_s
    h = np.where(t < 0.0, plan.lead_s, plan.trail_s)
    reach = w * h * np.interp(np.clip(np.abs(t) / h, 0.0, 1.0), _X, _G_COVER)
    out = np.where(t < 0.0, np.maximum(-reach, plan.phase_from), np.minimum(reach, plan.phase_to))
    return np.where(np.abs(t) >= h, np.where(t < 0.0, plan.phase_from, plan.phase_to), out)


# The taper holds the crossing force out to this multiple of the band's edge on each side, then
# returns to the note's force (smootherstep) by the roll's end.
TAPER_HOLD = 2.0


def roll_force(plan: RollPlan, phase: np.ndarray, note_force_n: np.ndarray, crossing_force_n: float) -> np.ndarray:
    """The force [N] at roll phases (n,): the crossing force at the double stop and out to TAPER_HOLD
    times the band's edge, the note's force (n,) at the roll's ends, a smootherstep between."""
    ph = np.asarray(phase, dtype=float)
    neg = ph < 0.0
    edge = np.where(neg, -plan.band_lo, plan.band_hi) * TAPER_HOLD
    end = np.where(neg, -plan.phase_from, plan.phase_to)
    edge = np.minimum(edge, 0.5 * end)
    x = np.clip((np.abs(ph) - edge) / (end - edge), 0.0, 1.0)
    back = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    return crossing_force_n + (np.asarray(note_force_n, dtype=float) - crossing_force_n) * back
