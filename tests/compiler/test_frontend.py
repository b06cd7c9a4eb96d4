"""The MIDI frontend (compiler/frontend/midi.py): tempo maps, meter, note pairing,
monophony, part selection, tempo scale and velocities.

Expected times are worked out by hand in each test: seconds = beats * 60 / bpm,
summed over the tempo map, minus the first note's onset (score time 0).
"""
from __future__ import annotations

import pytest
from mido import MetaMessage

from compiler.errors import Level, ScoreError
from compiler.frontend.midi import read_midi
from compiler.frontend.midi_build import Track

ABS = 1e-9


def onsets(score) -> list[float]:
    return [n.onset_s for n in score.notes]


def durations(score) -> list[float]:
    return [n.duration_s for n in score.notes]


def codes(diags) -> list[str]:
    return [d.code for d in diags]


# --- tempo -------------------------------------------------------------------------------------

# Tempo map: 60 bpm (1 s a beat) from beat 0, 120 bpm (0.5 s) from beat 2, 90 bpm from beat 5.
# A file holds integer microseconds a quarter: 90 bpm is written 666_667 us (mido.bpm2tempo
# rounds 666_666.67), so a beat at 90 bpm is 0.666667 s.
B90 = 0.666667
TEMPI = [(0, 60), (2, 120), (5, 90)]
# Notes from beat 1, so score time 0 is beat 1 = 1.0 s of file time.
TEMPO_NOTES = ((1, 1, 36), (2, 1, 43), (3, 1.5, 50), (4.5, 1, 57), (6, 1, 50))


def file_seconds(beat: float) -> float:
    """Seconds of file time at `beat` under TEMPI, by hand."""
    if beat <= 2:
        return beat * 1.0
    if beat <= 5:
        return 2.0 + (beat - 2) * 0.5
    return 2.0 + 3 * 0.5 + (beat - 5) * B90


# onset_s = file_seconds(beat) - file_seconds(1):
#   beat 1   -> 1.0 - 1                           = 0
#   beat 2   -> 2.0 - 1                           = 1.0
#   beat 3   -> 2.0 + 0.5 - 1                     = 1.5
#   beat 4.5 -> 2.0 + 2.5 * 0.5 - 1               = 2.25
#   beat 6   -> 2.0 + 1.5 + 1 * 0.666667 - 1      = 3.166667
EXPECTED_ONSETS = [0.0, 1.0, 1.5, 2.25, 3.166667]
# durations: beat 1-2 at 60 bpm = 1.0; beat 2-3 at 120 = 0.5; beat 3-4.5 at 120 = 0.75;
#   beat 4.5-5.5 crosses the change at 5: 0.5 * 0.5 + 0.5 * 0.666667 = 0.5833335; beat 6-7 at 90 = 0.666667
EXPECTED_DURATIONS = [1.0, 0.5, 0.75, 0.5833335, 0.666667]


def test_hand_computation_matches_the_helper():
    assert [file_seconds(b) - file_seconds(1) for b, _, _ in TEMPO_NOTES] == pytest.approx(EXPECTED_ONSETS)
    assert [file_seconds(b + d) - file_seconds(b) for b, d, _ in TEMPO_NOTES] == pytest.approx(EXPECTED_DURATIONS)


def test_type1_conductor_track_tempo_applies_to_the_note_track(write_midi):
    path = write_midi(TEMPO_NOTES, tempi=TEMPI, conductor=True, midi_type=1)
    score, _ = read_midi(path)
    assert score.track == 1 and score.track_name == "Cello"
    assert onsets(score) == pytest.approx(EXPECTED_ONSETS, abs=ABS)
    assert durations(score) == pytest.approx(EXPECTED_DURATIONS, abs=ABS)
    assert [n.onset_beats for n in score.notes] == [1, 2, 3, 4.5, 6]


def test_type0_tempo_map(write_midi):
    path = write_midi(TEMPO_NOTES, tempi=TEMPI, midi_type=0)
    score, _ = read_midi(path)
    assert onsets(score) == pytest.approx(EXPECTED_ONSETS, abs=ABS)
    assert durations(score) == pytest.approx(EXPECTED_DURATIONS, abs=ABS)


