"""Dynamics: a written level -> bow speed, bow force and sounding point, inside Schelleng's window.

The rig's `dynamics:` table (optional; DEFAULT_LEVELS below) gives per level ppp..fff a bow
speed [m/s], a sounding point as a fraction beta of the string length, and a force [N] on the D
string. Both of Schelleng's limits (compiler/schelleng.py) grow in proportion to the string's
impedance Z0 at a given speed and beta, so the D force fixes the force's place in the window,

    position w = ln(F / F_min) / ln(F_max / F_min)        (0 = F_min, 1 = F_max, log scale)

and every string plays at that place: F_s = F_min,s^(1-w) F_max,s^w (about Z0_s / Z0_D times the
D force: C presses 2.2 times, A 0.7 times). Between levels (hairpins) speed, beta and w are
interpolated linearly in the level (1 = ppp .. 8 = fff).

Bounds, in this order:
- the bow: a note (a slur: the whole slur) may use `usable_bow` of the bow's length in its
  written time; a longer one is bowed slower (the force follows the speed: both limits are
  proportional to it);
- the stroke: a short one cannot reach the level's speed within the bow's acceleration bound
  (the pass gives the speed it reaches, `passes.stroke_sizing.reachable_speed_m_s`), and the
  force is the window's at that speed, not the level's (0.17 s before a crossing reaches
  0.085 m/s: mf's 1.45 N on A pressed 0.92 F_max there, and the string scratched off pitch);
- the force: at most `max_force_n` and within the string's `contact.strings.X.force_window_n`.
  Where the level's force is above that, the sounding point moves away from the bridge (the
  window's forces fall as beta^(w-2)), up to `max_sounding_point`; beyond that the bow slows;
- and at most FORCE_MAX_FRACTION of F_max at the note's speed and sounding point (the table's
  levels sit at 0.43-0.57 F_max; a hairpin's end pressed at the middle's speed, or a rig's level
  placed high, would not). Only an accent's attack goes higher, to ACCENT_POSITION_MAX.

Sources of the table's figures (all violin unless said; the cello bows with 2-3 times the force):
- Schoonderwaldt, "Bow control in performance" (KTH, publication 3321; his 2009 thesis,
  Mechanics and acoustics of violin bowing, KTH): bow velocity 5-100 cm/s, bow-bridge distance
  5-60 mm, bow force 0.1-2 N; the force range's limits rise with the bow speed and with a
  smaller bow-bridge distance.
- Askenfelt 1986 (JASA 80:1007) and 1989 (JASA 86:503, "bow-bridge distance, dynamic range,
  and limits of bow force"): the measurements those ranges come from.
- Schelleng 1973 (JASA 53:26): F_max ~ v / beta, F_min ~ v / beta^2 (compiler/schelleng.py).
- The peer srs827/ResidualRL-CelloRobot, measured on a UR arm with a cello: dBFS ~= 1.131 *
  20 log10(v) + 0.421 depth_mm - 5.29; 0.09-0.25 m/s gave -29.4 to -20.6 dBFS. p and fff
  are at its range's ends (0.09, 0.25 m/s), so the loudness model holds between them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from compiler.contact_force import ContactModel
from compiler.errors import RigError
from compiler.schelleng import StringConstants, force_limits_n

LEVEL_NAMES = ("ppp", "pp", "p", "mp", "mf", "f", "ff", "fff")
D_STRING = 1  # the table's forces are the D string's (columns A, D, G, C)

# (bow speed [m/s], sounding point [fraction of the string length], force on D [N]) per level
DEFAULT_LEVELS: dict[str, tuple[float, float, float]] = {
    "ppp": (0.05, 0.130, 0.45),
    "pp": (0.07, 0.125, 0.68),
    "p": (0.09, 0.120, 0.95),
    "mp": (0.12, 0.110, 1.45),
    "mf": (0.15, 0.100, 2.10),
    "f": (0.19, 0.095, 2.90),
    "ff": (0.22, 0.090, 3.60),
    "fff": (0.25, 0.085, 4.50),
}
DEFAULTS = {
    "max_force_n": 2.5,  # the rigid-hair plan's deepest press (with 3 N on G no crossing of etude_crossings cleared the strings)
    "max_sounding_point": 0.13,  # beta: 90 mm from the bridge on a 0.69 m string (at 0.138 m C touched the fingerboard)
    "usable_bow": 0.9,  # of the bow's length, for one note or one slur
    "accent_force_factor": 1.5,  # an accent's attack presses this much harder (at most the window's top)
    "accent_time_s": 0.15,  # ... for its first this long (at most a third of the first stroke)
    "staccato_sounding": 0.6,  # of the written length; the bow then stops on the string
    "portato_sounding": 0.85,
}
# The window positions the table may use (a force at a limit is on the edge of breaking).
POSITION_MIN, POSITION_MAX = 0.05, 0.95
ACCENT_POSITION_MAX = 0.95
# A note's force is at most this of F_max at its speed and sounding point: the synthesis's string
# (compiler/listen) takes 0.16-0.22 s to settle into Helmholtz motion after a bow change near F_max,
# longer than a short note's first quarter; Twinkle's short A notes, pressed at 0.84-0.92 F_max,
# missed their pitch, and rendered at 0.4-0.8 F_max sounded it within 1.4 % (README, Listen).
FORCE_MAX_FRACTION = 0.7


@dataclass(frozen=True, slots=True)
class DynamicsTable:
    """The rig's dynamics table: per level (8,) ppp..fff bow speed [m/s], beta, and the force's
    place w in Schelleng's window (from the D force), and the bounds and articulations."""

    bow_speed_m_s: np.ndarray
    beta: np.ndarray
    force_d_n: np.ndarray
    position: np.ndarray
    max_force_n: float
    max_sounding_point: float
    usable_bow: float
    accent_force_factor: float
    accent_time_s: float
    staccato_sounding: float
    portato_sounding: float

    @classmethod
    def from_rig_dict(cls, data: Mapping[str, Any], contact: ContactModel, path: str = "<rig>") -> DynamicsTable:
        """The `dynamics:` section (already checked against the schema's ranges), defaults for what is
        absent; RigError where a level's force lies outside Schelleng's window on D or the levels
        do not rise in speed x force."""
        sec = data.get("dynamics") or {}
        given = sec.get("levels") or {}
        rows = []
        for name in LEVEL_NAMES:
            d = DEFAULT_LEVELS[name]
            g = given.get(name) or {}
            rows.append((float(g.get("bow_speed_m_s", d[0])), float(g.get("sounding_point", d[1])),
                         float(g.get("force_d_n", d[2]))))
        v, beta, f = (np.array(c) for c in zip(*rows))
        strings = StringConstants.from_contact(contact)
        lo, hi = force_limits_n(strings, np.full(8, D_STRING), v, beta * strings.length_m[D_STRING])
        w = np.log(f / lo) / np.log(hi / lo)
        for i, name in enumerate(LEVEL_NAMES):
            if not POSITION_MIN <= w[i] <= POSITION_MAX:
                raise RigError(f"dynamics.levels.{name}.force_d_n = {f[i]:g} N lies outside Schelleng's window on D "
                               f"({lo[i]:.2f}-{hi[i]:.2f} N at {v[i]:g} m/s, sounding point {beta[i]:g}): "
                               f"choose a force inside it", path=path)
        if np.any(np.diff(v * f) <= 0):
            raise RigError("dynamics.levels: bow speed x force must rise from ppp to fff", path=path)
        opt = {k: float(sec.get(k, dv)) for k, dv in DEFAULTS.items()}
        return cls(v, beta, f, w, **opt)

    @classmethod
    def default(cls) -> DynamicsTable:
        return cls.from_rig_dict({}, ContactModel.default())

    def at_level(self, level: float) -> tuple[float, float, float]:
        """(bow speed [m/s], beta, window position) at a level 1 (ppp) .. 8 (fff), interpolated."""
        x = np.arange(1.0, 9.0)
        lv = min(max(level, 1.0), 8.0)
        return (float(np.interp(lv, x, self.bow_speed_m_s)), float(np.interp(lv, x, self.beta)),
                float(np.interp(lv, x, self.position)))


