"""MIDI file -> score IR (bytes read by compiler.frontend.smf).

Conventions follow the standard (and mido): delta ticks inside a track; the
tempo map is in microseconds per quarter note. Every tick is converted to
seconds through the whole tempo map at once (never by accumulating rounded
durations), so onsets cannot drift.
"""
from __future__ import annotations

import bisect
import hashlib
import math
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from compiler.choices import CHORD_CHOICES
from compiler.errors import Diagnostic, Level, MidiError, ScoreError, Where, quoted, sanitise_line
from compiler.frontend.chords import ChordPart, chord_parts
from compiler.frontend.smf import MAX_FILE_BYTES, Smf, parse_smf
from compiler.ir.common import ScoreSeconds, note_name
from compiler.ir.score import Score, ScoreNote, TimeSignature, dynamic_of_velocity

if TYPE_CHECKING:
    from compiler.rig import ScoreLimits

DEFAULT_TEMPO_US = 500_000  # 120 bpm, the MIDI default
PERCUSSION_CHANNEL = 9  # "channel 10" counted from 1
# A legato overlap longer than this truncates the earlier note with a warning.
LARGE_OVERLAP_S = 0.05
# A tempo scale outside this range is a typo, not a performance (0.05 makes 120 bpm 6 bpm).
MIN_TEMPO_SCALE, MAX_TEMPO_SCALE = 0.05, 20.0
# A file may hold other parts: all its tracks together may have this many times the notes
# score_limits.max_notes allows the part played (more is refused while reading).
NOTES_PER_PART_NOTE = 10
# A chord error names at most this many of its pitches.
CHORD_PITCHES_SHOWN = 6


@dataclass(frozen=True, slots=True)
class _RawNote:
    start_tick: int
    end_tick: int
    pitch: int
    velocity: int
    channel: int
    track: int


@dataclass(frozen=True, slots=True)
class TempoMap:
    """Piecewise-constant tempo: tick -> seconds, exactly."""

    ticks_per_beat: int
    change_ticks: tuple[int, ...]  # first is 0
    tempos_us: tuple[int, ...]  # microseconds per quarter note from each change
    change_seconds: tuple[float, ...]

    @classmethod
    def build(cls, ticks_per_beat: int, changes: list[tuple[int, int]]) -> "TempoMap":
        merged: dict[int, int] = {0: DEFAULT_TEMPO_US}
        for tick, tempo in sorted(changes, key=lambda c: c[0]):
            merged[tick] = tempo  # the last set_tempo at a tick wins
        ticks = sorted(merged)
        seconds = [0.0]
        for a, b in zip(ticks, ticks[1:]):
            seconds.append(seconds[-1] + tick2second(b - a, ticks_per_beat, merged[a]))
        return cls(ticks_per_beat, tuple(ticks), tuple(merged[t] for t in ticks), tuple(seconds))

    def seconds(self, tick: int) -> float:
        i = bisect.bisect_right(self.change_ticks, tick) - 1
        return self.change_seconds[i] + tick2second(tick - self.change_ticks[i], self.ticks_per_beat, self.tempos_us[i])


def tick2second(ticks: int, ticks_per_beat: int, tempo_us: int) -> float:
    """Ticks -> seconds at a constant tempo [µs per quarter note] (mido's convention)."""
    return ticks * tempo_us * 1e-6 / ticks_per_beat


@dataclass(frozen=True, slots=True)
class _Meter:
    """Time signatures as (tick, numerator, denominator) -> bar and beat of any tick."""

    ticks_per_beat: int
    sigs: tuple[tuple[int, int, int], ...]

    def bar_beat(self, tick: int) -> tuple[int, float]:
        bar = 1
        for i, (t0, num, den) in enumerate(self.sigs):
            t1 = self.sigs[i + 1][0] if i + 1 < len(self.sigs) else None
            beat_ticks = self.ticks_per_beat * 4 / den
            bar_ticks = beat_ticks * num
            if t1 is None or tick < t1:
                offset = tick - t0
                bars = math.floor(offset / bar_ticks + 1e-9)
                return bar + bars, 1 + (offset - bars * bar_ticks) / beat_ticks
            bar += math.ceil((t1 - t0) / bar_ticks - 1e-9)
        raise AssertionError("unreachable: the meter always has a first signature")


@dataclass(frozen=True, slots=True)
class Part:
    """A candidate line: one track (type 1) or one channel (type 0)."""

    number: int
    name: str
    notes: tuple[_RawNote, ...]


