"""The UR5e model: FK against the real robot's log, Jacobian, closed-form IK, paths, dynamics."""
import numpy as np
import pinocchio as pin
import pytest

from compiler.errors import KinematicsError, RigError
from compiler.kinematics.pose import interpolate_pose, matrix_to_pose, pose_to_matrix, rotation_angle_between
from compiler.kinematics.ur5e import (
    MANIPULABILITY_MIN_M3,
    UR5eModel,
    manipulability_batch,
)
from compiler.kinematics.ur_ik import BRANCH_SIGNS, fk_flange, ik_flange, ik_flange_branch, ik_flange_one

SEED = 5
# (actual_q, actual_TCP_pose) pairs logged on the reference UR5e with the rig's TCP
# (twinkle / paganini RTDE logs): D-string frog, a crossing near full elbow
# extension, and a paganini sample.
LOGGED = [
    ([-2.21519, -0.36676, 0.86855, -1.32240, -1.28663, -2.54821],
     [0.30280, 0.74985, 0.11727, -1.66409, -2.08425, 1.03792]),
    ([-2.203706, -0.062949, 0.194883, -0.808877, -1.591799, -2.603422],
     [0.324462, 0.793601, 0.111612, None, None, None]),
]


def random_q(rng, n):
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    q[:, 2] = rng.uniform(-2.8, 2.8, n)
    return q


def test_fk_matches_the_logged_robot_within_2mm_and_half_a_degree(model):
    for q, p_logged in LOGGED:
        p = model.fk(q)
        assert np.linalg.norm(p[:3] - p_logged[:3]) < 2e-3
        if p_logged[3] is not None:
            assert np.degrees(rotation_angle_between(p[3:], p_logged[3:])) < 0.5


def test_fk_base_frame_is_the_controllers_not_ros_base_link(model):
    # ROS base_link is turned 180° about z: x and y would change sign, 0.6 m off.
    p = model.fk(LOGGED[0][0])
    assert p[0] > 0 and p[1] > 0


def test_pinocchio_fk_equals_vectorised_dh(model):
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 50)
    T_batch = model.fk_batch(Q)
    for q, T in zip(Q, T_batch):
        assert np.allclose(model.fk_matrix(q), T, atol=1e-12)
    assert np.allclose(model.fk(Q[0]), matrix_to_pose(T_batch[0]))


def test_tcp_frame_is_the_rig_tcp_on_the_flange(model):
    q = np.array(LOGGED[0][0])
    assert np.allclose(model.fk_matrix(q), fk_flange(q) @ pose_to_matrix(model.tcp_pose), atol=1e-12)


def test_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(SEED)
    h = 1e-6
    for q in random_q(rng, 10):
        J = model.jacobian(q)
        T0 = model.fk_matrix(q)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Tp, Tm = model.fk_matrix(q + dq), model.fk_matrix(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # skew(ω)
            w = np.array([W[2, 1], W[0, 2], W[1, 0]])
            assert np.allclose(J[:3, j], v, atol=1e-7)
            assert np.allclose(J[3:, j], w, atol=1e-7)


def test_manipulability_is_abs_det_of_the_jacobian(model):
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 20)
    dets = [abs(np.linalg.det(model.jacobian(q))) for q in Q]
    assert np.allclose(manipulability_batch(Q), dets, atol=1e-14)
    assert model.manipulability(Q[0]) == pytest.approx(dets[0])


def test_manipulability_vanishes_at_the_three_singularities(model):
    q = np.array([-2.2, -0.4, 0.9, -1.3, -1.3, -2.5])
    for j, val in ((2, 0.0), (4, 0.0), (4, np.pi)):  # elbow straight, wrist 2 aligned
        s = q.copy()
        s[j] = val
        assert model.manipulability(s) < 1e-12
    # Shoulder singularity: wrist centre on the base axis.
    assert model.manipulability(q) > MANIPULABILITY_MIN_M3


def test_ik_recovers_every_branch_of_random_configurations(model):
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 300)
    T = model.fk_batch(Q)
    q_all, valid = model.ik_all_batch(T, Q)
    assert valid.all(axis=1).mean() > 0.5  # most random poses have all 8 branches
    for i in range(len(Q)):
        sols = q_all[i][valid[i]]
        assert np.allclose(model.fk_batch(sols), T[i], atol=1e-9)
        # The original configuration is one of them, at its own 2π wrap.
        assert np.min(np.abs(sols - Q[i]).max(axis=1)) < 1e-7
        if valid[i].all():
            # Eight distinct branches: the sign pattern (shoulder, wrist, elbow) differs.
            assert len({tuple(np.round(s, 6)) for s in sols}) == 8


