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
from numba import njit

from uvms.core.memo import IdentityMemo
from uvms.core.rotations import rpy_to_quat
from uvms.sim.current import (
    CurrentParams,
    CurrentState,
    advance_current,
    current_vector,
    current_world,
    current_world_kernel,
)
from uvms.sim.dynamics import (
    S_EXP,
    S_G,
    S_K,
    S_PANEL_X,
    S_RHO,
    PlantModel,
    bias_and_mass,
    body_poses,
    contact_state,
    derivative,
    workspace_size,
)
from uvms.sim.faults import NO_FAULTS, FaultPlan, jam_joints, jammed_joints, joint_torques, thrust_commands, thrust_state
from uvms.sim.integrator import rk4_steps
from uvms.sim.sensors import LoadCellLayout, NoiseParams, SensorState, TrueSignals
from uvms.sim.thrusters import allocate


@dataclass(frozen=True, eq=False)
class PlantState:
    """The plant at one instant (equality is identity: it holds arrays).

    Attributes:
        t_s: simulated time, s.
        x: the continuous state (laid out by ``model.layout``, ``sim.state.StateLayout``).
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


def body_frames(model: PlantModel, x: np.ndarray):
    """World rotations (nb,3,3), world origins (nb,3) and own-frame twists (nb,6) of all bodies."""
    nb = 1 + model.n_joints
    Rw = np.zeros((nb, 3, 3))
    pw = np.zeros((nb, 3))
    v = np.zeros((nb, 6))
    body_poses(x, model.kernel, Rw, pw, v)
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
    i_zeta = model.layout.zeta
    J = np.zeros((6, 6 + n))
    base = x.copy()
    for k in range(6 + n):
        xk = base.copy()
        zeta = xk[i_zeta]
        zeta[:] = 0.0
        zeta[k] = 1.0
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
    bias_and_mass(0.0, x, vc, ac, model.kernel, M, h, c, np.zeros(workspace_size(model.n_joints)))
    return M, h, c


def energy(model: PlantModel, x: np.ndarray) -> tuple[float, float]:
    """(kinetic, potential) energy, J. Kinetic: 1/2 zeta^T M(q) zeta (rigid body, added mass and
    armature); potential of weight and buoyancy (world z down): sum -m g z_G + rho V g z_B."""
    n = model.n_joints
    M, _, _ = mass_and_bias(model, x)
    zeta = x[model.layout.zeta]
    T = 0.5 * float(zeta @ M @ zeta)
    Rw, pw, _ = body_frames(model, x)
    rho, g = model.scalars[S_RHO], model.scalars[S_G]
    U = 0.0
    for i in range(1 + n):
        zg = pw[i, 2] + Rw[i, 2] @ model.r_cg_m[i]
        zb = pw[i, 2] + Rw[i, 2] @ model.r_cb_m[i]
        U += -model.mass_kg[i] * g * zg + rho * model.volume_m3[i] * g * zb
    if model.scalars[S_K] > 0:
        # the panel's stored elastic energy: integral of k chi^n = k chi^(n+1) / (n+1)
        p_tool, _ = tool_pose(model, x)
        chi = p_tool[0] - model.scalars[S_PANEL_X]
        if chi > 0:
            k, ne = model.scalars[S_K], model.scalars[S_EXP]
            U += k * chi ** (ne + 1) / (ne + 1)
    return T, U


def initial_state(model: PlantModel, p_world_tool_m, vehicle_rpy_rad, joints_rad,
                  current: CurrentState, t_s: float = 0.0) -> PlantState:
    """The UVMS at rest with its tool at ``p_world_tool_m``: solve for the vehicle position."""
    n = model.n_joints
    L = model.layout
    x = np.zeros(L.size)
    x[L.q] = rpy_to_quat(vehicle_rpy_rad)
    x[L.qj] = joints_rad
    p0, _ = tool_pose(model, x)  # tool with the vehicle at the origin
    x[L.p] = np.asarray(p_world_tool_m, float) - p0
    c = np.zeros(7)
    contact_state(x, model.kernel, c)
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
    #: the injected faults (sim/faults.py): thrusters and joints act here, the sensors' in
    #: ``sim.sensors.measure`` / ``sim.faults.fault_samples``
    faults: FaultPlan = NO_FAULTS


_ALLOC_INPUTS = IdentityMemo()  # per model: unit weights, actuated mask (hot path)


def _allocation_inputs(model: PlantModel, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """(weights (N,), actuated mask (6,)) for ``allocate``: unit weights unless given."""
    ones, actuated = _ALLOC_INPUTS(model, lambda m: (np.ones(m.n_thrusters), np.ascontiguousarray(
        m.params.thrusters.actuated_dofs, dtype=float)))
    return (ones if weights is None else np.ascontiguousarray(weights, dtype=float)), actuated


def allocate_thrusters(model: PlantModel, tau_body, weights=None) -> np.ndarray:
    """Thruster commands for a body wrench demand (weighted pseudo-inverse + redistribution)."""
    w, actuated = _allocation_inputs(model, weights)
    return allocate(tau_body, model.B_thr, w, model.thr_min_N, model.thr_max_N, actuated)


@njit(cache=True)
def plant_step_kernel(t_s, x, tau_cmd, physics_step_s, substeps, B_thr, weights, thr_min, thr_max, actuated, m,
                      cv, v_current):
    """One control period without actuator faults (``plant_step``, whose doc has the model) on
    arrays: (t_s + dt, x, u_thr_cmd (N,), tau_joint_cmd (n,), contact (7,)). ``cv``: the current's
    parameters (sim/current.py ``current_vector``), held over the period at ``v_current``; the
    caller advances a Gauss-Markov current afterwards (``advance_current``: the random stream stays
    out of this call, a numpy Generator costs ~7 us to hand to numba)."""
    n = tau_cmd.shape[0] - 6
    tau = tau_cmd.copy()
    total = 0.0
    for i in range(tau.shape[0]):
        total += tau[i]
    if not np.isfinite(total):
        tau = np.zeros(6 + n)
    u_cmd = allocate(tau[:6].copy(), B_thr, weights, thr_min, thr_max, actuated)
    tau_j = tau[6:].copy()
    vc, ac = current_world_kernel(cv, t_s, v_current)
    c = np.zeros(7)
    x_new = rk4_steps(t_s, x, physics_step_s, substeps, u_cmd, tau_j, vc, ac, m, c)
    return t_s + physics_step_s * substeps, x_new, u_cmd, tau_j, c


def plant_step(model: PlantModel, state: PlantState, tau_cmd, cfg: StepConfig,
               current_params: CurrentParams, rng: np.random.Generator) -> PlantState:
    """Advance one control period under the generalised command ``tau_cmd`` (6 + n).

    A non-finite command, or one of the wrong length, is treated as zero effort (never NaN or
    garbage to an actuator); the caller that produced it is responsible for reporting it (the
    plant node drops such a command as a bad message before it gets here, sim/node.py). The faults of ``cfg.faults`` active at
    ``state.t_s`` change what the actuators do (sim/faults.py): the allocator does not know
    them, as on a real vehicle; a jammed joint is held at its angle after every physics step.
    Without actuator faults the period is one call of :func:`plant_step_kernel`.
    """
    n = model.n_joints
    tau = np.array(tau_cmd, dtype=float)  # a private copy, C-contiguous
    if tau.shape != (6 + n,) or not np.isfinite(tau.sum()):
        tau = np.zeros(6 + n)
    plan = cfg.faults
    if not plan.actuators:
        w, actuated = _allocation_inputs(model, cfg.thruster_weights)
        v0 = state.current.v_world_mps
        t, x, u_cmd, tau_j, c = plant_step_kernel(
            state.t_s, state.x, tau, cfg.physics_step_s, cfg.substeps, model.B_thr, w, model.thr_min_N,
            model.thr_max_N, actuated, model.kernel, current_vector(current_params),
            np.ascontiguousarray(v0, dtype=np.float64))
        cur = advance_current(current_params, state.current, cfg.physics_step_s * cfg.substeps, rng)
        return PlantState(t_s=t, x=x, u_thr_cmd_N=u_cmd, tau_joint_cmd_Nm=tau_j, current=cur, contact=c)
    u_cmd = allocate_thrusters(model, tau[:6], cfg.thruster_weights)
    tau_j = tau[6:]
    vc, ac = current_world(state.t_s, current_params, state.current)
    c = np.zeros(7)
    x = _step_with_faults(model, state, plan, cfg, u_cmd, tau_j, vc, ac, c)
    dt = cfg.physics_step_s * cfg.substeps
    cur = advance_current(current_params, state.current, dt, rng)
    return PlantState(t_s=state.t_s + dt, x=x, u_thr_cmd_N=u_cmd, tau_joint_cmd_Nm=tau_j,
                      current=cur, contact=c)


def _step_with_faults(model: PlantModel, state: PlantState, plan: FaultPlan, cfg: StepConfig,
                      u_cmd, tau_j, vc, ac, c) -> np.ndarray:
    """RK4 over the control period with the thruster and joint faults, physics step by physics
    step (a fault's own state, the jam's angle or the friction's rate, changes at that rate)."""
    L = model.layout
    h = cfg.physics_step_s
    t = state.t_s
    x = state.x
    u_applied = thrust_commands(plan, t, u_cmd, model.thr_min_N, model.thr_max_N)
    friction = any(f.kind == "joint-friction" and f.on(t) for f in plan.joints)
    for i in range(cfg.substeps):
        t_i = t + i * h
        if i:
            u_applied = thrust_commands(plan, t_i, u_cmd, model.thr_min_N, model.thr_max_N)
        u_now = thrust_state(plan, t_i, x[L.thr])
        if u_now is not None:
            x = x.copy()
            x[L.thr] = u_now
        jammed = jammed_joints(plan, t_i)
        tau_i = tau_j
        if jammed:
            tau_i = np.array(tau_j, dtype=float)
            tau_i[list(jammed)] = 0.0  # the lock takes a jammed joint's motor torque
        if friction:  # the joints' accelerations without friction, for its stick-slip cap
            M, _, _ = mass_and_bias(model, x, vc, ac)
            xdot = np.zeros_like(x)
            derivative(t_i, x, u_applied, tau_i, vc, ac, model.kernel, xdot, np.zeros(7),
                       np.zeros(workspace_size(model.n_joints)))
            tau_i = joint_torques(plan, t_i, tau_j, x[L.qjd], xdot[L.qjd], np.diag(np.linalg.inv(M))[6:], h)
        x_next = rk4_steps(t_i, x, h, 1, u_applied, tau_i, vc, ac, model.kernel, c)
        if jammed:
            jam_joints(jammed, x, x_next, L.i_qj, L.i_qjd)
            contact_state(x_next, model.kernel, c)
        x = x_next
    return x


def true_signals(model: PlantModel, state: PlantState) -> TrueSignals:
    """What ideal sensors would read (the input of ``sim.sensors.measure``)."""
    L, x = model.layout, state.x
    c = state.contact
    return TrueSignals(t_s=state.t_s, p_world_vehicle_m=x[L.p].copy(),
                       q_world_vehicle=x[L.q].copy(), nu_body=x[L.nu].copy(),
                       q_joints_rad=x[L.qj].copy(), qd_joints_radps=x[L.qjd].copy(),
                       f_contact_N=float(c[0]), contact_yz_m=c[5:7].copy(),
                       f_tool_N=c[1:4].copy())


def with_contact(model: PlantModel, state: PlantState) -> PlantState:
    """Recompute the contact outputs after editing ``state.x`` by hand (tests)."""
    c = np.zeros(7)
    contact_state(state.x, model.kernel, c)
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
