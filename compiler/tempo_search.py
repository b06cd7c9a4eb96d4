"""The tempo search: the highest tempo scale on a 0.01 grid at which the plan a compile makes has no
late note (README, Tempo proposals), and the proven ceiling above which none can.

Its inputs are the compile's score, options, rig, bowings and planner and the compile's own plan;
its output a TempoSearch. Each trial scale is planned as a compile there plans it
(compiler.pipeline, compiler.passes.sizing), with the compile's planner: a plan depends on its
transition alone, so the trial plans are those of a fresh compile at that scale.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from compiler.errors import CelloccError
from compiler.frontend.bowings import Bowings
from compiler.frontend.midi import MIN_TEMPO_SCALE
from compiler.ir.common import String
from compiler.ir.performance import Performance, TransitionKind
from compiler.ir.score import ScoreNote
from compiler.options import CompileOptions
from compiler.passes.sizing import MAX_SIZING_ROUNDS, bow_times, exact_round, size, size_and_time
from compiler.passes.timing import summarise
from compiler.pipeline import context, front
from compiler.planning import EstimatingTimer, Planner
from compiler.rig import Rig
from compiler.timing.bounds import trapezoid_time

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


def search_tempo_scale(score_path: str | Path, opts: CompileOptions, rig: Rig, bowings: Bowings | None, planner: Planner,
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
    seed, seed_scale = bow_times(perf), opts.tempo_scale
    jumped: list[tuple[float, float]] = []
    judged_to = k / 100
    stopped: str | None = None

    def found(scale: float | None, why: str | None = None) -> TempoSearch:
        return TempoSearch(scale, top_k / 100, ceiling, judged_to, estimates, sized, replans, tuple(jumped), why)

    while k >= low_k:
        scale = k / 100
        trial = replace(opts, tempo_scale=scale, dump_ir_after=None)
        try:
            _, bowed = front(score_path, trial, rig, bowings, [], None)
            ctx = context(trial, rig)
            n = len(bowed.notes)
            est = None
            if note_rounds + (1 + MAX_SIZING_ROUNDS) * n <= MAX_SCAN_NOTE_ROUNDS:
                # a glance: one round from the bow times of the point above, scaled to this tempo
                ratio = seed_scale / scale
                looked = size_and_time(bowed, tuple(b * ratio for b in seed), EstimatingTimer(planner),
                                       ctx, trial, None, [], verify=False)
                glance = summarise(looked, rig)
                note_rounds += n
                estimates += 1
                seed, limit, candidate = bow_times(looked), scale * glance.max_tempo_scale, False
                if glance.max_lateness_s <= GLANCE_LATENESS_S:
                    # the rounds a compile at this scale makes: deterministic, so the exact
                    # round after them below is that compile's plan
                    bow_time, est = size(bowed, planner, ctx, trial, None)
                    note_rounds += MAX_SIZING_ROUNDS * n
                    sized += 1
                    summary = summarise(est, rig)
                    seed, limit = bow_times(est), scale * summary.max_tempo_scale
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
                    bow_time, est = size(bowed, planner, ctx, trial, None)
                replans += 1
                exact = exact_round(bowed, bow_time, bowings, planner, ctx, trial, None, [], plan_rolls=False)
                held = summarise(exact, rig)
                if held.late_notes == 0:
                    return found(scale)
                limit = scale * held.max_tempo_scale
        except CelloccError:  # this tempo fails in another way: not an answer
            judged_to = scale
        k -= 1
    return found(None, stopped or f"the grid ends at {_fmt_scale(MIN_TEMPO_SCALE)}")


def _fmt_scale(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".")
