"""`cellocc batch` against one `cellocc` + `cellocc verify` process pair per score, and its backends.

    .venv/bin/python bench/bench_batch.py [N_SCORES] [MODES]
    .venv/bin/python bench/bench_batch.py 40 jobs2,dask2,jobs2,dask2   # the Dask goal: run it on a quiet machine
    .venv/bin/python bench/bench_batch.py 40 jobs1+dask1               # the tasks' cost per backend, under any load

N_SCORES short shipped scores (Twinkle, the conductor étude, Lightly Row, Long, Long Ago, in
turn; default 8) are run
  separate   one `cellocc SCORE -o` and one `cellocc verify --report` process per score, in series
             (what a corpus costs without batch; it writes no log);
  jobs1      `cellocc batch --jobs 1` (script, reports and the replay log per score);
  jobs2      `cellocc batch --jobs 2`;
  dask2      `cellocc batch --backend dask --jobs 2` (a LocalCluster; only with the dask extra);
  jobs1+dask1  `--jobs 1` and `--backend dask --jobs 1` at the same time, each on its own dataset:
             both see the same load, so their tasks' CPU and page faults compare even on a busy
             machine (their wall times are not the goal's: each has one worker);
  jobs2start the local pool's start-up alone: 2 workers started and warmed (task.warm_up), stopped;
  dask2start the LocalCluster's: started, its 2 workers warmed, closed (as `run_dask` does, no score).
A batch mode followed by `+trim` (`jobs2+trim`) runs with MALLOC_TRIM_THRESHOLD_=65536 in its
environment, what Dask's nannies would give their workers (`distributed.nanny.pre-spawn-environ`;
`backends.dask_client` leaves it out): glibc then unmaps large freed blocks at once, and the
tasks' page faults and CPU show what that costs.
MODES picks some (comma-separated) and may repeat them: others share this machine's two cores,
so a ratio is taken between neighbouring runs of one bench run (`jobs1,jobs2,jobs1,jobs2`
interleaves them), each pair with its load average. Every batch starts from an empty dataset.
Before each mode, the machine's own scaling at that moment: the calibration loop of
bench_compile.py alone, then in two processes at once (2 x alone / both at once: 2.0 on two free
cores); --jobs 2 cannot scale better than that, so it is printed beside it. The CPU time of all
the mode's processes is printed beside its wall time, and their mean number of busy cores
(wall-time scaling on a shared machine says little; CPU time says what the work costs).
Each batch runs `cellocc batch` with its task function wrapped (`timed_task`: the same
`run_task`, its figures added to the manifest lines of this bench's datasets only), so that each
mode also prints, per score: the task's CPU (process CPU while it ran: the task's thread and the
worker's other threads) and minor page faults (the worker process's, while it ran), and how the
wall time splits: until the first task starts (start-up), the tasks' waiting (wall - CPU: another
process held the core), the workers' idle time between tasks, and after the last task (shut-down).
The workers' and the parent's CPU outside the tasks is printed too (start-up, warm-up, and for
Dask its scheduler, nannies, heartbeats and monitors).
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

ROOT = Path(__file__).resolve().parents[1]
SHORT = ("twinkle", "conductor", "lightly_row", "long_long_ago")
CELLOCC = [sys.executable, "-c", "import sys; from compiler.cli import main; sys.exit(main(sys.argv[1:]))"]
# `cellocc batch` with its task function wrapped (batch_child); the bench folder on sys.path, so
# that Dask's spawned workers import `bench_batch.timed_task` as the parent does
BATCH = [sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); import bench_batch; "
         "sys.exit(bench_batch.batch_child(sys.argv[2:]))", str(Path(__file__).resolve().parent)]
BATCH_MODES = {"jobs1": ("--jobs", "1"), "jobs2": ("--jobs", "2"), "dask2": ("--backend", "dask", "--jobs", "2"),
               "dask1": ("--backend", "dask", "--jobs", "1")}
MODES = ("separate", "jobs1", "jobs2", "dask2")
PAIRED = {"jobs1+dask1": ("jobs1", "dask1")}  # run at the same time
TRIM = "+trim"
TRIM_ENV = {"MALLOC_TRIM_THRESHOLD_": "65536"}  # Dask's distributed.nanny.pre-spawn-environ value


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
    from bench_compile import calibration_s  # here: it imports the compiler, which a batch's parent does not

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


def timed_task(spec):
    """compiler.batch.task.run_task, with this bench's figures added to the manifest line it returns
    (its result.json is written inside run_task, without them)."""
    from compiler.batch.task import run_task

    r0, start, thread0 = resource.getrusage(resource.RUSAGE_SELF), time.time(), time.thread_time()
    line = run_task(spec)
    thread1, end, r1 = time.thread_time(), time.time(), resource.getrusage(resource.RUSAGE_SELF)
    line["bench"] = {"pid": os.getpid(), "start": start, "end": end, "thread_cpu_s": thread1 - thread0,
                     "cpu_s": _cpu_s(r1) - _cpu_s(r0), "minflt": r1.ru_minflt - r0.ru_minflt}
    return line


def _cpu_s(r) -> float:
    return r.ru_utime + r.ru_stime


def batch_child(argv: list[str]) -> int:
    """`cellocc batch ARGV` with timed_task as its task function; its last stdout line a JSON of the
    end time and the CPU of this (parent) process and of its workers."""
    from compiler.batch import backends
    from compiler.cli import main as cli

    backends.run_task = timed_task
    rc = cli(["batch", *argv])
    me, workers = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    print(json.dumps({"end": time.time(), "parent_cpu_s": _cpu_s(me), "workers_cpu_s": _cpu_s(workers)}))
    return rc


def start_batch(folder: Path, dataset: Path, mode: str) -> tuple[subprocess.Popen, float]:
    """(the batch's process, its launch time): `mode` is a BATCH_MODES key, perhaps with TRIM."""
    base = mode.removesuffix(TRIM)
    env = {**os.environ, **(TRIM_ENV if mode.endswith(TRIM) else {})}
    cmd = [*BATCH, str(folder), "-o", str(dataset), "-q", *BATCH_MODES[base]]
    launched = time.time()
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env), launched


