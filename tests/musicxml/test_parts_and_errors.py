"""Part selection, and bad MusicXML: one line `cellocc: error: FILE:bar B beat B (...): ...`, exit 2, no script."""
from __future__ import annotations

import zipfile

import pytest

from refusal import refused
from xmlfix import items, note, score

from compiler.errors import MusicXmlError, ScoreError
from compiler.frontend import musicxml
from compiler.frontend.musicxml import read_musicxml
from compiler.frontend.score_file import read_score

CELLO = [items("D3 h, A3 h"), items("D3 w")]
VIOLIN = [items("A4 h, E5 h"), items("A4 w")]




def test_the_only_single_staff_part_is_chosen_over_a_two_staff_part(xml):
    piano = [[note("C4", "w"), "<backup><duration>16</duration></backup>", note("C2", "w").replace(
        "<voice>1</voice>", "<voice>5</voice><staff>2</staff>")]]
    path = xml(piano, CELLO, names=("Piano", "Violoncello"), staves=(2, 1))
    s, _ = read_musicxml(path)
    assert (s.track, s.track_name, [n.pitch for n in s.notes]) == (2, "Violoncello", [50, 57, 50])
    with pytest.raises(ScoreError, match=r"part 1 'Piano' has 2 staves; cellocc plays a single-staff part: valid: "
                                         r"part 1 'Piano': \d notes on 2 staves; part 2 'Violoncello': 3 notes"):
        read_musicxml(path, part="1")


def test_two_single_staff_parts_are_ambiguous_and_the_error_lists_them(xml, capsys, tmp_path):
    path = xml(VIOLIN, CELLO, names=("Violin", "Violoncello"))
    err = refused(capsys, tmp_path, path)
    assert err == (f"cellocc: error: {path}: 2 parts carry notes; choose one with --part N or NAME: "
                   "part 1 'Violin': 3 notes; part 2 'Violoncello': 3 notes")
    by_number, _ = read_musicxml(path, part="2")
    by_name, _ = read_musicxml(path, part="violoncello")
    assert [n.pitch for n in by_number.notes] == [n.pitch for n in by_name.notes] == [50, 57, 50]
    with pytest.raises(ScoreError, match=r"--part 'Viola' matches no part; valid: part 1 'Violin'"):
        read_musicxml(path, part="Viola")


def test_track_and_part_each_belong_to_their_kind_of_file(xml, tmp_path):
    path = xml(CELLO)
    with pytest.raises(ScoreError, match="--track chooses a MIDI track; choose a MusicXML part with --part"):
        read_score(path, track="1")
    from compiler.frontend.midi_build import Track, build_midi
    mid = tmp_path / "x.mid"
    build_midi([Track("c", ((0, 1, 50),))]).save(str(mid))
    with pytest.raises(ScoreError, match="--part chooses a MusicXML part"):
        read_score(mid, part="1")


def test_not_xml(capsys, tmp_path):
    path = tmp_path / "x.musicxml"
    path.write_bytes(b"MThd\x00\x00\x00\x06 this is a MIDI file renamed")
    assert "x.musicxml: the file is not XML: " in refused(capsys, tmp_path, path)
    path.write_text('<?xml version="1.0"?><score-partwise><part-list>')
    assert "the file is not well-formed XML (line 1, column" in refused(capsys, tmp_path, path)
    path.write_text('<?xml version="1.0"?><svg></svg>')
    assert "the XML's root is <svg>, not <score-partwise>" in refused(capsys, tmp_path, path)


def test_a_part_with_no_notes(xml, capsys, tmp_path):
    path = xml([items("r w")], CELLO, names=("Empty", "Cello"))
    err = refused(capsys, tmp_path, path, "--part", "1")
    assert err.endswith("part 1 'Empty' has no notes; valid: part 1 'Empty': 0 notes; part 2 'Cello': 3 notes")
    assert "the score has no notes" in refused(capsys, tmp_path, xml([items("r w")], name="empty.musicxml"))


def test_a_pitch_below_c2_names_the_measure_and_the_note(xml, capsys, tmp_path):
    path = xml([items("D3 w"), items("D3 h, B1 h")])
    assert refused(capsys, tmp_path, path) == (
        f"cellocc: error: {path}:bar 2 beat 3: B1 is below C2, the cello's open C string; transpose the part or "
        "choose the cello part with --part")