def window_force_n(strings: StringConstants, k: int, v_m_s: float, beta: float, w: float) -> float:
    """The force [N] at place w of Schelleng's window on string k at speed v and sounding point beta."""
    lo, hi = force_limits_n(strings, k, v_m_s, beta * strings.length_m[k])
    return float(lo) ** (1.0 - w) * float(hi) ** w


def window_position(strings: StringConstants, k: int, v_m_s: float, beta: float, force_n: float) -> float:
    """Where force_n lies in the window (0 = F_min, 1 = F_max, log scale)."""
    lo, hi = force_limits_n(strings, k, v_m_s, beta * strings.length_m[k])
    return math.log(force_n / float(lo)) / math.log(float(hi) / float(lo))


@dataclass(frozen=True, slots=True)
class Bowed:
    """One bowing point: speed [m/s], sounding point [m from the bridge], force [N]."""

    bow_speed_m_s: float
    sounding_point_m: float
    force_n: float


def bowed_at(table: DynamicsTable, strings: StringConstants, contact: ContactModel, k: int, level: float,
             max_speed_m_s: float) -> Bowed:
    """The bowing of string k (0..3 = A..C) at a level, at most max_speed_m_s (the bow's and the
    stroke's bound), within the force bounds (the module docstring's order): the force keeps the
    level's place in the window at the speed the bow really has (a slower bow presses less)."""
    v, beta, w = table.at_level(level)
    v = min(v, max_speed_m_s)
    lo_n, hi_n = (float(x) for x in contact.force_window_n[k])
    cap = min(table.max_force_n, hi_n)
    f = window_force_n(strings, k, v, beta, w)
    if f > cap:  # away from the bridge first: F ~ beta^(w - 2) at a fixed place in the window
        beta = min(beta * (f / cap) ** (1.0 / (2.0 - w)), table.max_sounding_point)
        f = window_force_n(strings, k, v, beta, w)
        if f > cap:  # then slower: F ~ v
            v *= cap / f
            f = cap
    f = min(f, force_ceiling_n(strings, k, v, beta))
    f = max(f, lo_n)  # the string's lowest force (A at ppp); still inside Schelleng's window there
    return Bowed(v, beta * float(strings.length_m[k]), f)