def test_tempo_in_a_later_track_applies_to_an_earlier_one(write_midi):
    # track 0: meta only at 60 bpm; track 1: the notes; track 2: no notes, but the
    # set_tempo changes to 120 at beat 2 and to 90 at beat 5.
    later = Track("Tempo", (), extra=((2, MetaMessage("set_tempo", tempo=500_000)),
                                      (5, MetaMessage("set_tempo", tempo=666_667))))
    path = write_midi(tracks=[Track("Cello", TEMPO_NOTES), later], tempi=[(0, 60)], conductor=True)
    score, _ = read_midi(path)
    assert onsets(score) == pytest.approx(EXPECTED_ONSETS, abs=ABS)
    assert durations(score) == pytest.approx(EXPECTED_DURATIONS, abs=ABS)


def test_default_tempo_is_120_bpm(write_raw_midi, raw_track):
    # no set_tempo at all: 500_000 us a quarter note
    path = write_raw_midi(raw_track((0, "on", 50, 80), (1, "off", 50, 0), (2, "on", 57, 80), (3.5, "off", 57, 0)))
    score, _ = read_midi(path)
    assert onsets(score) == pytest.approx([0.0, 1.0])
    assert durations(score) == pytest.approx([0.5, 0.75])


# --- meter -------------------------------------------------------------------------------------

def test_time_signatures_give_bar_and_beat_across_a_3_4_to_4_4_change(write_midi):
    # 3/4 for two bars (beats 0..6), then 4/4: bar 3 starts at quarter 6.
    notes = ((0, 1, 50), (1, 1, 57), (2.5, 0.5, 50), (3, 1, 43), (5, 1, 50),
             (6, 1, 57), (7, 1, 50), (10, 1, 43), (13.5, 0.5, 36))
    path = write_midi(notes, tempi=[(0, 60)], time_signatures=[(0, 3, 4), (6, 4, 4)])
    score, _ = read_midi(path)
    assert [(n.bar, n.beat) for n in score.notes] == [
        (1, 1), (1, 2), (1, 3.5), (2, 1), (2, 3),  # 3/4
        (3, 1), (3, 2), (4, 1), (4, 4.5),  # 4/4 from quarter 6
    ]
    assert [(ts.onset_beats, ts.numerator, ts.denominator) for ts in score.time_signatures] == [(0, 3, 4), (6, 4, 4)]


def test_no_time_signature_means_4_4(write_raw_midi, raw_track):
    path = write_raw_midi(raw_track((0, "on", 50, 80), (1, "off", 50, 0), (5, "on", 57, 80), (6, "off", 57, 0)))
    score, _ = read_midi(path)
    assert [(n.bar, n.beat) for n in score.notes] == [(1, 1), (2, 2)]


def test_six_eight_counts_eighths(write_midi):
    # 6/8: a beat is an eighth (half a quarter); a bar is 3 quarters.
    path = write_midi(((0, 1, 50), (1.5, 1, 57), (3, 1, 50), (5.5, 0.5, 43)), time_signatures=[(0, 6, 8)])
    score, _ = read_midi(path)
    assert [(n.bar, n.beat) for n in score.notes] == [(1, 1), (1, 4), (2, 1), (2, 6)]


# --- note pairing ------------------------------------------------------------------------------

def test_same_pitch_overlaps_close_first_in_first_out(write_raw_midi, raw_track):
    # D3 on at beat 0, D3 on again at beat 1, then two offs at beats 2 and 3.
    # FIFO pairs (0..2) and (1..3); the first is cut at 1 by the monophonic line.
    # (LIFO would give (1..2) and (0..3), i.e. a second note of 1 beat, not 2.)
    path = write_raw_midi(raw_track((0, "on", 50, 70), (1, "on", 50, 90), (2, "off", 50, 0), (3, "off", 50, 0)),
                          ticks_per_beat=480)
    score, diags = read_midi(path)
    # 120 bpm: 0.5 s a beat
    assert onsets(score) == pytest.approx([0.0, 0.5])
    assert durations(score) == pytest.approx([0.5, 1.0])
    assert [n.velocity for n in score.notes] == [70, 90]
    assert "overlap-truncated" in codes(diags)


