"""End to end on a toy plant (a diagonal-inertia floating base, no uvms.sim): the hardened law
holds its envelopes from a feasible start, and the force converges."""

import numpy as np

from uvms.controller.design import contact_stiffness_bound, default_inertia_lower, design_gains, task_shares
from uvms.controller.kinematics import jacobian, paper_arm_kinematics, quat_to_rot, rot_to_quat, tool_pose
from uvms.controller.ppc import ControllerInput, PPCParams, ppc_init, ppc_step
from uvms.controller.references import Reference

from _ctrl_helpers import expm_so3

KIN = paper_arm_kinematics()
Q0 = np.array([0.0, 0.5, -0.5, 0.0])
TAU_MAX = np.array([40.0, 40, 60, 5, 5, 5, 4, 6, 4, 2])
K_PANEL = 300.0  # f = k chi^2 (the paper's panel)


def _plant_step(x, tau, dt, m, d):
    """x = (p, R, q, zeta). M zeta_dot = tau - D zeta - J^T [f n_s; 0], semi-implicit Euler."""
    p, R, q, z = x
    J = jacobian(KIN, R, q)
    p_t, _ = tool_pose(KIN, p, R, q)
    chi = p_t[0]
    f = K_PANEL * chi**2 if chi > 0 else 0.0
    z = z + dt * (tau - d * z - f * J[0]) / m
    p = p + dt * R @ z[:3]
    R = R @ expm_so3(dt * z[3:6])
    q = q + dt * z[6:]
    return (p, R, q, z), f


def test_hardened_law_holds_its_envelopes_on_a_toy_plant():
    dt = 1e-3
    m_lower = default_inertia_lower("paper-auv")
    m_true = 1.5 * m_lower  # the bound is a lower bound
    damping = np.array([5, 5, 5, 0.5, 0.5, 0.5, 0.02, 0.02, 0.02, 0.02])
    Ml = np.array([3.9, 0.2, 0.2, 0.3, 0.3, 0.3])
    Mu = np.array([1.0, 0.2, 0.2, 0.3, 0.3, 0.3])
    ri = np.array([0.4, 0.03, 0.03, 0.07, 0.07, 0.07])
    dphi = contact_stiffness_bound(K_PANEL, 2.0, 5.0)
    g = design_gains(Ml, Mu, ri, dt, dphi, inertia_lower=m_lower, load_bound=np.full(10, 0.5),
                     pose_filter_hz=0.0, task_shares=task_shares(KIN, Q0))
    P = PPCParams(kin=KIN, tau_max=TAU_MAX, mode="hardened", M_lower=Ml, M_upper=Mu, rho_inf=ri, k=g.k,
                  K_zeta=g.K_zeta, rho_zeta0=np.maximum(1.0, g.rho_zeta_inf), rho_zeta_inf=g.rho_zeta_inf,
                  force_filter_hz=0.0, velocity_filter_hz=0.0, pose_filter_hz=0.0, breach_action="hold")
    # start in contact at 3 N (xi_f = -1), the tool 2 cm off the path, a small tilt
    R = expm_so3([0.01, -0.02, 0.02])
    p_t0, _ = tool_pose(KIN, np.zeros(3), R, Q0)
    chi0 = np.sqrt(3.0 / K_PANEL)
    p = np.array([chi0, 0.0, 0.0]) - p_t0
    x = (p, R, Q0.copy(), np.zeros(10))
    ref = Reference(0.0, 4.0, 0.0, np.array([0.02, p_t0[2] - 0.01 + p[2]]), np.zeros(2), np.eye(3), np.zeros(3))
    f = 3.0
    state = None
    worst = 0.0
    for k in range(3000):
        p, R, q, z = x
        inp = ControllerInput(k * dt, p, rot_to_quat(R), z[:6], q, z[6:], f)
        if state is None:
            state = ppc_init(P, inp, ref)
        tau, tel, state = ppc_step(P, state, inp, ref)
        assert not tel.breach, (k, tel.breach_channel, tel.breach_value)
        worst = max(worst, np.max(np.abs(tel.xi_zeta)))
        x, f = _plant_step(x, tau, dt, m_true, damping)
    assert abs(f - 4.0) < 0.2
    assert np.all(np.abs(tel.e[1:3]) < 0.01)
    assert worst < 1.0


def _toy_run(step_fn, init_fn, params, steps=3000, f0=3.0):
    dt = 1e-3
    m_true = 1.5 * default_inertia_lower("paper-auv")
    damping = np.array([5, 5, 5, 0.5, 0.5, 0.5, 0.02, 0.02, 0.02, 0.02])
    R = expm_so3([0.01, -0.02, 0.02])
    p_t0, _ = tool_pose(KIN, np.zeros(3), R, Q0)
    p = np.array([np.sqrt(f0 / K_PANEL), 0.0, 0.0]) - p_t0
    x = (p, R, Q0.copy(), np.zeros(10))
    ref = Reference(0.0, 4.0, 0.0, np.array([0.02, p_t0[2] - 0.01 + p[2]]), np.zeros(2), np.eye(3), np.zeros(3))
    f, state, taus = f0, None, []
    for k in range(steps):
        p, R, q, z = x
        inp = ControllerInput(k * dt, p, rot_to_quat(R), z[:6], q, z[6:], f)
        if state is None:
            state = init_fn(params, inp, ref)
        tau, tel, state = step_fn(params, state, inp, ref)
        taus.append(tau)
        x, f = _plant_step(x, tau, dt, m_true, damping)
    return f, tel, np.array(taus)


def test_baselines_converge_on_the_toy_plant_within_limits():
    from uvms.controller.baselines import baseline_init, baseline_params_from_ppc, baseline_step

    dt = 1e-3
    m_lower = default_inertia_lower("paper-auv")
    Ml = np.array([3.9, 0.2, 0.2, 0.3, 0.3, 0.3])
    Mu = np.array([1.0, 0.2, 0.2, 0.3, 0.3, 0.3])
    ri = np.array([0.4, 0.03, 0.03, 0.07, 0.07, 0.07])
    dphi = contact_stiffness_bound(K_PANEL, 2.0, 5.0)
    g = design_gains(Ml, Mu, ri, dt, dphi, inertia_lower=m_lower, load_bound=np.full(10, 0.5),
                     task_shares=task_shares(KIN, Q0))
    P = PPCParams(kin=KIN, tau_max=TAU_MAX, M_lower=Ml, M_upper=Mu, rho_inf=ri, k=g.k, K_zeta=g.K_zeta,
                  rho_zeta0=1.0, rho_zeta_inf=g.rho_zeta_inf, force_filter_hz=0.0, velocity_filter_hz=0.0,
                  pose_filter_hz=0.0)
    for kind in ("pi", "impedance"):
        B = baseline_params_from_ppc(P, kind, dphi)
        f, tel, taus = _toy_run(baseline_step, baseline_init, B)
        assert abs(f - 4.0) < 0.2, (kind, f)
        assert np.all(np.abs(tel.e[1:3]) < 0.01), (kind, tel.e)
        assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= TAU_MAX + 1e-12)
        assert tel.mode == "tracking"
