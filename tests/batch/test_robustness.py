"""A batch survives its scores: the timeout and the memory cap leave whole folders, a killed
worker's score is run again, Ctrl-C (a real SIGINT) keeps what is done and the same command
goes on."""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

from compiler.batch.runner import _done_line
from compiler.batch.task import TaskSpec
from tests.batch.conftest import CLI, ROOT, SCORES, BatchRun, batch, exit_status

WAIT_S = 300.0


def _only_its_line(ds: Path, name: str) -> dict:
    assert [p.name for p in (ds / name).iterdir()] == ["result.json"]
    assert not (ds / ".tmp").exists()
    return json.loads((ds / name / "result.json").read_text())


def _spec_of(line: dict, ds: Path) -> TaskSpec:
    return TaskSpec(line["path"], line["name"], line["sha256"], str(ds), line["options_key"], {})


def test_the_timeout_leaves_the_scores_line_and_a_resume_tries_again(tmp_path):
    ds = tmp_path / "ds"
    run = batch(str(SCORES / "etude_fast.mid"), "-o", str(ds), "--timeout-s", "0.5")  # its tempo search takes seconds
    assert run.rc == 1, run.stderr
    by = run.by_name()
    fast = by["etude_fast"]
    assert (fast["status"], fast["error_kind"], fast["error"]) == ("error", "timeout", "timed out after 0.5 s (--timeout-s)")
    assert _only_its_line(ds, "etude_fast") == fast
    assert _done_line(ds / "etude_fast", _spec_of(fast, ds)) is None  # not final: a resume runs it again


def test_the_memory_cap_is_an_error_of_the_score(tmp_path):
    ds = tmp_path / "ds"
    run = batch(str(SCORES / "twinkle.mid"), "-o", str(ds), "--memory-mb", "100")  # a warm worker maps more
    assert run.rc == 1, run.stderr
    line = run.by_name()["twinkle"]
    assert (line["status"], line["error_kind"]) == ("error", "memory"), line
    assert line["error"].startswith("out of memory: the worker's address space is capped at 100 MB (--memory-mb)")
    assert _only_its_line(ds, "twinkle") == line


def _copies(folder: Path, n: int) -> Path:
    for i in range(n):
        (folder / f"c{i}").mkdir(parents=True)
        shutil.copy(SCORES / "twinkle.mid", folder / f"c{i}" / "twinkle.mid")
    return folder


def _popen_batch(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*CLI, "batch", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_for(what, proc: subprocess.Popen):
    t_end = time.monotonic() + WAIT_S
    while time.monotonic() < t_end:
        found = what()
        if found:
            return found
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.kill()
    raise AssertionError("the batch did not get there in time")


def test_a_killed_worker_s_score_is_run_again_alone(tmp_path, twinkle):
    corpus, ds = _copies(tmp_path / "corpus", 2), tmp_path / "ds"
    proc = _popen_batch(str(corpus), "-o", str(ds), "--jobs", "1")
    # a task at work has its temporary folder, named with the worker's pid
    tmp = _wait_for(lambda: [p for p in (ds / ".tmp").glob("c0__twinkle.*")] if (ds / ".tmp").is_dir() else [], proc)
    pid = int(re.match(r"c0__twinkle\.(\d+)-", tmp[0].name)[1])
    os.kill(pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == exit_status(twinkle.status), err
    run = BatchRun(proc.returncode, err, ds)
    assert [line["status"] for line in run.manifest()] == [twinkle.status] * 2
    assert run.summary()["ran"] == 2 and not (ds / ".tmp").exists()


def test_ctrl_c_keeps_what_is_done_and_the_same_command_goes_on(tmp_path, twinkle):
    corpus, ds = _copies(tmp_path / "corpus", 2), tmp_path / "ds"
    args = (str(corpus), "-o", str(ds), "--jobs", "1")
    proc = _popen_batch(*args)
    _wait_for(lambda: (ds / "c0__twinkle" / "result.json").is_file(), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("cellocc: batch: interrupted: ") and "run the same command to go on" in last, err
    run = BatchRun(proc.returncode, err, ds)
    done = run.manifest()
    assert len(done) == 1 and done[0]["status"] == twinkle.status  # the second score was cut off
    s = run.summary()
    assert s["interrupted"] and (s["done"], s["not_done"]) == (1, 1)
    assert not (ds / ".tmp").exists()
    assert sorted(p.name for p in ds.iterdir() if p.is_dir()) == [line["name"] for line in done]  # whole or absent

    again = batch(*args)
    assert again.rc == exit_status(twinkle.status), again.stderr
    s = again.summary()
    assert (s["done"], s["resumed"], s["ran"], s["interrupted"]) == (2, 1, 1, False)
    assert again.manifest()[0] == done[0]


def test_progress_is_shown_on_a_terminal(tmp_path):
    import pty

    (tmp_path / "bad.mid").write_bytes(b"not midi")
    shutil.copy(SCORES / "twinkle.mid", tmp_path / "twinkle.mid")
    controller, terminal = pty.openpty()
    proc = subprocess.Popen([*CLI, "batch", str(tmp_path / "bad.mid"), str(tmp_path / "twinkle.mid"),
                             "-o", str(tmp_path / "ds"), "--jobs", "1"],
                            stdout=subprocess.DEVNULL, stderr=terminal, env={**os.environ, "PYTHONPATH": str(ROOT)})
    os.close(terminal)
    seen = b""
    while True:
        try:
            chunk = os.read(controller, 4096)
        except OSError:  # the terminal closed with the process
            break
        if not chunk:
            break
        seen += chunk
    proc.wait(timeout=WAIT_S)
    os.close(controller)
    text = seen.decode()
    assert "\rcellocc batch: 0/2 done, 0 failed" in text
    # one done, whichever it was (the order is not read here), then both
    assert re.search(r"\rcellocc batch: 1/2 done, [01] failed, [0-9.]+ scores/min", text), text
    assert re.search(r"\rcellocc batch: 2/2 done, [12] failed, ", text)
