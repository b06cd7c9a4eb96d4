"""Writes the shipped MusicXML scores with music21 (run from the repository root with the project's venv):

- scores/twinkle_bowed.musicxml: Twinkle on the open D and A strings with what a part says and MIDI
  does not: bow marks, slurs, staccato, an accent, dynamics, a crescendo hairpin, a metronome mark, a
  repeat with first and second endings, a tie and a fermata. Public domain melody, CC0 file.
- scores/etude_open_strings.musicxml: an open-string étude using every feature cellocc reads (compile
  it with `--chords double`). Written for cellocc, CC0.
"""
from __future__ import annotations

from pathlib import Path

from music21 import (articulations, bar, chord, clef, dynamics, expressions, meter, metadata, note, spanner,
                     stream, tempo, tie)


def _n(pitch: str, beats: float = 1.0, *marks) -> note.Note:
    n = note.Note(pitch, quarterLength=beats)
    for m in marks:
        (n.expressions if isinstance(m, expressions.Fermata) else n.articulations).append(m)
    return n


def _cello_part(bpm: int) -> tuple[stream.Part, stream.Measure]:
    """A cello part and its first measure: bass clef, 4/4, a quarter = bpm, p."""
    part = stream.Part()
    part.partName = "Violoncello"
    m1 = stream.Measure(number=1)
    m1.append([clef.BassClef(), meter.TimeSignature("4/4")])
    m1.insert(0, tempo.MetronomeMark(number=bpm, referent=1.0))
    m1.insert(0, dynamics.Dynamic("p"))
    return part, m1


def twinkle() -> stream.Score:
    part, m1 = _cello_part(96)
    m1.append([_n("D3", 1, articulations.DownBow()), _n("D3", 1, articulations.UpBow()),
               _n("A3", 1, articulations.DownBow()), _n("A3", 1, articulations.UpBow())])
    m2 = stream.Measure(number=2)
    a, b = _n("A3", 1, articulations.DownBow()), _n("A3")  # a slurred pair, then a half note written tied
    t1, t2 = _n("A3", 1, articulations.UpBow()), _n("A3")
    t1.tie, t2.tie = tie.Tie("start"), tie.Tie("stop")
    m2.append([a, b, t1, t2])
    part.insert(0, spanner.Slur(a, b))
    m3 = stream.Measure(number=3)
    m3.insert(0, dynamics.Dynamic("mf"))
    s3 = [_n("D3", 1, articulations.Staccato()), _n("D3", 1, articulations.Staccato()), _n("D3"), _n("D3")]
    m3.append(s3)
    part.insert(0, dynamics.Crescendo(s3[2], s3[3]))
    m4 = stream.Measure(number=4)  # first ending
    m4.insert(0, dynamics.Dynamic("f"))
    m4.append([_n("D3", 1, articulations.Accent()), _n("D3"), _n("D3", 2)])
    m4.rightBarline = bar.Repeat(direction="end")
    m1.leftBarline = bar.Repeat(direction="start")
    m5 = stream.Measure(number=5)  # second ending: a slurred pair, then the last note held up-bow
    c, d = _n("D3"), _n("D3")
    m5.append([c, d, _n("D3", 2, articulations.UpBow(), expressions.Fermata())])
    part.insert(0, spanner.Slur(c, d))
    m5.rightBarline = bar.Barline("final")
    part.append([m1, m2, m3, m4, m5])
    part.insert(0, spanner.RepeatBracket(m4, number=1))
    part.insert(0, spanner.RepeatBracket(m5, number=2))
    score = stream.Score()
    score.metadata = metadata.Metadata(title="Twinkle, bowed (open strings)")
    score.insert(0, part)
    return score


def etude() -> stream.Score:
    """Six bars on the open strings, a repeat with two endings: bow marks, a slur across D and A, a
    slur on one string, a tie, two tempo marks, p/mf/f with sf and fp, a crescendo and a diminuendo,
    staccato, accent, tenuto and portato, a grace note, double stops on D+A and G+D, a fermata."""
    part, m1 = _cello_part(60)
    m1.leftBarline = bar.Repeat(direction="start")
    s1 = [_n("D3"), _n("A3")]  # a slurred crossing: D to A in one bow
    m1.append([_n("D3", 1, articulations.DownBow()), _n("D3", 1, articulations.UpBow()), *s1])
    part.insert(0, spanner.Slur(*s1))
    m2 = stream.Measure(number=2)  # a crescendo to f over tenuto, portato and a tied note
    t1, t2 = _n("D3", 2), _n("D3")
    t1.tie, t2.tie = tie.Tie("start"), tie.Tie("stop")
    g = [_n("G2", 1, articulations.Tenuto()), _n("G2", 1, articulations.DetachedLegato()), t1]
    m2.append(g)
    part.insert(0, dynamics.Crescendo(g[0], t1))
    m3 = stream.Measure(number=3)
    m3.insert(0, dynamics.Dynamic("f"))
    a3 = _n("A3", 1, articulations.Accent())
    m3.append([t2, _n("A3", 1, articulations.Staccato()), _n("A3", 1, articulations.Staccato()), a3])
    m4 = stream.Measure(number=4)  # first ending: sf, then a double stop on D+A
    m4.append([_n("D3"), _n("D3"), chord.Chord(["D3", "A3"], quarterLength=2.0)])
    m4.insert(1.0, dynamics.Dynamic("sf"))  # after the notes: append places after the last element
    m4.rightBarline = bar.Repeat(direction="end")
    m5 = stream.Measure(number=5)  # second ending: slower, fp on a double stop, a grace note before C
    m5.insert(0, tempo.MetronomeMark(number=50, referent=1.0))
    m5.insert(0, dynamics.Dynamic("fp"))
    grace = note.Note("G2").getGrace()
    m5.append([chord.Chord(["G2", "D3"], quarterLength=2.0), grace, _n("C2"), _n("C2")])
    m6 = stream.Measure(number=6)  # a diminuendo across a slur on G, then the G+D double stop, a fermata
    m6.insert(0, dynamics.Dynamic("mf"))
    s6 = [_n("G2"), _n("G2")]
    last = chord.Chord(["G2", "D3"], quarterLength=2.0)
    last.expressions.append(expressions.Fermata())
    m6.append([*s6, last])
    part.insert(0, spanner.Slur(*s6))
    part.insert(0, dynamics.Diminuendo(s6[0], s6[1]))
    m6.rightBarline = bar.Barline("final")
    part.append([m1, m2, m3, m4, m5, m6])
    part.insert(0, spanner.RepeatBracket(m4, number=1))
    part.insert(0, spanner.RepeatBracket([m5, m6], number=2))
    score = stream.Score()
    score.metadata = metadata.Metadata(title="Open-string étude")
    score.insert(0, part)
    return score


def main(names: list[str]) -> None:
    """Writes the named scores (all when none is named)."""
    here = Path(__file__).resolve().parent
    for name, make in (("twinkle_bowed", twinkle), ("etude_open_strings", etude)):
        if names and name not in names:
            continue
        out = here / f"{name}.musicxml"
        make().write("musicxml", str(out))
        print(f"{out.relative_to(Path.cwd()) if out.is_relative_to(Path.cwd()) else out}")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
