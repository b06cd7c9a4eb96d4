"""One score's work in a batch worker: compile, verify (replaying into the run log), write its folder.

`run_task` is the one task function every backend runs. It never raises for a score: whatever
goes wrong (bad input, a refusal, a verify failure, the timeout, the memory cap, a bug) becomes
the score's manifest line. Its outputs are written into a temporary folder under
DATASET/.tmp and renamed into place, so DATASET/<name>/ is whole or absent:

    <name>.script   the program, byte for byte what `cellocc SCORE -o` writes
    compile.json    the compile report (`--report`)
    verify.json     verify's report (`cellocc verify --report`)
    log.csv         the replay in the run log's schema (compiler.batch.replay_log)
    result.json     the score's manifest line
A score that fails before it has a program keeps only result.json. The heavy modules and the
verifier (its MuJoCo scene) are built once per worker process, not once per score.
"""
from __future__ import annotations

import ctypes
import enum
import json
import os
import resource
import shutil
import threading
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from compiler import __version__
from compiler.errors import CelloccError, sanitise_line

TMP_DIR = ".tmp"
RESULT_FILE = "result.json"
COMPILE_REPORT, VERIFY_REPORT, LOG_FILE, AUDIO_FILE = "compile.json", "verify.json", "log.csv", "audio.wav"


class Status(enum.StrEnum):
    """A score's outcome, as the manifest spells it."""

    OK = "ok"
    LATE = "late"  # compiled and verified; notes start late (the compile proposes a tempo)
    VERIFY_FAILED = "verify-failed"
    ERROR = "error"


class ErrorKind(enum.StrEnum):
    """Why a score is `error`. INPUT and UNSUPPORTED say the same on every run (a resume skips
    them); the others may not (a resume tries again)."""

    INPUT = "input"
    UNSUPPORTED = "unsupported"
    TIMEOUT = "timeout"
    MEMORY = "memory"
    CRASH = "crash"
    INTERNAL = "internal"

    @property
    def final(self) -> bool:
        return self in (ErrorKind.INPUT, ErrorKind.UNSUPPORTED)


@dataclass(frozen=True, slots=True)
class TaskSpec:
    """Everything a worker needs for one score (picklable: it travels to Dask and Ray workers)."""

    path: str
    name: str
    sha256: str
    dataset: str
    options_key: str
    compile_options: dict[str, Any]  # compiler.driver.CompileOptions fields
    timeout_s: float | None = None
    memory_mb: int | None = None
    readable: bool = True  # False: a format no frontend of this cellocc reads
    meta: dict[str, Any] = field(default_factory=dict)  # bowings path, for the manifest
    listen: bool = False  # render the replay to AUDIO_FILE (cellocc listen)


class ScoreTimeout(BaseException):
    """Raised in the task's thread at its deadline. A BaseException, so that no `except Exception`
    on the way (the compiler's, verify's) takes it for an error of the score."""


class _Deadline:
    """Raises ScoreTimeout in the calling thread after `timeout_s` (any thread: Dask runs tasks in
    worker threads, where no signal can reach them). The exception arrives at the next bytecode
    boundary, so a long call into C finishes first; disarming under the lock cancels one that has
    been set but not yet raised."""

    def __init__(self, timeout_s: float | None):
        self.timeout_s = timeout_s
        self._tid = threading.get_ident()
        self._lock = threading.Lock()
        self._armed = False
        self._fired = False
        self._timer: threading.Timer | None = None

    def __enter__(self) -> "_Deadline":
        if self.timeout_s is not None:
            self._armed = True
            self._timer = threading.Timer(self.timeout_s, self._fire)
            self._timer.daemon = True
            self._timer.start()
        return self

    def _fire(self) -> None:
        with self._lock:
            if self._armed:
                self._fired = True
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._tid), ctypes.py_object(ScoreTimeout))

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            self._armed = False
            if self._timer is not None:
                self._timer.cancel()
            if self._fired:  # set but perhaps not raised yet: clear it
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._tid), None)


class _MemoryCap:
    """The process's address space capped at `memory_mb` while the task runs (RLIMIT_AS: an
    allocation beyond it is a MemoryError in Python, not the kernel's OOM killer)."""

    def __init__(self, memory_mb: int | None):
        self.memory_mb = memory_mb
        self._old: tuple[int, int] | None = None

    def __enter__(self) -> "_MemoryCap":
        if self.memory_mb is not None:
            self._old = resource.getrlimit(resource.RLIMIT_AS)
            cap = self.memory_mb << 20
            hard = self._old[1]
            resource.setrlimit(resource.RLIMIT_AS, (cap if hard == resource.RLIM_INFINITY else min(cap, hard), hard))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            resource.setrlimit(resource.RLIMIT_AS, self._old)