def force_ceiling_n(strings: StringConstants, k: int, v_m_s: float, beta: float) -> float:
    """FORCE_MAX_FRACTION of Schelleng's F_max [N] on string k at speed v and sounding point beta."""
    return FORCE_MAX_FRACTION * float(force_limits_n(strings, k, v_m_s, beta * strings.length_m[k])[1])


def force_in_window_n(strings: StringConstants, contact: ContactModel, table: DynamicsTable, k: int,
                      bowed: Bowed, force_n: float, accent: bool = False) -> float:
    """force_n kept inside the window of the bowing (from POSITION_MIN up to FORCE_MAX_FRACTION of
    F_max, an accent's attack up to ACCENT_POSITION_MAX) and the force bounds: a hairpin's or an
    accent's force at the note's speed and sounding point."""
    beta = bowed.sounding_point_m / float(strings.length_m[k])
    lo = window_force_n(strings, k, bowed.bow_speed_m_s, beta, POSITION_MIN)
    hi = (window_force_n(strings, k, bowed.bow_speed_m_s, beta, ACCENT_POSITION_MAX) if accent
          else force_ceiling_n(strings, k, bowed.bow_speed_m_s, beta))
    lo_n, hi_n = (float(x) for x in contact.force_window_n[k])
    return float(min(max(force_n, lo, lo_n), hi, table.max_force_n, hi_n))
