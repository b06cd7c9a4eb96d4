"""`cellocc listen`: real-time factor on a 30 s piece, the command's start-up, and the synthesis's own
Helmholtz window against Schelleng's.

Speed: Twinkle (27.5 s of program on the shipped rig) compiled, then listened to a few times after
one warm-up in this process: the replay (the interpreter and sounding_samples) and the synthesis
(the compiled waveguides, the radiation filter) timed apart; the best and median runs' factors. The
command's fixed cost in a fresh process (numba's import and the cached kernel's load) is timed by
running `cellocc listen` itself. A pure-Python calibration loop is timed before and after (the
machine may be shared), as in bench_compile.py.

--window: for each string, speed and bow place, the forces (on a x1.22 grid) at which the synthesis
holds the ideal Helmholtz sawtooth's level within 1.5 dB, beside Schelleng's limits as
compiler/schelleng.py computes them (the measurement WINDOW_R_OVER_Z0 comes from).

--settle: how long the synthesis takes to reach the open string's pitch (every window of four periods,
10 ms apart, from then to 0.6 s within 2 %) after a bow change, against the force as a fraction of F_max: the speed rising
from rest at 2.15 m/s^2 (Twinkle's bow changes) to a steady 0.086 m/s (its 0.164 s notes before a
crossing) or 0.15 m/s, 69 mm from the bridge. A note's middle half starts a quarter of it in.

--fit: the loudness fit (compiler/listen/loudness.py) against the peer's model, row by row.

--depth: the peer's depth term (0.421 dB per mm) against the synthesis: the level at five forces
across Schelleng's window at 0.15 m/s, 6 cm from the bridge, against the hair's depth there.

    .venv/bin/python bench/bench_listen.py [--runs N] [--script PATH] [--window | --settle | --fit | --depth]
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_compile import calibration_s  # noqa: E402

from compiler.driver import compile_score  # noqa: E402
from compiler.rig import load_rig  # noqa: E402


def speed(args) -> None:
    from compiler.listen.render import Instrument, listen

    text = Path(args.script).read_text() if args.script else compile_score(REPO / "scores" / "twinkle.mid").script
    rig = load_rig(REPO / "targets" / "ur5e_cello.yaml")
    instrument = Instrument.from_rig_dict(rig.raw, rig.path)
    listen(text, "bench.script", instrument)  # warm-up: numba's import and the cached kernel
    reports = [listen(text, "bench.script", instrument).report for _ in range(args.runs)]
    for r in sorted(reports, key=lambda r: r["compute_s"]["total"])[:1]:
        c = r["compute_s"]
        print(f"best: {r['duration_s']:.1f} s of sound in {c['total']:.2f} s = {r['realtime_factor']:.1f}x real time "
              f"(replay {c['replay']:.2f} s, synthesis {c['synthesis']:.2f} s)")
    print(f"median: {statistics.median(r['realtime_factor'] for r in reports):.1f}x real time over {args.runs} runs")
    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "bench.script"
        script.write_text(text)
        exe = [str(Path(sys.executable).parent / "cellocc"), "listen", str(script), "-o", str(Path(d) / "b.wav"), "-q"]
        walls, cpus = [], []
        for _ in range(2):
            c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(exe, check=True, env={**os.environ}, capture_output=True)
            walls.append(time.perf_counter() - t0)
            c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime)
        dur = reports[0]["duration_s"]
        print(f"the command in a fresh process (start-up included): {min(walls):.2f} s wall = {dur / min(walls):.1f}x "
              f"real time; {min(cpus):.2f} s of CPU = {dur / min(cpus):.1f}x")


def window(_args) -> None:
    from compiler.contact_force import ContactModel
    from compiler.schelleng import StringConstants, force_limits_n
    from compiler.listen.synth import SAMPLE_RATE_HZ, Bank

    s = StringConstants.from_contact(ContactModel.default())
    fs, dt = SAMPLE_RATE_HZ, 0.002
    m = int(1.5 / dt)
    t = (np.arange(m) + 1) * dt
    grid = np.geomspace(0.1, 12.0, 25)
    for k, name in enumerate("ADGC"):
        for v, beta in ((0.09, 0.087), (0.25, 0.087), (0.15, 0.13)):
            rel = []
            for f in grid:
                V, F = np.zeros((m, 4)), np.zeros((m, 4))
                V[:, k], F[:, k] = v * np.clip(t / 0.05, 0, 1), f
                y = Bank(s, V, F, np.full((m, 4), beta), 1 / (fs * dt)).run(0, int(1.5 * fs))[k][fs // 2:]
                ideal = s.z0_kg_s[k] * v / beta * (1 + 39 / 41) / np.sqrt(12)  # the sawtooth's RMS at the bridge
                rel.append(20 * np.log10(y.std() / ideal))
            ok = np.abs(rel) < 1.5
            lo, hi = force_limits_n(s, k, v, beta * s.length_m[k])
            seen = f"{grid[ok].min():.2f}-{grid[ok].max():.2f} N" if ok.any() else "none"
            print(f"{name} {v:.2f} m/s beta {beta:.3f}: Helmholtz level at {seen}; Schelleng {lo:.2f}-{hi:.2f} N")


def settle(_args) -> None:
    from compiler.contact_force import ContactModel
    from compiler.listen.render import pitch_hz
    from compiler.listen.synth import SAMPLE_RATE_HZ, Bank
    from compiler.schelleng import StringConstants, force_limits_n

    s = StringConstants.from_contact(ContactModel.default())
    fs, dt, sp, accel, dur = SAMPLE_RATE_HZ, 0.002, 0.069, 2.15, 0.6
    m = int(dur / dt)
    t = (np.arange(m) + 1) * dt
    hop = 441  # 10 ms
    fractions = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
    print("settle time [ms] after the bow change, by force / F_max (-: not within 0.6 s)")
    print("string v [m/s]  F_min/F_max " + " ".join(f"{f:>6.2f}" for f in fractions))
    for k, name in ((0, "A"), (1, "D"), (2, "G"), (3, "C")):
        for v in (0.086, 0.15):
            lo, hi = force_limits_n(s, k, v, sp)
            win = int(4 * fs / s.f0_hz[k])
            cells = []
            for frac in fractions:
                V, F = np.zeros((m, 4)), np.zeros((m, 4))
                V[:, k], F[:, k] = np.minimum(t * accel, v), frac * hi
                y = Bank(s, V, F, np.full((m, 4), sp / s.length_m[k]), 1 / (fs * dt)).run(0, int(dur * fs))[k]
                starts = np.arange(0, len(y) - win, hop)
                ok = np.array([abs(pitch_hz(y[a:a + win], fs, lo_hz=0.6 * s.f0_hz[k]) / s.f0_hz[k] - 1) < 0.02
                               for a in starts])
                bad = np.flatnonzero(~ok)
                first = 0 if not len(bad) else bad[-1] + 1
                cells.append("     -" if first >= len(starts) else f"{starts[first] / fs * 1000:6.0f}")
            print(f"{name}      {v:.3f}   {lo / hi:10.2f}  " + " ".join(cells))


def fit(_args) -> None:
    import json

    from compiler.listen.loudness import LOUDNESS_GAIN_DB, fit_loudness

    rig = load_rig(REPO / "targets" / "ur5e_cello.yaml")
    from compiler.listen.render import Instrument

    inst = Instrument.from_rig_dict(rig.raw, rig.path)
    result = fit_loudness(inst.contact, inst.bow.hair_length_m, inst.strings)
    for r in result.rows:
        print(f"{r[0]} {r[1]:.4f} m/s {r[2]:.3f} N depth {r[3]:.2f} mm: peer {r[4]:7.2f} dBFS, rendered {r[5]:7.2f} "
              f"({r[5] - r[4]:+.2f} dB)")
    print(f"gains {json.dumps(result.to_json()['gain_db'])} dB (shipped {list(LOUDNESS_GAIN_DB)}); "
          f"max |residual| {result.max_residual_db:.2f} dB over {len(result.rows)} points")


def depth(_args) -> None:
    """The peer's depth term against the synthesis: at 0.15 m/s, 6 cm from the bridge, five forces from
    1.1 F_min to 0.9 F_max per string, the hair's depth there (the contact model, mid-bow) and the level."""
    import yaml

    from compiler.listen.loudness import LOUDNESS_GAIN_DB, PEER_DEPTH_DB_PER_MM
    from compiler.listen.render import Controls, Instrument, render, rms_dbfs
    from compiler.schelleng import force_limits_n

    rig_path = REPO / "targets" / "ur5e_cello.yaml"
    inst = Instrument.from_rig_dict(yaml.safe_load(rig_path.read_text()), str(rig_path))
    s, c, hair = inst.strings, inst.contact, inst.bow.hair_length_m
    dt, fs, n, v, sp = 0.002, 44100, 750, 0.15, 0.06
    t = (np.arange(n) + 1) * dt
    for k, name in enumerate("ADGC"):
        lo, hi = force_limits_n(s, k, v, sp)
        rows = []
        for f in np.geomspace(1.1 * lo, 0.9 * hi, 5):
            F, V = np.zeros((n, 4)), np.zeros((n, 4))
            F[:, k], V[:, k] = f, v * np.clip(t / 0.05, 0, 1)
            pressed = F > 0
            audio = render(Controls(dt, F, V, np.full((n, 4), sp), pressed, pressed, np.zeros(n, np.int64),
                                    np.zeros(n, np.int64)), s, 10 ** (np.asarray(LOUDNESS_GAIN_DB) / 20), tail_s=0.0)
            d_mm = 1000 * float(c.penetration_m(np.full(4, f), hair / 2, hair, np.full(4, sp))[k])
            rows.append((f, d_mm, rms_dbfs(audio[int(0.5 * fs):])))
        r = np.array(rows)
        print(f"{name}: " + ", ".join(f"{f:.2f} N {d:.1f} mm {db:.1f} dBFS" for f, d, db in rows)
              + f"; slope {np.polyfit(r[:, 1], r[:, 2], 1)[0]:.3f} dB/mm (peer {PEER_DEPTH_DB_PER_MM})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--script", help="a compiled script instead of Twinkle")
    ap.add_argument("--window", action="store_true", help="measure the synthesis's Helmholtz window instead")
    ap.add_argument("--settle", action="store_true", help="the time to pitch after a bow change, by force / F_max")
    ap.add_argument("--fit", action="store_true", help="the loudness fit against the peer's model")
    ap.add_argument("--depth", action="store_true", help="the level against the hair's depth (the peer's depth term)")
    args = ap.parse_args()
    print(f"calibration loop: {calibration_s():.3f} s (load average {os.getloadavg()[0]:.1f})")
    (window if args.window else settle if args.settle else fit if args.fit else depth if args.depth else speed)(args)
    print(f"calibration loop: {calibration_s():.3f} s (load average {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
