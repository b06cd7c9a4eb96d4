"""Each pass's IR in and IR out, as the compile runs it, against tests/passes/<pass>/<case>.txt.

After an intended change of a pass's output: `.venv/bin/python tests/passes/pass_golden.py`, and review the diff.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from compiler.passes.registry import PASS_NAMES

_spec = importlib.util.spec_from_file_location("pass_golden", Path(__file__).resolve().parent / "pass_golden.py")
pass_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pass_golden)


@pytest.fixture(scope="module")
def traces() -> dict:
    return pass_golden.traces()


@pytest.mark.parametrize("case", [c for c, _, _ in pass_golden.CASES])
@pytest.mark.parametrize("name", PASS_NAMES)
def test_pass_ir_before_and_after(traces, name, case):
    golden = pass_golden.golden_path(name, case)
    assert golden.exists(), f"missing {golden}: run tests/passes/pass_golden.py"
    got = traces[(name, case)]
    before, after = got.split(pass_golden.SEPARATOR)
    assert before.strip() and after.strip()
    assert got == golden.read_text(), f"{golden.name} of {name} differs: if intended, run tests/passes/pass_golden.py"


def test_every_pass_changes_its_ir(traces):
    """A pass whose goldens' before and after agree in every case would test nothing of it. (A pass
    the compile runs again may keep its IR in a case: the dynamics pass's second run, on the bow
    times of the sizing rounds, changes only the forces of strokes too short for their level.)"""
    changed: dict[str, bool] = {}
    for (name, case), text in traces.items():
        before, after = text.split(pass_golden.SEPARATOR)
        changed[name] = changed.get(name, False) or before.split("\n", 1)[1] != after
    assert all(changed.values()), [name for name, c in changed.items() if not c]
