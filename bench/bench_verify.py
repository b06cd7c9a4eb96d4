"""Real-time factor of `cellocc verify` with every check on, on a two-minute piece.

Twinkle compiled at a quarter of its tempo (about 2 minutes of program),
verified a few times after one warm-up; prints the best run's factor and
where the time goes (the interpreter's replay vs verify's own checks), and
the median run's factor (the machine may be shared). --script verifies an
already compiled script instead (while the compiler is being changed). Run:
    .venv/bin/python bench/bench_verify.py [--runs N] [--tempo-scale F] [--script PATH]
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from compiler.driver import CompileOptions, compile_score
from compiler.rig import load_rig
from compiler.sim.verify import Verifier

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--tempo-scale", type=float, default=0.25)
    ap.add_argument("--score", default=str(REPO / "scores" / "twinkle.mid"))
    ap.add_argument("--script", help="verify this script instead of compiling --score")
    args = ap.parse_args()
    if args.script:
        script, name = Path(args.script).read_text(), Path(args.script).name
    else:
        script = compile_score(args.score, CompileOptions(tempo_scale=args.tempo_scale)).script
        name = f"{Path(args.score).name} at tempo scale {args.tempo_scale:g}"
    rig = load_rig(REPO / "targets" / "ur5e_cello.yaml")
    t0 = time.perf_counter()
    verifier = Verifier(rig.raw, rig.path)
    print(f"start-up (scene, models): {time.perf_counter() - t0:.3f} s")
    verifier.verify(script, "bench.script")  # warm-up
    reports = [verifier.verify(script, "bench.script").report for _ in range(args.runs)]
    best = min(reports, key=lambda r: r["compute_s"])
    b = best["compute_breakdown_s"]
    print(f"{name}: {best['duration_s']:.1f} s of program, "
          f"{best['samples']} samples, {best['collision_checks']} MuJoCo checks")
    print(f"verified in {best['compute_s']:.3f} s: replay {b['replay']:.3f} s, checks {b['checks']:.3f} s")
    print(f"realtime factor {best['realtime_factor']:.0f}x (checks alone {best['duration_s'] / b['checks']:.0f}x), "
          f"median of {args.runs} runs {statistics.median(r['realtime_factor'] for r in reports):.0f}x; "
          f"ok={best['ok']}")


if __name__ == "__main__":
    main()
