"""The passes up to timing, driven by the registry: the plan a compile at opts.tempo_scale makes.

Shared by the driver (compiler.driver) and the tempo search (compiler.tempo_search), which plans
as a compile at each trial scale would.
"""
from __future__ import annotations

from pathlib import Path

from compiler.errors import Diagnostic
from compiler.frontend.bowings import Bowings
from compiler.ir.performance import Performance
from compiler.ir.score import Score
from compiler.options import CompileOptions
from compiler.passes.bowing import AssignBowing
from compiler.passes.dynamics import AssignDynamics
from compiler.passes.frontend import ReadScore
from compiler.passes.base import Observer, PassContext, run_pass
from compiler.passes.sizing import SizingRounds
from compiler.passes.strings import AssignStrings
from compiler.planning import Planner
from compiler.rig import Rig


def context(opts: CompileOptions, rig: Rig) -> PassContext:
    return PassContext(rig, opts.profile)


def front(score_path: str | Path, opts: CompileOptions, rig: Rig, bowings: Bowings | None,
          diags: list[Diagnostic], observe: Observer | None) -> tuple[Score, Performance]:
    """Frontend, strings, bowing and dynamics, verified after each pass."""
    ctx = context(opts, rig)
    score = run_pass(ReadScore(opts.track, opts.part, opts.chords, opts.tempo_scale), score_path, ctx, diags, observe)
    perf = score
    for p in (AssignStrings(), AssignBowing(bowings), AssignDynamics()):
        perf = run_pass(p, perf, ctx, diags, observe)
    return score, perf


def plan(score_path: str | Path, opts: CompileOptions, rig: Rig, bowings: Bowings | None, planner: Planner,
         diags: list[Diagnostic], observe: Observer | None) -> tuple[Score, Performance]:
    """Every pass up to timing, verified after each one (the estimated sizing rounds' IR only
    yields bow times, and is not): the plan a compile at opts.tempo_scale makes."""
    score, played = front(score_path, opts, rig, bowings, diags, observe)
    # its rounds' passes verify (and are observed) as they run
    timed = run_pass(SizingRounds(planner, opts, bowings, observe), played, context(opts, rig), diags,
                     verify=False)
    return score, timed
