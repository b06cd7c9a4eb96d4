"""Write the shipped scores from readable note lists: `python scores/generate.py`.

Every piece is an open-string version (the robot has no left hand): a token
is a string letter or MIDI pitch with an optional length in beats
(`D`, `A:2`, `57:0.5`), `r:BEATS` is a rest. Tunes are public domain.
"""
from __future__ import annotations

import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from compiler.frontend.midi_build import Track, build_midi  # noqa: E402

OPEN = {"C": 36, "G": 43, "D": 50, "A": 57}


def notes(text: str, default_beats: float = 1.0, start: float = 0.0, velocity: int = 80) -> tuple:
    out, t = [], start
    for tok in text.split():
        name, _, beats = tok.partition(":")
        dur = float(beats) if beats else default_beats
        if name != "r":
            pitch = OPEN[name] if name in OPEN else int(name)
            out.append((t, dur, pitch, velocity))
        t += dur
    return tuple(out)


TWINKLE = ("D D A A A A A:2 D D D D D D D:2 A A D D D D D:2 A A D D D D D:2 "
           "D D A A A A A:2 D D D D D D D:2")
LONG_LONG_AGO = ("D D D D D D A:2 A A A A D:3 r:1 D D D D D D A:2 A A D D D:3 r:1 "
                 "A A A A A A D:2 A A A A D:3 r:1 D D D D D D A:2 A A D D D:3 r:1")
# Crossings fall after quarter notes only (eighths stay on one string), and
# only between neighbouring strings.
MINUET = ("D:1 G:0.5 G:0.5 G:0.5 G:0.5 G:1 D:1 D:1 A:1 D:0.5 D:0.5 D:0.5 D:0.5 D:1 G:1 G:1 "
          "D:1 A:0.5 A:0.5 A:0.5 A:0.5 A:1 D:1 D:1 A:1 D:0.5 D:0.5 D:0.5 D:0.5 D:1 D:1 G:1 G:3")
LIGHTLY_ROW = ("A D D:2 D D D:2 D D D D D D D:2 A D D:2 D D D:2 D D D D D:3 r:1 "
               "D D D D D D D:2 D D D D D D D:2 A D D:2 D D D:2 D D D D D:3 r:1")
# Neighbouring strings every second note, then C<->A jumps (the longest crossing) in half notes.
CROSSINGS = " ".join(["D A"] * 4 + ["G D"] * 4 + ["C G"] * 4 + ["A D G C C G D A"]) + " C:2 A:2 D:2"
FAST = " ".join(["D D A A"] * 8 + ["G G D D"] * 8) + " D:2"
LONG_NOTES = "D:8 r:1 A:6 r:2 G:4 G:4 r:0.5 C:10 D:1 r:3 A:12"
RESTS = "D r A r:0.5 A:0.5 A D:2 r:2 G G r:0.5 D A:2 r:4 D:4"


def main() -> None:
    here = Path(__file__).resolve().parent
    pieces = {
        "twinkle": build_midi([Track("Twinkle (open strings)", notes(TWINKLE))],
                              tempi=[(0, 120)], title="Twinkle Twinkle Little Star"),
        "long_long_ago": build_midi([Track("Long, Long Ago", notes(LONG_LONG_AGO))],
                                    tempi=[(0, 96)], title="Long, Long Ago (Bayley)"),
        "minuet_g": build_midi([Track("Minuet in G", notes(MINUET))], tempi=[(0, 80)],
                               time_signatures=[(0, 3, 4)], title="Minuet in G (Petzold)"),
        "lightly_row": build_midi([Track("Lightly Row", notes(LIGHTLY_ROW))], tempi=[(0, 108)],
                                  title="Lightly Row"),
        # A string change every second note at a tempo the reference rig holds.
        "etude_crossings": build_midi([Track("crossing etude", notes(CROSSINGS))], tempi=[(0, 46)],
                                      title="Etude: string crossings"),
        # Perpetual-motion eighths at 120 bpm, changing string every second note: too fast
        # for the arm (use it with --timing strict or --tempo-scale).
        "etude_fast": build_midi([Track("fast etude", notes(FAST, 0.5))], tempi=[(0, 120)],
                                 title="Etude: perpetual motion"),
        "etude_long_notes": build_midi([Track("long notes", notes(LONG_NOTES))], tempi=[(0, 60)],
                                       title="Etude: long notes and several bows"),
        "etude_tempo": build_midi(
            [Track("tempo changes", notes(RESTS + " " + RESTS.replace("D:4", "D:2"), start=0.0))],
            tempi=[(0, 66), (8, 88), (16, 56), (24, 96)],
            time_signatures=[(0, 4, 4), (16, 3, 4)], title="Etude: tempo changes and rests"),
        # Type 1 with a conductor track (tempo, meter), the cello line, and percussion on channel 10.
        "conductor": build_midi(
            [Track("Cello", notes(TWINKLE[:60])),
             Track("Drums", tuple((b, 0.25, 38) for b in range(0, 16)), channel=9)],
            tempi=[(0, 96), (8, 108)], conductor=True, title="Twinkle with a conductor track"),
    }
    for name, mid in pieces.items():
        mid.save(str(here / f"{name}.mid"))
        print(f"scores/{name}.mid: {sum(len(t) for t in mid.tracks)} messages")


if __name__ == "__main__":
    main()
