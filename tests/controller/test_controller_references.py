"""References: derivatives equal finite differences, the smoothed step is C^2."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

from uvms.controller.references import STEP_RISE_S, compile_reference, min_jerk, reference_at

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
        reference_at(0.0, cfg(path=NS(type="circle")))
    with pytest.raises(ValueError, match="speed_mps"):
        reference_at(0.0, cfg(path=NS(type="waypoints", points_m=[[0, 0], [1, 0]], speed_mps=0.0)))
