"""Desired force, surface path and orientation (the paper's f^d(t), [y_e^d, z_e^d](t), R^d(t)).

The law of section 3 needs *smooth* bounded references with bounded derivatives (the proof bounds
fdot_d, ydot_d, zdot_d, omega_d in B_x, eq. 32). So every reference here is at least C^1, and the
ones with corners in their natural form are smoothed:

* force ``constant``: f_d = value_N.
* force ``sine``: f_d = value_N + amplitude_N sin(frequency_radps t).
* force ``step``: value_N, then value_N + step_N from at_s on, *smoothed* by the quintic
  s(u) = 10u^3 - 15u^4 + 6u^5 over STEP_RISE_S = 0.5 s starting at at_s (C^2: value, rate and
  acceleration continuous; a true step would make fdot_d a Dirac and void the proof's bound).
* path ``sine``: y_d = a_y sin(w_y t), z_d = a_z sin(w_z t) (amplitude_m, frequency_radps: (2,)).
* path ``line``: p_d = start + (end - start) s(t), s(t) = (1 - cos(2 pi t / period_s)) / 2: a smooth
  back-and-forth starting at start_m, at end_m at half a period (the paper's tank experiment).
* path ``waypoints``: minimum-jerk quintic segments between consecutive points_m (k, 2), each
  lasting |p_{j+1} - p_j| / speed_mps (average speed speed_mps, zero velocity and acceleration at
  every point), holding the last point afterwards.
* path ``circle``: p_d = center + radius (cos theta(t), sin theta(t)) (world [y, z]), theta(t) =
  phase_rad + s phi(t), s = +1 clockwise seen looking along +x (from +y towards +z), -1 otherwise;
  the rate phidot rises from 0 to Omega = 2 pi / period_s with a raised cosine over ramp_s
  (:func:`circle_angle`), so p_d starts at rest, the radius is exact at every t and theta, its rate
  and its acceleration are continuous (C^2 in time; the proof's bounded-derivative references).
* orientation: fixed R_world_desired = Rz(psi) Ry(theta) Rx(phi) of rpy_rad, omega_d = 0.

Positions are world coordinates of the tool on the panel (y east, z down), in metres.
The config objects are read by attribute name (duck typing), so the pydantic models of
``controller.config`` or any namespace with the same attributes will do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

from .kinematics import rpy_to_rot

__all__ = ["Reference", "CompiledReference", "reference_at", "compile_reference", "force_function", "STEP_RISE_S",
           "min_jerk", "circle_angle", "circle_point", "REF_COLUMNS"]

#: Rise time of the smoothed force step (s).
STEP_RISE_S = 0.5


@dataclass(frozen=True)
class Reference:
    """The references at one instant.

    t_s : s, the time they are evaluated at.
    f_d_N : N, desired normal force; fdot_d_Nps : N/s its rate.
    p_d_m : (2,) m, desired tool position on the panel [y_d, z_d] (world axes);
    pdot_d_mps : (2,) m/s its rate.
    R_world_desired : (3, 3), desired tool orientation R^d (columns n^d, o^d, a^d in world axes).
    omega_d_radps : (3,) rad/s, angular velocity of R^d in world axes (S(w) = Rdot R^T).
    """

    t_s: float
    f_d_N: float
    fdot_d_Nps: float
    p_d_m: np.ndarray
    pdot_d_mps: np.ndarray
    R_world_desired: np.ndarray
    omega_d_radps: np.ndarray


@nb.njit(cache=True)
def min_jerk(u: float) -> tuple[float, float, float]:
    """(s, ds/du, d2s/du2) of s(u) = 10u^3 - 15u^4 + 6u^5, clamped to u in [0, 1]."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    return u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - 2.0 * u + u2), 60.0 * u * (1.0 - 3.0 * u + 2.0 * u2)


