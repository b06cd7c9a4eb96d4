"""Each score IR field the MusicXML frontend fills, from small files written by hand (tests/musicxml/xmlfix.py)."""
from __future__ import annotations

import pytest

from xmlfix import direction, dynamic, items, note

from compiler.frontend.musicxml import read_musicxml
from compiler.ir.common import Bow
from compiler.ir.score import Articulation, Dynamic, HairpinKind
from compiler.rig import ScoreLimits

UP, DOWN = "<technical><up-bow/></technical>", "<technical><down-bow/></technical>"  # <notations>
# 4/4 at MusicXML's default 120 quarter notes a minute: a quarter note is 0.5 s


def test_bow_marks_are_read_on_notes_and_on_chords(xml):
    chord = [note("D3", notations=UP), note("A3", chord=True)]
    path = xml([[note("D3", notations=DOWN), note("A3", notations=UP), note("D3"), *chord]])
    with pytest.raises(Exception, match="chord D3, A3: use --chords double to play it"):
        read_musicxml(path)
    score, diags = read_musicxml(path, chords="top")
    assert [n.bow for n in score.notes] == [Bow.DOWN, Bow.UP, None, Bow.UP]
    assert score.notes[3].pitch == 57  # the top note of the chord, keeping the chord's mark
    assert [d.code for d in diags] == ["chord-reduced"]
    bottom, _ = read_musicxml(path, chords="bottom")
    assert bottom.notes[3].pitch == 50 and bottom.notes[3].bow is Bow.UP


def test_slurs_are_groups_and_a_repeated_slur_is_a_new_group(xml):
    m1 = [note("D3", notations='<slur number="1" type="start"/>'), note("D3"),
          note("A3", notations='<slur number="1" type="stop"/>'), note("A3"),
          '<barline location="right"><repeat direction="backward"/></barline>']
    score, _ = read_musicxml(xml([m1]))
    assert [n.slur for n in score.notes] == [0, 0, 0, None, 1, 1, 1, None]
    score.verify()


def test_ties_give_one_note(xml):
    m1 = [note("D3", "h", tie="start"), note("D3", "h", tie="stop")]
    m2 = [note("D3", "w", tie="start")]
    m3 = [note("D3", "q", tie="stop"), note("A3", "q"), note("r", "h")]
    score, _ = read_musicxml(xml([m1, m2, m3]))
    assert [(n.pitch, n.onset_s, n.duration_s, n.duration_beats) for n in score.notes] == [
        (50, 0.0, 2.0, 4.0), (50, 2.0, 2.5, 5.0), (57, 4.5, 0.5, 1.0)]


def test_repeats_with_endings_give_the_played_onsets(xml):
    m1 = ['<barline location="left"><repeat direction="forward"/></barline>', *items("D3 h, D3 h")]
    m2 = ['<barline location="left"><ending number="1" type="start"/></barline>', *items("A3 h, A3 h"),
          '<barline location="right"><ending number="1" type="stop"/><repeat direction="backward"/></barline>']
    m3 = ['<barline location="left"><ending number="2" type="start"/></barline>', *items("G2 w"),
          '<barline location="right"><ending number="2" type="stop"/></barline>']
    score, _ = read_musicxml(xml([m1, m2, m3]))
    # bar 1, first ending, bar 1 again, second ending
    assert [(n.bar, n.pitch, n.onset_s) for n in score.notes] == [
        (1, 50, 0.0), (1, 50, 1.0), (2, 57, 2.0), (2, 57, 3.0), (1, 50, 4.0), (1, 50, 5.0), (3, 43, 6.0)]
    assert [n.onset_beats for n in score.notes] == [0, 2, 4, 6, 8, 10, 12]


def test_articulations_and_staccato_under_a_slur_is_portato(xml):
    m1 = [note("D3", articulations="<staccato/>"), note("D3", articulations="<accent/>"),
          note("D3", articulations="<tenuto/>"), note("D3", articulations="<detached-legato/>")]
    m2 = [note("A3", articulations="<staccatissimo/><strong-accent/>"),
          note("A3", articulations="<staccato/>", notations='<slur type="start"/>'),
          note("A3", articulations="<staccato/>", notations='<slur type="stop"/>'), note("A3")]
    score, _ = read_musicxml(xml([m1, m2]))
    S, A, T, P = Articulation.STACCATO, Articulation.ACCENT, Articulation.TENUTO, Articulation.PORTATO
    assert [n.articulations for n in score.notes] == [(S,), (A,), (T,), (P,), (S, A), (P,), (P,), ()]


