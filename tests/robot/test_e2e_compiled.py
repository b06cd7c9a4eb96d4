"""The issue's end-to-end test: compile a shipped score, play it on `cellocc emulate`, check log and report.

Compiled in-process with `compiler.driver.compile_score` (the same code as `cellocc SCORE -o OUT`).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

from compiler.backend.header import parse_header
from compiler.cli import main
from compiler.driver import CompileOptions, compile_score
from compiler.robot.run_log import COLUMNS, PAPER_COLUMNS

SCORES = Path(__file__).resolve().parents[2] / "scores"


def test_twinkle_on_the_emulator(emulator_process, tmp_path, capsys):
    script = tmp_path / "twinkle.script"
    script.write_text(compile_score(SCORES / "twinkle.mid", CompileOptions()).script)
    header = parse_header(script.read_text())
    log, report = tmp_path / "run.csv", tmp_path / "run.json"

    rc = main(emulator_process.upload_args(script, "--log", str(log), "--report", str(report)))
    out, err = capsys.readouterr()
    assert rc == 0, err

    with open(log, newline="") as f:
        reader = csv.reader(f)
        columns = next(reader)
        rows = [dict(zip(columns, r)) for r in reader]
    assert tuple(columns[: len(PAPER_COLUMNS)]) == PAPER_COLUMNS and tuple(columns) == COLUMNS

    # Rows: one per RTDE period on the robot's clock, over the whole program (plus what the
    # upload waits before and after it, which depends on how busy this machine is).
    program_s = float(header.fields["program-duration-s"])
    stamps = [float(r["timestamp_robot"]) for r in rows]
    span_s = stamps[-1] - stamps[0]
    assert abs(len(rows) - (span_s * header.rtde_frequency_hz + 1)) <= 2, (len(rows), span_s)
    assert program_s <= span_s <= program_s + 3.0, (span_s, program_s)

    # Every note's label appears, in order, with its note.
    starts = []
    for r in rows:
        if r["current_event_type"] == "Note" and r["event_label"].endswith("_bow") and r["note_index"]:
            if not starts or starts[-1][0] != int(r["note_index"]):
                starts.append((int(r["note_index"]), r["event_label"], r["current_note_name"]))
    assert [s[0] for s in starts] == [n.index for n in header.notes]
    assert [(s[1], s[2]) for s in starts] == [(f"START {n.string.lower()}_bow", n.name) for n in header.notes]

    rep = json.loads(report.read_text())
    assert rep["ended"] == "completed" and rep["rows"] == len(rows) and rep["dropped_packets"] == 0
    assert len(rep["notes"]) == len(header.notes)
    assert all(abs(n["onset_error_s"]) <= 0.002 for n in rep["notes"]), rep["notes"]
    assert rep["max_onset_error_s"] <= 0.002 and rep["speed_scaling_min"] == 1.0
    assert f"onsets: {len(header.notes)}/{len(header.notes)} notes" in out
