"""The MuJoCo scene: the arm matches the project's FK, and collision filtering checks what matters."""
import mujoco
import numpy as np
import pytest

from compiler.errors import RigError
from compiler.sim.scene import ARM_BIT, HAIR_BIT, JOINT_NAMES, scene_xml
from tests.sim.conftest import rng


@pytest.fixture(scope="module")
def mj(rig):
    m = mujoco.MjModel.from_xml_string(scene_xml(rig))
    return m, mujoco.MjData(m)


def _geom(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def test_tcp_site_matches_ur5e_model_fk(mj, model):
    m, d = mj
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    for q in rng().uniform(-np.pi, np.pi, size=(200, 6)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        T = model.fk_matrix(q)
        assert np.abs(d.site_xpos[site] - T[:3, 3]).max() < 1e-6
        assert np.abs(d.site_xmat[site].reshape(3, 3) - T[:3, :3]).max() < 1e-6


def test_joints_are_the_six_arm_joints_in_order(mj):
    m, _ = mj
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)] == list(JOINT_NAMES)


def _contacts(m, d, q):
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return [(int(g[0]), int(g[1]), float(x)) for g, x in zip(d.contact.geom[: d.ncon], d.contact.dist[: d.ncon])]


def test_nothing_touches_at_the_safe_pose_and_the_taught_waypoints(mj, rig, model):
    m, d = mj
    q = np.array(rig["safe_joints_rad"])
    assert all(x >= 0 for _, _, x in _contacts(m, d, q))
    for s in "ADGC":
        for end in ("frog", "tip"):
            q = model.ik_near(np.array(rig["strings"][s][end]), q)
            touching = [(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, a), x) for a, _, x in _contacts(m, d, q) if x < 0]
            assert touching == [], f"{s} {end}"


def test_hair_meets_strings_in_numpy_not_in_mujoco(mj):
    m, _ = mj
    hair = _geom(m, "hair")
    assert m.geom_contype[hair] == HAIR_BIT
    for s in "ADGC":
        g = _geom(m, f"string_{s}")
        # Pairs collide iff (contype1 & conaffinity2) | (contype2 & conaffinity1).
        assert not (m.geom_contype[hair] & m.geom_conaffinity[g]) and not (m.geom_contype[g] & m.geom_conaffinity[hair])
        assert m.geom_conaffinity[g] == ARM_BIT  # strings still stop the arm
    body = _geom(m, "c_bout")
    assert m.geom_conaffinity[body] & HAIR_BIT  # hair against the body is unwanted, hence checked


def test_arm_links_two_apart_collide_when_folded(mj):
    m, d = mj
    # Elbow folded fully: the forearm lies on the upper arm's shoulder housing.
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[a])) for a, b, x in
             _contacts(m, d, np.array([0.0, -1.57, 3.1, 0.0, 1.57, 0.0])) if x < 0}
    assert names & {"shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"}


def test_scene_needs_the_cello_section(rig):
    bare = {k: v for k, v in rig.items() if k != "cello"}
    with pytest.raises(RigError, match="rig check --write"):
        scene_xml(bare)


def test_verify_frames_give_the_model_tcp(model):
    from compiler.sim.collisions import dh_frames

    q = rng().uniform(-np.pi, np.pi, size=(50, 6))
    assert np.allclose(dh_frames(q)[5] @ model.T_flange_tcp, model.fk_batch(q), atol=1e-12)
