"""References: derivatives equal finite differences, the smoothed step is C^2, the circle ramps."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

import math

from uvms.controller.references import (
    STEP_RISE_S,
    circle_angle,
    circle_point,
    compile_reference,
    min_jerk,
    reference_at,
)

ORI = NS(rpy_rad=[0.0, 0.0, 0.0])
SINE_PATH = NS(type="sine", amplitude_m=[0.1, 0.05], frequency_radps=[0.2, 0.1])


def cfg(force=None, path=None, orientation=ORI):
    return NS(force=force or NS(type="constant", value_N=4.0), path=path or SINE_PATH, orientation=orientation)


FORCES = [
    NS(type="constant", value_N=4.0),
    NS(type="sine", value_N=4.0, amplitude_N=0.5, frequency_radps=0.7),
    NS(type="step", value_N=4.0, step_N=-1.5, at_s=2.0),
]
PATHS = [
    SINE_PATH,
    NS(type="line", start_m=[-0.05, 0.0], end_m=[0.05, 0.02], period_s=20.0),
    NS(type="waypoints", points_m=[[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.1, 0.1], [-0.05, 0.02]], speed_mps=0.02),
    NS(type="circle", center_m=[0.01, -0.02], radius_m=0.03, period_s=20.0, phase_rad=0.3, clockwise=False, ramp_s=2.0),
]


@pytest.mark.parametrize("force", FORCES, ids=lambda f: f.type)
@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.type)
def test_derivatives_equal_finite_differences(force, path):
    at = compile_reference(cfg(force, path))
    h = 1e-6
    for t in np.linspace(0.01, 30.0, 157):
        r, rp, rm = at(t), at(t + h), at(t - h)
        assert np.isclose(r.fdot_d_Nps, (rp.f_d_N - rm.f_d_N) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(r.pdot_d_mps, (rp.p_d_m - rm.p_d_m) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(r.omega_d_radps, 0.0)
        assert r.t_s == t


def test_values():
    r = reference_at(0.0, cfg())
    assert r.f_d_N == 4.0 and r.fdot_d_Nps == 0.0
    np.testing.assert_allclose(r.p_d_m, [0, 0])
    np.testing.assert_allclose(r.pdot_d_mps, [0.1 * 0.2, 0.05 * 0.1])
    np.testing.assert_allclose(r.R_world_desired, np.eye(3))
    line = compile_reference(cfg(path=PATHS[1]))
    np.testing.assert_allclose(line(0.0).p_d_m, [-0.05, 0.0])
    np.testing.assert_allclose(line(10.0).p_d_m, [0.05, 0.02])
    np.testing.assert_allclose(line(20.0).p_d_m, [-0.05, 0.0], atol=1e-15)


def test_step_is_smooth_and_C2():
    at = compile_reference(cfg(force=FORCES[2]))
    assert at(1.999).f_d_N == 4.0
    assert np.isclose(at(2.0 + STEP_RISE_S).f_d_N, 2.5) and np.isclose(at(100.0).f_d_N, 2.5)
    assert np.isclose(at(2.0 + STEP_RISE_S / 2).f_d_N, 4.0 - 0.75)
    # second derivative by differences of fdot: continuous (zero) at both corners, bounded in between
    h = 1e-5
    fdd = lambda t: (at(t + h).fdot_d_Nps - at(t - h).fdot_d_Nps) / (2 * h)
    for corner in (2.0, 2.0 + STEP_RISE_S):
        # s''(u) ~ 60 u next to a corner: |fdd| <= |step| 60 delta / T^3, vanishing with delta
        for delta in (1e-3, 1e-4):
            for side in (-delta, delta):
                assert abs(fdd(corner + side)) <= 1.05 * 1.5 * 60 * delta / STEP_RISE_S**3 + 1e-4
        assert abs(at(corner + 1e-6).fdot_d_Nps - at(corner - 1e-6).fdot_d_Nps) < 1e-6
    peak = max(abs(fdd(t)) for t in np.linspace(2.0, 2.5, 101))
    # quintic: max |s''| = 10/sqrt(3) at u = (3 -+ sqrt 3)/6
    assert np.isclose(peak, 1.5 * 10 / np.sqrt(3) / STEP_RISE_S**2, rtol=1e-2)


def test_min_jerk_boundary_conditions():
    assert min_jerk(0.0) == (0.0, 0.0, 0.0) and min_jerk(1.0) == (1.0, 0.0, 0.0)
    s, ds, dds = min_jerk(0.5)
    assert np.isclose(s, 0.5) and np.isclose(ds, 1.875) and np.isclose(dds, 0.0)


def test_waypoints_timing_and_hold():
    path = PATHS[2]
    at = compile_reference(cfg(path=path))
    # 0.1 m at 0.02 m/s = 5 s per leg; the repeated point adds nothing; last leg |(-0.15, -0.08)|
    np.testing.assert_allclose(at(5.0).p_d_m, [0.1, 0.0])
    np.testing.assert_allclose(at(10.0).p_d_m, [0.1, 0.1])
    t_end = 10.0 + np.hypot(0.15, 0.08) / 0.02
    np.testing.assert_allclose(at(t_end).p_d_m, [-0.05, 0.02])
    np.testing.assert_allclose(at(t_end + 50).p_d_m, [-0.05, 0.02])
    np.testing.assert_allclose(at(t_end + 50).pdot_d_mps, 0.0)
    # the average speed over a leg is speed_mps
    ts = np.linspace(0, 5, 2001)
    v = np.array([np.linalg.norm(at(t).pdot_d_mps) for t in ts])
    assert np.isclose(np.trapezoid(v, ts) / 5.0, 0.02, rtol=1e-4)


def test_orientation_from_rpy():
    from uvms.controller.kinematics import rpy_to_rot

    r = reference_at(1.0, cfg(orientation=NS(rpy_rad=[0.1, -0.2, 0.3])))
    np.testing.assert_allclose(r.R_world_desired, rpy_to_rot([0.1, -0.2, 0.3]))


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="force.type"):
        reference_at(0.0, cfg(force=NS(type="ramp", value_N=1.0)))
    with pytest.raises(ValueError, match="path.type"):
        reference_at(0.0, cfg(path=NS(type="spiral")))
    with pytest.raises(ValueError, match="radius_m: must be > 0"):
        reference_at(0.0, cfg(path=NS(type="circle", center_m=[0, 0], radius_m=0.0, period_s=1.0, phase_rad=0.0,
                                      clockwise=False, ramp_s=0.0)))
    with pytest.raises(ValueError, match="speed_mps"):
        reference_at(0.0, cfg(path=NS(type="waypoints", points_m=[[0, 0], [1, 0]], speed_mps=0.0)))


# ----------------------------------------------------------------------------------------------
# the circle


CIRCLES = [
    dict(center_m=[0.01, -0.02], radius_m=0.03, period_s=20.0, phase_rad=0.3, clockwise=False, ramp_s=2.0),
    dict(center_m=[0.0, 0.0], radius_m=0.05, period_s=7.0, phase_rad=-2.0, clockwise=True, ramp_s=3.5),
    dict(center_m=[0.2, 0.1], radius_m=0.01, period_s=4.0, phase_rad=math.pi, clockwise=True, ramp_s=0.0),
]


@pytest.mark.parametrize("c", CIRCLES, ids=["ccw", "cw-long-ramp", "no-ramp"])
def test_circle_derivatives_equal_finite_differences(c):
    """Velocity and acceleration of circle_point are the analytic derivatives of its position
    (and thetadot, thetaddot those of theta), across the ramp and after it."""
    args = (c["center_m"], c["radius_m"], c["period_s"], c["ramp_s"], c["phase_rad"], c["clockwise"])
    h = 1e-5
    for t in np.linspace(0.013, 25.0, 211):
        p, v, a = circle_point(t, *args)
        pp, vp, _ = circle_point(t + h, *args)
        pm, vm, _ = circle_point(t - h, *args)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-7)
        th, thd, thdd = circle_angle(t, c["period_s"], c["ramp_s"], c["phase_rad"], c["clockwise"])
        thp = circle_angle(t + h, c["period_s"], c["ramp_s"], c["phase_rad"], c["clockwise"])
        thm = circle_angle(t - h, c["period_s"], c["ramp_s"], c["phase_rad"], c["clockwise"])
        assert thd == pytest.approx((thp[0] - thm[0]) / (2 * h), abs=1e-8)
        assert thdd == pytest.approx((thp[1] - thm[1]) / (2 * h), abs=1e-6)
        assert np.linalg.norm(p - np.asarray(c["center_m"])) == pytest.approx(c["radius_m"], abs=1e-15)


def test_circle_ramp_starts_at_rest_and_reaches_full_rate():
    T, R, r = 20.0, 2.0, 0.03
    om = 2 * math.pi / T
    th0, thd0, thdd0 = circle_angle(0.0, T, R, 0.3, False)
    assert (th0, thd0, thdd0) == (0.3, 0.0, 0.0)
    p0, v0, a0 = circle_point(0.0, [0.0, 0.0], r, T, R, 0.3, False)
    np.testing.assert_allclose(p0, [r * math.cos(0.3), r * math.sin(0.3)], atol=1e-15)
    np.testing.assert_allclose(v0, 0.0)
    np.testing.assert_allclose(a0, 0.0)
    # the rate rises monotonically from 0 to Omega (counter-clockwise: theta decreasing)
    rates = [-circle_angle(t, T, R, 0.3, False)[1] for t in np.linspace(0.0, R, 101)]
    assert rates[0] == 0.0 and rates[-1] == pytest.approx(om, rel=1e-12)
    assert all(b >= a for a, b in zip(rates, rates[1:]))
    # theta, its rate and its acceleration are continuous where the ramp ends
    eps = 1e-9
    lo, hi = circle_angle(R - eps, T, R, 0.3, False), circle_angle(R + eps, T, R, 0.3, False)
    assert hi[0] == pytest.approx(lo[0], abs=1e-8) and hi[1] == pytest.approx(lo[1], abs=1e-8)
    assert hi[2] == pytest.approx(lo[2], abs=1e-6) and hi[2] == 0.0
    # after the ramp: one revolution per period, the ramp costs half its length in angle
    assert circle_angle(R + T, T, R, 0.3, False)[0] - circle_angle(R, T, R, 0.3, False)[0] == pytest.approx(-2 * math.pi)
    assert circle_angle(10.0, T, R, 0.3, False)[0] == pytest.approx(0.3 - om * (10.0 - R / 2))
    # before t = 0 it holds its start point at rest
    assert circle_angle(-1.0, T, R, 0.3, False) == (0.3, 0.0, 0.0)


def test_circle_direction_and_phase():
    """phase 0 starts at +y from the centre, pi/2 at +z; clockwise (looking along +x) turns from
    +y towards +z, counter-clockwise from +y towards -z."""
    at = lambda t, **kw: circle_point(t, [0.0, 0.0], 1.0, 8.0, 0.0, **kw)  # noqa: E731
    np.testing.assert_allclose(at(0.0, phase_rad=0.0)[0], [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(at(0.0, phase_rad=math.pi / 2)[0], [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(at(2.0, phase_rad=0.0, clockwise=True)[0], [0.0, 1.0], atol=1e-12)  # a quarter turn
    np.testing.assert_allclose(at(2.0, phase_rad=0.0, clockwise=False)[0], [0.0, -1.0], atol=1e-12)


def test_circle_through_the_scenario_model_and_the_reference_builder():
    from uvms.controller.config import ReferenceConfig

    cfg_ = ReferenceConfig.model_validate({"path": {"type": "circle", "center_m": (0.0, 0.01), "radius_m": 0.03,
                                                    "period_s": 20.0}})
    assert cfg_.path.type == "circle" and cfg_.path.ramp_s == 2.0 and cfg_.path.clockwise is False
    at = compile_reference(cfg_)
    for t in (0.0, 1.0, 5.0, 33.3):
        r = at(t)
        p, v, _ = circle_point(t, (0.0, 0.01), 0.03, 20.0, 2.0)
        np.testing.assert_array_equal(r.p_d_m, p)
        np.testing.assert_array_equal(r.pdot_d_mps, v)
    from pydantic import ValidationError

    for bad, rule in (({"radius_m": 0.0}, "radius_m"), ({"period_s": -1.0}, "period_s"), ({"ramp_s": -0.5}, "ramp_s"),
                      ({"colour": "red"}, "colour")):
        with pytest.raises(ValidationError, match=rule):
            ReferenceConfig.model_validate({"path": {"type": "circle", **bad}})
