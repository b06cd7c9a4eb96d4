"""Writes the MusicXML fixtures beside this file (run from the repository root with the project's venv):
small parts on open strings, one feature each. Written for cellocc; CC0."""
from __future__ import annotations

from pathlib import Path

from music21 import clef, metadata, meter, note, spanner, stream, tempo

HERE = Path(__file__).resolve().parent


def slurred_crossings() -> stream.Score:
    """Two slurs across the adjacent D and A strings (D-A-D, then A-D-A, each in one bow), a detached
    note after each, at quarter = 96."""
    part = stream.Part()
    part.partName = "Violoncello"
    bars = [["D3", "A3", "D3", "A3"], ["A3", "D3", "A3", "D3"]]
    for i, pitches in enumerate(bars, 1):
        m = stream.Measure(number=i)
        if i == 1:
            m.append([clef.BassClef(), meter.TimeSignature("4/4")])
            m.insert(0, tempo.MetronomeMark(number=96, referent=1.0))
        notes = [note.Note(p, quarterLength=1.0) for p in pitches]
        m.append(notes)
        part.append(m)
        part.insert(0, spanner.Slur(*notes[:3]))
    last = stream.Measure(number=3)
    last.append(note.Note("D3", quarterLength=4.0))
    part.append(last)
    score = stream.Score()
    score.metadata = metadata.Metadata(title="slurred crossings")
    score.insert(0, part)
    return score


def main() -> None:
    slurred_crossings().write("musicxml", str(HERE / "slurred_crossings.musicxml"))


if __name__ == "__main__":
    main()
