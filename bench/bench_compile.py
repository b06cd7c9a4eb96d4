"""Compile throughput: `.venv/bin/python bench/bench_compile.py [NOTES] [RUNS]` prints notes per second.

A synthetic score of NOTES (default 2,000) open-string notes at 50 bpm, quarter
and half notes, a string change every few notes (adjacent strings), some rests.
The reference rig cannot hold all of it at 50 bpm, so it is compiled twice over:

* as written: some notes are late, and the compile also searches for the tempo
  scale that holds every onset (whole trial re-plans at other tempi);
* on time: at the tempo scale that search proposes, as a musician would play it
  next, where every onset holds and no search runs.

Each is compiled RUNS times (default 3; this VM's timings vary by 10-40 % from
minute to minute, so a pure-Python calibration loop is timed too) with every
check on and with the checks off: the fastest run and the median. Figures, not
assertions.
"""
from __future__ import annotations

import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compiler.driver import CompileOptions, compile_score  # noqa: E402
from compiler.frontend.midi_build import Track, build_midi  # noqa: E402
from compiler.ir.performance import TransitionKind  # noqa: E402

STRINGS = (36, 43, 50, 57)


def synthetic(n: int, seed: int = 7) -> tuple:
    rng = random.Random(seed)
    notes, t, s = [], 0.0, 2
    for _ in range(n):
        if rng.random() < 0.3:
            s = max(0, min(3, s + rng.choice((-1, 1))))
        dur = rng.choice((1.0, 1.0, 2.0))
        notes.append((t, dur, STRINGS[s]))
        t += dur + (1.0 if rng.random() < 0.05 else 0.0)
    return tuple(notes)


def calibration_s() -> float:
    """Seconds for 5 million Python additions: how fast this machine is running just now."""
    t0 = time.perf_counter()
    total = 0
    for i in range(5_000_000):
        total += i
    return time.perf_counter() - t0


def run(path: Path, n: int, label: str, opts: CompileOptions, runs: int) -> dict:
    times = []
    for _ in range(runs):  # every run plans from scratch: a new Planner each compile
        t0 = time.perf_counter()
        result = compile_score(path, opts)
        times.append(time.perf_counter() - t0)
    dt, med = min(times), statistics.median(times)
    r = result.report
    print(f"{label:32s}: {n} notes, {r['crossings']} crossings in {dt:.2f} s (median {med:.2f} s of {runs}) "
          f"= {n / dt:,.0f} notes/s (late {r['late_notes']}, {r['toppra_solves']} TOPP-RA solves, "
          f"{result.script.count(chr(10))} script lines)")
    ratio = {kind: max((t.span.duration_s / t.lower_bound_s for t in result.performance.transitions
                        if t.kind is kind and t.lower_bound_s), default=float("nan"))
             for kind in TransitionKind}
    print("      time / lower bound at most: " + ", ".join(f"{k.value}s {v:.3f}" for k, v in ratio.items()))
    slow = sorted(result.pass_seconds.items(), key=lambda kv: -kv[1])[:5]
    print("      last run: " + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in slow))
    return r


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "synthetic.mid"
        build_midi([Track("synthetic", synthetic(n))], tempi=[(0, 50)]).save(str(path))
        compile_score(path, CompileOptions(checks=False))  # imports and first numpy calls, untimed
        print(f"calibration: 5M Python additions in {calibration_s():.3f} s")
        written = run(path, n, "checks on,  as written (50 bpm)", CompileOptions(), runs)
        scale = written["max_tempo_scale"]
        if scale is not None and scale < 1:
            run(path, n, f"checks on,  on time (x{scale:g})", CompileOptions(tempo_scale=scale), runs)
        run(path, n, "checks off, as written (50 bpm)", CompileOptions(checks=False), runs)
        if scale is not None and scale < 1:
            run(path, n, f"checks off, on time (x{scale:g})", CompileOptions(checks=False, tempo_scale=scale), runs)
        print(f"calibration: 5M Python additions in {calibration_s():.3f} s")


if __name__ == "__main__":
    main()
