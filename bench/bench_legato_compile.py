"""Legato's compile cost per shipped score: `.venv/bin/python bench/bench_legato_compile.py [--before DIR] [SCORE ...]`.

Each score compiled with `--motion moves` and with `--motion legato` (every check on), in this
process, one after the other; for legato, how many plans the compile made (`roll_plans`: one,
and one more each time lowering found rolls too fast for the arm) and how many of its crossings
roll. With --before DIR (a checkout of an older cellocc), the legato compile is also timed there,
in a subprocess. A calibration loop and the load average are printed before and after: this VM's
timings follow its load. Figures, not assertions.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_compile import calibration_s  # noqa: E402

from compiler.driver import CompileOptions, compile_score  # noqa: E402

SCORES = ("twinkle.mid", "twinkle_bowed.musicxml", "lightly_row.mid", "long_long_ago.mid", "minuet_g.mid",
          "conductor.mid", "etude_crossings.mid", "etude_tempo.mid", "etude_long_notes.mid", "etude_fast.mid")

_ELSEWHERE = """
import sys, time, json
sys.path.insert(0, sys.argv[1])
from compiler.driver import CompileOptions, compile_score
t0 = time.perf_counter()
r = compile_score(sys.argv[2], CompileOptions(motion="legato")).report
print(json.dumps({"s": time.perf_counter() - t0, "rolls": r["rolls"], "crossings": r["crossings"]}))
"""


def timed(path: Path, motion: str) -> tuple[float, dict, int]:
    t0 = time.perf_counter()
    res = compile_score(path, CompileOptions(motion=motion))
    return time.perf_counter() - t0, res.report, len(res.script)


def before(checkout: Path, path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _ELSEWHERE, str(checkout), str(path)], capture_output=True,
                         text=True, check=True, cwd=checkout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    args = sys.argv[1:]
    checkout = None
    if args[:1] == ["--before"]:
        checkout, args = Path(args[1]).resolve(), args[2:]
    scores = args or SCORES
    print(f"calibration loop: {calibration_s():.2f} s, load average {os.getloadavg()}")
    head = f"{'score':24s} {'moves s':>8s} {'legato s':>9s} {'ratio':>6s} {'plans':>6s} {'rolls':>8s} {'KB':>6s}"
    print(head + (f" {'before s':>9s} {'rolls':>8s}" if checkout else ""))
    for name in scores:
        path = ROOT / "scores" / name
        t_moves, _, kb_moves = timed(path, "moves")
        t_leg, r, kb = timed(path, "legato")
        row = (f"{name:24s} {t_moves:8.1f} {t_leg:9.1f} {t_leg / t_moves:6.1f} {r['roll_plans']:6d} "
               f"{r['rolls']:>3d}/{r['crossings']:<4d} {kb / 1000:6.0f}")
        if checkout:
            b = before(checkout, path)
            row += f" {b['s']:9.1f} {b['rolls']:>3d}/{b['crossings']:<4d}"
        print(row, flush=True)
    print(f"calibration loop: {calibration_s():.2f} s, load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
