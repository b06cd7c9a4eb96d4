"""The registry drives the pipeline: every pass has one interface, one file, and the order of the
registry is the order of the stages; run_pass verifies what a pass made."""
from __future__ import annotations

import inspect
from dataclasses import dataclass, is_dataclass
from pathlib import Path

import pytest

from compiler.errors import Diagnostic, IRVerificationError, Level
from compiler.ir.performance import Performance, Stage
from compiler.passes.base import PassContext, PassResult, run_pass
from compiler.passes.registry import PASS_NAMES, PIPELINE, pass_class

ROOT = Path(__file__).resolve().parents[2]


def test_the_command_line_offers_the_registry_s_passes():
    assert PASS_NAMES == tuple(n for n, _ in PIPELINE)
    assert len(set(PASS_NAMES)) == len(PASS_NAMES)


@pytest.mark.parametrize("name", PASS_NAMES)
def test_each_pass_is_a_frozen_dataclass_in_its_own_file_with_the_one_interface(name):
    cls = pass_class(name)
    assert is_dataclass(cls) and cls.__dataclass_params__.frozen
    assert cls.name == name
    assert Path(inspect.getfile(cls)).parent == ROOT / "compiler" / "passes"
    assert list(inspect.signature(cls.run).parameters) == ["self", cls.run.__code__.co_varnames[1], "ctx"]
    assert cls.run.__annotations__["return"] in ("PassResult", PassResult)
    assert cls.__doc__ and cls.__doc__.startswith("Needs"), f"{name}: say what it needs and guarantees"


def test_the_registry_s_order_is_the_order_of_the_stages():
    stages = [(pass_class(n).requires, pass_class(n).stage) for n in PASS_NAMES]
    performance = [(r, s) for r, s in stages if s is not None]
    assert [s for _, s in performance] == sorted(Stage)  # every stage, each made by one pass, in order
    made = None
    for (name, (requires, stage)) in zip(PASS_NAMES, stages):
        if requires is not None:
            assert requires == made, f"{name} needs {requires}, the pass before makes {made}"
        made = stage if stage is not None else made


def test_no_pass_is_named_twice_in_the_files():
    """One pass a file: no file of compiler/passes defines two pass classes."""
    files = [pass_class(n).__module__ for n in PASS_NAMES]
    assert len(set(files)) == len(files)


@dataclass(frozen=True)
class _Drops:
    """Needs strings; guarantees nothing it claims: drops every note's string (run_pass must refuse it)."""

    name = "drops"
    requires = Stage.STRINGS
    stage = Stage.STRINGS

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        from dataclasses import replace

        items = tuple(replace(i, string=None) if hasattr(i, "string") else i for i in perf.items)
        return PassResult(replace(perf, items=items), (Diagnostic(Level.INFO, "dropped", "every string"),))


def test_run_pass_verifies_returns_diagnostics_and_tells_the_observer(midi):
    from compiler.passes.frontend import ReadScore
    from compiler.passes.strings import AssignStrings
    from compiler.resources import default_target
    from compiler.rig import load_rig

    ctx = PassContext(load_rig(default_target()))
    seen, diags = [], []
    score = run_pass(ReadScore(), str(midi([(0.0, 1.0, 50), (1.0, 1.0, 57)])), ctx, diags,
                     lambda name, a, b, t0: seen.append((name, type(a).__name__, type(b).__name__)))
    perf = run_pass(AssignStrings(), score, ctx, diags, lambda name, a, b, t0: seen.append((name, a is score)))
    assert seen == [("frontend", "str", "Score"), ("strings", True)]
    with pytest.raises(IRVerificationError, match="no string"):
        run_pass(_Drops(), perf, ctx, diags)
    dropped = run_pass(_Drops(), perf, ctx, diags, verify=False)  # an estimated round's IR is not verified
    assert all(pn.string is None for pn in dropped.notes) and diags[-1].code == "dropped"
