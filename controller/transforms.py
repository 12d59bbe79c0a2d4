"""Error transformations of the two levels: eqs. (8c), (10), (13), (16), (22), (25).

Two errata of the paper are implemented side by side with the corrected forms (docs/method.md):

* **Eq. (16)** is printed with its denominators swapped. ``R_printed`` is eq. (16) literally,
  (1/M_l + 1/M_u) / ((1 - xi/M_l)(1 + xi/M_u)); ``R_corrected`` is the true derivative of eq. (13),
  (1/M_l + 1/M_u) / ((1 + xi/M_l)(1 - xi/M_u)). They coincide when M_l = M_u (every channel of
  table 4 except the force), differ otherwise: with the force channel's (3.9, 1) the printed R is
  negative on -3.9 < xi < -1 (its start value xi_f(0) = -3.5 included) and singular at xi = -1,
  *inside* the admissible set.
* **Eq. (9c)** with (10): for the orientation error (8c),
  d(e_o)/dt = L^T omega_e - L omega_d (world-axes angular velocities, S(omega) = Rdot R^T).
  The paper prints L omega_e - L omega_d. The two agree at zero error (L = -I) only.

Sign convention of (8c): for R_e = exp(S(phi)) R_d (phi: rotation from desired to actual in world
axes) e_o = -phi + O(|phi|^2), and L = -I at zero error. So e_o is *minus* the usual rotation error,
which is why (15) carries L^{-1} (approximately -I) rather than I.

Scalar and 3x3 ``njit`` kernels are used by the PPC step; the public functions accept arrays.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = [
    "orientation_error",
    "L_matrix",
    "orientation_error_rate",
    "epsilon",
    "xi_of_epsilon",
    "R_printed",
    "R_corrected",
    "epsilon_zeta",
    "R_zeta",
    "in_domain",
    "relative_cos",
    "rotation_vector",
    "e_o",
    "L",
]


# ----------------------------------------------------------------------------------------------
# kernels


@nb.njit(cache=True, error_model="numpy")
def _orientation_error(R_e, R_d):
    """Eq. (8c): e_o = 1/2 (n_e x n_d + o_e x o_d + a_e x a_d), columns of R_e and R_d."""
    e = np.zeros(3)
    for c in range(3):
        a0, a1, a2 = R_e[0, c], R_e[1, c], R_e[2, c]
        b0, b1, b2 = R_d[0, c], R_d[1, c], R_d[2, c]
        e[0] += 0.5 * (a1 * b2 - a2 * b1)
        e[1] += 0.5 * (a2 * b0 - a0 * b2)
        e[2] += 0.5 * (a0 * b1 - a1 * b0)
    return e


@nb.njit(cache=True, error_model="numpy")
def _L_matrix(R_e, R_d):
    """Eq. (10): L = 1/2 sum_c S(r_e,c) S(r_d,c) = 1/2 (R_d R_e^T - tr(R_e^T R_d) I).

    Uses S(a) S(b) = b a^T - (a . b) I for each column pair.
    """
    L = np.zeros((3, 3))
    tr = 0.0
    for c in range(3):
        for i in range(3):
            tr += R_e[i, c] * R_d[i, c]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for c in range(3):
                s += R_d[i, c] * R_e[j, c]
            L[i, j] = 0.5 * s
        L[i, i] -= 0.5 * tr
    return L


@nb.njit(cache=True, error_model="numpy")
def _epsilon(xi, M_lower, M_upper):
    """Eq. (13): ln((1 + xi/M_l) / (1 - xi/M_u)); defined on -M_l < xi < M_u."""
    return np.log((1.0 + xi / M_lower) / (1.0 - xi / M_upper))


@nb.njit(cache=True, error_model="numpy")
def _R_corrected(xi, M_lower, M_upper):
    """d(eps)/d(xi) of eq. (13): (1/M_l + 1/M_u) / ((1 + xi/M_l)(1 - xi/M_u)) (> 0 on the domain)."""
    return (1.0 / M_lower + 1.0 / M_upper) / ((1.0 + xi / M_lower) * (1.0 - xi / M_upper))


@nb.njit(cache=True, error_model="numpy")
def _R_printed(xi, M_lower, M_upper):
    """Eq. (16) as printed: (1/M_l + 1/M_u) / ((1 - xi/M_l)(1 + xi/M_u)) (erratum)."""
    return (1.0 / M_lower + 1.0 / M_upper) / ((1.0 - xi / M_lower) * (1.0 + xi / M_upper))


@nb.njit(cache=True, error_model="numpy")
def _epsilon_zeta(xi):
    """Eq. (22): ln((1 + xi) / (1 - xi)) on -1 < xi < 1."""
    return np.log((1.0 + xi) / (1.0 - xi))


@nb.njit(cache=True, error_model="numpy")
def _R_zeta(xi):
    """Eq. (25): 2 / (1 - xi^2), which *is* d(eq. 22)/d(xi) (no erratum at the second level)."""
    return 2.0 / (1.0 - xi * xi)


@nb.njit(cache=True, error_model="numpy")
def _relative_cos(R_a, R_b):
    """(tr(R_b^T R_a) - 1) / 2 clipped to [-1, 1]: see ``relative_cos``."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            s += R_a[i, j] * R_b[i, j]
    return min(max(0.5 * (s - 1.0), -1.0), 1.0)


