"""verify's whole report on two fixed scripts, against the report verify gave for them before its
replay was made faster and leaner (session 8: number lists as arrays, speedj's twist as J(q)·qd, the
TCP pose on demand, chunks let go early). Not regenerated with the goldens: the scripts are copies
(Twinkle legato, 27 s of spline helper calls; Twinkle with moves), so only a change to verify, the
interpreter or the shipped rig moves these figures. Such a change must say why and rewrite
data/reports.json; the timing fields are left out."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
TIMING = ("compute_s", "realtime_factor", "compute_breakdown_s")


@pytest.mark.parametrize("name", ["twinkle_legato.script", "twinkle_moves.script"])
def test_the_report_is_the_one_verify_gave_before(verifier, name):
    expected = json.loads((DATA / "reports.json").read_text())[name]
    report = dict(verifier.verify((DATA / name).read_text(), name).report)
    for key in TIMING:
        report.pop(key)
    assert report["ok"] and report["samples"] > 10_000
    assert json.loads(json.dumps(report, sort_keys=True, default=str)) == expected
