"""The approach's compiled kernel: one sample of controller/approach.py's recovery law in one call.

:func:`approach_kernel` is the numerics of ``approach_step`` (the measurement of the tool, the
filters, the hold of y, z and the orientation, the guards, the contact test, the reference
velocity through the weighted inverse and the posture task, the arm's compensation of the vehicle
and the linearised level II of :func:`inner_loop_kernel`) on float64 vectors. It reads the law's
own packed parameters (``sc``, ``ch``, ``dv``, ``vidx``: controller/ppc_params.py) and the
approach's (``ap``, laid out by the ``AP_*`` offsets, packed by controller/approach.py), so both
laws share every gain. The phase machine's outcome comes back as codes (``PH_*``, ``WHY_*``);
controller/approach.py turns them into the words a pilot reads.

Why compiled: written in numpy the approach cost 300-480 us a sample against the law's 22 us, and
the loop ran at 0.6 of real time while approaching (docs/faults.md, "Soak").
"""

from __future__ import annotations

import numba as nb
import numpy as np

from uvms.core.rotations import quat_to_rot_kernel

from .kinematics import _jacobian_kernel
from .ppc_kernel import (
    CH_ML,
    CH_MU,
    COS_ORIENT_MIN,
    DV_ILIM,
    DV_K,
    DV_KI,
    DV_RINF,
    DV_TMAX,
    DV_WINV,
    DV_WINV2,
    SC_AP,
    SC_AV,
    SC_CFF,
    SC_DT,
    SC_KPOST,
    SC_VCOMP,
    compensation_rates,
    input_layout_kernel,
    rot_filter,
    weighted_least_norm,
)
from .transforms import _orientation_error, _relative_cos, _rotation_vector

# the approach's packed scalars (``ap``)
(AP_AF, AP_HOLD_FRAC, AP_SPEED, AP_HOLD_GAIN, AP_TURN_RATE, AP_TARGET_F, AP_F_MIN, AP_F_MAX, AP_MARGIN,
 AP_SPEED_LIMIT, AP_LATERAL_TOL, AP_ORIENT_TOL, AP_MAX_DIST, AP_MAX_TIME, AP_SETTLE, AP_STOP_SPEED,
 AP_STOP_TIME, AP_DWELL) = range(18)
N_AP = 18
# phases (controller/approach.py ``Phase``), in this order
PH_MOVING, PH_STOPPING, PH_CONTACT, PH_FAILED = range(4)
PHASES = ("moving", "stopping", "contact", "failed")
# why a phase changed (the reason's words are controller/approach.py's)
(WHY_NONE, WHY_FORCE_CEILING, WHY_SPEED, WHY_DRIFT, WHY_ORIENTATION, WHY_DISTANCE, WHY_TIME, WHY_CONTACT,
 WHY_NONFINITE, WHY_NUMERIC) = range(10)
# the kernel's scalar outputs (``o``)
(O_PHASE, O_NEW_PHASE, O_WHY, O_F, O_V_N, O_DIST, O_EXCESS, O_O_EXCESS, O_DWELL, O_STOP_SINCE, O_DRIFT,
 O_PHI, O_ELAPSED, O_LO, O_HI, O_T_TEL) = range(16)
N_O = 16
# the approach's memory scalars (``ms``): phase, t0, the force filter, when the dwell and the stop
# began, the start's excess along the panel and in orientation (NaN: not set yet)
MS_PHASE, MS_T0, MS_F, MS_DWELL, MS_STOP_SINCE, MS_EXCESS, MS_O_EXCESS = range(7)
N_MS = 7


@nb.njit(cache=True, error_model="numpy")
def turn_time_s(turn_rate, hold_gain, angle_rad):
    """s the time guard allows for turning back ``angle_rad``: at the rate cap, then 5 time
    constants of the hold gain (0 when there is no turn)."""
    if angle_rad == 0.0:
        return 0.0
    return angle_rad / turn_rate + 5.0 / hold_gain