def test_ik_branch_signs_mean_what_they_say():
    q = np.array([[0.3, -1.0, 1.2, -1.0, 1.0, 0.5]])
    sols, valid = ik_flange(fk_flange(q))
    assert valid.all()
    assert np.all(np.sign(sols[0, :, 4]) == BRANCH_SIGNS[:, 1])  # wrist 2 sign
    assert np.all(np.sign(sols[0, :, 2]) == BRANCH_SIGNS[:, 2])  # elbow sign


def test_ik_wraps_within_limits_near_the_reference(model):
    q = np.array([-2.2, -0.4, 0.9, -1.3, -1.3, -2.5])
    T = model.fk_matrix(q)
    shifted = q + np.array([2 * np.pi, 0, 0, 0, 0, 2 * np.pi])
    sol = model.ik_near(T, shifted)
    assert np.allclose(sol, shifted, atol=1e-9)
    assert np.all(model.ik_all(T) <= model.q_max_rad)
    assert np.all(np.abs(model.ik_all(T)) <= np.pi + 1e-12)


def test_ik_near_picks_the_continuous_branch(model):
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 200)
    Q = Q[manipulability_batch(Q) > MANIPULABILITY_MIN_M3][:50]  # away from singularities branches are far apart
    for q in Q:
        T = model.fk_matrix(q)
        near = q + rng.normal(scale=0.05, size=6)
        assert np.allclose(model.ik_near(T, near), q, atol=1e-7)


def test_ik_near_batch_matches_single(model, rig, safe_q):
    poses = np.array([v[e] for v in rig["strings"].values() for e in ("frog", "tip")])
    q_batch, ok = model.ik_near_batch(poses, safe_q)
    assert ok.all()
    for p, q in zip(poses, q_batch):
        assert np.allclose(model.ik_near(p, safe_q), q)


def test_unreachable_pose_raises_and_reachable_says_no(model):
    far = [1.5, 0.0, 0.2, 0.0, np.pi, 0.0]
    assert not model.reachable(far)
    assert model.ik_all(far).shape == (0, 6)
    with pytest.raises(KinematicsError, match="out of reach"):
        model.ik_near(far, np.zeros(6))


def test_every_taught_waypoint_is_solved_near_the_safe_pose(model, rig, safe_q):
    for name, s in rig["strings"].items():
        for end in ("frog", "tip"):
            p = np.array(s[end])
            assert model.reachable(p)
            q = model.ik_near(p, safe_q)
            assert np.allclose(pose_to_matrix(model.fk(q)), pose_to_matrix(p), atol=1e-9)
            # The same arm configuration as the safe pose: shoulder, elbow and wrist signs.
            # The same arm configuration (shoulder, wrist and elbow signs) as the safe pose.
            assert model.branch_of(q) == model.branch_of(safe_q), (name, end)
            assert model.manipulability(q) >= MANIPULABILITY_MIN_M3, (name, end)


def test_logged_a_frog_elbow_near_extension_is_accepted(model, rig, safe_q):
    q = model.ik_near(rig["strings"]["A"]["frog"], safe_q)
    assert q[2] == pytest.approx(0.37, abs=0.01)
    assert model.manipulability(q) > MANIPULABILITY_MIN_M3
    # The real robot crossed A->D with the elbow at 0.195 rad.
    assert model.manipulability(LOGGED[1][0]) > MANIPULABILITY_MIN_M3


@pytest.mark.parametrize("mode", ["interpolate", "hold_from"])
@pytest.mark.parametrize("string", ["A", "D", "G", "C"])
def test_every_stroke_stays_on_one_branch(model, rig, safe_q, string, mode):
    s = rig["strings"][string]
    path = interpolate_pose(s["frog"], s["tip"], np.linspace(0.0, 1.0, 200), mode=mode)
    q_frog = model.ik_near(s["frog"], safe_q)
    res = model.ik_path(path, q_frog)
    assert res.branch_flips == []
    assert res.ok
    assert res.max_step_rad < 0.03
    assert np.allclose(res.q[0], q_frog, atol=1e-9)
    assert np.allclose(model.fk_batch(res.q), pose_to_matrix(path), atol=1e-9)
    if mode == "interpolate":
        assert np.allclose(res.q[-1], model.ik_near(s["tip"], res.q[-2]), atol=1e-9)


