"""Dynamics: each note's bow speed, force and sounding point from its level, length, bowed time and articulation."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from compiler.dynamics import Bowed, DynamicsTable, bowed_at, force_in_window_n
from compiler.errors import Diagnostic, Level
from compiler.ir.performance import Performance, PerfNote, Playing, Stage, bow_groups
from compiler.ir.score import Articulation, Dynamic, ScoreNote
from compiler.passes.stroke_sizing import DURATION_CAP_S, reachable_speed_m_s
from compiler.passes.base import PassContext, PassResult
from compiler.schelleng import StringConstants

MF_LEVEL = Dynamic.MF.level  # a note with no written dynamic
FP_BODY_LEVEL = Dynamic.P.level  # fp: forte, then at once piano


def note_levels(n: ScoreNote) -> tuple[float, float]:
    """(start, end) loudness level of a note: its hairpin's, else its dynamic's (mf when none);
    fp's body is p (its attack is f, `Playing.attack_force_n`)."""
    if n.hairpin is not None:
        return n.hairpin.start_level, n.hairpin.end_level
    if n.dynamic is Dynamic.FP:
        return FP_BODY_LEVEL, FP_BODY_LEVEL
    lv = MF_LEVEL if n.dynamic is None else n.dynamic.level
    return lv, lv


def sounding_fraction(n: ScoreNote, table: DynamicsTable) -> float:
    """Of its written length, what a note sounds: staccato and portato are shorter."""
    if Articulation.STACCATO in n.articulations:
        return table.staccato_sounding
    if Articulation.PORTATO in n.articulations:
        return table.portato_sounding
    return 1.0


@dataclass(frozen=True)
class AssignDynamics:
    """Needs bowing; guarantees (profile default) every note a Playing inside Schelleng's window for its
    string, at most FORCE_MAX_FRACTION of its F_max (accents: their attack up to the window's top), at
    a speed the stroke reaches: within the bow's length for the note (or its slur) and the stroke's
    acceleration bound over its bowed time; the paper profile keeps the rig's one force and sounding
    point (playing None), as the paper did.

    bow_time_s: per note, how long the bow is drawn (the sizing rounds': a crossing takes its time
    from the note before it); None: the written sounding time. A short stroke cannot reach the
    level's speed (stroke sizing caps it at the bow's acceleration bound): its force is chosen for
    the speed it reaches, where the level's force would press near F_max and the string scratch."""

    bow_time_s: tuple[float, ...] | None = None
    name = "dynamics"
    requires = Stage.BOWING
    stage = Stage.DYNAMICS

    def run(self, perf: Performance, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        if perf.profile == "paper":
            return PassResult(perf)
        from compiler.bow_plan import BowPlan
        table, contact = rig.dynamics, rig.contact
        strings = StringConstants.from_contact(contact)
        plan = BowPlan.from_rig(rig)
        notes = perf.notes
        # the notes bowed in one stroke: a slur's first note and the SLURRED ones after it
        groups = bow_groups(notes)
        playing: dict[int, Playing] = {}
        for g in groups:
            # the bow's bound: the group's bow at the levels' speeds fits in usable_bow of the bow
            written = [notes[i].note.duration_s * sounding_fraction(notes[i].note, table) for i in g]
            n_bows = max(1, math.ceil(written[0] / DURATION_CAP_S - 1e-9)) if len(g) == 1 else 1
            speeds = [table.at_level(sum(note_levels(notes[i].note)) / 2)[0] for i in g]
            need_m = sum(v * d for v, d in zip(speeds, written)) / n_bows
            bow_m = table.usable_bow * plan.length_m(notes[g[0]].string)
            scale = min(1.0, bow_m / need_m) if need_m > 0 else 1.0
            if scale < 1.0:
                diags.append(Diagnostic(Level.INFO, "bow-speed-capped",
                                        f"{need_m * 1000:.0f} mm of bow at the written dynamic in "
                                        f"{sum(written) / n_bows:.2f} s: bowed {scale:.0%} as fast to fit in the bow",
                                        notes[g[0]].where))
            # the stroke's own bound: its cruise speed (the group's, time-weighted) within what its
            # bowed time allows at the bow's acceleration (stroke sizing draws no longer a stroke)
            bowed = [self.bow_time_s[i] for i in g] if self.bow_time_s is not None else written
            cruise = scale * sum(v * d for v, d in zip(speeds, bowed)) / sum(bowed) if sum(bowed) > 0 else 0.0
            reach = reachable_speed_m_s(sum(bowed) / n_bows, rig.bowing.max_bow_accel_m_s2)
            if cruise > reach:
                scale *= reach / cruise
            for i, v in zip(g, speeds):
                playing[i] = self._playing(notes[i], table, strings, contact, v * scale)
        items = tuple(it.with_playing(playing[it.note.index]) if isinstance(it, PerfNote) else it
                      for it in perf.items)
        return PassResult(replace(perf, items=items), tuple(diags))

    @staticmethod
    def _playing(pn: PerfNote, table: DynamicsTable, strings: StringConstants, contact, max_speed_m_s: float
                 ) -> Playing:
        n, k = pn.note, pn.string.order
        lv0, lv1 = note_levels(n)
        mid = bowed_at(table, strings, contact, k, (lv0 + lv1) / 2, max_speed_m_s)

        def at(level: float) -> Bowed:  # a hairpin's end as that level plays it, then in the note's window
            return bowed_at(table, strings, contact, k, level, max_speed_m_s)

        f0 = force_in_window_n(strings, contact, table, k, mid, at(lv0).force_n)
        f1 = force_in_window_n(strings, contact, table, k, mid, at(lv1).force_n)
        accent = Articulation.ACCENT in n.articulations or n.dynamic is Dynamic.SF
        if n.dynamic is Dynamic.FP:
            attack = force_in_window_n(strings, contact, table, k, mid, at(Dynamic.F.level).force_n, accent=True)
        elif accent:
            attack = force_in_window_n(strings, contact, table, k, mid, table.accent_force_factor * f0,
                                       accent=True)
        else:
            attack = f0
        return Playing(level=(lv0 + lv1) / 2, bow_speed_m_s=mid.bow_speed_m_s, force_n=mid.force_n,
                       sounding_point_m=mid.sounding_point_m, bow_speed_start_m_s=at(lv0).bow_speed_m_s,
                       bow_speed_end_m_s=at(lv1).bow_speed_m_s, force_start_n=f0, force_end_n=f1,
                       attack_force_n=attack, attack_s=table.accent_time_s if attack > f0 else 0.0,
                       sounding_fraction=sounding_fraction(n, table))
