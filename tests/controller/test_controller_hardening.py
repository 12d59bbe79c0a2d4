"""The hardened mode's additions to the paper's law (docs/method.md, section 4): level-II integral
action, the null-space posture task with its own projector, the arm's compensation of the vehicle's
velocity error, the envelope-scheduled force filter and the force-rate feed-forward. Each is checked
against a numpy re-implementation and for the behaviour it exists for."""

from __future__ import annotations

import numpy as np
import pytest

from uvms.controller.design import (
    DESIGN_POSTURE_RAD,
    contact_stiffness_bound,
    default_inertia_lower,
    ppc_params_from_settings,
)
from uvms.controller.kinematics import jacobian, paper_arm_kinematics, quat_to_rot, rot_to_quat, tool_pose
from uvms.controller.performance import rho as rho_fn
from uvms.controller.performance import rho_zeta as rho_zeta_fn
from uvms.controller.ppc import ControllerInput, PPCParams, ppc_init, ppc_step
from uvms.controller.references import Reference
from uvms.controller.transforms import L_matrix, R_corrected, R_zeta, epsilon, epsilon_zeta, orientation_error

from _ctrl_helpers import expm_so3

KIN = paper_arm_kinematics()
TAU_MAX = np.array([40.0, 40, 60, 5, 5, 5, 4, 6, 4, 2])
QD = np.array(DESIGN_POSTURE_RAD)
N_V = 6


def make_input(t=0.0, p=(0.0, 0.0, 0.0), R=np.eye(3), nu=np.zeros(6), q=QD, qd=np.zeros(4), f=4.0):
    return ControllerInput(float(t), np.asarray(p, float), rot_to_quat(R), np.asarray(nu, float),
                           np.asarray(q, float), np.asarray(qd, float), float(f))


def ref_at_tool(inp, f_d=4.0, dy=0.0, dz=0.0, R_d=None, pdot=(0.0, 0.0), fdot=0.0, w_d=(0.0, 0.0, 0.0)):
    p_t, R_t = tool_pose(KIN, inp.p_world_vehicle_m, quat_to_rot(inp.q_world_vehicle), inp.q_joints_rad)
    return Reference(inp.t_s, f_d, fdot, np.array([p_t[1] + dy, p_t[2] + dz]), np.asarray(pdot, float),
                     R_t if R_d is None else R_d, np.asarray(w_d, float))


def hardened(**kw):
    base = dict(kin=KIN, tau_max=TAU_MAX, mode="hardened", k=0.01, K_zeta=0.05, rho_zeta0=50.0, rho_zeta_inf=20.0,
                force_filter_hz=0.0, velocity_filter_hz=0.0, pose_filter_hz=0.0, auto_rho_zeta0=False)
    base.update(kw)
    return PPCParams(**base)


def _pinv(J, w):
    Wi = np.diag(1.0 / w)
    return Wi @ J.T @ np.linalg.inv(J @ Wi @ J.T)


