"""Where the scores run: a local process pool, a Dask cluster or a Ray cluster, each calling
`compiler.batch.task.run_task` on every TaskSpec and handing each manifest line to `on_line`.

A worker process imports the compiler once and compiles many scores. Dask and Ray are optional
extras, imported only when chosen. Each backend raises KeyboardInterrupt after stopping its
workers (a task cut off leaves only a temporary folder, which the runner removes).
"""
from __future__ import annotations

import os
import signal
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from compiler.batch import task as task_module
from compiler.batch.task import ErrorKind, TaskSpec, run_task
from compiler.errors import CelloccError, sanitise_line

BACKENDS = ("local", "dask", "ray")
OnLine = Callable[[dict[str, Any]], None]
# The parent stops a local worker whose task runs this long past its --timeout-s (the task's own
# deadline did not fire: stuck in one call into C).
HARD_TIMEOUT_FACTOR, HARD_TIMEOUT_GRACE_S = 2.0, 30.0
_POLL_S = 0.5


def missing_extra(extra: str, module: str) -> CelloccError:
    return CelloccError(f"--backend {extra} needs {module}, which is not installed: pip install 'cellocc[{extra}]'")


def check_available(backend: str) -> None:
    """CelloccError naming the pip command unless the backend's extra is installed."""
    if backend not in BACKENDS:
        raise CelloccError(f"--backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if backend == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise missing_extra("dask", "dask.distributed") from None
    elif backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise missing_extra("ray", "ray") from None


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def crash_line(spec: TaskSpec, why: str) -> dict[str, Any]:
    line = task_module.blank_line(spec)
    task_module.set_error(line, ErrorKind.CRASH, sanitise_line(why, 2000))
    return line


# -- local: concurrent.futures ----------------------------------------------------------------
def _init_worker(target: str | None) -> None:
    # A Ctrl-C at the terminal reaches the whole process group: the parent decides, the workers
    # carry on until it stops them.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    task_module.warm_up(target)


def _hard_timeout_s(spec: TaskSpec) -> float | None:
    return None if spec.timeout_s is None else spec.timeout_s * HARD_TIMEOUT_FACTOR + HARD_TIMEOUT_GRACE_S


class _Pool:
    """A ProcessPoolExecutor that is never given more tasks than workers, so that when a worker
    dies the tasks then running are exactly the ones that may have killed it."""

    def __init__(self, jobs: int, target: str | None):
        from concurrent.futures import ProcessPoolExecutor

        self.jobs = jobs
        self.pool = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(target,))
        self.running: dict[Any, tuple[TaskSpec, float]] = {}

    def submit(self, spec: TaskSpec) -> None:
        self.running[self.pool.submit(run_task, spec)] = (spec, time.monotonic())

    def exit_codes(self) -> list[int | None]:
        return [p.exitcode for p in getattr(self.pool, "_processes", {}).values()]

    def kill(self) -> None:
        # concurrent.futures has no public way to stop a running task: its workers are ended here.
        for p in list(getattr(self.pool, "_processes", {}).values()):
            if p.is_alive():
                p.kill()
        self.close()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


def _died(codes: list[int | None]) -> str:
    sigs = sorted({-c for c in codes if c is not None and c < 0})
    if sigs:
        names = ", ".join(signal.Signals(s).name if s in signal.Signals._value2member_map_ else str(s) for s in sigs)
        return f"the worker process died ({names}: out of memory or killed)"
    return "the worker process died"