def checked_read_options(chords: str, tempo_scale: float, limits: ScoreLimits | None) -> ScoreLimits:
    """The options every frontend takes, checked (ScoreError naming the valid ones); the rig's default
    score limits when no rig gave them."""
    if limits is None:
        from compiler.rig import ScoreLimits  # only when no rig gave them
        limits = ScoreLimits()
    if chords not in CHORD_CHOICES:
        raise ScoreError(f"--chords {chords!r}; valid: {', '.join(CHORD_CHOICES)}")
    if not (math.isfinite(tempo_scale) and MIN_TEMPO_SCALE <= tempo_scale <= MAX_TEMPO_SCALE):
        raise ScoreError(f"--tempo-scale must be between {MIN_TEMPO_SCALE:g} and {MAX_TEMPO_SCALE:g}, got {tempo_scale}")
    return limits


def read_midi(path: str | Path, *, track: str | None = None, chords: str = "error",
              tempo_scale: float = 1.0, limits: ScoreLimits | None = None) -> tuple[Score, list[Diagnostic]]:
    """Read a MIDI file into a monophonic score; raises MidiError/ScoreError with the place.

    limits (the rig's score_limits; the defaults without one) are checked before
    anything proportional to a note's or the score's duration is built."""
    limits = checked_read_options(chords, tempo_scale, limits)
    p = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)  # a longer file is refused by its first bytes beyond the bound
    except OSError as exc:
        raise MidiError(f"cannot read file: {exc.strerror or exc}", path=p) from None
    digest = hashlib.sha256(data).hexdigest()
    max_note_ons = NOTES_PER_PART_NOTE * limits.max_notes
    mid = _PARSED.get((digest, max_note_ons)) or parse_smf(data, p, max_note_ons)
    _PARSED[(digest, max_note_ons)] = mid
    while len(_PARSED) > _PARSED_KEPT:
        del _PARSED[next(iter(_PARSED))]
    diags: list[Diagnostic] = []
    tempo_changes: list[tuple[int, int]] = []
    sigs: list[tuple[int, int, int]] = []
    title = ""
    parts_by_key: dict[int, list[_RawNote]] = defaultdict(list)
    names: dict[int, str] = {}
    stopped: list[tuple[int, int]] = []  # (track, tick) of tempo-0 events
    for ti, trk in enumerate(mid.tracks):
        tempo_changes += trk.tempos
        stopped += [(ti, tick) for tick, us in trk.tempos if us == 0]
        for tick, num, den in trk.time_signatures:
            if num < 1:
                raise MidiError(f"track {ti}: time signature {num}/{den} at tick {tick} is not a meter", path=p)
            sigs.append((tick, num, den))
        if trk.name is not None:
            names[ti] = sanitise_line(trk.name)
            if ti == 0:
                title = names[ti]
        open_notes: dict[tuple[int, int], deque[tuple[int, int]]] = defaultdict(deque)
        for tick, is_on, channel, pitch, velocity in trk.notes:
            if channel == PERCUSSION_CHANNEL:
                continue
            key = (channel, pitch)
            if is_on:
                open_notes[key].append((tick, velocity))
            elif open_notes[key]:
                start, vel = open_notes[key].popleft()  # same-pitch overlaps close first-in-first-out
                part = ti if mid.format == 1 else channel
                parts_by_key[part].append(_RawNote(start, tick, pitch, vel, channel, ti))
        for (channel, pitch), starts in open_notes.items():
            for start, vel in starts:
                part = ti if mid.format == 1 else channel
                parts_by_key[part].append(_RawNote(start, trk.end_tick, pitch, vel, channel, ti))
                diags.append(Diagnostic(Level.WARNING, "unclosed-note",
                                        f"{note_name(pitch)} has no note-off; it ends with its track"))
    tempo = TempoMap.build(mid.ticks_per_beat, tempo_changes)
    sigs_sorted = sorted({t: (t, n, d) for t, n, d in sorted(sigs)}.values())
    if not sigs_sorted or sigs_sorted[0][0] != 0:
        sigs_sorted.insert(0, (0, 4, 4))
    meter = _Meter(mid.ticks_per_beat, tuple(sigs_sorted))
    if stopped:
        ti, tick = stopped[0]
        bar, beat = meter.bar_beat(tick)
        raise MidiError(f"track {ti}, tick {tick}: the tempo is set to 0 microseconds per quarter note, which "
                        "stops time; the file's tempo map is damaged: set a real tempo there (e.g. 500000 = 120 bpm)",
                        path=p, where=Where(bar=bar, beat=beat))

    parts = [Part(k, names.get(k, "") if mid.format == 1 else f"channel {k + 1}", tuple(v))
             for k, v in sorted(parts_by_key.items()) if v]
    part = _choose_part(parts, track, p, mid.format)
    _check_count(part, limits, tempo, meter, tempo_scale, p, mid.format)
    notes = _monophonic(part.notes, tempo, meter, chords, tempo_scale, limits, p, diags)
    score = Score(source_path=p, source_sha256=digest, title=title,
                  track=part.number, track_name=part.name if mid.format == 1 else names.get(0, ""),
                  notes=notes, tempo_scale=tempo_scale,
                  time_signatures=tuple(TimeSignature(t / mid.ticks_per_beat, n, d) for t, n, d in sigs_sorted))
    return score, diags


