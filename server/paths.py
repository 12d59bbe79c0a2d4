"""The desired path and force of a bus ``Reference`` for drawing and previews (numpy only).

The formulas are those of ``controller.references`` (docs: sine, line with the cosine blend,
minimum-jerk waypoints holding the last point, circle with the raised-cosine rate ramp; force
constant, sine, smoothed step); tests check that both give the same values
(tests/server/test_server_units.py, tests/server/test_server_paths.py). The console uses them to preview a trajectory before it
is sent, to draw the desired path on the panel and to move the target; the controller's copy
stays the authority.
"""

from __future__ import annotations

import math

import numpy as np

from uvms.bus.messages import CirclePath, ForceReference, LinePath, Reference, SinePath, WaypointsPath

__all__ = ["STEP_RISE_S", "circle_angle_rad", "path_at", "force_at", "path_duration_s", "sample_path", "target_at"]

STEP_RISE_S = 0.5


def _min_jerk(u: float) -> float:
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def circle_angle_rad(path: CirclePath, t: float) -> float:
    """theta(t) of a circle spec (rad): phase_rad + s Omega (t/2 - R/(2 pi) sin(pi t/R)) during the
    ramp R = ramp_s, phase_rad + s Omega (t - R/2) after it, Omega = 2 pi / period_s, s = +1 when
    clockwise (looking along +x: +y towards +z), else -1; held at phase_rad for t <= 0."""
    if t <= 0.0:
        return float(path.phase_rad)
    om = 2.0 * math.pi / path.period_s
    R = float(path.ramp_s)
    phi = om * (0.5 * t - R / (2.0 * math.pi) * math.sin(math.pi * t / R)) if t < R else om * (t - 0.5 * R)
    return path.phase_rad + (phi if path.clockwise else -phi)


def path_at(path, t: float) -> np.ndarray:
    """[y_d, z_d] (m) of a path spec at reference time t (s, from the reference's start)."""
    if isinstance(path, SinePath):
        a = np.asarray(path.amplitude_m, float)
        w = np.asarray(path.frequency_radps, float)
        return a * np.sin(w * t)
    if isinstance(path, LinePath):
        p0, p1 = np.asarray(path.start_m, float), np.asarray(path.end_m, float)
        return p0 + (p1 - p0) * (0.5 * (1.0 - math.cos(2.0 * math.pi * t / path.period_s)))
    if isinstance(path, WaypointsPath):
        pts = np.asarray(path.points_m, float)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = seg > 0.0
        starts, ends, dur = pts[:-1][keep], pts[1:][keep], seg[keep] / path.speed_mps
        knots = np.concatenate([[0.0], np.cumsum(dur)])
        if len(dur) == 0 or t >= knots[-1]:
            return pts[-1].copy()
        if t <= 0.0:
            return pts[0].copy()
        j = int(np.searchsorted(knots, t, side="right")) - 1
        return starts[j] + (ends[j] - starts[j]) * _min_jerk((t - knots[j]) / dur[j])
    if isinstance(path, CirclePath):
        th = circle_angle_rad(path, t)
        return np.asarray(path.center_m, float) + path.radius_m * np.array([math.cos(th), math.sin(th)])
    raise TypeError(f"not a path spec: {type(path).__name__}")


def force_at(force: ForceReference, t: float) -> float:
    """f_d (N) of a force spec at reference time t."""
    if force.type == "sine":
        return force.value_N + force.amplitude_N * math.sin(force.frequency_radps * t)
    if force.type == "step":
        return force.value_N + force.step_N * _min_jerk((t - force.at_s) / STEP_RISE_S)
    return force.value_N


def path_duration_s(path) -> float:
    """A horizon that shows the whole path: one period (sine, line), the ramp and one full-rate
    revolution (circle), or the waypoints' total time."""
    if isinstance(path, SinePath):
        w = [x for x in path.frequency_radps if x > 0]
        return min(120.0, 2.0 * math.pi / min(w)) if w else 10.0
    if isinstance(path, LinePath):
        return float(path.period_s)
    if isinstance(path, WaypointsPath):
        pts = np.asarray(path.points_m, float)
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) / path.speed_mps)
    if isinstance(path, CirclePath):
        return float(path.ramp_s + path.period_s)
    raise TypeError(f"not a path spec: {type(path).__name__}")


def sample_path(path, n: int = 200, horizon_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t (n,), [y, z] (n, 2)) over the path's horizon."""
    T = path_duration_s(path) if horizon_s is None else horizon_s
    t = np.linspace(0.0, max(T, 1e-6), n)
    return t, np.array([path_at(path, float(x)) for x in t])


def target_at(ref: Reference, t_s: float) -> tuple[np.ndarray, float]:
    """([y_d, z_d], f_d) of a Reference at controller time t_s (held at t = 0 before start_t_s)."""
    tau = max(0.0, t_s - ref.start_t_s)
    return path_at(ref.path, tau), force_at(ref.force, tau)
