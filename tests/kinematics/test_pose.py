"""Pose maths: round trips, the near-π cases of the A string, canonical rotation vectors."""
import numpy as np
import pytest

from compiler.errors import KinematicsError
from compiler.kinematics.pose import (
    RotationMode,
    canonical_rotvec,
    interpolate_pose,
    matrix_to_pose,
    matrix_to_rotvec,
    pose_add_position,
    pose_inv,
    pose_to_matrix,
    pose_trans,
    rotation_angle_between,
    rotvec_to_matrix,
)

RNG_SEED = 20261213
A_FROG = np.array([0.300717, 0.793568, 0.099710, -1.543522, -2.354886, 1.346770])
A_TIP = np.array([0.473130, 0.413197, 0.256308, -1.460523, -2.310116, 1.445804])


def random_rotvecs(n, rng, max_angle=np.pi):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0, max_angle, size=(n, 1))


def test_rotvec_matrix_round_trip_is_exact_and_orthonormal():
    rng = np.random.default_rng(RNG_SEED)
    r = random_rotvecs(500, rng)
    R = rotvec_to_matrix(r)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(matrix_to_rotvec(R), r, atol=1e-10)


def test_rotvec_matches_rodrigues_about_z():
    R = rotvec_to_matrix([0, 0, np.pi / 2])
    assert np.allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


@pytest.mark.parametrize("eps", [0.0, 1e-12, 1e-9, 1e-6, 1e-3])
def test_near_pi_recovers_the_rotation(eps):
    rng = np.random.default_rng(RNG_SEED)
    axis = random_rotvecs(50, rng, 1.0)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    r = axis * (np.pi - eps)
    r_back = matrix_to_rotvec(rotvec_to_matrix(r))
    assert np.all(np.linalg.norm(r_back, axis=1) <= np.pi + 1e-12)
    # Same rotation (at exactly π the axis sign may flip: compare matrices).
    assert np.allclose(rotvec_to_matrix(r_back), rotvec_to_matrix(r), atol=1e-9)
    if eps >= 1e-6:
        assert np.allclose(r_back, r, atol=1e-8)


def test_small_angles_are_accurate():
    r = np.array([[1e-9, -2e-9, 3e-10], [0.0, 0.0, 0.0], [1e-5, 0, 0]])
    assert np.allclose(matrix_to_rotvec(rotvec_to_matrix(r)), r, atol=1e-15, rtol=1e-9)


def test_pose_matrix_round_trip_batched():
    rng = np.random.default_rng(RNG_SEED)
    p = np.c_[rng.uniform(-1, 1, (100, 3)), random_rotvecs(100, rng)]
    T = pose_to_matrix(p)
    assert T.shape == (100, 4, 4)
    assert np.allclose(T[:, 3], [0, 0, 0, 1])
    assert np.allclose(matrix_to_pose(T), p, atol=1e-10)


def test_canonical_rotvec_without_near_is_within_pi_and_same_rotation():
    rng = np.random.default_rng(RNG_SEED)
    r = random_rotvecs(200, rng, 4 * np.pi)
    c = canonical_rotvec(r)
    assert np.all(np.linalg.norm(c, axis=1) <= np.pi + 1e-12)
    assert np.allclose(rotvec_to_matrix(c), rotvec_to_matrix(r), atol=1e-10)


def test_canonical_rotvec_picks_the_equivalent_nearest_the_reference():
    # A frog's rotation vector (|r| ≈ 3.12) and a nearby rotation past π:
    # the canonical form flips the axis, the near-form stays close.
    r_past_pi = A_FROG[3:] / np.linalg.norm(A_FROG[3:]) * (np.pi + 0.05)
    flipped = canonical_rotvec(r_past_pi)
    assert np.linalg.norm(flipped - A_FROG[3:]) > 6.0
    near = canonical_rotvec(flipped, near=A_FROG[3:])
    assert np.allclose(near, r_past_pi, atol=1e-12)
    assert np.allclose(rotvec_to_matrix(near), rotvec_to_matrix(flipped), atol=1e-12)


def test_canonical_rotvec_is_the_closest_member_of_the_family():
    rng = np.random.default_rng(RNG_SEED)
    r = random_rotvecs(100, rng)
    near = rng.normal(scale=4.0, size=(100, 3))
    c = canonical_rotvec(r, near)
    axis = r / np.linalg.norm(r, axis=1, keepdims=True)
    theta = np.linalg.norm(r, axis=1)
    for k in range(-3, 4):
        member = axis * (theta + 2 * np.pi * k)[:, None]
        assert np.all(np.linalg.norm(c - near, axis=1) <= np.linalg.norm(member - near, axis=1) + 1e-12)


def test_canonical_rotvec_of_identity_follows_near():
    assert np.allclose(canonical_rotvec([0, 0, 0], near=[0, 0, 6.0]), [0, 0, 2 * np.pi])
    assert np.allclose(canonical_rotvec([0, 0, 0], near=[0.5, 0, 0]), [0, 0, 0])