def finish_batch(proc: subprocess.Popen, launched: float, dataset: Path) -> dict:
    """The batch's figures: wall time, CPU and where the time went (see the module's docstring)."""
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"batch failed ({proc.returncode}):\n{err}")
    child = json.loads(out.strip().splitlines()[-1])
    lines = [json.loads(x) for x in (dataset / "manifest.jsonl").read_text().splitlines()]
    tasks = [line["bench"] for line in lines]
    per_worker: dict[int, list[dict]] = {}
    for t in sorted(tasks, key=lambda t: t["start"]):
        per_worker.setdefault(t["pid"], []).append(t)
    idle = sum(b["start"] - a["end"] for ts in per_worker.values() for a, b in zip(ts, ts[1:]))
    first_starts, last_ends = [ts[0]["start"] for ts in per_worker.values()], [ts[-1]["end"] for ts in per_worker.values()]
    task_cpu = sum(t["cpu_s"] for t in tasks)
    return {"wall": child["end"] - launched, "n": len(tasks), "task_cpu": task_cpu,
            "thread_cpu": sum(t["thread_cpu_s"] for t in tasks), "minflt": sum(t["minflt"] for t in tasks),
            "waiting": sum(t["end"] - t["start"] - t["cpu_s"] for t in tasks), "idle": idle,
            # mean over the workers: their first task after the first one, their last before the last one
            "stagger": sum(first_starts) / len(first_starts) - min(first_starts),
            "tail": max(last_ends) - sum(last_ends) / len(last_ends),
            "first": min(t["start"] for t in tasks) - launched, "after": child["end"] - max(t["end"] for t in tasks),
            "parent_cpu": child["parent_cpu_s"], "outside": child["workers_cpu_s"] - task_cpu,
            "workers": len(per_worker)}