def test_note_on_with_velocity_zero_is_a_note_off(write_raw_midi, raw_track):
    path = write_raw_midi(raw_track((0, "on", 43, 80), (1, "on", 43, 0),  # velocity 0 closes G2
                                    (1, "on", 50, 80), (3, "on", 50, 0),
                                    (3, "on", 57, 80), (3.5, "off", 57, 64)))  # a real note_off, release velocity 64
    score, diags = read_midi(path)
    assert [n.pitch for n in score.notes] == [43, 50, 57]
    assert onsets(score) == pytest.approx([0.0, 0.5, 1.5])
    assert durations(score) == pytest.approx([0.5, 1.0, 0.25])
    assert [n.velocity for n in score.notes] == [80, 80, 80]  # the note_on's velocity, not the release
    assert diags == []


def test_zero_length_note_is_dropped_with_a_warning(write_raw_midi, raw_track):
    # G2 on and off at the same tick (beat 1), between two real notes.
    path = write_raw_midi(raw_track((0, "on", 36, 80), (1, "off", 36, 0),
                                    (1, "on", 43, 80), (1, "off", 43, 0),
                                    (1, "on", 50, 80), (2, "off", 50, 0)))
    score, diags = read_midi(path)
    assert [n.pitch for n in score.notes] == [36, 50]
    assert [n.index for n in score.notes] == [0, 1]
    [zero] = [d for d in diags if d.code == "zero-length-note"]
    assert zero.level is Level.WARNING
    assert "G2" in zero.message and "dropped" in zero.message
    assert (zero.where.bar, zero.where.beat) == (1, 2)


def test_zero_length_note_diagnostic_is_on_the_score_clock(write_raw_midi, raw_track):
    # The first note starts at beat 2 (1.0 s at 120 bpm); the zero-length G2 sits at beat 4,
    # i.e. 1.0 s after score time 0.
    path = write_raw_midi(raw_track((2, "on", 36, 80), (4, "off", 36, 0),
                                    (4, "on", 43, 80), (4, "off", 43, 0),
                                    (4, "on", 50, 80), (5, "off", 50, 0)))
    _, diags = read_midi(path)
    [zero] = [d for d in diags if d.code == "zero-length-note"]
    assert zero.where.time_s == pytest.approx(1.0)


def test_build_midi_zero_duration_gives_a_zero_length_note(write_midi):
    path = write_midi(((0, 1, 36), (1, 0, 43), (2, 1, 50)))
    score, diags = read_midi(path)
    assert [n.pitch for n in score.notes] == [36, 50]
    assert "zero-length-note" in codes(diags)


def test_unclosed_note_ends_with_its_track(write_raw_midi, raw_track):
    track = raw_track((0, "on", 50, 80))
    track.insert(-1, MetaMessage("text", text="end", time=960))  # the track runs 2 beats
    path = write_raw_midi(track)
    score, diags = read_midi(path)
    assert durations(score) == pytest.approx([1.0])
    assert codes(diags) == ["unclosed-note"]


# --- the monophonic line -----------------------------------------------------------------------

def test_large_legato_overlap_is_truncated_with_a_warning(write_midi):
    # 60 bpm: D3 written 0..1.1 overlaps A3 at 1.0 by 100 ms (> 50 ms)
    path = write_midi(((0, 1.1, 50), (1, 1, 57)), tempi=[(0, 60)])
    score, diags = read_midi(path)
    assert durations(score) == pytest.approx([1.0, 1.0])
    [w] = [d for d in diags if d.code == "overlap-truncated"]
    assert w.level is Level.WARNING
    assert "D3" in w.message and "100 ms" in w.message
    assert (w.where.note, w.where.bar, w.where.beat) == (0, 1, 1)


