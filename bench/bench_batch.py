"""`cellocc batch` against one `cellocc` + `cellocc verify` process pair per score: scores per minute.

    .venv/bin/python bench/bench_batch.py [N_SCORES] [MODES]

N_SCORES short shipped scores (Twinkle, the conductor étude, Lightly Row, Long, Long Ago, in
turn; default 8) are run
  separate   one `cellocc SCORE -o` and one `cellocc verify --report` process per score, in series
             (what a corpus costs without batch; it writes no log);
  jobs1      `cellocc batch --jobs 1` (script, reports and the replay log per score);
  jobs2      `cellocc batch --jobs 2`;
  dask2      `cellocc batch --backend dask --jobs 2` (a LocalCluster; only with the dask extra);
  jobs2start the local pool's start-up alone: 2 workers started and warmed (task.warm_up), stopped;
  dask2start the LocalCluster's: started, its 2 workers warmed, closed (as `run_dask` does, no score).
MODES picks some (comma-separated) and may repeat them: others share this machine's two cores,
so a ratio is taken between neighbouring runs of one bench run (`jobs1,jobs2,jobs1,jobs2`
interleaves them), each pair with its load average. Every batch starts from an empty dataset.
Before each mode, the machine's own scaling at that moment: the calibration loop of
bench_compile.py alone, then in two processes at once (2 x alone / both at once: 2.0 on two free
cores); --jobs 2 cannot scale better than that, so it is printed beside it. The CPU time of all
the mode's processes is printed beside its wall time, and their mean number of busy cores
(wall-time scaling on a shared machine says little; CPU time says what the work costs).
On this machine the kernel shares the CPU between sessions, not processes
(/proc/sys/kernel/sched_autogroup_enabled = 1): while other sessions keep both cores busy, this
bench's session gets its share however many workers it runs, so --jobs 2 cannot beat --jobs 1
then (the machine's "two at once" figure shows that cap). Figures, not assertions.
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


def run(cmd: list[str]) -> str:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode not in (0,):
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr}")
    return p.stdout


def separate(paths: list[Path], work: Path) -> None:
    for p in paths:
        script = work / f"{p.parent.name}.script"
        run([*CELLOCC, str(p), "-o", str(script), "-q"])
        run([*CELLOCC, "verify", str(script), "--report", str(work / f"{p.parent.name}.json"), "-q"])


def batch(folder: Path, work: Path, *options: str) -> None:
    run([*CELLOCC, "batch", str(folder), "-o", str(work / "dataset"), "-q", *options])


def start_up_s(backend: str, jobs: int) -> float:
    """In this (fresh) process: seconds to start `jobs` workers of the backend and warm them up, then
    stop them, without a score (what `cellocc batch` pays before its first task and after its last)."""
    from compiler.batch import backends, task

    t0 = time.perf_counter()
    if backend == "dask":
        client, cluster = backends.dask_client(jobs, None)
        backends.warm_dask_workers(client, None)
        client.close()
        cluster.close()
    else:
        pool = backends._Pool(jobs, None)
        hold_s = 0.5  # each worker holds a task this long, so that every worker starts (and warms up)
        for _ in range(jobs):
            pool.pool.submit(time.sleep, hold_s)
        pool.close()
        t0 += hold_s
    return time.perf_counter() - t0


START_MODES = {"jobs2start": "local", "dask2start": "dask"}


def main() -> None:
    if sys.argv[1:2] == ["--start"]:  # the child of a *start mode
        print(start_up_s(sys.argv[2], int(sys.argv[3])))
        return
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    modes = sys.argv[2].split(",") if len(sys.argv) > 2 else list(MODES)
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        if any(m.startswith("dask") for m in modes):
            print("dask modes: skipped, the dask extra is not installed (pip install 'cellocc[dask]')")
            modes = [m for m in modes if not m.startswith("dask")]
    for mode in modes:
        if mode not in MODES and mode not in START_MODES:
            raise SystemExit(f"unknown mode {mode!r}; modes: {', '.join((*MODES, *START_MODES))}")
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "corpus"
        paths = corpus(folder, n)
        for i, mode in enumerate(modes):
            work = Path(tmp) / f"{i}-{mode}"
            work.mkdir()
            alone, scaling = machine_scaling()
            load0 = os.getloadavg()[0]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            inner = None
            if mode == "separate":
                separate(paths, work)
            elif mode in START_MODES:
                inner = float(run([sys.executable, str(Path(__file__).resolve()), "--start", START_MODES[mode], "2"]))
            elif mode == "jobs1":
                batch(folder, work, "--jobs", "1")
            elif mode == "jobs2":
                batch(folder, work, "--jobs", "2")
            elif mode == "dask2":
                batch(folder, work, "--backend", "dask", "--jobs", "2")
            wall = time.perf_counter() - t0 if inner is None else inner
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            load = (load0 + os.getloadavg()[0]) / 2
            runs.append({"mode": mode, "wall": wall, "cpu": cpu, "load": load, "scaling": scaling})
            what = "start-up" if mode in START_MODES else f"{n} scores"
            rate = "" if mode in START_MODES else f" = {n / wall * 60:6.1f} scores/min"
            print(f"{i:2d} {mode:10s} {what} in {wall:6.1f} s{rate}, CPU {cpu:6.1f} s = {cpu / wall:.2f} cores "
                  f"(load average {load:.1f}; "
                  f"calibration {alone:.2f} s, two at once {scaling:.2f}x)", flush=True)
            summary = work / "dataset" / "summary.json"
            if summary.is_file():  # the workers' own wall time per phase (busy machine: CPU is below it)
                sm = json.loads(summary.read_text())
                print(f"{'':13s} in the workers: compile {sm['compile_s']:.1f} s, verify and log {sm['verify_s']:.1f} s "
                      f"(wall, summed over the scores)", flush=True)
    report(runs)


def _nearest(runs: list[dict], i: int, mode: str) -> dict | None:
    """The run of `mode` nearest to run i (the earlier one on a tie): its neighbour in time."""
    others = [j for j, r in enumerate(runs) if r["mode"] == mode and j != i]
    return runs[min(others, key=lambda j: (abs(j - i), j))] if others else None


def report(runs: list[dict]) -> None:
    def pairs(mode: str, against: str, ratio) -> None:
        got = []
        for i, r in enumerate(runs):
            if r["mode"] == mode and (o := _nearest(runs, i, against)) is not None:
                x = ratio(r, o)
                got.append(x)
                print(f"  {mode} run {i} / {against} next to it: {x:.2f}x (load {r['load']:.1f} and {o['load']:.1f}; "
                      f"the machine two at once {r['scaling']:.2f}x)")
        if len(got) > 1:
            print(f"  median {sorted(got)[len(got) // 2]:.2f}x, best {max(got) if mode == 'jobs2' else min(got):.2f}x")

    have = {r["mode"] for r in runs}
    if {"separate"} & have and have & {"jobs1", "jobs2", "dask2"}:
        print("time against separate processes:")
        for m in ("jobs1", "jobs2", "dask2"):
            if m in have:
                pairs(m, "separate", lambda r, o: r["wall"] / o["wall"])
    if {"jobs1", "jobs2"} <= have:
        print("scaling 1 -> 2 jobs (jobs1 wall / jobs2 wall; goal 1.7x):")
        pairs("jobs2", "jobs1", lambda r, o: o["wall"] / r["wall"])
    if {"dask2", "jobs2"} <= have:
        print("Dask LocalCluster / local pool, both with start-up (wall; goal 1.15x):")
        pairs("dask2", "jobs2", lambda r, o: r["wall"] / o["wall"])
        print("  CPU: " + ", ".join(f"{r['mode']} {r['cpu']:.1f} s" for r in runs if r["mode"] in ("dask2", "jobs2")))
    starts = {m: [r["wall"] for r in runs if r["mode"] == m] for m in START_MODES}
    if all(starts.values()) and {"dask2", "jobs2"} <= have:
        s_local, s_dask = (sorted(v)[len(v) // 2] for v in starts.values())
        print(f"Dask / local without start-up (median start-up: local {s_local:.1f} s, Dask {s_dask:.1f} s):")
        pairs("dask2", "jobs2", lambda r, o: (r["wall"] - s_dask) / (o["wall"] - s_local))


if __name__ == "__main__":
    main()
