"""The Panda model: URDF location, TCP placement, FK and Jacobian against pinocchio's full model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handloop.executive.motion.collision import urdf_collision_geoms
from handloop.executive.motion.kinematics import ArmKinematics, pose_error, urdf_path
from handloop.executive.robot_model import PANDA


@pytest.fixture(scope="module")
def panda() -> ArmKinematics:
    return ArmKinematics()


def test_urdf_is_found_through_the_installed_package():
    path = urdf_path()
    assert path.is_file() and path.name == "panda.urdf"
    assert "example-robot-data" in str(path)


def test_model_is_the_seven_arm_joints(panda):
    assert panda.nq == 7
    assert list(panda.model.names[1:]) == [f"panda_joint{i}" for i in range(1, 8)]
    assert np.all(PANDA.home > panda.q_min) and np.all(PANDA.home < panda.q_max)


def test_home_points_the_tcp_down_in_front_of_the_base(panda):
    T = panda.fk(PANDA.home)
    assert T[2, 2] < -0.999  # TCP z (approach) points down
    assert 0.2 < T[0, 3] < 0.5 and abs(T[1, 3]) < 1e-3 and 0.3 < T[2, 3] < 0.6


def test_tcp_is_between_the_fingertip_pads(panda):
    # The "rubber tip" box is the finger collision box farthest along the hand's z axis.
    geoms = urdf_collision_geoms(panda.urdf)
    T7_tcp = panda.T_joint7_tcp
    centres = []
    for link in PANDA.finger_links:
        T7_f = panda.T_joint7_finger(link, 0.04)
        tips = [T7_f @ gm.T_body for gm in geoms[link]]
        tip = max(tips, key=lambda T: (np.linalg.inv(T7_tcp) @ T)[2, 3])
        centres.append((np.linalg.inv(T7_tcp) @ tip)[:3, 3])
    mid = 0.5 * (centres[0] + centres[1])
    assert np.linalg.norm(mid) < 5e-4  # the TCP is at the pads' centre within 0.5 mm


def test_fingers_close_along_tcp_y(panda):
    R = panda.T_joint7_tcp[:3, :3]
    for link, sign in zip(PANDA.finger_links, (1.0, -1.0)):
        a = panda.T_joint7_finger(link, 0.06)[:3, 3] - panda.T_joint7_finger(link, 0.02)[:3, 3]
        axis_in_tcp = R.T @ (a / np.linalg.norm(a))
        assert np.allclose(axis_in_tcp, [0.0, sign, 0.0], atol=1e-9)


def test_fk_matches_the_full_model(panda):
    full = pin.buildModelFromUrdf(str(panda.urdf))
    data = full.createData()
    fid = full.getFrameId(PANDA.tcp_frame)
    rng = np.random.default_rng(0)
    for q in rng.uniform(panda.q_min, panda.q_max, size=(20, 7)):
        qf = np.concatenate([q, [0.02, 0.02]])
        pin.framesForwardKinematics(full, data, qf)
        dp, da = pose_error(panda.fk(q), data.oMf[fid].homogeneous)
        assert dp < 1e-12 and da < 1e-6


def test_jacobian_matches_finite_differences(panda):
    rng = np.random.default_rng(1)
    for q in rng.uniform(panda.q_min + 0.1, panda.q_max - 0.1, size=(5, 7)):
        J = panda.jacobian(q)  # world-aligned: rows (v, omega)
        T0 = panda.fk(q)
        eps = 1e-6
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = eps
            T1 = panda.fk(q + dq)
            v = (T1[:3, 3] - T0[:3, 3]) / eps
            W = (T1[:3, :3] @ T0[:3, :3].T - np.eye(3)) / eps
            w = np.array([W[2, 1], W[0, 2], W[1, 0]])
            assert np.allclose(J[:3, j], v, atol=1e-5)
            assert np.allclose(J[3:, j], w, atol=1e-5)


def test_joint_poses_are_pinocchios(panda):
    q = PANDA.home + 0.1
    joints = panda.joint_poses(q)
    assert joints.shape == (8, 4, 4)
    assert np.allclose(joints[0], np.eye(4))
    assert np.allclose(joints[7] @ panda.T_joint7_tcp, panda.fk(q))