@nb.njit(cache=True, error_model="numpy")
def _rotation_vector(R):
    """log of a rotation, phi (3,): see ``rotation_vector``."""
    c = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    v = np.empty(3)  # sin(th) axis
    v[0] = 0.5 * (R[2, 1] - R[1, 2])
    v[1] = 0.5 * (R[0, 2] - R[2, 0])
    v[2] = 0.5 * (R[1, 0] - R[0, 1])
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    th = np.arctan2(s, c)
    if th < 1e-9:
        return v  # first order: S(phi) = (R - R^T) / 2
    if th < np.pi - 1e-6:
        return (th / s) * v
    # near pi: R ~ 2 a a^T - I, the axis from the largest diagonal of (R + I) / 2, signed by v
    i = 0
    for k in range(1, 3):
        if R[k, k] > R[i, i]:
            i = k
    a = np.empty(3)
    for k in range(3):
        a[k] = 0.5 * (R[k, i] + (1.0 if k == i else 0.0))
    a /= np.sqrt(max(0.5 * (R[i, i] + 1.0), 1e-300))
    a /= np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if a[0] * v[0] + a[1] * v[1] + a[2] * v[2] < 0:
        a = -a
    return th * a


# ----------------------------------------------------------------------------------------------
# public API


def _R3(R, name):
    R = np.ascontiguousarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected (3, 3), got {R.shape}")
    return R


def orientation_error(R_e, R_d) -> np.ndarray:
    """Eq. (8c), e_o (3,), dimensionless, world axes.

    ``R_e`` = R_world_tool, ``R_d`` = R_world_desired. e_o = 0 iff R_e = R_d (for relative angles
    below 180 deg). Sign: R_e = exp(S(phi)) R_d gives e_o = -phi to first order (see module doc).
    """
    return _orientation_error(_R3(R_e, "R_e"), _R3(R_d, "R_d"))


def L_matrix(R_e, R_d) -> np.ndarray:
    """Eq. (10), L (3, 3) = 1/2 (R_d R_e^T - tr(R_e^T R_d) I); L = -I at R_e = R_d.

    Full rank while the relative rotation angle stays below 90 deg (det L = 0 at exactly 90 deg).
    """
    return _L_matrix(_R3(R_e, "R_e"), _R3(R_d, "R_d"))


def orientation_error_rate(R_e, R_d, omega_e, omega_d) -> np.ndarray:
    """d(e_o)/dt = L^T omega_e - L omega_d (corrected eq. 9c), omegas in world axes (rad/s).

    omega_e and omega_d are the world-axes angular velocities of the tool and of the desired frame:
    S(omega) = Rdot R^T (paper, section 2).
    """
    L = L_matrix(R_e, R_d)
    return L.T @ np.asarray(omega_e, dtype=np.float64) - L @ np.asarray(omega_d, dtype=np.float64)


