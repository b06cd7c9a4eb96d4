"""The compile pipeline: MIDI -> score -> performance -> motion -> URScript.

The driver runs the passes in order, verifies the IR after each one, can
dump it after any pass, and times them. It raises CelloccError on bad input
and returns diagnostics as data; it never chooses an exit status.
"""
from __future__ import annotations

import gc
import math
import statistics
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from compiler import __version__, bowing_search, contract
from compiler.backend import urscript
from compiler.checks import MotionCheck, check_motion
from compiler.choices import (CROSSING_CHOICES, DEFAULT_CROSSINGS, DEFAULT_MOTION, MOTION_CHOICES, PASS_NAMES,
                              PROFILES)
from compiler.errors import CelloccError, Diagnostic, Level, TimingError
from compiler.frontend.bowings import load_bowings
from compiler.frontend.midi import MIN_TEMPO_SCALE
from compiler.frontend.score_file import read_score
from compiler.ir.common import String, note_name
from compiler.ir.dump import dump
from compiler.ir.motion import MotionProgram
from compiler.ir.performance import Performance, Stage, TransitionKind
from compiler.ir.score import Score, ScoreNote
from compiler.passes.bowing import AssignBowing, searches
from compiler.passes.crossings import InsertTransitions
from compiler.legato.rolls import RollPolicy, geometry_of
from compiler.passes.dynamics import AssignDynamics
from compiler.passes.lowering import Lower, RollsTooFast, stroke_places
from compiler.passes.stroke_sizing import SizeStrokes
from compiler.passes.strings import AssignStrings
from compiler.passes.timing import REPORT_THRESHOLD_S, ScheduleTiming, summarise
from compiler.kinematics.ur5e import MANIPULABILITY_MIN_M3
from compiler.planning import STROKE_RAMP_FRACTION, STROKE_RAMP_MAX_S, EstimatingTimer, Planner
from compiler.resources import default_target
from compiler.rig import Rig, load_rig
from compiler.timing.bounds import trapezoid_time

MAX_SIZING_ROUNDS = 4
# Rounds of the bowing search on the sizing rounds' bow times (each with one estimated sizing round),
# until its choices repeat.
REBOW_ROUNDS = 3
SIZING_TOLERANCE_S = 0.002
# The tempo search's bounds: sizing rounds, in notes (every grid point of a piece of up to about
# 200 notes; 10-50 of a 2,000-note one), and exact rounds.
MAX_SCAN_NOTE_ROUNDS = 100_000
MAX_TEMPO_REPLANS = 6
# A glance (one sizing round from the bow times of the grid point above) whose latest note is
# at most this late is worth the compile's own sizing rounds; rounds whose latest note is at
# most CANDIDATE_LATENESS_S late are worth the exact round (anchor times are off by some ms).
GLANCE_LATENESS_S = 0.15
CANDIDATE_LATENESS_S = 0.02
# The crossing floors' places of the bow at each end, and the allowance for places between them.
FLOOR_PLACES = 41
FLOOR_MARGIN = 0.02
# Up to this many late notes, the tempo diagnostic also offers to keep the tempo and let them be late.
LOCAL_LATE_NOTES = 3
# Plans with rolls lifted where a phrase's trajectory was too fast, at most (each lifts them all at once).
MAX_ROLL_REPLANS = 4


@dataclass(frozen=True)
class CompileOptions:
    target: str | None = None
    bowings: str | None = None
    profile: str = "default"
    track: str | None = None
    part: str | None = None  # MusicXML
    chords: str = "error"
    timing: str = "recover"
    tempo_scale: float = 1.0
    dump_ir_after: str | None = None
    refuse_large: bool = False
    checks: bool = True  # False only for benchmarks: skips the motion, clearance and torque checks
    motion: str = DEFAULT_MOTION  # legato: one Trajectory per phrase; moves: rest-to-rest moves
    crossings: str = DEFAULT_CROSSINGS  # roll: adjacent strings in contact (with --motion legato); lift
    # the compile's own: notes before which a roll was too fast for the arm and is lifted instead
    no_roll_before: frozenset[int] = frozenset()


def roll_policy(opts: CompileOptions) -> RollPolicy:
    """Rolls where the motion can play them: --motion legato, --crossings roll, not profile paper
    (the rest-to-rest rolls of --motion moves are the roll branch's)."""
    return RollPolicy(enabled=opts.motion == "legato" and opts.crossings == "roll" and opts.profile != "paper",
                      forbidden=opts.no_roll_before)


@dataclass
class CompileResult:
    script: str
    report: dict
    diagnostics: list[Diagnostic]
    dumps: list[tuple[str, str]] = field(default_factory=list)
    pass_seconds: dict[str, float] = field(default_factory=dict)
    performance: Performance | None = None
    motion: MotionProgram | None = None


