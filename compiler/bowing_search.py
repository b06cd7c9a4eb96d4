"""The bowing search: bow directions for the notes nothing marks, by dynamic programming over the bows.

A *bow* here is one note, or a whole slur (its notes share one direction). Bows a bowings file or
the score fixed keep their direction; the search chooses the others to minimise the weighted cost
below, following the bow's place along the stick with the stroke sizing's own rule (a stroke of
`stroke_length` of the bow; finish within the tolerance; a direction without room flips where the
other has it; a retake where neither has: passes/stroke_sizing.py), so a long note that needs bow
is reached with the bow it needs, where the notes before it allow.

State after each bow: (direction, the bow's place on a grid of PLACE_BUCKETS); the best path into
each state is kept (ties: a bow change, as plain alternation), so the search is deterministic and
linear in the notes (numpy over the states of each bow).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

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
# The search counts a direction as having room only with this much bow to spare (a fraction of the
# bow): the final strokes are sized on bow times it saw only estimated, and a plan with no slack
# (twinkle_bowed: 9 mm short for its marked last up-bow) ends in a retake.
ROOM_MARGIN = 0.03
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


_BOWS = (Bow.DOWN, Bow.UP)  # direction codes 0, 1 in the search's arrays; -1: no bow yet


@dataclass(frozen=True, slots=True)
class Steps:
    """One unit bowed `bow` from each of a batch of states: where each leaves the bow, and its cost."""

    valid: np.ndarray  # False where stroke sizing would flip it (free, short this way, room the other way)
    u_end: np.ndarray
    last: int  # code of the direction of its last bow
    retake: np.ndarray
    cost: np.ndarray


def steps(unit: Unit, prev: np.ndarray, u: np.ndarray, bow: Bow, budget: bool = True) -> Steps:
    """Bow `unit` starting `bow` from places u after bows prev (codes; -1: the first bow, which starts where
    stroke sizing starts it, stroke_sizing.first_place). budget=False: an endless bow (to name the
    budget's choices)."""
    need, tol = unit.frac, unit.tol - ROOM_MARGIN
    down = bow is Bow.DOWN
    if prev[0] < 0:  # only the first unit's single state
        u = np.full(len(u), first_place(bow, need))
    up_cost = W_DOWNBEAT_UP * (unit.strength == 1.0) + W_SECONDARY_UP * (unit.strength == 0.5)
    hook = prev == _BOWS.index(bow)
    if budget:
        left, other = (1.0 - u, u) if down else (u, 1.0 - u)
        short = left < need - tol
        valid = ~(short & (other >= need - tol)) if unit.fixed is None else np.ones(len(u), dtype=bool)
        retake = short & valid
        u = np.where(retake, 0.0 if down else 1.0, u)
        shortfall = np.where(short, 0.0, np.maximum(need - left, 0.0))
        cost = (W_RETAKE * retake + (W_SHORTFALL * unit.loudness) * shortfall + W_HOOK * (hook & ~retake)
                + (0.0 if down else up_cost))
    else:
        valid = retake = np.zeros(len(u), dtype=bool)
        valid = ~valid
        cost = W_HOOK * hook + (0.0 if down else up_cost)
    last = bow
    for i in range(unit.n_bows):
        if i:
            last = last.flipped()
        if budget:
            u = np.minimum(1.0, u + need) if last is Bow.DOWN else np.maximum(0.0, u - need)
    if unit.pickup and last is Bow.DOWN:
        cost += W_PICKUP_DOWN
    if unit.crosses_after and budget:
        cost += W_CROSSING_PLACE * u
    return Steps(valid, u, _BOWS.index(last), retake, cost)


@dataclass(frozen=True, slots=True)
class Plan:
    """The search's directions (the first bow of each unit) and the retakes it foresees."""

    bows: tuple[Bow, ...]
    retakes: tuple[bool, ...]
    cost: float


def search(us: Sequence[Unit], budget: bool = True) -> Plan:
    """The cheapest directions for the units (fixed ones kept): per unit, every state (last direction,
    place bucket) keeps its cheapest path in; ties go to a bow change (plain alternation), then to the
    state listed first."""
    prev, u, cost = np.array([-1]), np.array([0.0]), np.array([0.0])
    trail: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per unit: (parent, direction code, retake)
    index = np.arange(1)
    for unit in us:
        if len(index) != len(prev):
            index = np.arange(len(prev))
        parts = []
        for bow in _BOWS:
            if unit.fixed is not None and bow is not unit.fixed:
                continue
            st = steps(unit, prev, u, bow, budget)
            b = _BOWS.index(bow)
            v = st.valid
            change = np.where(prev < 0, b == 0, prev != b)[v]  # the first bow: down counts as the change
            bucket = np.rint(st.u_end[v] * PLACE_BUCKETS).astype(int) if budget else 0
            key = st.last * (PLACE_BUCKETS + 1) + bucket + np.zeros(len(change), dtype=int)
            parts.append((key, cost[v] + st.cost[v], ~change, index[v], b + 2 * st.retake[v], st.u_end[v]))
        key, c, rank, parent, code, u_end = (np.concatenate(x) for x in zip(*parts))
        # the cheapest per key, then a bow change, then the parent listed first
        order = np.lexsort((parent, rank, c, key))
        ko = key[order]
        keep = np.ones(len(order), dtype=bool)
        keep[1:] = ko[1:] != ko[:-1]
        first = order[keep]
        if first.size == 0:  # cannot happen: a fixed unit always has its retake, a free one a direction
            raise AssertionError("the bowing search lost every path")
        trail.append((parent[first], code[first] % 2, code[first] >= 2))
        prev, u, cost = key[first] // (PLACE_BUCKETS + 1), u_end[first], c[first]
    best = int(np.argmin(cost))
    out_bows, out_rt = [], []
    for parent, bows, rt in reversed(trail):
        out_bows.append(_BOWS[int(bows[best])])
        out_rt.append(bool(rt[best]))
        best = int(parent[best])
    return Plan(tuple(reversed(out_bows)), tuple(reversed(out_rt)), float(cost.min()))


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
