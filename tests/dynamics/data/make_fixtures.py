"""Writes the dynamics fixtures beside this file (run from the repository root with the project's
venv): one small MusicXML part per feature on the open D and A strings, an étude using all of
them, and a MIDI file with velocities 110 and 30. Written for cellocc; CC0."""
from __future__ import annotations

from pathlib import Path

import mido
from music21 import articulations, clef, dynamics, metadata, meter, note, spanner, stream, tempo

HERE = Path(__file__).resolve().parent


def _n(pitch: str, beats: float = 1.0, *arts) -> note.Note:
    n = note.Note(pitch, quarterLength=beats)
    n.articulations.extend(arts)
    return n


def _part(title: str, bars: list[list], marks: dict[int, str] = {}, spanners=()) -> stream.Score:
    """bars of notes at quarter = 60 in 4/4; marks: bar -> dynamic at its start."""
    part = stream.Part()
    part.partName = "Violoncello"
    for i, notes in enumerate(bars, 1):
        m = stream.Measure(number=i)
        if i == 1:
            m.append([clef.BassClef(), meter.TimeSignature("4/4")])
            m.insert(0, tempo.MetronomeMark(number=60, referent=1.0))
        if i in marks:
            m.insert(0, dynamics.Dynamic(marks[i]))
        m.append(notes)
        part.append(m)
    for sp in spanners:
        part.insert(0, sp)
    score = stream.Score()
    score.metadata = metadata.Metadata(title=title)
    score.insert(0, part)
    return score


def levels() -> stream.Score:
    return _part("p then f", [[_n("D3"), _n("D3"), _n("A3"), _n("A3")],
                              [_n("D3"), _n("D3"), _n("A3"), _n("A3")]], {1: "p", 2: "f"})


def crescendo() -> stream.Score:
    notes = [_n("D3") for _ in range(8)]
    return _part("crescendo pp to ff", [notes[:4], notes[4:], [_n("D3", 4)]], {1: "pp", 3: "ff"},
                 [dynamics.Crescendo(notes[0], notes[7])])


def slur_crescendo() -> stream.Score:
    notes = [_n("D3") for _ in range(4)]
    return _part("a slur under a crescendo", [notes, [_n("D3", 2), _n("D3", 2)]], {1: "p", 2: "f"},
                 [spanner.Slur(*notes), dynamics.Crescendo(notes[0], notes[3])])


def staccato() -> stream.Score:
    return _part("staccato", [[_n("D3", 1, articulations.Staccato()) for _ in range(4)],
                              [_n("D3") for _ in range(4)]], {1: "mf"})


def accents() -> stream.Score:
    return _part("accents", [[_n("D3", 1, articulations.Accent()), _n("D3"),
                                     _n("D3", 1, articulations.Accent()), _n("D3")],
                                    [_n("D3", 2), _n("D3", 2)]], {1: "mf"})


def etude() -> stream.Score:
    """Every feature on D and A: p and f, a crescendo across a slur, staccato, an accent."""
    slur = [_n("D3"), _n("D3"), _n("A3"), _n("A3")]
    bars = [[_n("D3"), _n("D3"), _n("A3"), _n("A3")],
            slur,
            [_n("A3", 1, articulations.Staccato()), _n("A3", 1, articulations.Staccato()),
             _n("D3", 1, articulations.Accent()), _n("D3")],
            [_n("D3", 2), _n("A3", 2)]]
    return _part("dynamics étude", bars, {1: "p", 3: "f"},
                 [spanner.Slur(*slur), dynamics.Crescendo(slur[0], slur[3])])


def sf_fp() -> stream.Score:
    """In a p bar on D: a plain note, an sf, an fp, a plain note; an f bar on A (where f is below the
    force cap) with an sf on its second beat; then an fp on D: sf and fp act on their note only (fp
    leaves p behind it)."""
    bar1 = [_n("D3"), _n("D3"), _n("D3"), _n("D3")]
    bar2 = [_n("A3"), _n("A3"), _n("A3"), _n("A3")]
    score = _part("sf and fp", [bar1, bar2, [_n("D3", 2), _n("D3", 2)]], {1: "p"})
    m1, m2 = score.parts[0].getElementsByClass("Measure")[:2]
    m1.insert(1.0, dynamics.Dynamic("sf"))
    m1.insert(2.0, dynamics.Dynamic("fp"))
    m2.insert(0.0, dynamics.Dynamic("f"))
    m2.insert(1.0, dynamics.Dynamic("sfz"))
    m3 = score.parts[0].getElementsByClass("Measure")[2]
    m3.insert(0.0, dynamics.Dynamic("fp"))
    return score


def velocities(path: Path) -> None:
    """Four D3 quarter notes at 60 bpm: two at velocity 110, two at 30."""
    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    tr.append(mido.MetaMessage("set_tempo", tempo=1_000_000, time=0))
    for vel in (110, 110, 30, 30):
        tr.append(mido.Message("note_on", note=50, velocity=vel, time=0))
        tr.append(mido.Message("note_off", note=50, velocity=0, time=480))
    mid.save(str(path))


def main(names: list[str]) -> None:
    """Writes the named fixtures (all when none is named)."""
    for name, make in (("levels", levels), ("crescendo", crescendo), ("slur_crescendo", slur_crescendo),
                       ("staccato", staccato), ("accents", accents), ("etude_dynamics", etude), ("sf_fp", sf_fp)):
        if names and name not in names:
            continue
        make().write("musicxml", str(HERE / f"{name}.musicxml"))
    if not names or "velocity_110_30" in names:
        velocities(HERE / "velocity_110_30.mid")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
