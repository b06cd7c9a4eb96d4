"""speedj's TCP twist: UR5eModel.twist_batch is J(q)·qd of a frame on the flange, and the native loop
(compiler/sim/urscript/twist_native.py) equals it."""
from __future__ import annotations

import numpy as np

from compiler.kinematics.pose import matrix_to_rotvec, pose_to_matrix
from compiler.sim.urscript import twist_native


def _random(n: int, seed: int = 11):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    q[:, 2] = rng.uniform(-2.8, 2.8, n)
    return q, rng.normal(size=(n, 6))


def test_twist_batch_is_the_jacobian_times_the_rates(arm):
    q, qd = _random(30)
    tw = arm.twist_batch(q, qd)
    assert np.allclose(tw, [arm.jacobian(x) @ y for x, y in zip(q, qd)], rtol=0.0, atol=1e-12)
    assert np.allclose(arm.tcp_velocity_batch(q, qd), [arm.jacobian(x)[:3] @ y for x, y in zip(q, qd)], rtol=0.0, atol=1e-12)


def test_twist_of_an_offset_frame_is_the_derivative_of_its_pose(arm):
    # a frame 3 cm off the TCP, turned (an active TCP set by set_tcp): central differences of its FK
    q, qd = _random(30, seed=12)
    F = arm.T_flange_tcp @ pose_to_matrix(np.array([0.01, -0.02, 0.03, 0.2, -0.1, 0.3]))
    h = 1e-6
    T = [arm.fk_batch(q + s * h * qd) @ np.linalg.inv(arm.T_flange_tcp) @ F for s in (-1.0, 1.0)]
    v = (T[1][:, :3, 3] - T[0][:, :3, 3]) / (2 * h)
    w = matrix_to_rotvec(T[1][:, :3, :3] @ np.swapaxes(T[0][:, :3, :3], -1, -2)) / (2 * h)
    tw = arm.twist_batch(q, qd, F)
    assert np.abs(tw - np.c_[v, w]).max() < 1e-7
    assert np.abs(tw[:, :3] - arm.twist_batch(q, qd)[:, :3]).max() > 1e-3  # the offset matters


def test_the_native_twist_equals_twist_batch(arm):
    q, qd = _random(2000, seed=13)
    F = arm.T_flange_tcp @ pose_to_matrix(np.array([0.0, 0.05, -0.02, 0.0, 0.4, 0.0]))
    assert twist_native._kernel() is not None  # numba is a dependency: the native loop runs
    native = twist_native.twist(arm, q, qd, F)
    assert np.abs(native - arm.twist_batch(q, qd, F)).max() < 1e-12