def reference_step(P: PPCParams, inp: ControllerInput, ref: Reference, q_nom, d_hat, t0=0.0):
    """The hardened law with every extra, written out with numpy (no filters)."""
    R_wb = quat_to_rot(inp.q_world_vehicle)
    q = inp.q_joints_rad
    J = jacobian(KIN, R_wb, q)
    p_t, R_e = tool_pose(KIN, inp.p_world_vehicle_m, R_wb, q)
    e = np.concatenate([[inp.f_meas_N - ref.f_d_N], p_t[1:] - ref.p_d_m, orientation_error(R_e, ref.R_world_desired)])
    t = inp.t_s - t0
    rho = rho_fn(t, P.M_lower, P.M_upper, P.rho_inf, P.decay)
    xi = e / rho
    rmin = P.rho_inf / np.maximum(P.M_lower, P.M_upper)
    g = P.k * (rho / rmin) / rmin  # constant-pole schedule (p = 1)
    if P.force_filter_schedule > 0 and P.force_base_lag_s > 0:
        fc = min(P.force_filter_hz * (rho[0] / rmin[0]) ** P.force_filter_schedule, P.force_filter_max_hz)
        lag = lambda fc_: 1.0 / (2 * np.pi * fc_)  # noqa: E731
        g[0] *= (P.force_base_lag_s + lag(P.force_filter_hz)) / (P.force_base_lag_s + lag(fc))
    v = -g * R_corrected(xi, P.M_lower, P.M_upper) * epsilon(xi, P.M_lower, P.M_upper)
    L = L_matrix(R_e, ref.R_world_desired)
    xr = v.copy()
    xr[0] += P.force_rate_feedforward_mpN * ref.fdot_d_Nps
    xr[1:3] += ref.pdot_d_mps
    xr[3:] = np.linalg.solve(L.T, v[3:] + L @ ref.omega_d_radps)
    mid = 0.5 * (KIN.q_min_rad + KIN.q_max_rad)
    half = 0.5 * (KIN.q_max_rad - KIN.q_min_rad)
    z0 = np.zeros(P.n)
    z0[N_V:] = -P.joint_limit_gain * (q - mid) / half**2
    z0[3] = -P.level_gain * np.arctan2(R_wb[2, 1], R_wb[2, 2])
    z0[4] = -P.level_gain * -np.arcsin(R_wb[2, 0])
    Jp = _pinv(J, P.pinv_weights)
    zr = Jp @ xr + (np.eye(P.n) - Jp @ J) @ z0
    zp = np.zeros(P.n)
    zp[N_V:] = -P.posture_gain * (q - q_nom)
    Jp2 = _pinv(J, P.posture_weights)
    zr = zr + (np.eye(P.n) - Jp2 @ J) @ zp
    zeta = np.concatenate([inp.nu_body, inp.qd_joints_radps])
    if P.vehicle_compensation > 0:
        rv = J[:, :N_V] @ (zeta[:N_V] - zr[:N_V])
        Ja, W = J[:, N_V:], P.compensation_row_weights
        zr[N_V:] -= P.vehicle_compensation * np.linalg.solve(Ja.T @ (W[:, None] * Ja) + 1e-9 * np.eye(4), Ja.T @ (W * rv))
    rz = rho_zeta_fn(t, P.rho_zeta0, P.rho_zeta_inf, P.decay_zeta)
    ez = zeta - zr
    xz = ez / rz
    gz = P.K_zeta * (rz / P.rho_zeta_inf) / P.rho_zeta_inf
    tau = -gz * R_zeta(xz) * epsilon_zeta(xz) + inp.f_meas_N * J[0] + d_hat
    d_next = np.clip(d_hat - P.dt_s * P.integral_gain * ez, -P.integral_limit, P.integral_limit)
    return np.clip(tau, -P.tau_max, P.tau_max), zr, d_next


