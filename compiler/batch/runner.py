"""A batch from inputs to dataset: resume, dispatch, manifest, summary, progress, Parquet.

DATASET/manifest.jsonl has one line per input, in the order of the inputs (each score's
result.json, see compiler.batch.task); DATASET/summary.json the totals. Both are rewritten
atomically at the end of every run, an interrupted one too (then with the inputs done so far).
A run resumes: an input whose folder holds a result.json with the same sha256, cellocc version
and options key (the compile options and the rig file's and bowings file's sha256) is not
redone, unless its error may not recur (a timeout, the memory cap, a crash). One batch writes a
dataset at a time (a lock file).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from compiler import __version__
from compiler.batch.inputs import Input, estimated_notes, file_sha256, readable_suffixes
from compiler.batch.task import (COMPILE_REPORT, LOG_FILE, RESULT_FILE, TMP_DIR, VERIFY_REPORT, ErrorKind,
                                 Status, TaskSpec, blank_line, set_error)
from compiler.errors import CelloccError, bounded_line, sanitise_line
from compiler.fsutil import write_atomic

MANIFEST, SUMMARY, PARQUET, LOCK = "manifest.jsonl", "summary.json", "logs.parquet", ".lock"
FAILED = (Status.VERIFY_FAILED, Status.ERROR)
FAILURES_PRINTED = 20


@dataclass(frozen=True)
class BatchConfig:
    inputs: tuple[Input, ...]
    dataset: Path
    compile_options: dict[str, Any]  # compiler.driver.CompileOptions fields (never dump_ir_after)
    jobs: int
    backend: str = "local"
    address: str | None = None
    timeout_s: float | None = None
    memory_mb: int | None = None
    parquet: bool = False
    bowings_beside: bool = False
    quiet: bool = False
    listen: bool = False  # also render each replay to audio.wav (cellocc listen)


@dataclass
class BatchOutcome:
    lines: list[dict[str, Any]]
    summary: dict[str, Any]
    interrupted: bool = False

    @property
    def failed(self) -> int:
        return sum(line["status"] in FAILED for line in self.lines)


def run_batch(cfg: BatchConfig, stderr: TextIO | None = None) -> BatchOutcome:
    """Runs the batch; CelloccError for a bad argument (before anything is written)."""
    from compiler.batch import backends

    stderr = sys.stderr if stderr is None else stderr
    backends.check_available(cfg.backend)
    if cfg.parquet:
        _require_pyarrow()
    target_sha = _target_sha256(cfg.compile_options.get("target"))
    ds = cfg.dataset
    if ds.exists() and not ds.is_dir():
        raise CelloccError("the dataset must be a folder", path=str(ds))
    try:
        ds.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CelloccError(f"cannot create the dataset folder: {exc.strerror}", path=str(ds)) from None
    with _Lock(ds / LOCK):
        shutil.rmtree(ds / TMP_DIR, ignore_errors=True)  # what a killed run left
        t_start = time.perf_counter()
        specs, lines, resumed = _plan(cfg, target_sha)
        # the longest first, so that the batch ends on short scores and no worker waits long for the
        # last one (the manifest keeps the inputs' order)
        specs.sort(key=lambda s: -estimated_notes(s.path))
        progress = _Progress(len(cfg.inputs), len(resumed), stderr if (stderr.isatty() and not cfg.quiet) else None)
        interrupted = False

        def on_line(line: dict[str, Any]) -> None:
            lines[line["name"]] = line
            progress.update(line)

        try:
            if cfg.backend == "local":
                backends.run_local(specs, cfg.jobs, on_line)
            elif cfg.backend == "dask":
                backends.run_dask(specs, cfg.jobs, on_line, cfg.address)
            else:
                backends.run_ray(specs, cfg.jobs, on_line, cfg.address)
        except KeyboardInterrupt:
            interrupted = True
            for spec in specs:  # written whole before its line reached us
                if spec.name not in lines and (done := _done_line(ds / spec.name, spec)) is not None:
                    lines[spec.name] = done
        progress.close()
        ordered = [lines[i.name] for i in cfg.inputs if i.name in lines]
        wall_s = time.perf_counter() - t_start
        write_atomic(ds / MANIFEST, "".join(json.dumps(line, sort_keys=True) + "\n" for line in ordered))
        parquet_path = write_parquet(ds, ordered) if cfg.parquet and not interrupted else None
        ran = sum(spec.name in lines for spec in specs)
        summary = _summary(cfg, ordered, len(resumed), wall_s, ran, interrupted, parquet_path)
        write_atomic(ds / SUMMARY, json.dumps(summary, indent=2, sort_keys=True) + "\n")
        shutil.rmtree(ds / TMP_DIR, ignore_errors=True)
    return BatchOutcome(ordered, summary, interrupted)


class _Lock:
    def __init__(self, path: Path):
        self.path = path
        self.f = None

    def __enter__(self) -> "_Lock":
        self.f = open(self.path, "a")
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.f.close()
            raise CelloccError("another `cellocc batch` is writing this dataset", path=str(self.path.parent)) from None
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.f, fcntl.LOCK_UN)
        self.f.close()


def _target_sha256(target: str | None) -> str:
    """The rig is read once here, so that a bad rig is one error before any score, not one per score."""
    from compiler.resources import default_target
    from compiler.rig import load_rig

    return load_rig(target or default_target()).sha256


def options_key(compile_options: dict[str, Any], target_sha: str, bowings_sha: str | None,
                listen: bool = False) -> str:
    # without --listen the key is what it was, so datasets written before it resume
    given = {"compile": compile_options, "target_sha256": target_sha, "bowings_sha256": bowings_sha}
    blob = json.dumps(given | ({"listen": True} if listen else {}), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _plan(cfg: BatchConfig, target_sha: str) -> tuple[list[TaskSpec], dict[str, dict], list[str]]:
    """The specs still to run, the lines already done (resumed), their names."""
    readable = readable_suffixes()
    specs: list[TaskSpec] = []
    lines: dict[str, dict] = {}
    resumed: list[str] = []
    for inp in cfg.inputs:
        opts = dict(cfg.compile_options)
        meta: dict[str, Any] = {}
        bowings_sha = None
        if cfg.bowings_beside:
            b = Path(inp.path).with_suffix(".bowings")
            if b.is_file():
                opts["bowings"] = meta["bowings"] = str(b)
                bowings_sha = file_sha256(str(b))
        try:
            sha, unreadable = file_sha256(inp.path), None
        except OSError as exc:
            sha, unreadable = "", exc.strerror
        key = options_key({k: v for k, v in opts.items() if k != "bowings"}, target_sha, bowings_sha, cfg.listen)
        spec = TaskSpec(inp.path, inp.name, sha, str(cfg.dataset), key, opts, cfg.timeout_s, cfg.memory_mb,
                        Path(inp.path).suffix.lower() in readable, meta, cfg.listen)
        if unreadable is not None:
            lines[inp.name] = line = blank_line(spec)
            set_error(line, ErrorKind.INPUT, f"{sanitise_line(inp.path, 400)}: cannot read the score: {unreadable}")
        elif (done := _done_line(cfg.dataset / inp.name, spec)) is not None:
            lines[inp.name] = {**done, "path": inp.path}
            resumed.append(inp.name)
        else:
            specs.append(spec)
    return specs, lines, resumed


def _done_line(folder: Path, spec: TaskSpec) -> dict[str, Any] | None:
    try:
        line = json.loads((folder / RESULT_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(line, dict) or (line.get("sha256"), line.get("cellocc_version"), line.get("options_key")) != (
            spec.sha256, __version__, spec.options_key):
        return None
    if line.get("status") == Status.ERROR:
        return line if line.get("error_kind") in {k.value for k in ErrorKind if k.final} else None
    needed = (f"{spec.name}.script", COMPILE_REPORT, VERIFY_REPORT, LOG_FILE)
    return line if all((folder / n).is_file() for n in needed) else None


class _Progress:
    """`done/total, failures, rate` on one rewritten stderr line (only when stderr is a terminal)."""

    def __init__(self, total: int, resumed: int, stream: TextIO | None):
        self.total, self.done, self.resumed, self.failed = total, resumed, resumed, 0
        self.stream = stream
        self.t0 = time.monotonic()
        self.ran = 0
        self._show()

    def update(self, line: dict[str, Any]) -> None:
        self.done += 1
        self.ran += 1
        self.failed += line["status"] in FAILED
        self._show()

    def _show(self) -> None:
        if self.stream is None:
            return
        elapsed = time.monotonic() - self.t0
        rate = f", {self.ran / elapsed * 60:.1f} scores/min" if self.ran and elapsed > 0 else ""
        resumed = f" ({self.resumed} already done)" if self.resumed else ""
        self.stream.write(f"\rcellocc batch: {self.done}/{self.total} done{resumed}, {self.failed} failed{rate}\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()


def _summary(cfg: BatchConfig, lines: list[dict[str, Any]], resumed: int, wall_s: float, ran: int,
             interrupted: bool, parquet_path: Path | None) -> dict[str, Any]:
    def total(key: str) -> float:
        return round(sum(line.get(key) or 0 for line in lines), 3)

    statuses = Counter(line["status"] for line in lines)
    return {
        "cellocc_version": __version__,
        "inputs": len(cfg.inputs),
        "done": len(lines),
        "not_done": len(cfg.inputs) - len(lines),
        "interrupted": interrupted,
        "resumed": resumed,
        "ran": ran,
        "status": {s: statuses.get(s, 0) for s in (Status.OK, Status.LATE, Status.VERIFY_FAILED, Status.ERROR)},
        "errors": dict(sorted(Counter(line["error_kind"] for line in lines if line["error_kind"]).items())),
        "notes": int(total("notes")),
        "late_notes": int(total("late_notes")),
        "score_duration_s": total("duration_s"),
        "program_duration_s": total("program_duration_s"),
        "compile_s": total("compile_s"),
        "verify_s": total("verify_s"),
        "wall_s": round(wall_s, 3),
        "backend": cfg.backend,
        "jobs": cfg.jobs,
        "options": {"compile": cfg.compile_options, "timeout_s": cfg.timeout_s, "memory_mb": cfg.memory_mb,
                    "bowings_beside": cfg.bowings_beside},
        "parquet": None if parquet_path is None else parquet_path.name,
    }


def report_lines(outcome: BatchOutcome, dataset: Path) -> tuple[list[str], str]:
    """What the command prints on stderr: each failure (up to FAILURES_PRINTED), and the totals."""
    out = []
    failed = [line for line in outcome.lines if line["status"] in FAILED]
    for line in failed[:FAILURES_PRINTED]:
        path = sanitise_line(line["path"], 400)
        error = line["error"] or ""
        place = "" if error.startswith(path + ":") else f"{path}: "  # an input error names its file already
        out.append(bounded_line(f"cellocc: batch: {line['status']}: {place}{error}"))
    if len(failed) > FAILURES_PRINTED:
        out.append(f"cellocc: batch: ... and {len(failed) - FAILURES_PRINTED} more failures ({MANIFEST} lists them)")
    s = outcome.summary
    counts = ", ".join(f"{v} {k}" for k, v in s["status"].items())
    head = "interrupted: " if outcome.interrupted else ""
    kept = f"; {s['not_done']} not done, run the same command to go on" if s["not_done"] else ""
    totals = (f"cellocc: batch: {head}{s['done']} of {s['inputs']} inputs: {counts} ({s['resumed']} already done, "
              f"{s['wall_s']:.1f} s){kept}; wrote {sanitise_line(dataset / MANIFEST, 400)}")
    return out, totals


# -- Parquet -----------------------------------------------------------------------------------
_STRING_COLUMNS = ("event_label", "current_event_type", "current_note_name", "current_string", "current_bowing")
_INT_COLUMNS = ("event_flag", "current_note_number", "note_index")


def _require_pyarrow():
    try:
        import pyarrow  # noqa: F401
        import pyarrow.csv  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise CelloccError("--parquet needs pyarrow, which is not installed: pip install 'cellocc[parquet]'") from None


def parquet_schema():
    import pyarrow as pa

    from compiler.contract import LOG_COLUMNS

    def kind(c: str):
        return pa.string() if c in _STRING_COLUMNS else pa.int64() if c in _INT_COLUMNS else pa.float64()

    return pa.schema([pa.field("score", pa.string())] + [pa.field(c, kind(c)) for c in LOG_COLUMNS])


def write_parquet(ds: Path, lines: list[dict[str, Any]]) -> Path:
    """DATASET/logs.parquet: every score's log.csv, in manifest order, one row group per score,
    with a `score` column (the dataset name); empty cells are nulls."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from compiler.contract import LOG_COLUMNS

    schema = parquet_schema()
    convert = pacsv.ConvertOptions(column_types={f.name: f.type for f in schema if f.name != "score"},
                                   strings_can_be_null=True, quoted_strings_can_be_null=True)
    out = ds / PARQUET
    tmp = ds / TMP_DIR / f"{PARQUET}.tmp"
    tmp.parent.mkdir(exist_ok=True)
    with pq.ParquetWriter(tmp, schema) as writer:
        for line in lines:
            log = ds / line["name"] / LOG_FILE
            if line["status"] == Status.ERROR or not log.is_file():
                continue
            table = pacsv.read_csv(log, convert_options=convert)
            if tuple(table.column_names) != LOG_COLUMNS:
                raise CelloccError("the log's columns are not the run log's", path=str(log))
            table = table.add_column(0, "score", pa.array([line["name"]] * table.num_rows, pa.string()))
            writer.write_table(table.cast(schema))
    tmp.replace(out)
    return out
