"""The arm's DH chain for drawing (numpy only): frame origins in world axes from a State.

Standard DH (docs/conventions.md): ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with
``theta_i = q_i + theta_offset_i``; the base frame {0} sits at ``r_body_arm0_m`` with
``R_body_arm0`` in the body; the vehicle pose is ``p_world_vehicle_m`` and the unit quaternion
``q_world_vehicle = [w, x, y, z]`` (body -> world). The tool is the origin of the last frame.
This is the console's own copy for drawing, checked against the controller's kinematics in
tests/server/test_server_units.py; the controller's copy stays the authority for control.
"""

from __future__ import annotations

import numpy as np

from .description import ArmDescription

__all__ = ["quat_to_rot", "dh_transform", "arm_frames_body", "arm_frames_world"]


def quat_to_rot(q_wxyz) -> np.ndarray:
    """Rotation matrix of a unit quaternion [w, x, y, z] (normalised here)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64) / np.linalg.norm(q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def dh_transform(d: float, theta: float, a: float, alpha: float) -> np.ndarray:
    """The 4x4 ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def arm_frames_body(arm: ArmDescription, q_joints) -> np.ndarray:
    """Origins of frames {0}, {1}, ..., {n} in body axes, m: (n + 1, 3)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(arm.R_body_arm0, dtype=np.float64)
    T[:3, 3] = arm.r_body_arm0_m
    out = [T[:3, 3].copy()]
    for (d, off, a, alpha), q in zip(arm.dh, q_joints):
        T = T @ dh_transform(d, float(q) + off, a, alpha)
        out.append(T[:3, 3].copy())
    return np.array(out)


def arm_frames_world(arm: ArmDescription, p_world_vehicle_m, q_world_vehicle, q_joints) -> np.ndarray:
    """Origins of frames {0}..{n} in world axes, m: (n + 1, 3); the last row is the tool."""
    R = quat_to_rot(q_world_vehicle)
    return np.asarray(p_world_vehicle_m, dtype=np.float64) + arm_frames_body(arm, q_joints) @ R.T
