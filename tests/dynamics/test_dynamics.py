"""The dynamics pass: levels, hairpins, MIDI velocities, staccato and accents become bow speed, force and
sounding point inside Schelleng's window; the plan bows them (stroke lengths, poses) and verify hears
them; the report's and the script's note tables carry them."""
from __future__ import annotations

from pathlib import Path

import pytest

from compiler.backend.header import parse_header
from compiler.contact_force import ContactModel
from compiler.driver import CompileOptions, compile_score
from compiler.dynamics import DynamicsTable, LEVEL_NAMES
from compiler.errors import RigError
from compiler.ir.score import Articulation
from compiler.passes.stroke_sizing import alpha
from compiler.rig import load_rig
from compiler.resources import default_target
from compiler.schelleng import StringConstants, force_limits_n
from compiler.sim.verify import Verifier

DATA = Path(__file__).resolve().parent / "data"
NOTE_TABLE_KEYS = {"index", "pitch", "name", "string", "bowing", "onset_s", "duration_s", "bar", "beat", "dynamic",
                   "slur", "articulation", "bow_speed_m_s", "force_n", "sounding_point_m"}


@pytest.fixture(scope="module")
def compiled(compile_once):
    """name -> CompileResult of each fixture (compiled once)."""
    return lambda name, **opts: compile_once(DATA / name, **opts)


@pytest.fixture(scope="module")
def verifier(rig) -> Verifier:
    return Verifier(rig, default_target())


def _sf(pn) -> float:
    return pn.playing.bow_speed_m_s * pn.playing.force_n


def test_f_against_p_is_at_least_twice_speed_times_force(compiled):
    r = compiled("levels.musicxml")
    notes = r.performance.notes
    for s in ("D", "A"):
        p = [pn for pn in notes[:4] if pn.string.value == s]
        f = [pn for pn in notes[4:] if pn.string.value == s]
        assert p and f
        assert min(_sf(x) for x in f) >= 2 * max(_sf(x) for x in p)
    table = r.report["note_table"]
    assert [row["dynamic"] for row in table] == ["p"] * 4 + ["f"] * 4
    # the same in what the plan bows: speed (stroke length over time) x force
    d = [row for row in table if row["string"] == "D"]
    assert d[2]["bow_speed_m_s"] * d[2]["force_n"] >= 2 * d[0]["bow_speed_m_s"] * d[0]["force_n"]


def test_at_p_a_note_takes_less_bow_than_at_f(compiled):
    notes = compiled("levels.musicxml").performance.notes
    # notes 0 (p) and 4 (f): the same D, the same length, each starting a bar (no crossing before)
    assert sum(st.length_m for st in notes[0].strokes) < 0.6 * sum(st.length_m for st in notes[4].strokes)


def test_in_a_crescendo_speed_times_force_rises_note_by_note(compiled):
    notes = compiled("crescendo.musicxml").performance.notes
    hairpin = [pn for pn in notes if pn.note.hairpin is not None]
    assert len(hairpin) == 8
    sf = [_sf(pn) for pn in hairpin]
    assert all(b > a for a, b in zip(sf, sf[1:])), sf
    for pn in hairpin:  # and along each note, the force rises
        assert pn.playing.force_end_n >= pn.playing.force_start_n


def test_a_crescendo_across_a_slur_speeds_the_bow_within_the_one_stroke(compiled):
    notes = compiled("slur_crescendo.musicxml").performance.notes
    slur = notes[:4]
    assert len({pn.strokes[0].bow for pn in slur}) == 1  # one bow
    speeds = [pn.playing.bow_speed_m_s for pn in slur]
    assert all(b > a for a, b in zip(speeds, speeds[1:]))
    lengths = [pn.strokes[0].length_m for pn in slur]  # the slur's bow is shared by speed x time
    assert all(b > a for a, b in zip(lengths, lengths[1:]))


def test_midi_velocity_110_against_30_is_at_least_twice_speed_times_force(compiled):
    r = compiled("velocity_110_30.mid")
    notes = r.performance.notes
    assert [pn.note.dynamic.value for pn in notes] == ["ff", "ff", "pp", "pp"]
    assert min(_sf(pn) for pn in notes[:2]) >= 2 * max(_sf(pn) for pn in notes[2:])