def test_small_legato_overlap_is_truncated_silently(write_midi):
    # 60 bpm: 40 ms of overlap (<= 50 ms) is a legato join, no warning
    path = write_midi(((0, 1.04, 50), (1, 1, 57)), tempi=[(0, 60)])
    score, diags = read_midi(path)
    assert durations(score) == pytest.approx([1.0, 1.0])
    assert "overlap-truncated" not in codes(diags)


def test_rests_are_kept(write_midi):
    path = write_midi(((0, 1, 50), (3, 1, 57)), tempi=[(0, 60)])
    score, _ = read_midi(path)
    assert onsets(score) == pytest.approx([0.0, 3.0])
    assert durations(score) == pytest.approx([1.0, 1.0])


# bar 2 beat 3 (4/4, quarter 6) holds G2 and D3 together
CHORD_NOTES = ((0, 1, 36), (1, 1, 43), (6, 1, 43), (6, 1, 50), (7, 1, 57))


def test_chord_is_an_error_naming_bar_beat_and_pitches(write_midi):
    path = write_midi(CHORD_NOTES, tempi=[(0, 60)])
    with pytest.raises(ScoreError) as exc:
        read_midi(path)
    err = exc.value
    assert err.path == str(path)
    assert (err.where.bar, err.where.beat) == (2, 3)
    assert "chord G2, D3" in err.message
    assert "--chords top" in err.message and "--chords bottom" in err.message
    assert err.one_line().startswith(f"{path}:bar 2 beat 3 ")


def test_chord_error_time_is_on_the_score_clock(write_midi):
    # the first note is at quarter 1 (1.0 s at 60 bpm); the chord at quarter 6 is 5.0 s later
    path = write_midi(CHORD_NOTES[1:], tempi=[(0, 60)])
    with pytest.raises(ScoreError) as exc:
        read_midi(path)
    assert exc.value.where.time_s == pytest.approx(5.0)


@pytest.mark.parametrize("chords, kept", [("top", 50), ("bottom", 43)])
def test_chords_top_and_bottom_keep_one_voice(write_midi, chords, kept):
    path = write_midi(CHORD_NOTES, tempi=[(0, 60)])
    score, diags = read_midi(path, chords=chords)
    assert [n.pitch for n in score.notes] == [36, 43, kept, 57]
    assert onsets(score) == pytest.approx([0, 1, 6, 7])
    [info] = [d for d in diags if d.code == "chord-reduced"]
    assert info.level is Level.INFO and (info.where.bar, info.where.beat) == (2, 3)


def test_unknown_chords_choice_is_refused(write_midi):
    path = write_midi(CHORD_NOTES)
    with pytest.raises(ScoreError, match="valid: error, double, top, bottom"):
        read_midi(path, chords="middle")


# --- part selection ----------------------------------------------------------------------------

CELLO = Track("Cello", ((0, 1, 50), (1, 1, 57), (2, 1, 50)), channel=0)
PIANO = Track("Piano", ((0, 1, 60), (1, 1, 64), (2, 1, 67), (3, 1, 72), (4, 1, 60)), channel=1)
DRUMS = Track("Drums", ((0, 0.5, 36), (1, 0.5, 38), (2, 0.5, 36), (3, 0.5, 38)), channel=9)


def test_the_only_track_with_notes_is_the_part(write_midi):
    path = write_midi(tracks=[CELLO], conductor=True)
    score, _ = read_midi(path)
    assert (score.track, score.track_name) == (1, "Cello")
    assert [n.pitch for n in score.notes] == [50, 57, 50]


def test_several_tracks_with_notes_need_a_choice(write_midi):
    path = write_midi(tracks=[CELLO, PIANO], conductor=True)
    with pytest.raises(ScoreError) as exc:
        read_midi(path)
    msg = exc.value.message
    assert exc.value.path == str(path)
    assert "2 tracks carry notes" in msg and "--track" in msg
    assert "track 1 'Cello': 3 notes" in msg
    assert "track 2 'Piano': 5 notes" in msg


