"""Chords under `--chords double`: double stops, and chords broken as cellists break them.

Each pitch of a chord goes to its string as the strings pass assigns it (`string_for_pitch`:
open, or fingered in first position). Then (README, Double stops):

- two notes on adjacent strings: one note, a double stop (`ScoreNote.double_stop_pitch` the lower);
- otherwise (two notes on strings further apart, three or four notes) the chord is broken in one
  bow: first the lower two (a double stop if their strings are adjacent, else the lowest note
  alone) for min(BROKEN_FIRST_MAX_S, BROKEN_FIRST_FRACTION of the chord), then the upper two (a
  double stop if adjacent, else the top note alone) for the rest: the top note is held;
- two pitches on one string cannot sound together: the one-line error naming the chord's place.

A unison written twice is one pitch.
"""
from __future__ import annotations

from dataclasses import dataclass

from compiler.errors import ScoreError, Where
from compiler.ir.common import String, note_name

# The broken chord's first part: at most this long [s, score clock], and at most this fraction of the chord.
BROKEN_FIRST_MAX_S = 0.12
BROKEN_FIRST_FRACTION = 1.0 / 3.0
LOWEST_PITCH = 36  # C2, the open C string


@dataclass(frozen=True, slots=True)
class ChordPart:
    """One note a chord is played as: `pitch` (the upper, or only, note), the double stop's lower
    pitch or None, and the fraction of the chord's duration it starts at and lasts."""

    pitch: int
    double_stop_pitch: int | None
    start_fraction: float
    fraction: float


def chord_parts(pitches: list[int] | tuple[int, ...], duration_s: float, path: str,
                where: Where) -> tuple[ChordPart, ...]:
    """The notes a chord (two or more pitches, any order) is played as, by the rule above."""
    ps = sorted(set(pitches))
    names = ", ".join(note_name(p) for p in ps)
    if ps[0] < LOWEST_PITCH:
        raise ScoreError(f"chord {names}: {note_name(ps[0])} is below C2, the cello's open C string; transpose the "
                         "part", path=path, where=where)
    if len(ps) == 1:
        return (ChordPart(ps[0], None, 0.0, 1.0),)
    from compiler.passes.strings import string_for_pitch  # the pass loads the rig's modules: not at start-up

    strings = [string_for_pitch(p)[0] for p in ps]
    for a, b, sa, sb in zip(ps, ps[1:], strings, strings[1:]):
        if sa is sb:
            raise ScoreError(f"chord {names}: {note_name(a)} and {note_name(b)} both fall on the {sa.value} string "
                             "(first position), and one string sounds one note; rewrite the chord, or use "
                             "--chords top or --chords bottom to keep one note", path=path, where=where)

    def part(lo: int, hi: int, start: float, fraction: float) -> ChordPart:
        """The pair ps[lo], ps[hi] as a double stop if their strings are adjacent, else the note named by
        `keep` (the lowest of the lower pair, the top of the upper)."""
        if _adjacent(strings[lo], strings[hi]):
            return ChordPart(ps[hi], ps[lo], start, fraction)
        keep = ps[lo] if start == 0.0 else ps[hi]
        return ChordPart(keep, None, start, fraction)

    if len(ps) == 2 and _adjacent(strings[0], strings[1]):
        return (ChordPart(ps[1], ps[0], 0.0, 1.0),)
    first = min(BROKEN_FIRST_MAX_S / duration_s, BROKEN_FIRST_FRACTION) if duration_s > 0 else BROKEN_FIRST_FRACTION
    return (part(0, 1, 0.0, first), part(len(ps) - 2, len(ps) - 1, first, 1.0 - first))


def _adjacent(a: String, b: String) -> bool:
    return abs(a.order - b.order) == 1