@pytest.mark.parametrize("seed", range(5))
def test_kernel_agrees_with_a_numpy_implementation_of_every_extra(seed):
    rng = np.random.default_rng(seed)
    P = hardened(joint_limit_gain=0.3, level_gain=0.4, posture_gain=0.7, posture_target=QD + [0.1, -0.1, 0.05, 0.0],
                 vehicle_compensation=1.0, integral_gain=rng.uniform(0.5, 5.0, 10), force_filter_hz=3.0,
                 force_filter_schedule=2.0, force_base_lag_s=0.02, force_rate_feedforward_mpN=0.013)
    R_wb = expm_so3(rng.normal(size=3) * 0.1)
    inp = make_input(t=0.0, p=rng.normal(size=3), R=R_wb, nu=rng.normal(size=6) * 0.05,
                     q=QD + rng.normal(size=4) * 0.2, qd=rng.normal(size=4) * 0.1, f=rng.uniform(3.5, 4.5))
    ref = ref_at_tool(inp, dy=rng.normal() * 0.03, dz=rng.normal() * 0.03,
                      R_d=expm_so3(rng.normal(size=3) * 0.05) @ tool_pose(KIN, inp.p_world_vehicle_m, R_wb, inp.q_joints_rad)[1],
                      pdot=rng.normal(size=2) * 0.01, fdot=rng.normal(), w_d=rng.normal(size=3) * 0.01)
    s0 = ppc_init(P, inp, ref)
    np.testing.assert_array_equal(s0.load_estimate, 0.0)
    np.testing.assert_allclose(s0.q_nominal, P.posture_target)
    inp2 = make_input(t=0.3, p=inp.p_world_vehicle_m, R=R_wb, nu=inp.nu_body, q=inp.q_joints_rad,
                      qd=inp.qd_joints_radps, f=inp.f_meas_N)
    tau, tel, s1 = ppc_step(P, s0, inp2, ref)
    assert tel.mode == "tracking"
    tau_ref, zr_ref, d_ref = reference_step(P, inp2, ref, P.posture_target, np.zeros(10))
    np.testing.assert_allclose(tel.zeta_r, zr_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(s1.load_estimate, d_ref, rtol=1e-10, atol=1e-14)
    # the next step adds the load estimate to the effort
    tau2, tel2, _ = ppc_step(P, s1, make_input(t=0.301, p=inp.p_world_vehicle_m, R=R_wb, nu=inp.nu_body,
                                               q=inp.q_joints_rad, qd=inp.qd_joints_radps, f=inp.f_meas_N), ref)
    tau2_ref, _, _ = reference_step(P, make_input(t=0.301, p=inp.p_world_vehicle_m, R=R_wb, nu=inp.nu_body,
                                                  q=inp.q_joints_rad, qd=inp.qd_joints_radps, f=inp.f_meas_N),
                                    ref, P.posture_target, d_ref)
    np.testing.assert_allclose(tau2, tau2_ref, rtol=1e-8, atol=1e-10)


def test_posture_task_moves_the_vehicle_and_not_the_tool():
    """Off its nominal posture with every task error zero, the arm is driven back through the null
    space: the tool does not move, the joints head for q_nom, and the vehicle carries the motion."""
    kw = dict(posture_gain=0.5, posture_target=QD, contact_feedforward=False, joint_limit_gain=0.0, level_gain=0.0)
    P = hardened(**kw)
    offset = np.array([0.0, -0.3, 0.3, 0.0])  # the arm 0.3 rad unbent, q2 + q3 = 0
    inp = make_input(q=QD + offset)
    ref = ref_at_tool(inp)
    _, tel, _ = ppc_step(P, ppc_init(P, inp, ref), inp, ref)
    J = jacobian(KIN, np.eye(3), inp.q_joints_rad)
    np.testing.assert_allclose(J @ tel.zeta_r, 0.0, atol=1e-10)
    dq = tel.zeta_r[N_V:]
    np.testing.assert_allclose(dq, -0.5 * offset, rtol=0.02, atol=1e-3)  # the joints return at the task's rate
    assert tel.zeta_r[0] > 0.015  # the vehicle surges to keep the tool where it is
    # through the task's arm-cheap projector (W1) the arm itself would cancel half of the return
    P1 = hardened(**kw, posture_weights=P.pinv_weights)
    _, tel1, _ = ppc_step(P1, ppc_init(P1, inp, ref), inp, ref)
    assert abs(tel1.zeta_r[N_V + 1]) < 0.6 * abs(dq[1]) and abs(tel1.zeta_r[0]) < 0.6 * tel.zeta_r[0]


def test_the_arm_compensates_the_vehicles_velocity_error_on_the_force_row():
    """A vehicle that lags its reference (here: at rest while its reference surges): with the
    compensation the tool's normal velocity predicted from the *measured* vehicle velocity and the
    arm's reference equals the task's, without it the vehicle's lag shows up at the tool."""
    inp = make_input(f=3.0)  # 1 N short: the task asks for motion into the panel
    ref = ref_at_tool(inp)
    J = jacobian(KIN, np.eye(3), QD)
    out = {}
    for c in (0.0, 1.0):
        P = hardened(vehicle_compensation=c, contact_feedforward=False)
        _, tel, _ = ppc_step(P, ppc_init(P, inp, ref), inp, ref)
        task = J @ tel.zeta_r
        realised = J @ np.concatenate([inp.nu_body, tel.zeta_r[N_V:]])  # vehicle as measured
        out[c] = (task, realised, tel.zeta_r)
    task0, real0, zr0 = out[0.0]
    task1, real1, zr1 = out[1.0]
    assert task0[0] > 0 and zr0[0] > 0  # the vehicle has a share of the normal motion ...
    assert real0[0] < 0.8 * task0[0]  # ... which is lost while it lags
    np.testing.assert_allclose(zr1[:N_V], zr0[:N_V])  # the vehicle's reference is unchanged
    # the arm makes the normal motion up (to the least-squares residual of the finite row weights)
    np.testing.assert_allclose(real1[0], task0[0], rtol=2e-3)
    assert abs(real1[0] - task0[0]) < 0.01 * abs(real0[0] - task0[0])


def test_compensation_is_zero_when_the_vehicle_tracks():
    P0, P1 = hardened(), hardened(vehicle_compensation=1.0)
    inp = make_input(f=3.0)
    ref = ref_at_tool(inp)
    _, tel0, _ = ppc_step(P0, ppc_init(P0, inp, ref), inp, ref)
    nu = tel0.zeta_r[:N_V]  # the vehicle exactly at its reference
    inp_t = make_input(f=3.0, nu=nu)
    _, tel1, _ = ppc_step(P1, ppc_init(P1, inp_t, ref), inp_t, ref)
    np.testing.assert_allclose(tel1.zeta_r, tel0.zeta_r, atol=1e-12)


def _toy_velocity_loop(P, load, steps, m):
    """The level-II loop alone on decoupled inertias with a constant load: M zeta_dot = tau - load,
    the task at rest (every first-level error zero), so zeta_r is the null-space part only."""
    dt = P.dt_s
    z = np.zeros(10)
    inp = make_input(f=4.0)
    ref = ref_at_tool(inp)
    s = ppc_init(P, inp, ref)
    for k in range(steps):
        inp = make_input(t=k * dt, nu=z[:6], qd=z[6:], f=4.0)
        tau, tel, s = ppc_step(P, s, inp, ref)
        tau_c = np.concatenate([tau[:6], tau[6:]]) - 4.0 * jacobian(KIN, np.eye(3), QD)[0]  # contact reaction
        z = z + dt * (tau_c - load) / m
    return tel, s


def test_integral_action_removes_the_steady_velocity_error_under_a_constant_load():
    m = 2.0 * default_inertia_lower("paper-auv", QD)
    load = np.array([1.0, -1.5, 2.0, 0.05, -0.1, 0.1, 0.05, -0.2, 0.05, 0.01])  # drag, buoyancy
    lam2 = 20.0
    g = lam2 * m
    K = g * 0.5**2 / 4.0
    base = dict(K_zeta=K, rho_zeta_inf=0.5, rho_zeta0=0.5, joint_limit_gain=0.0, level_gain=0.0)
    tel_p, _ = _toy_velocity_loop(hardened(**base), load, 3000, m)
    tel_i, s_i = _toy_velocity_loop(hardened(**base, integral_gain=0.2 * lam2 * g), load, 3000, m)
    # P only: the vehicle holds its load at e = -d / g; the joints share theirs with the first level
    np.testing.assert_allclose(tel_p.e_zeta[:N_V], -load[:N_V] / g[:N_V], rtol=0.01)
    assert np.all(np.abs(tel_p.e_zeta) > 0.4 * np.abs(load / g))
    assert np.all(np.abs(tel_i.e_zeta) < 0.01 * np.abs(load / g))
    np.testing.assert_allclose(s_i.load_estimate, load, rtol=0.01)


def test_integral_is_bounded():
    m = default_inertia_lower("paper-auv", QD)
    load = np.full(10, 2.0)
    P = hardened(K_zeta=m * 0.25**2, rho_zeta_inf=0.5, rho_zeta0=0.5, integral_gain=50.0, integral_limit=0.3)
    _, s = _toy_velocity_loop(P, load, 500, m)
    assert np.all(np.abs(s.load_estimate) <= 0.3 + 1e-15)


def test_force_filter_widens_while_the_envelope_is_wide():
    """fc(t) = fc_inf (rho_f / rho_f,min)^2, capped: at t = 0 a force step passes almost at once,
    at steady state it is filtered at fc_inf."""
    P = hardened(force_filter_hz=3.0, force_filter_schedule=2.0, force_filter_max_hz=100.0)
    rmin = P.rho_inf[0] / max(P.M_lower[0], P.M_upper[0])
    inp = make_input(f=4.0)
    ref = ref_at_tool(inp)
    s0 = ppc_init(P, make_input(t=0.0, f=4.0), ref)  # the envelope starts at t = 0
    for t, fc in ((0.0, min(3.0 / rmin**2, 100.0)), (20.0, 3.0)):
        _, tel, _ = ppc_step(P, s0, make_input(t=t, f=5.0), ref)
        a = 1.0 - np.exp(-2 * np.pi * fc * P.dt_s)
        assert tel.f_filt_N == pytest.approx(4.0 + a * 1.0, rel=1e-12)
    P0 = hardened(force_filter_hz=3.0)  # no schedule: 3 Hz at t = 0 too
    _, tel, _ = ppc_step(P0, ppc_init(P0, inp, ref), make_input(f=5.0), ref)
    assert tel.f_filt_N == pytest.approx(4.0 + 1.0 - np.exp(-2 * np.pi * 3.0 * P0.dt_s), rel=1e-12)


def test_force_gain_follows_the_filter_lag():
    """With force_base_lag_s the force row's gain is (lag + 1/(2 pi fc_inf)) / (lag + 1/(2 pi fc(t))) times
    the unscheduled one: the pole-times-lag of the design holds while the filter is wide."""
    inp = make_input(f=3.9)
    ref = ref_at_tool(inp)
    J = jacobian(KIN, np.eye(3), QD)
    kw = dict(force_filter_hz=3.0, force_filter_schedule=2.0, force_filter_max_hz=100.0, contact_feedforward=False)
    P_s, P_0 = hardened(**kw, force_base_lag_s=0.02), hardened(**kw)
    x = [(J @ ppc_step(P, ppc_init(P, inp, ref), inp, ref)[1].zeta_r)[0] for P in (P_s, P_0)]
    lag = lambda fc: 1 / (2 * np.pi * fc)  # noqa: E731
    rmin = P_s.rho_inf[0] / max(P_s.M_lower[0], P_s.M_upper[0])
    assert x[0] / x[1] == pytest.approx((0.02 + lag(3.0)) / (0.02 + lag(min(3.0 / rmin**2, 100.0))), rel=1e-9)


def test_force_rate_is_fed_forward_through_the_bound():
    bound = contact_stiffness_bound(300.0, 2.0, 5.0)
    P = hardened(force_rate_feedforward_mpN=1.0 / bound, contact_feedforward=False)
    inp = make_input(f=4.0)
    ref = ref_at_tool(inp, fdot=0.25)
    _, tel, _ = ppc_step(P, ppc_init(P, inp, ref), inp, ref)
    task = jacobian(KIN, np.eye(3), QD) @ tel.zeta_r
    assert task[0] == pytest.approx(0.25 / bound, rel=1e-9)
    np.testing.assert_allclose(task[1:], 0.0, atol=1e-12)


def test_design_posture_moves_the_tool_along_the_normal():
    """With the tool square (q3 = -q2) the pitch joints move the tool by omega x (link 2): at the
    design posture mostly along the panel normal x, at the paper-like [0, 0.5, -0.5, 0] mostly along z."""
    def dz_per_dx(q):
        J = jacobian(KIN, np.eye(3), np.asarray(q, float))
        v = J[:3, 7] - J[:3, 8]  # q2 up, q3 down
        return abs(v[2] / v[0]), abs(v[0])
    r_design, x_design = dz_per_dx(DESIGN_POSTURE_RAD)
    r_paper, _ = dz_per_dx((0.0, 0.5, -0.5, 0.0))
    assert r_design < 0.3 and x_design > 0.13
    assert r_paper > 1.5


def test_hardened_settings_compose_the_extras_and_paper_mode_has_none():
    from uvms.controller.config import ControllerSettings

    s = ControllerSettings()
    bound = contact_stiffness_bound(300.0, 2.0, 5.0)
    P, d = ppc_params_from_settings(s, TAU_MAX, stiffness_bound_Npm=bound)
    np.testing.assert_allclose(P.integral_gain, 0.2 * d.lambda2_per_s ** 2 * default_inertia_lower("paper-auv", QD))
    assert P.posture_gain == 0.5 and P.posture_target is None  # back to the posture at init
    assert P.joint_limit_gain == 0.0 and P.level_gain == 0.0  # the posture task replaces them
    assert P.vehicle_compensation == 1.0 and P.force_filter_schedule == 2.0
    assert P.force_filter_hz == 2.0 and P.velocity_filter_hz == 200.0  # the [controller] defaults
    assert P.force_base_lag_s == pytest.approx(d.tau1_s[0] - 1 / (2 * np.pi * 2.0))
    assert P.force_rate_feedforward_mpN == pytest.approx(1 / bound)
    assert np.all(P.rho_zeta_inf >= [0.05] * 3 + [0.1] * 3 + [0.3] * 4)  # generous level-II floors
    sp = s.model_copy(update={"controller": s.controller.model_copy(update={"mode": "paper"})})
    Pp, _ = ppc_params_from_settings(sp, TAU_MAX, stiffness_bound_Npm=bound)
    assert np.all(Pp.integral_gain == 0) and Pp.posture_gain == 0 and Pp.vehicle_compensation == 0
    assert Pp.force_filter_schedule == 0 and Pp.force_rate_feedforward_mpN == 0 and Pp.joint_limit_gain == 0.2


@pytest.mark.parametrize("period_s", [1e-3, 0.1])
def test_safe_damping_is_stable_at_the_sample_period(period_s):
    """After a breach the safe loop tau = -g zeta must not limit-cycle: g (T + tau_act) / m_lower <= 0.5
    on every DoF, in both modes (the paper's K_zeta = 2 gives g = 4 N m s/rad, hundreds of 1/s on a
    light joint: unstable at T = 0.1 s)."""
    from uvms.controller.config import ControllerSettings
    from uvms.controller.design import default_actuator_lag

    m = default_inertia_lower("paper-auv", QD)
    lag = default_actuator_lag("paper-auv")
    for mode in ("paper", "hardened"):
        s = ControllerSettings(control_period_s=period_s)
        s = s.model_copy(update={"controller": s.controller.model_copy(update={"mode": mode})})
        P, _ = ppc_params_from_settings(s, TAU_MAX, stiffness_bound_Npm=contact_stiffness_bound(300.0, 2.0, 5.0))
        assert np.all(P.safe_gain * (period_s + lag) / m <= 0.5 + 1e-12), mode
        assert np.all(P.safe_gain <= 2.0 * P.K_zeta / P.rho_zeta_inf**2 + 1e-12)
        if mode == "hardened" and period_s == 1e-3:  # half the designed level-II gain, as before
            np.testing.assert_allclose(P.safe_gain, 2.0 * P.K_zeta / P.rho_zeta_inf**2)
