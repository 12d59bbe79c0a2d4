"""server/paths.py: the console's copy of the reference formulas, circle included, against the
controller's (the authority), and the sampling the preview and the 3D view draw."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from uvms.bus.messages import CirclePath, ForceReference, LinePath, Reference, SinePath, WaypointsPath
from uvms.controller.config import ReferenceConfig
from uvms.controller.references import compile_reference
from uvms.server.paths import circle_angle_rad, path_at, path_duration_s, sample_path, target_at

CIRCLES = [
    CirclePath(center_m=(0.01, -0.02), radius_m=0.03, period_s=20.0, phase_rad=0.4),
    CirclePath(center_m=(0.0, 0.05), radius_m=0.05, period_s=6.0, phase_rad=-1.0, clockwise=True, ramp_s=4.0),
    CirclePath(radius_m=0.02, period_s=5.0, ramp_s=0.0),
]


def _controller(path):
    cfg = ReferenceConfig.model_validate(msgspec.to_builtins({"force": ForceReference(), "path": path}))
    return compile_reference(cfg)


@pytest.mark.parametrize("path", CIRCLES, ids=["ccw", "cw-ramp4", "no-ramp"])
def test_circle_equals_the_controller_reference(path):
    ref = _controller(path)
    for t in np.linspace(0.0, 40.0, 401):
        np.testing.assert_allclose(path_at(path, float(t)), ref(float(t)).p_d_m, atol=1e-12)


@pytest.mark.parametrize("path", CIRCLES, ids=["ccw", "cw-ramp4", "no-ramp"])
def test_circle_samples_lie_on_the_circle_and_close_it(path):
    t, pts = sample_path(path, 300)
    assert path_duration_s(path) == pytest.approx(path.ramp_s + path.period_s)
    assert t[0] == 0.0 and t[-1] == pytest.approx(path.ramp_s + path.period_s)
    r = np.linalg.norm(pts - np.asarray(path.center_m), axis=1)
    np.testing.assert_allclose(r, path.radius_m, rtol=1e-12)
    np.testing.assert_allclose(pts[0], path_at(path, 0.0))
    # start point: the phase angle from the centre
    np.testing.assert_allclose(pts[0], np.asarray(path.center_m) + path.radius_m * np.array(
        [math.cos(path.phase_rad), math.sin(path.phase_rad)]), atol=1e-15)
    # over the horizon the angle sweeps at least one full revolution (the ramp adds half its length)
    sweep = abs(circle_angle_rad(path, t[-1]) - circle_angle_rad(path, 0.0))
    assert sweep == pytest.approx(2 * math.pi * (path.period_s + path.ramp_s / 2) / path.period_s)


def test_circle_direction_seen_from_the_vehicle():
    """Counter-clockwise looking along +x (the default) leaves +y towards -z (up)."""
    ccw, cw = CirclePath(radius_m=1.0, period_s=8.0, ramp_s=0.0), CirclePath(radius_m=1.0, period_s=8.0, ramp_s=0.0,
                                                                              clockwise=True)
    np.testing.assert_allclose(path_at(ccw, 2.0), [0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(path_at(cw, 2.0), [0.0, 1.0], atol=1e-12)


def test_target_at_holds_before_the_start_and_follows_after():
    path = CIRCLES[0]
    ref = Reference(robot="uvms", t_s=0.0, path=path, force=ForceReference(type="sine", value_N=4.0, amplitude_N=0.5,
                                                                           frequency_radps=1.0), start_t_s=10.0)
    yz, fd = target_at(ref, 3.0)
    np.testing.assert_allclose(yz, path_at(path, 0.0))
    assert fd == 4.0
    yz, fd = target_at(ref, 17.5)
    np.testing.assert_allclose(yz, path_at(path, 7.5))
    assert fd == pytest.approx(4.0 + 0.5 * math.sin(7.5))


@pytest.mark.parametrize("path", [SinePath(), LinePath(), WaypointsPath(points_m=((0.0, 0.0), (0.02, 0.01))),
                                  CIRCLES[1]], ids=lambda p: p.type)
def test_every_family_samples_the_controllers_path(path):
    ref = _controller(path)
    t, pts = sample_path(path, 64, horizon_s=12.0)
    assert pts.shape == (64, 2) and t[-1] == 12.0
    np.testing.assert_allclose(pts, [ref(float(x)).p_d_m for x in t], atol=1e-12)


def test_not_a_path_is_refused():
    with pytest.raises(TypeError, match="not a path spec"):
        path_at(ForceReference(), 0.0)
