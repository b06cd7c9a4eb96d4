"""Issue 13's remaining features, each on a fixture the project writes: sf and fp (read, then played and
heard as planned), crossings inside a slur rolled under legato, and the open-string étude that uses every
feature together (compiled with --chords double and verified)."""
from __future__ import annotations

from pathlib import Path

import pytest

from compiler.driver import CompileOptions, compile_score
from compiler.frontend.musicxml import read_musicxml
from compiler.ir.common import Bow
from compiler.ir.performance import TransitionKind, bow_groups
from compiler.ir.score import Articulation, Dynamic
from compiler.resources import default_target
from compiler.sim.verify import Verifier

ROOT = Path(__file__).resolve().parents[2]
SF_FP = ROOT / "tests" / "dynamics" / "data" / "sf_fp.musicxml"
SLURRED_CROSSINGS = ROOT / "tests" / "musicxml" / "data" / "slurred_crossings.musicxml"
ETUDE = ROOT / "scores" / "etude_open_strings.musicxml"
OPENSCORE = ROOT / "scores" / "openscore"


@pytest.fixture(scope="module")
def verifier(rig) -> Verifier:
    return Verifier(rig, default_target())


@pytest.fixture(scope="module")
def compiled(compile_once):
    """(path, options) -> CompileResult, each compiled once."""
    return compile_once


def _loudness(pn) -> float:
    return pn.playing.bow_speed_m_s * pn.playing.force_n


# ---- sf and fp -------------------------------------------------------------------------------------------

def test_sf_and_fp_are_read_on_their_note_only(shipped_rig):
    score, _ = read_musicxml(str(SF_FP), limits=shipped_rig.score_limits)
    P, F, SF, FP = Dynamic.P, Dynamic.F, Dynamic.SF, Dynamic.FP
    assert [n.dynamic for n in score.notes] == [P, SF, FP, P, F, SF, F, F, FP, P]
    assert [n.velocity for n in score.notes][:4] == [49, 112, 96, 49]  # MuseScore's velocities (sf is ff's)


def test_sf_is_louder_than_the_music_around_it_and_fp_attacks_forte_then_plays_piano(compiled):
    notes = compiled(SF_FP).performance.notes
    p_d, sf_in_p, fp_d, f_a, sf_in_f, fp_a = notes[0], notes[1], notes[2], notes[4], notes[5], notes[8]
    # sf is ff: in a p passage 6x its neighbours in speed x force, in an f passage still louder
    assert sf_in_p.playing.level == sf_in_f.playing.level == Dynamic.FF.level
    assert _loudness(sf_in_p) >= 6 * _loudness(p_d)
    assert sf_in_f.playing.bow_speed_m_s > f_a.playing.bow_speed_m_s
    assert sf_in_f.playing.force_n > f_a.playing.force_n  # on A, f (2.0 N) is below the 2.5 N cap
    assert sf_in_f.playing.attack_force_n > sf_in_f.playing.force_n  # an accent, as far as the cap allows
    assert sf_in_f.playing.attack_s > 0
    assert notes[6].playing == f_a.playing  # sf acts on its note only
    # fp: its body plays p (as the p note on its string), its attack presses more, toward f's force
    for fp, p_here in ((fp_d, p_d), (fp_a, notes[9])):
        assert fp.playing.level == Dynamic.P.level
        assert fp.playing.force_n == pytest.approx(p_here.playing.force_n)
        assert fp.playing.bow_speed_m_s == pytest.approx(p_here.playing.bow_speed_m_s)
        assert fp.playing.attack_force_n >= 1.4 * fp.playing.force_n
        assert fp.playing.attack_s > 0
    assert notes[3].playing.level == notes[9].playing.level == Dynamic.P.level  # fp leaves p


def _follows_the_plan(pn, nr, row, arriving_n: float) -> None:
    """verify's median speed and force over the note's sounding samples follow the plan: the speed the
    note table gives (stroke over bowed time), the force inside the note's line (start to end of a
    hairpin); with an attack, its highest is the attack's (or the force the bow arrives with,
    arriving_n, which the attack's move leaves)."""
    p = pn.playing
    assert nr["bow_speed_m_s"]["median"] == pytest.approx(row["bow_speed_m_s"], rel=0.05)
    lo, hi = min(p.force_start_n, p.force_end_n), max(p.force_start_n, p.force_end_n)
    if p.attack_s > 0:
        hi = max(p.attack_force_n, hi)
        assert 0.95 * hi <= nr["force_n"]["max"] <= 1.05 * max(hi, arriving_n)
    assert 0.9 * lo <= nr["force_n"]["median"] <= 1.1 * hi