def test_rotation_angle_between():
    assert rotation_angle_between([0, 0, 0.1], [0, 0, 0.4]) == pytest.approx(0.3)
    # Equivalent vectors are the same rotation.
    r = A_FROG[3:]
    assert rotation_angle_between(r, canonical_rotvec(r, near=-r)) == pytest.approx(0.0, abs=1e-7)
    assert np.degrees(rotation_angle_between(A_FROG[3:], A_TIP[3:])) < 15.0


def test_interpolate_pose_ends_and_continuity_through_pi():
    u = np.linspace(0.0, 1.0, 201)
    path = interpolate_pose(A_FROG, A_TIP, u)
    assert path.shape == (201, 6)
    assert np.allclose(path[0], A_FROG, atol=1e-10)
    assert np.allclose(path[-1], A_TIP, atol=1e-10)
    # No flip of the rotation vector between neighbours.
    assert np.max(np.linalg.norm(np.diff(path[:, 3:], axis=0), axis=1)) < 0.01
    # Slerp: the rotation advances uniformly.
    angles = rotation_angle_between(A_FROG[3:], path[:, 3:])
    assert np.allclose(angles, u * angles[-1], atol=1e-9)
    # Positions on the straight line.
    assert np.allclose(path[:, :3], A_FROG[:3] + u[:, None] * (A_TIP[:3] - A_FROG[:3]))


def test_interpolate_pose_crossing_pi_stays_continuous():
    axis = np.array([0.0, 0.0, 1.0])
    p_from = np.r_[0, 0, 0, axis * (np.pi - 0.1)]
    p_to = np.r_[0, 0, 0, -axis * (np.pi - 0.1)]  # 0.2 rad further on, across π
    path = interpolate_pose(p_from, p_to, np.linspace(0, 1, 11))
    assert np.allclose(path[:, 5], np.linspace(np.pi - 0.1, np.pi + 0.1, 11))
    assert np.allclose(pose_to_matrix(path[-1]), pose_to_matrix(p_to), atol=1e-12)


def test_interpolate_pose_hold_from_and_scalar_u():
    p = interpolate_pose(A_FROG, A_TIP, 0.5, mode="hold_from")
    assert p.shape == (6,)
    assert np.allclose(p[3:], A_FROG[3:])
    assert np.allclose(p[:3], (A_FROG[:3] + A_TIP[:3]) / 2)
    assert np.allclose(interpolate_pose(A_FROG, A_TIP, 0.0, RotationMode.INTERPOLATE), A_FROG)


def test_interpolate_pose_rejects_unknown_mode_listing_choices():
    with pytest.raises(KinematicsError, match="interpolate, hold_from"):
        interpolate_pose(A_FROG, A_TIP, 0.5, mode="hold_frog")


def test_pose_trans_inv_and_add_position():
    tcp = np.array([0.028210, -0.096107, -0.099690, 0.0, 0.0, 0.0])
    p = pose_trans(A_FROG, tcp)
    assert np.allclose(pose_to_matrix(p), pose_to_matrix(A_FROG) @ pose_to_matrix(tcp), atol=1e-12)
    assert np.allclose(p[3:], A_FROG[3:], atol=1e-12)
    ident = pose_trans(A_FROG, pose_inv(A_FROG))
    assert np.allclose(pose_to_matrix(ident), np.eye(4), atol=1e-12)
    moved = pose_add_position(A_FROG, [0.0, 0.0, 0.03])
    assert np.allclose(moved, A_FROG + [0, 0, 0.03, 0, 0, 0])
    assert pose_add_position(A_FROG, np.zeros((4, 3))).shape == (4, 6)


def test_bad_shapes_raise_kinematics_error():
    with pytest.raises(KinematicsError, match=r"\(\.\.\., 6\)"):
        pose_to_matrix([1, 2, 3])
    with pytest.raises(KinematicsError, match=r"\(\.\.\., 3, 3\)"):
        matrix_to_rotvec(np.eye(4))
    with pytest.raises(KinematicsError, match=r"\(\.\.\., 4, 4\)"):
        matrix_to_pose(np.eye(3))


def test_single_and_batched_conversions_agree():
    # One vector or matrix takes a scalar path; it must match the vectorised one.
    rng = np.random.default_rng(RNG_SEED)
    axis = random_rotvecs(300, rng, 1.0)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angles = np.r_[rng.uniform(0, np.pi, 100), np.pi - 10 ** rng.uniform(-12, -3, 100), 10 ** rng.uniform(-12, -2, 100)]
    r = axis * angles[:, None]
    R = rotvec_to_matrix(r)
    assert np.allclose(np.array([rotvec_to_matrix(x) for x in r]), R, atol=1e-15)
    assert np.allclose(np.array([matrix_to_rotvec(x) for x in R]), matrix_to_rotvec(R), atol=1e-12)
