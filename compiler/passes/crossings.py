"""Crossing insertion: a transition wherever the bow must leave the string, or rolls to the next."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from compiler.errors import Diagnostic, Level
from compiler.ir.performance import Performance, PerfNote, PerfRest, Stage, Transition, TransitionKind
from compiler.legato.rolls import RollGeometry, RollPolicy
from compiler.passes.base import PassContext, PassResult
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
    """Needs strokes; guarantees a transition at every string change and a retake at every bow reset,
    each placed straight before the note it leads to (after any rest): a ROLL where the policy allows
    it and the note starts where the double stop lands (stroke sizing put it there), else a lifted
    CROSSING."""

    rolls: RollPolicy = field(default_factory=RollPolicy)
    geometry: RollGeometry | None = None
    name = "crossings"
    requires = Stage.STROKES
    stage = Stage.TRANSITIONS

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        out: list = []
        prev: PerfNote | None = None
        after_rest = False
        for item in perf.items:
            if isinstance(item, PerfRest):
                after_rest = True
            if isinstance(item, PerfNote) and prev is not None:
                if item.string is not prev.string or item.double_stop is not prev.double_stop:
                    rollable = (item.string is not prev.string and item.double_stop is None
                                and prev.double_stop is None)  # a double stop's changes are lifted
                    kind = (TransitionKind.ROLL if rollable and self._rolls(prev, item, after_rest, rig, diags)
                            else TransitionKind.CROSSING)
                elif abs(item.u_start - prev.u_end) > SAME_PLACE:
                    kind = TransitionKind.RETAKE
                else:
                    kind = None
                if kind is not None:
                    out.append(Transition(kind=kind, from_string=prev.string, to_string=item.string,
                                          u_from=prev.u_end, u_to=item.u_start, before_note=item.note.index,
                                          from_double_stop=prev.double_stop, to_double_stop=item.double_stop,
                                          from_contact=_contact(prev, end=True), to_contact=_contact(item, end=False)))
            if isinstance(item, PerfNote):
                prev, after_rest = item, False
            out.append(item)
        return PassResult(replace(perf, items=tuple(out)), tuple(diags))

    def _rolls(self, prev: PerfNote, item: PerfNote, after_rest: bool, rig: Rig, diags: list[Diagnostic]) -> bool:
        if self.geometry is None or not self.rolls.allows(prev.string, item.string, item.note.index, after_rest):
            return False
        sp = _contact(prev, end=True)[1]  # the double stop at the note's own sounding point
        why = self.geometry.too_fast(prev.string, item.string, prev.u_end, rig.crossing.double_stop_tolerance_s, sp)
        if why is not None:
            diags.append(Diagnostic(Level.INFO, "legato-fallback",
                                    f"the roll to {item.note.name} is lifted instead: {why}", item.where))
            return False
        landing = self.geometry.landing_place(prev.string, item.string, prev.u_end, sp)
        return landing is not None and abs(landing - item.u_start) <= SAME_PLACE
