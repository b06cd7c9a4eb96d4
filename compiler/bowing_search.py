"""The bowing search: bow directions for the notes nothing marks, by dynamic programming over the bows.

A *bow* here is one note, or a whole slur (its notes share one direction). Bows a bowings file or
the score fixed keep their direction; the search chooses the others to minimise the weighted cost
below, following the bow's place along the stick with the stroke sizing's own rule (a stroke of
`stroke_length` of the bow; finish within the tolerance; a direction without room flips where the
other has it; a retake where neither has: passes/stroke_sizing.py), so a long note that needs bow
is reached with the bow it needs, where the notes before it allow.

State after each bow: (direction, the bow's place on a grid of PLACE_BUCKETS); the best path into
each state is kept (ties: the earlier direction tried, plain alternation first), so the search is
deterministic and linear in the notes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from compiler.ir.common import Bow, BowMark, String
from compiler.ir.performance import BowReason, Performance, PerfNote
from compiler.ir.score import Dynamic, Score, ScoreNote
from compiler.passes.stroke_sizing import first_place

# -- the cost's weights, in one place (units: "one up-bow on a downbeat" = 1) ------------------------
# A retake lifts the bow and carries it back: an audible break, and the arm's move takes its time
# from the note before (late notes). Worth more than any strong beats it could buy nearby.
W_RETAKE = 6.0
# An up-bow on a bar's downbeat: the accent of the bar wants the weight of the frog.
W_DOWNBEAT_UP = 1.0
# An up-bow on the bar's secondary strong beat (4/4 beat 3, 6/8 beat 4, 12/8 beat 7).
W_SECONDARY_UP = 0.5
# A down-bow ending into a downbeat (a pickup): the downbeat then cannot start down with a bow change.
W_PICKUP_DOWN = 0.3
# Two bows the same way without a retake (the bow stops and goes on: a hooked bowing): natural for a
# pickup or a dotted figure, not for every note; it also spends bow one way.
W_HOOK = 0.4
# Per bow fraction a stroke ends short of its planned length (the finish case: it stops at the
# frog/tip with less bow, so less sound), times the note's loudness over mf (a forte note needs it more).
W_SHORTFALL = 2.0
# Per bow fraction from the frog at which the bow leaves for another string: the arm turns the bow about
# the strings, and the farther along the bow the contact, the longer its move (measured on conductor.mid:
# A->D crossings take 0.34 s at u = 0.06, 0.41 s at u = 0.69; a slower crossing makes a note late).
W_CROSSING_PLACE = 0.5
# The bow's place is followed on this many buckets of the stick (0 .. 1): 2 % of the bow each.
PLACE_BUCKETS = 50

# Beats (1-based, in the signature's beat unit) that are the secondary strong beat of a bar.
_SECONDARY_BEAT = {4: 3.0, 6: 4.0, 12: 7.0}
_BEAT_EPS = 1e-6
_MARK_BOW = {BowMark.DOWN: Bow.DOWN, BowMark.UP: Bow.UP}

# The bow fraction one bow takes: (the notes it plays, its bowed seconds) -> fraction of the bow.
# Stroke sizing's alpha(d) rule by default (passes/bowing.py); a dynamics pass may pass its bow speed.
StrokeLength = Callable[[Sequence[PerfNote], float], float]


def beat_strength(score: Score, note: ScoreNote) -> float:
    """1 on a bar's downbeat, 0.5 on its secondary strong beat, else 0 (from the time signature)."""
    num = 4
    for sig in score.time_signatures:
        if sig.onset_beats <= note.onset_beats + _BEAT_EPS:
            num = sig.numerator
    if abs(note.beat - 1.0) < _BEAT_EPS:
        return 1.0
    second = _SECONDARY_BEAT.get(num)
    return 0.5 if second is not None and abs(note.beat - second) < _BEAT_EPS else 0.0


@dataclass(frozen=True, slots=True)
class Unit:
    """One bow: notes[first .. last] (a note, or a slur), what it needs and what it is worth."""

    first: int
    last: int
    fixed: Bow | None  # the direction a bowings file or the score fixed
    frac: float  # bow fraction of each of its bows
    n_bows: int  # a note longer than the sizing cap takes several bows (a slur never)
    strength: float  # beat_strength of its first note
    pickup: bool  # it ends into a downbeat (the next bow starts on beat 1) and is not on a strong beat
    loudness: float  # the first note's level over mf's
    tol: float  # stroke sizing's finish tolerance on its string, in bow fractions
    crosses_after: bool  # the next bow starts on another string (a crossing leaves from where this one ends)


