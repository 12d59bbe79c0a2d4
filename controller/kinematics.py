"""Arm and tool kinematics as the controller sees them (paper eq. 1, tables 2-3).

The controller is model-free with respect to *dynamics* (masses, drag, contact stiffness) but it
needs the arm's *kinematic* description to form the Jacobian of eq. (1). That description is a
typed parameter of the controller (:class:`ArmKinematics`); nothing here imports the plant.

Frames (docs/conventions.md): world {I} (x into the panel, z down), body {B} at CO (Fossen),
arm base {0} at ``r_body_arm0_m`` with ``R_body_arm0``, standard DH links
``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, and the tool {E} at the origin of frame n with
``R_link4_tool``. Twists are linear first.

The numeric work is done in ``numba.njit(cache=True)`` kernels on float64 arrays (``_fk_kernel``,
``_jacobian_kernel``, ...) that the PPC step calls directly; the public functions are thin wrappers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from uvms.core.linalg import matmul as _matmul
from uvms.core.rotations import quat_to_rot, rot_to_quat, rot_to_rpy, rpy_to_rot, skew

__all__ = [
    "ArmKinematics",
    "paper_arm_kinematics",
    "robot_description",
    "skew",
    "quat_to_rot",
    "rot_to_quat",
    "rpy_to_rot",
    "rot_to_rpy",
    "tool_pose",
    "tool_pose_body",
    "tool_rotations_body",
    "jacobian",
]


def _frozen_array(x, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    """A read-only float64 copy of ``x`` with the expected shape (``-1`` = any)."""
    a = np.array(x, dtype=np.float64, copy=True)
    if shape is not None:
        if a.ndim != len(shape) or any(s not in (-1, d) for s, d in zip(shape, a.shape)):
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ArmKinematics:
    """Kinematic description of a serial arm on a floating base (no masses: kinematics only).

    Fields
    ------
    dh : (n, 4) float, rows ``(d_m, theta_offset_rad, a_m, alpha_rad)``; joint i's DH angle is
        ``theta_i = q_i + theta_offset_i`` (standard DH, table 2 of the paper).
    r_body_arm0_m : (3,) m, origin of the arm base frame {0} in body axes, from CO.
    R_body_arm0 : (3, 3), rotation from {0} to {B} (columns: {0}'s axes in {B}).
    R_link4_tool : (3, 3), rotation from the last DH frame {n} to the tool frame {E}.
    q_min_rad, q_max_rad : (n,) rad, joint limits (used by the null-space joint-limit task).
    """

    dh: np.ndarray
    r_body_arm0_m: np.ndarray
    R_body_arm0: np.ndarray
    R_link4_tool: np.ndarray
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray

    def __post_init__(self) -> None:
        dh = _frozen_array(self.dh, (-1, 4), "dh")
        n = dh.shape[0]
        object.__setattr__(self, "dh", dh)
        object.__setattr__(self, "r_body_arm0_m", _frozen_array(self.r_body_arm0_m, (3,), "r_body_arm0_m"))
        for name in ("R_body_arm0", "R_link4_tool"):
            R = _frozen_array(getattr(self, name), (3, 3), name)
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
                raise ValueError(f"{name}: must be a rotation matrix")
            object.__setattr__(self, name, R)
        qmin = _frozen_array(self.q_min_rad, (n,), "q_min_rad")
        qmax = _frozen_array(self.q_max_rad, (n,), "q_max_rad")
        if np.any(qmax <= qmin):
            raise ValueError("joint limits: q_max_rad must exceed q_min_rad for every joint")
        object.__setattr__(self, "q_min_rad", qmin)
        object.__setattr__(self, "q_max_rad", qmax)

    @property
    def n_joints(self) -> int:
        return int(self.dh.shape[0])

    @property
    def n_dof(self) -> int:
        """Length of zeta = [nu_body (6), qd_joints (n)]."""
        return 6 + self.n_joints

    @property
    def reach_m(self) -> float:
        """A length scale of the arm: the sum of |d| + |a| over the DH rows (m)."""
        return float(np.sum(np.abs(self.dh[:, 0]) + np.abs(self.dh[:, 2])))


#: Paper, table 3 (m).
L1_M, L2_M, L3_M, L4_M = 0.077, 0.147, 0.028, 0.075
R_BODY_ARM0 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def paper_arm_kinematics(mount_x_m: float = 0.32) -> ArmKinematics:
    """The paper's 4-DoF arm (tables 2-3) with the mount of docs/conventions.md.

    DH rows (d, theta_offset, a, alpha): (L1, 0, 0, -pi/2), (0, -pi/2, L2, 0),
    (0, +pi/2, -L3, +pi/2), (L4, 0, 0, 0). The base sits at the bow, r = [mount_x_m, 0, 0] m
    (0.32 m, half the 0.64 m hull of table 1), with z0 forward; R_link4_tool = R_body_arm0^T so
    that the tool frame is parallel to the body at q = 0.

    Joint limits +-(3.0, 1.6, 1.6, 3.0) rad are *our* choice (the paper gives none): the roll joints
    1 and 4 nearly turn a full circle, the pitch joints 2 and 3 stay short of +-pi/2 so that the
    links cannot fold back onto the hull.
    """
    dh = np.array(
        [
            [L1_M, 0.0, 0.0, -np.pi / 2],
            [0.0, -np.pi / 2, L2_M, 0.0],
            [0.0, np.pi / 2, -L3_M, np.pi / 2],
            [L4_M, 0.0, 0.0, 0.0],
        ]
    )
    lim = np.array([3.0, 1.6, 1.6, 3.0])
    return ArmKinematics(
        dh=dh,
        r_body_arm0_m=np.array([float(mount_x_m), 0.0, 0.0]),
        R_body_arm0=R_BODY_ARM0,
        R_link4_tool=R_BODY_ARM0.T,
        q_min_rad=-lim,
        q_max_rad=lim,
    )


def robot_description(preset: str) -> tuple[ArmKinematics, tuple[int, ...]]:
    """(arm kinematics, controlled vehicle DoFs) of a robot preset, as the controller knows it.

    ``paper-auv`` (section 4.1): the arm of tables 2-3 at 0.32 m, all six body DoFs actuated.
    ``tank`` (section 4.2): the same arm at the bow of a 0.53 m ROV (0.265 m ahead of CO),
    actuated in surge, sway, heave and yaw only (roll and pitch are passive), so that
    zeta = [u, v, w, r, qd_1..4] (n = 8). This is the controller's *kinematic* copy of the rig;
    it holds no masses or hydrodynamics.
    """
    if preset == "paper-auv":
        return paper_arm_kinematics(0.32), (0, 1, 2, 3, 4, 5)
    if preset == "tank":
        return paper_arm_kinematics(0.265), (0, 1, 2, 5)
    raise ValueError(f"unknown robot preset {preset!r} (paper-auv | tank)")


# ----------------------------------------------------------------------------------------------
# kernels (float64, no Python objects)


@nb.njit(cache=True, error_model="numpy")
def _fk_kernel(dh, r_b0, R_b0, R_nt, q):
    """Forward kinematics in body axes.

    Returns (p_body_tool (3,), R_body_tool (3, 3), z_axes (n, 3), origins (n, 3)) where row i of
    ``z_axes``/``origins`` is joint i's axis z_{i-1} and the origin of frame i-1, in body axes.
    """
    n = dh.shape[0]
    R = R_b0.copy()
    p = r_b0.copy()
    z_axes = np.empty((n, 3))
    origins = np.empty((n, 3))
    for i in range(n):
        for k in range(3):
            z_axes[i, k] = R[k, 2]
            origins[i, k] = p[k]
        d, th, a, al = dh[i, 0], q[i] + dh[i, 1], dh[i, 2], dh[i, 3]
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(al), np.sin(al)
        # A_i = Rz(th) Tz(d) Tx(a) Rx(al): rotation Rz Rx, translation [a ct, a st, d]
        A = np.empty((3, 3))
        A[0, 0] = ct
        A[0, 1] = -st * ca
        A[0, 2] = st * sa
        A[1, 0] = st
        A[1, 1] = ct * ca
        A[1, 2] = -ct * sa
        A[2, 0] = 0.0
        A[2, 1] = sa
        A[2, 2] = ca
        t0, t1, t2 = a * ct, a * st, d
        for k in range(3):
            p[k] += R[k, 0] * t0 + R[k, 1] * t1 + R[k, 2] * t2
        R = _matmul(R, A)
    return p, _matmul(R, R_nt), z_axes, origins


@nb.njit(cache=True, error_model="numpy")
def _jacobian_body_kernel(dh, r_b0, R_b0, R_nt, q):
    """Jacobian in body axes: [v_tool; omega_tool]_B = Jb [nu_body; qd], plus p/R of the tool."""
    n = dh.shape[0]
    p, R_bt, z_axes, origins = _fk_kernel(dh, r_b0, R_b0, R_nt, q)
    Jb = np.zeros((6, 6 + n))
    # vehicle columns: v_tool = v + omega x r = v - S(r) omega ; omega_tool = omega
    for k in range(3):
        Jb[k, k] = 1.0
        Jb[3 + k, 3 + k] = 1.0
    Jb[0, 4] = p[2]
    Jb[0, 5] = -p[1]
    Jb[1, 3] = -p[2]
    Jb[1, 5] = p[0]
    Jb[2, 3] = p[1]
    Jb[2, 4] = -p[0]
    # revolute joints: [z x (p - o); z]
    for i in range(n):
        zx, zy, zz = z_axes[i, 0], z_axes[i, 1], z_axes[i, 2]
        dx, dy, dz = p[0] - origins[i, 0], p[1] - origins[i, 1], p[2] - origins[i, 2]
        Jb[0, 6 + i] = zy * dz - zz * dy
        Jb[1, 6 + i] = zz * dx - zx * dz
        Jb[2, 6 + i] = zx * dy - zy * dx
        Jb[3, 6 + i] = zx
        Jb[4, 6 + i] = zy
        Jb[5, 6 + i] = zz
    return Jb, p, R_bt


@nb.njit(cache=True, error_model="numpy")
def _jacobian_kernel(dh, r_b0, R_b0, R_nt, R_wb, q):
    """World-axes Jacobian of eq. (1): [pdot_world_tool; omega_world_tool] = J [nu_body; qd].

    Returns (J (6, 6+n), p_body_tool (3,), R_body_tool (3, 3)). J = blockdiag(R_wb, R_wb) Jb, i.e.
    the vehicle columns are [[R, -R S(r_body_tool)], [0, R]] as in the paper's eq. (1).
    """
    Jb, p, R_bt = _jacobian_body_kernel(dh, r_b0, R_b0, R_nt, q)
    m = Jb.shape[1]
    J = np.empty((6, m))
    J[0:3, :] = _matmul(R_wb, Jb[0:3, :])
    J[3:6, :] = _matmul(R_wb, Jb[3:6, :])
    return J, p, R_bt


# ----------------------------------------------------------------------------------------------
# public API


def _q(kin: ArmKinematics, q_joints) -> np.ndarray:
    q = np.asarray(q_joints, dtype=np.float64)
    if q.shape != (kin.n_joints,):
        raise ValueError(f"q_joints: expected shape ({kin.n_joints},), got {q.shape}")
    return q


def tool_pose_body(kin: ArmKinematics, q_joints) -> tuple[np.ndarray, np.ndarray]:
    """(r_body_tool_m (3,), R_body_tool (3, 3)): the tool pose relative to CO, in body axes."""
    p, R, _, _ = _fk_kernel(kin.dh, kin.r_body_arm0_m, kin.R_body_arm0, kin.R_link4_tool, _q(kin, q_joints))
    return p, R


@nb.njit(cache=True)
def _tool_rotations_kernel(dh, r_b0, R_b0, R_nt, Q):
    """R_body_tool (n, 3, 3) of the joint angles Q (n, n_joints), row by row (``_fk_kernel``)."""
    out = np.empty((Q.shape[0], 3, 3))
    for k in range(Q.shape[0]):
        _, R, _, _ = _fk_kernel(dh, r_b0, R_b0, R_nt, Q[k].copy())
        out[k] = R
    return out


def tool_rotations_body(kin: ArmKinematics, q_joints) -> np.ndarray:
    """R_body_tool (n, 3, 3) for many joint vectors ``q_joints`` (n, n_joints)."""
    Q = np.ascontiguousarray(q_joints, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] != kin.n_joints:
        raise ValueError(f"q_joints: expected shape (n, {kin.n_joints}), got {Q.shape}")
    return _tool_rotations_kernel(kin.dh, kin.r_body_arm0_m, kin.R_body_arm0, kin.R_link4_tool, Q)


def tool_pose(kin: ArmKinematics, p_world_vehicle, R_world_body, q_joints) -> tuple[np.ndarray, np.ndarray]:
    """(p_world_tool_m (3,), R_world_tool (3, 3)) of the vehicle pose and the joint angles."""
    R_wb = np.asarray(R_world_body, dtype=np.float64)
    p_bt, R_bt = tool_pose_body(kin, q_joints)
    return np.asarray(p_world_vehicle, dtype=np.float64) + R_wb @ p_bt, R_wb @ R_bt


def jacobian(kin: ArmKinematics, R_world_body, q_joints) -> np.ndarray:
    """J (6, 6+n) of eq. (1): [pdot_world_tool; omega_world_tool] = J [nu_body; qd_joints].

    The vehicle columns are [[R, -R S(r_body_tool)], [0, R]] (nu_body is in body axes), the joint
    columns are R_world_body times the usual geometric columns [z_{i-1} x (p_tool - o_{i-1}); z_{i-1}].
    """
    J, _, _ = _jacobian_kernel(
        kin.dh, kin.r_body_arm0_m, kin.R_body_arm0, kin.R_link4_tool,
        np.ascontiguousarray(R_world_body, dtype=np.float64), _q(kin, q_joints),
    )
    return J