def test_a_dynamic_level_per_note(xml):
    m1 = [note("D3"), dynamic("p"), note("D3"), dynamic("sf"), note("D3"), note("D3")]
    m2 = [dynamic("fp"), note("A3"), note("A3"), dynamic("fff"), note("A3"), dynamic("sfz"), note("A3")]
    score, _ = read_musicxml(xml([m1, m2]))
    M = Dynamic
    # mf before any mark; sf on its note only; fp on its note, then p
    assert [n.dynamic for n in score.notes] == [M.MF, M.P, M.SF, M.P, M.FP, M.P, M.FFF, M.SF]
    assert [n.velocity for n in score.notes] == [80, 49, 112, 49, 96, 49, 126, 112]


def test_hairpins_rise_note_by_note_to_the_written_level_even_when_the_stop_opens_a_measure(xml):
    # music21 keeps only the wedge's first note here: the span comes from the wedge's offsets
    m1 = [dynamic("p"), note("D3"), direction('<wedge type="crescendo"/>'), note("D3"), note("D3"), note("D3")]
    m2 = [direction('<wedge type="stop"/>'), dynamic("f"), *items("A3 h, A3 h")]
    score, _ = read_musicxml(xml([m1, m2]))
    hp = [n.hairpin for n in score.notes]
    assert hp[0] is None and hp[4] is None and hp[5] is None
    assert all(h.kind is HairpinKind.CRESCENDO for h in hp[1:4])
    assert [(h.start_level, h.end_level) for h in hp[1:4]] == [(3.0, 4.0), (4.0, 5.0), (5.0, 6.0)]  # p .. f
    assert score.notes[4].dynamic is Dynamic.F


def test_a_diminuendo_with_no_level_after_it_falls_one_step(xml):
    m1 = [dynamic("f"), note("D3"), direction('<wedge type="diminuendo"/>'), note("D3"), note("D3"),
          direction('<wedge type="stop"/>'), note("D3")]
    score, _ = read_musicxml(xml([m1]))
    hp = [n.hairpin for n in score.notes]
    assert hp[0] is None and hp[3] is None
    assert [(h.kind, h.start_level, h.end_level) for h in hp[1:3]] == [
        (HairpinKind.DIMINUENDO, 6.0, 5.5), (HairpinKind.DIMINUENDO, 5.5, 5.0)]


def test_the_tempo_map_from_metronome_marks_and_sound_tempo(xml):
    m1 = [direction('<metronome><beat-unit>quarter</beat-unit><per-minute>60</per-minute></metronome>'),
          *items("D3 q, D3 q, D3 q, D3 q")]
    m2 = [direction("<words>piu mosso</words>", '<sound tempo="120"/>'), *items("A3 h, A3 h")]
    score, _ = read_musicxml(xml([m1, m2]))
    assert [(t.onset_beats, t.quarter_bpm) for t in score.tempo_map] == [(0.0, 60.0), (4.0, 120.0)]
    assert [n.onset_s for n in score.notes] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    scaled, _ = read_musicxml(xml([m1, m2], name="again.musicxml"), tempo_scale=0.5)
    assert [n.onset_s for n in scaled.notes] == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]


def test_fermatas_hold_the_rigs_factor_and_what_follows_moves_later(xml):
    m1 = [note("D3"), note("D3", notations="<fermata/>"), note("r", "q", notations="<fermata/>"), note("A3")]
    m2 = [note("A3", "h", tie="start"), note("A3", "h", tie="stop", notations="<fermata/>")]
    path = xml([m1, m2])
    score, _ = read_musicxml(path)
    assert [(n.onset_s, n.duration_s, n.fermata) for n in score.notes] == [
        (0.0, 0.5, False), (0.5, 1.0, True), (2.5, 0.5, False), (3.0, 4.0, True)]  # the rest held too
    triple, _ = read_musicxml(path, limits=ScoreLimits(fermata_factor=3.0))
    assert [n.duration_s for n in triple.notes] == [0.5, 1.5, 0.5, 6.0]


def test_grace_notes_are_dropped_with_a_warning(xml):
    score, diags = read_musicxml(xml([[note("E3", grace=True), *items("D3 q, D3 q, A3 h")]]))
    assert [n.pitch for n in score.notes] == [50, 50, 57] and score.notes[0].onset_s == 0.0
    (d,) = [d for d in diags if d.code == "grace-dropped"]
    assert "E3" in d.message and d.where.bar == 1


def test_nothing_written_leaves_the_defaults(xml):
    score, diags = read_musicxml(xml([items("D3 q, A3 q, D3 h")]))
    assert diags == []
    assert all((n.bow, n.slur, n.articulations, n.hairpin, n.fermata, n.dynamic) ==
               (None, None, (), None, False, Dynamic.MF) for n in score.notes)
    assert [(t.onset_beats, t.quarter_bpm) for t in score.tempo_map] == [(0.0, 120.0)]
