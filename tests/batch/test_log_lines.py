"""The run log's lines (compiler.robot.run_log.Labeller.lines, one `%` template a line) byte for byte
against csv.writer of the fields each formatted as `f"{v:.6f}"` (how the log was written before),
over values where a formatter can slip: halfway cases, negative zero, tiny and huge numbers, nan and
inf, and text fields csv.writer must quote."""
from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np

from compiler import contract
from compiler.backend.header import parse_header
from compiler.ir.common import String
from compiler.robot.run_log import Labeller, Sample, Samples
from tests.robot.handmade import handmade_script

HEADER = parse_header(handmade_script([("D", 0.3), ("A", 0.4), ("G", 0.2)]))
AWKWARD = (0.0, -0.0, -1e-9, 5e-7, -5e-7, 2.5e-6, 0.1234565, 1.0000005, 123456.7890125, 1e15, -3.4e-300,
           float("nan"), float("inf"), -float("inf"), 0.30000000000000004)


def _reference(lab: Labeller, s: Sample, first_s: float, t0_s: float | None) -> str:
    """The row as run_log.py wrote it up to commit 70c0a1e: one f-string a field, then csv.writer."""
    def f6(v: float) -> str:
        return f"{v:.6f}"

    def joints(v):
        return [""] * 6 if v is None else [f6(x) for x in v]

    labelled = t0_s is not None and s.timestamp_s >= t0_s
    note = lab.note(s.note_index) if labelled else None
    event = contract.BY_CODE.get(s.event_code) if labelled else None
    if labelled:
        kind = event.log_type if event else "Unknown"
        flag, label = str(s.event_code), event.label if event else f"event {s.event_code}"
    else:
        kind, flag, label = "None", "", "before program"
    number = name = string = bowing = remaining = ""
    if note is not None:
        number, name, string, bowing = str(note.pitch), note.name, note.string, note.bowing
        remaining = f6(lab.header.program_start_s + note.end_s - (s.timestamp_s - t0_s))
        if event is not None and event.kind is contract.EventKind.CROSSING:
            string = "-".join(x.value for x in event.strings)
    row = [f6(s.timestamp_s), f6(s.timestamp_s - first_s), flag, label, kind, number, name, string, bowing, remaining,
           *map(f6, s.tcp_pose), *map(f6, s.q_rad), *map(f6, s.tcp_force), *map(f6, s.qd_rad_s),
           str(s.note_index) if labelled else "", f6(s.speed_scaling),
           *joints(s.target_q_rad), *map(f6, s.q_rad), *joints(s.target_qd_rad_s), *map(f6, s.qd_rad_s)]
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(row)
    return out.getvalue()


def _samples(n: int, rng: np.random.Generator, targets: bool) -> list[Sample]:
    codes = [contract.note_event(String.D).code, contract.note_event(String.A, end=True).code,
             contract.crossing_event(String.D, String.A, False).code, contract.APPROACH.code, 12345, 0]
    out = []
    for k in range(n):
        def six():
            v = rng.normal(0, 10.0 ** rng.integers(-8, 4), 6)
            v[rng.integers(0, 6)] = AWKWARD[rng.integers(0, len(AWKWARD))]
            return tuple(float(x) for x in v)

        out.append(Sample(9.0 + 0.002 * k + float(rng.choice([0.0, 5e-7, -5e-7])), six(), six(), six(), six(), 2, 1,
                          float(rng.choice([1.0, 0.5000005, 0.0])), int(rng.integers(-1, 4)),
                          codes[int(rng.integers(0, len(codes)))], six() if targets else None,
                          six() if targets else None))
    return out


def test_log_lines_are_byte_for_byte_the_csv_writer_rows():
    # names csv.writer quotes (a comma, a quote) and a % that a template must not take for a conversion
    notes = list(HEADER.notes)
    notes[1] = dataclasses.replace(notes[1], name='A,3 "x" 100%', bowing="down%s")
    lab = Labeller(dataclasses.replace(HEADER, notes=tuple(notes)))
    rng = np.random.default_rng(15)
    for targets in (True, False):
        samples = _samples(400, rng, targets)
        for first_s, t0_s in ((9.0, 9.3), (9.0, None), (8.5, 8.0)):
            block = Samples(*(np.array([getattr(s, f) for s in samples], dtype=dtype) for f, dtype in (
                ("timestamp_s", float), ("q_rad", float), ("qd_rad_s", float), ("tcp_pose", float),
                ("tcp_force", float), ("speed_scaling", float), ("note_index", np.int64), ("event_code", np.int64))),
                *((np.array([s.target_q_rad for s in samples]), np.array([s.target_qd_rad_s for s in samples]))
                  if targets else (None, None)))
            want = [_reference(lab, s, first_s, t0_s) for s in samples]
            assert lab.lines(block, first_s, t0_s) == want
            assert [lab.line(s, first_s, t0_s) for s in samples[:50]] == want[:50]  # one sample: a batch of one
        # as a follower collects them: the clock known from some sample on (t0 None before it)
        pending = [(s, 9.0, None if k < 150 else 9.3) for k, s in enumerate(samples)]
        assert lab.lines_of(pending) == [_reference(lab, s, f, t) for s, f, t in pending]
    quoted = [line for line in want if '"A,3 ""x"" 100%"' in line]
    assert quoted and all("down%s" in line for line in quoted)  # the awkward note was logged, and quoted