# -- per worker process: built once, kept for every score -------------------------------------
_VERIFIERS: dict[tuple[str, str], Any] = {}


def warm_up(target: str | None = None) -> None:
    """Import what a compile and a verify need and build the rig's verifier (the local pool's worker
    initializer calls it, so that neither counts against a score's --timeout-s), then freeze what
    exists: the ~65,000 objects of the imports and the scene leave the collector's generations, so
    its full collections during a score walk only that score's objects (measured: 32 ms of CPU a
    full collection before, ~0 after; a score triggers 0-2, so about 1-3 % of a short score's task)."""
    import gc

    import compiler.driver  # noqa: F401

    _verifier(target)
    gc.collect()
    gc.freeze()


def _verifier(target: str | None):
    from compiler.resources import default_target
    from compiler.rig import load_rig
    from compiler.sim.verify import Verifier

    rig = load_rig(target or default_target())
    key = (rig.path, rig.sha256)
    if key not in _VERIFIERS:
        _VERIFIERS.clear()  # one rig at a time: a scene is some MB
        _VERIFIERS[key] = Verifier(rig.raw, rig.path)
    return _VERIFIERS[key]


# -- the task ----------------------------------------------------------------------------------
def run_task(spec: TaskSpec) -> dict[str, Any]:
    """Compile, verify and log one score into DATASET/<name>/; return its manifest line."""
    line = blank_line(spec)
    tmp = Path(spec.dataset) / TMP_DIR / f"{spec.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir(parents=True)
        if not spec.readable:
            set_error(line, ErrorKind.UNSUPPORTED, f"{Path(spec.path).suffix or 'this'} files are not read by this "
                   f"cellocc (no frontend for them): convert the score to MIDI")
        else:
            try:
                with _MemoryCap(spec.memory_mb), _Deadline(spec.timeout_s):
                    _work(spec, tmp, line)
            except ScoreTimeout:
                _VERIFIERS.clear()  # the scene was perhaps cut off mid-replay: the next score builds its own
                set_error(line, ErrorKind.TIMEOUT, f"timed out after {spec.timeout_s:g} s (--timeout-s)")
            except MemoryError:  # outside the compile and verify: writing their outputs
                set_error(line, ErrorKind.MEMORY, _out_of_memory(spec))
        if line["status"] == Status.ERROR:
            _clear(tmp)  # an error keeps its line only: no program, or none that verify could judge
        (tmp / RESULT_FILE).write_text(json.dumps(line, sort_keys=True) + "\n")
        _publish(tmp, Path(spec.dataset) / spec.name)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        set_error(line, ErrorKind.INTERNAL, f"cannot write the score's outputs: {type(exc).__name__}: {sanitise_line(exc)}")
    return line


def blank_line(spec: TaskSpec) -> dict[str, Any]:
    return {
        "path": spec.path, "name": spec.name, "sha256": spec.sha256, "status": Status.ERROR, "error": None,
        "error_kind": None, "notes": None, "duration_s": None, "program_duration_s": None, "late_notes": None,
        "proposed_tempo_scale": None, "min_sounding_fraction": None, "verify_failures": None,
        "compile_s": None, "verify_s": None, "cellocc_version": __version__, "options_key": spec.options_key,
        **spec.meta,
    }


def set_error(line: dict[str, Any], kind: str, message: str) -> None:
    line.update(status=Status.ERROR, error_kind=kind, error=message)


def _clear(tmp: Path) -> None:
    for p in tmp.iterdir():
        p.unlink()