def print_tasks(b: dict, indent: str = " " * 13) -> None:
    n = b["n"]
    print(f"{indent}per score: task CPU {b['task_cpu'] / n:.2f} s (its thread {b['thread_cpu'] / n:.2f} s), "
          f"{b['minflt'] / n / 1000:.1f} k minor page faults; in all: tasks' CPU {b['task_cpu']:.1f} s, "
          f"waiting for a core {b['waiting']:.1f} s", flush=True)
    print(f"{indent}wall: first task after {b['first']:.1f} s; {b['workers']} worker(s) idle between tasks "
          f"{b['idle']:.1f} s, their first task {b['stagger']:.1f} s after the first one and their last "
          f"{b['tail']:.1f} s before the last one (means); the batch ends {b['after']:.1f} s after it; "
          f"CPU outside the tasks: "
          f"workers {b['outside']:.1f} s, parent {b['parent_cpu']:.1f} s", flush=True)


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
        if any("dask" in m for m in modes):
            print("dask modes: skipped, the dask extra is not installed (pip install 'cellocc[dask]')")
            modes = [m for m in modes if "dask" not in m]
    known = (*MODES, *START_MODES, *PAIRED)
    for mode in modes:
        if mode not in known and not (mode.endswith(TRIM) and mode.removesuffix(TRIM) in BATCH_MODES):
            raise SystemExit(f"unknown mode {mode!r}; modes: {', '.join(known)}, or a batch mode with {TRIM}")
    print(f"{n} scores; per mode: its wall and CPU time (all its processes), the load average and the "
          f"machine's own scaling beside it")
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
            inner, tasks = None, {}
            if mode == "separate":
                separate(paths, work)
            elif mode in START_MODES:
                inner = float(run([sys.executable, str(Path(__file__).resolve()), "--start", START_MODES[mode], "2"]))
            else:
                members = PAIRED.get(mode, (mode,))
                started = {m: start_batch(folder, work / m, m) for m in members}
                tasks = {m: finish_batch(*started[m], work / m) for m in members}
            wall = time.perf_counter() - t0 if inner is None else inner
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            load = (load0 + os.getloadavg()[0]) / 2
            machine = f"load average {load:.1f}; calibration {alone:.2f} s, two at once {scaling:.2f}x"
            if mode in PAIRED:
                print(f"{i:2d} {mode} at once ({machine}):", flush=True)
                for m, b in tasks.items():
                    runs.append({"mode": m, "wall": b["wall"], "load": load, "scaling": scaling, "tasks": b,
                                 "paired": i, "cpu": b["parent_cpu"] + b["outside"] + b["task_cpu"]})
                    print(f"   {m:10s} {n} scores in {b['wall']:6.1f} s, CPU {runs[-1]['cpu']:6.1f} s", flush=True)
                    print_tasks(b)
                continue
            b = tasks.get(mode)
            runs.append({"mode": mode, "wall": b["wall"] if b else wall, "cpu": cpu, "load": load, "scaling": scaling,
                         "tasks": b})
            wall = runs[-1]["wall"]
            what = "start-up" if mode in START_MODES else f"{n} scores"
            rate = "" if mode in START_MODES else f" = {n / wall * 60:6.1f} scores/min"
            print(f"{i:2d} {mode:10s} {what} in {wall:6.1f} s{rate}, CPU {cpu:6.1f} s = {cpu / wall:.2f} cores "
                  f"({machine})", flush=True)
            if b:
                print_tasks(b)
                sm = json.loads((work / mode / "summary.json").read_text())
                print(f"{'':13s}in the workers: compile {sm['compile_s']:.1f} s, verify and log {sm['verify_s']:.1f} s "
                      f"(wall, summed over the scores)", flush=True)
    report(runs)


def _nearest(runs: list[dict], i: int, mode: str) -> dict | None:
    """The run of `mode` nearest to run i (the earlier one on a tie): its neighbour in time. A
    paired mode's members are neighbours of each other only."""
    others = [j for j, r in enumerate(runs)
              if r["mode"] == mode and j != i and r.get("paired") == runs[i].get("paired")]
    return runs[min(others, key=lambda j: (abs(j - i), j))] if others else None


def _per_score(r: dict, o: dict) -> str:
    a, b = r["tasks"], o["tasks"]
    return (f"task CPU {a['task_cpu'] / a['n']:.2f} / {b['task_cpu'] / b['n']:.2f} s = "
            f"{a['task_cpu'] / b['task_cpu'] * b['n'] / a['n']:.2f}x, page faults "
            f"{a['minflt'] / a['n'] / 1000:.1f} / {b['minflt'] / b['n'] / 1000:.1f} k = "
            f"{a['minflt'] / max(b['minflt'], 1) * b['n'] / a['n']:.2f}x")


