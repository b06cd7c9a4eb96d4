"""The one interface of every pass, and `run_pass`, which runs one for the driver.

A pass is a frozen dataclass in its own file of compiler/passes/, its options as fields, with
`name` (its entry in compiler.passes.registry), `requires` (the Stage its input has reached; None:
a Score, or a path for the frontend), `stage` (what it guarantees; None: the IR verifies without
one) and `run(ir, ctx) -> PassResult`, its diagnostics returned as data. `run_pass` verifies what
a pass made and tells the driver (its time, its IR for --dump-ir-after) through an observer.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from compiler.errors import Diagnostic
    from compiler.rig import Rig


@dataclass(frozen=True)
class PassContext:
    """What every pass may read besides its IR and its options: the rig, and the profile."""

    rig: Rig
    profile: str = "default"


@dataclass(frozen=True)
class PassResult:
    """A pass's output IR and the diagnostics it raised, in order."""

    ir: Any
    diagnostics: tuple[Diagnostic, ...] = ()


class Pass(Protocol):
    name: str
    requires: Any  # compiler.ir.performance.Stage | None
    stage: Any  # compiler.ir.performance.Stage | None

    def run(self, ir: Any, ctx: PassContext) -> PassResult: ...


# (pass name, its input IR, its output IR, perf_counter() when it started): the driver's timer and
# --dump-ir-after, and the per-pass golden IR tests (tests/passes)
Observer = Callable[[str, Any, Any, float], None]


def run_pass(p: Pass, ir: Any, ctx: PassContext, diags: list[Diagnostic] | None = None,
             observe: Observer | None = None, verify: bool = True) -> Any:
    """Run one pass: its IR verified at the pass's stage (unless verify is False: an estimated
    sizing round, whose IR only yields bow times), its diagnostics appended to `diags`, and the
    observer told. Returns the pass's IR."""
    t0 = time.perf_counter()
    res = p.run(ir, ctx)
    if verify:
        if p.stage is None:
            res.ir.verify()
        else:
            res.ir.verify(p.stage)
    if diags is not None:
        diags.extend(res.diagnostics)
    if observe is not None:
        observe(p.name, ir, res.ir, t0)
    return res.ir
