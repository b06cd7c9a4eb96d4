"""The compile's options (CompileOptions) and what follows from them alone (the roll policy)."""
from __future__ import annotations

from dataclasses import dataclass

from compiler.choices import DEFAULT_CROSSINGS, DEFAULT_MOTION
from compiler.legato.rolls import RollPolicy


@dataclass(frozen=True)
class CompileOptions:
    target: str | None = None
    bowings: str | None = None
    profile: str = "default"
    track: str | None = None
    part: str | None = None  # MusicXML
    chords: str = "error"
    timing: str = "recover"
    tempo_scale: float = 1.0
    dump_ir_after: str | None = None
    refuse_large: bool = False
    checks: bool = True  # False only for benchmarks: skips the motion, clearance and torque checks
    motion: str = DEFAULT_MOTION  # legato: one Trajectory per phrase; moves: rest-to-rest moves
    crossings: str = DEFAULT_CROSSINGS  # roll: adjacent strings in contact (with --motion legato); lift
    # the compile's own: notes before which a roll was too fast for the arm and is lifted instead
    no_roll_before: frozenset[int] = frozenset()


def roll_policy(opts: CompileOptions) -> RollPolicy:
    """Rolls where the motion can play them: --motion legato, --crossings roll, not profile paper
    (the rest-to-rest rolls of --motion moves are the roll branch's)."""
    return RollPolicy(enabled=opts.motion == "legato" and opts.crossings == "roll" and opts.profile != "paper",
                      forbidden=opts.no_roll_before)
