"""Every shipped score compiles to its golden script byte for byte.

After an intended change of the output: `.venv/bin/python tests/golden/regenerate.py`.
"""
from __future__ import annotations

import importlib.util

import pytest

from compiler.driver import CompileOptions, compile_score

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_spec = importlib.util.spec_from_file_location("regenerate", ROOT / "tests" / "golden" / "regenerate.py")
regenerate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(regenerate)

PAIRS = list(regenerate.golden_pairs())


def test_every_shipped_score_has_a_golden_file():
    assert len(PAIRS) >= 9
    missing = [str(g) for _, g in PAIRS if not g.exists()]
    assert not missing, f"missing golden files {missing}: run tests/golden/regenerate.py"


@pytest.mark.parametrize("mid, golden", PAIRS, ids=[m.stem for m, _ in PAIRS])
def test_golden(mid, golden):
    result = compile_score(mid, CompileOptions(**regenerate.OPTIONS.get(mid.stem, {})))
    expected = golden.read_text(encoding="ascii")
    assert result.script == expected, f"{golden.name} differs: if intended, run tests/golden/regenerate.py"