@nb.njit(cache=True, error_model="numpy")
def inner_loop_kernel(dv, dt, d_hat, zr, zf, tau_ff, use_ff, ok):
    """The hardened level II linearised: (tau (n,), new d_hat (n,), ok). tau = g (zeta_r - zeta)
    + d_hat (+ tau_ff), g = 4 K_zeta / rho_zeta_inf^2 (the level-II law's gain at xi_zeta = 0), the
    bounded integral with anti-windup, clamped at +-tau_max; not ok (or a non-finite result): tau
    zero and d_hat unchanged."""
    n = zr.shape[0]
    tau = np.empty(n)
    finite = ok
    for i in range(n):
        g = 4.0 * dv[i, DV_K] / dv[i, DV_RINF] ** 2
        tau[i] = g * (zr[i] - zf[i]) + d_hat[i]
        if use_ff:
            tau[i] = tau[i] + tau_ff[i]
        if not (np.isfinite(tau[i]) and np.isfinite(zr[i])):
            finite = False
    if not finite:
        return np.zeros(n), d_hat.copy(), False
    out = np.empty(n)
    dn = np.empty(n)
    for i in range(n):
        lim, tmax = dv[i, DV_ILIM], dv[i, DV_TMAX]
        d = min(max(d_hat[i] - dt * dv[i, DV_KI] * (zf[i] - zr[i]), -lim), lim)
        wind = (tau[i] >= tmax and d > d_hat[i]) or (tau[i] <= -tmax and d < d_hat[i])
        dn[i] = d_hat[i] if wind else d
        out[i] = min(max(tau[i], -tmax), tmax)
    return out, dn, True


