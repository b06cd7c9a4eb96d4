"""How a rendered piece sounds, in figures a listener would hear: crossings, bow changes, attacks.

Compiles a score (Twinkle by default) with --motion moves and legato, replays each script as
`cellocc listen` does and renders it with each string's own sound kept (render's tracks_out). The
level envelope is the RMS over 10 ms windows every 5 ms, in dB against the note's own level (the
median envelope over its middle half).

- crossings (consecutive notes on different strings): how long both strings are pressed (the
  controls: a roll's double contact) and how long both are heard (each within 20 dB of its own
  note's level), the old string's level against the new one's 50 ms after the new onset, and the
  longest gap (the sound 20 dB or more under the quieter note's level); with lifts, that gap is the
  silence the lift leaves;
- bow changes (consecutive notes on one string): the depth of the dip of the sound around the
  change against the two notes' mean level and how long it stays 6 dB or more under it;
- attacks: the time from the onset until the note's string is heard (within 20 dB of its level,
  after the quietest moment within 60 ms before to 100 ms after the onset)
  and to a stable pitch on it (every later 4-period window, 5 ms apart, to the note's middle within
  2 % of the open string), and the spectral flatness (geometric over arithmetic mean power,
  50 Hz-5 kHz) of its first 50 ms heard against its middle half (noise raises it; a harmonic tone
  is near 0).

    .venv/bin/python bench/listen_describe.py [SCORE] [--motion moves legato]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.listen.loudness import LOUDNESS_GAIN_DB  # noqa: E402
from compiler.listen.render import Instrument, n_samples, note_spans, pitch_hz, render  # noqa: E402
from compiler.listen.synth import SAMPLE_RATE_HZ as FS  # noqa: E402
from compiler.rig import load_rig  # noqa: E402
from compiler.sim.cello_geometry import STRING_NAMES  # noqa: E402

HOP_S, WIN_S = 0.005, 0.010
HEARD_DB = -20.0  # a string is heard while within this of its note's level
DIP_DB = -6.0
PITCH_TOL = 0.02


def envelope_db(x: np.ndarray) -> np.ndarray:
    """RMS [dBFS] over WIN_S windows every HOP_S (frame i centred at i * HOP_S)."""
    hop, win = int(HOP_S * FS), int(WIN_S * FS)
    p = np.concatenate([np.zeros(win // 2), x.astype(float) ** 2, np.zeros(win)])
    c = np.concatenate([[0.0], np.cumsum(p)])
    starts = np.arange(0, len(x), hop)
    return 10 * np.log10(np.maximum((c[starts + win] - c[starts]) / win, 1e-24))


def flatness(x: np.ndarray) -> float:
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2
    f = np.fft.rfftfreq(len(x), 1.0 / FS)
    band = spec[(f >= 50) & (f <= 5000)] + 1e-30
    return float(np.exp(np.mean(np.log(band))) / np.mean(band))


def settle_s(track: np.ndarray, f0: float, t0: float, t_mid: float) -> float:
    """Seconds from t0 to the first window from which every window to t_mid is within PITCH_TOL of f0."""
    win = 4.0 / f0
    times = np.arange(t0, max(t_mid - win, t0 + HOP_S), HOP_S)
    ok = np.array([abs(pitch_hz(track[int(t * FS):int((t + win) * FS)], FS, 0.8 * f0, 1.25 * f0) / f0 - 1.0)
                   < PITCH_TOL for t in times])
    bad = np.flatnonzero(~ok)
    if not len(bad):
        return 0.0
    return float(times[bad[-1]] - t0 + HOP_S) if bad[-1] + 1 < len(times) else float("nan")


def describe(score: Path, motion: str, instrument: Instrument) -> dict:
    text = compile_score(score, CompileOptions(motion=motion)).script
    header = instrument.header(text, "describe.script")
    controls, _ = instrument.controls(text, "describe.script", header)
    tracks = np.empty((4, n_samples(controls)), np.float32)
    audio = render(controls, instrument.strings, 10 ** (np.asarray(LOUDNESS_GAIN_DB) / 20), tracks_out=tracks)
    env, env_s = envelope_db(audio), np.array([envelope_db(t) for t in tracks])
    dt = controls.period_s
    spans = note_spans(controls, header)
    rows = [r for r in header.notes if r.index in spans]
    frame = lambda t: int(round(t / HOP_S))  # noqa: E731
    level, level_s = {}, {}
    for r in rows:
        k0, k1 = spans[r.index]
        a, b = frame((k0 + 0.25 * (k1 - k0)) * dt), frame((k0 + 0.75 * (k1 - k0)) * dt)
        level[r.index] = float(np.median(env[a:b]))
        level_s[r.index] = float(np.median(env_s[STRING_NAMES.index(r.string), a:b]))
    out = {"motion": motion, "crossings": [], "bow_changes": [], "attacks": []}
    for r0, r1 in zip(rows, rows[1:]):
        s0, s1 = STRING_NAMES.index(r0.string), STRING_NAMES.index(r1.string)
        t_change = spans[r1.index][0] * dt
        lo, hi = frame(t_change - 0.25), frame(t_change + 0.15)
        if s0 != s1:
            k_lo, k_hi = int((t_change - 0.25) / dt), int((t_change + 0.15) / dt)
            both_pressed = float(np.sum(controls.pressed[k_lo:k_hi, s0] & controls.pressed[k_lo:k_hi, s1]) * dt)
            heard = ((env_s[s0, lo:hi] > level_s[r0.index] + HEARD_DB) & (env_s[s1, lo:hi] > level_s[r1.index] + HEARD_DB))
            gap = env[lo:hi] < min(level[r0.index], level[r1.index]) + HEARD_DB
            runs = np.diff(np.flatnonzero(np.diff(np.r_[0, gap.astype(int), 0])))[::2] if gap.any() else [0]
            at = frame(t_change + 0.05)
            out["crossings"].append({"note": r1.index, "pair": r0.string + r1.string, "both_pressed_s": both_pressed,
                                     "both_heard_s": float(heard.sum() * HOP_S),
                                     "old_vs_new_db": float(env_s[s0, at] - env_s[s1, at]),
                                     "gap_s": float(max(runs) * HOP_S)})
        else:
            ref = 0.5 * (level[r0.index] + level[r1.index])
            near = env[frame(t_change - 0.06):frame(t_change + 0.06)]
            out["bow_changes"].append({"note": r1.index, "dip_db": float(near.min() - ref),
                                       "below_6db_s": float(np.sum(env[lo:hi] < ref + DIP_DB) * HOP_S)})
    for r in rows:
        k0, k1 = spans[r.index]
        s = STRING_NAMES.index(r.string)
        t0, t1 = k0 * dt, k1 * dt
        f0 = float(instrument.strings.f0_hz[s])
        mid = tracks[s, int((t0 + 0.25 * (t1 - t0)) * FS):int((t0 + 0.75 * (t1 - t0)) * FS)]
        # the attack as heard: from the quietest frame around the onset (the bow change or the landing)
        # to the first frame within 20 dB of the note's level on its string
        q0 = frame(max(t0 - 0.06, 0.0))
        quiet = q0 + int(np.argmin(env_s[s, q0:frame(t0 + 0.1)]))
        loud = np.flatnonzero(env_s[s, quiet:frame(t1)] > level_s[r.index] + HEARD_DB)
        t_a = max(t0, (quiet + (loud[0] if len(loud) else 0)) * HOP_S)
        out["attacks"].append({"note": r.index, "string": r.string,
                               "settle_s": settle_s(tracks[s], f0, t0, t0 + 0.5 * (t1 - t0)),
                               "audible_s": t_a - t0,
                               "flatness_50ms": flatness(tracks[s, int(t_a * FS):int((t_a + 0.05) * FS)]),
                               "flatness_mid": flatness(mid)})
    return out


def _stats(xs: list[float], unit: str, scale: float = 1.0, fmt: str = ".0f") -> str:
    xs = [x * scale for x in xs if np.isfinite(x)]
    if not xs:
        return "-"
    return (f"median {statistics.median(xs):{fmt}} {unit}, range {min(xs):{fmt}}..{max(xs):{fmt}} {unit}"
            f" (n {len(xs)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("score", nargs="?", default=str(REPO / "scores" / "twinkle.mid"))
    ap.add_argument("--motion", nargs="+", default=["moves", "legato"])
    args = ap.parse_args()
    rig = load_rig(REPO / "targets" / "ur5e_cello.yaml")
    instrument = Instrument.from_rig_dict(rig.raw, rig.path)
    print(f"{Path(args.score).name} (load average {os.getloadavg()[0]:.1f})")
    for motion in args.motion:
        d = describe(Path(args.score), motion, instrument)
        c, b, a = d["crossings"], d["bow_changes"], d["attacks"]
        print(f"--motion {motion}: {len(c)} crossings, {len(b)} bow changes on one string, {len(a)} attacks")
        print(f"  crossings: both strings pressed {_stats([x['both_pressed_s'] for x in c], 'ms', 1e3)}")
        print(f"             both heard (within 20 dB) {_stats([x['both_heard_s'] for x in c], 'ms', 1e3)}")
        print(f"             old string against new, 50 ms in {_stats([x['old_vs_new_db'] for x in c], 'dB', fmt='.1f')}")
        print(f"             gap (20 dB under the notes) {_stats([x['gap_s'] for x in c], 'ms', 1e3)}")
        print(f"  bow changes: dip {_stats([x['dip_db'] for x in b], 'dB', fmt='.1f')}")
        print(f"               6 dB or more under {_stats([x['below_6db_s'] for x in b], 'ms', 1e3)}")
        print(f"  attacks: audible (20 dB under the note) after {_stats([x['audible_s'] for x in a], 'ms', 1e3)}")
        print(f"           to a stable pitch {_stats([x['settle_s'] for x in a], 'ms', 1e3)}; never stable by "
              f"the middle: notes {[x['note'] for x in a if not np.isfinite(x['settle_s'])]}")
        print(f"           flatness first audible 50 ms {_stats([x['flatness_50ms'] for x in a], '', fmt='.3f')}")
        print(f"           flatness middle half {_stats([x['flatness_mid'] for x in a], '', fmt='.3f')}")


if __name__ == "__main__":
    main()