def test_every_playing_lies_in_schellengs_window_and_the_force_window(compiled):
    contact = ContactModel.default()
    strings = StringConstants.from_contact(contact)
    table = DynamicsTable.default()
    for name in ("levels.musicxml", "crescendo.musicxml", "slur_crescendo.musicxml", "staccato.musicxml",
                 "accents.musicxml", "etude_dynamics.musicxml", "velocity_110_30.mid"):
        for pn in compiled(name).performance.notes:
            p, k = pn.playing, pn.string.order
            lo, hi = force_limits_n(strings, k, p.bow_speed_m_s, p.sounding_point_m)
            w_lo, w_hi = contact.force_window_n[k]
            for f in (p.force_n, p.force_start_n, p.force_end_n, p.attack_force_n):
                assert lo <= f <= hi, (name, pn.note.index, f, lo, hi)
                assert w_lo <= f <= min(w_hi, table.max_force_n) + 1e-9


def test_every_level_of_the_table_is_in_the_window_on_every_string():
    contact = ContactModel.default()
    strings = StringConstants.from_contact(contact)
    table = DynamicsTable.default()
    from compiler.dynamics import bowed_at
    last = 0.0
    for level in range(1, 9):
        for k in range(4):
            b = bowed_at(table, strings, contact, k, float(level), 1.0)
            lo, hi = force_limits_n(strings, k, b.bow_speed_m_s, b.sounding_point_m)
            assert lo < b.force_n < hi
        d = bowed_at(table, strings, contact, 1, float(level), 1.0)
        assert d.bow_speed_m_s * d.force_n > last
        last = d.bow_speed_m_s * d.force_n


def test_a_force_outside_the_window_is_a_rig_error():
    with pytest.raises(RigError, match=r"dynamics\.levels\.f\.force_d_n = 9 N lies outside Schelleng's window"):
        DynamicsTable.from_rig_dict({"dynamics": {"levels": {"f": {"force_d_n": 9.0}}}}, ContactModel.default())
    with pytest.raises(RigError, match="must rise"):
        DynamicsTable.from_rig_dict({"dynamics": {"levels": {"mf": {"bow_speed_m_s": 0.09, "force_d_n": 0.95,
                                                                      "sounding_point": 0.12}}}},
                                    ContactModel.default())
    assert len(LEVEL_NAMES) == 8


def test_the_rig_reads_its_dynamics_section():
    rig = load_rig(default_target())
    assert rig.dynamics.bow_speed_m_s[LEVEL_NAMES.index("p")] == pytest.approx(0.09)
    assert rig.dynamics.staccato_sounding <= 0.75


def test_the_paper_profile_keeps_the_papers_one_force_and_its_alpha_rule(compiled):
    r = compiled("levels.musicxml", profile="paper")
    notes = r.performance.notes
    assert all(pn.playing is None for pn in notes)
    plan_len = r.report["note_table"]
    bow = load_rig(default_target())
    from compiler.bow_plan import BowPlan
    length = BowPlan.from_rig(bow).length_m(notes[0].string)
    assert notes[0].strokes[0].length_m == pytest.approx(alpha(notes[0].note.duration_s) * length, abs=0.001)
    assert {row["force_n"] for row in plan_len} == {bow.contact.default_force_n}


def test_an_accent_presses_harder_at_its_start(compiled):
    notes = compiled("accents.musicxml").performance.notes
    accented = [pn for pn in notes if Articulation.ACCENT in pn.note.articulations]
    plain = [pn for pn in notes if not pn.note.articulations]
    assert accented and plain
    for pn in accented:
        # accent_force_factor x, held to the rig's deepest press (2.5 N) and the window's top
        table = DynamicsTable.default()
        assert pn.playing.attack_force_n == pytest.approx(min(table.accent_force_factor * pn.playing.force_n,
                                                              table.max_force_n))
        assert pn.playing.attack_force_n > 1.1 * pn.playing.force_n
        assert pn.playing.attack_s > 0
    assert all(pn.playing.attack_force_n == pn.playing.force_start_n for pn in plain)


def test_the_note_table_has_every_column_in_the_report_and_the_script(compiled):
    r = compiled("etude_dynamics.musicxml")
    table = r.report["note_table"]
    assert len(table) == len(r.performance.notes)
    for row in table:
        assert NOTE_TABLE_KEYS <= set(row)
    slurred = [row for row in table if row["slur"] is not None]
    assert len(slurred) == 4 and len({row["slur"] for row in slurred}) == 1
    assert [row["articulation"] for row in table[8:11]] == ["staccato", "staccato", "accent"]
    rows = parse_header(r.script).notes
    assert len(rows) == len(table)
    for row, nr in zip(table, rows):
        assert (nr.index, nr.name, nr.string, nr.bowing, nr.dynamic, nr.slur, nr.articulation) == (
            row["index"], row["name"], row["string"], row["bowing"], row["dynamic"], row["slur"], row["articulation"])
        assert nr.bow_speed_m_s == pytest.approx(row["bow_speed_m_s"], abs=1e-4)
        assert nr.force_n == pytest.approx(row["force_n"], abs=1e-4)
        assert nr.sounding_point_m == pytest.approx(row["sounding_point_m"], abs=1e-5)


