"""The PPC law's compiled kernel (paper eqs. 8-25) and the layouts of its packed vectors.

:func:`ppc_kernel` is one control step on float64 vectors: the packed parameters (``sc``
scalars, ``ch`` the channel table, ``dv`` the per-DoF table; PPCParams packs them, controller/
ppc_params.py), the input ``u`` (InputLayout: the ControllerInput and the Reference, packed by
controller/ppc.py ``pack_input``) and the controller's memory ``s`` (MemoryLayout, the
PPCState vector); it returns the output ``out`` (OutputLayout: the effort, then the telemetry)
and the new memory. The law itself and its modes are described in controller/ppc.py.
Each layout is a NamedTuple of offsets, built inside the kernel by its compiled twin
(``*_layout_kernel``) and in Python by the plain function.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from uvms.core.linalg import cholesky_factor, cholesky_substitute, solve3, solve_spd
from uvms.core.rotations import quat_to_rot_kernel, skew_kernel

from .kinematics import _jacobian_kernel
from .performance import _rho, _rho_zeta
from .transforms import (
    _epsilon,
    _epsilon_zeta,
    _L_matrix,
    _orientation_error,
    _R_corrected,
    _R_printed,
    _R_zeta,
)

# packed scalar parameters (``sc``)
(SC_CORRECTED, SC_FF, SC_AF, SC_AV, SC_KJL, SC_KLEV, SC_FMIN, SC_VRET, SC_FRAC, SC_ACTION,
 SC_FTOL, SC_CPOLE, SC_CFF, SC_CPOLEZ, SC_AP, SC_KPOST, SC_FSCHED, SC_FCINF, SC_FCMAX, SC_FBLAG,
 SC_DT, SC_KFFF, SC_VCOMP) = range(23)
N_SC = 23
# packed per-DoF parameters (columns of ``dv``, one row per entry of zeta)
DV_RINF, DV_DECAY, DV_K, DV_WINV, DV_TMAX, DV_GSAFE, DV_KI, DV_ILIM, DV_WINV2 = range(9)
N_DV = 9
# the channel table (columns of ``ch``, one row per channel f, y, z, o1, o2, o3): M_lower, M_upper,
# rho_inf, decay, k, rho_min = rho_inf / max(M), the compensation's row weight
CH_ML, CH_MU, CH_RINF, CH_DECAY, CH_K, CH_RMIN, CH_WROW = range(7)
N_CH = 7
# breach codes: 0..5 first level, 6..6+n-1 zeta, CODE_INPUT0 + k input element k of u
CODE_NUMERIC, CODE_ORIENT, CODE_INPUT0 = 200, 201, 100
# orientation: refuse relative rotations beyond 90 deg (cos <= 0), where L (10) is singular
COS_ORIENT_MIN = 0.0
# relative pivot tolerance of the SPD solves (uvms.core.linalg.cholesky_factor)
SPD_REL_TOL = 1e-14


class InputLayout(NamedTuple):
    """Offsets into ``u``: the ControllerInput, then the Reference (controller/ppc.py)."""

    n_joints: int
    t: int  #: t_s
    p: int  #: p_world_vehicle_m (3)
    q: int  #: q_world_vehicle (4, [w, x, y, z])
    nu: int  #: nu_body (6)
    qj: int  #: q_joints_rad (n_j)
    qjd: int  #: qd_joints_radps (n_j)
    f_meas: int  #: f_meas_N
    f_d: int  #: ref.f_d_N
    fdot_d: int  #: ref.fdot_d_Nps
    p_d: int  #: ref.p_d_m (2)
    pdot_d: int  #: ref.pdot_d_mps (2)
    R_d: int  #: ref.R_world_desired (9, row-major)
    omega_d: int  #: ref.omega_d_radps (3)
    size: int


def input_layout(n_joints: int) -> InputLayout:
    """The layout of ``u`` for ``n_joints`` joints."""
    nj = n_joints
    return InputLayout(nj, 0, 1, 4, 8, 14, 14 + nj, 14 + 2 * nj, 15 + 2 * nj, 16 + 2 * nj,
                       17 + 2 * nj, 19 + 2 * nj, 21 + 2 * nj, 30 + 2 * nj, 33 + 2 * nj)


class OutputLayout(NamedTuple):
    """Offsets into ``out``: the effort, then the telemetry (n = dim(zeta))."""

    n_joints: int
    n: int
    tau: int  #: [F_body, T_body, tau_joints] (6 + n_j)
    e: int  #: eq. (8) (6)
    rho: int  #: eq. (12) (6)
    xi: int  #: eq. (14) (6)
    eps: int  #: eq. (13) of xi pulled just inside its set (6)
    e_zeta: int  #: eq. (19) (n)
    rho_zeta: int  #: eq. (20) (n)
    xi_zeta: int  #: eq. (23) (n)
    zeta_r: int  #: eq. (18) (n)
    f_filt: int  #: the force that entered the law
    new_breach: int  #: 1 if a breach was latched at this step
    size: int


def output_layout(n_joints: int, n: int) -> OutputLayout:
    """The layout of ``out`` for ``n_joints`` joints and n = dim(zeta)."""
    e = 6 + n_joints
    ez = e + 24
    return OutputLayout(n_joints, n, 0, e, e + 6, e + 12, e + 18, ez, ez + n, ez + 2 * n,
                        ez + 3 * n, ez + 4 * n, ez + 4 * n + 1, ez + 4 * n + 2)


class MemoryLayout(NamedTuple):
    """Offsets into ``s``, the controller's memory (PPCState.vec; n = dim(zeta))."""

    n: int
    n_joints: int
    t0: int  #: t0_s, the envelopes' t = 0
    t_last: int  #: the last sample's time
    f_filt: int  #: filtered force, N
    mode: int  #: 0 tracking, 1 breach-safe
    breach_t: int  #: breach_t_s
    breach_code: int  #: -1 none, else the channel's code
    breach_value: int
    retract_done: int
    pose_started: int  #: the pose filter has its first sample
    p_filt: int  #: filtered tool position (3), world, m
    R_filt: int  #: filtered tool rotation (9, row-major)
    zeta_filt: int  #: (n)
    rho_zeta0: int  #: (n)
    load_estimate: int  #: (n)
    q_nominal: int  #: (n_j)
    size: int