@nb.njit(cache=True)
def circle_angle(t_s: float, period_s: float, ramp_s: float, phase_rad: float = 0.0,
                 clockwise: bool = False) -> tuple[float, float, float]:
    """(theta (rad), thetadot (rad/s), thetaddot (rad/s^2)) of the circle path at reference time t_s.

    The rate magnitude is Omega r(t), Omega = 2 pi / period_s, r(t) = (1 - cos(pi t / ramp_s)) / 2
    for 0 <= t < ramp_s and 1 afterwards (a raised cosine: r, r' continuous, r(0) = r'(0) = 0), so

        phi(t) = Omega (t / 2 - ramp_s / (2 pi) sin(pi t / ramp_s))   for 0 <= t < ramp_s,
        phi(t) = Omega (t - ramp_s / 2)                               for t >= ramp_s,

    theta = phase_rad + s phi, s = +1 when clockwise (seen looking along +x: from +y towards +z),
    else -1. Before t = 0 the angle holds at phase_rad, at rest; ramp_s = 0 starts at full rate."""
    sgn = 1.0 if clockwise else -1.0
    om = 2.0 * math.pi / period_s
    t = float(t_s)
    if t <= 0.0:
        return float(phase_rad), 0.0, 0.0
    if t < ramp_s:
        a = math.pi / ramp_s
        phi = om * (0.5 * t - math.sin(a * t) / (2.0 * a))
        phid = om * 0.5 * (1.0 - math.cos(a * t))
        phidd = om * 0.5 * a * math.sin(a * t)
    else:
        phi, phid, phidd = om * (t - 0.5 * ramp_s), om, 0.0
    return phase_rad + sgn * phi, sgn * phid, sgn * phidd


def circle_point(t_s: float, center_m, radius_m: float, period_s: float, ramp_s: float,
                 phase_rad: float = 0.0, clockwise: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_d (2,) m, pdot_d (2,) m/s, pddot_d (2,) m/s^2) of the circle path at reference time t_s,
    world [y, z]: p = c + r u(theta), pdot = r thetadot u'(theta), pddot = r thetaddot u'(theta) -
    r thetadot^2 u(theta), u = (cos, sin), u' = (-sin, cos)."""
    c = np.asarray(center_m, dtype=np.float64)
    r = float(radius_m)
    pp = np.array([c[0], c[1], r, float(period_s), float(ramp_s), float(phase_rad), 1.0 if clockwise else 0.0])
    p, pdot = _path_kernel(P_CIRCLE, pp, np.zeros(1), np.zeros((0, 5)), float(t_s))
    th, thd, thdd = circle_angle(t_s, period_s, ramp_s, phase_rad, clockwise)
    u, du = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    return p, pdot, r * thdd * du - r * thd * thd * u


