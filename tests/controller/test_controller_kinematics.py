"""Kinematics of the controller: eq. (1) Jacobian against finite differences of the tool pose."""

import numpy as np
import pytest

from uvms.controller.kinematics import (
    jacobian,
    paper_arm_kinematics,
    quat_to_rot,
    rot_to_quat,
    rot_to_rpy,
    rpy_to_rot,
    skew,
    tool_pose,
    tool_pose_body,
)

from _ctrl_helpers import expm_so3, log_so3, random_rotation

KIN = paper_arm_kinematics()


def test_tool_at_zero_joints():
    p, R = tool_pose_body(KIN, np.zeros(4))
    # ahead of CO by the mount 0.32 m plus L1 + L2 + L4 = 0.299 m along x_B; a3 = -L3 lies along
    # x0 = -z_B, which puts the tool L3 = 0.028 m *below* the centre line (z_B down)
    np.testing.assert_allclose(p, [0.32 + 0.299, 0.0, 0.028], atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)


def test_tool_pose_world_composition():
    rng = np.random.default_rng(0)
    R_wb = random_rotation(rng)
    p_wv = rng.normal(size=3)
    q = rng.uniform(-1, 1, 4)
    p_bt, R_bt = tool_pose_body(KIN, q)
    p, R = tool_pose(KIN, p_wv, R_wb, q)
    np.testing.assert_allclose(p, p_wv + R_wb @ p_bt, atol=1e-14)
    np.testing.assert_allclose(R, R_wb @ R_bt, atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    R_wb = random_rotation(rng)
    p_wv = rng.normal(size=3)
    q = rng.uniform(KIN.q_min_rad, KIN.q_max_rad)
    J = jacobian(KIN, R_wb, q)
    assert J.shape == (6, 10)
    h = 1e-6
    Jfd = np.empty((6, 10))
    for j in range(10):
        zeta = np.zeros(10)
        zeta[j] = 1.0
        poses = []
        for s in (+h, -h):
            # integrate the unit velocity for time s: body twist on the vehicle, rates on the joints
            p_v = p_wv + R_wb @ zeta[:3] * s
            R_v = R_wb @ expm_so3(zeta[3:6] * s)
            poses.append(tool_pose(KIN, p_v, R_v, q + zeta[6:] * s))
        (pp, Rp), (pm, Rm) = poses
        Jfd[:3, j] = (pp - pm) / (2 * h)
        Jfd[3:, j] = log_so3(Rp @ Rm.T) / (2 * h)
    scale = np.max(np.abs(Jfd))
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-6 * scale)


def test_jacobian_vehicle_columns_structure():
    rng = np.random.default_rng(3)
    R = random_rotation(rng)
    q = rng.uniform(-1, 1, 4)
    J = jacobian(KIN, R, q)
    r_bt, _ = tool_pose_body(KIN, q)
    np.testing.assert_allclose(J[:3, :3], R, atol=1e-14)
    np.testing.assert_allclose(J[:3, 3:6], -R @ skew(r_bt), atol=1e-14)
    np.testing.assert_allclose(J[3:, :3], 0, atol=1e-14)
    np.testing.assert_allclose(J[3:, 3:6], R, atol=1e-14)
    assert np.linalg.matrix_rank(J) == 6


def test_rotation_conversions_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(50):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        R = rpy_to_rot(rpy)
        np.testing.assert_allclose(rot_to_rpy(R), rpy, atol=1e-12)
        q = rot_to_quat(R)
        np.testing.assert_allclose(quat_to_rot(q), R, atol=1e-12)
    # ZYX order: R = Rz(psi) Ry(theta) Rx(phi)
    np.testing.assert_allclose(rpy_to_rot([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rpy_to_rot([np.pi / 2, 0, 0]) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    # quaternion normalisation: a scaled quaternion gives the same rotation
    np.testing.assert_allclose(quat_to_rot([2.0, 0, 0, 0]), np.eye(3))


def test_skew_is_cross():
    a, b = np.array([1.0, -2, 3]), np.array([0.5, 4, -1])
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))


def test_kinematics_validation():
    from uvms.controller.kinematics import ArmKinematics

    with pytest.raises(ValueError):
        ArmKinematics(KIN.dh, KIN.r_body_arm0_m, 2 * np.eye(3), np.eye(3), KIN.q_min_rad, KIN.q_max_rad)
    with pytest.raises(ValueError):
        ArmKinematics(KIN.dh, KIN.r_body_arm0_m, np.eye(3), np.eye(3), KIN.q_max_rad, KIN.q_min_rad)
    assert KIN.dh.flags.writeable is False