def test_verify_hears_staccato_short_and_the_plan_s_force_and_speed(compiled, verifier):
    r = compiled("staccato.musicxml")
    res = verifier.verify(r.script, "staccato.script")
    assert res.ok, res.failures
    results = res.report["note_results"]
    table = r.report["note_table"]
    for row, nr in zip(table, results):
        if row["articulation"] == "staccato":
            assert nr["sounding_fraction"] <= 0.75
        else:
            assert nr["sounding_fraction"] >= 0.9
        # what the replay measures follows the plan (median over the sounding samples)
        assert nr["force_n"]["median"] == pytest.approx(row["force_n"], rel=0.1)
        assert nr["bow_speed_m_s"]["median"] == pytest.approx(row["bow_speed_m_s"], rel=0.1)
        assert nr["schelleng"]["verdict"] is None


def test_the_dynamics_ir_dump(compiled):
    r = compiled("crescendo.musicxml", dump_ir_after="dynamics")
    (name, text), = r.dumps
    assert name == "dynamics"
    assert text.count("playing level=") == 9


# -- a short stroke: the force for the speed it reaches ---------------------------------------------

def _bowed_levels(rig_obj):
    """levels.musicxml through the frontend, strings and bowing: what the dynamics pass takes."""
    from compiler.frontend.score_file import read_score
    from compiler.passes.base import PassContext, run_pass
    from compiler.passes.bowing import AssignBowing
    from compiler.passes.strings import AssignStrings
    score, _ = read_score(DATA / "levels.musicxml", limits=rig_obj.score_limits)
    ctx = PassContext(rig_obj, "default")
    return run_pass(AssignBowing(None), run_pass(AssignStrings(), score, ctx, [], verify=False), ctx, [], verify=False)


def test_a_short_stroke_is_pressed_for_the_speed_it_reaches_not_the_levels():
    from compiler.dynamics import FORCE_MAX_FRACTION, window_position
    from compiler.passes.dynamics import AssignDynamics
    from compiler.passes.stroke_sizing import reachable_speed_m_s
    rig_obj = load_rig(default_target())
    strings = StringConstants.from_contact(rig_obj.contact)
    bowed = _bowed_levels(rig_obj)
    written = [pn.note.duration_s for pn in bowed.notes]
    short = 5  # f, D, before the crossing to A: give it 0.17 s of bow, as a crossing would
    times = tuple(0.17 if i == short else t for i, t in enumerate(written))
    from compiler.passes.base import PassContext, run_pass
    ctx = PassContext(rig_obj, "default")
    plain = run_pass(AssignDynamics(), bowed, ctx, [], verify=False).notes
    cut = run_pass(AssignDynamics(bow_time_s=times), bowed, ctx, [], verify=False).notes
    reach = reachable_speed_m_s(0.17, rig_obj.bowing.max_bow_accel_m_s2)
    assert reach == pytest.approx(2.0 * 0.17 / 4)  # T / 4 at 2 m/s^2: the ramps are a quarter each
    p0, p1 = plain[short].playing, cut[short].playing
    assert p0.bow_speed_m_s == pytest.approx(0.19)  # f's speed: a 1 s note reaches it
    assert p1.bow_speed_m_s == pytest.approx(reach)
    k = bowed.notes[short].string.order
    beta = p1.sounding_point_m / strings.length_m[k]
    lo, hi = force_limits_n(strings, k, p1.bow_speed_m_s, p1.sounding_point_m)
    # the level's force at the speed really reached would press near F_max: the cause of issue 14's misses
    assert p0.force_n / hi > 0.9
    assert lo < p1.force_n <= FORCE_MAX_FRACTION * hi
    # at the level's place in the window, as the full-length note plays it
    assert window_position(strings, k, p1.bow_speed_m_s, beta, p1.force_n) == pytest.approx(
        window_position(strings, k, p0.bow_speed_m_s, p0.sounding_point_m / strings.length_m[k], p0.force_n),
        abs=1e-9)
    assert all(a.playing == b.playing for i, (a, b) in enumerate(zip(plain, cut)) if i != short)


