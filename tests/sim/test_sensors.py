"""Sensor models: ideal pass-through, load-cell statics, noise statistics, filter, saturation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uvms.sim.sensors import (
    LoadCellLayout,
    NoiseParams,
    SensorState,
    TrueSignals,
    truncated_normal_kernel,
    initial_sensor_state,
    loadcell_forces,
    measure,
    truncated_normal_std,
)

LAYOUT = LoadCellLayout()
KINDS = ("wrist", "loadcells")
DT = 1e-3


def _truth(rng=None, f=4.0, yz=(0.1, -0.2), t_s=1.25) -> TrueSignals:
    rng = np.random.default_rng(0) if rng is None else rng
    q = rng.normal(size=4)
    return TrueSignals(
        t_s=t_s,
        p_world_vehicle_m=rng.normal(size=3),
        q_world_vehicle=q / np.linalg.norm(q),
        nu_body=rng.normal(size=6),
        q_joints_rad=rng.normal(size=4),
        qd_joints_radps=rng.normal(size=4),
        f_contact_N=f,
        contact_yz_m=np.array(yz),
        # The panel pushes the tool back (-x) by f, plus friction along the panel.
        f_tool_N=np.array([-f, 0.3 * f, -0.1 * f]),
    )


def _with_force(true: TrueSignals, f: float) -> TrueSignals:
    return replace(true, f_contact_N=f, f_tool_N=np.array([-f, 0.0, 0.0]))


def _sample(true, kind, params, n, seed=1):
    rng = np.random.default_rng(seed)
    state = initial_sensor_state(true, params, LAYOUT)
    out = []
    for _ in range(n):
        m, state = measure(true, kind, params, LAYOUT, state, DT, rng)
        out.append(m)
    return out


# --- ideal sensor ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("lowpass_hz", [0.0, 30.0])
def test_zero_noise_measurement_equals_truth(kind, lowpass_hz):
    true = _truth()
    params = NoiseParams(force_lowpass_hz=lowpass_hz, force_range_N=100.0)
    state = initial_sensor_state(true, params, LAYOUT)
    rng = np.random.default_rng(3)
    for _ in range(3):
        m, state = measure(true, kind, params, LAYOUT, state, DT, rng)
        assert m.t_s == true.t_s
        for name in ("p_world_vehicle_m", "q_world_vehicle", "nu_body", "q_joints_rad",
                     "qd_joints_radps"):
            np.testing.assert_array_equal(getattr(m, name), getattr(true, name), err_msg=name)
        if kind == "wrist":
            assert m.f_meas_N == true.f_contact_N  # exact
            assert m.f_cells_N is None
        else:
            np.testing.assert_array_equal(
                m.f_cells_N, loadcell_forces(true.f_contact_N, true.contact_yz_m, LAYOUT)
            )
            # The sum of 4 rounded products: equal to f up to rounding, not bit for bit.
            assert m.f_meas_N == pytest.approx(true.f_contact_N, rel=1e-14)


def test_measurement_does_not_alias_the_truth():
    true = _truth()
    m, _ = measure(true, "wrist", NoiseParams(), LAYOUT, initial_sensor_state(true, NoiseParams()),
                   DT, np.random.default_rng(0))
    m.q_world_vehicle[0] = 99.0
    assert true.q_world_vehicle[0] != 99.0


# --- load cells -----------------------------------------------------------------------------


def test_loadcell_forces_are_statically_consistent_for_random_points():
    rng = np.random.default_rng(4)
    corners = np.array(LAYOUT.corners_yz_m)
    for _ in range(500):
        f = rng.uniform(0.0, 20.0)
        yz = rng.uniform(-0.5, 0.5, size=2)
        cells = loadcell_forces(f, yz, LAYOUT)
        assert np.all(cells >= 0.0)
        assert cells.sum() == pytest.approx(f, rel=1e-12, abs=1e-12)
        # Moments about the panel centre (y, z) equal the load's.
        np.testing.assert_allclose(cells @ corners, f * yz, atol=1e-12)


def test_loadcell_forces_on_an_off_centre_rectangle():
    layout = LoadCellLayout(corners_yz_m=((0.2, 1.0), (-0.4, 1.0), (-0.4, 0.3), (0.2, 0.3)))
    corners = np.array(layout.corners_yz_m)
    rng = np.random.default_rng(6)
    for _ in range(100):
        yz = np.array([rng.uniform(-0.4, 0.2), rng.uniform(0.3, 1.0)])
        cells = loadcell_forces(3.0, yz, layout)
        assert cells.sum() == pytest.approx(3.0, rel=1e-12)
        np.testing.assert_allclose(cells @ corners, 3.0 * yz, atol=1e-12)


def test_a_load_on_a_corner_goes_entirely_to_that_cell():
    for i, corner in enumerate(LAYOUT.corners_yz_m):
        cells = loadcell_forces(7.0, corner, LAYOUT)
        expected = np.zeros(4)
        expected[i] = 7.0
        np.testing.assert_array_equal(cells, expected)


def test_a_load_outside_the_panel_is_clamped_to_its_edge():
    np.testing.assert_array_equal(
        loadcell_forces(5.0, (3.0, 0.0), LAYOUT), loadcell_forces(5.0, (0.5, 0.0), LAYOUT)
    )
    np.testing.assert_array_equal(
        loadcell_forces(5.0, (-9.0, -9.0), LAYOUT), loadcell_forces(5.0, (-0.5, -0.5), LAYOUT)
    )


def test_loadcell_layout_must_be_a_rectangle():
    with pytest.raises(ValueError, match="rectangle"):
        LoadCellLayout(corners_yz_m=((0, 0), (1, 0), (1, 1), (0.5, 1)))


# --- noise ----------------------------------------------------------------------------------


def test_truncated_normal_std_and_bound():
    rng = np.random.default_rng(8)
    n = truncated_normal_kernel(rng, 2_000_000, 3.0)
    assert np.max(np.abs(n)) <= 3.0
    # Std error of a sample std of N draws is <= sigma / sqrt(2N) (kurtosis <= 3): 5e-4 here.
    assert np.std(n) == pytest.approx(truncated_normal_std(3.0), abs=5 * 5e-4)
    assert truncated_normal_std(3.0) == pytest.approx(0.98658, abs=1e-5)
    assert truncated_normal_std(40.0) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_force_noise_has_the_stated_relative_std_and_is_bounded(kind):
    """Tolerance: the standard error of a sample std over N draws is <= sigma/sqrt(2N)
    (truncated normals have kurtosis < 3); we allow 5 standard errors. The expected std is
    relative_std times the 3-sigma truncated normal's std (0.98658): the truncation shows
    (1.3 % below relative_std, outside the tolerance)."""
    s = 0.05
    params = NoiseParams(relative_std=s)
    true = _truth(f=4.0, yz=(0.1, -0.2))
    n = 40_000
    ms = _sample(true, kind, params, n)
    if kind == "wrist":
        rel = np.array([m.f_meas_N for m in ms]) / true.f_contact_N - 1.0
    else:
        cells_true = loadcell_forces(true.f_contact_N, true.contact_yz_m, LAYOUT)
        rel = (np.array([m.f_cells_N for m in ms]) / cells_true - 1.0).ravel()
    expected = s * truncated_normal_std(3.0)
    se = expected / math.sqrt(2 * rel.size)
    assert abs(np.std(rel) - expected) < 5 * se
    assert abs(np.std(rel) - s) > 5 * se  # the truncation is visible
    assert abs(np.mean(rel)) < 5 * expected / math.sqrt(rel.size)
    assert np.max(np.abs(rel)) <= 3.0 * s * (1 + 1e-12)


def test_velocities_relative_and_poses_absolute_noise():
    params = NoiseParams(relative_std=0.05, position_std_m=0.01, joint_std_rad=0.002)
    true = _truth()
    ms = _sample(true, "wrist", params, 20_000, seed=9)
    c = truncated_normal_std(3.0)
    tol = 5 / math.sqrt(2 * 20_000)  # relative, on a std (see above)
    rel_nu = np.array([m.nu_body for m in ms]) / true.nu_body - 1.0
    np.testing.assert_allclose(np.std(rel_nu, axis=0), 0.05 * c, rtol=tol)
    dp = np.array([m.p_world_vehicle_m for m in ms]) - true.p_world_vehicle_m
    np.testing.assert_allclose(np.std(dp, axis=0), 0.01 * c, rtol=tol)
    assert np.max(np.abs(dp)) <= 0.03 * (1 + 1e-12)
    dq = np.array([m.q_joints_rad for m in ms]) - true.q_joints_rad
    np.testing.assert_allclose(np.std(dq, axis=0), 0.002 * c, rtol=tol)


def test_attitude_noise_keeps_a_unit_quaternion_and_bounded_angle():
    std = 0.02
    params = NoiseParams(attitude_std_rad=std)
    true = _truth()
    ms = _sample(true, "wrist", params, 5_000, seed=10)
    q_true = true.q_world_vehicle
    for m in ms:
        assert abs(np.linalg.norm(m.q_world_vehicle) - 1.0) < 1e-14
        # Angle of q_true^-1 q_meas: |rotation vector| <= sqrt(3) * 3 std.
        angle = 2.0 * math.acos(min(1.0, abs(float(m.q_world_vehicle @ q_true))))
        assert angle <= math.sqrt(3) * 3 * std + 1e-12


# --- filter, saturation, determinism --------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_lowpass_step_response_matches_the_continuous_filter_at_the_samples(kind):
    fc = 5.0
    params = NoiseParams(force_lowpass_hz=fc)
    rest = _with_force(_truth(), 0.0)
    step = _with_force(_truth(), 1.0)
    state = initial_sensor_state(rest, params, LAYOUT)
    rng = np.random.default_rng(0)
    for k in range(1, 401):
        m, state = measure(step, kind, params, LAYOUT, state, DT, rng)
        assert m.f_meas_N == pytest.approx(1.0 - math.exp(-2 * math.pi * fc * k * DT), abs=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_saturation_clips_at_the_range(kind):
    params = NoiseParams(force_range_N=50.0)
    # Contact at the panel centre: each cell takes f/4, so the cells clip at 12.5 N together.
    true = _with_force(_truth(yz=(0.0, 0.0)), 200.0)
    m, _ = measure(true, kind, params, LAYOUT, initial_sensor_state(true, params), DT,
                   np.random.default_rng(0))
    assert m.f_meas_N == 50.0
    if kind == "loadcells":
        np.testing.assert_array_equal(m.f_cells_N, 12.5)
    below = _with_force(_truth(yz=(0.0, 0.0)), 30.0)
    m, _ = measure(below, kind, params, LAYOUT, initial_sensor_state(below, params), DT,
                   np.random.default_rng(0))
    assert m.f_meas_N == pytest.approx(30.0, rel=1e-14)


def test_wrist_saturates_a_pull_at_minus_range():
    params = NoiseParams(force_range_N=50.0)
    true = replace(_truth(), f_tool_N=np.array([80.0, 0.0, 0.0]))
    m, _ = measure(true, "wrist", params, LAYOUT, SensorState(), DT, np.random.default_rng(0))
    # A wrist sensor reports a pull (the tool's force on the panel along -x) as negative.
    assert m.f_meas_N == -50.0


def test_bias_shifts_the_normal_force_and_splits_over_the_cells():
    params = NoiseParams(force_bias_N=0.4)
    true = _truth()
    for kind in KINDS:
        state = initial_sensor_state(true, params, LAYOUT)
        m, _ = measure(true, kind, params, LAYOUT, state, DT, np.random.default_rng(0))
        assert m.f_meas_N == pytest.approx(true.f_contact_N + 0.4, rel=1e-14)
    m, _ = measure(true, "loadcells", params, LAYOUT, initial_sensor_state(true, params, LAYOUT),
                   DT, np.random.default_rng(0))
    np.testing.assert_allclose(
        m.f_cells_N, loadcell_forces(true.f_contact_N, true.contact_yz_m, LAYOUT) + 0.1,
        rtol=1e-14,
    )


@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_gives_the_same_measurements(kind):
    params = NoiseParams(relative_std=0.05, position_std_m=0.01, attitude_std_rad=0.01,
                         joint_std_rad=0.001, force_lowpass_hz=20.0, force_bias_N=0.1)
    true = _truth()
    a = _sample(true, kind, params, 50, seed=42)
    b = _sample(true, kind, params, 50, seed=42)
    c = _sample(true, kind, params, 50, seed=43)
    for ma, mb in zip(a, b):
        for name in ("p_world_vehicle_m", "q_world_vehicle", "nu_body", "q_joints_rad",
                     "qd_joints_radps"):
            np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name))
        assert ma.f_meas_N == mb.f_meas_N
    assert any(ma.f_meas_N != mc.f_meas_N for ma, mc in zip(a, c))


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="relative_std"):
        NoiseParams(relative_std=-0.1)
    with pytest.raises(ValueError, match="force_range_N"):
        NoiseParams(force_range_N=0.0)
    true = _truth()
    with pytest.raises(ValueError, match="kind"):
        measure(true, "sonar", NoiseParams(), LAYOUT, SensorState(), DT, np.random.default_rng(0))


@settings(max_examples=200, deadline=None)
@given(
    scale=st.floats(1e-6, 1e6),
    f=st.floats(-1e5, 1e5),
    yz=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    q=st.tuples(*[st.floats(-1.0, 1.0)] * 4),
    kind=st.sampled_from(KINDS),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_finite_input_gives_finite_measurement(scale, f, yz, q, kind, seed):
    true = TrueSignals(
        t_s=0.0,
        p_world_vehicle_m=np.full(3, scale),
        q_world_vehicle=np.array(q),
        nu_body=np.full(6, -scale),
        q_joints_rad=np.full(4, scale),
        qd_joints_radps=np.full(4, scale),
        f_contact_N=f,
        contact_yz_m=np.array(yz),
        f_tool_N=np.array([-f, scale, -scale]),
    )
    params = NoiseParams(relative_std=0.05, position_std_m=0.01, attitude_std_rad=0.01,
                         joint_std_rad=0.001, force_lowpass_hz=10.0, force_range_N=500.0)
    state = initial_sensor_state(true, params, LAYOUT)
    m, state = measure(true, kind, params, LAYOUT, state, DT, np.random.default_rng(seed))
    for name in ("p_world_vehicle_m", "q_world_vehicle", "nu_body", "q_joints_rad",
                 "qd_joints_radps"):
        assert np.all(np.isfinite(getattr(m, name))), name
    assert math.isfinite(m.f_meas_N) and abs(m.f_meas_N) <= 500.0
    assert np.all(np.isfinite(state.wrist_filter_N)) and np.all(np.isfinite(state.cells_filter_N))
