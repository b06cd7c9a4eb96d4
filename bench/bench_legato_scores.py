"""Every shipped score under the default options: `.venv/bin/python bench/bench_legato_scores.py`.

Each of scores/*.mid and scores/*.musicxml is compiled once (the shipped rig, tempo scale 1.0,
every check on, a fresh compile each) and its script verified. One row a score: the compile's
wall time, its trajectories, rolls of string changes, late notes, the fallbacks
(`legato-fallback` diagnostics), the script's size, and verify's verdict, min / median sounding
fraction, the longest silence before a note and the largest physical onset error (the first
sounding sample against the planned onset). The load average and a pure-Python calibration loop
(bench_compile.py's) are printed before and after: this 2-core VM is shared, and timings vary with
it. Figures, not assertions.

    .venv/bin/python bench/bench_legato_scores.py [--motion legato|moves] [--crossings roll|lift]
        [--tempo-scale 1.0] [--only twinkle,etude_fast] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_compile import calibration_s  # noqa: E402

from compiler.choices import CROSSING_CHOICES, DEFAULT_CROSSINGS, DEFAULT_MOTION, MOTION_CHOICES  # noqa: E402
from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.errors import CelloccError  # noqa: E402
from compiler.rig import load_rig  # noqa: E402

RIG = REPO / "targets" / "ur5e_cello.yaml"


def scores(only: set[str] | None) -> list[Path]:
    found = sorted(REPO.glob("scores/*.mid")) + sorted(REPO.glob("scores/*.musicxml"))
    return [p for p in found if only is None or p.stem in only]


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def measure(path: Path, opts: CompileOptions, verifier) -> dict:
    t0 = time.perf_counter()
    try:
        res = compile_score(path, opts)
    except CelloccError as exc:  # a refusal is a result too (e.g. --timing strict)
        return {"score": path.stem, "error": exc.one_line(),
                "compile_s": time.perf_counter() - t0}
    compile_s = time.perf_counter() - t0
    r = res.report
    t0 = time.perf_counter()
    v = verifier.verify(res.script, f"{path.stem}.script").report
    verify_s = time.perf_counter() - t0
    notes = v["note_results"]
    silences = [n["silent_before_s"] for n in notes if n["silent_before_s"] is not None]
    return {
        "score": path.stem, "notes": r["notes"], "compile_s": compile_s, "verify_s": verify_s,
        "trajectories": r["trajectories"]["count"], "rolls": r["rolls"], "crossings": r["crossings"],
        "late": r["late_notes"], "max_tempo_scale": r["max_tempo_scale"],
        "fallbacks": sum(d["code"] == "legato-fallback" for d in r["diagnostics"]),
        "script_kb": len(res.script.encode()) / 1000, "script_lines": res.script.count("\n"),
        "ok": v["ok"], "failures": v["failures"],
        "min_sounding": v["min_sounding_fraction"], "median_sounding": v["median_sounding_fraction"],
        "max_silence_s": max(silences, default=0.0),
        "median_silence_s": statistics.median(silences) if silences else 0.0,
        "max_physical_onset_error_s": v["max_physical_onset_error_s"],
        "max_joint_accel_rad_s2": v["max_joint_accel_rad_s2"],
    }


def row(m: dict) -> str:
    if "error" in m:
        return f"| {m['score']} | refused in {m['compile_s']:.1f} s: {m['error']} |"
    fails = "ok" if m["ok"] else "FAIL " + ", ".join(f"{k} {n}" for k, n in m["failures"].items())
    late = f"{m['late']}" + (f" (scale {m['max_tempo_scale']:g})" if m["late"] else "")
    return (f"| {m['score']} | {m['compile_s']:.1f} s | {m['trajectories']} | {m['rolls']} / {m['crossings']} "
            f"| {m['fallbacks']} | {late} | {fails} | {m['min_sounding']:.2f} / {m['median_sounding']:.2f} "
            f"| {m['max_silence_s'] * 1000:.0f} ms | {m['max_physical_onset_error_s'] * 1000:.0f} ms "
            f"| {m['script_kb']:.0f} KB | {m['verify_s']:.1f} s |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motion", choices=MOTION_CHOICES, default=DEFAULT_MOTION)
    ap.add_argument("--crossings", choices=CROSSING_CHOICES, default=DEFAULT_CROSSINGS)
    ap.add_argument("--tempo-scale", type=float, default=1.0)
    ap.add_argument("--only", help="comma-separated score stems")
    ap.add_argument("--json", help="also write the rows here")
    args = ap.parse_args()
    from compiler.sim.verify import Verifier  # MuJoCo: lazily, after the arguments

    rig = load_rig(RIG)
    verifier = Verifier(rig.raw, rig.path)
    opts = CompileOptions(motion=args.motion, crossings=args.crossings, tempo_scale=args.tempo_scale)
    only = set(args.only.split(",")) if args.only else None
    print(f"--motion {args.motion} --crossings {args.crossings}, tempo scale {args.tempo_scale:g}; "
          f"{load()}; calibration {calibration_s():.2f} s")
    print("| score | compile | trajectories | rolls / string changes | fallbacks | late | verify "
          "| min / median sounding | max silence before a note | max physical onset error | script | verify time |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for path in scores(only):
        m = measure(path, opts, verifier)
        rows.append(m)
        print(row(m), flush=True)
    print(f"{load()}; calibration {calibration_s():.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
