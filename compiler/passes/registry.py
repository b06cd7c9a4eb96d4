"""The passes of the pipeline, in order, by name: --dump-ir-after, the pass timer and the per-pass
golden IR tests (tests/passes) read them here. Every pass has the interface of compiler.passes.base.Pass.

A module without dependencies: the command line reads PASS_NAMES without loading the compiler
(README, Start-up); a pass's class is imported only when it is asked for.
"""
from __future__ import annotations

# (name, "module:class"): the order the driver runs them in. The sizing rounds (passes/sizing.py)
# run strokes, crossings and timing in rounds to a fixed point; the others run once a plan.
PIPELINE: tuple[tuple[str, str], ...] = (
    ("frontend", "compiler.passes.frontend:ReadScore"),
    ("strings", "compiler.passes.strings:AssignStrings"),
    ("bowing", "compiler.passes.bowing:AssignBowing"),
    ("dynamics", "compiler.passes.dynamics:AssignDynamics"),
    ("strokes", "compiler.passes.stroke_sizing:SizeStrokes"),
    ("crossings", "compiler.passes.crossings:InsertTransitions"),
    ("timing", "compiler.passes.timing:ScheduleTiming"),
    ("lowering", "compiler.passes.lowering:Lower"),
)
PASS_NAMES: tuple[str, ...] = tuple(name for name, _ in PIPELINE)


def pass_class(name: str) -> type:
    """The class of the pass called `name` (imported now)."""
    for entry, where in PIPELINE:
        if entry == name:
            import importlib

            module, cls = where.split(":")
            return getattr(importlib.import_module(module), cls)
    raise KeyError(f"no pass {name!r}; valid: {', '.join(PASS_NAMES)}")
