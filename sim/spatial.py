"""Spatial (6D) algebra, linear first, as compiled kernels.

Twists are ``[v; w]`` and wrenches ``[F; T]`` (Fossen's ordering, see docs/conventions.md), the
transpose of Featherstone's angular-first convention; every formula below is his (Rigid Body
Dynamics Algorithms, 2008, ch. 2) with the blocks swapped accordingly.

A frame change from a parent frame P to a child frame C is stored as ``(E, p)``: ``E`` rotates
P coordinates into C coordinates (``E = R_PC^T``) and ``p`` is C's origin in P coordinates. Its
motion transform is ``X = [[E, -E S(p)], [0, E]]``; wrenches go back from C to P with ``X^T``.
These are kernels with explicit loops: they run ~10^5 times per simulated second.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def skew(d):
    """S(d) with S(d) x = d x x (the paper's S, section 2)."""
    s = np.zeros((3, 3))
    s[0, 1] = -d[2]
    s[0, 2] = d[1]
    s[1, 0] = d[2]
    s[1, 2] = -d[0]
    s[2, 0] = -d[1]
    s[2, 1] = d[0]
    return s


@njit(cache=True)
def cross3(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def motion_transform(E, p, X):
    """Fill the 6x6 motion transform X of ``(E, p)`` (linear first)."""
    for i in range(6):
        for j in range(6):
            X[i, j] = 0.0
    Sp = skew(p)
    for i in range(3):
        for j in range(3):
            X[i, j] = E[i, j]
            X[3 + i, 3 + j] = E[i, j]
            acc = 0.0
            for k in range(3):
                acc += E[i, k] * Sp[k, j]
            X[i, 3 + j] = -acc


@njit(cache=True)
def apply_motion(E, p, m, out):
    """out = X m: a twist in parent coordinates expressed in the child frame."""
    v = m[0:3]
    w = m[3:6]
    # v at the child's origin, still in parent axes: v - p x w
    t0 = v[0] - (p[1] * w[2] - p[2] * w[1])
    t1 = v[1] - (p[2] * w[0] - p[0] * w[2])
    t2 = v[2] - (p[0] * w[1] - p[1] * w[0])
    for i in range(3):
        out[i] = E[i, 0] * t0 + E[i, 1] * t1 + E[i, 2] * t2
        out[3 + i] = E[i, 0] * w[0] + E[i, 1] * w[1] + E[i, 2] * w[2]


@njit(cache=True)
def apply_force_transpose(E, p, f, out):
    """out += X^T f: a child-frame wrench moved to the parent frame (about its origin)."""
    # F_P = E^T F_C ; T_P = E^T T_C + p x F_P
    F0 = E[0, 0] * f[0] + E[1, 0] * f[1] + E[2, 0] * f[2]
    F1 = E[0, 1] * f[0] + E[1, 1] * f[1] + E[2, 1] * f[2]
    F2 = E[0, 2] * f[0] + E[1, 2] * f[1] + E[2, 2] * f[2]
    T0 = E[0, 0] * f[3] + E[1, 0] * f[4] + E[2, 0] * f[5]
    T1 = E[0, 1] * f[3] + E[1, 1] * f[4] + E[2, 1] * f[5]
    T2 = E[0, 2] * f[3] + E[1, 2] * f[4] + E[2, 2] * f[5]
    out[0] += F0
    out[1] += F1
    out[2] += F2
    out[3] += T0 + p[1] * F2 - p[2] * F1
    out[4] += T1 + p[2] * F0 - p[0] * F2
    out[5] += T2 + p[0] * F1 - p[1] * F0


@njit(cache=True)
def cross_motion(v, m, out):
    """out = v x m (Featherstone's crm, linear first): [w x m_v + v x m_w; w x m_w]."""
    w = v[3:6]
    lv = v[0:3]
    out[0] = w[1] * m[2] - w[2] * m[1] + lv[1] * m[5] - lv[2] * m[4]
    out[1] = w[2] * m[0] - w[0] * m[2] + lv[2] * m[3] - lv[0] * m[5]
    out[2] = w[0] * m[1] - w[1] * m[0] + lv[0] * m[4] - lv[1] * m[3]
    out[3] = w[1] * m[5] - w[2] * m[4]
    out[4] = w[2] * m[3] - w[0] * m[5]
    out[5] = w[0] * m[4] - w[1] * m[3]


@njit(cache=True)
def cross_force_add(v, h, out):
    """out += v x* h (Featherstone's crf, linear first): [w x h_F; v x h_F + w x h_T].

    With h = I v this is Kirchhoff's velocity-product term, i.e. Fossen's C(nu) nu
    (C_RB for the rigid body, C_A for added mass on the relative velocity).
    """
    w = v[3:6]
    lv = v[0:3]
    out[0] += w[1] * h[2] - w[2] * h[1]
    out[1] += w[2] * h[0] - w[0] * h[2]
    out[2] += w[0] * h[1] - w[1] * h[0]
    out[3] += lv[1] * h[2] - lv[2] * h[1] + w[1] * h[5] - w[2] * h[4]
    out[4] += lv[2] * h[0] - lv[0] * h[2] + w[2] * h[3] - w[0] * h[5]
    out[5] += lv[0] * h[1] - lv[1] * h[0] + w[0] * h[4] - w[1] * h[3]


@njit(cache=True)
def congruence_add(E, p, I, out):
    """out += X^T I X for the motion transform X of ``(E, p)``: a child-frame 6x6 inertia
    moved to its parent, by 3x3 blocks (about 8x fewer flops than two dense 6x6 products).

    With I = [[A, B], [B^T, C]] rotated into parent axes (A' = E^T A E, ...) and S = S(p):
    X^T I X = [[A', B' - A' S], [S A' + B'^T, (S B' + C') - (S A' + B'^T) S]].
    (Measured: small local arrays beat reshaped scratch views here, 0.20 vs 0.36 us.)
    """
    Ar = np.empty((3, 3))
    Br = np.empty((3, 3))
    Cr = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            a = 0.0
            b = 0.0
            c = 0.0
            for k in range(3):
                ek = E[k, i]
                ta = 0.0
                tb = 0.0
                tc = 0.0
                for m in range(3):
                    em = E[m, j]
                    ta += I[k, m] * em
                    tb += I[k, 3 + m] * em
                    tc += I[3 + k, 3 + m] * em
                a += ek * ta
                b += ek * tb
                c += ek * tc
            Ar[i, j] = a
            Br[i, j] = b
            Cr[i, j] = c
    p0, p1, p2 = p[0], p[1], p[2]
    # L = S A' + B'^T, with the rows of S(p): [0, -p2, p1], [p2, 0, -p0], [-p1, p0, 0]
    L = np.empty((3, 3))
    for j in range(3):
        L[0, j] = Br[j, 0] - p2 * Ar[1, j] + p1 * Ar[2, j]
        L[1, j] = Br[j, 1] + p2 * Ar[0, j] - p0 * Ar[2, j]
        L[2, j] = Br[j, 2] - p1 * Ar[0, j] + p0 * Ar[1, j]
    for i in range(3):
        # (A' S)[i, :], with the columns of S(p): [0, p2, -p1], [-p2, 0, p0], [p1, -p0, 0]
        as0 = Ar[i, 1] * p2 - Ar[i, 2] * p1
        as1 = -Ar[i, 0] * p2 + Ar[i, 2] * p0
        as2 = Ar[i, 0] * p1 - Ar[i, 1] * p0
        ls0 = L[i, 1] * p2 - L[i, 2] * p1
        ls1 = -L[i, 0] * p2 + L[i, 2] * p0
        ls2 = L[i, 0] * p1 - L[i, 1] * p0
        out[i, 0] += Ar[i, 0]
        out[i, 1] += Ar[i, 1]
        out[i, 2] += Ar[i, 2]
        out[i, 3] += Br[i, 0] - as0
        out[i, 4] += Br[i, 1] - as1
        out[i, 5] += Br[i, 2] - as2
        out[3 + i, 0] += L[i, 0]
        out[3 + i, 1] += L[i, 1]
        out[3 + i, 2] += L[i, 2]
        for j in range(3):
            # (S B')[i, j]
            if i == 0:
                sb = -p2 * Br[1, j] + p1 * Br[2, j]
            elif i == 1:
                sb = p2 * Br[0, j] - p0 * Br[2, j]
            else:
                sb = -p1 * Br[0, j] + p0 * Br[1, j]
            ls = ls0 if j == 0 else (ls1 if j == 1 else ls2)
            out[3 + i, 3 + j] += sb + Cr[i, j] - ls


def spatial_inertia(mass_kg: float, r_cg_m, inertia_cg_kgm2) -> np.ndarray:
    """Rigid-body spatial inertia about a frame's origin, linear first (Fossen eq. 3.44).

    ``M_RB = [[m I, -m S(r_g)], [m S(r_g), I_g - m S(r_g)^2]]``.
    """
    r = np.asarray(r_cg_m, dtype=float)
    S = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    M = np.zeros((6, 6))
    M[:3, :3] = mass_kg * np.eye(3)
    M[:3, 3:] = -mass_kg * S
    M[3:, :3] = mass_kg * S
    M[3:, 3:] = np.asarray(inertia_cg_kgm2, dtype=float) - mass_kg * S @ S
    return M


def transform_inertia(I_child: np.ndarray, R_parent_child, p_child_in_parent) -> np.ndarray:
    """Express a 6x6 inertia given in a child frame in its parent frame: X^T I X."""
    E = np.asarray(R_parent_child, dtype=float).T
    p = np.asarray(p_child_in_parent, dtype=float)
    X = np.zeros((6, 6))
    motion_transform(E, p, X)
    return X.T @ I_child @ X