@contextmanager
def _no_cycle_collection():
    """The compile makes and drops hundreds of thousands of small IR objects, all freed by
    reference counting; the cyclic collector's passes over them cost 5-8 % of a compile. It is
    paused while compiling and runs again afterwards."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def compile_score(score_path: str | Path, opts: CompileOptions = CompileOptions(),
                  on_dump: Callable[[str, str], None] | None = None) -> CompileResult:
    """Compile a MIDI file into a URScript program and its report."""
    with _no_cycle_collection():
        return _compile(score_path, opts, on_dump)


def _compile(score_path: str | Path, opts: CompileOptions,
             on_dump: Callable[[str, str], None] | None) -> CompileResult:
    if opts.profile not in PROFILES:
        raise CelloccError(f"unknown profile {opts.profile!r}; valid: {', '.join(PROFILES)}")
    if opts.motion not in MOTION_CHOICES:
        raise CelloccError(f"unknown --motion {opts.motion!r}; valid: {', '.join(MOTION_CHOICES)}")
    if opts.crossings not in CROSSING_CHOICES:
        raise CelloccError(f"unknown --crossings {opts.crossings!r}; valid: {', '.join(CROSSING_CHOICES)}")
    if opts.dump_ir_after is not None and opts.dump_ir_after not in PASS_NAMES:
        raise CelloccError(f"--dump-ir-after {opts.dump_ir_after!r}: no such pass; valid: {', '.join(PASS_NAMES)}")
    diags: list[Diagnostic] = []
    dumps: list[tuple[str, str]] = []
    timings: dict[str, float] = {}

    latest: dict[str, object] = {}

    def after(name: str, ir, t0: float) -> None:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0
        latest[name] = ir  # the sizing rounds repeat passes: the last round's IR is dumped

    rig = load_rig(opts.target or default_target())
    bowings = load_bowings(opts.bowings) if opts.bowings else None

    planner = Planner(rig, opts.profile, checks=opts.checks)
    fallbacks: list[Diagnostic] = []
    builds: dict = {}  # the phrases' trajectories by their content (passes.lowering.phrase_build)
    for attempt in range(MAX_ROLL_REPLANS + 1):
        diags = list(fallbacks)
        try:
            score, perf = _plan(score_path, opts, rig, bowings, planner, diags, after)
        except CelloccError as exc:
            if not opts.no_roll_before or opts.no_roll_before == frozenset(range(len(score.notes))):
                raise  # the first plan, or the one without rolls: the compile's own failure
            # lifted rolls move the bow's places after them: a crossing there may have no path; lifted
            # everywhere, the places are those of a compile without rolls
            fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                        f"with the rolls too fast for the arm lifted, the plan fails ({exc.message}): "
                                        "every crossing is lifted"))
            opts = replace(opts, no_roll_before=frozenset(range(len(score.notes))))
            continue
        summary = summarise(perf, rig)
        if summary.late_notes and opts.timing == "strict":  # lifting rolls only adds time: refused now
            search = search_tempo_scale(score_path, opts, rig, bowings, planner, perf)
            late = summary.late
            listing = ", ".join(f"note {pn.note.index} (bar {pn.note.bar} beat {pn.note.beat:g}) "
                                f"{lat * 1000:.0f} ms late" for pn, lat in late[:8])
            more = f" and {len(late) - 8} more" if len(late) > 8 else ""
            raise TimingError(f"{len(late)} notes cannot start on time: {listing}{more}; "
                              f"{search.hint() + _local_alternative(late, opts.timing)}",
                              path=str(score_path), where=late[0][0].note.where)
        tempo_at = len(diags)  # the tempo diagnostic's place, once the plan that is lowered is known

        t0 = time.perf_counter()
        try:
            prog = Lower(planner, opts.motion, builds).run(perf, rig, diags)
        except RollsTooFast as exc:
            if attempt == MAX_ROLL_REPLANS:
                raise  # internal: the last plan has no roll
            for n in sorted(exc.before_notes):
                fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                            f"the roll to {score.notes[n].name} is lifted instead: {exc.why[n]}",
                                            score.notes[n].where))
            # each plan lifts the rolls found too fast; the last lifts every one (new places bring new rolls)
            last = attempt == MAX_ROLL_REPLANS - 1
            forbid = frozenset(range(len(score.notes))) if last else opts.no_roll_before | exc.before_notes
            if last:
                fallbacks.append(Diagnostic(Level.INFO, "legato-fallback",
                                            f"after {MAX_ROLL_REPLANS} plans with rolls too fast for the arm, "
                                            "every crossing is lifted"))
            opts = replace(opts, no_roll_before=forbid)
            continue
        break
    prog = replace(prog, name=urscript.program_name(Path(score_path).stem))
    prog.verify()
    after("lowering", prog, t0)
    # the tempo search runs once, on the plan that is lowered (a plan whose rolls were too fast is not)
    held_scale: float | None = opts.tempo_scale
    search: TempoSearch | None = None
    if summary.late_notes:
        search = search_tempo_scale(score_path, opts, rig, bowings, planner, perf)
        held_scale = search.scale
        late = summary.late
        diags.insert(tempo_at, Diagnostic(
            Level.WARNING, "tempo",
            f"{len(late)} notes start late (at most {summary.max_lateness_s * 1000:.0f} ms"
            f"{', not recovered by the end' if summary.end_lateness_s > REPORT_THRESHOLD_S else ', each recovered'}"
            f"); {search.hint() + _local_alternative(late, opts.timing)}"))
    diags += planner.lift_diagnostics(perf.lifts)  # only where the program lifts

    if opts.dump_ir_after is not None:
        text = dump(latest[opts.dump_ir_after])
        dumps.append((opts.dump_ir_after, text))
        if on_dump:
            on_dump(opts.dump_ir_after, text)

    t0 = time.perf_counter()
    check = (check_motion(prog, perf, planner, rig) if opts.checks
             else MotionCheck(float("nan"), float("nan"), float("nan"), 0, None, float("nan")))
    timings["checks"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    table = note_table(perf, prog, planner)
    header, notes = _header(score_path, score, rig, perf, prog, opts, table)
    script = urscript.render(prog, header, urscript.event_lines(), notes, diags, refuse_large=opts.refuse_large)
    timings["backend"] = time.perf_counter() - t0
    report = build_report(score_path, score, rig, perf, prog, check, diags, opts, held_scale, planner, search)
    report["note_table"] = table
    report["roll_plans"] = attempt + 1  # plans made: the first, and one again each time rolls were too fast
    return CompileResult(script, report, diags, dumps, timings, perf, prog)


def _size_and_time(bowed: Performance, bow_time, timer, rig: Rig, opts: CompileOptions, after,
                   diags: list[Diagnostic], verify: bool = True, plan_rolls: bool | None = None) -> Performance:
    """Strokes, transitions and timing; verify=False only for an estimated sizing round. plan_rolls
    (default: verify): give the rolls their RollPlans. A roll takes no time on the score's clock, so
    its plan changes no time; only lowering reads it, and the double-stop bands it needs cost most of
    a trial plan (an estimated round, or the tempo search's) with rolls."""
    perf = bowed
    planner = timer.planner if isinstance(timer, EstimatingTimer) else timer
    rolls = roll_policy(opts)
    geometry = geometry_of(planner) if rolls.enabled else None
    planned = geometry if (verify if plan_rolls is None else plan_rolls) else None
    for p in (SizeStrokes(bow_time, planner, rolls, geometry), InsertTransitions(rolls, geometry),
              ScheduleTiming(timer, opts.timing, planned, opts.motion)):
        t0 = time.perf_counter()
        perf = p.run(perf, rig, diags)
        if verify:
            perf.verify(p.stage)
        after(p.name, perf, t0)
    return perf


def _bowed(score_path, opts: CompileOptions, rig: Rig, bowings, diags: list[Diagnostic],
           after: Callable[[str, object, float], None]) -> tuple[Score, Performance]:
    """Frontend, strings and bowing, verified after each pass."""
    t0 = time.perf_counter()
    score, fe_diags = read_score(score_path, track=opts.track, part=opts.part, chords=opts.chords,
                                 tempo_scale=opts.tempo_scale, limits=rig.score_limits)
    diags += fe_diags
    score.verify()
    after("frontend", score, t0)
    t0 = time.perf_counter()
    perf = AssignStrings().run(score, rig, opts.profile, diags)
    perf.verify(Stage.STRINGS)
    after("strings", perf, t0)
    t0 = time.perf_counter()
    bowed = AssignBowing(bowings).run(perf, rig, diags)
    bowed.verify(Stage.BOWING)
    after("bowing", bowed, t0)
    t0 = time.perf_counter()
    played = AssignDynamics().run(bowed, rig, diags)
    played.verify(Stage.DYNAMICS)
    after("dynamics", played, t0)
    return score, played


def _plan(score_path, opts: CompileOptions, rig: Rig, bowings, planner: Planner, diags: list[Diagnostic],
          after: Callable[[str, object, float], None]) -> tuple[Score, Performance]:
    """Every pass up to timing, verified after each one (the estimated sizing rounds' IR only
    yields bow times, and is not): the plan a compile at opts.tempo_scale makes."""
    score, bowed = _bowed(score_path, opts, rig, bowings, diags, after)
    bow_time, _ = _size(bowed, planner, rig, opts, after)
    bowed, bow_time = _rebowed(bowed, bow_time, bowings, planner, rig, opts, after)
    return score, _time_exactly(bowed, bow_time, planner, rig, opts, diags, after)


def _rebowed(bowed: Performance, bow_time, bowings, planner: Planner, rig: Rig, opts: CompileOptions,
             after: Callable[[str, object, float], None]) -> tuple[Performance, tuple[float, ...] | None]:
    """The bowing search again on the bow times of the sizing rounds (a crossing takes its time from the
    note before it, and that note's stroke shrinks: the bow's places the search budgets by move); where
    its choices change, one estimated round gives the new bowing's bow times, up to REBOW_ROUNDS."""
    if bow_time is None or not searches(bowed, rig):
        return bowed, bow_time
    for _ in range(REBOW_ROUNDS):
        t0 = time.perf_counter()
        again = AssignBowing(bowings, bow_time_s=bow_time).run(bowed, rig, [])
        again.verify(Stage.BOWING)
        after("bowing", again, t0)
        if [pn.bow_mark for pn in again.notes] == [pn.bow_mark for pn in bowed.notes]:
            return again, bow_time
        bowed = again
        bow_time = _bow_times(_size_and_time(again, bow_time, EstimatingTimer(planner), rig, opts, after, [],
                                             verify=False))
    return bowed, bow_time


def _size(bowed: Performance, planner: Planner, rig: Rig, opts: CompileOptions,
          after: Callable[[str, object, float], None]) -> tuple[tuple[float, ...] | None, Performance]:
    """The sizing rounds: (the bow times the exact round sizes strokes by, the last estimated round).

    Strokes are sized by how long the bow is really drawn, which the timing pass knows only
    after the crossings are placed: iterate to a fixed point with estimated transition times."""
    bow_time: tuple[float, ...] | None = None
    estimate = EstimatingTimer(planner)
    for k in range(MAX_SIZING_ROUNDS):
        perf = _size_and_time(bowed, bow_time, estimate, rig, opts, after, [], verify=False)
        new = _bow_times(perf)
        converged = bow_time is not None and max(abs(a - b) for a, b in zip(new, bow_time)) < SIZING_TOLERANCE_S
        if k == MAX_SIZING_ROUNDS - 1 or converged:
            break
        bow_time = new
    return bow_time, perf


def _time_exactly(bowed: Performance, bow_time, planner: Planner, rig: Rig, opts: CompileOptions,
                  diags: list[Diagnostic], after: Callable[[str, object, float], None],
                  plan_rolls: bool = True) -> Performance:
    """The last round, timed by the planner itself and verified (the rolls planned unless plan_rolls
    is False: a trial plan of the tempo search, whose times are all it needs)."""
    round_diags: list[Diagnostic] = []
    perf = _size_and_time(bowed, bow_time, planner, rig, opts, after, round_diags, plan_rolls=plan_rolls)
    diags += round_diags
    return perf


def _bow_times(perf: Performance) -> tuple[float, ...]:
    return tuple(pn.sounding.duration_s for pn in perf.notes)


def crossing_floors_s(planner: Planner, pairs) -> dict[tuple[String, String], float]:
    """A floor [s] under every crossing the planner can make between each (from, to) pair of
    strings: the joint travel between the seated bows, each joint alone at the rig's full speed
    and acceleration limits, rest to rest (every transition stops at both ends; a lift only adds
    travel), least over FLOOR_PLACES places of the bow at each end, less FLOOR_MARGIN for the
    places between the samples."""
    lim = planner.rig.limits
    places = np.linspace(0.0, 1.0, FLOOR_PLACES)
    seated: dict = {}
    for x in {x for pair in pairs for x in pair}:  # a string, or (string, a double stop's second string or None)
        st, partner = x if isinstance(x, tuple) else (x, None)
        qs = []
        for u in places:
            try:
                qs.append(planner.q_at(planner.pose_on(st, float(u), partner=partner), planner.q_ref(st), "tempo floor"))
            except CelloccError:  # a place the bow cannot reach is one no plan uses
                continue
        seated[x] = np.array(qs).reshape(-1, 6)
    floors = {}
    for a, b in pairs:
        if not (len(seated[a]) and len(seated[b])):
            continue
        travel = seated[b][None, :, :] - seated[a][:, None, :]
        t = trapezoid_time(travel, lim.joint_speed_max_rad_s, lim.joint_accel_max_rad_s2).max(axis=-1)
        floors[(a, b)] = float(t.min()) * (1.0 - FLOOR_MARGIN)
    return floors


@dataclass(frozen=True)
class TempoCeiling:
    """Above `scale` no plan can hold every onset: the crossing before `note` has at most
    `gap_s` at the compile's scale and needs at least `floor_s` at any scale."""

    scale: float
    note: ScoreNote
    gap_s: float
    floor_s: float


def tempo_ceiling(perf: Performance, planner: Planner) -> TempoCeiling | None:
    """The proven ceiling of the tempo search, from the crossings' floors (crossing_floors_s).
    Every string change is a crossing at every tempo, and a note is late when the time from the
    onset before it, less the part of that note that must sound, is shorter than the crossing."""
    rig = planner.rig
    crossings = [t for t in perf.transitions if t.kind is TransitionKind.CROSSING]
    def ends(t):  # what the bow leaves and lands on: a string, with a double stop's second string
        return (t.from_string, t.from_double_stop), (t.to_string, t.to_double_stop)

    floors = crossing_floors_s(planner, {ends(t) for t in crossings})
    fmin = rig.bowing.min_sounding_fraction
    best: TempoCeiling | None = None
    for tr in crossings:
        if floors.get(ends(tr), 0.0) <= 0.0:  # unreachable, or (a double stop's roll) no floor above 0
            continue
        nxt, prv = perf.score.notes[tr.before_note], perf.score.notes[tr.before_note - 1]
        # two ticks of slack for the onsets' rounding to the tick grid
        gap = nxt.onset_s - prv.onset_s - fmin * prv.duration_s + 2 * rig.limits.control_period_s
        floor = floors[ends(tr)]
        scale = perf.score.tempo_scale * max(gap, 0.0) / floor
        if best is None or scale < best.scale:
            best = TempoCeiling(scale, nxt, gap, floor)
    return best


@dataclass(frozen=True)
class TempoSearch:
    """What the tempo search found, and how far it looked (README, Tempo proposals).

    The grid is every hundredth below the compile's tempo scale, down to MIN_TEMPO_SCALE.
    Points above the proven ceiling (TempoCeiling) cannot hold. From the highest point below
    it down, each point gets a glance (one sizing round from the bow times of the point above);
    within GLANCE_LATENESS_S of on time, the sizing rounds a compile at that scale makes; within
    CANDIDATE_LATENESS_S, the exact round after them, which makes it the program
    `--tempo-scale` then compiles. The first point whose exact round has no late note is the
    proposal. Feasibility is not monotone in tempo, so nothing below a point is inferred from it."""

    scale: float | None  # the highest grid point an exact round confirmed, or None
    top: float  # the grid's first point
    ceiling: TempoCeiling | None
    judged_to: float  # the lowest grid point judged (each from the ceiling down to here)
    estimates: int  # grid points judged at a glance (one sizing round)
    sized: int  # of those, points also judged by the sizing rounds a compile there makes
    replans: int  # exact rounds (each timing every transition of the piece exactly)
    jumped: tuple[tuple[float, float], ...]  # (from, to): grid points from one to the other not judged
    stopped: str | None  # why the search ended without a proposal

    @property
    def first(self) -> float:
        """The first grid point judged."""
        if self.ceiling is None or self.ceiling.scale >= self.top:
            return self.top
        return math.floor(self.ceiling.scale * 100 + 1e-9) / 100

    def hint(self) -> str:
        """One clause for the diagnostics."""
        parts = []
        if self.first < self.top:
            c = self.ceiling
            parts.append(f"above {_fmt_scale(self.first)} the crossing before note {c.note.index} (bar {c.note.bar} "
                         f"beat {c.note.beat:g}) cannot fit: it takes at least {c.floor_s * 1000:.0f} ms")
        last = self.scale if self.scale is not None else self.judged_to - 0.01
        if self.jumped:  # the points judged late end above the first one not tried
            last = self.jumped[0][0]
        if last < self.first:
            parts.append(f"{_fmt_scale(self.first)}-{_fmt_scale(last + 0.01)} are late")
        if self.jumped:
            parts.append("not tried: " + ", ".join(f"{_fmt_scale(a)}-{_fmt_scale(b)}" for a, b in self.jumped))
        parts.append(f"{self.estimates} points judged, {self.sized} sized as compiled, {self.replans} timed exactly")
        how = "; ".join(parts)
        if self.scale is not None:  # the proposal last, where it is easy to find and copy
            highest = "the highest found" if self.jumped else "the highest"
            return (f"tempo search on a 0.01 grid: {how}; {highest}: every onset holds at "
                    f"--tempo-scale {_fmt_scale(self.scale)}")
        return (f"no tempo scale from {_fmt_scale(self.top)} down to {_fmt_scale(self.judged_to)} holds every onset "
                f"({self.stopped}: {how})")

    def to_json(self) -> dict:
        c = self.ceiling
        return {"scale": self.scale, "grid_step": 0.01, "top": self.top, "first": self.first,
                "ceiling": None if c is None else {"scale": round(c.scale, 4), "note": c.note.index,
                                                   "gap_s": round(c.gap_s, 6), "floor_s": round(c.floor_s, 6)},
                "judged_to": self.judged_to, "estimates": self.estimates, "sized": self.sized,
                "exact_replans": self.replans,
                "not_tried": [list(j) for j in self.jumped], "stopped": self.stopped}


def search_tempo_scale(score_path, opts: CompileOptions, rig: Rig, bowings, planner: Planner,
                       perf: Performance) -> TempoSearch:
    """The highest tempo scale on the grid (TempoSearch) at which the plan a compile makes has
    no late note, below the compile's own plan `perf`. The work is bounded: sizing rounds by
    MAX_SCAN_NOTE_ROUNDS notes in all, exact rounds by MAX_TEMPO_REPLANS. When the rounds run
    out, the search jumps to the first-order bound of the last plan (the scale at which its
    transitions would fit) and says which grid points it did not try."""
    top_k = math.floor(opts.tempo_scale * 100 - 1e-6)
    low_k = math.ceil(MIN_TEMPO_SCALE * 100 - 1e-6)
    ceiling = tempo_ceiling(perf, planner)
    k = top_k if ceiling is None else min(top_k, math.floor(ceiling.scale * 100 + 1e-9))
    limit = opts.tempo_scale * summarise(perf, rig).max_tempo_scale
    note_rounds = estimates = sized = replans = 0
    seed, seed_scale = _bow_times(perf), opts.tempo_scale
    jumped: list[tuple[float, float]] = []
    judged_to = k / 100
    stopped: str | None = None

    def found(scale: float | None, why: str | None = None) -> TempoSearch:
        return TempoSearch(scale, top_k / 100, ceiling, judged_to, estimates, sized, replans, tuple(jumped), why)

    while k >= low_k:
        scale = k / 100
        trial = replace(opts, tempo_scale=scale, dump_ir_after=None)
        try:
            _, bowed = _bowed(score_path, trial, rig, bowings, [], lambda *a: None)
            n = len(bowed.notes)
            est = None
            if note_rounds + (1 + MAX_SIZING_ROUNDS) * n <= MAX_SCAN_NOTE_ROUNDS:
                # a glance: one round from the bow times of the point above, scaled to this tempo
                ratio = seed_scale / scale
                looked = _size_and_time(bowed, tuple(b * ratio for b in seed), EstimatingTimer(planner),
                                        rig, trial, lambda *a: None, [], verify=False)
                glance = summarise(looked, rig)
                note_rounds += n
                estimates += 1
                seed, limit, candidate = _bow_times(looked), scale * glance.max_tempo_scale, False
                if glance.max_lateness_s <= GLANCE_LATENESS_S:
                    # the rounds a compile at this scale makes: deterministic, so the exact
                    # round after them below is that compile's plan
                    bow_time, est = _size(bowed, planner, rig, trial, lambda *a: None)
                    note_rounds += MAX_SIZING_ROUNDS * n
                    sized += 1
                    summary = summarise(est, rig)
                    seed, limit = _bow_times(est), scale * summary.max_tempo_scale
                    candidate = summary.max_lateness_s <= CANDIDATE_LATENESS_S
                seed_scale = scale
            else:  # out of rounds: next try where the last plan's transitions fit, no higher
                below = math.floor(limit * 100 + 1e-9)
                if below < k:
                    jumped.append((scale, (below + 1) / 100))
                    k = below
                    continue
                candidate = True
            if candidate and replans == MAX_TEMPO_REPLANS:
                stopped = f"{_fmt_scale(scale)} not timed exactly: the {MAX_TEMPO_REPLANS} exact rounds allowed were late"
                break
            judged_to = scale
            if candidate:
                if est is None:  # reached by a jump: the rounds a compile here makes
                    bow_time, est = _size(bowed, planner, rig, trial, lambda *a: None)
                replans += 1
                bowed, bow_time = _rebowed(bowed, bow_time, bowings, planner, rig, trial, lambda *a: None)
                exact = _time_exactly(bowed, bow_time, planner, rig, trial, [], lambda *a: None, plan_rolls=False)
                held = summarise(exact, rig)
                if held.late_notes == 0:
                    return found(scale)
                limit = scale * held.max_tempo_scale
        except CelloccError:  # this tempo fails in another way: not an answer
            judged_to = scale
        k -= 1
    return found(None, stopped or f"the grid ends at {_fmt_scale(MIN_TEMPO_SCALE)}")


def _local_alternative(late, policy: str) -> str:
    """Where only a few notes are late, the other choice: keep the tempo, and those notes late."""
    if len(late) > LOCAL_LATE_NOTES:
        return ""
    notes = ", ".join(f"note {pn.note.index} (bar {pn.note.bar} beat {pn.note.beat:g}) start {lat * 1000:.0f} ms late"
                      for pn, lat in late)
    return (f"; or keep this tempo and let {notes}" if policy != "strict"
            else f"; or let {notes} (--timing recover)")


def _fmt_scale(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".")


def note_table(perf: Performance, prog: MotionProgram, planner: Planner) -> list[dict]:
    """The report's `note_table`: one entry per note (what the score wrote, how it is bowed: bow speed
    between the strokes' ramps as planned, the note's force and sounding point, or the rig's defaults
    where no dynamics chose them); a double stop is two entries with one onset, each naming the other
    string in `double_stop`. The script's note table carries the same columns (one row a double stop)."""
    planned = _onsets_s(prog)
    rows = []
    for pn in perf.notes:
        n, p = pn.note, pn.playing
        if p is None:
            force = planner.bow_plan.force_n
            sp = float(planner.bow_plan.coordinates(pn.string, [pn.u_start]).sounding_point_m[0])
        else:
            force, sp = p.force_n, p.sounding_point_m
        rows.append({"index": n.index, "pitch": n.pitch, "name": note_name(n.pitch), "string": pn.string.value,
                     "bowing": pn.strokes[0].bow.value, "onset_s": round(n.onset_s, 6),
                     "duration_s": round(n.duration_s, 6), "bar": n.bar, "beat": n.beat,
                     "dynamic": None if n.dynamic is None else n.dynamic.value, "slur": n.slur,
                     "articulation": "+".join(a.value for a in n.articulations) or None,
                     "bow_speed_m_s": round(_stroke_speed_m_s(pn, planner), 4), "force_n": round(force, 4),
                     "sounding_point_m": round(sp, 5), "planned_onset_s": round(planned[n.index], 6),
                     "double_stop": None if pn.double_stop is None else pn.double_stop.value})
        if pn.double_stop is not None:  # its second note: the same onset, on the other string
            rows.append({**rows[-1], "pitch": n.double_stop_pitch, "name": note_name(n.double_stop_pitch),
                         "string": pn.double_stop.value, "double_stop": pn.string.value})
    return rows


def _stroke_speed_m_s(pn, planner: Planner) -> float:
    """The bow's planned speed between the ramps of its moves [m/s], over the note's strokes (each
    move of a stroke, lowering.stroke_places, starts and ends at rest)."""
    bow = cruise = 0.0
    for st in pn.strokes:
        places = [st.u_start] + stroke_places(planner, pn, st)
        d = st.share * pn.sounding.duration_s
        bow += st.length_m
        for a, b in zip(places, places[1:]):
            t = d * (abs(b - a) / abs(st.u_end - st.u_start) if st.u_end != st.u_start else 1.0 / (len(places) - 1))
            cruise += t - min(STROKE_RAMP_FRACTION * t, STROKE_RAMP_MAX_S)
    return bow / cruise if cruise > 0 else 0.0


def _note_rows(table: list[dict]) -> list[list[str]]:
    """The script's note table: the report's columns (contract.NOTE_COLUMNS), numbers formatted,
    names from closed vocabularies (note names, strings, enums): no text of the score's own."""
    f = urscript.fmt_num
    rows, done = [], set()
    for r in table:
        if r["index"] in done:  # a double stop's second entry: its row names the second string
            continue
        done.add(r["index"])
        rows.append([str(r["index"]), str(r["pitch"]), r["name"], r["string"], r["bowing"], f"{r['onset_s']:.6f}",
                     f"{r['duration_s']:.6f}", str(r["bar"]), f(r["beat"], 4), f"{r['planned_onset_s']:.6f}",
                     r["dynamic"] or "-", "-" if r["slur"] is None else str(int(r["slur"])), r["articulation"] or "-",
                     f(r["bow_speed_m_s"], 4), f(r["force_n"], 4), f(r["sounding_point_m"], 5)]
                    + ([] if r["double_stop"] is None else [r["double_stop"]]))
    return rows


def _header(score_path, score, rig: Rig, perf: Performance, prog: MotionProgram, opts: CompileOptions,
            table: list[dict]):
    p = prog.period_s
    planned_end = perf.notes[-1].sounding.end_s
    header = [
        ("cellocc-version", __version__),
        ("score", Path(score_path).name),
        ("score-sha256", score.source_sha256),
        ("title", urscript.sanitise_comment(score.title) or "-"),
        ("track", f"{score.track} {urscript.sanitise_comment(score.track_name) or '-'}"),
        ("target", rig.name),
        ("target-sha256", rig.sha256),
        ("profile", opts.profile),
        ("timing-policy", perf.timing_policy),
        ("tempo-scale", urscript.fmt_num(opts.tempo_scale)),
        ("duration-s", f"{planned_end:.6f}"),
        ("program-start-s", f"{prog.program_start_tick * p:.6f}"),
        ("program-duration-s", f"{prog.end_tick * p:.6f}"),
        ("start-joints-rad", urscript.fmt_vec(prog.q_start_rad)),
        ("rtde-frequency-hz", str(contract.RTDE_FREQUENCY_HZ)),
        ("rtde-fields", ",".join(contract.RTDE_FIELDS)),
        ("register-note-index", str(contract.REGISTER_NOTE_INDEX)),
        ("register-event", str(contract.REGISTER_EVENT)),
    ]
    return header, _note_rows(table)


def _onsets_s(prog: MotionProgram) -> dict[int, float]:
    """Program-clock onset of each note relative to score time 0, from its note-start mark."""
    return {m.note_index: (m.tick - prog.program_start_tick) * prog.period_s
            for m in prog.marks() if m.event in contract.NOTE_START_CODES}


def build_report(score_path, score, rig: Rig, perf: Performance, prog: MotionProgram, check: MotionCheck,
                 diags: list[Diagnostic], opts: CompileOptions, held_scale: float | None,
                 planner: Planner, search: TempoSearch | None = None) -> dict:
    onsets = _onsets_s(prog)
    errors = [abs(onsets[n.index] - n.onset_s) for n in score.notes]
    crossings = [t for t in perf.transitions if t.kind is TransitionKind.CROSSING]
    rolls = [t for t in perf.transitions if t.kind is TransitionKind.ROLL]
    ctimes = [t.span.duration_s for t in crossings]
    adjacent = [t.span.duration_s for t in crossings if abs(t.from_string.order - t.to_string.order) == 1]
    bounds = [t.lower_bound_s for t in crossings if t.lower_bound_s is not None]
    strokes = [st for pn in perf.notes for st in pn.strokes]
    splits, pen_error = _stroke_moves(perf, planner)
    summary = summarise(perf, rig)
    return {
        "cellocc_version": __version__,
        "score": {"path": str(score_path), "sha256": score.source_sha256, "notes": len(score.notes),
                  "duration_s": round(score.duration_s, 6), "tempo_scale": opts.tempo_scale},
        "target": {"name": rig.name, "path": rig.path, "sha256": rig.sha256},
        "profile": opts.profile,
        "timing_policy": perf.timing_policy,
        "notes": len(score.notes),
        "fingered_notes": sum(pn.fingered for pn in perf.notes),
        "crossings": len(crossings) + len(rolls),
        "rolls": len(rolls),  # crossings in contact (zero time on the score's clock); the rest lift
        "motion": opts.motion,
        "retakes": sum(t.kind is TransitionKind.RETAKE for t in perf.transitions),
        "rests": len(perf.rests),
        "bows": len(strokes),
        "bow_changes": sum(1 for a, b in zip(strokes, strokes[1:]) if a.bow is not b.bow),
        # down-bows on strong beats, marks kept, retakes, and why each note is bowed as it is
        "bowing": bowing_search.summary(perf, searches(perf, rig)),
        # junctions where a stroke is cut into more straight moves to keep its penetration (the
        # moves are rest to rest: the bow slows to a stop there), and the largest planned error
        "stroke_moves_split": splits,
        "max_penetration_error_m": _r(pen_error),
        "performance_duration_s": round(perf.notes[-1].sounding.end_s, 6),
        "program_duration_s": round(prog.end_tick * prog.period_s, 6),
        "max_onset_error_s": round(max(errors), 6),
        "late_notes": summary.late_notes,
        "shortened_notes": summary.shortened_notes,
        # the highest tempo scale, checked by re-planning, at which every onset holds
        "max_tempo_scale": held_scale,
        "tempo_search": None if search is None else search.to_json(),
        "crossing_time_s": {"max": _r(max(ctimes, default=None)), "median": _r(statistics.median(ctimes) if ctimes else None),
                            "adjacent_max": _r(max(adjacent, default=None))},
        "crossing_lower_bound_s": {"max": _r(max(bounds, default=None))},
        "min_clearance_m": _r(check.min_clearance_m),
        "min_body_clearance_m": _r(check.min_body_clearance_m),
        "max_joint_speed_rad_s": _r(check.max_joint_speed_rad_s),
        "max_joint_accel_rad_s2": _r(check.max_joint_accel_rad_s2),
        "max_tcp_speed_m_s": _r(check.max_tcp_speed_m_s),
        # continuous trajectories (their peaks are in the maxima above too): jerk only they have
        "trajectories": {"count": check.trajectories, "duration_s": round(check.trajectory_s, 6),
                         "max_joint_jerk_rad_s3": _r(check.max_joint_jerk_rad_s3)},
        "ik_branch_flips": check.ik_branch_flips,
        "max_torque_fraction": _r(check.max_torque_fraction),
        "min_manipulability_m3": {s.value: round(m, 6) for s, m in
                                  sorted(planner.line_manipulability.items(), key=lambda kv: kv[0].order)},
        "manipulability_threshold_m3": MANIPULABILITY_MIN_M3,
        "toppra_solves": planner.toppra_solves,
        "diagnostics": [d.to_json() for d in diags],
    }


def _stroke_moves(perf: Performance, planner: Planner) -> tuple[int, float]:
    """(extra moves, largest |penetration - planned| [m]) over the straight moves every stroke is
    lowered to (lowering.stroke_places; BowPlan.chord_errors_m at each move's samples)."""
    chords: dict[tuple, list[tuple[float, float]]] = {}  # (string, force, sounding point, partner): chords
    splits = 0
    for pn in perf.notes:
        p = pn.playing
        at = (None, None) if p is None else (max(p.force_start_n, p.force_end_n, p.attack_force_n),
                                             p.sounding_point_m)
        for st in pn.strokes:
            places = [st.u_start] + stroke_places(planner, pn, st)
            splits += len(places) - 2
            chords.setdefault((pn.string, *at, pn.double_stop), []).extend(zip(places, places[1:]))
    worst = 0.0
    for (s, f, sp, partner), pairs in chords.items():
        a = np.array(pairs)
        worst = max(worst, float(planner.bow_plan.chord_errors_m(s, a[:, 0], a[:, 1], f, sp, partner).max()))
    return splits, worst


def _r(x):
    return None if x is None else round(float(x), 6)
