"""verify's whole report on two fixed scripts, against the report verify gave for them before its
replay was made faster and leaner (session 8: number lists as arrays, speedj's twist as J(q)·qd, the
TCP pose on demand, chunks let go early). Not regenerated with the goldens: the scripts are copies
(Twinkle legato, 27 s of spline helper calls; Twinkle with moves), so only a change to verify, the
interpreter, the contact models or the shipped rig moves these figures. Such a change must say why
and rewrite data/reports.json (`.venv/bin/python tests/sim/test_verify_report_snapshot.py`, then
review its diff); the timing fields are left out."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
TIMING = ("compute_s", "realtime_factor", "compute_breakdown_s")


NAMES = ("twinkle_legato.script", "twinkle_moves.script")


def _report(verifier, name: str) -> dict:
    report = dict(verifier.verify((DATA / name).read_text(), name).report)
    for key in TIMING:
        report.pop(key)
    return json.loads(json.dumps(report, sort_keys=True, default=str))


@pytest.mark.parametrize("name", NAMES)
def test_the_report_is_the_one_verify_gave_before(verifier, name):
    report = _report(verifier, name)
    assert report["ok"] and report["samples"] > 10_000
    assert report == json.loads((DATA / "reports.json").read_text())[name]


if __name__ == "__main__":  # rewrite data/reports.json with this tree's verify
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    import yaml

    from compiler.sim.verify import Verifier

    rig_path = Path(__file__).resolve().parents[2] / "targets" / "ur5e_cello.yaml"
    v = Verifier(yaml.safe_load(rig_path.read_text()), str(rig_path))
    (DATA / "reports.json").write_text(json.dumps({n: _report(v, n) for n in NAMES}, indent=1, sort_keys=True))