@dataclass(frozen=True, slots=True)
class Step:
    """Where one bow leaves the bow, and what it cost."""

    u_end: float
    last: Bow  # the direction of its last bow
    retake: bool
    cost: float


def units(score: Score, notes: Sequence[PerfNote], fixed: Sequence[Bow | None], slurred: Sequence[bool],
          stroke_length: StrokeLength, cap_s: float, tol: Mapping[String, float],
          bow_time_s: Sequence[float] | None = None) -> tuple[Unit, ...]:
    """The bows of the line: a note and the slurred notes after it are one bow. bow_time_s: per note, how
    long the bow is drawn (the sizing rounds'; None: the written durations), what its stroke is sized by."""
    groups: list[list[int]] = []
    for k in range(len(notes)):
        if slurred[k] and groups:
            groups[-1].append(k)
        else:
            groups.append([k])
    out = []
    strengths = [beat_strength(score, pn.note) for pn in notes]
    for gi, g in enumerate(groups):
        played = [notes[k] for k in g]
        written = sum(pn.note.duration_s for pn in played)
        dur = written if bow_time_s is None else sum(bow_time_s[k] for k in g)
        n_bows = max(1, math.ceil(written / cap_s - 1e-9)) if len(g) == 1 else 1
        nxt = groups[gi + 1][0] if gi + 1 < len(groups) else None
        pickup = nxt is not None and strengths[nxt] == 1.0 and strengths[g[0]] == 0.0
        dyn = played[0].note.dynamic
        loud = (dyn.level if dyn is not None else Dynamic.MF.level) / Dynamic.MF.level
        out.append(Unit(g[0], g[-1], fixed[g[0]], stroke_length(played, dur / n_bows), n_bows, strengths[g[0]],
                        pickup, loud, tol[played[0].string],
                        nxt is not None and notes[nxt].string is not played[-1].string))
    return tuple(out)


def _left(u: float, bow: Bow) -> float:
    return 1.0 - u if bow is Bow.DOWN else u


def _advance(u: float, bow: Bow, frac: float) -> float:
    return min(1.0, u + frac) if bow is Bow.DOWN else max(0.0, u - frac)


def step(unit: Unit, u: float, prev: Bow | None, bow: Bow, budget: bool = True) -> Step | None:
    """Bow `unit` starting `bow` from place u after a bow `prev` (None: the first; it starts where stroke
    sizing starts it, stroke_sizing.first_place); None where stroke sizing would flip it (free, short of bow
    this way, with room the other way). budget=False: an endless bow (for naming the budget's choices)."""
    need, tol = unit.frac, unit.tol
    if prev is None:
        u = first_place(bow, need)
    cost = W_DOWNBEAT_UP * (unit.strength == 1.0) + W_SECONDARY_UP * (unit.strength == 0.5)
    cost = cost if bow is Bow.UP else 0.0
    retake = False
    if budget:
        left = _left(u, bow)
        if left < need - tol:
            if unit.fixed is None and _left(u, bow.flipped()) >= need - tol:
                return None
            retake, u = True, (0.0 if bow is Bow.DOWN else 1.0)
            cost += W_RETAKE
        elif left < need:
            cost += W_SHORTFALL * (need - left) * unit.loudness
    if prev is bow and not retake:
        cost += W_HOOK
    last = bow
    for i in range(unit.n_bows):
        if i:
            last = last.flipped()
        u = _advance(u, last, need) if budget else u
    if unit.pickup and last is Bow.DOWN:
        cost += W_PICKUP_DOWN
    if unit.crosses_after and budget:
        cost += W_CROSSING_PLACE * u
    return Step(u, last, retake, cost)


@dataclass(frozen=True, slots=True)
class Plan:
    """The search's directions (the first bow of each unit) and the retakes it foresees."""

    bows: tuple[Bow, ...]
    retakes: tuple[bool, ...]
    cost: float


