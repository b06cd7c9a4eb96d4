"""The sizing rounds: needs dynamics; guarantees timing, strokes sized by how long the bow is really drawn.

The timing pass knows how long each note's bow is drawn only once the crossings are placed, and
stroke sizing needs it first: strokes, crossings and timing run in rounds to a fixed point with
estimated transition times (EstimatingTimer), the bowing search again on those bow times, then one
exact round timed by the planner itself and verified. The tempo search (compiler.tempo_search)
makes the same rounds at its trial scales.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from compiler.errors import Diagnostic
from compiler.frontend.bowings import Bowings
from compiler.ir.performance import Performance, Stage
from compiler.legato.rolls import geometry_of
from compiler.options import CompileOptions, roll_policy
from compiler.passes.bowing import AssignBowing, searches
from compiler.passes.crossings import InsertTransitions
from compiler.passes.dynamics import AssignDynamics
from compiler.passes.base import Observer, PassContext, PassResult, run_pass
from compiler.passes.stroke_sizing import SizeStrokes
from compiler.passes.timing import ScheduleTiming
from compiler.planning import EstimatingTimer, Planner

MAX_SIZING_ROUNDS = 4
# Rounds of the bowing search on the sizing rounds' bow times (each with one estimated sizing round),
# until its choices repeat.
REBOW_ROUNDS = 3
SIZING_TOLERANCE_S = 0.002

BowTimes = tuple[float, ...]  # per note, how long its bow is drawn [s]


@dataclass(frozen=True)
class SizingRounds:
    """Needs dynamics; guarantees timing: the sizing rounds (`size`), the bowing search again on their
    bow times and the exact round (`exact_round`), whose diagnostics are the pass's."""

    planner: Planner
    opts: CompileOptions
    bowings: Bowings | None = None
    observe: Observer | None = field(default=None, compare=False)  # each round's passes, as they run
    name = "sizing"
    requires = Stage.DYNAMICS
    stage = Stage.TIMING

    def run(self, played: Performance, ctx: PassContext) -> PassResult:
        bow_time, _ = size(played, self.planner, ctx, self.opts, self.observe)
        diags: list[Diagnostic] = []
        perf = exact_round(played, bow_time, self.bowings, self.planner, ctx, self.opts, self.observe, diags)
        return PassResult(perf, tuple(diags))


def exact_round(played: Performance, bow_time: BowTimes | None, bowings: Bowings | None, planner: Planner,
                ctx: PassContext, opts: CompileOptions, observe: Observer | None, diags: list[Diagnostic],
                plan_rolls: bool = True) -> Performance:
    """After the sizing rounds: the bowing search again on their bow times, the forces for the speeds
    the strokes reach in them, and the round timed by the planner itself (the compile's plan, and the
    tempo search's confirmation of a scale: one function, so the two cannot differ)."""
    bowed, bow_time = rebowed(played, bow_time, bowings, planner, ctx, opts, observe)
    if bow_time is not None:  # its diagnostics are the first dynamics run's
        bowed = run_pass(AssignDynamics(bow_time_s=bow_time), bowed, ctx, None, observe)
    return size_and_time(bowed, bow_time, planner, ctx, opts, observe, diags, plan_rolls=plan_rolls)


def bow_times(perf: Performance) -> BowTimes:
    return tuple(pn.sounding.duration_s for pn in perf.notes)


def size_and_time(bowed: Performance, bow_time: BowTimes | None, timer, ctx: PassContext, opts: CompileOptions,
                  observe: Observer | None, diags: list[Diagnostic], verify: bool = True,
                  plan_rolls: bool | None = None) -> Performance:
    """Strokes, transitions and timing; verify=False only for an estimated sizing round. plan_rolls
    (default: verify): give the rolls their RollPlans. A roll takes no time on the score's clock, so
    its plan changes no time; only lowering reads it, and the double-stop bands it needs cost most of
    a trial plan (an estimated round, or the tempo search's) with rolls."""
    perf = bowed
    planner = timer.planner if isinstance(timer, EstimatingTimer) else timer
    rolls = roll_policy(opts)
    geometry = geometry_of(planner) if rolls.enabled else None
    planned = geometry if (verify if plan_rolls is None else plan_rolls) else None
    for p in (SizeStrokes(bow_time, planner, rolls, geometry, presses=opts.motion == "moves"),
              InsertTransitions(rolls, geometry),
              ScheduleTiming(timer, opts.timing, planned, opts.motion)):
        perf = run_pass(p, perf, ctx, diags, observe, verify=verify)
    return perf


def size(bowed: Performance, planner: Planner, ctx: PassContext, opts: CompileOptions,
         observe: Observer | None) -> tuple[BowTimes | None, Performance]:
    """The sizing rounds: (the bow times the exact round sizes strokes by, the last estimated round).

    Strokes are sized by how long the bow is really drawn, which the timing pass knows only
    after the crossings are placed: iterate to a fixed point with estimated transition times."""
    bow_time: BowTimes | None = None
    estimate = EstimatingTimer(planner)
    for k in range(MAX_SIZING_ROUNDS):
        perf = size_and_time(bowed, bow_time, estimate, ctx, opts, observe, [], verify=False)
        new = bow_times(perf)
        converged = bow_time is not None and max(abs(a - b) for a, b in zip(new, bow_time)) < SIZING_TOLERANCE_S
        if k == MAX_SIZING_ROUNDS - 1 or converged:
            break
        bow_time = new
    return bow_time, perf


def rebowed(bowed: Performance, bow_time: BowTimes | None, bowings: Bowings | None, planner: Planner,
            ctx: PassContext, opts: CompileOptions,
            observe: Observer | None) -> tuple[Performance, BowTimes | None]:
    """The bowing search again on the bow times of the sizing rounds (a crossing takes its time from the
    note before it, and that note's stroke shrinks: the bow's places the search budgets by move); where
    its choices change, one estimated round gives the new bowing's bow times, up to REBOW_ROUNDS."""
    if bow_time is None or not searches(bowed, ctx.rig):
        return bowed, bow_time
    for _ in range(REBOW_ROUNDS):
        again = run_pass(AssignBowing(bowings, bow_time_s=bow_time), bowed, ctx, None, observe)
        if [pn.bow_mark for pn in again.notes] == [pn.bow_mark for pn in bowed.notes]:
            return again, bow_time
        bowed = again
        bow_time = bow_times(size_and_time(again, bow_time, EstimatingTimer(planner), ctx, opts, observe, [],
                                           verify=False))
    return bowed, bow_time