def test_verify_hears_sf_and_fp_as_planned(compiled, verifier):
    r = compiled(SF_FP)
    res = verifier.verify(r.script, "sf_fp.script")
    assert res.ok, res.failures
    results = res.report["note_results"]
    notes = r.performance.notes
    for pn, nr, row in zip(notes, results, r.report["note_table"]):
        # of what the plan bows: crossings shorten, and a press at a bow change stands the bow still
        assert nr["sounding_s"] >= 0.9 * (pn.sounding.duration_s - pn.strokes[-1].press_s)
        _follows_the_plan(pn, nr, row, notes[pn.note.index - 1].playing.force_end_n if pn.note.index else 0.0)
    # the sf in p: louder than its neighbours as heard, 2x in the median force x speed
    assert (results[1]["force_n"]["median"] * results[1]["bow_speed_m_s"]["median"]
            >= 2 * results[0]["force_n"]["median"] * results[0]["bow_speed_m_s"]["median"])
    assert results[1]["force_n"]["max"] == pytest.approx(2.5, rel=0.02)


# The sf in the p bar (note 1) and the fp after it (note 2): the bow presses to each one's force at
# its bow change (a press after the note before: lowering), not over the note's first move.
SWELLS = (1, 2)


def test_the_sf_and_the_note_after_it_are_heard_at_their_own_force(compiled, verifier):
    r = compiled(SF_FP)
    assert all(r.performance.notes[k - 1].strokes[-1].press_s > 0 for k in SWELLS)
    results = verifier.verify(r.script, "sf_fp.script").report["note_results"]
    for k in SWELLS:
        _follows_the_plan(r.performance.notes[k], results[k], r.report["note_table"][k],
                          r.performance.notes[k - 1].playing.force_end_n)


@pytest.mark.xfail(strict=True, reason="the attack's own move: a third of the bow of a note shortened for a "
                                       "crossing, rest to rest in 88 ms (0.13 m/s), asks joint 2 for 17.5 rad/s^2 "
                                       "(max 15). The press at the bow change now sets the sf's depth, and the "
                                       "attack's move keeps the old sounding point (it asked 17 m/s^2 and 154 N m "
                                       "before); what is left is the attack's rest-to-rest shape (README, Dynamics: sf)")
def test_an_sf_on_a_short_note_before_a_crossing_compiles(xml):
    import xmlfix

    mm = xmlfix.direction("<metronome><beat-unit>quarter</beat-unit><per-minute>100</per-minute></metronome>",
                          '<sound tempo="100"/>')
    path = xml([[mm, xmlfix.dynamic("pp"), xmlfix.note("A3"), xmlfix.note("A3"), xmlfix.dynamic("sf"),
                 xmlfix.note("A3"), xmlfix.note("D3")], [xmlfix.note("D3", "w")]])
    compile_score(path, CompileOptions())


# ---- crossings inside a slur ----------------------------------------------------------------------------

def test_crossings_inside_a_slur_roll_in_one_bow_under_legato(compiled, verifier):
    r = compiled(SLURRED_CROSSINGS, motion="legato")
    perf = r.performance
    slurs = [g for g in bow_groups(perf.notes) if len(g) > 1]
    assert [len(g) for g in slurs] == [3, 3]
    kinds = {t.before_note: t.kind for t in perf.transitions}
    inside = [i for g in slurs for i in g[1:]]
    assert [kinds.get(i) for i in inside] == [TransitionKind.ROLL] * 4  # D-A-D and A-D-A, no lift
    for g in slurs:  # no bow change inside a slur: one direction, each note starts where the last ended
        bows = {st.bow for i in g for st in perf.notes[i].strokes}
        assert len(bows) == 1 and len(perf.notes[g[0]].strokes) == 1
    assert {st.bow for i in slurs[0] for st in perf.notes[i].strokes} == {Bow.DOWN}
    res = verifier.verify(r.script, "slurred_crossings.script")
    assert res.ok, res.failures
    assert res.report["wrong_string_contact_s"] == 0.0
    for pn, nr in zip(perf.notes, res.report["note_results"]):
        assert nr["strings"] == [pn.string.value]
        assert nr["sounding_fraction"] >= 0.9


def test_the_same_slurs_under_moves_are_lifted_but_keep_one_bow(compiled):
    perf = compiled(SLURRED_CROSSINGS, motion="moves").performance
    slurs = [g for g in bow_groups(perf.notes) if len(g) > 1]
    kinds = {t.before_note: t.kind for t in perf.transitions}
    assert {kinds.get(i) for g in slurs for i in g[1:]} == {TransitionKind.CROSSING}
    for g in slurs:
        assert len({st.bow for i in g for st in perf.notes[i].strokes}) == 1


# ---- the étude ------------------------------------------------------------------------------------------

