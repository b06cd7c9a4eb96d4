"""Bowing assignment: a bow mark per note, from the bowings file or alternating."""
from __future__ import annotations

from dataclasses import dataclass, replace

from compiler.errors import Diagnostic
from compiler.frontend.bowings import Bowings
from compiler.ir.common import BowMark
from compiler.ir.performance import Performance, PerfNote, Stage
from compiler.rig import Rig


@dataclass(frozen=True)
class AssignBowing:
    """Needs strings; guarantees every note has a bow mark (explicit ones are honoured by stroke sizing)."""

    bowings: Bowings | None = None
    name = "bowing"
    stage = Stage.BOWING

    def run(self, perf: Performance, rig: Rig, diags: list[Diagnostic]) -> Performance:
        marks = (self.bowings.marks_for(perf.score) if self.bowings is not None
                 else (BowMark.ALTERNATE,) * len(perf.score.notes))
        it = iter(marks)
        items = tuple(replace(i, bow_mark=(m := next(it)), bow_explicit=m is not BowMark.ALTERNATE)
                      if isinstance(i, PerfNote) else i for i in perf.items)
        return replace(perf, items=items)
