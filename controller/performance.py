"""Performance functions: the envelopes of the first (eq. 12) and second (eq. 20) level.

Eq. (12) is *normalised*: rho_i(0) = 1 and rho_i -> rho_inf_i / max(M_lower_i, M_upper_i), so that the
envelope (11), -M_lower rho < e < M_upper rho, starts at [-M_lower, M_upper] and settles to
[-M_lower, M_upper] * rho_inf / max(M). The larger side of the steady band is therefore rho_inf, the
other side is smaller (for the paper's force channel, M = (3.9, 1): the upper steady margin is only
1 * 0.4 / 3.9 = 0.103 N).

Scalar ``njit`` kernels (``_rho``, ``_rho_dot``, ``_rho_zeta``, ``_rho_zeta_dot``) are used by the PPC
step; the public functions broadcast over numpy arrays.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["rho", "rho_dot", "rho_steady", "rho_zeta", "rho_zeta_dot"]


@nb.njit(cache=True, error_model="numpy")
def _rho(t, M_lower, M_upper, rho_inf, decay):
    """Eq. (12): (1 - rho_inf/max M) exp(-l t) + rho_inf/max M."""
    r_inf = rho_inf / max(M_lower, M_upper)
    return (1.0 - r_inf) * np.exp(-decay * t) + r_inf


@nb.njit(cache=True, error_model="numpy")
def _rho_dot(t, M_lower, M_upper, rho_inf, decay):
    """Time derivative of eq. (12) (1/s)."""
    r_inf = rho_inf / max(M_lower, M_upper)
    return -decay * (1.0 - r_inf) * np.exp(-decay * t)


@nb.njit(cache=True, error_model="numpy")
def _rho_zeta(t, rho0, rho_inf, decay):
    """Eq. (20): (rho0 - rho_inf) exp(-l t) + rho_inf, in the unit of the velocity it bounds."""
    return (rho0 - rho_inf) * np.exp(-decay * t) + rho_inf


@nb.njit(cache=True, error_model="numpy")
def _rho_zeta_dot(t, rho0, rho_inf, decay):
    return -decay * (rho0 - rho_inf) * np.exp(-decay * t)


def rho(t_s, M_lower, M_upper, rho_inf, decay):
    """Eq. (12), dimensionless. ``t_s`` (s) from the start of the controller; broadcasts.

    rho(0) = 1, rho(inf) = rho_inf / max(M_lower, M_upper); ``decay`` is the paper's l_i (1/s).
    """
    t, Ml, Mu, ri, l = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (t_s, M_lower, M_upper, rho_inf, decay)))
    r_inf = ri / np.maximum(Ml, Mu)
    out = (1.0 - r_inf) * np.exp(-l * t) + r_inf
    return out[()] if out.ndim == 0 else out


def rho_dot(t_s, M_lower, M_upper, rho_inf, decay):
    """d/dt of eq. (12) (1/s)."""
    t, Ml, Mu, ri, l = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (t_s, M_lower, M_upper, rho_inf, decay)))
    r_inf = ri / np.maximum(Ml, Mu)
    out = -l * (1.0 - r_inf) * np.exp(-l * t)
    return out[()] if out.ndim == 0 else out


def rho_steady(M_lower, M_upper, rho_inf):
    """lim_{t->inf} of eq. (12): rho_inf / max(M_lower, M_upper)."""
    out = np.asarray(rho_inf, dtype=np.float64) / np.maximum(np.asarray(M_lower, dtype=np.float64), np.asarray(M_upper, dtype=np.float64))
    return out[()] if out.ndim == 0 else out


def rho_zeta(t_s, rho0, rho_inf, decay):
    """Eq. (20): the velocity envelope, in m/s or rad/s like the velocity it bounds; broadcasts."""
    t, r0, ri, l = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (t_s, rho0, rho_inf, decay)))
    out = (r0 - ri) * np.exp(-l * t) + ri
    return out[()] if out.ndim == 0 else out


def rho_zeta_dot(t_s, rho0, rho_inf, decay):
    """d/dt of eq. (20)."""
    t, r0, ri, l = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (t_s, rho0, rho_inf, decay)))
    out = -l * (r0 - ri) * np.exp(-l * t)
    return out[()] if out.ndim == 0 else out