def search(us: Sequence[Unit], budget: bool = True) -> Plan:
    """The cheapest directions for the units (fixed ones kept)."""
    # state (last direction, place bucket) -> (cost, place, back-pointer index into trail)
    states: dict[tuple[Bow, int], tuple[float, float, int]] = {}
    trail: list[tuple[int, Bow, bool]] = []  # (parent trail index, direction, retake)
    prev_states: list[tuple[Bow | None, float, float, int]] = [(None, 0.0, 0.0, -1)]
    for unit in us:
        states = {}
        for prev, u, cost, back in prev_states:
            order = (Bow.DOWN, Bow.UP) if prev is None or prev is Bow.UP else (Bow.UP, Bow.DOWN)
            for bow in order:  # plain alternation first: it wins ties
                if unit.fixed is not None and bow is not unit.fixed:
                    continue
                s = step(unit, u, prev, bow, budget)
                if s is None:
                    continue
                key = (s.last, round(s.u_end * PLACE_BUCKETS) if budget else 0)
                c = cost + s.cost
                if key not in states or c < states[key][0] - 1e-12:
                    trail.append((back, bow, s.retake))
                    states[key] = (c, s.u_end, len(trail) - 1)
        if not states:  # cannot happen: a fixed unit always has its retake, a free one a direction
            raise AssertionError("the bowing search lost every path")
        prev_states = [(k[0], u, c, i) for k, (c, u, i) in sorted(states.items(), key=lambda kv: (kv[0][0].value, kv[0][1]))]
    best = min(prev_states, key=lambda s: s[2])
    bows, retakes = [], []
    i = best[3]
    while i >= 0:
        back, bow, rt = trail[i]
        bows.append(bow)
        retakes.append(rt)
        i = back
    return Plan(tuple(reversed(bows)), tuple(reversed(retakes)), best[2])


def reasons(us: Sequence[Unit], plan: Plan, free_plan: Plan) -> tuple[BowReason, ...]:
    """Why each free unit got its direction: the budget where the search with an endless bow chose
    otherwise; else a down-bow on a strong beat, an up-bow into a downbeat, a retake foreseen, a bow
    change (alternation), or the same way on (a hook)."""
    out = []
    prev: Bow | None = None
    for unit, bow, free_bow, rt in zip(us, plan.bows, free_plan.bows, plan.retakes):
        last = bow if unit.n_bows % 2 else bow.flipped()
        if bow is not free_bow:
            r = BowReason.BUDGET
        elif unit.strength > 0 and bow is Bow.DOWN:
            r = BowReason.STRONG_BEAT
        elif unit.pickup and last is Bow.UP:
            r = BowReason.PICKUP
        elif rt:
            r = BowReason.RETAKE
        elif prev is None or bow is not prev:
            r = BowReason.ALTERNATE
        else:
            r = BowReason.HOOK
        out.append(r)
        prev = last
    return tuple(out)


def summary(perf: Performance, searched: bool) -> dict:
    """The report's `bowing` entry: how the notes were bowed (after stroke sizing) and why."""
    from compiler.ir.performance import SizingCase, TransitionKind
    notes = perf.notes
    strength = [beat_strength(perf.score, pn.note) for pn in notes]
    first = [pn.strokes[0].bow if pn.strokes else None for pn in notes]
    marked = [pn for pn in notes if pn.bow_explicit and pn.bow_mark in (BowMark.DOWN, BowMark.UP)]
    counts: dict[str, int] = {}
    for r in perf.bow_reasons:
        counts[r.value] = counts.get(r.value, 0) + 1
    return {
        "unmarked": "search" if searched else "alternate",
        "reasons": dict(sorted(counts.items())),
        "downbeats": sum(s == 1.0 for s in strength),
        "down_on_downbeats": sum(s == 1.0 and b is Bow.DOWN for s, b in zip(strength, first)),
        "strong_beats": sum(s > 0 for s in strength),
        "down_on_strong_beats": sum(s > 0 and b is Bow.DOWN for s, b in zip(strength, first)),
        "marks": len(marked),
        "marks_kept": sum(pn.strokes[0].bow is _MARK_BOW[pn.bow_mark] for pn in marked if pn.strokes),
        "flipped_by_sizing": sum(st.case is SizingCase.FLIP for pn in notes for st in pn.strokes),
        "retakes": sum(t.kind is TransitionKind.RETAKE for t in perf.transitions),
    }