def _vec2(x, name: str) -> np.ndarray:
    """A (2,) float array; a scalar means [x, 0] (a line or amplitude along y only)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        a = np.array([float(a), 0.0])
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"reference.path.{name}: expected two finite numbers [y, z], got {x!r}")
    return a


# the force and path kinds' codes in the packed specs (``_force_spec``, ``_path_spec``)
F_CONSTANT, F_SINE, F_STEP = range(3)
P_SINE, P_LINE, P_WAYPOINTS, P_CIRCLE = range(4)
#: the columns of a reference table (``CompiledReference.table``), as controller/ppc.py
#: ``pack_input`` lays the references out: t, f_d, fdot_d, p_d (2), pdot_d (2), R_d (9, row-major),
#: omega_d (3)
REF_COLUMNS = 19


def _force_spec(cfg) -> tuple[int, np.ndarray]:
    """(code, parameters) of a ``[reference.force]`` config for :func:`_force_kernel`."""
    kind = str(getattr(cfg, "type", "constant"))
    value = float(cfg.value_N)
    if kind == "constant":
        return F_CONSTANT, np.array([value])
    if kind == "sine":
        return F_SINE, np.array([value, float(cfg.amplitude_N), float(cfg.frequency_radps)])
    if kind == "step":
        return F_STEP, np.array([value, float(cfg.step_N), float(cfg.at_s)])
    raise ValueError(f"reference.force.type: unknown {kind!r} (constant | sine | step)")


@nb.njit(cache=True)
def _force_kernel(code, fp, t):
    """(f_d (N), fdot_d (N/s)) at t of the packed force spec."""
    if code == F_SINE:
        A, w = fp[1], fp[2]
        return fp[0] + A * math.sin(w * t), A * w * math.cos(w * t)
    if code == F_STEP:
        s, ds, _ = min_jerk((t - fp[2]) / STEP_RISE_S)
        return fp[0] + fp[1] * s, fp[1] * ds / STEP_RISE_S
    return fp[0], 0.0


def _path_spec(cfg) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(code, parameters, knots (m + 1,), segments (m, 5): start y, z, end y, z, duration) of a
    ``[reference.path]`` config for :func:`_path_kernel` (knots and segments: waypoints only)."""
    kind = str(getattr(cfg, "type", "sine"))
    none = np.zeros(1), np.zeros((0, 5))
    if kind == "sine":
        a = _vec2(cfg.amplitude_m, "amplitude_m")
        w = _vec2(cfg.frequency_radps, "frequency_radps")
        return (P_SINE, np.concatenate([a, w]), *none)
    if kind == "line":
        p0, p1 = _vec2(cfg.start_m, "start_m"), _vec2(cfg.end_m, "end_m")
        period = float(cfg.period_s)
        if not period > 0:
            raise ValueError("reference.path.period_s: must be > 0")
        return (P_LINE, np.concatenate([p0, p1 - p0, [2.0 * math.pi / period]]), *none)
    if kind == "waypoints":
        pts = np.asarray(cfg.points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1 or not np.all(np.isfinite(pts)):
            raise ValueError("reference.path.points_m: expected a list of [y, z] points")
        speed = float(cfg.speed_mps)
        if not speed > 0:
            raise ValueError("reference.path.speed_mps: must be > 0")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = seg > 0.0  # repeated points add no segment
        starts, ends, durations = pts[:-1][keep], pts[1:][keep], seg[keep] / speed
        t_knots = np.concatenate([[0.0], np.cumsum(durations)])
        return (P_WAYPOINTS, np.concatenate([pts[0], pts[-1]]), t_knots,
                np.ascontiguousarray(np.hstack([starts, ends, durations[:, None]]).reshape(-1, 5)))
    if kind == "circle":
        c = _vec2(cfg.center_m, "center_m")
        r, period, ramp = float(cfg.radius_m), float(cfg.period_s), float(cfg.ramp_s)
        phase, cw = float(cfg.phase_rad), bool(cfg.clockwise)
        if not r > 0:
            raise ValueError(f"reference.path.radius_m: must be > 0, got {r!r}")
        if not period > 0:
            raise ValueError(f"reference.path.period_s: must be > 0, got {period!r}")
        if not ramp >= 0:
            raise ValueError(f"reference.path.ramp_s: must be >= 0, got {ramp!r}")
        return (P_CIRCLE, np.array([c[0], c[1], r, period, ramp, phase, 1.0 if cw else 0.0]), *none)
    raise ValueError(f"reference.path.type: unknown {kind!r} (sine | line | waypoints | circle)")


@nb.njit(cache=True)
def _path_kernel(code, pp, knots, segs, t):
    """(p_d (2,) m, pdot_d (2,) m/s) at t of the packed path spec."""
    p, v = np.zeros(2), np.zeros(2)
    if code == P_SINE:
        for i in range(2):
            a, w = pp[i], pp[2 + i]
            p[i], v[i] = a * math.sin(w * t), a * w * math.cos(w * t)
    elif code == P_LINE:
        om = pp[4]
        s, ds = 0.5 * (1.0 - math.cos(om * t)), 0.5 * om * math.sin(om * t)
        for i in range(2):
            p[i], v[i] = pp[i] + pp[2 + i] * s, pp[2 + i] * ds
    elif code == P_WAYPOINTS:
        m = segs.shape[0]
        if m == 0 or t >= knots[m]:
            p[0], p[1] = pp[2], pp[3]
        elif t <= 0.0:
            p[0], p[1] = pp[0], pp[1]
        else:
            j = np.searchsorted(knots, t, side="right") - 1
            T = segs[j, 4]
            s, ds, _ = min_jerk((t - knots[j]) / T)
            for i in range(2):
                d = segs[j, 2 + i] - segs[j, i]
                p[i], v[i] = segs[j, i] + d * s, d * (ds / T)
    else:
        th, thd, _ = circle_angle(t, pp[3], pp[4], pp[5], pp[6] != 0.0)
        c, s_ = math.cos(th), math.sin(th)
        r = pp[2]
        p[0], p[1] = pp[0] + r * c, pp[1] + r * s_
        v[0], v[1] = r * thd * -s_, r * thd * c
    return p, v
@nb.njit(cache=True)
def _table_kernel(fcode, fp, pcode, pp, knots, segs, R_d, ts):
    """The references at the times ``ts`` (n,), one row each (``REF_COLUMNS``)."""
    out = np.zeros((ts.shape[0], REF_COLUMNS))
    for k in range(ts.shape[0]):
        t = ts[k]
        f, fdot = _force_kernel(fcode, fp, t)
        p, v = _path_kernel(pcode, pp, knots, segs, t)
        out[k, 0], out[k, 1], out[k, 2] = t, f, fdot
        out[k, 3], out[k, 4], out[k, 5], out[k, 6] = p[0], p[1], v[0], v[1]
        for i in range(3):
            for j in range(3):
                out[k, 7 + 3 * i + j] = R_d[i, j]
    return out


class CompiledReference:
    """A ``[reference.*]`` config parsed once: ``ref(t)`` is the Reference at t (s), and
    ``ref.table(ts)`` the references at many times, one row each (``REF_COLUMNS``), from the same
    compiled functions (the offline loop's compiled body reads the table)."""

    __slots__ = ("_f", "_p", "R_d", "_zero3")

    def __init__(self, ref_cfg) -> None:
        self._f = _force_spec(ref_cfg.force)
        self._p = _path_spec(ref_cfg.path)
        rpy = np.asarray(getattr(ref_cfg.orientation, "rpy_rad", (0.0, 0.0, 0.0)), dtype=np.float64)
        self.R_d = rpy_to_rot(rpy)
        self.R_d.setflags(write=False)
        self._zero3 = np.zeros(3)
        self._zero3.setflags(write=False)

    def __call__(self, t_s: float) -> Reference:
        t = float(t_s)
        f, fdot = _force_kernel(self._f[0], self._f[1], t)
        p, pdot = _path_kernel(self._p[0], self._p[1], self._p[2], self._p[3], t)
        return Reference(t, f, fdot, p, pdot, self.R_d, self._zero3)

    def table(self, ts) -> np.ndarray:
        """(n, REF_COLUMNS): t, f_d, fdot_d, p_d (2), pdot_d (2), R_d (9, row-major), omega_d (3)."""
        return _table_kernel(self._f[0], self._f[1], self._p[0], self._p[1], self._p[2], self._p[3], self.R_d,
                             np.ascontiguousarray(ts, dtype=np.float64))


def force_function(force_cfg) -> Callable[[float], tuple[float, float]]:
    """t -> (f_d (N), fdot_d (N/s)) of a ``[reference.force]`` config alone (cheap: no path, no
    orientation), as :func:`compile_reference` evaluates it."""
    code, fp = _force_spec(force_cfg)
    return lambda t: _force_kernel(code, fp, float(t))


def compile_reference(ref_cfg) -> CompiledReference:
    """Parse ``ref_cfg`` (attributes ``force``, ``path``, ``orientation``) once; return t -> Reference."""
    return CompiledReference(ref_cfg)


def reference_at(t_s: float, ref_cfg) -> Reference:
    """The references at time ``t_s`` (s, scenario time) for the ``[reference.*]`` config."""
    return compile_reference(ref_cfg)(t_s)