# Parsed files by the SHA-256 of their bytes (read only): a tempo search reads its score once
# per trial tempo, and a changed file has another digest.
_PARSED: dict[tuple[str, int], Smf] = {}  # (digest, note-on bound it was read with)
_PARSED_KEPT = 4


def _choose_part(parts: list[Part], track: str | None, path: str, midi_type: int) -> Part:
    kind = "track" if midi_type == 1 else "channel"

    def listing() -> str:
        return "; ".join(f"{kind} {pt.number if midi_type == 1 else pt.number + 1}"
                         f"{' ' + repr(pt.name) if pt.name and midi_type == 1 else ''}: {len(pt.notes)} notes"
                         for pt in parts)

    if not parts:
        raise ScoreError("the score has no notes (percussion on channel 10 is never played)", path=path)
    if track is None:
        if len(parts) == 1:
            return parts[0]
        raise ScoreError(f"{len(parts)} {kind}s carry notes; choose one with --track N or NAME: {listing()}", path=path)
    for pt in parts:
        number = pt.number if midi_type == 1 else pt.number + 1
        if track.strip() == str(number) or (pt.name and track.strip().lower() == pt.name.lower()):
            return pt
    raise ScoreError(f"--track {quoted(track)} matches no {kind} with notes; valid: {listing()}", path=path)


def _check_count(part: Part, limits: ScoreLimits, tempo: TempoMap, meter: _Meter, tempo_scale: float,
                 path: str, midi_type: int) -> None:
    """Refuse a part with more notes than the rig allows, naming the first one past the limit,
    before any per-note work (diagnostics, chords, durations)."""
    if len(part.notes) <= limits.max_notes:
        return
    first = sorted(part.notes, key=lambda n: (n.start_tick, n.pitch))
    over = first[limits.max_notes]
    bar, beat = meter.bar_beat(over.start_tick)
    t_s = (tempo.seconds(over.start_tick) - tempo.seconds(first[0].start_tick)) / tempo_scale
    kind = "track" if midi_type == 1 else "channel"
    number = part.number if midi_type == 1 else part.number + 1
    raise ScoreError(f"{kind} {number} has {len(part.notes)} notes, more than the rig's score_limits.max_notes "
                     f"({limits.max_notes}); this is note {limits.max_notes}: split the score, or raise the limit "
                     "in the rig file", path=path,
                     where=Where(note=limits.max_notes, bar=bar, beat=beat, time_s=t_s))


def _check_note(k: int, n: _RawNote, onset_s: float, end_s: float, limits: ScoreLimits, bar: int, beat: float,
                path: str) -> None:
    """A note longer than score_limits.max_note_s, or ending past max_program_s, is refused by name."""
    where = Where(note=k, bar=bar, beat=beat, time_s=onset_s)
    if end_s - onset_s > limits.max_note_s:
        raise ScoreError(f"{note_name(n.pitch)} lasts {end_s - onset_s:.6g} s, longer than the rig's "
                         f"score_limits.max_note_s ({limits.max_note_s:g} s); shorten it (a damaged file, "
                         "a missing note-off?) or raise the limit in the rig file", path=path, where=where)
    if end_s > limits.max_program_s:
        raise ScoreError(f"{note_name(n.pitch)} ends {end_s:.6g} s into the score, past the rig's "
                         f"score_limits.max_program_s ({limits.max_program_s:g} s); split the score, or raise "
                         "the limit in the rig file", path=path, where=where)


