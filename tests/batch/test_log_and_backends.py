"""The replay log is `upload --log`'s, row for row against the emulator; the extras: a missing one is
one line naming the pip command; Dask's LocalCluster and --parquet when installed."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import subprocess
import sys

import pytest

from compiler import contract
from compiler.cli import main
from tests.batch.conftest import batch
from tests.robot.conftest import spawn_emulator

# The paper's released-dataset fields, in order, written out (as tests/robot/test_e2e_compiled.py does).
PAPER_FIELDS = (
    "timestamp_robot, time_elapsed_sec, event_flag, event_label, current_event_type, current_note_number, "
    "current_note_name, current_string, current_bowing, remaining_duration_sec, TCP_pose_x, TCP_pose_y, "
    "TCP_pose_z, TCP_pose_rx, TCP_pose_ry, TCP_pose_rz, q_base, q_shoulder, q_elbow, q_wrist1, q_wrist2, q_wrist3"
).split(", ")
CLOCK = ("timestamp_robot", "time_elapsed_sec")


def _rows(path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        reader = csv.reader(f)
        columns = next(reader)
        return columns, [dict(zip(columns, r)) for r in reader]


def test_the_replay_log_is_the_upload_log_of_the_same_program(first_run, tmp_path):
    folder = first_run.dataset / "a__twinkle"
    columns, replay = _rows(folder / "log.csv")
    assert columns[:len(PAPER_FIELDS)] == PAPER_FIELDS and tuple(columns) == contract.LOG_COLUMNS
    header = [line for line in (folder / "a__twinkle.script").read_text().splitlines() if "rtde-frequency-hz" in line]
    assert header and header[0].split(":")[1].strip() == "500"
    assert [float(r["timestamp_robot"]) for r in replay[:3]] == [0.002, 0.004, 0.006]  # the robot clock at 500 Hz
    verify = json.loads((folder / "verify.json").read_text())
    assert len(replay) == verify["samples"]

    log = tmp_path / "run.csv"
    with spawn_emulator("--speed", "10") as emu:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(emu.upload_args(folder / "a__twinkle.script", "--log", str(log), "--yes"))
    assert rc == 0, err.getvalue()
    up_columns, uploaded = _rows(log)
    assert up_columns == columns
    # the program's samples: from its first (t0) for as many as the replay has
    k0 = next(i for i, r in enumerate(uploaded) if r["event_label"] != "before program")
    program = uploaded[k0:k0 + len(replay)]
    assert len(program) == len(replay)
    t0 = float(program[0]["timestamp_robot"])
    for mine, theirs in zip(replay, program):
        assert abs(float(theirs["timestamp_robot"]) - t0 + 0.002 - float(mine["timestamp_robot"])) < 1e-6
        assert {k: v for k, v in mine.items() if k not in CLOCK} == {k: v for k, v in theirs.items() if k not in CLOCK}
    # and byte for byte after the two clock columns (the quoting and the number formats too)
    mine_text = (folder / "log.csv").read_text().splitlines()[1:]
    theirs_text = log.read_text().splitlines()[1 + k0:1 + k0 + len(replay)]
    assert [x.split(",", 2)[2] for x in mine_text] == [x.split(",", 2)[2] for x in theirs_text]


def test_the_log_is_taken_at_the_headers_rtde_frequency(first_run):
    from compiler.backend.header import parse_header
    from compiler.batch.replay_log import ReplayLog, contact_wrench
    from compiler.batch.task import _verifier
    from compiler.errors import ScriptError

    script = (first_run.dataset / "a__twinkle" / "a__twinkle.script").read_text()
    assert "# rtde-frequency-hz: 500" in script
    _, rows_500 = _rows(first_run.dataset / "a__twinkle" / "log.csv")
    at_250 = script.replace("# rtde-frequency-hz: 500", "# rtde-frequency-hz: 250")
    stream = io.StringIO()
    verifier = _verifier(None)
    wrench = contact_wrench(verifier.rig, 0.002)
    verifier.verify(at_250, "x.script", [ReplayLog(parse_header(at_250, "x.script"), 0.002, stream, verifier.model,
                                                   wrench)])
    stream.seek(0)
    rows_250 = list(csv.DictReader(stream))
    assert rows_250 == rows_500[::2]  # every other sample of the 2 ms clock, the first one first
    at_300 = script.replace("# rtde-frequency-hz: 500", "# rtde-frequency-hz: 300")
    with pytest.raises(ScriptError, match="rtde-frequency-hz 300 is not the control rate 500 Hz divided by"):
        ReplayLog(parse_header(at_300, "x.script"), 0.002, io.StringIO(), verifier.model)


@pytest.mark.parametrize("option, module, extra", [(("--backend", "dask"), "dask.distributed", "dask"),
                                                    (("--backend", "ray"), "ray", "ray"),
                                                    (("--parquet",), "pyarrow", "parquet")])
def test_a_missing_extra_is_one_line_naming_the_pip_command(option, module, extra, tmp_path, monkeypatch, capsys):
    for name in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` raises ImportError, as when not installed
    ds = tmp_path / "ds"
    (tmp_path / "s.mid").write_bytes(b"")
    rc = main(["batch", str(tmp_path / "s.mid"), "-o", str(ds), *option])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("cellocc: error: ") and f"pip install 'cellocc[{extra}]'" in err[0], err
    assert not (ds / "s").exists()


@pytest.mark.parametrize("backend, module", [("dask", "dask.distributed"), ("ray", "ray")])
def test_a_cluster_backend_writes_what_the_local_pool_writes(backend, module, first_run, corpus, tmp_path, twinkle):
    pytest.importorskip(module, reason=f"the {backend} extra is not installed (pip install 'cellocc[{backend}]')")
    ds = tmp_path / "ds"
    run = batch(str(corpus / "a"), str(corpus / "broken.mid"), "-o", str(ds), "--backend", backend, "--jobs", "2")
    assert run.rc == 1, run.stderr
    lines = run.by_name()
    assert (lines["twinkle"]["status"], lines["broken"]["status"]) == (twinkle.status, "error")
    assert lines["broken"]["error"] == first_run.by_name()["broken"]["error"]
    local = first_run.dataset / "a__twinkle"
    assert (ds / "twinkle" / "twinkle.script").read_bytes() == (local / "a__twinkle.script").read_bytes()
    assert (ds / "twinkle" / "log.csv").read_bytes() == (local / "log.csv").read_bytes()
    assert (ds / "twinkle" / "compile.json").read_bytes() == (local / "compile.json").read_bytes()
    assert run.summary()["backend"] == backend
    assert run.stderr.strip().splitlines()[-1].startswith("cellocc: batch: 2 of 2 inputs: "), run.stderr


def test_parquet_holds_every_log_with_its_score(first_run, corpus, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="the parquet extra is not installed (pip install 'cellocc[parquet]')")
    ds = tmp_path / "ds"
    shutil.copytree(first_run.dataset, ds)
    run = batch(str(corpus), "-o", str(ds), "--parquet")  # resumed: no score is redone, the file is written
    assert run.rc == 1 and run.summary()["ran"] == 0 and run.summary()["parquet"] == "logs.parquet"
    table = pq.read_table(ds / "logs.parquet")
    assert table.column_names == ["score", *contract.LOG_COLUMNS]
    logged = [line["name"] for line in run.manifest() if line["status"] != "error"]
    scores = table.column("score").to_pylist()
    assert sorted(set(scores)) == sorted(logged)
    for name in logged:
        _, rows = _rows(ds / name / "log.csv")
        part = table.filter(table.column("score").to_numpy(zero_copy_only=False) == name)
        assert part.num_rows == len(rows)
        first = part.slice(0, 1).to_pylist()[0]
        assert first["event_label"] == rows[0]["event_label"] and first["event_flag"] == int(rows[0]["event_flag"])
        assert first["q_elbow"] == float(rows[0]["q_elbow"]) and first["current_note_number"] is None


_WORKER_SETTINGS = """
import json, os
from compiler.batch import backends

def settings():
    import os, dask
    return [os.environ.get("MALLOC_TRIM_THRESHOLD_"), dask.config.get("distributed.worker.profile.enabled")]

client, cluster = backends.dask_client(1, None)
try:
    print(json.dumps(list(client.run(settings).values())))
finally:
    client.close()
    cluster.close()
"""


def test_local_cluster_workers_keep_glibcs_default_malloc_and_run_without_the_profiler():
    """Dask's nannies would set MALLOC_TRIM_THRESHOLD_=65536 in a worker unless its parent has the
    variable: glibc's default there, as in the local pool (see backends._local_worker_environ)."""
    pytest.importorskip("dask.distributed", reason="the dask extra is not installed (pip install 'cellocc[dask]')")
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    p = subprocess.run([sys.executable, "-c", _WORKER_SETTINGS], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.strip().splitlines()[-1]) == [[None, False]]
