"""Build MIDI files from readable note tuples (for the shipped scores and the tests).

A note is `(onset_beats, duration_beats, pitch)` or with a fourth item, the
velocity; beats are quarter notes. Tempo changes are `(beat, bpm)`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mido

Note = tuple  # (onset_beats, duration_beats, pitch[, velocity])


@dataclass(frozen=True)
class Track:
    name: str
    notes: tuple[Note, ...]
    channel: int = 0
    extra: tuple[tuple[float, mido.MetaMessage], ...] = field(default=())  # (beat, meta message)


def build_midi(tracks: list[Track], *, tempi: list[tuple[float, float]] = ((0.0, 120.0),),
               time_signatures: list[tuple[float, int, int]] = ((0.0, 4, 4),), ticks_per_beat: int = 480,
               midi_type: int = 1, conductor: bool = False, title: str | None = None) -> mido.MidiFile:
    """A type 0 or 1 MidiFile. With `conductor`, tempo and meter sit in a track of their own."""
    def tick(beat: float) -> int:
        return round(beat * ticks_per_beat)

    meta: list[tuple[int, int, mido.Message]] = []
    if title is not None:
        meta.append((0, 0, mido.MetaMessage("track_name", name=title)))
    for beat, bpm in tempi:
        meta.append((tick(beat), 1, mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(bpm))))
    for beat, num, den in time_signatures:
        meta.append((tick(beat), 1, mido.MetaMessage("time_signature", numerator=num, denominator=den)))

    def events(tr: Track) -> list[tuple[int, int, mido.Message]]:
        ev = [(0, 0, mido.MetaMessage("track_name", name=tr.name))] if tr.name else []
        for beat, m in tr.extra:
            ev.append((tick(beat), 1, m))
        for n in tr.notes:
            onset, dur, pitch = n[0], n[1], n[2]
            vel = n[3] if len(n) > 3 else 80
            # note-offs sort before note-ons at the same tick (priority 2 < 3), except a
            # zero-length note's own note-off, which must follow its note-on (4)
            off_priority = 4 if tick(onset + dur) == tick(onset) else 2
            ev.append((tick(onset), 3, mido.Message("note_on", note=pitch, velocity=vel, channel=tr.channel)))
            ev.append((tick(onset + dur), off_priority,
                       mido.Message("note_off", note=pitch, velocity=0, channel=tr.channel)))
        return ev

    def to_track(ev: list[tuple[int, int, mido.Message]]) -> mido.MidiTrack:
        out = mido.MidiTrack()
        last = 0
        for t, _, msg in sorted(ev, key=lambda e: (e[0], e[1])):
            out.append(msg.copy(time=t - last))
            last = t
        out.append(mido.MetaMessage("end_of_track", time=0))
        return out

    mid = mido.MidiFile(type=midi_type, ticks_per_beat=ticks_per_beat)
    if midi_type == 0:
        ev = list(meta)
        for tr in tracks:
            ev += [e for e in events(tr) if e[2].type != "track_name"]
        mid.tracks.append(to_track(ev))
    elif conductor:
        mid.tracks.append(to_track(meta))
        for tr in tracks:
            mid.tracks.append(to_track(events(tr)))
    else:
        mid.tracks.append(to_track(meta + events(tracks[0])))
        for tr in tracks[1:]:
            mid.tracks.append(to_track(events(tr)))
    return mid