@pytest.mark.parametrize("choice, name, first_pitch", [
    ("2", "Piano", 60), ("1", "Cello", 50), ("Cello", "Cello", 50), ("cello", "Cello", 50),
    ("PIANO", "Piano", 60), (" piano ", "Piano", 60),
])
def test_track_selected_by_number_or_name(write_midi, choice, name, first_pitch):
    path = write_midi(tracks=[CELLO, PIANO], conductor=True)
    score, _ = read_midi(path, track=choice)
    assert score.track_name == name
    assert score.notes[0].pitch == first_pitch


def test_unknown_track_lists_the_valid_ones(write_midi):
    path = write_midi(tracks=[CELLO, PIANO], conductor=True)
    with pytest.raises(ScoreError) as exc:
        read_midi(path, track="Viola")
    assert "--track 'Viola' matches no track" in exc.value.message
    assert "track 1 'Cello': 3 notes; track 2 'Piano': 5 notes" in exc.value.message


def test_percussion_track_is_ignored_when_choosing(write_midi):
    path = write_midi(tracks=[DRUMS, CELLO], conductor=True)
    score, _ = read_midi(path)
    assert score.track_name == "Cello"
    assert [n.pitch for n in score.notes] == [50, 57, 50]


def test_type0_channel_10_is_ignored_even_as_the_only_other_channel(write_midi):
    path = write_midi(tracks=[CELLO, DRUMS], midi_type=0)
    score, _ = read_midi(path)
    assert [n.pitch for n in score.notes] == [50, 57, 50]
    assert all(n.velocity == 80 for n in score.notes)


def test_type0_several_channels_need_a_choice_and_select_by_channel_number(write_midi):
    path = write_midi(tracks=[CELLO, PIANO, DRUMS], midi_type=0)
    with pytest.raises(ScoreError) as exc:
        read_midi(path)
    assert "2 channels carry notes" in exc.value.message
    assert "channel 1: 3 notes; channel 2: 5 notes" in exc.value.message
    assert "channel 10" not in exc.value.message.split("(")[0]
    score, _ = read_midi(path, track="2")  # channels count from 1
    assert [n.pitch for n in score.notes] == [60, 64, 67, 72, 60]


def test_only_percussion_is_no_score(write_midi):
    path = write_midi(tracks=[DRUMS], conductor=True)
    with pytest.raises(ScoreError, match="no notes"):
        read_midi(path)


# --- tempo scale and velocity ------------------------------------------------------------------

def test_tempo_scale_half_doubles_every_onset_and_duration(write_midi):
    path = write_midi(TEMPO_NOTES, tempi=TEMPI, conductor=True)
    plain, _ = read_midi(path)
    slow, _ = read_midi(path, tempo_scale=0.5)
    assert onsets(slow) == pytest.approx([2 * t for t in EXPECTED_ONSETS], abs=ABS)
    assert durations(slow) == pytest.approx([2 * d for d in EXPECTED_DURATIONS], abs=ABS)
    # beats, bars and pitches are the written ones
    assert [(n.onset_beats, n.duration_beats, n.bar, n.beat, n.pitch) for n in slow.notes] == \
        [(n.onset_beats, n.duration_beats, n.bar, n.beat, n.pitch) for n in plain.notes]
    assert slow.tempo_scale == 0.5


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), 1e-300, 0.04, 21.0])
def test_tempo_scale_must_be_a_sensible_number(write_midi, scale):
    path = write_midi(TEMPO_NOTES)
    with pytest.raises(ScoreError, match="--tempo-scale must be between 0.05 and 20"):
        read_midi(path, tempo_scale=scale)


def test_velocity_is_kept_on_every_note(write_midi):
    velocities = (1, 17, 64, 99, 127, 42)
    notes = tuple((i, 1, p, v) for i, (p, v) in enumerate(zip((36, 43, 50, 57, 59, 52), velocities)))
    path = write_midi(notes)
    score, _ = read_midi(path)
    assert tuple(n.velocity for n in score.notes) == velocities


def test_title_and_sha256_come_from_the_file(write_midi):
    import hashlib

    path = write_midi(((0, 1, 50),), conductor=True, title="Etude No. 1")
    score, _ = read_midi(path)
    assert score.title == "Etude No. 1"
    assert score.source_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