@pytest.mark.parametrize("joint", [2, 4])  # elbow through straight, wrist 2 through aligned
def test_ik_path_reports_the_flip_through_a_singularity(model, joint):
    # Tool poses of a joint motion that passes the singularity: the branch the
    # path starts on cannot follow it continuously.
    q0 = np.array([-2.2, -0.4, 0.3, -1.0, 0.3, -2.5])
    q1 = q0.copy()
    q1[joint] = -0.3
    Q = q0 + np.linspace(0, 1, 201)[:, None] * (q1 - q0)
    res = model.ik_path(model.fk_batch(Q), q0)
    assert res.branch_flips
    assert res.min_manipulability < MANIPULABILITY_MIN_M3
    assert not res.ok
    assert abs(res.argmin_manipulability - 100) <= 1


def test_ik_path_follows_a_smooth_joint_motion_exactly(model):
    rng = np.random.default_rng(SEED)
    q0 = np.array([-2.2, -0.4, 0.9, -1.3, -1.3, -2.5])
    Q = q0 + np.cumsum(rng.normal(scale=0.003, size=(300, 6)), axis=0)
    Q[:, 5] += np.linspace(0, 4.0, 300)  # wrist 3 past π: unwrapped, not wrapped
    res = model.ik_path(model.fk_batch(Q), Q[0])
    assert res.branch_flips == []
    assert np.allclose(res.q, Q, atol=1e-8)


def test_ik_path_reports_a_jump(model, rig, safe_q):
    # Adjacent samples further apart than the step threshold: not continuous.
    T = np.stack([model.fk_matrix(safe_q), pose_to_matrix(rig["strings"]["D"]["frog"])])
    res = model.ik_path(T, safe_q, max_step_rad=0.05)
    assert res.branch_flips == [1]
    assert res.max_step_rad > 0.05


def test_ik_path_raises_with_the_sample_index_when_out_of_reach(model, rig, safe_q):
    s = rig["strings"]["D"]
    path = interpolate_pose(s["frog"], np.r_[1.5, 0.0, 0.2, s["frog"][3:]], np.linspace(0, 1, 50))
    with pytest.raises(KinematicsError, match=r"path sample \d+ of 50 is out of reach"):
        model.ik_path(path, safe_q)


def test_rnea_gravity_and_payload(rig, model, safe_q):
    zero = np.zeros(6)
    tau = model.rnea(safe_q, zero, zero)
    pm = model.pin_model
    assert np.allclose(tau, pin.computeGeneralizedGravity(pm, pm.createData(), safe_q))
    # Gravity loads the shoulder and elbow most; the base axis is vertical.
    assert abs(tau[0]) < 1e-9
    assert 20.0 < abs(tau[1]) < 150.0
    # The payload adds its weight times its horizontal lever arm at the shoulder.
    bare = UR5eModel.from_rig(rig["tool"]["tcp_pose"], 0.0, [0, 0, 0])
    extra = model.rnea(safe_q, zero, zero) - bare.rnea(safe_q, zero, zero)
    assert 0.0 < abs(extra[1]) < 0.26 * 9.81 * 0.85
    # Total mass: arm links (UR's figures) plus the payload.
    assert sum(i.mass for i in pm.inertias) == pytest.approx(3.761 + 8.058 + 2.846 + 1.37 + 1.3 + 0.365 + 0.26)


@pytest.mark.parametrize("n", [5, 700])  # Pinocchio per sample, and the numpy Newton-Euler
def test_rnea_batch_equals_single(model, n):
    rng = np.random.default_rng(SEED)
    Q, QD, QDD = random_q(rng, n), 3 * rng.normal(size=(n, 6)), 30 * rng.normal(size=(n, 6))
    tau = model.rnea_batch(Q, QD, QDD)
    assert tau.shape == (n, 6)
    single = np.array([model.rnea(q, qd, qdd) for q, qd, qdd in zip(Q, QD, QDD)])
    assert np.abs(tau - single).max() <= 1e-9 * np.abs(single).max()


def test_tcp_velocity_batch_is_the_jacobian_times_the_rates(model):
    rng = np.random.default_rng(SEED)
    Q, QD = random_q(rng, 30), rng.normal(size=(30, 6))
    v = model.tcp_velocity_batch(Q, QD)
    assert np.allclose(v, [model.jacobian(q)[:3] @ qd for q, qd in zip(Q, QD)], rtol=0.0, atol=1e-12)


