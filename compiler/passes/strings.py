"""String assignment: builds the performance from the score (a double stop's two pitches on two adjacent strings)."""
from __future__ import annotations

from dataclasses import dataclass

from compiler.errors import Diagnostic, Level, ScoreError
from compiler.ir.common import STRINGS_LOW_TO_HIGH, ScoreSeconds, String, note_name
from compiler.ir.performance import Performance, PerfNote, PerfRest, Span, Stage
from compiler.ir.score import Score
from compiler.passes.base import PassContext, PassResult

# Gaps shorter than this in the score as written (before --tempo-scale) are timing jitter or
# articulation of the MIDI file, not written rests: slowing a piece down must not make them rests.
MIN_REST_S = 0.005


def string_for_pitch(pitch: int) -> tuple[String, bool]:
    """(string, fingered): open-string pitches go to their string; others to the string
    they are fingered on in first position (the highest string whose open pitch is at or
    below the note; A for everything above)."""
    chosen = STRINGS_LOW_TO_HIGH[0]
    for s in STRINGS_LOW_TO_HIGH:
        if s.open_pitch <= pitch:
            chosen = s
    return chosen, pitch != chosen.open_pitch


@dataclass(frozen=True)
class AssignStrings:
    """Needs a score; guarantees every note has a string (a double stop: and its adjacent second string)
    and every written rest is an item."""

    name = "strings"
    requires = None  # a Score
    stage = Stage.STRINGS

    def run(self, score: Score, ctx: PassContext) -> PassResult:
        rig, diags = ctx.rig, []
        items: list = []
        lowest = String.C.open_pitch
        for k, n in enumerate(score.notes):
            if n.pitch < lowest:
                raise ScoreError(f"{n.name} (MIDI {n.pitch}) is below the cello's C2 (36)",
                                 path=score.source_path, where=n.where)
            if n.pitch > rig.bowing.highest_pitch:
                raise ScoreError(f"{n.name} (MIDI {n.pitch}) is above the highest playable pitch "
                                 f"{rig.bowing.highest_pitch} (bowing.highest_pitch in the rig file)",
                                 path=score.source_path, where=n.where)
            string, fingered = string_for_pitch(n.pitch)
            partner = None
            if n.double_stop_pitch is not None:
                partner, _ = string_for_pitch(n.double_stop_pitch)
                if n.double_stop_pitch < lowest:
                    raise ScoreError(f"{note_name(n.double_stop_pitch)} (MIDI {n.double_stop_pitch}) is below the "
                                     "cello's C2 (36)", path=score.source_path, where=n.where)
                if abs(partner.order - string.order) != 1:
                    raise ScoreError(f"double stop {note_name(n.double_stop_pitch)}+{n.name} on the {partner.value} "
                                     f"and {string.value} strings, which are not adjacent; a double stop is two "
                                     "neighbouring strings", path=score.source_path, where=n.where)
            for pitch in n.pitches:
                on, stopped = string_for_pitch(pitch)
                fingered = fingered or stopped
                if stopped:
                    diags.append(Diagnostic(Level.INFO, "fingered-note",
                                            f"{note_name(pitch)} is not an open string: bowed on {on.value}, "
                                            "the left hand is missing", n.where))
            items.append(PerfNote(note=n, string=string, fingered=fingered, double_stop=partner))
            if k + 1 < len(score.notes):
                gap = score.notes[k + 1].onset_s - n.end_s
                if gap * score.tempo_scale >= MIN_REST_S:
                    items.append(PerfRest(written=Span(ScoreSeconds(n.end_s), score.notes[k + 1].onset_s),
                                          after_note=k, lifted=gap >= rig.rests.lift_min_s))
        return PassResult(Performance(score=score, items=tuple(items), profile=ctx.profile), tuple(diags))
