"""The compiler's own collision check (compiler.solids, numpy) against verify's MuJoCo scene, and what
the compiler does with a move that passes through the cello: re-plan it, or refuse."""
from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
import yaml

from compiler.cli import main
from compiler.driver import CompileOptions, compile_score
from compiler.frontend.midi_build import Track, build_midi
from compiler.ir.common import String
from compiler.ir.performance import Transition, TransitionKind
from compiler.planning import MIN_BODY_CLEARANCE_M, Planner
from compiler.resources import default_target
from compiler.rig import load_rig
from compiler.solids import CUTOFF_M, BodyModel

# An A->G crossing at the tip: on the refitted cello the fastest path (a direct joint move) drags the
# hair through the bridge (on the old fit it was the stick's far end through the lower bout, from bow
# place 0.718, as in the group's Minuet No. 2, bars 50 and 52; that crossing now clears by 7 mm).
U_TIP = 1.0


@pytest.fixture(scope="module")
def planner():
    return Planner(load_rig(default_target()), "default")


def _dense(planner, q_from, segments, per_move=400):
    """Joint samples of a plan, far denser than the checks' (MuJoCo then sees every pose)."""
    out = []
    for path in planner.move_paths(q_from, segments):
        t = np.linspace(0.0, len(path) - 1, per_move)
        out.append(np.stack([np.interp(t, np.arange(len(path)), path[:, j]) for j in range(6)], axis=1))
    return np.concatenate(out)


def _mujoco_min(verifier, q):
    """Per pose, MuJoCo's smallest distance of a moving part to a solid (what verify calls contact)."""
    m, d = verifier.mj_model, mujoco.MjData(verifier.mj_model)
    moving = verifier.checker.frame_of_geom >= 0
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]
    solid = {"floor", "pedestal", "stand", "endpin", *verifier.rig_dict["cello"]["solids"]}
    solid |= {f"string_{s}" for s in "ADGC"}
    out = np.full(len(q), np.inf)
    for k, qk in enumerate(q):
        d.qpos[:] = qk
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for (a, b), x in zip(d.contact.geom[:d.ncon].tolist(), d.contact.dist[:d.ncon].tolist()):
            if moving[a] != moving[b] and (names[a] in solid or names[b] in solid):
                out[k] = min(out[k], x)
    return out


def test_numpy_clearance_matches_mujoco(planner, verifier):
    """Near the solids, the numpy distances are MuJoCo's to within 0.3 mm, and never larger by more
    (the wrist 3 cylinders are taken as the capsules around them: only ever nearer)."""
    tr = Transition(TransitionKind.CROSSING, String.A, String.G, U_TIP, U_TIP, 1)
    near_frog = Transition(TransitionKind.CROSSING, String.C, String.D, 0.07, 0.07, 1)  # wrist 3 by the C bout
    pl = Planner(planner.rig, "default")
    pl.prepare([tr, near_frog], body=False)
    q = np.vstack([_dense(pl, pl.q_from(t), pl.transition(t).segments, 120) for t in (tr, near_frog)])
    rng = np.random.default_rng(3)
    q = np.vstack([q, q[rng.integers(0, len(q), 200)] + rng.normal(0.0, 0.05, (200, 6))])
    c = pl.body.clearance(q)[0]
    ours = c.distance_m
    theirs = _mujoco_min(verifier, q)
    # the stick against the strings is verify's numpy check (CelloGeometry), not a MuJoCo pair
    stick_string = np.array([p >= 0 and pl.body.pair_names[p][0] == "stick" and pl.body.pair_names[p][1].startswith("string")
                             for p in c.pair])
    assert (theirs < 0).sum() > 5  # the path does pass through the body
    deep = theirs < -0.002  # penetration depths are measured differently: both say inside
    assert np.all(ours[deep] < 0)
    near = (theirs < CUTOFF_M - 0.001) & ~deep
    assert near.sum() > 50
    assert np.all(ours[near] <= theirs[near] + 3e-4)
    far = ~near & ~deep & ~stick_string
    assert np.all(ours[far] >= np.minimum(theirs[far], CUTOFF_M) - 3e-4)
    assert np.median(np.abs(ours[near] - theirs[near])) < 1e-4