def _split(r: dict, o: dict) -> str:
    """Where r's extra wall time over o's goes; each is a term of wall = first + stagger + (tasks' CPU +
    waiting + idle) / workers + tail + after (see finish_batch)."""
    a, b = r["tasks"], o["tasks"]
    parts = {"first task": a["first"] - b["first"],
             "tasks' CPU": a["task_cpu"] / a["workers"] - b["task_cpu"] / b["workers"],
             "waiting": a["waiting"] / a["workers"] - b["waiting"] / b["workers"],
             "idle": a["idle"] / a["workers"] - b["idle"] / b["workers"],
             "workers starting apart": a["stagger"] - b["stagger"],
             "ending apart": a["tail"] - b["tail"],
             "shut-down": a["after"] - b["after"]}
    return (f"{r['wall'] - o['wall']:+.1f} s = " + ", ".join(f"{k} {v:+.1f}" for k, v in parts.items()))


def report(runs: list[dict]) -> None:
    def pairs(mode: str, against: str, ratio, paired: bool = False, detail=None) -> None:
        got = []
        for i, r in enumerate(runs):
            if r["mode"] != mode or ("paired" in r) != paired or (o := _nearest(runs, i, against)) is None:
                continue
            x = ratio(r, o)
            got.append(x)
            print(f"  {mode} run {i} / {against} {'beside' if paired else 'next to'} it: {x:.2f}x (load "
                  f"{r['load']:.1f} and {o['load']:.1f}; the machine two at once {r['scaling']:.2f}x)")
            if detail is not None and r["tasks"] and o["tasks"]:
                print(f"    {detail(r, o)}")
        if len(got) > 1:
            print(f"  median {sorted(got)[len(got) // 2]:.2f}x, best {max(got) if mode == 'jobs2' else min(got):.2f}x")

    have = {r["mode"] for r in runs if "paired" not in r}
    if {"separate"} & have and have & {"jobs1", "jobs2", "dask2"}:
        print("time against separate processes:")
        for m in ("jobs1", "jobs2", "dask2"):
            if m in have:
                pairs(m, "separate", lambda r, o: r["wall"] / o["wall"])
    if {"jobs1", "jobs2"} <= have:
        print("scaling 1 -> 2 jobs (jobs1 wall / jobs2 wall; goal 1.7x):")
        pairs("jobs2", "jobs1", lambda r, o: o["wall"] / r["wall"])
    if {"dask2", "jobs2"} <= have:
        print("Dask LocalCluster / local pool, both with start-up (wall; goal 1.15x); then the tasks per score "
              "(Dask / local) and where Dask's extra wall time goes:")
        pairs("dask2", "jobs2", lambda r, o: r["wall"] / o["wall"],
              detail=lambda r, o: f"{_per_score(r, o)}\n    {_split(r, o)}")
        print("  CPU: " + ", ".join(f"{r['mode']} {r['cpu']:.1f} s" for r in runs
                                    if r["mode"] in ("dask2", "jobs2") and "paired" not in r))
    if any(r["mode"] == "dask1" and "paired" in r for r in runs):
        print("the tasks of dask1 / jobs1 running at the same time (one worker each, the same load):")
        pairs("dask1", "jobs1", lambda r, o: r["tasks"]["task_cpu"] / o["tasks"]["task_cpu"], paired=True,
              detail=_per_score)
    for m in sorted(m for m in have if m.endswith(TRIM)):
        print(f"{m} / {m.removesuffix(TRIM)}, task CPU (MALLOC_TRIM_THRESHOLD_=65536 against the default):")
        pairs(m, m.removesuffix(TRIM), lambda r, o: r["tasks"]["task_cpu"] / o["tasks"]["task_cpu"],
              detail=_per_score)
    starts = {m: [r["wall"] for r in runs if r["mode"] == m] for m in START_MODES}
    if all(starts.values()) and {"dask2", "jobs2"} <= have:
        s_local, s_dask = (sorted(v)[len(v) // 2] for v in starts.values())
        print(f"Dask / local without start-up (median start-up: local {s_local:.1f} s, Dask {s_dask:.1f} s):")
        pairs("dask2", "jobs2", lambda r, o: (r["wall"] - s_dask) / (o["wall"] - s_local))


if __name__ == "__main__":
    main()