def test_points_batch_is_fk_applied_to_tool_points(model):
    rng = np.random.default_rng(SEED)
    Q, pts = random_q(rng, 30), rng.normal(scale=0.3, size=(3, 3))
    T = model.fk_batch(Q)
    expected = np.stack([T[:, :3, :3] @ p + T[:, :3, 3] for p in pts])
    assert np.allclose(model.points_batch(Q, pts), expected, rtol=0.0, atol=1e-12)


def test_rig_dict_errors(rig):
    with pytest.raises(RigError, match="tcp_pose, payload_kg, payload_cog_m"):
        UR5eModel.from_rig_dict({"tool": {"tcp_pose": [0] * 6}})
    with pytest.raises(KinematicsError, match="0..5 kg"):
        UR5eModel.from_rig(rig["tool"]["tcp_pose"], 7.0, [0, 0, 0])
    with pytest.raises(KinematicsError, match=r"\(\.\.\., 6\)"):
        UR5eModel.from_rig_dict(rig).fk([0, 0, 0])


def test_scalar_and_vectorised_ik_agree():
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 500)
    T = fk_flange(Q)
    q_vec, ok_vec = ik_flange(T, Q[:, 5])
    for i in range(len(Q)):
        q_one, ok_one = ik_flange_one(T[i], Q[i, 5])
        assert np.array_equal(ok_one, ok_vec[i])
        # Same angles up to the ±π representation.
        assert np.allclose(np.exp(1j * q_one[ok_one]), np.exp(1j * q_vec[i][ok_vec[i]]), atol=1e-12)


def test_single_and_batched_model_ik_agree(model, safe_q):
    rng = np.random.default_rng(SEED)
    Q = safe_q + rng.normal(scale=0.3, size=(100, 6))
    q_batch, ok = model.ik_near_batch(model.fk_batch(Q), Q)
    assert ok.all()
    for q, T in zip(q_batch, model.fk_batch(Q)):
        assert np.allclose(model.ik_near(T, q), q, atol=1e-10)
    q_all, valid = model.ik_all_batch(model.fk_batch(Q[:5]), Q[:5])
    for i in range(5):
        # Equal up to 2π: the wrist-flipped branches sit exactly π from the reference in wrist 3.
        single = model.ik_all(model.fk_matrix(Q[i]), Q[i])
        assert np.allclose(np.exp(1j * q_all[i][valid[i]]), np.exp(1j * single), atol=1e-10)


def test_wrist_singular_pose_keeps_the_reference_wrist_3(model):
    q = np.array([-2.2, -0.4, 0.9, -1.3, 0.0, -2.5])  # wrist 2 at 0: only θ4 + θ6 is defined
    sol = model.ik_near(model.fk_matrix(q), q)
    assert np.allclose(model.fk_matrix(sol), model.fk_matrix(q), atol=1e-12)
    assert np.allclose(sol, q, atol=1e-12)


def test_ik_single_pose_functions_refuse_batches(model, rig):
    poses = np.array([rig["strings"]["D"]["frog"]] * 2)
    with pytest.raises(KinematicsError, match="ik_all_batch"):
        model.ik_all(poses)
    with pytest.raises(KinematicsError, match="ik_near_batch"):
        model.ik_near(poses, np.zeros(6))


def test_threshold_accepts_every_taught_waypoint_and_stroke_and_flags_a_straight_elbow(model, rig, safe_q):
    lowest = min(
        model.manipulability(model.ik_near(s[e], safe_q)) for s in rig["strings"].values() for e in ("frog", "tip")
    )
    assert 1.5 * MANIPULABILITY_MIN_M3 < lowest < 3 * MANIPULABILITY_MIN_M3
    q = model.ik_near(rig["strings"]["A"]["frog"], safe_q)
    q[2] = np.radians(3.0)  # A frog with the elbow 3° from straight
    assert model.manipulability(q) < MANIPULABILITY_MIN_M3


def test_ik_path_reports_where_the_branch_loses_the_pose(model, rig, safe_q):
    # Reaching out from the D frog, the rig's branch (shoulder +, wrist -) runs out
    # of reach before the opposite shoulder does: a flip, then the other branch.
    frog = np.array(rig["strings"]["D"]["frog"])
    out = frog.copy()
    out[:2] *= 1.1
    path = interpolate_pose(frog, out, np.linspace(0, 1, 50))
    _, valid = model.ik_all_batch(path, safe_q)
    k = model.branch_of(safe_q)
    first_lost = int(np.argmax(~valid[:, k]))
    assert first_lost > 0 and valid[-1].any()
    res = model.ik_path(path, model.ik_near(frog, safe_q))
    assert res.branch_flips[0] == first_lost
    assert np.allclose(model.fk_batch(res.q), pose_to_matrix(path), atol=1e-9)
    assert not res.ok