def _work(spec: TaskSpec, tmp: Path, line: dict[str, Any]) -> None:
    from compiler.driver import CompileOptions, compile_score
    from compiler.batch.replay_log import ReplayLog, contact_wrench

    t0 = time.perf_counter()
    try:
        result = compile_score(spec.path, CompileOptions(**spec.compile_options))
    except CelloccError as exc:
        line["compile_s"] = round(time.perf_counter() - t0, 3)
        return set_error(line, ErrorKind.INPUT, exc.one_line())
    except Exception as exc:
        return set_error(line, *_failure(exc, spec))
    line["compile_s"] = round(time.perf_counter() - t0, 3)
    r = result.report
    late = r["late_notes"]
    line.update(notes=r["notes"], duration_s=r["score"]["duration_s"], program_duration_s=r["program_duration_s"],
                late_notes=late, proposed_tempo_scale=r["max_tempo_scale"] if late else None)
    script_name = f"{spec.name}.script"
    (tmp / script_name).write_text(result.script)
    (tmp / COMPILE_REPORT).write_text(json.dumps(r, indent=2) + "\n")

    t0 = time.perf_counter()
    try:
        verifier = _verifier(spec.compile_options.get("target"))
        header = verifier.header(result.script, script_name)
        with open(tmp / LOG_FILE, "w", newline="") as stream:
            period_s = verifier.rig.limits.control_period_s
            log = ReplayLog(header, period_s, stream, verifier.model, contact_wrench(verifier.rig, period_s))
            verified = verifier.verify(result.script, script_name, [log])
    except CelloccError as exc:
        line["verify_s"] = round(time.perf_counter() - t0, 3)
        return set_error(line, ErrorKind.INPUT, f"verify: {exc.one_line()}")
    except Exception as exc:
        kind, message = _failure(exc, spec)
        return set_error(line, kind, f"verify: {message}")
    line["verify_s"] = round(time.perf_counter() - t0, 3)
    v = verified.report
    (tmp / VERIFY_REPORT).write_text(json.dumps(v, indent=2) + "\n")
    # min_sounding_fraction: verify's measured figure, once verify reports it (issue 11)
    line.update(min_sounding_fraction=v.get("min_sounding_fraction"), verify_failures=v.get("failures") or None)
    if not verified.ok:
        first = verified.failures[0].line(script_name) if verified.failures else "verify failed"
        line.update(status=Status.VERIFY_FAILED, error=sanitise_line(first, 2000))
    else:
        line["status"] = Status.LATE if late else Status.OK
    if spec.listen:
        _listen(spec, result.script, script_name, tmp, line)


def _listen(spec: TaskSpec, script: str, script_name: str, tmp: Path, line: dict[str, Any]) -> None:
    """The replay rendered as `cellocc listen` renders it, into tmp/AUDIO_FILE, with its figures in the line."""
    from compiler.listen.commands import wav_bytes
    from compiler.listen.render import Instrument, listen
    from compiler.listen.synth import SAMPLE_RATE_HZ

    t0 = time.perf_counter()
    rig = _verifier(spec.compile_options.get("target")).rig
    try:
        heard = listen(script, script_name, Instrument.from_rig_dict(rig.raw, rig.path))
    except CelloccError as exc:
        return set_error(line, ErrorKind.INPUT, f"listen: {exc.one_line()}")
    (tmp / AUDIO_FILE).write_bytes(wav_bytes(heard.pcm16, SAMPLE_RATE_HZ))
    r = heard.report
    line.update(listen_s=round(time.perf_counter() - t0, 3), notes_heard=r["notes_heard"],
                max_pitch_error=r["max_pitch_error"])


def _failure(exc: Exception, spec: TaskSpec) -> tuple[str, str]:
    """(kind, message) of an unexpected exception. Under --memory-mb, a C extension that cannot
    allocate does not always raise MemoryError (numpy does; others fail with a SystemError), so
    there any exception counts as out of memory, with what it was."""
    if os.environ.get("CELLOCC_DEBUG") == "1":
        traceback.print_exc()
    what = f"{type(exc).__name__}: {sanitise_line(exc)}".rstrip(": ")
    if isinstance(exc, MemoryError) or spec.memory_mb is not None:
        return ErrorKind.MEMORY, _out_of_memory(spec) + ("" if isinstance(exc, MemoryError) else f" ({what})")
    return ErrorKind.INTERNAL, f"internal error: {what} (a bug in cellocc, please report it)"


def _out_of_memory(spec: TaskSpec) -> str:
    if spec.memory_mb is None:
        return "out of memory"
    return f"out of memory: the worker's address space is capped at {spec.memory_mb} MB (--memory-mb)"


def _publish(tmp: Path, final: Path) -> None:
    """Move tmp into place as final, replacing an older folder of that name; a reader sees the old
    folder or the new one (between the two renames, none)."""
    old = None
    if final.exists():
        old = tmp.parent / f"{tmp.name}.old"
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