def test_the_etude_uses_every_feature(shipped_rig):
    score, diags = read_musicxml(str(ETUDE), limits=shipped_rig.score_limits, chords="double")
    notes = score.notes
    arts = {a for n in notes for a in n.articulations}
    assert arts == set(Articulation)
    assert {n.dynamic for n in notes} >= {Dynamic.P, Dynamic.MF, Dynamic.F, Dynamic.SF, Dynamic.FP}
    assert {n.hairpin.kind.value for n in notes if n.hairpin is not None} == {"crescendo", "diminuendo"}
    assert {n.bow for n in notes if n.bow is not None} == {Bow.DOWN, Bow.UP}
    assert len({n.slur for n in notes if n.slur is not None}) == 3  # the slurred crossing twice, one on G
    assert any(n.fermata for n in notes)
    assert sum(n.double_stop_pitch is not None for n in notes) == 3
    assert [n.bar for n in notes].count(4) == 3 and [n.bar for n in notes].count(5) == 3  # the two endings
    assert [n.onset_s for n in notes if n.bar == 1][4] == pytest.approx(16.0)  # the repeat, at quarter = 60
    tie = next(n for n in notes if n.bar == 2 and n.beat == 3)
    assert tie.duration_s == pytest.approx(3.0)  # a half tied to a quarter: one note
    assert notes[-1].duration_s == pytest.approx(2 * 2 * 60 / 50)  # at quarter = 50, the fermata doubled
    assert [d.code for d in diags] == ["grace-dropped"]


def test_the_etude_compiles_with_double_stops_and_verify_hears_every_note(compiled, verifier):
    r = compiled(ETUDE, chords="double")
    assert r.report["late_notes"] == 0
    res = verifier.verify(r.script, "etude_open_strings.script")
    assert res.ok, res.failures
    assert res.report["wrong_string_contact_s"] == 0.0
    results = res.report["note_results"]
    table = {row["index"]: row for row in r.report["note_table"]}  # a double stop: two entries, one speed
    for k, (pn, nr) in enumerate(zip(r.performance.notes, results)):
        strings = [pn.string.value] + ([pn.double_stop.value] if pn.double_stop is not None else [])
        assert sorted(nr["strings"]) == sorted(strings)
        assert min(nr["string_sounding_fractions"].values()) > 0  # a double stop: both strings
        if Articulation.STACCATO in pn.note.articulations:
            assert nr["sounding_fraction"] <= 0.75
        if pn.double_stop is None:  # a double stop's force is shared between its strings (tests/doublestop)
            _follows_the_plan(pn, nr, table[pn.note.index], results[k - 1]["force_n"]["max"] if k else 0.0)
        else:
            assert nr["bow_speed_m_s"]["median"] == pytest.approx(table[pn.note.index]["bow_speed_m_s"], rel=0.05)


# ---- tempo marks written in another part ---------------------------------------------------------------

def test_a_part_read_alone_keeps_the_tempo_marks_of_the_top_part(xml, shipped_rig):
    import xmlfix

    mm60 = xmlfix.direction("<metronome><beat-unit>quarter</beat-unit><per-minute>60</per-minute></metronome>",
                            '<sound tempo="60"/>')
    top = [[mm60, *xmlfix.items("A3 h, A3 h")],
           [*xmlfix.items("A3 h"), xmlfix.direction("<words>piu mosso</words>", '<sound tempo="120"/>'),
            *xmlfix.items("A3 h")]]
    cello = [xmlfix.items("D3 q, D3 q, D3 q, D3 q"), xmlfix.items("D3 q, D3 q, D3 q, D3 q")]
    path = xml(top, cello, names=("Violin", "Violoncello"))
    score, _ = read_musicxml(str(path), part="Violoncello", limits=shipped_rig.score_limits)
    assert [n.onset_s for n in score.notes] == pytest.approx([0, 1, 2, 3, 4, 5, 6, 6.5])
    assert [(t.onset_beats, t.quarter_bpm) for t in score.tempo_map] == [(0.0, 60.0), (6.0, 120.0)]


def test_the_openscore_cello_part_is_chosen_by_name_or_number_and_compiles(compiled, verifier, shipped_rig):
    path = OPENSCORE / "haydn_op1_no3_adagio.musicxml"
    by_number, _ = read_musicxml(str(path), part="4", limits=shipped_rig.score_limits)
    by_name, _ = read_musicxml(str(path), part="Violoncello", limits=shipped_rig.score_limits)
    assert by_number.notes == by_name.notes and by_name.track_name == "Violoncello"
    r = compiled(path, part="Violoncello")
    notes = r.performance.notes
    assert len(notes) == 48 and r.report["fingered_notes"] == 14  # 34 on open strings
    assert r.performance.notes[0].note.onset_s == 0.0
    assert sum(n.note.duration_s for n in notes) == pytest.approx(24 * 60 / 71)  # Adagio, quarter = 71
    res = verifier.verify(r.script, "haydn.script")
    assert res.ok, res.failures
    assert res.report["wrong_string_contact_s"] == 0.0
