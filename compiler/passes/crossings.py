"""Crossing insertion: a transition wherever the bow must leave the string."""
from __future__ import annotations

from dataclasses import dataclass

from compiler.errors import Diagnostic
from compiler.ir.performance import Performance, PerfNote, Stage, Transition, TransitionKind
from compiler.rig import Rig

# Bow fractions closer than this are the same place on the bow.
SAME_PLACE = 1e-9


def _contact(pn: PerfNote, end: bool) -> tuple[float | None, float | None]:
    """(force, sounding point) the bow has where pn ends or starts (its Playing; None: the defaults)."""
    p = pn.playing
    if p is None:
        return None, None
    return (p.force_end_n if end else p.force_start_n), p.sounding_point_m


@dataclass(frozen=True)
class InsertTransitions:
    """Needs strokes; guarantees a crossing at every string change and a retake at every bow reset,
    each placed straight before the note it leads to (after any rest)."""

    name = "crossings"
    stage = Stage.TRANSITIONS

    def run(self, perf: Performance, rig: Rig, diags: list[Diagnostic]) -> Performance:
        out: list = []
        prev: PerfNote | None = None
        for item in perf.items:
            if isinstance(item, PerfNote) and prev is not None:
                if item.string is not prev.string:
                    kind = TransitionKind.CROSSING
                elif abs(item.u_start - prev.u_end) > SAME_PLACE:
                    kind = TransitionKind.RETAKE
                else:
                    kind = None
                if kind is not None:
                    out.append(Transition(kind=kind, from_string=prev.string, to_string=item.string,
                                          u_from=prev.u_end, u_to=item.u_start, before_note=item.note.index,
                                          from_contact=_contact(prev, end=True), to_contact=_contact(item, end=False)))
            if isinstance(item, PerfNote):
                prev = item
            out.append(item)
        return Performance(score=perf.score, items=tuple(out), profile=perf.profile,
                           timing_policy=perf.timing_policy)
