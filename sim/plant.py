"""The plant as pure step functions: one control sample in, the next state out.

``plant_step(model, state, tau_cmd, ...)`` is what the offline loop and the bus node both call:
it allocates the commanded body wrench to the thrusters (weighted pseudo-inverse with
saturation redistribution), holds the thruster and joint commands and the current over the
control period (zero-order hold), and integrates the compiled derivative with RK4.
Also here: initial placement against the panel, true signals for the sensors, energy (for the
conservation tests) and the sim's own tool kinematics (the controller has its own).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from uvms.sim.current import CurrentParams, CurrentState, advance_current, current_world
from uvms.sim.dynamics import (
    PlantModel,
    bias_and_mass,
    body_poses,
    contact_state,
    quat_to_rot,
    workspace_size,
)
from uvms.sim.integrator import rk4_steps
from uvms.sim.sensors import LoadCellLayout, NoiseParams, SensorState, TrueSignals
from uvms.sim.thrusters import allocate


@dataclass(frozen=True, eq=False)
class PlantState:
    """The plant at one instant (equality is identity: it holds arrays).

    Attributes:
        t_s: simulated time, s.
        x: the continuous state (see ``sim.dynamics``).
        u_thr_cmd_N: thruster commands held since the last control sample, N.
        tau_joint_cmd_Nm: joint torque commands held since the last sample, N m.
        current: the current process state.
        contact: [f_N, tool force world (3), tool position world (3)] at ``x``.
    """

    t_s: float
    x: np.ndarray
    u_thr_cmd_N: np.ndarray
    tau_joint_cmd_Nm: np.ndarray
    current: CurrentState
    contact: np.ndarray


def state_views(model: PlantModel, x: np.ndarray):
    """Named slices of a state vector: p, quat, q_joints, nu_body, qd_joints, u_thrust."""
    n = model.n_joints
    return (x[0:3], x[3:7], x[7:7 + n], x[7 + n:13 + n], x[13 + n:13 + 2 * n],
            x[13 + 2 * n:])


def rpy_to_quat(rpy) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) to a unit quaternion [w, x, y, z] (Fossen eq. 2.18)."""
    phi, theta, psi = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def quat_to_rpy(q) -> np.ndarray:
    """Unit quaternion [w, x, y, z] to ZYX Euler angles (the edges only: telemetry, plots)."""
    R = np.empty((3, 3))
    quat_to_rot(np.asarray(q, dtype=float), R)
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1.0, 1.0)),
                     np.arctan2(R[1, 0], R[0, 0])])


def _kin_args(model: PlantModel):
    return model.dh, model.r_body_arm0_m, model.R_body_arm0, model.joint_S


def body_frames(model: PlantModel, x: np.ndarray):
    """World rotations (nb,3,3), world origins (nb,3) and own-frame twists (nb,6) of all bodies."""
    nb = 1 + model.n_joints
    Rw = np.zeros((nb, 3, 3))
    pw = np.zeros((nb, 3))
    v = np.zeros((nb, 6))
    body_poses(x, *_kin_args(model), Rw, pw, v)
    return Rw, pw, v


def tool_pose(model: PlantModel, x: np.ndarray):
    """(p_world_tool (3,), R_world_tool (3,3)): the tool frame {E} (docs/conventions.md)."""
    Rw, pw, _ = body_frames(model, x)
    return pw[-1].copy(), Rw[-1] @ model.R_link_tool


def tool_twist(model: PlantModel, x: np.ndarray) -> np.ndarray:
    """[pdot_world_tool; omega_world_tool] of a state (the paper's xdot, eq. 1)."""
    Rw, _, v = body_frames(model, x)
    return np.concatenate([Rw[-1] @ v[-1, :3], Rw[-1] @ v[-1, 3:]])


def jacobian(model: PlantModel, x: np.ndarray) -> np.ndarray:
    """The plant-side geometric Jacobian J(q) of eq. 1 (6 x (6 + n)), column by column from the
    velocity recursion: the sim's own, independent of the controller's."""
    n = model.n_joints
    J = np.zeros((6, 6 + n))
    base = x.copy()
    for k in range(6 + n):
        xk = base.copy()
        xk[7 + n:13 + 2 * n] = 0.0
        xk[7 + n + k] = 1.0
        J[:, k] = tool_twist(model, xk)
    return J


def mass_and_bias(model: PlantModel, x: np.ndarray, v_current_world=None, a_current_world=None):
    """(M (n_dof, n_dof), h (n_dof,), contact (7,)) with M zeta_dot + h = tau."""
    vc = np.zeros(3) if v_current_world is None else np.asarray(v_current_world, float)
    ac = np.zeros(3) if a_current_world is None else np.asarray(a_current_world, float)
    nd = model.n_dof
    M = np.zeros((nd, nd))
    h = np.zeros(nd)
    c = np.zeros(7)
    bias_and_mass(0.0, x, vc, ac, model.I_total, model.I_added, model.mass_kg, model.volume_m3,
                  model.r_cg_m, model.r_cb_m, model.hull_damping, model.dh, model.r_body_arm0_m,
                  model.R_body_arm0, model.joint_S, model.link_geom, model.link_drag,
                  model.joint_armature, model.scalars, M, h, c,
                  np.zeros(workspace_size(model.n_joints)))
    return M, h, c