def epsilon(xi, M_lower, M_upper):
    """Eq. (13), the transformed error; NaN outside -M_lower < xi < M_upper (no clipping here)."""
    xi, Ml, Mu = (np.asarray(v, dtype=np.float64) for v in (xi, M_lower, M_upper))
    with np.errstate(divide="ignore", invalid="ignore"):
        num, den = 1.0 + xi / Ml, 1.0 - xi / Mu
        out = np.where((num > 0) & (den > 0), np.log(np.abs(num) / np.abs(den)), np.nan)
    return out[()] if out.ndim == 0 else out


def xi_of_epsilon(eps, M_lower, M_upper):
    """Inverse of eq. (13): xi = M_u (e^eps - 1) / (e^eps + M_u/M_l) (the form behind eq. 35)."""
    E = np.exp(np.asarray(eps, dtype=np.float64))
    Ml, Mu = np.asarray(M_lower, dtype=np.float64), np.asarray(M_upper, dtype=np.float64)
    out = Mu * (E - 1.0) / (E + Mu / Ml)
    return out[()] if out.ndim == 0 else out


def R_corrected(xi, M_lower, M_upper):
    """d(eps)/d(xi) of eq. (13) (the corrected eq. 16): (1/M_l + 1/M_u) / ((1 + xi/M_l)(1 - xi/M_u))."""
    xi, Ml, Mu = (np.asarray(v, dtype=np.float64) for v in (xi, M_lower, M_upper))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (1.0 / Ml + 1.0 / Mu) / ((1.0 + xi / Ml) * (1.0 - xi / Mu))
    return out[()] if out.ndim == 0 else out


def R_printed(xi, M_lower, M_upper):
    """Eq. (16) literally as printed: (1/M_l + 1/M_u) / ((1 - xi/M_l)(1 + xi/M_u)) (erratum)."""
    xi, Ml, Mu = (np.asarray(v, dtype=np.float64) for v in (xi, M_lower, M_upper))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (1.0 / Ml + 1.0 / Mu) / ((1.0 - xi / Ml) * (1.0 + xi / Mu))
    return out[()] if out.ndim == 0 else out


def epsilon_zeta(xi):
    """Eq. (22), ln((1 + xi)/(1 - xi)); NaN outside -1 < xi < 1."""
    xi = np.asarray(xi, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(np.abs(xi) < 1.0, np.log((1.0 + xi) / (1.0 - xi)), np.nan)
    return out[()] if out.ndim == 0 else out


def R_zeta(xi):
    """Eq. (25), 2 / (1 - xi^2)."""
    xi = np.asarray(xi, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 2.0 / (1.0 - xi * xi)
    return out[()] if out.ndim == 0 else out


def in_domain(xi, M_lower, M_upper):
    """True where -M_lower < xi < M_upper (the open set Omega_xi of the proof)."""
    xi = np.asarray(xi, dtype=np.float64)
    return (xi > -np.asarray(M_lower, dtype=np.float64)) & (xi < np.asarray(M_upper, dtype=np.float64))


def relative_cos(R_a, R_b) -> float:
    """cos of the angle of the rotation taking ``R_b`` to ``R_a``: (tr(R_b^T R_a) - 1) / 2, in [-1, 1].

    e_o (8c) is blind near 180 deg (it vanishes there as at 0); this tells them apart, as the law's
    own guard does (controller/ppc_kernel.py ``COS_ORIENT_MIN``).
    """
    return float(_relative_cos(_R3(R_a, "R_a"), _R3(R_b, "R_b")))


def rotation_vector(R) -> np.ndarray:
    """log of a rotation: phi (3,), rad, with R = exp(S(phi)), |phi| in [0, pi], for every rotation
    (at 180 deg the axis comes from the symmetric part, either sign being the same rotation)."""
    return _rotation_vector(_R3(R, "R"))


#: Short names of the paper's symbols: e_o of eq. (8c) and L of eq. (10).
e_o = orientation_error
L = L_matrix