def _monophonic(raw: tuple[_RawNote, ...], tempo: TempoMap, meter: _Meter, chords: str,
                tempo_scale: float, limits: ScoreLimits, path: str,
                diags: list[Diagnostic]) -> tuple[ScoreNote, ...]:
    tpb = tempo.ticks_per_beat
    played = [n for n in raw if n.end_tick > n.start_tick]
    # score time 0 is the first sounding note's onset; every place is given on that clock
    origin_s = tempo.seconds(min(n.start_tick for n in played)) if played else 0.0

    def score_s(tick: int) -> float:
        return (tempo.seconds(tick) - origin_s) / tempo_scale

    kept: list[_RawNote] = []
    for n in sorted(raw, key=lambda n: (n.start_tick, n.pitch)):
        if n.end_tick <= n.start_tick:
            bar, beat = meter.bar_beat(n.start_tick)
            diags.append(Diagnostic(Level.WARNING, "zero-length-note",
                                    f"{note_name(n.pitch)} has zero length and is dropped",
                                    Where(bar=bar, beat=beat, time_s=score_s(n.start_tick))))
            continue
        kept.append(n)
    # Chords: notes that start on the same tick.
    line: list[_RawNote] = []
    chord_of: dict[int, list[int]] = {}  # --chords double: line index -> the chord's pitches
    i = 0
    while i < len(kept):
        j = i
        while j + 1 < len(kept) and kept[j + 1].start_tick == kept[i].start_tick:
            j += 1
        group = kept[i:j + 1]
        if len(group) > 1:
            bar, beat = meter.bar_beat(group[0].start_tick)
            pitches = ", ".join(note_name(g.pitch) for g in group[:CHORD_PITCHES_SHOWN])
            if len(group) > CHORD_PITCHES_SHOWN:
                pitches += f" and {len(group) - CHORD_PITCHES_SHOWN} more"
            where = Where(bar=bar, beat=beat, time_s=score_s(group[0].start_tick))
            if chords == "error":
                raise ScoreError(f"chord {pitches}: use --chords double to play it (double stops, broken chords), "
                                 "or --chords top or --chords bottom to keep one voice", path=path, where=where)
            if chords == "double":
                chord_parts([g.pitch for g in group], 1.0, path, where)  # refused here, in time order, if unplayable
                # one entry: its top note, held as long as the chord's longest note
                top = max(group, key=lambda g: g.pitch)
                chord_of[len(line)] = [g.pitch for g in group]
                line.append(_RawNote(top.start_tick, max(g.end_tick for g in group), top.pitch,
                                     max(g.velocity for g in group), top.channel, top.track))
                i = j + 1
                continue
            choice = group[-1] if chords == "top" else group[0]
            diags.append(Diagnostic(Level.INFO, "chord-reduced",
                                    f"chord {pitches}: kept {note_name(choice.pitch)} (--chords {chords})", where))
            group = [choice]
        line.extend(group)
        i = j + 1
    if not line:
        raise ScoreError("the score has no notes of non-zero length", path=path)
    notes: list[ScoreNote] = []
    next_slur = 0
    for k, n in enumerate(line):
        end_tick = n.end_tick
        if k + 1 < len(line) and line[k + 1].start_tick < end_tick:
            nxt = line[k + 1].start_tick
            overlap_s = (tempo.seconds(end_tick) - tempo.seconds(nxt)) / tempo_scale
            if overlap_s > LARGE_OVERLAP_S:
                bar, beat = meter.bar_beat(n.start_tick)
                diags.append(Diagnostic(
                    Level.WARNING, "overlap-truncated",
                    f"{note_name(n.pitch)} overlaps the next note by {overlap_s * 1000:.0f} ms and is cut to a "
                    "legato join", Where(note=k, bar=bar, beat=beat, time_s=score_s(n.start_tick))))
            end_tick = nxt
        bar, beat = meter.bar_beat(n.start_tick)
        onset = score_s(n.start_tick)
        end = score_s(end_tick)
        _check_note(len(notes), n, onset, end, limits, bar, beat, path)
        where = Where(note=len(notes), bar=bar, beat=beat, time_s=onset)
        parts = chord_parts(chord_of[k], end - onset, path, where) if k in chord_of else \
            (ChordPart(n.pitch, None, 0.0, 1.0),)
        slur = None
        if len(parts) > 1:  # a broken chord is one bow
            slur, next_slur = next_slur, next_slur + 1
        beats = (end_tick - n.start_tick) / tpb
        for pt in parts:  # a broken chord's parts keep its bar and beat (the chord's place)
            notes.append(ScoreNote(index=len(notes), pitch=pt.pitch, velocity=n.velocity,
                                   onset_s=ScoreSeconds(onset + pt.start_fraction * (end - onset)),
                                   duration_s=pt.fraction * (end - onset),
                                   onset_beats=n.start_tick / tpb + pt.start_fraction * beats,
                                   duration_beats=pt.fraction * beats, bar=bar, beat=beat,
                                   dynamic=dynamic_of_velocity(n.velocity), slur=slur,
                                   double_stop_pitch=pt.double_stop_pitch))
    return tuple(notes)