def test_two_voices_name_the_measure(xml, capsys, tmp_path):
    two = [note("D3", "h"), note("D3", "h"), "<backup><duration>16</duration></backup>",
           note("A3", "h", voice=2), note("A3", "h", voice=2)]
    path = xml([items("D3 w"), two])
    err = refused(capsys, tmp_path, path)
    assert err.startswith(f"cellocc: error: {path}:bar 2 beat 1: measure 2 has 2 voices with notes; ")
    assert "write the cello line as one voice in this measure" in err


def test_a_chord_without_a_policy_names_the_measure(xml, capsys, tmp_path):
    path = xml([[note("D3", "h"), note("D3", "h"), note("A3", "h", chord=True)]])
    assert refused(capsys, tmp_path, path) == (
        f"cellocc: error: {path}:bar 1 beat 3: chord D3, A3: use --chords double to play it (double stops, "
        "broken chords), or --chords top or --chords bottom to keep one note")


def test_mxl_archives(tmp_path, capsys):
    text = score(CELLO)
    good = tmp_path / "good.mxl"
    with zipfile.ZipFile(good, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("META-INF/container.xml", '<?xml version="1.0"?><container><rootfiles>'
                   '<rootfile full-path="score/cello.musicxml"/></rootfiles></container>')
        z.writestr("score/cello.musicxml", text)
    s, _ = read_musicxml(good)
    assert [n.pitch for n in s.notes] == [50, 57, 50]
    empty = tmp_path / "empty.mxl"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("README.txt", "no score here")
    assert refused(capsys, tmp_path, empty) == (
        f"cellocc: error: {empty}: the .mxl archive holds no score (no rootfile in META-INF/container.xml, no "
        ".musicxml or .xml file); export the score again as MusicXML")
    damaged = tmp_path / "damaged.mxl"
    damaged.write_bytes(good.read_bytes()[:60])
    assert "damaged.mxl: " in refused(capsys, tmp_path, damaged)


def test_sizes_are_capped_before_parsing(tmp_path, monkeypatch):
    big = tmp_path / "big.musicxml"
    big.write_bytes(b" " * (musicxml.MAX_FILE_BYTES + 1))
    with pytest.raises(MusicXmlError, match="the file is over 8 MB"):
        read_musicxml(big)
    bomb = tmp_path / "bomb.mxl"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:  # 41 MB of zeros in 40 kB
        z.writestr("score.musicxml", b"\0" * (musicxml.MAX_UNZIPPED_BYTES + 1))
    assert bomb.stat().st_size < 100_000
    with pytest.raises(MusicXmlError, match="the .mxl archive unpacks to more than 40 MB"):
        read_musicxml(bomb)


def test_entities_are_refused_before_any_expansion(tmp_path):
    path = tmp_path / "lol.musicxml"
    path.write_text('<?xml version="1.0"?><!DOCTYPE score-partwise [<!ENTITY a "aaaaaaaaaa">'
                    '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><score-partwise>&b;</score-partwise>')
    with pytest.raises(MusicXmlError, match="the file declares XML entities"):
        read_musicxml(path)


def test_too_many_notes_name_the_first_one_past_the_limit(xml):
    from compiler.rig import ScoreLimits
    path = xml([items("D3 q, D3 q, D3 q, D3 q"), items("A3 q, A3 q, A3 q, A3 q")])
    with pytest.raises(ScoreError, match=r"more notes than the rig's score_limits.max_notes \(5\)") as exc:
        read_musicxml(path, limits=ScoreLimits(max_notes=5))
    assert (exc.value.where.bar, exc.value.where.beat) == (2, 2.0)
    repeated = xml([items("D3 q, D3 q, D3 q, D3 q"),
                    items("A3 h, A3 h") + ['<barline location="right"><repeat direction="backward"/></barline>']],
                   name="repeated.musicxml")
    with pytest.raises(ScoreError, match=r"the part plays 12 notes with its repeats, more than the rig's "
                                         r"score_limits.max_notes \(10\); this is note 10") as exc:
        read_musicxml(repeated, limits=ScoreLimits(max_notes=10))
    assert (exc.value.where.bar, exc.value.where.beat) == (2, 1.0)
    over = xml([items("D3 s, " * 16)] * (musicxml.MAX_PART_NOTES // 16 + 1), name="long.musicxml")
    with pytest.raises(ScoreError, match="part 1 holds 10016 notes, more than the 10000 cellocc reads from one "
                                         "MusicXML part; split the score"):
        read_musicxml(over)