def energy(model: PlantModel, x: np.ndarray) -> tuple[float, float]:
    """(kinetic, potential) energy, J. Kinetic: 1/2 zeta^T M(q) zeta (rigid body, added mass and
    armature); potential of weight and buoyancy (world z down): sum -m g z_G + rho V g z_B."""
    n = model.n_joints
    M, _, _ = mass_and_bias(model, x)
    zeta = x[7 + n:13 + 2 * n]
    T = 0.5 * float(zeta @ M @ zeta)
    Rw, pw, _ = body_frames(model, x)
    rho, g = model.scalars[0], model.scalars[1]
    U = 0.0
    for i in range(1 + n):
        zg = pw[i, 2] + Rw[i, 2] @ model.r_cg_m[i]
        zb = pw[i, 2] + Rw[i, 2] @ model.r_cb_m[i]
        U += -model.mass_kg[i] * g * zg + rho * model.volume_m3[i] * g * zb
    if model.scalars[2] > 0:
        # the panel's stored elastic energy: integral of k chi^n = k chi^(n+1) / (n+1)
        p_tool, _ = tool_pose(model, x)
        chi = p_tool[0] - model.scalars[6]
        if chi > 0:
            k, ne = model.scalars[2], model.scalars[3]
            U += k * chi ** (ne + 1) / (ne + 1)
    return T, U


def initial_state(model: PlantModel, p_world_tool_m, vehicle_rpy_rad, joints_rad,
                  current: CurrentState, t_s: float = 0.0) -> PlantState:
    """The UVMS at rest with its tool at ``p_world_tool_m``: solve for the vehicle position."""
    n = model.n_joints
    x = np.zeros(model.n_state)
    x[3:7] = rpy_to_quat(vehicle_rpy_rad)
    x[7:7 + n] = joints_rad
    p0, _ = tool_pose(model, x)  # tool with the vehicle at the origin
    x[0:3] = np.asarray(p_world_tool_m, float) - p0
    c = np.zeros(7)
    contact_state(x, *_kin_args(model), model.scalars, c)
    return PlantState(t_s=t_s, x=x, u_thr_cmd_N=np.zeros(model.n_thrusters),
                      tau_joint_cmd_Nm=np.zeros(n), current=current, contact=c)


def depth_for_force(f_N: float, stiffness: float, exponent: float) -> float:
    """Panel deformation chi that gives a static normal force f (inverse of eq. 4's law)."""
    return (f_N / stiffness) ** (1.0 / exponent)


@dataclass(frozen=True)
class StepConfig:
    """How one control sample is integrated."""

    physics_step_s: float = 1e-3
    substeps: int = 1  #: physics steps per control period
    thruster_weights: np.ndarray | None = None  #: allocation weights (None: all 1)


_ALLOC_CACHE: dict[int, tuple] = {}  # per model: unit weights, actuated mask (hot path)


def allocate_thrusters(model: PlantModel, tau_body, weights=None) -> np.ndarray:
    """Thruster commands for a body wrench demand (weighted pseudo-inverse + redistribution)."""
    cached = _ALLOC_CACHE.get(id(model))
    if cached is None or cached[2] is not model:
        cached = (np.ones(model.n_thrusters),
                  np.ascontiguousarray(model.params.thrusters.actuated_dofs, dtype=float), model)
        _ALLOC_CACHE[id(model)] = cached
    w = cached[0] if weights is None else np.asarray(weights, float)
    return allocate(tau_body, model.B_thr, w, model.thr_min_N, model.thr_max_N, cached[1])


def plant_step(model: PlantModel, state: PlantState, tau_cmd, cfg: StepConfig,
               current_params: CurrentParams, rng: np.random.Generator) -> PlantState:
    """Advance one control period under the generalised command ``tau_cmd`` (6 + n).

    A non-finite command is treated as zero effort (never NaN to an actuator); the caller that
    produced it is responsible for reporting it.
    """
    n = model.n_joints
    tau = np.array(tau_cmd, dtype=float)  # a private copy, C-contiguous
    if tau.shape != (6 + n,) or not np.isfinite(tau.sum()):
        tau = np.zeros(6 + n)
    u_cmd = allocate_thrusters(model, tau[:6], cfg.thruster_weights)
    tau_j = tau[6:]
    vc, ac = current_world(state.t_s, current_params, state.current)
    c = np.zeros(7)
    x = rk4_steps(state.t_s, state.x, cfg.physics_step_s, cfg.substeps, u_cmd, tau_j, vc, ac,
                  *model.arrays(), c)
    dt = cfg.physics_step_s * cfg.substeps
    cur = advance_current(current_params, state.current, dt, rng)
    return PlantState(t_s=state.t_s + dt, x=x, u_thr_cmd_N=u_cmd, tau_joint_cmd_Nm=tau_j,
                      current=cur, contact=c)


def true_signals(model: PlantModel, state: PlantState) -> TrueSignals:
    """What ideal sensors would read (the input of ``sim.sensors.measure``)."""
    p, q, qj, nu, qd, _ = state_views(model, state.x)
    c = state.contact
    return TrueSignals(t_s=state.t_s, p_world_vehicle_m=p.copy(), q_world_vehicle=q.copy(),
                       nu_body=nu.copy(), q_joints_rad=qj.copy(), qd_joints_radps=qd.copy(),
                       f_contact_N=float(c[0]), contact_yz_m=c[5:7].copy(),
                       f_tool_N=c[1:4].copy())


def with_contact(model: PlantModel, state: PlantState) -> PlantState:
    """Recompute the contact outputs after editing ``state.x`` by hand (tests)."""
    c = np.zeros(7)
    contact_state(state.x, *_kin_args(model), model.scalars, c)
    return replace(state, contact=c)


@dataclass(frozen=True)
class PlantSetup:
    """Everything needed to step the plant and sample its sensors for one scenario (built by the
    composition root, ``uvms.compose.plant_from_scenario``; used by the offline loop and the
    plant node alike)."""

    model: PlantModel
    state0: PlantState
    step: StepConfig
    current: CurrentParams
    noise: NoiseParams
    sensor_kind: str
    loadcells: LoadCellLayout
    sensor_state0: SensorState
    control_period_s: float