def memory_layout(n: int, n_joints: int) -> MemoryLayout:
    """The layout of the memory for n = dim(zeta) and ``n_joints`` joints."""
    head = 21
    return MemoryLayout(n, n_joints, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, head, head + n,
                        head + 2 * n, head + 3 * n, head + 3 * n + n_joints)


# the same functions, compiled: the kernel builds its layouts from its arrays' sizes
input_layout_kernel = nb.njit(cache=True)(input_layout)
output_layout_kernel = nb.njit(cache=True)(output_layout)
memory_layout_kernel = nb.njit(cache=True)(memory_layout)


@nb.njit(cache=True, error_model="numpy")
def weighted_least_norm(J, winv, xdot, zeta0):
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
    C = np.zeros((m, m))
    if not cholesky_factor(A, C, SPD_REL_TOL):
        return zeta0 * 0.0, False
    y = np.empty(m)  # A y = r
    cholesky_substitute(C, r, y, np.empty(m))
    z = zeta0.copy()
    for k in range(n):
        s = 0.0
        for i in range(m):
            s += J[i, k] * y[i]
        z[k] += winv[k] * s
    return z, True


@nb.njit(cache=True, error_model="numpy")
def rot_filter(R_f, R_m, a):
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
    S = skew_kernel(np.array([wx, wy, wz]))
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
def compensation_rates(J, zf, zr, ch, nv):
    """The vehicle-motion compensation (hardened option, docs/method.md 4.3): the joint rates dq
    (n_j,) with J_a dq = -J_v (zf_v - zr_v) in the least-squares sense, row weights ch[:, CH_WROW]
    (the force row first), a 1e-9 ridge; (dq, ok). Kinematics only; the law and the approach add
    it to their joint rates scaled by their gain."""
    nj = J.shape[1] - nv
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
                acc += J[i, nv + a_] * ch[i, CH_WROW] * J[i, nv + c_]
            A[a_, c_] = acc
        A[a_, a_] += 1e-9
        for i in range(6):
            b[a_] -= J[i, nv + a_] * ch[i, CH_WROW] * rv[i]
    return solve_spd(A, b, SPD_REL_TOL)


