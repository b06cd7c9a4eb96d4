"""Bowing assignment: a bow mark per note, from the bowings file, the score's marks and slurs, or the bowing search."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Sequence

from compiler import bowing_search
from compiler.errors import Diagnostic, Level
from compiler.frontend.bowings import Bowings
from compiler.ir.common import Bow, BowMark, String
from compiler.ir.performance import BowReason, Performance, PerfNote, Stage
from compiler.passes.base import PassContext, PassResult
from compiler.rig import Rig

_WRITTEN = {Bow.DOWN: BowMark.DOWN, Bow.UP: BowMark.UP}
_BOW = {BowMark.DOWN: Bow.DOWN, BowMark.UP: Bow.UP}


@dataclass(frozen=True)
class AssignBowing:
    """Needs strings; guarantees every note has a bow mark and a reason: the bowings file's, else the score's
    up/down mark, else alternate where the search is off (`searches`), else the bowing search's direction (compiler/bowing_search.py; not fixed: stroke sizing may still flip it); the notes of a
    slur after its first are SLURRED (one bow, sized whole by stroke sizing).

    A bowings file is always honoured: its down or up inside a slur starts a new bow there (warned). A
    score's mark inside a slur (not on its first note) is dropped with a warning: the slur is one bow.
    stroke_length: the bow fraction of one bow (its notes, its seconds) the search budgets with; None:
    stroke sizing's rule. bow_time_s: the seconds it is given (the driver bows again with the sizing
    rounds' bow times: a crossing takes its time from the note before, and its stroke shrinks)."""

    bowings: Bowings | None = None
    stroke_length: bowing_search.StrokeLength | None = None
    bow_time_s: tuple[float, ...] | None = None  # per note, the sizing rounds' bow time (None: as written)
    name = "bowing"
    requires = Stage.STRINGS
    stage = Stage.BOWING

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        marks, why = self._written(perf, diags)
        if searches(perf, rig):
            marks, why = self._searched(perf, rig, marks, why, diags)
        it = iter(marks)
        items = tuple(replace(i, bow_mark=(m := next(it))[0], bow_explicit=m[1]) if isinstance(i, PerfNote) else i
                      for i in perf.items)
        return PassResult(replace(perf, items=items, bow_reasons=tuple(why)), tuple(diags))

    def _written(self, perf: Performance, diags: list[Diagnostic]
                 ) -> tuple[list[tuple[BowMark, bool]], list[BowReason]]:
        """(mark, fixed by a file or the score) and its reason per note; unmarked notes alternate."""
        filed = (self.bowings.marks_for(perf.score) if self.bowings is not None
                 else (BowMark.ALTERNATE,) * len(perf.score.notes))
        notes = perf.score.notes
        marks: list[tuple[BowMark, bool]] = []
        why: list[BowReason] = []
        for k, (n, f) in enumerate(zip(notes, filed)):
            in_slur = n.slur is not None and k > 0 and notes[k - 1].slur == n.slur
            if f is not BowMark.ALTERNATE:
                if in_slur:
                    diags.append(Diagnostic(Level.WARNING, "slur-split",
                                            f"the bowings file's {f.value}-bow inside slur {n.slur} starts a new bow "
                                            "there", n.where))
                marks.append((f, True))
                why.append(BowReason.FILE)
            elif in_slur:
                if n.bow is not None:
                    diags.append(Diagnostic(Level.WARNING, "mark-in-slur",
                                            f"{n.bow.value}-bow mark inside slur {n.slur} (not on its first note) is "
                                            "not followed: the slur is played in one bow", n.where))
                marks.append((BowMark.SLURRED, True))
                why.append(BowReason.SLUR)
            elif n.bow is not None:
                marks.append((_WRITTEN[n.bow], True))
                why.append(BowReason.MARK)
            else:
                marks.append((BowMark.ALTERNATE, False))
                why.append(BowReason.ALTERNATE)
        return marks, why

    def _searched(self, perf: Performance, rig: Rig, marks: list[tuple[BowMark, bool]], why: list[BowReason],
                  diags: list[Diagnostic]) -> tuple[list[tuple[BowMark, bool]], list[BowReason]]:
        """The unmarked notes' directions from the bowing search (marked ones kept)."""
        if all(m[1] for m in marks):
            return marks, why
        notes = perf.notes
        from compiler.bow_plan import BowPlan
        from compiler.passes.stroke_sizing import DURATION_CAP_S
        bow_plan = BowPlan.from_rig(rig)
        lengths = {s: bow_plan.length_m(s) for s in {pn.string for pn in notes}}
        length = self.stroke_length or _sizing_rule(rig, perf.profile, lengths)
        us = bowing_search.units(perf.score, notes, [_BOW.get(m) if fixed else None for m, fixed in marks],
                                 [m is BowMark.SLURRED for m, _ in marks], length, DURATION_CAP_S,
                                 {s: rig.bowing.finish_tolerance_m / b for s, b in lengths.items()}, self.bow_time_s)
        plan = bowing_search.search(us)
        free = bowing_search.search(us, budget=False)
        reasons = bowing_search.reasons(us, plan, free)
        marks, why = list(marks), list(why)
        for unit, bow, r in zip(us, plan.bows, reasons):
            if unit.fixed is None:
                # the slur's first note (or the note); its slurred notes keep SLURRED
                marks[unit.first] = (_WRITTEN[bow], False)
                why[unit.first] = r
        return marks, why


def searches(perf: Performance, rig: Rig) -> bool:
    """Whether the bowing search chooses the unmarked notes' directions (else they alternate): not in the
    paper profile; the rig's bowing.unmarked: search, or auto (the default) for a MusicXML part."""
    from compiler.frontend.musicxml import is_musicxml
    mode = rig.bowing.unmarked
    return perf.profile != "paper" and (mode == "search" or (mode == "auto" and is_musicxml(perf.score.source_path)))


def _sizing_rule(rig: Rig, profile: str, lengths: Mapping[String, float]) -> bowing_search.StrokeLength:
    """Stroke sizing's own rule (alpha of the written time, at least the rig's slowest bow) on each string."""
    from compiler.passes.stroke_sizing import stroke_fraction

    def length(notes: Sequence[PerfNote], duration_s: float) -> float:
        return stroke_fraction(duration_s, duration_s, lengths[notes[0].string], profile,
                               rig.bowing.min_bow_speed_m_s, rig.bowing.max_bow_accel_m_s2)
    return length