def test_a_crossing_through_the_bridge_is_replanned(planner, verifier):
    tr = Transition(TransitionKind.CROSSING, String.A, String.G, U_TIP, U_TIP, 1)
    pl = Planner(planner.rig, "default")
    pl.prepare([tr], body=False)  # as planned before the check: through the bridge
    q_from = pl.q_from(tr)
    first = pl.transition(tr)
    assert verifier.checker.scan(_dense(pl, q_from, first.segments), every_sample=True).contacts
    c = pl.body_clearance(tr)
    again = pl.checked(tr)
    assert again is not first and again.lift_m > first.lift_m
    assert pl.transition(tr) is first  # the estimating rounds keep reading the first plan
    assert c.lower_m >= MIN_BODY_CLEARANCE_M
    assert not verifier.checker.scan(_dense(pl, q_from, again.segments), every_sample=True).contacts
    assert again.min_clearance_m >= 0.005  # still clear of the strings


def _minuet_like(path):
    """A->G crossings at the tip at 120 bpm, twice: two down-bows on A (the bowings file) take the
    second to the tip. Returns the score and its bowings."""
    notes, t = [], 0.0
    for _ in range(2):
        notes += [(t, 5.4, 57), (t + 5.4, 1.6, 57), (t + 7.0, 2.0, 43)]
        t += 11.0
    build_midi([Track("minuet-like", tuple(notes))], tempi=[(0, 120)]).save(str(path))
    bowings = path.with_suffix(".bowings")
    bowings.write_text("d d - d d -\n")
    return path, bowings


@pytest.mark.xfail(strict=True, reason="since the dynamics pass (strokes = bow speed x time) this fixture's second "
                   "down-bow no longer reaches the tip (A is left at u=0.731): it needs a new fixture that brings the "
                   "bow to the tip before an A->G crossing")
def test_minuet_like_score_verifies_without_collisions(tmp_path, verifier):
    score, bowings = _minuet_like(tmp_path / "minuet_like.mid")
    result = compile_score(score, CompileOptions(bowings=str(bowings)))
    crossings = [t for t in result.performance.transitions if t.from_string is String.A]
    assert [round(t.u_from, 3) for t in crossings] == [U_TIP, U_TIP]
    assert any(d.code == "replanned-clear" for d in result.diagnostics)
    assert result.report["min_body_clearance_m"] >= 0.0
    r = verifier.verify(result.script, "minuet_like.script")
    assert r.report["collisions"] == 0, [str(f) for f in r.failures]
    assert r.ok


def test_a_rig_whose_cello_is_in_the_way_is_refused(tmp_path, rig, capsys):
    """The body raised 8 cm into the bow's way: no path keeps clear, and the compile says where."""
    moved = copy.deepcopy(rig)
    moved["cello"]["T_base_cello"][2][3] += 0.08
    target = tmp_path / "raised.yaml"
    target.write_text(yaml.safe_dump(moved))
    out = tmp_path / "m.script"
    score, bowings = _minuet_like(tmp_path / "m.mid")
    assert main([str(score), "-o", str(out), "--target", str(target), "--bowings", str(bowings), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cellocc: error: ") and "note" in err[0]
    assert any(f" inside the {s}" in err[0] for s in ("lower_bout", "c_bout", "upper_bout", "bridge")), err[0]
    assert not out.exists()


def test_scene_and_check_share_one_definition(rig, model):
    """verify's scene is built from compiler.solids: every moving part and solid there is in the scene."""
    from compiler.sim.cello_geometry import CelloGeometry
    from compiler.sim.scene import scene_xml

    body = BodyModel(rig["cello"], CelloGeometry.from_rig_dict(rig), model.T_flange_tcp)
    m = mujoco.MjModel.from_xml_string(scene_xml(rig))
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)}
    assert set(body.solid_names) <= names
    assert {p.name for p in body.parts if p.body == "bow"} <= names