@nb.njit(cache=True, error_model="numpy")
def clip(x, lim):
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


@nb.njit(cache=True, error_model="numpy")
def ppc_kernel(sc, ch, dv, vidx, dh, r_b0, R_b0, R_nt, qlim, u, s):
    """One control step on packed vectors: returns (out, new_state).

    ``sc``, ``ch``, ``dv``: the packed parameters (SC_*, CH_*, DV_* indices; PPCParams packs
    them), ``vidx`` the controlled body DoFs, ``dh`` ... ``R_nt`` the arm's kinematics, ``qlim``
    (n_j, 2) its joint limits; ``u`` the input (its layout ``U``, InputLayout), ``s`` the memory (``S``,
    MemoryLayout); ``out`` is laid out by ``O`` (OutputLayout).
    """
    nj = dh.shape[0]
    nv = vidx.shape[0]
    n = nv + nj
    U = input_layout_kernel(nj)
    O = output_layout_kernel(nj, n)
    S = memory_layout_kernel(n, nj)
    out = np.zeros(O.size)
    s2 = s.copy()
    code = -1
    bval = 0.0

    # --- 1. inputs: any non-finite value (or a null quaternion) -> zero effort, breach "input"
    bad = -1
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            bad = i
            break
    iq = U.q
    if bad < 0 and (u[iq] * u[iq] + u[iq + 1] * u[iq + 1] + u[iq + 2] * u[iq + 2]
                    + u[iq + 3] * u[iq + 3]) < 1e-12:
        bad = iq
    if bad >= 0:
        if s2[S.mode] == 0.0:
            s2[S.mode] = 1.0
            s2[S.breach_t] = s2[S.t_last]
            s2[S.breach_code] = CODE_INPUT0 + bad
            s2[S.breach_value] = 0.0
            out[O.new_breach] = 1.0
        out[O.f_filt] = s2[S.f_filt]
        return out, s2
    t = u[U.t]
    s2[S.t_last] = t
    t_rel = max(t - s2[S.t0], 0.0)

    # --- 2. measurement filters (a = 1: no filter)
    a_f = sc[SC_AF]
    a_v = sc[SC_AV]
    # envelope-scheduled force filter (hardened option): cut-off fc_inf (rho_f / rho_f,min)^p, capped,
    # so that the filtered noise keeps a fixed ratio to the envelope's width; the force channel's
    # gain follows the filter's lag (constant pole-times-lag, see docs/method.md)
    f_gain = 1.0
    p_fs = sc[SC_FSCHED]
    if p_fs > 0.0 and sc[SC_FCINF] > 0.0:
        r_f = _rho(t_rel, ch[0, CH_ML], ch[0, CH_MU], ch[0, CH_RINF], ch[0, CH_DECAY]) / ch[0, CH_RMIN]
        fc = min(sc[SC_FCINF] * r_f**p_fs, sc[SC_FCMAX])
        a_f = 1.0 - np.exp(-2.0 * np.pi * fc * sc[SC_DT])
        blag = sc[SC_FBLAG]
        if blag > 0.0:
            f_gain = (blag + 1.0 / (2.0 * np.pi * sc[SC_FCINF])) / (blag + 1.0 / (2.0 * np.pi * fc))
    f = s2[S.f_filt] + a_f * (u[U.f_meas] - s2[S.f_filt])
    s2[S.f_filt] = f
    zf = np.empty(n)
    for i in range(n):
        zm = u[U.nu + vidx[i]] if i < nv else u[U.qjd + (i - nv)]
        zf[i] = s2[S.zeta_filt + i] + a_v * (zm - s2[S.zeta_filt + i])
        s2[S.zeta_filt + i] = zf[i]

    # --- 3. kinematics (eq. 1), restricted to the controlled DoFs
    R_wb = quat_to_rot_kernel(u[U.q:U.q + 4])
    q = u[U.qj:U.qj + nj].copy()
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
        p_tool[i] = u[U.p + i] + R_wb[i, 0] * p_bt[0] + R_wb[i, 1] * p_bt[1] + R_wb[i, 2] * p_bt[2]
        for j in range(3):
            for k in range(3):
                R_e[i, j] += R_wb[i, k] * R_bt[k, j]
    R_d = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_d[i, j] = u[U.R_d + 3 * i + j]
    # pose filter (a = 1: none): on the tool position and, on SO(3), its rotation
    a_p = sc[SC_AP]
    if a_p < 1.0:
        if s2[S.pose_started] == 0.0:
            s2[S.pose_started] = 1.0
            for i in range(3):
                s2[S.p_filt + i] = p_tool[i]
                for j in range(3):
                    s2[S.R_filt + 3 * i + j] = R_e[i, j]
        R_f = np.empty((3, 3))
        for i in range(3):
            s2[S.p_filt + i] += a_p * (p_tool[i] - s2[S.p_filt + i])
            p_tool[i] = s2[S.p_filt + i]
            for j in range(3):
                R_f[i, j] = s2[S.R_filt + 3 * i + j]
        R_e = rot_filter(R_f, R_e, a_p)
        for i in range(3):
            for j in range(3):
                s2[S.R_filt + 3 * i + j] = R_e[i, j]

    # --- 4. first-level errors (eq. 8), envelopes (12), xi (14), eps (13)
    e = np.empty(6)
    e[0] = f - u[U.f_d]
    e[1] = p_tool[1] - u[U.p_d]
    e[2] = p_tool[2] - u[U.p_d + 1]
    eo = _orientation_error(R_e, R_d)
    e[3] = eo[0]
    e[4] = eo[1]
    e[5] = eo[2]
    rho = np.empty(6)
    xi = np.empty(6)
    eps = np.empty(6)
    for i in range(6):
        Ml, Mu = ch[i, CH_ML], ch[i, CH_MU]
        rho[i] = _rho(t_rel, Ml, Mu, ch[i, CH_RINF], ch[i, CH_DECAY])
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
    if code < 0 and not (cos_rel > COS_ORIENT_MIN):
        code = CODE_ORIENT
        bval = cos_rel

    winv = dv[:, DV_WINV]
    zr = np.zeros(n)
    tau = np.zeros(n)
    tracking = s2[S.mode] == 0.0 and code < 0
    if tracking:
        # --- 5. level I: eq. (15) and (18)
        corrected = sc[SC_CORRECTED] > 0.5
        ff = sc[SC_FF] > 0.5
        pw = sc[SC_CPOLE]
        v = np.empty(6)
        for i in range(6):
            Ml, Mu = ch[i, CH_ML], ch[i, CH_MU]
            Ri = _R_corrected(xi[i], Ml, Mu) if corrected else _R_printed(xi[i], Ml, Mu)
            # eq. (15): k / rho; schedule p: k rho^p / rho_min^(1+p) (p = 1: the same pole at every t)
            k_i, rho_min = ch[i, CH_K], ch[i, CH_RMIN]
            gi = k_i / rho[i] if pw == -1.0 else k_i * (rho[i] / rho_min) ** pw / rho_min
            if i == 0:
                gi *= f_gain
            v[i] = -gi * Ri * _epsilon(xi[i], Ml, Mu)
        xr = np.empty(6)
        xr[0] = v[0]
        xr[1] = v[1]
        xr[2] = v[2]
        if ff:
            xr[1] += u[U.pdot_d]
            xr[2] += u[U.pdot_d + 1]
            # force-rate feed-forward through the stiffness *bound* (hardened option, gain 1/dPhi_bound):
            # it under-feeds whenever the panel is softer than the bound, never over-feeds
            xr[0] += sc[SC_KFFF] * u[U.fdot_d]
        L = _L_matrix(R_e, R_d)
        vo = v[3:6].copy()
        if corrected:
            A3 = L.T.copy()
            if ff:
                for i in range(3):
                    vo[i] += L[i, 0] * u[U.omega_d] + L[i, 1] * u[U.omega_d + 1] + L[i, 2] * u[U.omega_d + 2]
        else:
            A3 = L
        w_r, ok3 = solve3(A3, vo)
        xr[3] = w_r[0]
        xr[4] = w_r[1]
        xr[5] = w_r[2]
        # null-space task: joint limits (gradient of H) and vehicle levelling
        z0 = np.zeros(n)
        k_jl = sc[SC_KJL]
        for j in range(nj):
            mid = 0.5 * (qlim[j, 0] + qlim[j, 1])
            half = 0.5 * (qlim[j, 1] - qlim[j, 0])
            z0[nv + j] = -k_jl * (q[j] - mid) / (half * half)
        k_lev = sc[SC_KLEV]
        if k_lev > 0.0:
            phi = np.arctan2(R_wb[2, 1], R_wb[2, 2])
            theta = -np.arcsin(min(max(R_wb[2, 0], -1.0), 1.0))
            for k in range(nv):
                if vidx[k] == 3:
                    z0[k] = -k_lev * phi
                elif vidx[k] == 4:
                    z0[k] = -k_lev * theta
        zr, okw = weighted_least_norm(J, winv, xr, z0)
        # posture task (hardened option): the arm back to its nominal posture through its own
        # null-space projector I - J#_W2 J, W2 making the vehicle the cheap DoFs, so the vehicle
        # takes over the slow part of the motion while the tool stays put (J (I - J#_W2 J) = 0)
        k_post = sc[SC_KPOST]
        if k_post > 0.0 and okw:
            zp = np.zeros(n)
            for j in range(nj):
                zp[nv + j] = -k_post * (q[j] - s2[S.q_nominal + j])
            zpn, okp = weighted_least_norm(J, dv[:, DV_WINV2], np.zeros(6), zp)
            if okp:
                for i in range(n):
                    zr[i] += zpn[i]
            okw = okp
        finite = ok3 and okw
        for i in range(n):
            if not np.isfinite(zr[i]):
                finite = False
        if not finite:
            code = CODE_NUMERIC
            bval = 0.0
            tracking = False
            for i in range(n):
                zr[i] = 0.0
        elif sc[SC_VCOMP] > 0.0 and nv > 0:
            # vehicle-motion compensation (hardened option): the arm also cancels the tool motion the
            # vehicle's *measured* velocity error causes, J_a d = -J_v (zeta_v - zeta_r,v), in the
            # least-squares sense with row weights ch[:, CH_WROW] (the force row first); kinematics only
            dq, okc = compensation_rates(J, zf, zr, ch, nv)
            if okc:
                g_c = sc[SC_VCOMP]
                for j in range(nj):
                    zr[nv + j] += g_c * dq[j]
    # --- 6. level II: eqs. (19)-(25) (evaluated for telemetry in every mode)
    ez = np.empty(n)
    rz = np.empty(n)
    xz = np.empty(n)
    for i in range(n):
        rz[i] = _rho_zeta(t_rel, s2[S.rho_zeta0 + i], dv[i, DV_RINF], dv[i, DV_DECAY])
    if tracking:
        for i in range(n):
            ez[i] = zf[i] - zr[i]
            xz[i] = ez[i] / rz[i]
            if not (abs(xz[i]) < 1.0) and code < 0:
                code = 6 + i
                bval = xz[i]
        if code < 0:
            pz = sc[SC_CPOLEZ]
            cff = sc[SC_CFF] * f  # contact feed-forward J^T [f n_s; 0] (hardened option)
            dt = sc[SC_DT]
            for i in range(n):
                ri = dv[i, DV_RINF]
                gi = dv[i, DV_K] / rz[i] if pz == -1.0 else dv[i, DV_K] * (rz[i] / ri) ** pz / ri
                # integral action (hardened option): a bounded estimate of the slowly varying load
                # (current drag, buoyancy, friction) added to eq. (24); bounded, it enters the proof
                # like delta (docs/method.md)
                d_hat = s2[S.load_estimate + i]
                tau[i] = -gi * _R_zeta(xz[i]) * _epsilon_zeta(xz[i]) + cff * J[0, i] + d_hat
                if not np.isfinite(tau[i]):
                    code = CODE_NUMERIC
                    bval = 0.0
                ki = dv[i, DV_KI]
                if ki > 0.0:
                    dn = d_hat - dt * ki * ez[i]
                    lim = dv[i, DV_ILIM]
                    dn = clip(dn, lim)
                    # conditional integration: no wind-up while the effort is at its limit
                    tm = dv[i, DV_TMAX]
                    if not ((tau[i] >= tm and dn > d_hat) or (tau[i] <= -tm and dn < d_hat)):
                        s2[S.load_estimate + i] = dn
    # --- 7. latch the first breach
    if s2[S.mode] == 0.0 and code >= 0:
        s2[S.mode] = 1.0
        s2[S.breach_t] = t
        s2[S.breach_code] = code
        # the offending value stays finite in the state (e / rho of a huge finite e overflows)
        s2[S.breach_value] = min(max(bval, -1e300), 1e300) if not np.isnan(bval) else 0.0
        out[O.new_breach] = 1.0
    # --- 8. safe behaviour
    if s2[S.mode] != 0.0:
        action = sc[SC_ACTION]
        for i in range(n):
            zr[i] = 0.0
            tau[i] = 0.0
        if action < 1.5:  # hold or retract
            if action > 0.5 and s2[S.retract_done] == 0.0:
                if f <= sc[SC_FMIN] + sc[SC_FTOL]:
                    s2[S.retract_done] = 1.0
                else:
                    xr = np.zeros(6)
                    for i in range(3):
                        xr[i] = -sc[SC_VRET] * R_e[i, 0]  # back away along the approach axis n_e
                    zr, okw = weighted_least_norm(J, winv, xr, np.zeros(n))
                    if not okw:
                        zr = np.zeros(n)
            frac = sc[SC_FRAC]
            for i in range(n):
                tau[i] = clip(-dv[i, DV_GSAFE] * (zf[i] - zr[i]), frac * dv[i, DV_TMAX])
                if not np.isfinite(tau[i]):
                    tau[i] = 0.0
        for i in range(n):
            ez[i] = zf[i] - zr[i]
            xz[i] = ez[i] / rz[i]
    # --- 9. clamp and scatter into [F_body, T_body, tau_joints]
    for i in range(n):
        ti = clip(tau[i], dv[i, DV_TMAX])
        if not np.isfinite(ti):
            ti = 0.0
        if i < nv:
            out[O.tau + vidx[i]] = ti
        else:
            out[O.tau + 6 + i - nv] = ti
    for i in range(6):
        out[O.e + i] = e[i]
        out[O.rho + i] = rho[i]
        out[O.xi + i] = xi[i]
        out[O.eps + i] = eps[i]
    for i in range(n):
        out[O.e_zeta + i] = ez[i]
        out[O.rho_zeta + i] = rz[i]
        out[O.xi_zeta + i] = xz[i]
        out[O.zeta_r + i] = zr[i]
    out[O.f_filt] = f
    # telemetry stays finite (xi of a huge error is huge but finite; guard the rest)
    for i in range(O.e, O.size):
        if not np.isfinite(out[i]):
            out[i] = 0.0
    return out, s2