def test_ik_respects_narrow_joint_limits(rig):
    tool = rig["tool"]
    q_min = np.array([-np.pi, -np.pi, 0.5, -np.pi, -np.pi, -np.pi])
    q_max = np.array([np.pi, np.pi, 1.0, np.pi, np.pi, np.pi])
    narrow = UR5eModel(tool["tcp_pose"], tool["payload_kg"], tool["payload_cog_m"], q_min, q_max)
    q = np.array([-2.2, -0.4, 0.3, -1.3, -1.3, -2.5])  # elbow 0.3: outside [0.5, 1.0] on every branch
    T = narrow.fk_matrix(q)
    assert not narrow.reachable(T)
    with pytest.raises(KinematicsError, match="out of reach"):
        narrow.ik_near(T, q)
    with pytest.raises(KinematicsError, match="sample 0 has no solution within the joint limits"):
        narrow.ik_path(T[None], q)
    # Wrist 3 turning past π leaves [-π, π]: the path is refused with the sample.
    Q = np.array([-2.2, -0.4, 0.8, -1.3, -1.3, 2.5]) + np.linspace(0, 1, 20)[:, None] * [0, 0, 0, 0, 0, 1.0]
    with pytest.raises(KinematicsError, match=r"path sample \d+ needs joints .* outside the limits"):
        narrow.ik_path(narrow.fk_batch(Q), Q[0])
    with pytest.raises(KinematicsError, match="q_min < q_max"):
        UR5eModel(tool["tcp_pose"], tool["payload_kg"], tool["payload_cog_m"], q_max, q_min)


@pytest.mark.parametrize("tcp_rotvec", [[0.3, -0.2, 1.1], [0.0, np.pi / 2, 0.0], [0.0, -np.pi / 2, 0.0]])
def test_rotated_tcp_frame_matches_the_pose_maths(tcp_rotvec):
    # Pitch ±90° exercises the URDF rpy conversion at gimbal lock.
    tcp = np.r_[0.01, -0.02, 0.15, tcp_rotvec]
    m = UR5eModel.from_rig(tcp, 0.5, [0.0, 0.0, 0.05])
    q = np.array([-2.2, -0.4, 0.9, -1.3, -1.3, -2.5])
    assert np.allclose(m.fk_matrix(q), fk_flange(q) @ pose_to_matrix(tcp), atol=1e-12)
    assert np.allclose(m.ik_near(m.fk(q), q), q, atol=1e-9)


def test_shape_errors(model):
    with pytest.raises(KinematicsError, match=r"pose \(\.\.\., 6\) or a transform \(\.\.\., 4, 4\)"):
        model.ik_all(np.eye(3))
    with pytest.raises(KinematicsError, match="ik_all_batch takes"):
        model.ik_all_batch(np.eye(4))
    with pytest.raises(KinematicsError, match="ik_path takes"):
        model.ik_path(np.eye(4), np.zeros(6))
    with pytest.raises(KinematicsError, match=r"tcp_pose must be \(6,\)"):
        UR5eModel.from_rig([0, 0, 0.1], 0.2, [0, 0, 0])


def test_one_branch_is_that_column_of_all_eight_and_bounds_the_others():
    # ik_path's proof that no other branch is nearer rests on separation_rad
    # being at most the distance (each joint modulo 2π) to every other branch.
    rng = np.random.default_rng(SEED)
    Q = random_q(rng, 2000)
    Q[:100, 2] = rng.uniform(-0.02, 0.02, 100)  # near the elbow singularity
    Q[100:200, 4] = rng.uniform(-0.02, 0.02, 100)  # near the wrist singularity
    T = fk_flange(Q)
    q_all, valid_all = ik_flange(T, Q[:, 5])
    for k in range(8):
        q, valid, separation = ik_flange_branch(T, k, Q[:, 5])
        assert np.array_equal(valid, valid_all[:, k])
        assert np.array_equal(q[valid], q_all[valid, k])
        gap = np.abs(np.remainder(q_all - q[:, None] + np.pi, 2 * np.pi) - np.pi)
        dist = np.where(valid_all, np.sqrt(np.sum(gap**2, -1)), np.inf)
        dist[:, k] = np.inf
        assert np.all(dist[valid].min(-1) >= separation[valid] - 1e-12)
        assert separation[valid][:200].min() < 0.05  # the bound does fall where branches meet


