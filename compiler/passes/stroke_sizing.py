"""Stroke sizing: the paper's stroke length rule and its three short-bow cases."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from compiler.errors import Diagnostic, Level
from compiler.ir.common import Bow, BowMark
from compiler.ir.performance import Performance, PerfNote, SizingCase, Stage, Stroke
from compiler.rig import Rig

# The paper caps the duration in alpha(d) at 3 s: a 3 s note takes the whole bow.
DURATION_CAP_S = 3.0


def alpha(duration_s: float) -> float:
    """Fraction of the bow for a note of `duration_s` [s]: (1 - cos(pi d / 3)) / 2, d capped at 3 s."""
    d = min(max(duration_s, 0.0), DURATION_CAP_S)
    return (1.0 - math.cos(math.pi * d / DURATION_CAP_S)) / 2.0


# A stroke of length D in T seconds with ramps of a quarter of T needs a tool
# acceleration of D / (T/4 * 3T/4) = (16/3) D / T^2.
RAMP_ACCEL_FACTOR = 16.0 / 3.0


def stroke_fraction(written_s: float, bowed_s: float, bow_length_m: float, profile: str,
                    min_bow_speed_m_s: float, max_bow_accel_m_s2: float) -> float:
    """Bow fraction for one stroke written `written_s` long and bowed for `bowed_s` (shorter when a
    crossing takes time from its end).

    paper: the paper's alpha of the written duration; default: alpha of the bowed time, at least
    `min_bow_speed_m_s` (alpha gives a 0.25 s note 7 mm). Both: never more than the bow can cover
    in the bowed time within `max_bow_accel_m_s2` (a very short stroke is kept short)."""
    if profile == "paper":
        frac = alpha(written_s)
    else:
        frac = max(alpha(bowed_s), min_bow_speed_m_s * bowed_s / bow_length_m)
    frac = min(frac, max_bow_accel_m_s2 * bowed_s ** 2 / RAMP_ACCEL_FACTOR / bow_length_m)
    return min(frac, 1.0)


def _left(u: float, bow: Bow) -> float:
    return 1.0 - u if bow is Bow.DOWN else u


# Bow places are kept on a grid of 1/1000 of the bow (under half a millimetre): the
# planner then meets the same places again and again and plans each transition once.
U_GRID = 1000


def _advance(u: float, bow: Bow, frac: float) -> float:
    end = min(1.0, u + frac) if bow is Bow.DOWN else max(0.0, u - frac)
    return round(end * U_GRID) / U_GRID


@dataclass(frozen=True)
class SizeStrokes:
    """Needs bowing; guarantees every note has strokes within the bow, shares summing to 1.

    bow_time_s: per note, how long the bow is actually drawn (after the timing pass
    shortened notes for crossings); None takes the written durations.
    """

    bow_time_s: tuple[float, ...] | None = None
    name = "strokes"
    stage = Stage.STROKES

    def run(self, perf: Performance, rig: Rig, diags: list[Diagnostic]) -> Performance:
        u = 0.0  # the program starts at the frog of the first note's string
        last_bow: Bow | None = None
        bow_len = {s: rig.line(s).length_m for s in {pn.string for pn in perf.notes}}
        items = []
        for item in perf.items:
            if not isinstance(item, PerfNote):
                items.append(item)
                continue
            strokes, u, last_bow = self._size_note(item, u, last_bow, rig, bow_len[item.string], perf.profile, diags)
            items.append(item.with_strokes(strokes))
        return replace(perf, items=tuple(items))

    def _size_note(self, pn: PerfNote, u: float, last_bow: Bow | None, rig: Rig, bow_len: float, profile: str,
                   diags: list[Diagnostic]) -> tuple[tuple[Stroke, ...], float, Bow]:
        tol = rig.bowing.finish_tolerance_m / bow_len
        written = pn.note.duration_s
        d = written if self.bow_time_s is None else self.bow_time_s[pn.note.index]
        n_bows = max(1, math.ceil(written / DURATION_CAP_S - 1e-9))
        frac = stroke_fraction(written / n_bows, d / n_bows, bow_len, profile, rig.bowing.min_bow_speed_m_s,
                               rig.bowing.max_bow_accel_m_s2)
        if pn.bow_mark is BowMark.DOWN:
            bow = Bow.DOWN
        elif pn.bow_mark is BowMark.UP:
            bow = Bow.UP
        else:
            bow = Bow.DOWN if last_bow is None else last_bow.flipped()

        left = _left(u, bow)
        if left >= frac - 1e-12:
            case = SizingCase.NORMAL
        elif left >= frac - tol:
            case = SizingCase.FINISH
        elif not pn.bow_explicit and _left(u, bow.flipped()) >= frac - tol:
            case = SizingCase.FLIP
            diags.append(Diagnostic(Level.INFO, "bow-flipped",
                                    f"{bow.value}-bow has {left * bow_len * 1000:.0f} mm left of the "
                                    f"{frac * bow_len * 1000:.0f} mm needed: played {bow.flipped().value}-bow",
                                    pn.where))
            bow = bow.flipped()
        else:
            case = SizingCase.RESET
            start = 0.0 if bow is Bow.DOWN else 1.0
            diags.append(Diagnostic(Level.INFO, "bow-reset",
                                    f"{frac * bow_len * 1000:.0f} mm of bow needed, not enough either way"
                                    f"{' (direction fixed by the bowings file)' if pn.bow_explicit else ''}: "
                                    f"bow retaken to the {'frog' if bow is Bow.DOWN else 'tip'}", pn.where))
            u = start
        strokes = []
        for i in range(n_bows):
            if i > 0:  # a long note: change bow and continue
                bow = bow.flipped()
                case = SizingCase.MULTI
            end = _advance(u, bow, frac)
            if case is SizingCase.FINISH:
                end = 1.0 if bow is Bow.DOWN else 0.0
            strokes.append(Stroke(bow=bow, u_start=u, u_end=end, length_m=abs(end - u) * bow_len,
                                  share=1.0 / n_bows, case=case))
            u = end
        if n_bows > 1:
            diags.append(Diagnostic(Level.INFO, "multi-bow", f"{d:.2f} s note played with {n_bows} bows",
                                    pn.where))
        return tuple(strokes), u, bow
