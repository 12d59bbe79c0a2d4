"""The two-level prescribed-performance law (paper eqs. 8-25), literal ("paper") and hardened.

Level I (eqs. 8, 12-18): errors e = [e_f, e_y, e_z, e_o] (8), envelopes rho (12), normalised
errors xi = e / rho (14), transformed errors eps (13), task reference velocity (15)

    xdot_r = -K P^{-1} diag[I_3, L^{-1}] R(xi) eps(xi)                                    (15)

and the configuration-space reference (18) zeta_r = J# xdot_r + (I - J# J) zeta_0.
Level II (eqs. 19-25): e_zeta = zeta - zeta_r (19), envelopes rho_zeta (20), xi_zeta (23),
eps_zeta (22) and the effort tau = -K_zeta P_zeta^{-1} R_zeta(xi_zeta) eps_zeta(xi_zeta) (24-25).

Modes
-----
``paper``: exactly the above: eq. (16) as printed (``R_printed``), L^{-1} in the orientation rows,
J# = J^T (J J^T)^{-1}, no filters, no reference feed-forward (eq. 15 has none), rho_zeta(0) as given.

``hardened`` (default):
  * R of eq. (16) corrected (the true derivative of eq. 13, ``R_corrected``);
  * orientation rows from the true rate d(e_o)/dt = L^T omega_e - L omega_d: omega_r solves
    L^T omega_r = v_o + L omega_d, so that d(e_o)/dt = v_o exactly (v_o the orientation rows of the
    bracket of 15);
  * feed-forward of the path and orientation reference velocities (ydot_d, zdot_d, omega_d); the
    force rate fdot_d is *not* fed forward (it needs the contact stiffness: model-free);
  * first-order low-pass filters (exact ZOH discretisation, a = 1 - exp(-2 pi f_c T)) on the
    force and on zeta before they enter the law;
  * weighted pseudo-inverse J# = W^{-1} J^T (J W^{-1} J^T)^{-1} (see ``default_pinv_weights``);
  * rho_zeta(0) = max(given, 1.5 |e_zeta(0)| + margin) per DoF, e_zeta(0) including zeta_r(0);
  * a first-order low-pass on the tool pose (position, and rotation on SO(3)): pose noise enters
    zeta_r multiplied by the first-level gain;
  * a constant-pole gain schedule (``gain_schedule``): k rho/rho_min^2 for k/rho in (15) and
    K_zeta rho_zeta/rho_zeta_inf^2 for K_zeta/rho_zeta in (24): the sampled-data design holds at
    every t, not only once the envelopes have settled;
  * contact feed-forward J^T [f_filt n_s; 0] (the measured contact load of eq. 7, kinematics only).

  Set by the design assistant (``design.ppc_params_from_settings``; off in a bare PPCParams):
  * level-II integral action: a bounded load estimate d_hat -= T k_I e_zeta added to (24);
  * vehicle-motion compensation: the arm's reference also cancels the tool motion of the vehicle's
    measured velocity error, least squares with the force row first;
  * a null-space posture task back to the posture at init, through its own projector
    I - J#_W2 J with the vehicle cheap (it replaces the joint-limit and levelling tasks);
  * an envelope-scheduled force filter fc_inf (rho_f / rho_f,min)^2 (capped) with the force gain
    following its lag, and the force-rate feed-forward fdot_d / dPhi_bound.
  docs/method.md, section 4, gives the reason for each.

Null-space task (both modes, eq. 18): zeta_0 = [vehicle levelling, -k_jl grad H(q)] with the
joint-limit cost H = 1/2 sum ((q_i - q_mid_i) / half_range_i)^2 (Liegeois), and, if the vehicle's
roll and pitch are controlled DoFs, a levelling rate -k_level [phi, theta] on them.

Breach handling (both modes)
----------------------------
If any xi leaves its open set (xi <= -M_lower or xi >= M_upper, or |xi_zeta| >= 1), nothing is
clipped (clipping makes the barrier gain explode into chatter, DESIGN finding 6): the first breach
(time, channel, value) is latched in the state and the controller switches to its safe behaviour
until re-initialised:

* ``hold``: bounded damping of zeta to zero, tau_i = clip(-g_i zeta_i, +-frac tau_max_i);
* ``retract``: the same damping loop around a slow reference zeta_r = J# [-v n_e; 0] that backs the
  tool away along its approach axis n_e (world axes) until the (filtered) force is at most
  force_min_N + retract_force_tol_N, then ``hold``;
* ``disarm``: zero effort.

The damping gains g default to half the linearised gain of the level-II law at xi_zeta = 0,
4 K_zeta / rho_zeta_inf^2, so they inherit its sampled-data design. A non-finite input (or a
degenerate quaternion) latches a breach on channel ``input:<field>`` and gives zero effort for that
step; a non-finite intermediate (e.g. the printed eq. 16's pole at xi = -M_upper) latches
``numeric``; a tool more than 90 deg off R_d (where L of eq. 10 is singular and eq. 8c is ambiguous)
latches ``orientation``. Every effort is clamped to +-tau_max and is finite.

The maths lives in one ``numba.njit(cache=True)`` kernel on packed float64 vectors; the Python layer
only packs the inputs and wraps the outputs in dataclasses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numba as nb
import numpy as np

from .kinematics import ArmKinematics, _jacobian_kernel, _quat_to_rot
from .performance import _rho, _rho_zeta
from .references import Reference
from .transforms import (
    _epsilon,
    _epsilon_zeta,
    _L_matrix,
    _orientation_error,
    _R_corrected,
    _R_printed,
    _R_zeta,
)

__all__ = [
    "CHANNELS",
    "ControllerInput",
    "PPCParams",
    "PPCState",
    "Breach",
    "Telemetry",
    "default_pinv_weights",
    "default_posture_weights",
    "ppc_init",
    "ppc_step",
    "zeta_names",
    "input_field_names",
]

#: The first-level channels, in the order of e (eq. 8d).
CHANNELS = ("f", "y", "z", "o1", "o2", "o3")

Mode = Literal["paper", "hardened"]
BreachAction = Literal["hold", "retract", "disarm"]
_ACTIONS = {"hold": 0, "retract": 1, "disarm": 2}

# packed scalar parameters
(_SC_CORRECTED, _SC_FF, _SC_AF, _SC_AV, _SC_KJL, _SC_KLEV, _SC_FMIN, _SC_VRET, _SC_FRAC, _SC_ACTION,
 _SC_FTOL, _SC_CPOLE, _SC_CFF, _SC_CPOLEZ, _SC_AP, _SC_KPOST, _SC_FSCHED, _SC_FCINF, _SC_FCMAX, _SC_FBLAG,
 _SC_DT, _SC_KFFF, _SC_VCOMP) = range(23)
_N_SC = 23
# packed per-DoF parameters (columns of dv)
_DV_RINF, _DV_DECAY, _DV_K, _DV_WINV, _DV_TMAX, _DV_GSAFE, _DV_KI, _DV_ILIM, _DV_WINV2 = range(9)
_N_DV = 9
# channel table columns: M_lower, M_upper, rho_inf, decay, k, rho_min = rho_inf / max(M)
# packed state
_S_T0, _S_TLAST, _S_FF, _S_MODE, _S_BT, _S_BCODE, _S_BVAL, _S_RDONE, _S_PINIT = range(9)
_S_PF = 9  # filtered tool position (3), world, m
_S_RF = 12  # filtered tool rotation (9, row-major)
_S_HEAD = 21
# breach codes: 0..5 first level, 6..6+n-1 zeta, 100+k input element k
_CODE_NUMERIC, _CODE_ORIENT, _CODE_INPUT0 = 200, 201, 100
# orientation: refuse relative rotations beyond 90 deg (cos <= 0), where L (10) is singular
_COS_ORIENT_MIN = 0.0


# ----------------------------------------------------------------------------------------------
# kernels


@nb.njit(cache=True, error_model="numpy")
def _solve3(A, b):
    """x = A^{-1} b for a 3x3 A by cofactors; ok = False when |det A| is tiny."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    x = np.zeros(3)
    if not (abs(det) > 1e-12):
        return x, False
    inv = np.empty((3, 3))
    inv[0, 0] = c00
    inv[1, 0] = c01
    inv[2, 0] = c02
    inv[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    inv[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    inv[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    inv[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    inv[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    inv[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    for i in range(3):
        x[i] = (inv[i, 0] * b[0] + inv[i, 1] * b[1] + inv[i, 2] * b[2]) / det
    return x, True


@nb.njit(cache=True, error_model="numpy")
def _weighted_least_norm(J, winv, xdot, zeta0):
    """zeta = zeta0 + W^{-1} J^T (J W^{-1} J^T)^{-1} (xdot - J zeta0)  (eq. 18, weighted).

    Equal to J# xdot + (I - J# J) zeta0 with J# = W^{-1} J^T (J W^{-1} J^T)^{-1}; solved by Cholesky.
    Returns (zeta, ok); ok = False if J W^{-1} J^T is not numerically positive definite.
    """
    m, n = J.shape
    A = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += J[i, k] * winv[k] * J[j, k]
            A[i, j] = s
            A[j, i] = s
    r = np.empty(m)
    for i in range(m):
        s = xdot[i]
        for k in range(n):
            s -= J[i, k] * zeta0[k]
        r[i] = s
    # Cholesky A = C C^T
    C = np.zeros((m, m))
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= C[j, k] * C[j, k]
        if not (s > 1e-14 * (1.0 + A[j, j])):
            return zeta0 * 0.0, False
        C[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= C[i, k] * C[j, k]
            C[i, j] = t / C[j, j]
    y = np.empty(m)
    for i in range(m):
        s = r[i]
        for k in range(i):
            s -= C[i, k] * y[k]
        y[i] = s / C[i, i]
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= C[k, i] * y[k]
        y[i] = s / C[i, i]
    z = zeta0.copy()
    for k in range(n):
        s = 0.0
        for i in range(m):
            s += J[i, k] * y[i]
        z[k] += winv[k] * s
    return z, True


@nb.njit(cache=True, error_model="numpy")
def _solve_spd(A, b):
    """x = A^{-1} b for a symmetric positive definite A by Cholesky; ok = False if it is not."""
    m = A.shape[0]
    C = np.zeros((m, m))
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= C[j, k] * C[j, k]
        if not (s > 1e-14 * (1.0 + abs(A[j, j]))):
            return np.zeros(m), False
        C[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= C[i, k] * C[j, k]
            C[i, j] = t / C[j, j]
    y = np.empty(m)
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= C[i, k] * y[k]
        y[i] = s / C[i, i]
    x = np.empty(m)
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= C[k, i] * x[k]
        x[i] = s / C[i, i]
    return x, True


@nb.njit(cache=True, error_model="numpy")
def _rot_filter(R_f, R_m, a):
    """R_f exp(a log(R_f^T R_m)): a first-order low-pass step on SO(3) (a in [0, 1])."""
    M = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                M[i, j] += R_f[k, i] * R_m[k, j]
    vx = 0.5 * (M[2, 1] - M[1, 2])
    vy = 0.5 * (M[0, 2] - M[2, 0])
    vz = 0.5 * (M[1, 0] - M[0, 1])
    sn = np.sqrt(vx * vx + vy * vy + vz * vz)
    cs = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    th = np.arctan2(sn, cs)
    if sn > 1e-12:
        scale = a * th / sn
    else:
        scale = a
    wx, wy, wz = vx * scale, vy * scale, vz * scale
    t = np.sqrt(wx * wx + wy * wy + wz * wz)
    S = np.zeros((3, 3))
    S[0, 1] = -wz
    S[0, 2] = wy
    S[1, 0] = wz
    S[1, 2] = -wx
    S[2, 0] = -wy
    S[2, 1] = wx
    E = np.eye(3)
    if t > 1e-12:
        c1 = np.sin(t) / t
        c2 = (1.0 - np.cos(t)) / (t * t)
    else:
        c1 = 1.0
        c2 = 0.5
    S2 = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                S2[i, j] += S[i, k] * S[k, j]
    for i in range(3):
        for j in range(3):
            E[i, j] += c1 * S[i, j] + c2 * S2[i, j]
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                out[i, j] += R_f[i, k] * E[k, j]
    return out


@nb.njit(cache=True, error_model="numpy")
def _clip(x, lim):
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


@nb.njit(cache=True, error_model="numpy")
def _ppc_kernel(sc, ch, dv, vidx, dh, r_b0, R_b0, R_nt, qlim, u, s):
    """One control step on packed vectors: returns (out, new_state). See ``_out_layout``."""
    nj = dh.shape[0]
    nv = vidx.shape[0]
    n = nv + nj
    nfull = 6 + nj
    o_e = nfull
    o_rho = o_e + 6
    o_xi = o_rho + 6
    o_eps = o_xi + 6
    o_ez = o_eps + 6
    o_rz = o_ez + n
    o_xz = o_rz + n
    o_zr = o_xz + n
    o_ff = o_zr + n
    o_new = o_ff + 1
    out = np.zeros(o_new + 1)
    s2 = s.copy()
    i_f = 14 + 2 * nj  # f_meas in u
    i_r = i_f + 1  # reference block in u
    code = -1
    bval = 0.0

    # --- 1. inputs: any non-finite value (or a null quaternion) -> zero effort, breach "input"
    bad = -1
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            bad = i
            break
    if bad < 0 and u[4] * u[4] + u[5] * u[5] + u[6] * u[6] + u[7] * u[7] < 1e-12:
        bad = 4
    if bad >= 0:
        if s2[_S_MODE] == 0.0:
            s2[_S_MODE] = 1.0
            s2[_S_BT] = s2[_S_TLAST]
            s2[_S_BCODE] = _CODE_INPUT0 + bad
            s2[_S_BVAL] = 0.0
            out[o_new] = 1.0
        out[o_ff] = s2[_S_FF]
        return out, s2
    t = u[0]
    s2[_S_TLAST] = t
    t_rel = max(t - s2[_S_T0], 0.0)

    # --- 2. measurement filters (a = 1: no filter)
    a_f = sc[_SC_AF]
    a_v = sc[_SC_AV]
    # envelope-scheduled force filter (hardened option): cut-off fc_inf (rho_f / rho_f,min)^p, capped,
    # so that the filtered noise keeps a fixed ratio to the envelope's width; the force channel's
    # gain follows the filter's lag (constant pole-times-lag, see docs/method.md)
    f_gain = 1.0
    p_fs = sc[_SC_FSCHED]
    if p_fs > 0.0 and sc[_SC_FCINF] > 0.0:
        r_f = _rho(t_rel, ch[0, 0], ch[0, 1], ch[0, 2], ch[0, 3]) / ch[0, 5]
        fc = min(sc[_SC_FCINF] * r_f**p_fs, sc[_SC_FCMAX])
        a_f = 1.0 - np.exp(-2.0 * np.pi * fc * sc[_SC_DT])
        blag = sc[_SC_FBLAG]
        if blag > 0.0:
            f_gain = (blag + 1.0 / (2.0 * np.pi * sc[_SC_FCINF])) / (blag + 1.0 / (2.0 * np.pi * fc))
    f = s2[_S_FF] + a_f * (u[i_f] - s2[_S_FF])
    s2[_S_FF] = f
    zf = np.empty(n)
    for i in range(n):
        zm = u[8 + vidx[i]] if i < nv else u[14 + nj + (i - nv)]
        zf[i] = s2[_S_HEAD + i] + a_v * (zm - s2[_S_HEAD + i])
        s2[_S_HEAD + i] = zf[i]

    # --- 3. kinematics (eq. 1), restricted to the controlled DoFs
    R_wb = _quat_to_rot(u[4:8])
    q = u[14 : 14 + nj].copy()
    Jfull, p_bt, R_bt = _jacobian_kernel(dh, r_b0, R_b0, R_nt, R_wb, q)
    J = np.empty((6, n))
    for i in range(6):
        for k in range(nv):
            J[i, k] = Jfull[i, vidx[k]]
        for k in range(nj):
            J[i, nv + k] = Jfull[i, 6 + k]
    p_tool = np.empty(3)
    R_e = np.zeros((3, 3))
    for i in range(3):
        p_tool[i] = u[1 + i] + R_wb[i, 0] * p_bt[0] + R_wb[i, 1] * p_bt[1] + R_wb[i, 2] * p_bt[2]
        for j in range(3):
            for k in range(3):
                R_e[i, j] += R_wb[i, k] * R_bt[k, j]
    R_d = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_d[i, j] = u[i_r + 6 + 3 * i + j]
    # pose filter (a = 1: none): on the tool position and, on SO(3), its rotation
    a_p = sc[_SC_AP]
    if a_p < 1.0:
        if s2[_S_PINIT] == 0.0:
            s2[_S_PINIT] = 1.0
            for i in range(3):
                s2[_S_PF + i] = p_tool[i]
                for j in range(3):
                    s2[_S_RF + 3 * i + j] = R_e[i, j]
        R_f = np.empty((3, 3))
        for i in range(3):
            s2[_S_PF + i] += a_p * (p_tool[i] - s2[_S_PF + i])
            p_tool[i] = s2[_S_PF + i]
            for j in range(3):
                R_f[i, j] = s2[_S_RF + 3 * i + j]
        R_e = _rot_filter(R_f, R_e, a_p)
        for i in range(3):
            for j in range(3):
                s2[_S_RF + 3 * i + j] = R_e[i, j]

    # --- 4. first-level errors (eq. 8), envelopes (12), xi (14), eps (13)
    e = np.empty(6)
    e[0] = f - u[i_r]
    e[1] = p_tool[1] - u[i_r + 2]
    e[2] = p_tool[2] - u[i_r + 3]
    eo = _orientation_error(R_e, R_d)
    e[3] = eo[0]
    e[4] = eo[1]
    e[5] = eo[2]
    rho = np.empty(6)
    xi = np.empty(6)
    eps = np.empty(6)
    for i in range(6):
        Ml, Mu = ch[i, 0], ch[i, 1]
        rho[i] = _rho(t_rel, Ml, Mu, ch[i, 2], ch[i, 3])
        xi[i] = e[i] / rho[i]
        if not (xi[i] > -Ml and xi[i] < Mu) and code < 0:
            code = i
            bval = xi[i]
        # telemetry only: eps of xi pulled just inside its set (finite, saturated)
        xc = min(max(xi[i], -Ml * (1.0 - 1e-9)), Mu * (1.0 - 1e-9))
        eps[i] = _epsilon(xc, Ml, Mu)
    cos_rel = 0.5 * (R_e[0, 0] * R_d[0, 0] + R_e[1, 0] * R_d[1, 0] + R_e[2, 0] * R_d[2, 0]
                     + R_e[0, 1] * R_d[0, 1] + R_e[1, 1] * R_d[1, 1] + R_e[2, 1] * R_d[2, 1]
                     + R_e[0, 2] * R_d[0, 2] + R_e[1, 2] * R_d[1, 2] + R_e[2, 2] * R_d[2, 2] - 1.0)
    if code < 0 and not (cos_rel > _COS_ORIENT_MIN):
        code = _CODE_ORIENT
        bval = cos_rel

    winv = dv[:, _DV_WINV]
    zr = np.zeros(n)
    tau = np.zeros(n)
    tracking = s2[_S_MODE] == 0.0 and code < 0
    if tracking:
        # --- 5. level I: eq. (15) and (18)
        corrected = sc[_SC_CORRECTED] > 0.5
        ff = sc[_SC_FF] > 0.5
        pw = sc[_SC_CPOLE]
        v = np.empty(6)
        for i in range(6):
            Ml, Mu = ch[i, 0], ch[i, 1]
            Ri = _R_corrected(xi[i], Ml, Mu) if corrected else _R_printed(xi[i], Ml, Mu)
            # eq. (15): k / rho; schedule p: k rho^p / rho_min^(1+p) (p = 1: the same pole at every t)
            gi = ch[i, 4] / rho[i] if pw == -1.0 else ch[i, 4] * (rho[i] / ch[i, 5]) ** pw / ch[i, 5]
            if i == 0:
                gi *= f_gain
            v[i] = -gi * Ri * _epsilon(xi[i], Ml, Mu)
        xr = np.empty(6)
        xr[0] = v[0]
        xr[1] = v[1]
        xr[2] = v[2]
        if ff:
            xr[1] += u[i_r + 4]
            xr[2] += u[i_r + 5]
            # force-rate feed-forward through the stiffness *bound* (hardened option, gain 1/dPhi_bound):
            # it under-feeds whenever the panel is softer than the bound, never over-feeds
            xr[0] += sc[_SC_KFFF] * u[i_r + 1]
        L = _L_matrix(R_e, R_d)
        vo = v[3:6].copy()
        if corrected:
            A3 = L.T.copy()
            if ff:
                for i in range(3):
                    vo[i] += L[i, 0] * u[i_r + 15] + L[i, 1] * u[i_r + 16] + L[i, 2] * u[i_r + 17]
        else:
            A3 = L
        w_r, ok3 = _solve3(A3, vo)
        xr[3] = w_r[0]
        xr[4] = w_r[1]
        xr[5] = w_r[2]
        # null-space task: joint limits (gradient of H) and vehicle levelling
        z0 = np.zeros(n)
        k_jl = sc[_SC_KJL]
        for j in range(nj):
            mid = 0.5 * (qlim[j, 0] + qlim[j, 1])
            half = 0.5 * (qlim[j, 1] - qlim[j, 0])
            z0[nv + j] = -k_jl * (q[j] - mid) / (half * half)
        k_lev = sc[_SC_KLEV]
        if k_lev > 0.0:
            phi = np.arctan2(R_wb[2, 1], R_wb[2, 2])
            theta = -np.arcsin(min(max(R_wb[2, 0], -1.0), 1.0))
            for k in range(nv):
                if vidx[k] == 3:
                    z0[k] = -k_lev * phi
                elif vidx[k] == 4:
                    z0[k] = -k_lev * theta
        zr, okw = _weighted_least_norm(J, winv, xr, z0)
        # posture task (hardened option): the arm back to its nominal posture through its own
        # null-space projector I - J#_W2 J, W2 making the vehicle the cheap DoFs, so the vehicle
        # takes over the slow part of the motion while the tool stays put (J (I - J#_W2 J) = 0)
        k_post = sc[_SC_KPOST]
        if k_post > 0.0 and okw:
            zp = np.zeros(n)
            for j in range(nj):
                zp[nv + j] = -k_post * (q[j] - s2[_S_HEAD + 3 * n + j])
            zpn, okp = _weighted_least_norm(J, dv[:, _DV_WINV2], np.zeros(6), zp)
            if okp:
                for i in range(n):
                    zr[i] += zpn[i]
            okw = okp
        finite = ok3 and okw
        for i in range(n):
            if not np.isfinite(zr[i]):
                finite = False
        if not finite:
            code = _CODE_NUMERIC
            bval = 0.0
            tracking = False
            for i in range(n):
                zr[i] = 0.0
        elif sc[_SC_VCOMP] > 0.0 and nv > 0:
            # vehicle-motion compensation (hardened option): the arm also cancels the tool motion the
            # vehicle's *measured* velocity error causes, J_a d = -J_v (zeta_v - zeta_r,v), in the
            # least-squares sense with row weights ch[:, 8] (the force row first); kinematics only
            rv = np.zeros(6)
            for i in range(6):
                for k in range(nv):
                    rv[i] += J[i, k] * (zf[k] - zr[k])
            A = np.zeros((nj, nj))
            b = np.zeros(nj)
            for a_ in range(nj):
                for c_ in range(nj):
                    acc = 0.0
                    for i in range(6):
                        acc += J[i, nv + a_] * ch[i, 6] * J[i, nv + c_]
                    A[a_, c_] = acc
                A[a_, a_] += 1e-9
                for i in range(6):
                    b[a_] -= J[i, nv + a_] * ch[i, 6] * rv[i]
            dq, okc = _solve_spd(A, b)
            if okc:
                g_c = sc[_SC_VCOMP]
                for j in range(nj):
                    zr[nv + j] += g_c * dq[j]
    # --- 6. level II: eqs. (19)-(25) (evaluated for telemetry in every mode)
    ez = np.empty(n)
    rz = np.empty(n)
    xz = np.empty(n)
    for i in range(n):
        rz[i] = _rho_zeta(t_rel, s2[_S_HEAD + n + i], dv[i, _DV_RINF], dv[i, _DV_DECAY])
    if tracking:
        for i in range(n):
            ez[i] = zf[i] - zr[i]
            xz[i] = ez[i] / rz[i]
            if not (abs(xz[i]) < 1.0) and code < 0:
                code = 6 + i
                bval = xz[i]
        if code < 0:
            pz = sc[_SC_CPOLEZ]
            cff = sc[_SC_CFF] * f  # contact feed-forward J^T [f n_s; 0] (hardened option)
            dt = sc[_SC_DT]
            for i in range(n):
                ri = dv[i, _DV_RINF]
                gi = dv[i, _DV_K] / rz[i] if pz == -1.0 else dv[i, _DV_K] * (rz[i] / ri) ** pz / ri
                # integral action (hardened option): a bounded estimate of the slowly varying load
                # (current drag, buoyancy, friction) added to eq. (24); bounded, it enters the proof
                # like delta (docs/method.md)
                d_hat = s2[_S_HEAD + 2 * n + i]
                tau[i] = -gi * _R_zeta(xz[i]) * _epsilon_zeta(xz[i]) + cff * J[0, i] + d_hat
                if not np.isfinite(tau[i]):
                    code = _CODE_NUMERIC
                    bval = 0.0
                ki = dv[i, _DV_KI]
                if ki > 0.0:
                    dn = d_hat - dt * ki * ez[i]
                    lim = dv[i, _DV_ILIM]
                    dn = _clip(dn, lim)
                    # conditional integration: no wind-up while the effort is at its limit
                    tm = dv[i, _DV_TMAX]
                    if not ((tau[i] >= tm and dn > d_hat) or (tau[i] <= -tm and dn < d_hat)):
                        s2[_S_HEAD + 2 * n + i] = dn
    # --- 7. latch the first breach
    if s2[_S_MODE] == 0.0 and code >= 0:
        s2[_S_MODE] = 1.0
        s2[_S_BT] = t
        s2[_S_BCODE] = code
        # the offending value stays finite in the state (e / rho of a huge finite e overflows)
        s2[_S_BVAL] = min(max(bval, -1e300), 1e300) if not np.isnan(bval) else 0.0
        out[o_new] = 1.0
    # --- 8. safe behaviour
    if s2[_S_MODE] != 0.0:
        action = sc[_SC_ACTION]
        for i in range(n):
            zr[i] = 0.0
            tau[i] = 0.0
        if action < 1.5:  # hold or retract
            if action > 0.5 and s2[_S_RDONE] == 0.0:
                if f <= sc[_SC_FMIN] + sc[_SC_FTOL]:
                    s2[_S_RDONE] = 1.0
                else:
                    xr = np.zeros(6)
                    for i in range(3):
                        xr[i] = -sc[_SC_VRET] * R_e[i, 0]  # back away along the approach axis n_e
                    zr, okw = _weighted_least_norm(J, winv, xr, np.zeros(n))
                    if not okw:
                        zr = np.zeros(n)
            frac = sc[_SC_FRAC]
            for i in range(n):
                tau[i] = _clip(-dv[i, _DV_GSAFE] * (zf[i] - zr[i]), frac * dv[i, _DV_TMAX])
                if not np.isfinite(tau[i]):
                    tau[i] = 0.0
        for i in range(n):
            ez[i] = zf[i] - zr[i]
            xz[i] = ez[i] / rz[i]
    # --- 9. clamp and scatter into [F_body, T_body, tau_joints]
    for i in range(n):
        ti = _clip(tau[i], dv[i, _DV_TMAX])
        if not np.isfinite(ti):
            ti = 0.0
        if i < nv:
            out[vidx[i]] = ti
        else:
            out[6 + i - nv] = ti
    for i in range(6):
        out[o_e + i] = e[i]
        out[o_rho + i] = rho[i]
        out[o_xi + i] = xi[i]
        out[o_eps + i] = eps[i]
    for i in range(n):
        out[o_ez + i] = ez[i]
        out[o_rz + i] = rz[i]
        out[o_xz + i] = xz[i]
        out[o_zr + i] = zr[i]
    out[o_ff] = f
    # telemetry stays finite (xi of a huge error is huge but finite; guard the rest)
    for i in range(nfull, out.shape[0]):
        if not np.isfinite(out[i]):
            out[i] = 0.0
    return out, s2


# ----------------------------------------------------------------------------------------------
# dataclasses


def default_pinv_weights(kin: ArmKinematics, vehicle_dofs=(0, 1, 2, 3, 4, 5), vehicle_cost: float = 10.0,
                         reach_m: float | None = None, lever_m: float | None = None) -> np.ndarray:
    """W of the weighted pseudo-inverse (hardened mode): J# minimises zeta^T W zeta.

    Metres and radians are made comparable by the length each rate moves the tool with: a joint
    rate of 1 rad/s moves it by about the arm's reach (``reach_m``, default the DH lengths' sum,
    0.327 m), a vehicle rotation of 1 rad/s by the lever from CO to the tool (``lever_m``, default
    |r_body_tool| at q = 0, 0.62 m for the paper's UVMS). The vehicle is ``vehicle_cost`` (10)
    times dearer than the arm for the same tool motion: it is some 25 times heavier with its added
    mass and its thrusters lag. So W = c diag(1, 1, 1, l_v^2, l_v^2, l_v^2) on the body DoFs
    (restricted to ``vehicle_dofs``) and diag(l_a^2, ...) on the joints.
    """
    from .kinematics import tool_pose_body

    la = kin.reach_m if reach_m is None else float(reach_m)
    lv = float(np.linalg.norm(tool_pose_body(kin, np.zeros(kin.n_joints))[0])) if lever_m is None else float(lever_m)
    wv = np.array([1.0, 1.0, 1.0, lv * lv, lv * lv, lv * lv]) * vehicle_cost
    return np.concatenate([wv[list(vehicle_dofs)], np.full(kin.n_joints, la * la)])


def default_posture_weights(kin: ArmKinematics, vehicle_dofs=(0, 1, 2, 3, 4, 5), arm_cost: float = 100.0,
                            reach_m: float | None = None, lever_m: float | None = None) -> np.ndarray:
    """W2 of the posture task's null-space projector I - J#_W2 J (hardened mode).

    The same length scales as ``default_pinv_weights`` but the other way round: the arm is
    ``arm_cost`` (100) times dearer than the vehicle, so the motion that keeps the tool still while
    the joints return to their nominal posture is carried by the vehicle.
    """
    from .kinematics import tool_pose_body

    la = kin.reach_m if reach_m is None else float(reach_m)
    lv = float(np.linalg.norm(tool_pose_body(kin, np.zeros(kin.n_joints))[0])) if lever_m is None else float(lever_m)
    wv = np.array([1.0, 1.0, 1.0, lv * lv, lv * lv, lv * lv])
    return np.concatenate([wv[list(vehicle_dofs)], np.full(kin.n_joints, arm_cost * la * la)])


def _vec(x, n: int, name: str, positive: bool = True) -> np.ndarray:
    a = np.array(x, dtype=np.float64, copy=True)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"PPCParams.{name}: expected {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or (positive and not np.all(a > 0)):
        raise ValueError(f"PPCParams.{name}: must be finite{' and > 0' if positive else ''}, got {a}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PPCParams:
    """Parameters of the PPC law. Channel arrays are (6,) in the order (f, y, z, o1, o2, o3);
    per-DoF arrays are (n,) over zeta = [nu_body[vehicle_dofs], qd_joints]; scalars broadcast.

    kin : the arm's kinematics (no dynamics).
    tau_max : (n,) N for the vehicle forces, N m for the vehicle torques and the joints; every
        effort is clamped to +-tau_max.
    mode : "paper" (eqs. 8-25 literally) or "hardened" (module docstring).
    vehicle_dofs : indices into nu_body = [u, v, w, p, q, r] of the controlled body DoFs
        (all six for paper-auv, (0, 1, 2, 5) for the 4-DoF tank ROV).
    dt_s : s, the control period (filter discretisation).
    M_lower, M_upper : (6,) envelope factors of eq. (11), in N (force), m (position), 1 (orientation).
    rho_inf : (6,) same units, eq. (12)'s rho_i^inf (the steady band is rho_inf / max M times M).
    decay : (6,) 1/s, eq. (12)'s l_i.
    k : (6,) gains of eq. (15): k_f in m/(N s) (rho_f is normalised), the others in 1/s ... per
        unit of the transformed error; table 4 scenario: 0.2 each.
    rho_zeta0, rho_zeta_inf : (n,) m/s or rad/s, eq. (20); decay_zeta : (n,) 1/s.
    K_zeta : (n,) N or N m, eq. (24) (paper: 2).
    pinv_weights : (n,) W of the weighted pseudo-inverse; None = mode default (paper: identity,
        hardened: ``default_pinv_weights``).
    joint_limit_gain : rad^2/s, k_jl of the null-space task zeta_0 = -k_jl dH/dq.
    level_gain : 1/s, the vehicle levelling task on roll/pitch; None = mode default (paper 0, hardened 0.3).
    force_filter_hz, velocity_filter_hz, pose_filter_hz : Hz, low-pass cut-offs (0 = off) on the
        force, on zeta and on the tool pose (position, and rotation on SO(3)); None = mode default
        (paper: off; hardened: 20, 200, 20 Hz: the level-II law is a proportional velocity loop, so
        lag on zeta costs directly; multiplicative velocity noise is small at contact-task speeds).
    feedforward : feed the path/orientation reference rates forward; None = mode default.
    auto_rho_zeta0 : rho_zeta0 = max(given, 1.5 |e_zeta(0)| + rho_zeta0_margin) at init; None = mode default.
    gain_schedule, gain_schedule_zeta : p in [-1, 1]: the factor k/rho(t) of (15) becomes
        k (rho/rho_min)^p / rho_min, and K_zeta/rho_zeta(t) of (24) becomes
        K_zeta (rho_zeta/rho_zeta_inf)^p / rho_zeta_inf. p = -1 is the paper; p = 1 keeps the
        linearised poles at their designed (steady-envelope) value at every t instead of ~1/rho^2
        slower while the envelope is wide. None = mode default (paper -1, hardened 1).
    contact_feedforward : add J^T [f_filt n_s; 0] to tau (the measured contact wrench's load, eq. 7's
        J^T lambda, from a measurement and the kinematics only); None = mode default (hardened on).
    rho_zeta0_margin : (n,) m/s or rad/s.
    breach_action : "hold" | "retract" | "disarm".
    force_min_N : N, the contact floor (retract stops at force_min_N + retract_force_tol_N).
    retract_speed_mps : m/s; retract_force_tol_N : N.
    safe_gain : (n,) N/(m/s) or N m/(rad/s) of the safe damping loop; None = 2 K_zeta / rho_zeta_inf^2.
    safe_effort_fraction : the safe loop's effort is clipped at this fraction of tau_max.
    integral_gain : (n,) N/(m/s)/s or N m/(rad/s)/s: level-II integral action, a bounded load
        estimate d_hat -= T k_I e_zeta added to eq. (24)'s effort (0 = off, the default; the design
        assistant sets it in hardened mode). integral_limit : (n,) |d_hat| bound, N or N m; None =
        0.5 tau_max.
    vehicle_compensation : in [0, 1]; the arm's reference also cancels (this fraction of) the tool
        motion caused by the vehicle's measured velocity error e_v = zeta_v - zeta_r,v: zeta_r,arm
        += d with J_arm d = -J_veh e_v solved in the least-squares sense with row weights
        ``compensation_row_weights`` (6,) (default the force row 100, position 1, orientation 0.1:
        rad/s weighed like m/s at a 0.3 m lever). 0 = off, the default; hardened design: 1.
    posture_gain : 1/s, the null-space posture task zeta_0 = -k (q - q_nom) on the joints, through
        its own projector I - J#_W2 J (0 = off, the default). posture_target : (n_j,) rad, q_nom;
        None = the posture at ``ppc_init``. posture_weights : (n,) W2; None = ``default_posture_weights``
        (the vehicle cheap: it takes over the arm's displacement slowly).
    force_filter_schedule : p >= 0; p > 0 makes the force filter's cut-off
        force_filter_hz (rho_f / rho_f,min)^p, capped at force_filter_max_hz (None: 0.1 / dt_s),
        so its noise stays in a fixed ratio to the envelope's width (0 = a fixed cut-off, default).
    force_base_lag_s : s, the force loop's lag without the filter (T + inner loop, from the design);
        > 0 scales the force gain by (lag + filter lag at steady) / (lag + filter lag now) so that
        the pole-times-lag stays at its design value while the filter is scheduled (0 = off).
    force_rate_feedforward_mpN : m/N, xdot_r,x += this times fdot_d (with ``feedforward``); the design
        assistant sets 1/dPhi_bound (the stiffness bound), which under-feeds a softer panel and never
        over-feeds (0 = off, the default).
    """

    kin: ArmKinematics
    tau_max: np.ndarray
    mode: Mode = "hardened"
    vehicle_dofs: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    dt_s: float = 1e-3
    M_lower: np.ndarray = (3.9, 0.2, 0.2, 0.3, 0.3, 0.3)
    M_upper: np.ndarray = (1.0, 0.2, 0.2, 0.3, 0.3, 0.3)
    rho_inf: np.ndarray = (0.4, 0.03, 0.03, 0.07, 0.07, 0.07)
    decay: np.ndarray = 2.0
    k: np.ndarray = 0.2
    rho_zeta0: np.ndarray = 1.0
    rho_zeta_inf: np.ndarray = 0.1
    decay_zeta: np.ndarray = 0.5
    K_zeta: np.ndarray = 2.0
    pinv_weights: np.ndarray | None = None
    joint_limit_gain: float = 0.2
    level_gain: float | None = None
    force_filter_hz: float | None = None
    velocity_filter_hz: float | None = None
    pose_filter_hz: float | None = None
    feedforward: bool | None = None
    auto_rho_zeta0: bool | None = None
    gain_schedule: float | None = None
    gain_schedule_zeta: float | None = None
    contact_feedforward: bool | None = None
    rho_zeta0_margin: np.ndarray = 0.05
    breach_action: BreachAction = "retract"
    force_min_N: float = 0.1
    retract_speed_mps: float = 0.02
    retract_force_tol_N: float = 0.05
    safe_gain: np.ndarray | None = None
    safe_effort_fraction: float = 0.5
    integral_gain: np.ndarray = 0.0
    integral_limit: np.ndarray | None = None
    vehicle_compensation: float = 0.0
    compensation_row_weights: np.ndarray = (100.0, 1.0, 1.0, 0.1, 0.1, 0.1)
    posture_gain: float = 0.0
    posture_target: np.ndarray | None = None
    posture_weights: np.ndarray | None = None
    force_filter_schedule: float = 0.0
    force_filter_max_hz: float | None = None
    force_base_lag_s: float = 0.0
    force_rate_feedforward_mpN: float = 0.0
    _sc: np.ndarray = field(init=False, repr=False, compare=False)
    _ch: np.ndarray = field(init=False, repr=False, compare=False)
    _dv: np.ndarray = field(init=False, repr=False, compare=False)
    _vidx: np.ndarray = field(init=False, repr=False, compare=False)
    _qlim: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        st = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if self.mode not in ("paper", "hardened"):
            raise ValueError(f"PPCParams.mode: 'paper' or 'hardened', got {self.mode!r}")
        if self.breach_action not in _ACTIONS:
            raise ValueError(f"PPCParams.breach_action: hold | retract | disarm, got {self.breach_action!r}")
        vd = tuple(int(i) for i in self.vehicle_dofs)
        if len(set(vd)) != len(vd) or any(i < 0 or i > 5 for i in vd) or list(vd) != sorted(vd):
            raise ValueError(f"PPCParams.vehicle_dofs: increasing distinct indices in 0..5, got {vd}")
        st("vehicle_dofs", vd)
        n = len(vd) + self.kin.n_joints
        if not (self.dt_s > 0 and np.isfinite(self.dt_s)):
            raise ValueError("PPCParams.dt_s: must be > 0")
        hard = self.mode == "hardened"
        for name in ("M_lower", "M_upper", "rho_inf", "decay", "k"):
            st(name, _vec(getattr(self, name), 6, name))
        if np.any(self.rho_inf > np.maximum(self.M_lower, self.M_upper)):
            raise ValueError("PPCParams.rho_inf: must be <= max(M_lower, M_upper) (eq. 12 decreasing)")
        for name in ("tau_max", "rho_zeta0", "rho_zeta_inf", "decay_zeta", "K_zeta", "rho_zeta0_margin"):
            st(name, _vec(getattr(self, name), n, name))
        if self.pinv_weights is None:
            st("pinv_weights", _vec(default_pinv_weights(self.kin, vd) if hard else np.ones(n), n, "pinv_weights"))
        else:
            st("pinv_weights", _vec(self.pinv_weights, n, "pinv_weights"))
        if self.safe_gain is None:
            st("safe_gain", _vec(2.0 * self.K_zeta / self.rho_zeta_inf**2, n, "safe_gain"))
        else:
            st("safe_gain", _vec(self.safe_gain, n, "safe_gain"))
        st("compensation_row_weights", _vec(self.compensation_row_weights, 6, "compensation_row_weights"))
        v = float(self.vehicle_compensation)
        if not (0.0 <= v <= 1.0):
            raise ValueError(f"PPCParams.vehicle_compensation: must be in [0, 1], got {v}")
        st("vehicle_compensation", v)
        st("integral_gain", _vec(self.integral_gain, n, "integral_gain", positive=False))
        if np.any(self.integral_gain < 0):
            raise ValueError("PPCParams.integral_gain: must be >= 0")
        st("integral_limit", _vec(0.5 * self.tau_max if self.integral_limit is None else self.integral_limit, n,
                                  "integral_limit"))
        if self.posture_target is not None:
            st("posture_target", _vec(self.posture_target, self.kin.n_joints, "posture_target", positive=False))
        st("posture_weights", _vec(default_posture_weights(self.kin, vd) if self.posture_weights is None
                                   else self.posture_weights, n, "posture_weights"))
        if self.force_filter_max_hz is None:
            st("force_filter_max_hz", 0.1 / self.dt_s)
        defaults = {"level_gain": 0.3 if hard else 0.0, "force_filter_hz": 20.0 if hard else 0.0,
                    "velocity_filter_hz": 200.0 if hard else 0.0, "pose_filter_hz": 20.0 if hard else 0.0,
                    "feedforward": hard, "auto_rho_zeta0": hard,
                    "gain_schedule": 1.0 if hard else -1.0,
                    "gain_schedule_zeta": 1.0 if hard else -1.0, "contact_feedforward": hard}
        for name, d in defaults.items():
            if getattr(self, name) is None:
                st(name, d)
        for name in ("joint_limit_gain", "level_gain", "force_filter_hz", "velocity_filter_hz", "pose_filter_hz",
                     "retract_speed_mps", "retract_force_tol_N", "force_min_N", "posture_gain",
                     "force_filter_schedule", "force_filter_max_hz", "force_base_lag_s",
                     "force_rate_feedforward_mpN"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"PPCParams.{name}: must be finite and >= 0, got {v}")
            st(name, v)
        if not (0.0 < self.safe_effort_fraction <= 1.0):
            raise ValueError("PPCParams.safe_effort_fraction: must be in (0, 1]")

        def alpha(fc: float) -> float:  # exact ZOH discretisation of 1/(1 + s/(2 pi fc))
            return 1.0 if fc <= 0 else float(1.0 - np.exp(-2.0 * np.pi * fc * self.dt_s))

        sc = np.zeros(_N_SC)
        sc[_SC_CORRECTED] = 1.0 if hard else 0.0
        sc[_SC_FF] = 1.0 if self.feedforward else 0.0
        sc[_SC_AF] = alpha(self.force_filter_hz)
        sc[_SC_AV] = alpha(self.velocity_filter_hz)
        sc[_SC_AP] = alpha(self.pose_filter_hz)
        sc[_SC_KJL] = self.joint_limit_gain
        sc[_SC_KLEV] = self.level_gain
        sc[_SC_FMIN] = self.force_min_N
        sc[_SC_VRET] = self.retract_speed_mps
        sc[_SC_FRAC] = self.safe_effort_fraction
        sc[_SC_ACTION] = _ACTIONS[self.breach_action]
        sc[_SC_FTOL] = self.retract_force_tol_N
        for name in ("gain_schedule", "gain_schedule_zeta"):
            v = float(getattr(self, name))
            if not (-1.0 <= v <= 1.0):
                raise ValueError(f"PPCParams.{name}: must be in [-1, 1], got {v}")
            st(name, v)
        sc[_SC_CPOLE] = self.gain_schedule
        sc[_SC_CFF] = 1.0 if self.contact_feedforward else 0.0
        sc[_SC_CPOLEZ] = self.gain_schedule_zeta
        sc[_SC_KPOST] = self.posture_gain
        sc[_SC_FSCHED] = self.force_filter_schedule
        sc[_SC_FCINF] = self.force_filter_hz
        sc[_SC_FCMAX] = max(self.force_filter_max_hz, self.force_filter_hz)
        sc[_SC_FBLAG] = self.force_base_lag_s
        sc[_SC_DT] = self.dt_s
        sc[_SC_KFFF] = self.force_rate_feedforward_mpN
        sc[_SC_VCOMP] = self.vehicle_compensation
        rho_min = self.rho_inf / np.maximum(self.M_lower, self.M_upper)
        ch = np.ascontiguousarray(np.stack([self.M_lower, self.M_upper, self.rho_inf, self.decay, self.k, rho_min,
                                            self.compensation_row_weights], axis=1))
        dv = np.empty((n, _N_DV))
        dv[:, _DV_RINF] = self.rho_zeta_inf
        dv[:, _DV_DECAY] = self.decay_zeta
        dv[:, _DV_K] = self.K_zeta
        dv[:, _DV_WINV] = 1.0 / self.pinv_weights
        dv[:, _DV_TMAX] = self.tau_max
        dv[:, _DV_GSAFE] = self.safe_gain
        dv[:, _DV_KI] = self.integral_gain
        dv[:, _DV_ILIM] = self.integral_limit
        dv[:, _DV_WINV2] = 1.0 / self.posture_weights
        for a in (sc, ch, dv):
            a.setflags(write=False)
        st("_sc", sc)
        st("_ch", ch)
        st("_dv", dv)
        st("_vidx", np.array(vd, dtype=np.int64))
        st("_qlim", np.ascontiguousarray(np.stack([self.kin.q_min_rad, self.kin.q_max_rad], axis=1)))

    @property
    def n(self) -> int:
        """dim(zeta) of the controlled DoFs."""
        return len(self.vehicle_dofs) + self.kin.n_joints

    @property
    def R_form(self) -> str:
        """Which eq. (16): "printed" (paper mode) or "corrected" (hardened)."""
        return "corrected" if self.mode == "hardened" else "printed"

    @property
    def L_form(self) -> str:
        """Orientation rows of (15): "L^-1" (paper, from eq. 9c) or "L^-T" (hardened, true rate)."""
        return "L^-T" if self.mode == "hardened" else "L^-1"


@dataclass(frozen=True, slots=True)
class ControllerInput:
    """What the controller measures at one sample (all SI, docs/conventions.md).

    t_s : s, sample time. p_world_vehicle_m : (3,) m, CO in world axes.
    q_world_vehicle : (4,) unit quaternion [w, x, y, z], body -> world.
    nu_body : (6,) [u, v, w (m/s), p, q, r (rad/s)] in body axes.
    q_joints_rad : (n_j,) rad; qd_joints_radps : (n_j,) rad/s.
    f_meas_N : N, measured normal contact force (positive pushing into the panel).
    """

    t_s: float
    p_world_vehicle_m: np.ndarray
    q_world_vehicle: np.ndarray
    nu_body: np.ndarray
    q_joints_rad: np.ndarray
    qd_joints_radps: np.ndarray
    f_meas_N: float


def input_field_names(n_joints: int) -> list[str]:
    """Names of the packed input elements (for the ``input:<name>`` breach channel)."""
    names = ["t_s"] + [f"p_world_vehicle_m[{i}]" for i in range(3)] + [f"q_world_vehicle[{i}]" for i in range(4)]
    names += [f"nu_body[{i}]" for i in range(6)] + [f"q_joints_rad[{i}]" for i in range(n_joints)]
    names += [f"qd_joints_radps[{i}]" for i in range(n_joints)] + ["f_meas_N", "ref.f_d_N", "ref.fdot_d_Nps"]
    names += [f"ref.p_d_m[{i}]" for i in range(2)] + [f"ref.pdot_d_mps[{i}]" for i in range(2)]
    names += [f"ref.R_world_desired[{i},{j}]" for i in range(3) for j in range(3)]
    names += [f"ref.omega_d_radps[{i}]" for i in range(3)]
    return names


def zeta_names(n: int) -> list[str]:
    """Channel names of the second level: zeta_1 .. zeta_n."""
    return [f"zeta_{i + 1}" for i in range(n)]


def _channel_name(code: int, n: int, n_joints: int) -> str:
    if code < 6:
        return CHANNELS[code]
    if code < 6 + n:
        return f"zeta_{code - 5}"
    if code == _CODE_NUMERIC:
        return "numeric"
    if code == _CODE_ORIENT:
        return "orientation"
    if code >= _CODE_INPUT0:
        names = input_field_names(n_joints)
        k = code - _CODE_INPUT0
        return "input:" + (names[k] if k < len(names) else str(k))
    return f"code{code}"


@dataclass(frozen=True, slots=True)
class Breach:
    """The first breach: when (s, controller clock), which channel, and the offending value
    (xi or xi_zeta for an envelope; cos of the relative angle for ``orientation``; 0 otherwise)."""

    t_s: float
    channel: str
    value: float


@dataclass(frozen=True)
class PPCState:
    """The controller's memory, one packed read-only float64 vector (``vec``), n = dim(zeta).

    Layout: [t0_s, t_last_s, f_filt_N, mode (0 tracking, 1 breach-safe), breach_t_s,
    breach_code (-1 none), breach_value, retract_done, pose_filter_started, p_tool_filt (3),
    R_tool_filt (9, row-major), zeta_filt (n), rho_zeta0 (n), load_estimate (n), q_nominal (n_j)].
    """

    vec: np.ndarray
    n_joints: int

    @property
    def n(self) -> int:
        return (self.vec.shape[0] - _S_HEAD - self.n_joints) // 3

    @property
    def t0_s(self) -> float:
        """The time of ``ppc_init``: the envelopes' t = 0."""
        return float(self.vec[_S_T0])

    @property
    def f_filt_N(self) -> float:
        return float(self.vec[_S_FF])

    @property
    def zeta_filt(self) -> np.ndarray:
        return self.vec[_S_HEAD : _S_HEAD + self.n]

    @property
    def rho_zeta0(self) -> np.ndarray:
        """rho_zeta(0) per DoF as resolved at init (m/s, rad/s)."""
        return self.vec[_S_HEAD + self.n : _S_HEAD + 2 * self.n]

    @property
    def load_estimate(self) -> np.ndarray:
        """The level-II integral's load estimate per DoF (N, N m; zero without integral action)."""
        return self.vec[_S_HEAD + 2 * self.n : _S_HEAD + 3 * self.n]

    @property
    def q_nominal(self) -> np.ndarray:
        """The posture task's target (rad): ``PPCParams.posture_target`` or q at ``ppc_init``."""
        return self.vec[_S_HEAD + 3 * self.n : _S_HEAD + 3 * self.n + self.n_joints]

    @property
    def mode(self) -> str:
        return "tracking" if self.vec[_S_MODE] == 0.0 else "breach-safe"

    @property
    def armed(self) -> bool:
        """True while the PPC law is in charge (no breach latched)."""
        return self.vec[_S_MODE] == 0.0

    @property
    def retract_done(self) -> bool:
        return bool(self.vec[_S_RDONE])

    @property
    def breach(self) -> Breach | None:
        code = int(self.vec[_S_BCODE])
        if code < 0:
            return None
        return Breach(float(self.vec[_S_BT]), _channel_name(code, self.n, self.n_joints), float(self.vec[_S_BVAL]))


@dataclass(slots=True)
class Telemetry:
    """What one step reports (a plain record, not frozen: it is built at every step and frozen
    dataclasses cost ~0.3 us per field to construct). Arrays are read-only views.

    t_s : s. e, rho, xi, eps : (6,) eqs. (8), (12), (14), (13) in the order (f, y, z, o1, o2, o3)
    (eps is evaluated on xi pulled just inside its set, so it stays finite after a breach).
    e_zeta, rho_zeta, xi_zeta, zeta_r : (n,) eqs. (19), (20), (23), (18) (zeta_r of the safe
    behaviour after a breach). f_filt_N : N, the force that entered the law.
    breach : a breach is latched; new_breach : it was latched at this step; breach_t_s,
    breach_channel, breach_value : the first breach (None if none). mode : "tracking" | "breach-safe".
    """

    t_s: float
    e: np.ndarray
    rho: np.ndarray
    xi: np.ndarray
    eps: np.ndarray
    e_zeta: np.ndarray
    rho_zeta: np.ndarray
    xi_zeta: np.ndarray
    zeta_r: np.ndarray
    f_filt_N: float
    breach: bool
    new_breach: bool
    breach_t_s: float | None
    breach_channel: str | None
    breach_value: float | None
    mode: str


# ----------------------------------------------------------------------------------------------
# public API


def _pack(inp: ControllerInput, ref: Reference) -> np.ndarray:
    return np.concatenate(
        (
            (inp.t_s,), inp.p_world_vehicle_m, inp.q_world_vehicle, inp.nu_body, inp.q_joints_rad,
            inp.qd_joints_radps, (inp.f_meas_N, ref.f_d_N, ref.fdot_d_Nps), ref.p_d_m, ref.pdot_d_mps,
            np.ravel(ref.R_world_desired), ref.omega_d_radps,
        ),
        dtype=np.float64,
        casting="unsafe",
    )


def _run(params: PPCParams, svec: np.ndarray, u: np.ndarray):
    kin = params.kin
    if u.shape[0] != 33 + 2 * kin.n_joints:
        raise ValueError(f"ControllerInput/Reference: wrong sizes (packed {u.shape[0]}, expected {33 + 2 * kin.n_joints})")
    return _ppc_kernel(params._sc, params._ch, params._dv, params._vidx, kin.dh, kin.r_body_arm0_m,
                       kin.R_body_arm0, kin.R_link4_tool, params._qlim, u, svec)


def _telemetry(params: PPCParams, out: np.ndarray, state: PPCState, t_s: float) -> Telemetry:
    out.setflags(write=False)
    n = params.n
    a = 6 + params.kin.n_joints
    b = state.breach
    return Telemetry(
        t_s, out[a : a + 6], out[a + 6 : a + 12], out[a + 12 : a + 18], out[a + 18 : a + 24],
        out[a + 24 : a + 24 + n], out[a + 24 + n : a + 24 + 2 * n], out[a + 24 + 2 * n : a + 24 + 3 * n],
        out[a + 24 + 3 * n : a + 24 + 4 * n], float(out[a + 24 + 4 * n]), b is not None,
        bool(out[a + 25 + 4 * n]), None if b is None else b.t_s, None if b is None else b.channel,
        None if b is None else b.value, state.mode,
    )


def ppc_init(params: PPCParams, inp: ControllerInput, ref: Reference) -> PPCState:
    """The state at the first sample: envelopes start now (t0 = inp.t_s), filters at the measurement.

    Hardened (auto_rho_zeta0): rho_zeta0_i = max(given_i, 1.5 |e_zeta_i(0)| + margin_i), where
    e_zeta(0) = zeta(0) - zeta_r(0) includes the first reference velocity. Paper: rho_zeta0 as
    given; if it does not exceed |e_zeta(0)| (eq. 20's condition) the breach is latched at once.
    An initial xi outside its set, or a non-finite input, is latched as a breach too.
    """
    n, nj = params.n, params.kin.n_joints
    u = _pack(inp, ref)
    s = np.zeros(_S_HEAD + 3 * n + nj)
    t0 = float(u[0]) if np.isfinite(u[0]) else 0.0
    s[_S_T0] = t0
    s[_S_TLAST] = t0
    s[_S_BCODE] = -1.0
    f0 = u[14 + 2 * nj]
    s[_S_FF] = f0 if np.isfinite(f0) else 0.0
    zeta = np.concatenate([u[8:14][list(params.vehicle_dofs)], u[14 + nj : 14 + 2 * nj]])
    s[_S_HEAD : _S_HEAD + n] = np.where(np.isfinite(zeta), zeta, 0.0)
    r0 = slice(_S_HEAD + n, _S_HEAD + 2 * n)
    s[r0] = params.rho_zeta0
    q0 = u[14 : 14 + nj]
    qn = params.posture_target if params.posture_target is not None else np.where(np.isfinite(q0), q0, 0.0)
    s[_S_HEAD + 3 * n :] = qn
    if params.auto_rho_zeta0:
        # probe the law with unbounded velocity envelopes: e_zeta(0) of the tracking law itself
        probe = s.copy()
        probe[r0] = 1e300
        out, s_probe = _run(params, probe, u)
        if int(s_probe[_S_BCODE]) >= 0:  # first level, input or numeric: latched at init
            s_probe[r0] = params.rho_zeta0
            s_probe[_S_HEAD + 2 * n : _S_HEAD + 3 * n] = 0.0
            return PPCState(_ro(s_probe), nj)
        a = 6 + nj
        e_zeta0 = out[a + 24 : a + 24 + n]
        s[r0] = np.maximum(params.rho_zeta0, 1.5 * np.abs(e_zeta0) + params.rho_zeta0_margin)
        return PPCState(_ro(s), nj)
    out, s_probe = _run(params, s, u)
    if int(s_probe[_S_BCODE]) >= 0:  # includes rho_zeta0 <= |e_zeta(0)| (eq. 20's condition)
        s_probe[_S_HEAD + 2 * n : _S_HEAD + 3 * n] = 0.0
        return PPCState(_ro(s_probe), nj)
    return PPCState(_ro(s), nj)


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def ppc_step(params: PPCParams, state: PPCState, inp: ControllerInput, ref: Reference):
    """One control step: returns (tau (6 + n_j,), Telemetry, new PPCState).

    tau = [F_body (3, N), T_body (3, N m), tau_joints (n_j, N m)] (docs/conventions.md) with zeros on
    the body DoFs that are not controlled (``vehicle_dofs``); each controlled entry is within
    +-tau_max and finite, whatever the input.
    """
    u = _pack(inp, ref)
    out, s = _run(params, state.vec, u)
    s.setflags(write=False)
    new_state = PPCState(s, state.n_joints)
    tel = _telemetry(params, out, new_state, float(u[0]))
    return out[: 6 + params.kin.n_joints], tel, new_state
