"""Thruster layouts, the compiled allocator and the thruster lag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uvms.sim.thrusters import (
    ThrusterLayout,
    allocate,
    allocation_matrix,
    paper_auv_layout,
    tank_layout,
    thruster_rates,
)

LAYOUTS = {"paper-auv": paper_auv_layout(), "tank": tank_layout()}


def _alloc(layout, tau, weights=None, u_min=None, u_max=None):
    B = allocation_matrix(layout)
    n = layout.n_thrusters
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    lo = layout.thrust_min_N if u_min is None else np.asarray(u_min, dtype=float)
    hi = layout.thrust_max_N if u_max is None else np.asarray(u_max, dtype=float)
    u = allocate(np.asarray(tau, dtype=float), B, w, lo, hi, layout.actuated_mask)
    return u, B


def _clipped_pinv(layout, tau):
    """Bare clipping of the unweighted pseudo-inverse on the actuated rows (the baseline)."""
    B = allocation_matrix(layout)
    m = layout.actuated_mask
    u = np.linalg.pinv(m[:, None] * B) @ (m * tau)
    return np.clip(u, layout.thrust_min_N, layout.thrust_max_N), u


def _actuated_error(layout, B, u, tau):
    return float(np.linalg.norm(layout.actuated_mask * (B @ u - tau)))


def _random_feasible(layout, rng, fraction=0.6):
    """A wrench produced by thrusts well inside the limits: feasible by construction."""
    B = allocation_matrix(layout)
    u = rng.uniform(fraction * layout.thrust_min_N, fraction * layout.thrust_max_N)
    return layout.actuated_mask * (B @ u)


# --- layouts and B --------------------------------------------------------------------------


def test_allocation_matrix_columns_are_force_and_moment_about_co():
    for layout in LAYOUTS.values():
        B = allocation_matrix(layout)
        assert B.shape == (6, layout.n_thrusters)
        for j in range(layout.n_thrusters):
            d = layout.directions_body[j]
            r = layout.positions_body_m[j]
            np.testing.assert_allclose(B[:3, j], d, atol=0)
            np.testing.assert_allclose(
                B[3:, j],
                [r[1] * d[2] - r[2] * d[1], r[2] * d[0] - r[0] * d[2], r[0] * d[1] - r[1] * d[0]],
                atol=1e-15,
            )


def test_paper_auv_is_fully_actuated_and_inside_the_table_1_hull():
    layout = LAYOUTS["paper-auv"]
    B = allocation_matrix(layout)
    assert np.linalg.matrix_rank(B) == 6
    assert layout.actuated_dofs.all()
    half = np.array([0.64, 0.24, 0.25]) / 2.0
    assert np.all(np.abs(layout.positions_body_m) < half)
    assert layout.n_thrusters == 8
    np.testing.assert_array_equal(layout.thrust_max_N, 20.0)
    np.testing.assert_array_equal(layout.thrust_min_N, -20.0)
    assert layout.time_constant_s == 0.05


def test_tank_layout_actuates_surge_sway_heave_yaw_only():
    layout = LAYOUTS["tank"]
    np.testing.assert_array_equal(layout.actuated_dofs, [True, True, True, False, False, True])
    B = allocation_matrix(layout)
    rows = layout.actuated_dofs
    assert np.linalg.matrix_rank(B[rows]) == 4
    half = np.array([0.53, 0.245, 0.254]) / 2.0
    assert np.all(np.abs(layout.positions_body_m) < half)
    # The vertical thruster sits on the vertical through CO: heave excites no roll or pitch.
    j = layout.names.index("vertical")
    np.testing.assert_array_equal(B[3:5, j], 0.0)


def test_layout_validation_names_the_bad_thruster():
    good = paper_auv_layout()
    dirs = np.array(good.directions_body)
    dirs[2] = [1.0, 0.1, 0.0]
    with pytest.raises(ValueError, match="h_as"):
        ThrusterLayout(
            positions_body_m=good.positions_body_m,
            directions_body=dirs,
            thrust_min_N=good.thrust_min_N,
            thrust_max_N=good.thrust_max_N,
            time_constant_s=good.time_constant_s,
            names=good.names,
        )


def test_layout_arrays_are_read_only():
    layout = paper_auv_layout()
    with pytest.raises(ValueError):
        layout.positions_body_m[0, 0] = 1.0
    with pytest.raises(ValueError):
        layout.actuated_dofs[0] = False


# --- allocation -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", LAYOUTS)
def test_pure_surge_demand_gives_pure_surge_wrench(name):
    layout = LAYOUTS[name]
    tau = np.array([10.0, 0, 0, 0, 0, 0])
    u, B = _alloc(layout, tau)
    np.testing.assert_allclose(layout.actuated_mask * (B @ u), tau, atol=1e-9)
    if name == "paper-auv":
        np.testing.assert_allclose(B @ u, tau, atol=1e-9)  # fully actuated: all 6 rows
    if name == "tank":
        # Only the two aft thrusters, equal shares; lateral and vertical idle.
        np.testing.assert_allclose(u, [5.0, 5.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("name", LAYOUTS)
def test_random_feasible_demands_are_met_exactly_within_limits(name):
    layout = LAYOUTS[name]
    rng = np.random.default_rng(7)
    for _ in range(300):
        tau = _random_feasible(layout, rng)
        u, B = _alloc(layout, tau)
        assert np.all(u <= layout.thrust_max_N) and np.all(u >= layout.thrust_min_N)
        np.testing.assert_allclose(layout.actuated_mask * (B @ u), tau, atol=1e-9)


def test_tank_allocation_ignores_roll_and_pitch_demand():
    """Roll/pitch rows of B are not zero (the lateral thruster sits below CO), but the
    allocator never asks for them: a roll/pitch demand changes nothing."""
    layout = LAYOUTS["tank"]
    B = allocation_matrix(layout)
    assert np.any(B[3] != 0.0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        tau = _random_feasible(layout, rng)
        u, _ = _alloc(layout, tau)
        tau_rp = tau.copy()
        tau_rp[3:5] = rng.normal(size=2) * 50.0
        u_rp, _ = _alloc(layout, tau_rp)
        np.testing.assert_allclose(u_rp, u, atol=1e-12)
        np.testing.assert_allclose((B @ u)[layout.actuated_dofs], tau[layout.actuated_dofs],
                                   atol=1e-9)


@pytest.mark.parametrize("name", LAYOUTS)
def test_huge_demand_respects_limits_and_points_the_right_way(name):
    layout = LAYOUTS[name]
    m = layout.actuated_mask
    rng = np.random.default_rng(11)
    for _ in range(500):
        direction = m * rng.normal(size=6)
        tau = 1e4 * direction / np.linalg.norm(direction)
        u, B = _alloc(layout, tau)
        assert np.all(np.isfinite(u))
        assert np.all(u <= layout.thrust_max_N) and np.all(u >= layout.thrust_min_N)
        assert float((m * (B @ u)) @ tau) > 0.0


def test_redistribution_beats_bare_clipping_when_one_thruster_saturates():
    layout = LAYOUTS["paper-auv"]
    # Surge + sway + yaw all load the front-port thruster: the pseudo-inverse asks 20.5 N of
    # it (limit 20 N) and leaves the others with room, so redistribution can meet the demand.
    tau = np.array([38.0, 10.0, 0.0, 0.0, 0.0, 3.0])
    u_clip, u_pinv = _clipped_pinv(layout, tau)
    over = (u_pinv > layout.thrust_max_N) | (u_pinv < layout.thrust_min_N)
    assert over.sum() == 1 and layout.names[int(np.argmax(over))] == "h_fp"
    u, B = _alloc(layout, tau)
    e_clip = _actuated_error(layout, B, u_clip, tau)
    e_rpi = _actuated_error(layout, B, u, tau)
    assert e_clip > 0.1
    assert e_rpi < 1e-9 < e_clip
    assert np.all(np.abs(u) <= 20.0)


def test_redistribution_never_worse_than_clipping_on_random_saturating_demands():
    rng = np.random.default_rng(5)
    for layout in LAYOUTS.values():
        m = layout.actuated_mask
        better = 0
        for _ in range(400):
            tau = m * rng.normal(size=6) * rng.uniform(10.0, 150.0)
            u_clip, _ = _clipped_pinv(layout, tau)
            u, B = _alloc(layout, tau)
            e_clip = _actuated_error(layout, B, u_clip, tau)
            e_rpi = _actuated_error(layout, B, u, tau)
            assert e_rpi <= e_clip + 1e-9
            better += e_rpi < e_clip - 1e-6
        assert better > 50  # it is strictly better on a good share of them


def test_failed_thruster_is_worked_around():
    """A thruster limited to [0, 0] (failed): the paper-auv's redundancy still meets a
    moderate demand exactly."""
    layout = LAYOUTS["paper-auv"]
    lo = np.array(layout.thrust_min_N)
    hi = np.array(layout.thrust_max_N)
    lo[0] = hi[0] = 0.0
    tau = np.array([8.0, -4.0, 5.0, 0.5, -0.3, 1.0])
    u, B = _alloc(layout, tau, u_min=lo, u_max=hi)
    assert u[0] == 0.0
    np.testing.assert_allclose(B @ u, tau, atol=1e-9)


def test_weights_shift_effort_away_from_a_heavily_weighted_thruster():
    layout = LAYOUTS["paper-auv"]
    tau = np.array([12.0, 3.0, 0.0, 0.0, 0.0, 0.5])
    u_eq, B = _alloc(layout, tau)
    w = np.ones(8)
    w[0] = 100.0
    u_w, _ = _alloc(layout, tau, weights=w)
    assert abs(u_w[0]) < 0.2 * abs(u_eq[0])
    np.testing.assert_allclose(B @ u_w, tau, atol=1e-9)  # still exact: redundancy absorbs it


def test_weighted_solution_matches_the_closed_form():
    layout = LAYOUTS["paper-auv"]
    B = allocation_matrix(layout)
    rng = np.random.default_rng(2)
    w = rng.uniform(0.5, 3.0, size=8)
    tau = _random_feasible(layout, rng, fraction=0.2)
    Winv = np.diag(1.0 / w)
    u_ref = Winv @ B.T @ np.linalg.pinv(B @ Winv @ B.T) @ tau
    assert np.all(np.abs(u_ref) < 20.0)  # unsaturated, so the allocator's answer is u_ref
    u, _ = _alloc(layout, tau, weights=w)
    np.testing.assert_allclose(u, u_ref, atol=1e-9)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zeros(bad):
    layout = LAYOUTS["paper-auv"]
    tau = np.array([1.0, 2.0, 3.0, 0.1, 0.1, 0.1])
    tau_bad = tau.copy()
    tau_bad[2] = bad
    u, _ = _alloc(layout, tau_bad)
    np.testing.assert_array_equal(u, 0.0)
    w = np.ones(8)
    w[1] = bad
    u, _ = _alloc(layout, tau, weights=w)
    np.testing.assert_array_equal(u, 0.0)


def test_zero_demand_gives_zero_thrust():
    for layout in LAYOUTS.values():
        u, _ = _alloc(layout, np.zeros(6))
        np.testing.assert_array_equal(u, 0.0)


@settings(max_examples=300, deadline=None)
@given(
    tau=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=6, max_size=6),
    name=st.sampled_from(sorted(LAYOUTS)),
)
def test_property_any_finite_demand_gives_finite_thrust_within_limits(tau, name):
    layout = LAYOUTS[name]
    u, _ = _alloc(layout, np.array(tau))
    assert np.all(np.isfinite(u))
    assert np.all(u <= layout.thrust_max_N) and np.all(u >= layout.thrust_min_N)


# --- thruster lag ---------------------------------------------------------------------------


def test_first_order_lag_step_response_matches_analytic_under_rk4():
    T = paper_auv_layout().time_constant_s
    u_cmd = np.array([10.0, -5.0, 20.0, 0.0])
    u = np.zeros(4)
    dt = 1e-3
    worst = 0.0
    for k in range(1, 501):
        k1 = thruster_rates(u_cmd, u, T)
        k2 = thruster_rates(u_cmd, u + 0.5 * dt * k1, T)
        k3 = thruster_rates(u_cmd, u + 0.5 * dt * k2, T)
        k4 = thruster_rates(u_cmd, u + dt * k3, T)
        u = u + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        exact = u_cmd * (1.0 - math.exp(-k * dt / T))
        worst = max(worst, float(np.max(np.abs(u - exact))))
    assert worst < 1e-6


def test_thruster_rates_is_zero_at_the_command():
    u = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(thruster_rates(u, u, 0.08), 0.0)
