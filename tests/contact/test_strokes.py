"""Strokes in bow coordinates: the planned poses map back to their bow coordinates, a stroke is cut
into the fewest straight moves that keep the penetration, and every stroke sample of every
shipped score, replayed by the project's interpreter, stays within the tolerance of it."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from compiler import contract
from compiler.bow_plan import PIECE_SAMPLING_MARGIN_M, BowPlan
from compiler.cli import main
from compiler.backend.header import parse_header
from compiler.frontend.midi_build import Track, build_midi
from compiler.ir.common import String
from compiler.kinematics.ur5e import UR5eModel
from compiler.planning import Planner
from compiler.rig import load_rig
from compiler.sim.replay import replay

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = sorted((ROOT / "tests" / "golden").glob("*.script"))
STRING_OF_START = {code: s for s, code in contract.NOTE_START_CODE.items()}


@pytest.fixture(scope="module")
def shipped():
    return load_rig(ROOT / "targets" / "ur5e_cello.yaml")


@pytest.fixture(scope="module")
def plan(shipped):
    return BowPlan.from_rig(shipped)


@pytest.mark.parametrize("s", list(String))
def test_pose_on_maps_back_to_its_bow_coordinates(shipped, s):
    """BowModel.state of Planner.pose_on gives back the planned hair place, penetration, sounding
    point, the taught roll, skew and tilt within 1e-9."""
    pl = Planner(shipped, "default")
    u = np.linspace(0.0, 1.0, 41)
    c = pl.bow_plan.coordinates(s, u)
    st = pl.bow_plan.bow.state(pl.poses_on(s, u))
    k = s.order
    assert np.allclose(st.hair_place_m[:, k], c.hair_place_m, rtol=0.0, atol=1e-9)
    assert np.allclose(st.penetration_m[:, k], c.penetration_m, rtol=0.0, atol=1e-9)
    assert np.allclose(st.sounding_point_m[:, k], c.sounding_point_m, rtol=0.0, atol=1e-9)
    assert np.allclose(st.inclination_deg[:, k], c.inclination_deg, rtol=0.0, atol=1e-9)
    assert np.allclose(st.skew_deg[:, k], c.skew_deg, rtol=0.0, atol=1e-9)
    assert np.allclose(st.tilt_deg[:, k], c.tilt_deg, rtol=0.0, atol=1e-9)
    # the planned penetration presses with the rig's default force (1.5 N), every place of the bow
    force = pl.bow_plan.contact.force_n(st.gap_m, st.hair_place_m, pl.bow_plan.bow.hair_length_m,
                                        st.sounding_point_m)[:, k]
    assert np.allclose(force, pl.bow_plan.contact.default_force_n, rtol=1e-9)
    # and the ends of the bow are the taught waypoints' hair places
    assert c.hair_place_m[[0, -1]] == pytest.approx(
        pl.bow_plan.bow.state([shipped.line(s).frog_pose, shipped.line(s).tip_pose]).hair_place_m[:, k], abs=1e-12)


def test_the_split_count_is_the_fewest(plan):
    """A whole bow on D: its k equal chords keep the tolerance; no k - 1 parts can, because every
    chord as long as the longest of any k - 1 parts strays beyond it, wherever it lies."""
    s, tol = String.D, plan.contact.penetration_tolerance_m
    (k,) = plan.pieces(s, [0.0], [1.0])
    assert k >= 2  # 0.47 m of hair: more than one chord (the rolling hair strays less than the pure parabola)
    ends = np.linspace(0.0, 1.0, k + 1)
    assert plan.chord_errors_m(s, ends[:-1], ends[1:]).max() <= tol
    span = 1.0 / (k - 1)
    starts = np.linspace(0.0, 1.0 - span, 25)
    # (the search keeps PIECE_SAMPLING_MARGIN_M inside the tolerance, for what falls between its samples)
    assert plan.chord_errors_m(s, starts, starts + span).min() > tol - PIECE_SAMPLING_MARGIN_M
    # and a stroke short enough for one chord is one move
    assert plan.pieces(s, [0.2], [0.2 + 0.9 * plan.span_m() / plan.length_m(s)])[0] == 1


def test_a_long_note_is_lowered_to_its_pieces(tmp_path, plan):
    """A 3 s down-bow on D (the whole bow) becomes the fewest straight moves, rest to rest, its onset
    and its END flag where they were; the report counts the junctions."""
    mid = tmp_path / "long.mid"
    build_midi([Track("cello", ((0.0, 3.0, 50),))], tempi=[(0.0, 60.0)]).save(str(mid))
    out, rep = tmp_path / "long.script", tmp_path / "long.json"
    assert main([str(mid), "-o", str(out), "--report", str(rep), "-q"]) == 0
    r = json.loads(rep.read_text())
    (k,) = plan.pieces(String.D, [0.0], [1.0])
    assert r["stroke_moves_split"] == k - 1
    assert r["max_penetration_error_m"] <= plan.contact.penetration_tolerance_m
    lines = out.read_text().splitlines()
    start = lines.index("  write_output_integer_register(25, %d)" % contract.NOTE_START_CODE[String.D])
    end = lines.index("  write_output_integer_register(25, %d)" % (contract.NOTE_START_CODE[String.D] + 1))
    moves = lines[start + 1:end]
    assert len(moves) == k and all(m.startswith("  movel(p[") for m in moves)
    # equal parts in equal time: each within a tick of the others (the last gives one to the END flag)
    times = [float(m.rsplit("t=", 1)[1].rstrip(")")) for m in moves]
    assert max(times) - min(times) <= 0.002 + 1e-9 and sum(times) == pytest.approx(3.0 - 0.002)


@pytest.mark.parametrize("script", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_every_stroke_sample_keeps_its_planned_penetration(shipped, plan, script):
    """The golden scripts are the shipped scores compiled with the shipped rig (tests/golden);
    replayed by the interpreter, every sample while a note's stroke moves (its START or bow-change
    flag) is within the tolerance of the planned penetration at the hair place it reaches."""
    text = script.read_text()
    model = UR5eModel.from_rig_dict(shipped.raw)
    trace = replay(text, script.name, parse_header(text, script.name), model, shipped.safe_joints_rad,
                   shipped.limits.control_period_s, shipped.tool.payload_kg, shipped.tool.payload_cog_m)
    assert trace.error is None
    string_of_note: dict[int, String] = {}
    for note, event in zip(trace.note_index, trace.event):
        if int(event) in STRING_OF_START:
            string_of_note[int(note)] = STRING_OF_START[int(event)]
    stroke = np.isin(trace.event, list(STRING_OF_START) + [contract.BOW_CHANGE.code])
    # each note at its own force and sounding point (the dynamics pass; the script's note table)
    contact = {row.index: (row.force_n, row.sounding_point_m) for row in parse_header(text, script.name).notes}
    worst, samples = 0.0, 0
    for n, s in string_of_note.items():
        rows = np.flatnonzero(stroke & (trace.note_index == n))
        if not rows.size:
            continue
        err = plan.penetration_errors_m(s, model.fk_batch(trace.q_rad[rows]), *contact[n])
        worst, samples = max(worst, float(err.max())), samples + rows.size
    assert samples > 1000
    assert worst <= plan.contact.penetration_tolerance_m, f"{script.stem}: {worst * 1000:.3f} mm off the plan"