def test_no_force_is_planned_above_the_ceiling_of_f_max_but_an_accents_attack():
    from compiler.dynamics import FORCE_MAX_FRACTION, bowed_at
    contact = ContactModel.default()
    strings = StringConstants.from_contact(contact)
    # mf placed high in its window (0.9 of the way to F_max on D at 0.15 m/s, beta 0.1)
    table = DynamicsTable.from_rig_dict({"dynamics": {"levels": {"mf": {"force_d_n": 3.5}}}}, contact)
    assert table.position[LEVEL_NAMES.index("mf")] > 0.8
    for k in range(4):
        for speed in (1.0, 0.1, 0.06):
            b = bowed_at(table, strings, contact, k, 5.0, speed)
            _, hi = force_limits_n(strings, k, b.bow_speed_m_s, b.sounding_point_m)
            assert b.force_n <= FORCE_MAX_FRACTION * hi * (1 + 1e-9), (k, speed, b)
            assert b.force_n > 0.6 * hi  # held at the ceiling, not dropped: the level asks for more


def test_verify_measures_the_dynamics_bow_speed_on_every_twinkle_note_short_ones_too(verifier):
    """The dynamics pass's speed (the one its force is chosen for) is the speed the arm bows: Twinkle's
    0.17 s notes before a crossing (moves) included, which are played at 0.085-0.09 m/s, not mf's 0.15.
    (The note table's speed is the strokes' own, so it is not what is compared.)"""
    r = compile_score(Path(__file__).resolve().parents[2] / "scores" / "twinkle.mid", CompileOptions(motion="moves"))
    res = verifier.verify(r.script, "twinkle.script")
    assert res.ok, res.failures
    notes = r.performance.notes
    assert sum(pn.playing.bow_speed_m_s < 0.1 for pn in notes) >= 4  # notes 1, 15, 22, 29
    for pn, nr in zip(notes, res.report["note_results"]):
        assert nr["bow_speed_m_s"]["median"] == pytest.approx(pn.playing.bow_speed_m_s, rel=0.1), pn.note.index


# -- a change of force at a bow change: the press (--motion moves) ---------------------------------

def test_a_bow_change_to_another_force_presses_along_the_hairs_depth_before_the_stroke(compiled):
    """sf_fp.musicxml: p (0.95 N) -> sf (2.5 N) -> fp on D, bow changes on one string. After each
    note's END flag the bow stands and presses (a movel of its own) from the note's depth to the
    penetration planned for the next note's first move, at the same hair place and sounding point; its
    time is the one the sizing budgeted (Stroke.press_s), and the note's stroke ends that much sooner."""
    import numpy as np
    from compiler import contract as ev
    from compiler.bow_plan import BowPlan
    from compiler.ir.motion import Mark, Move
    from compiler.kinematics.pose import pose_to_matrix
    from compiler.passes.stroke_sizing import press_force_n
    rig_obj = load_rig(default_target())
    plan = BowPlan.from_rig(rig_obj)
    r = compiled("sf_fp.musicxml")
    notes = r.performance.notes
    instrs = r.motion.instrs
    presses = [(k, ins) for k, ins in enumerate(instrs) if isinstance(ins, Move) and "press" in ins.label]
    assert len(presses) >= 2
    period = rig_obj.limits.control_period_s
    for k, ins in presses:
        i = int(ins.label.split()[1])
        pn, nxt = notes[i], notes[i + 1]
        assert pn.string is nxt.string and nxt.note.index == i + 1
        assert ins.duration_ticks == round(pn.strokes[-1].press_s / period)
        mark = instrs[k - 1]  # straight after the note's END flag
        assert isinstance(mark, Mark) and mark.note_index == i and mark.event == ev.note_event(pn.string, end=True).code
        before = next(x for x in reversed(instrs[:k]) if isinstance(x, Move))
        st = plan.bow.state(np.array([pose_to_matrix(before.pose_target), pose_to_matrix(ins.pose_target)]))
        s = pn.string.order
        assert st.hair_place_m[1, s] == pytest.approx(st.hair_place_m[0, s], abs=1e-6)
        assert st.sounding_point_m[1, s] == pytest.approx(st.sounding_point_m[0, s], abs=1e-6)
        want = plan.planned_penetration_m(pn.string, st.hair_place_m[1:, s], press_force_n(nxt),
                                          nxt.playing.sounding_point_m)[0]
        was = plan.planned_penetration_m(pn.string, st.hair_place_m[:1, s], pn.playing.force_end_n,
                                         pn.playing.sounding_point_m)[0]
        assert -st.gap_m[1, s] == pytest.approx(want, abs=1e-6)
        assert abs(want - was) > 5e-4  # a real change of depth (p -> sf: millimetres)
        assert -st.gap_m[0, s] == pytest.approx(was, abs=3e-4)  # from where the stroke left it
    # the sounding point does not move in the press; where the two notes' differ, the stroke moves it
    assert notes[0].playing.sounding_point_m != notes[1].playing.sounding_point_m
