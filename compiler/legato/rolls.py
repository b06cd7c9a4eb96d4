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

# A roll takes at most this share of each of the notes it lies in (so the roll out of a note
# and the roll into it never overlap).
ROLL_NOTE_SHARE = 0.45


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
    model: object = None  # UR5eModel: the IK of the screen
    speed_max_rad_s: np.ndarray | None = None
    q_near: dict = field(default_factory=dict)  # String -> joints to start the screen's IK near
    _places: dict = field(default_factory=dict)
    _bands: dict = field(default_factory=dict)
    _screens: dict = field(default_factory=dict)

    def too_fast(self, from_s: String, to_s: String, b_from: float, tolerance_s: float) -> str | None:
        """Why the roll from b_from on from_s cannot meet the tolerance within the joint speed limits, or None."""
        key = (from_s, to_s, round(float(b_from) * (SCREEN_PLACES - 1)), tolerance_s)
        if key not in self._screens:
            self._screens[key] = self._screen(from_s, to_s, key[2] / (SCREEN_PLACES - 1), tolerance_s)
        return self._screens[key]

    def _screen(self, from_s: String, to_s: String, b: float, tolerance_s: float) -> str | None:
        if self.model is None:
            return None
        from compiler.roll import roll_transforms
        landing = self.landing_place(from_s, to_s, b)
        if landing is None:
            return None  # lifted anyway: the landing is off the bow
        lo, hi = self.band(from_s, to_s, b)
        rate = max(-lo, hi) / tolerance_s
        phase = np.linspace(lo, hi, SCREEN_PHASES)
        T = roll_transforms(self.plan, from_s, to_s, np.where(phase <= 0.0, b, landing), phase)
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

    def landing_place(self, from_s: String, to_s: String, b_from: float) -> float | None:
        """The bow fraction on to_s where the double stop from b_from on from_s lands, or None off the bow."""
        key = (from_s, to_s, float(b_from))
        if key not in self._places:
            from compiler.roll import crossing_place
            b = float(np.asarray(crossing_place(self.plan, from_s, to_s, np.array([b_from]))).reshape(-1)[0])
            self._places[key] = b if math.isfinite(b) and 0.0 <= b <= 1.0 else None
        return self._places[key]

    def band(self, from_s: String, to_s: String, b_from: float) -> tuple[float, float]:
        """(phase_lo, phase_hi): the roll phases in which both strings are pressed."""
        return self.bands([(from_s, to_s, b_from)])[0]

    def bands(self, rolls: list[tuple[String, String, float]]) -> list[tuple[float, float]]:
        """`band` of each (from, to, b_from), the ones not known yet in one batch per pair of strings."""
        keys = [(a, b, float(u)) for a, b, u in rolls]
        todo: dict[tuple[String, String], list[float]] = {}
        for a, b, u in keys:
            if (a, b, u) not in self._bands:
                todo.setdefault((a, b), []).append(u)
        if todo:
            from compiler.roll import double_stop_band
            for (a, b), us in todo.items():
                us = sorted(set(us))
                lo, hi = double_stop_band(self.plan, a, b, np.array(us))
                self._bands.update({(a, b, u): (float(x), float(y)) for u, x, y in zip(us, lo, hi)})
        return [self._bands[k] for k in keys]


def geometry_of(planner) -> RollGeometry:
    """The planner's RollGeometry, screening with its arm and limits: made once per planner (a compile's
    sizing rounds and its tempo search's trial plans all ask about the same places), kept on it."""
    if planner.roll_geometry is None:
        planner.roll_geometry = RollGeometry(planner.bow_plan, planner.model, planner.rig.limits.joint_speed_max_rad_s,
                                             {s: planner.q_ref(s) for s in String})
    return planner.roll_geometry


def plan_roll(band: tuple[float, float], tolerance_s: float, before_s: float, after_s: float) -> RollPlan:
    """The gentlest roll whose double stop lies within tolerance_s either side of the onset.

    The phase moves at a constant rate w through the band [lo, hi] and 0 (the double stop, at the
    onset), and speeds up from rest at -1 (slows to rest at +1) with a raised-cosine speed ramp:
    from -1 to c_lo = min(lo, 0) takes 2 (1 + c_lo) / w, so the roll starts (2 + c_lo) / w before
    the onset and ends (2 - c_hi) / w after it. w is the least that keeps the band within the
    tolerance (-c_lo / w and c_hi / w at most tolerance_s) and the roll within ROLL_NOTE_SHARE of
    the notes either side (before_s, after_s: their sounding lengths)."""
    lo, hi = band
    c_lo, c_hi = min(lo, 0.0), max(hi, 0.0)
    w = max(-c_lo / tolerance_s, c_hi / tolerance_s,
            (2.0 + c_lo) / (ROLL_NOTE_SHARE * before_s), (2.0 - c_hi) / (ROLL_NOTE_SHARE * after_s))
    return RollPlan(lead_s=(2.0 + c_lo) / w, trail_s=(2.0 - c_hi) / w, band_lo=c_lo, band_hi=c_hi, speed_per_s=w)


def roll_phase(plan: RollPlan, t_s: np.ndarray) -> np.ndarray:
    """The roll phase at times t_s [s] from the onset (clipped to -1 before the roll, +1 after)."""
    t = np.asarray(t_s, dtype=float)
    w = plan.speed_per_s
    r1, r2 = 2.0 * (1.0 + plan.band_lo) / w, 2.0 * (1.0 - plan.band_hi) / w
    t_lo, t_hi = plan.band_lo / w, plan.band_hi / w  # the cruise through the band, from the onset
    out = w * t
    # the ramp up: speed w (1 - cos(pi x / r1)) / 2 from x = 0 at the roll's start
    x = np.clip(t - (t_lo - r1), 0.0, r1)
    up = -1.0 + 0.5 * w * (x - r1 / math.pi * np.sin(math.pi * x / r1))
    out = np.where(t < t_lo, up, out)
    y = np.clip((t_hi + r2) - t, 0.0, r2)
    down = 1.0 - 0.5 * w * (y - r2 / math.pi * np.sin(math.pi * y / r2))
    return np.where(t > t_hi, down, out)
