"""The frontend as a pass: needs a score file's path; guarantees a verified Score (MIDI or MusicXML)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from compiler.frontend.score_file import read_score
from compiler.ir.score import Score
from compiler.passes.base import PassContext, PassResult


@dataclass(frozen=True)
class ReadScore:
    """Needs a path; guarantees the Score of the line to play (--track, --part, --chords, --tempo-scale
    as its options), within the rig's score limits."""

    track: str | None = None
    part: str | None = None  # MusicXML
    chords: str = "error"
    tempo_scale: float = 1.0
    name = "frontend"
    requires = None
    stage = None

    def run(self, path: str | Path, ctx: PassContext) -> PassResult:
        score: Score
        score, diags = read_score(path, track=self.track, part=self.part, chords=self.chords,
                                  tempo_scale=self.tempo_scale, limits=ctx.rig.score_limits)
        return PassResult(score, tuple(diags))