def _paths(model, rng, n_paths):
    """Joint paths (n, 6) of several kinds, as tool poses: random walks, straight joint lines
    through the elbow and wrist singularities, and walks that graze them."""
    for i in range(n_paths):
        q0 = np.array([-2.2, -0.4, 0.9, -1.3, -1.3, -2.5]) + rng.normal(scale=0.5, size=6)
        n = int(rng.integers(2, 300))
        kind = i % 3
        if kind == 0:
            Q = q0 + np.cumsum(rng.normal(scale=rng.choice([0.001, 0.01]), size=(n, 6)), axis=0)
        elif kind == 1:
            j = rng.choice([2, 4])
            q1 = q0.copy()
            q1[j] = -q0[j] * rng.uniform(0.5, 1.5)
            Q = q0 + np.linspace(0, 1, n)[:, None] * (q1 - q0)
        else:
            j = rng.choice([2, 4])
            q0[j] = rng.uniform(0.005, 0.05)
            Q = q0 + np.cumsum(rng.normal(scale=0.003, size=(n, 6)), axis=0)
        yield model.fk_batch(Q), Q[0] + rng.normal(scale=0.01, size=6)


def test_ik_path_on_the_start_branch_alone_equals_solving_all_branches(model):
    rng = np.random.default_rng(SEED)
    flipped = 0
    for T, q_start in _paths(model, rng, 150):
        T_flange = T @ np.linalg.inv(model.T_flange_tcp)
        fast = model._follow_start_branch(T_flange, q_start)
        full = model._follow_all_branches(T, T_flange, q_start)
        if fast is None:  # the start branch lost a pose: ik_path solves all branches
            continue
        assert np.array_equal(fast[0], full[0])
        assert np.array_equal(fast[1], full[1])
        flipped += bool(full[1].any())
    assert flipped >= 20  # the singular crossings are among them, and are caught


def test_ik_path_checks_all_branches_where_the_followed_one_nears_another(model, monkeypatch):
    # Joint steps as large as the elbow angle: the separation bound no longer
    # proves the followed branch nearest, so those samples solve all eight,
    # which finds the flip through the straight elbow.
    from compiler.kinematics import ur_ik

    calls = []
    ik_flange_all = ur_ik.ik_flange
    monkeypatch.setattr(ur_ik, "ik_flange", lambda T, *a: calls.append(len(T)) or ik_flange_all(T, *a))
    q0 = np.array([-2.2, -0.4, 0.05, -1.3, -1.3, -2.5])
    Q = q0 + np.linspace(0, 1, 21)[:, None] * (np.array([0, 0, -0.1, 0, 0, 0]))
    res = model.ik_path(model.fk_batch(Q), q0)
    assert calls[0] == 1 and 1 < max(calls[1:]) < len(Q)  # sample 0, then a few samples around the elbow
    assert res.branch_flips == [11]


def test_ik_paths_batch_equals_ik_path(model, rig, safe_q):
    """Many straight tool paths at once: where the batch follows a path, its joints and flips are
    ik_path's; where it does not (a lost branch, out of reach or limits), ik_path decides."""
    rng = np.random.default_rng(SEED)
    fk_q = model.ik_near(pose_to_matrix(rig["strings"]["A"]["frog"]), safe_q)
    starts, T = [], []
    for k in range(120):
        q0 = fk_q + rng.normal(scale=0.3, size=6)
        q1 = q0 + rng.normal(scale=1.2 if k % 3 == 0 else 0.2, size=6)  # some through singularities
        starts.append(q0)
        T.append(pose_to_matrix(interpolate_pose(model.fk(q0), model.fk(q1), np.linspace(0.0, 1.0, 41))))
    q, flips, done = model.ik_paths_batch(np.array(T), np.array(starts))
    assert done.sum() >= 60
    flipped = 0
    for k in range(len(T)):
        try:
            res = model.ik_path(T[k], starts[k])
        except KinematicsError:
            assert not done[k]
            continue
        if done[k]:
            assert np.allclose(q[k], res.q, rtol=0.0, atol=1e-12)
            assert [int(i) + 1 for i in np.flatnonzero(flips[k])] == res.branch_flips
            flipped += bool(res.branch_flips)
        else:
            assert np.isnan(q[k]).all()
    assert flipped > 0  # the flips are found, not only the smooth paths
