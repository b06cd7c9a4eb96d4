"""`cellocc batch` against one `cellocc` + `cellocc verify` process pair per score: scores per minute.

    .venv/bin/python bench/bench_batch.py [N_SCORES] [MODES]

N_SCORES short shipped scores (Twinkle, the conductor étude, Lightly Row, Long, Long Ago, in
turn; default 8) are run
  separate  one `cellocc SCORE -o` and one `cellocc verify --report` process per score, in series
            (what a corpus costs without batch; it writes no log);
  jobs1     `cellocc batch --jobs 1` (script, reports and the replay log per score);
  jobs2     `cellocc batch --jobs 2`;
  dask2     `cellocc batch --backend dask --jobs 2` (a LocalCluster; only with the dask extra).
MODES picks some (comma-separated). Every batch starts from an empty dataset. This machine's
speed drifts, so the calibration loop of bench_compile.py is timed before and after each mode,
and the CPU time of all the mode's processes is printed beside its wall time (on a machine
whose cores others are using, wall-time scaling says little; CPU time says what the work costs).
Before the modes, the machine's own scaling at that moment: the calibration loop alone, then in
two processes at once (2 x alone / both at once: 2.0 on two free cores). --jobs 2 cannot scale
better than that, so its scaling is printed beside it.
Figures, not assertions.
"""
from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from bench_compile import calibration_s  # noqa: E402  (the bench folder is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
SHORT = ("twinkle", "conductor", "lightly_row", "long_long_ago")
CELLOCC = [sys.executable, "-c", "import sys; from compiler.cli import main; sys.exit(main(sys.argv[1:]))"]
MODES = ("separate", "jobs1", "jobs2", "dask2")



def machine_scaling() -> tuple[float, float]:
    """(one calibration loop alone [s], the throughput of two at once in two processes over one alone)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2) as pool:
        list(pool.map(calibration_s_of, [0, 0]))  # the workers started
        alone = pool.submit(calibration_s_of, 0).result()
        t0 = time.perf_counter()
        list(pool.map(calibration_s_of, [0, 0]))
        both = time.perf_counter() - t0
    return alone, 2.0 * alone / both


def calibration_s_of(_: int) -> float:
    return calibration_s()


def corpus(folder: Path, n: int) -> list[Path]:
    paths = []
    for i in range(n):
        p = folder / f"s{i:03d}" / f"{SHORT[i % len(SHORT)]}.mid"
        p.parent.mkdir(parents=True)
        shutil.copy(ROOT / "scores" / p.name, p)
        paths.append(p)
    return paths


def run(cmd: list[str]) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode not in (0,):
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr}")


def separate(paths: list[Path], work: Path) -> None:
    for p in paths:
        script = work / f"{p.parent.name}.script"
        run([*CELLOCC, str(p), "-o", str(script), "-q"])
        run([*CELLOCC, "verify", str(script), "--report", str(work / f"{p.parent.name}.json"), "-q"])


def batch(folder: Path, work: Path, *options: str) -> None:
    run([*CELLOCC, "batch", str(folder), "-o", str(work / "dataset"), "-q", *options])


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    modes = sys.argv[2].split(",") if len(sys.argv) > 2 else list(MODES)
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        if "dask2" in modes:
            print("dask2: skipped, the dask extra is not installed (pip install 'cellocc[dask]')")
            modes.remove("dask2")
    alone, scaling = machine_scaling()
    print(f"load average {os.getloadavg()[0]:.1f}; calibration loop {alone:.2f} s alone, two at once "
          f"{scaling:.2f}x its throughput (the machine's 1 -> 2 scaling now)", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "corpus"
        paths = corpus(folder, n)
        results = {}
        for mode in modes:
            work = Path(tmp) / mode
            work.mkdir()
            c0 = calibration_s()
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            if mode == "separate":
                separate(paths, work)
            elif mode == "jobs1":
                batch(folder, work, "--jobs", "1")
            elif mode == "jobs2":
                batch(folder, work, "--jobs", "2")
            elif mode == "dask2":
                batch(folder, work, "--backend", "dask", "--jobs", "2")
            else:
                raise SystemExit(f"unknown mode {mode!r}; modes: {', '.join(MODES)}")
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            c1 = calibration_s()
            results[mode] = wall
            print(f"{mode:9s} {n} scores in {wall:7.1f} s = {n / wall * 60:6.1f} scores/min, CPU {cpu:6.1f} s "
                  f"(calibration {c0:.2f} s before, {c1:.2f} s after; load average {os.getloadavg()[0]:.1f})",
                  flush=True)
            summary = work / "dataset" / "summary.json"
            if summary.is_file():  # the workers' own wall time per phase (busy machine: CPU is below it)
                sm = json.loads(summary.read_text())
                print(f"{'':9s} in the workers: compile {sm['compile_s']:.1f} s, verify and log {sm['verify_s']:.1f} s "
                      f"(wall, summed over the scores)", flush=True)
    base = results.get("separate")
    for mode, wall in results.items():
        parts = []
        if base and mode != "separate":
            parts.append(f"{wall / base:.2f}x the time of separate processes")
        if mode != "jobs1" and "jobs1" in results and mode.startswith(("jobs", "dask")):
            parts.append(f"{results['jobs1'] / wall:.2f}x faster than --jobs 1 (the machine: {scaling:.2f}x)")
        if mode == "dask2" and "jobs2" in results:
            parts.append(f"{wall / results['jobs2']:.2f}x the time of the local pool's --jobs 2")
        if parts:
            print(f"{mode}: " + "; ".join(parts))


if __name__ == "__main__":
    main()
