"""The issue's end-to-end test: compile a shipped score, play it on `cellocc emulate`, check log and report.

Compiled in-process with `compiler.driver.compile_score` (the same code as `cellocc SCORE -o OUT`).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from compiler import contract
from compiler.backend.header import ScriptHeader, parse_header
from compiler.cli import main
from compiler.driver import CompileOptions, compile_score

ROOT = Path(__file__).resolve().parents[2]
SCORES = ROOT / "scores"
# The group's log of the real robot playing Twinkle (the shared folder beside the checkout).
REFERENCE_LOG = ROOT / ".." / "shared" / "reference" / "twinkle-ur5e-rtde.csv"
# The paper's released-dataset fields, in order, as the shared README lists them: written out
# here, not taken from the contract, so that the test compares the log with the paper.
PAPER_FIELDS = (
    "timestamp_robot, time_elapsed_sec, event_flag, event_label, current_event_type, current_note_number, "
    "current_note_name, current_string, current_bowing, remaining_duration_sec, TCP_pose_x, TCP_pose_y, "
    "TCP_pose_z, TCP_pose_rx, TCP_pose_ry, TCP_pose_rz, q_base, q_shoulder, q_elbow, q_wrist1, q_wrist2, q_wrist3"
).split(", ")
FORCE_FIELDS = ["TCP_force_x", "TCP_force_y", "TCP_force_z", "TCP_force_rx", "TCP_force_ry", "TCP_force_rz"]


@dataclass(frozen=True)
class Run:
    header: ScriptHeader
    columns: list[str]
    rows: list[dict[str, str]]
    report: dict
    out: str


@pytest.fixture(scope="module")
def twinkle_run(emulator_process, tmp_path_factory) -> Run:
    tmp = tmp_path_factory.mktemp("twinkle")
    script = tmp / "twinkle.script"
    script.write_text(compile_score(SCORES / "twinkle.mid", CompileOptions()).script)
    log, report = tmp / "run.csv", tmp / "run.json"
    # a module fixture cannot use capsys: main's output is redirected
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(emulator_process.upload_args(script, "--log", str(log), "--report", str(report)))
    assert rc == 0, err.getvalue()
    with open(log, newline="") as f:
        reader = csv.reader(f)
        columns = next(reader)
        rows = [dict(zip(columns, r)) for r in reader]
    return Run(parse_header(script.read_text()), columns, rows, json.loads(report.read_text()), out.getvalue())


def test_twinkle_on_the_emulator(twinkle_run):
    header, rows = twinkle_run.header, twinkle_run.rows
    assert tuple(twinkle_run.columns) == contract.LOG_COLUMNS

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
        if r["current_event_type"] == "Note" and r["event_label"].startswith("START") and r["note_index"]:
            if not starts or starts[-1][0] != int(r["note_index"]):
                starts.append((int(r["note_index"]), r["event_label"], r["current_note_name"]))
    assert [s[0] for s in starts] == [n.index for n in header.notes]
    assert [(s[1], s[2]) for s in starts] == [(f"START {n.string.lower()}_bow", n.name) for n in header.notes]

    rep = twinkle_run.report
    assert rep["ended"] == "completed" and rep["rows"] == len(rows) and rep["dropped_packets"] == 0
    assert len(rep["notes"]) == len(header.notes)
    # every note starts on the robot where the program starts it (one RTDE period): on its score
    # onset, or, for the 1 note the compile plans late at the written tempo (tests/core/test_timing.py
    # LATE), at the note table's planned_onset_s
    planned = {n.index: n.onset_s if n.planned_onset_s is None else n.planned_onset_s for n in header.notes}
    assert sum(n.planned_onset_s is not None and n.planned_onset_s > n.onset_s for n in header.notes) == 1
    assert all(abs(n["measured_onset_s"] - planned[n["index"]]) <= 0.002 for n in rep["notes"]), rep["notes"]
    late_s = max(planned[n.index] - n.onset_s for n in header.notes)
    assert abs(rep["max_onset_error_s"] - late_s) <= 0.002 and rep["speed_scaling_min"] == 1.0
    assert f"onsets: {len(header.notes)}/{len(header.notes)} notes" in twinkle_run.out


def test_the_log_has_the_papers_columns_then_force(twinkle_run):
    assert twinkle_run.columns[:len(PAPER_FIELDS)] == PAPER_FIELDS
    assert twinkle_run.columns[len(PAPER_FIELDS):len(PAPER_FIELDS) + 6] == FORCE_FIELDS
    # the emulator's force is the rig's contact model (tests/robot/test_emulator_force.py): zero before the program
    assert all(float(r[c]) == 0.0 for r in twinkle_run.rows if r["event_label"] == "before program" for c in FORCE_FIELDS)


def test_the_log_has_the_papers_flags_and_every_note_starts_and_ends_on_the_robot_clock(twinkle_run):
    header = twinkle_run.header
    labelled = [r for r in twinkle_run.rows if r["event_flag"]]
    # every flag in the log is the group's code with the group's label
    pairs = {(int(r["event_flag"]), r["event_label"]) for r in labelled}
    assert pairs <= {(e.code, e.label) for e in contract.EVENTS}
    # Twinkle's crossings, D -> A and A -> D, with the released logs' codes
    assert {(103, "START d_to_a"), (101, "START a_to_d")} <= pairs
    crossing_rows = [r for r in labelled if r["event_flag"] == "103"]
    assert crossing_rows and all(r["current_event_type"] == "Transition" and r["current_string"] == "D-A"
                                 for r in crossing_rows)
    # each note: rows of its START, then rows of its END, on the robot's clock, in score order
    seen: dict[int, dict[str, float]] = {}
    for r in labelled:
        if r["note_index"] and r["current_event_type"] == "Note":
            which = r["event_label"].split()[0]
            seen.setdefault(int(r["note_index"]), {}).setdefault(which, float(r["timestamp_robot"]))
    for n in header.notes:
        s = seen.get(n.index, {})
        assert set(s) == {"START", "END"}, (n.index, s)
        assert s["START"] < s["END"]
        # the note sounds from its START to its END: its scheduled length less the crossing's share
        assert s["END"] - s["START"] <= n.duration_s + 1e-6
    order = [seen[n.index][w] for n in header.notes for w in ("START", "END")]
    assert order == sorted(order)


@pytest.mark.skipif(not REFERENCE_LOG.exists(), reason=f"the group's Twinkle log is not at {REFERENCE_LOG} "
                    "(the shared folder beside the checkout)")
def test_the_flags_and_labels_are_a_subset_of_the_real_robots(twinkle_run):
    with open(REFERENCE_LOG, newline="") as f:
        real = {(int(r["event_flag"]), r["event_label"]) for r in csv.DictReader(f)}
    ours = {(int(r["event_flag"]), r["event_label"]) for r in twinkle_run.rows if r["event_flag"]}
    # the paper's events (notes and crossings); idle, approach, retreat and program end are cellocc's
    paper = {p for p in ours if contract.BY_CODE[p[0]].paper}
    assert paper and paper <= real, paper - real
