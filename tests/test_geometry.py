"""Quaternion and transform conventions of executive.geometry."""

import numpy as np

from handloop.executive import geometry as g


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q


def test_matrix_quaternion_round_trip_including_half_turns():
    q = random_quats(500)
    q = np.vstack([q, [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]])
    back = g.matrix_to_quat(g.quat_to_matrix(q))
    # w = 0 quaternions are defined up to sign
    assert np.allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)
    R = g.quat_to_matrix(q)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert g.matrix_to_quat(np.eye(3)).shape == (4,)


def test_log_exp_and_composition():
    q = random_quats(50, 1)
    assert np.allclose(g.quat_exp(g.quat_log(q)) * np.sign(q[:, :1]), q, atol=1e-12)
    a, b = q[:25], q[25:]
    R = g.quat_to_matrix(g.quat_mul(a, b))
    assert np.allclose(R, g.quat_to_matrix(a) @ g.quat_to_matrix(b), atol=1e-12)
    assert np.allclose(g.quat_angle(a, a), 0.0, atol=1e-6)


def test_transforms_compose_and_invert():
    T = g.planar(0.5, -0.2, 0.7, z=0.1)
    assert np.allclose(g.inverse(T) @ T, np.eye(4))
    x, y, yaw = g.planar_of(T)
    assert np.allclose([x, y, yaw], [0.5, -0.2, 0.7])
    p, q = g.transform_to_pose(T)
    assert np.allclose(g.pose_to_transform(p, q), T)