@nb.njit(cache=True, error_model="numpy")
def approach_kernel(sc, ch, dv, vidx, dh, r_b0, R_b0, R_nt, ap, u, ms, zeta_filt, p_filt, R_filt,
                    p_start, R_start, R_hold, has_hold, d_hat, q_nom):
    """One sample of the approach (controller/approach.py ``approach_step``, whose doc has the law).

    ``u``: the packed input (controller/ppc_kernel.py InputLayout); ``ms`` the memory's scalars
    (``MS_*``), then its arrays; ``has_hold``: whether ``R_hold`` was set by an earlier sample.
    Returns (o (N_O,), tau (6 + n_j,), e (6,), e_zeta (n,), zeta_r (n,), hold (2,), zeta_filt (n,),
    p_filt (3,), R_filt (3, 3), d_hat (n,), R_hold (3, 3)); on a non-finite input only ``o`` and
    a zero ``tau`` mean anything (the memory is the caller's, unchanged)."""
    nv = vidx.shape[0]
    nj = dh.shape[0]
    n = nv + nj
    L = input_layout_kernel(nj)
    o = np.zeros(N_O)
    tau_full = np.zeros(6 + nj)
    zn = np.zeros(n)
    hold = np.full(2, np.nan)
    t = u[L.t]
    f_d = u[L.f_d]
    if np.isfinite(f_d):
        lo = max(ap[AP_F_MIN], f_d - ch[0, CH_ML])
        hi = min(ap[AP_F_MAX], f_d + ch[0, CH_MU])
        m = 0.1 * (hi - lo) if np.isnan(ap[AP_MARGIN]) else ap[AP_MARGIN]
        lo, hi = lo + m, hi - m
    else:
        lo, hi = np.nan, np.nan
    o[O_LO], o[O_HI] = lo, hi
    o[O_T_TEL] = t if np.isfinite(t) else ms[MS_T0]
    o[O_PHASE], o[O_NEW_PHASE] = ms[MS_PHASE], -1.0
    o[O_EXCESS], o[O_O_EXCESS] = ms[MS_EXCESS], ms[MS_O_EXCESS]
    o[O_DWELL], o[O_STOP_SINCE], o[O_F] = ms[MS_DWELL], ms[MS_STOP_SINCE], ms[MS_F]
    finite = True
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            finite = False
    qv = u[L.q:L.q + 4]
    if not finite or qv[0] * qv[0] + qv[1] * qv[1] + qv[2] * qv[2] + qv[3] * qv[3] < 1e-12:
        o[O_PHASE], o[O_NEW_PHASE], o[O_WHY] = PH_FAILED, PH_FAILED, WHY_NONFINITE
        return (o, tau_full, np.zeros(6), zn, zn.copy(), hold, zeta_filt, p_filt, R_filt, d_hat, R_hold)
    dt = sc[SC_DT]
    # the tool (eq. 1): pose, Jacobian restricted to zeta = [nu_body[vehicle_dofs], qd_joints]
    R_wb = quat_to_rot_kernel(qv)
    q = u[L.qj:L.qj + nj].copy()
    Jf, p_bt, R_bt = _jacobian_kernel(dh, r_b0, R_b0, R_nt, R_wb, q)
    J = np.empty((6, n))
    zeta = np.empty(n)
    for a in range(nv):
        J[:, a] = Jf[:, vidx[a]]
        zeta[a] = u[L.nu + vidx[a]]
    for a in range(nj):
        J[:, nv + a] = Jf[:, 6 + a]
        zeta[nv + a] = u[L.qjd + a]
    p_t = np.empty(3)
    R_e = np.zeros((3, 3))
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += R_wb[i, k] * p_bt[k]
        p_t[i] = u[L.p + i] + s
        for j in range(3):
            for k in range(3):
                R_e[i, j] += R_wb[i, k] * R_bt[k, j]
    # the filters
    f = ms[MS_F] + ap[AP_AF] * (u[L.f_meas] - ms[MS_F])
    zf = zeta_filt + sc[SC_AV] * (zeta - zeta_filt)
    a_p = sc[SC_AP]
    if a_p < 1.0:
        p_t = p_filt + a_p * (p_t - p_filt)
        R_e = rot_filter(R_filt, R_e, a_p)
    v_tool = np.zeros(6)
    for i in range(6):
        for k in range(n):
            v_tool[i] += J[i, k] * zf[k]
    v_n = v_tool[0]
    dist = p_t[0] - p_start[0]
    # y, z: the start, kept within h of the law's start window around the path reference
    h = ap[AP_HOLD_FRAC]
    ff_yz = np.zeros(2)
    excess_now = 0.0
    for i in range(2):
        p_d = u[L.p_d + i]
        off0 = p_start[1 + i] - p_d
        off = min(max(off0, -h * ch[1 + i, CH_ML]), h * ch[1 + i, CH_MU])
        hold[i] = p_d + off
        if off != off0:
            ff_yz[i] = u[L.pdot_d + i]
        excess_now = max(excess_now, abs(off0 - off))
    excess = excess_now if np.isnan(ms[MS_EXCESS]) else ms[MS_EXCESS]
    R_d = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_d[i, j] = u[L.R_d + 3 * i + j]
    # the orientation held: the start's, unless outside h of the law's orientation window (or more
    # than 90 deg off), then the reference's
    if has_hold:
        R_h, o_excess = R_hold, ms[MS_O_EXCESS]
    else:
        e_o0 = _orientation_error(R_start, R_d)
        inside = _relative_cos(R_start, R_d) > COS_ORIENT_MIN
        for i in range(3):
            if not (e_o0[i] > -h * ch[3 + i, CH_ML] and e_o0[i] < h * ch[3 + i, CH_MU]):
                inside = False
        R_h = R_start.copy() if inside else R_d.copy()
        o_excess = 0.0 if inside else np.arccos(_relative_cos(R_start, R_h))
    # the rotation from the held orientation to the tool's, world axes (rad)
    M_eh = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                M_eh[i, j] += R_e[i, k] * R_h[j, k]
    phi_hold = _rotation_vector(M_eh)
    phi_norm = np.sqrt(phi_hold[0] * phi_hold[0] + phi_hold[1] * phi_hold[1] + phi_hold[2] * phi_hold[2])
    e_hold0, e_hold1 = p_t[1] - hold[0], p_t[2] - hold[1]
    e = np.empty(6)
    e[0], e[1], e[2] = f - f_d, p_t[1] - u[L.p_d], p_t[2] - u[L.p_d + 1]
    e[3:] = _orientation_error(R_e, R_d)
    room = 0.5 * (1.0 + h)  # the y, z errors the hand-over accepts: (h + 1) / 2 of the start window
    yz_ok = True
    for i in range(1, 3):
        if not (e[i] > -room * ch[i, CH_ML] and e[i] < room * ch[i, CH_MU]):
            yz_ok = False
    o_ok = _relative_cos(R_e, R_d) > COS_ORIENT_MIN
    for i in range(3, 6):
        if not (e[i] > -ch[i, CH_ML] and e[i] < ch[i, CH_MU]):
            o_ok = False
    elapsed = t - ms[MS_T0]
    phase = int(ms[MS_PHASE])
    new_phase = -1
    why = WHY_NONE
    dwell, stop_since = ms[MS_DWELL], ms[MS_STOP_SINCE]
    drift = max(abs(e_hold0), abs(e_hold1))
    if phase == PH_MOVING:
        settled = elapsed >= ap[AP_SETTLE]
        if f >= ap[AP_F_MAX]:
            why = WHY_FORCE_CEILING
        elif settled and v_n > ap[AP_SPEED_LIMIT]:
            why = WHY_SPEED
        elif settled and drift > ap[AP_LATERAL_TOL] + excess:
            why = WHY_DRIFT
        elif settled and phi_norm > ap[AP_ORIENT_TOL] + o_excess:
            why = WHY_ORIENTATION
        elif dist > ap[AP_MAX_DIST]:
            why = WHY_DISTANCE
        elif elapsed > (ap[AP_MAX_TIME] + excess / ap[AP_SPEED]
                        + turn_time_s(ap[AP_TURN_RATE], ap[AP_HOLD_GAIN], o_excess)):
            why = WHY_TIME
        if why != WHY_NONE:
            phase, new_phase, stop_since, dwell = PH_STOPPING, PH_STOPPING, t, np.nan
        elif lo < f < hi and yz_ok and o_ok:
            if np.isnan(dwell):
                dwell = t
            if t - dwell >= ap[AP_DWELL] - 1e-12:
                phase, new_phase, why = PH_CONTACT, PH_CONTACT, WHY_CONTACT
        else:
            dwell = np.nan
    elif phase == PH_STOPPING:
        since = t if (np.isnan(stop_since) or stop_since == 0.0) else stop_since
        speed = np.sqrt(v_tool[0] * v_tool[0] + v_tool[1] * v_tool[1] + v_tool[2] * v_tool[2])
        if speed < ap[AP_STOP_SPEED] or t - since >= ap[AP_STOP_TIME]:
            phase, new_phase = PH_FAILED, PH_FAILED
    o[O_PHASE], o[O_NEW_PHASE], o[O_WHY] = phase, new_phase, why
    o[O_F], o[O_V_N], o[O_DIST], o[O_EXCESS], o[O_O_EXCESS] = f, v_n, dist, excess, o_excess
    o[O_DWELL], o[O_STOP_SINCE], o[O_DRIFT], o[O_PHI], o[O_ELAPSED] = dwell, stop_since, drift, phi_norm, elapsed
    if phase == PH_CONTACT or phase == PH_FAILED:
        return (o, tau_full, e, zn, zn.copy(), hold, zf, p_t, R_e, d_hat, R_h)
    # the task-space reference velocity
    zr = np.zeros(n)
    ok = True
    if phase == PH_MOVING:
        xr = np.zeros(6)
        f_t = ap[AP_TARGET_F] if not np.isnan(ap[AP_TARGET_F]) else 0.5 * (lo + hi)
        # turning back: turn first, then approach, so the turn's sweep is not added to the speed
        turning = o_excess != 0.0 and phi_norm > ap[AP_ORIENT_TOL]
        speed_max = ap[AP_SPEED]
        xr[0] = 0.0 if turning else speed_max * min(max((f_t - f) / f_t, -1.0), 1.0)
        k_h = ap[AP_HOLD_GAIN]
        xr[1] = ff_yz[0] + min(max(-k_h * e_hold0, -speed_max), speed_max)
        xr[2] = ff_yz[1] + min(max(-k_h * e_hold1, -speed_max), speed_max)
        w = -k_h * phi_hold  # omega_r, world axes: back along the geodesic
        wn = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        if wn > ap[AP_TURN_RATE]:
            w = w * (ap[AP_TURN_RATE] / wn)
        xr[3:] = w
        zr, okw = weighted_least_norm(J, dv[:, DV_WINV].copy(), xr, np.zeros(n))
        ok = ok and okw
        if ok and sc[SC_KPOST] > 0:  # the posture task through its own (vehicle-cheap) projector
            zp = np.zeros(n)
            zmax = 0.0
            for a in range(nj):
                zp[nv + a] = -sc[SC_KPOST] * (q[a] - q_nom[a])
                zmax = max(zmax, abs(zp[nv + a]))
            # no faster than the turn: an arm far from its posture would sweep the tool faster
            if zmax > ap[AP_TURN_RATE]:
                for a in range(nj):
                    zp[nv + a] *= ap[AP_TURN_RATE] / zmax
            zpn, okp = weighted_least_norm(J, dv[:, DV_WINV2].copy(), np.zeros(6), zp)
            if okp:
                zr = zr + zpn
        if ok and sc[SC_VCOMP] > 0 and nv > 0:  # the arm cancels the vehicle's velocity error
            dq, okc = compensation_rates(J, zf, zr, ch, nv)
            if okc:
                for a in range(nj):
                    zr[nv + a] += sc[SC_VCOMP] * dq[a]
            else:
                ok = False
    tau_ff = np.empty(n)
    for k in range(n):
        tau_ff[k] = f * J[0, k]
    tau, d_new, ok = inner_loop_kernel(dv, dt, d_hat, zr, zf, tau_ff, sc[SC_CFF] > 0, ok)
    if not ok:
        o[O_PHASE], o[O_NEW_PHASE], o[O_WHY] = PH_FAILED, PH_FAILED, WHY_NUMERIC
        return (o, tau_full, e, zn, zn.copy(), hold, zf, p_t, R_e, d_hat, R_h)
    for a in range(nv):
        tau_full[vidx[a]] = tau[a]
    for a in range(nj):
        tau_full[6 + a] = tau[nv + a]
    return (o, tau_full, e, zf - zr, zr, hold, zf, p_t, R_e, d_new, R_h)