def run_local(specs: list[TaskSpec], jobs: int, on_line: OnLine) -> None:
    """Runs specs on `jobs` worker processes. Where a worker dies, every task it may have been
    running is tried once more alone, and a task that kills its lone worker is recorded as a crash."""
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    queue = deque(specs)
    target = specs[0].compile_options.get("target") if specs else None
    suspects: list[TaskSpec] = []
    while queue or suspects:
        if suspects:
            spec = suspects.pop(0)
            pool, solo = _Pool(1, target), True
            queue_here: deque[TaskSpec] = deque([spec])
        else:
            pool, solo = _Pool(max(1, min(jobs, len(queue))), target), False  # no idle worker warms up
            queue_here = queue
        broken = False
        try:
            while (queue_here or pool.running) and not broken:
                while queue_here and len(pool.running) < pool.jobs:
                    pool.submit(queue_here.popleft())
                done, _ = wait(list(pool.running), timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        line = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    del pool.running[f]
                    on_line(line)
                now = time.monotonic()
                for spec, t in pool.running.values():
                    hard = _hard_timeout_s(spec)
                    if hard is not None and now - t > hard:
                        broken = True  # stuck where its own deadline cannot reach it
            if broken:
                codes = pool.exit_codes()
                stranded = [spec for spec, _t in pool.running.values()]
                pool.kill()
                if solo:
                    why = _died(codes)
                    hard = _hard_timeout_s(stranded[0])
                    if not any(c is not None and c != 0 for c in codes) and hard is not None:
                        why = f"stopped after {hard:g} s: the task's own --timeout-s did not take effect"
                    on_line(crash_line(stranded[0], why))
                else:
                    suspects += stranded
            else:
                pool.close()
        except BaseException:
            pool.kill()
            raise


# -- Dask --------------------------------------------------------------------------------------
def run_dask(specs: list[TaskSpec], jobs: int, on_line: OnLine, address: str | None) -> None:
    """A dask.distributed Client: on the scheduler at `address`, else on a LocalCluster of `jobs`
    single-threaded worker processes (--memory-mb then caps each whole worker process while it
    runs a score, Dask's own threads in it too)."""
    from dask.distributed import as_completed

    if not specs:  # all resumed: no cluster to start
        return
    client, cluster = dask_client(min(jobs, len(specs)), address)  # no idle worker warms up
    futures: dict[Any, TaskSpec] = {}
    try:
        warm_dask_workers(client, specs[0].compile_options.get("target"))
        futures = {client.submit(run_task, s, pure=False, key=f"cellocc-{i}-{s.name}"): s for i, s in enumerate(specs)}
        for f in as_completed(futures):
            try:
                on_line(f.result())
            except Exception as exc:  # KilledWorker and the like: the task's own errors are lines
                on_line(crash_line(futures[f], f"the Dask worker failed: {type(exc).__name__}: {exc}"))
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def dask_client(jobs: int, address: str | None):
    """(Client, its LocalCluster or None): on the scheduler at `address`, else on a LocalCluster."""
    import logging

    import dask
    from dask.distributed import Client, LocalCluster

    if address is not None:
        try:
            return Client(address, timeout="30s"), None
        except OSError as exc:
            raise CelloccError(f"--address {address}: cannot reach the Dask scheduler: {sanitise_line(exc)}") from None
    with dask.config.set({"distributed.nanny.pre-spawn-environ": _local_worker_environ(), **LOCAL_CLUSTER_CONFIG}):
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


# A LocalCluster's workers run one long task at a time, and the event loops beside it wake less:
# the statistical profiler (a thread walking the task's stack every 10 ms), the event-loop health
# tick (every 20 ms), the system and memory monitors (500 and 100 ms; the nanny still stops a
# worker over its memory limit). Measured on 8 short scores, 2 workers (load 9-10): the workers'
# CPU outside the tasks 1.9 s -> 0.3 s, the client's (scheduler and nannies) 2.0 -> 0.9 s; the
# tasks' own CPU unchanged (10.5-10.9 s). The workers are spawned, as Dask's default: forked
# from a forkserver (which imports Dask's preload, pandas too, first) they started no faster at
# load 14 (23 s against 10 s once, 1.5-2.6 s against 3.7-5.8 s another time) and their tasks took
# more CPU (11.8 against 10.9 s for 8 scores). A cluster at --address keeps its own configuration.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def _local_worker_environ() -> dict[str, Any]:
    """Dask's environment for the workers its nannies spawn, without MALLOC_TRIM_THRESHOLD_: without
    the key the nanny sets nothing, so a worker inherits its parent's environment and mallocs as the
    local pool's workers do (or as the user's own MALLOC_* say). Dask's 65536 (against unmanaged
    memory) also fixes glibc's mmap threshold, so every numpy array above 128 KiB is mapped and
    unmapped again, page faults and all. Measured with the variable against without: the local
    pool's tasks 5.5x the minor page faults and 1.30x the CPU (`bench_batch.py 4 jobs2+trim`, load
    6.5-9.2); Twinkle's and the conductor étude's tasks in one process 3-5x and +12-24 %. A score's
    memory is a few hundred MB."""
    import dask

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return env


def warm_dask_workers(client, target: str | None) -> None:
    """task.warm_up on every worker at once, as the local pool's initializer (imports, the rig's scene,
    the collector frozen), before any task: else each worker's first score pays it. A worker that
    cannot warm up (another rig path on a cluster node) says so in its scores' lines instead."""
    try:
        client.run(task_module.warm_up, target)
    except Exception:  # the tasks report what is wrong, score by score
        pass


# -- Ray ---------------------------------------------------------------------------------------
def run_ray(specs: list[TaskSpec], jobs: int, on_line: OnLine, address: str | None) -> None:
    """ray.init(address=...) (a local Ray with `jobs` CPUs when no address); one task per score."""
    import logging

    import ray

    quiet = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address is None:
        ray.init(num_cpus=jobs, include_dashboard=False, **quiet)
    else:
        try:
            ray.init(address=address, **quiet)
        except (ConnectionError, RuntimeError) as exc:
            raise CelloccError(f"--address {address}: cannot reach the Ray cluster: {sanitise_line(exc)}") from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        refs = {remote.remote(s): s for s in specs}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    try:
                        on_line(ray.get(r))
                    except Exception as exc:  # the worker died: the task's own errors are lines
                        on_line(crash_line(refs[r], f"the Ray worker failed: {type(exc).__name__}: {exc}"))
        except BaseException:
            for r in pending:
                ray.cancel(r, force=True)
            raise
    finally:
        ray.shutdown()
