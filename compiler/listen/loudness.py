"""The rendered level against the peer's measured loudness model, and the gain that fits it.

The newer peer (srs827/ResidualRL-CelloRobot, measured on its UR rig; /work/shared/FACTS.md):

    dBFS = 1.131 · 20·log10(v [m/s]) + 0.421 · depth [mm] - 5.29       (R² 0.892, SD 1.14 dB)

over bow speeds 0.09-0.25 m/s. The fit renders steady 1.5 s notes on every string at seven speeds
over that range, each bowed 6 cm from the bridge with the force in the (geometric) middle of
Schelleng's window for its speed and string (a tone in Helmholtz motion), and measures the RMS of the
last second. One gain per string [dB] (the string balance of a body the model does not have: its
bridge forces go as Z0 ~ 1/f0 and the radiation filter levels them only partly) fits its seven
speeds (least squares); `LOUDNESS_GAIN_DB` holds them, re-fitted by the tests. The peer's depth is
held at the penetration of the rig's note force mid-bow (its depth is worth ~1 dB across its
envelope; the synthesis needs more force as the bow speeds up, which the peer's depth term would
count as 10-30 mm), so the fit checks the speed trend only: the depth term is not tested.

What the fit does and does not show (`bench/bench_listen.py --fit`): the residuals are systematic,
+0.6 dB at 0.09 m/s to -0.6 dB at 0.25 m/s on every string (the synthesis's level follows v with
slope 1.0, the peer's 1.131), within 2 dB because the range spans only 8.9 dB; the string balance
is fitted, not predicted; and the middle of the window on G and C at 6 cm takes 2.5-10.8 N, more
than the rig presses (1.5 N by default).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.contact_force import ContactModel
from compiler.schelleng import StringConstants, force_limits_n

PEER_SLOPE = 1.131
PEER_DEPTH_DB_PER_MM = 0.421
PEER_OFFSET_DB = -5.29
FIT_SPEEDS_M_S = tuple(np.round(np.geomspace(0.09, 0.25, 7), 4))
FIT_SOUNDING_POINT_M = 0.06
# The fitted gains per string A, D, G, C [dB] (see `fit_loudness`): the render scales each string's
# radiated bridge force [N] by one of them to full scale 1.
LOUDNESS_GAIN_DB = (-9.87, -11.52, -13.16, -15.37)


def peer_dbfs(bow_speed_m_s, depth_mm):
    """The peer's loudness model [dBFS]."""
    return PEER_SLOPE * 20.0 * np.log10(np.asarray(bow_speed_m_s, float)) + PEER_DEPTH_DB_PER_MM * np.asarray(
        depth_mm, float) + PEER_OFFSET_DB


@dataclass(frozen=True, slots=True)
class LoudnessFit:
    """gain_db: the least-squares gain per string A..C; rows (string, speed [m/s], force [N], depth [mm], target and
    rendered dBFS at that gain); max_residual_db: the largest |rendered - target|."""

    gain_db: tuple[float, float, float, float]
    rows: tuple[tuple[str, float, float, float, float, float], ...]

    @property
    def max_residual_db(self) -> float:
        return max(abs(r[5] - r[4]) for r in self.rows)

    def to_json(self) -> dict:
        return {"gain_db": [round(g, 2) for g in self.gain_db], "max_residual_db": round(self.max_residual_db, 2),
                "speeds_m_s": list(FIT_SPEEDS_M_S), "sounding_point_m": FIT_SOUNDING_POINT_M,
                "rows": [{"string": s, "bow_speed_m_s": v, "force_n": round(f, 3), "depth_mm": round(d, 2),
                          "target_dbfs": round(t, 2), "rendered_dbfs": round(r, 2)} for s, v, f, d, t, r in self.rows]}


def fit_loudness(contact: ContactModel, hair_length_m: float, strings: StringConstants | None = None) -> LoudnessFit:
    """Render the fit's notes and fit the gain (about 40 s of sound)."""
    from compiler.listen.render import Controls, render, rms_dbfs
    from compiler.listen.synth import SAMPLE_RATE_HZ

    strings = strings or StringConstants.from_contact(contact)
    dt, fs = 0.002, SAMPLE_RATE_HZ
    n = int(1.5 / dt)
    t = (np.arange(n) + 1) * dt
    ramp = np.clip(t / 0.05, 0.0, 1.0)  # 5 m/s^2 to 0.25 m/s: the arm's attack
    # the peer's depth held (its whole envelope is worth ~1 dB): the rig's note force, mid-bow
    depth_mm = 1000.0 * float(contact.penetration_m(np.full(4, contact.default_force_n), hair_length_m / 2,
                                                    hair_length_m, np.full(4, FIT_SOUNDING_POINT_M))[1])
    raw = []
    for k, name in enumerate("ADGC"):
        for v in FIT_SPEEDS_M_S:
            lo, hi = force_limits_n(strings, k, v, FIT_SOUNDING_POINT_M)
            force = float(np.sqrt(lo * hi))
            F, V = np.zeros((n, 4)), np.zeros((n, 4))
            F[:, k], V[:, k] = force, v * ramp
            sp = np.full((n, 4), FIT_SOUNDING_POINT_M)
            pressed = F > 0
            audio = render(Controls(dt, F, V, sp, pressed, pressed, np.zeros(n, np.int64), np.zeros(n, np.int64)),
                           strings, np.ones(4), tail_s=0.0)
            raw.append((name, float(v), force, depth_mm, float(peer_dbfs(v, depth_mm)),
                        rms_dbfs(audio[int(0.5 * fs):])))
    gain = tuple(float(np.mean([r[4] - r[5] for r in raw if r[0] == s])) for s in "ADGC")
    return LoudnessFit(gain, tuple((s, v, f, d, tgt, lvl + gain["ADGC".index(s)]) for s, v, f, d, tgt, lvl in raw))
