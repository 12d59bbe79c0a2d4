"""Current models: the paper's sine, constant, none, and the Gauss-Markov process statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms.sim.current import (
    CurrentParams,
    CurrentState,
    advance_current,
    current_world,
    initial_current_state,
)

PAPER = CurrentParams(model="sine", amplitude_mps=(0.1, 0.1, 0.1), period_s=50.0)
NO_STATE = CurrentState(v_world_mps=np.zeros(3))


def test_sine_matches_the_papers_formula():
    # Section 4.1: v_i = 0.1 sin(pi t / 25) m/s, i in {x, y, z}.
    for t in (0.0, 3.7, 12.5, 25.0, 37.5, 61.2, 400.0):
        v, _ = current_world(t, PAPER, NO_STATE)
        np.testing.assert_allclose(v, 0.1 * math.sin(math.pi * t / 25.0), atol=1e-15)


def test_sine_acceleration_is_the_derivative():
    h = 1e-4
    for t in (0.0, 3.7, 12.5, 30.0, 61.2):
        _, a = current_world(t, PAPER, NO_STATE)
        v_plus, _ = current_world(t + h, PAPER, NO_STATE)
        v_minus, _ = current_world(t - h, PAPER, NO_STATE)
        # Central difference error h^2/6 |v'''| = 1e-8/6 * 0.1 (2 pi/50)^3 ~ 3e-12.
        np.testing.assert_allclose(a, (v_plus - v_minus) / (2 * h), atol=1e-10)
    _, a0 = current_world(0.0, PAPER, NO_STATE)
    np.testing.assert_allclose(a0, 0.1 * math.pi / 25.0, rtol=1e-14)


def test_constant_is_constant_with_zero_acceleration():
    params = CurrentParams(model="constant", velocity_mps=(0.05, -0.02, 0.01))
    rng = np.random.default_rng(0)
    state = initial_current_state(params, rng)
    for t in (0.0, 1.0, 1e3):
        v, a = current_world(t, params, state)
        np.testing.assert_array_equal(v, [0.05, -0.02, 0.01])
        np.testing.assert_array_equal(a, 0.0)
    assert advance_current(params, state, 0.1, rng) is state


def test_none_is_still_water():
    params = CurrentParams()
    v, a = current_world(12.0, params, initial_current_state(params, np.random.default_rng(0)))
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)


def test_non_random_models_do_not_consume_the_rng():
    rng = np.random.default_rng(5)
    ref = np.random.default_rng(5).standard_normal()
    for params in (PAPER, CurrentParams(model="constant"), CurrentParams()):
        advance_current(params, initial_current_state(params, rng), 0.1, rng)
    assert rng.standard_normal() == ref


GM = CurrentParams(
    model="gauss-markov",
    velocity_mps=(0.05, -0.02, 0.0),
    std_mps=(0.02, 0.05, 0.01),
    time_constant_s=1.0,
)


def _gm_run(params, dt, n, seed):
    rng = np.random.default_rng(seed)
    state = initial_current_state(params, rng)
    out = np.empty((n, 3))
    for k in range(n):
        out[k] = state.v_world_mps
        state = advance_current(params, state, dt, rng)
    return out


@pytest.fixture(scope="module")
def gm_series():
    return _gm_run(GM, dt=0.1, n=200_000, seed=2024)


def test_gauss_markov_stationary_mean_and_std(gm_series):
    """Tolerances, for an AR(1) series of N samples with phi = exp(-dt/T) = 0.905:
    SE(mean) = std sqrt((1 + phi) / ((1 - phi) N)) (= 0.0098 std here) and
    SE(std) = std sqrt((1 + phi^2) / (2 (1 - phi^2) N)) (= 0.0050 std); we allow 5 SE."""
    x = gm_series
    n = x.shape[0]
    phi = math.exp(-0.1 / GM.time_constant_s)
    mean = np.array(GM.velocity_mps)
    std = np.array(GM.std_mps)
    se_mean = std * math.sqrt((1 + phi) / ((1 - phi) * n))
    se_std = std * math.sqrt((1 + phi**2) / (2 * (1 - phi**2) * n))
    assert np.all(np.abs(x.mean(axis=0) - mean) < 5 * se_mean)
    assert np.all(np.abs(x.std(axis=0) - std) < 5 * se_std)


def test_gauss_markov_autocorrelation_is_phi_to_the_k(gm_series):
    """Bartlett's formula for AR(1): var(r_k) = [(1 + phi^2)(1 - phi^(2k)) / (1 - phi^2)
    - 2 k phi^(2k)] / N; we allow 5 standard errors."""
    x = gm_series - gm_series.mean(axis=0)
    n = x.shape[0]
    phi = math.exp(-0.1 / GM.time_constant_s)
    for k in (1, 5, 20):
        var_r = ((1 + phi**2) * (1 - phi ** (2 * k)) / (1 - phi**2) - 2 * k * phi ** (2 * k)) / n
        r_k = (x[:-k] * x[k:]).sum(axis=0) / (x * x).sum(axis=0)
        assert np.all(np.abs(r_k - phi**k) < 5 * math.sqrt(var_r)), (k, r_k, phi**k)


def test_gauss_markov_discretisation_is_exact_for_large_steps():
    """With dt = 2 T (phi = 0.135) the samples are still N(mean, std^2): no dt-dependent
    variance, unlike Euler-Maruyama. 50k nearly independent samples: 5 SE tolerances."""
    x = _gm_run(GM, dt=2.0, n=50_000, seed=7)
    phi = math.exp(-2.0)
    n = x.shape[0]
    std = np.array(GM.std_mps)
    se_std = std * math.sqrt((1 + phi**2) / (2 * (1 - phi**2) * n))
    assert np.all(np.abs(x.std(axis=0) - std) < 5 * se_std)


def test_gauss_markov_initial_state_is_a_stationary_draw():
    rng = np.random.default_rng(11)
    x = np.array([initial_current_state(GM, rng).v_world_mps for _ in range(20_000)])
    std = np.array(GM.std_mps)
    se_mean = std / math.sqrt(20_000)
    assert np.all(np.abs(x.mean(axis=0) - np.array(GM.velocity_mps)) < 5 * se_mean)
    np.testing.assert_allclose(x.std(axis=0), std, rtol=5 / math.sqrt(2 * 20_000))


def test_gauss_markov_velocity_and_drift():
    state = CurrentState(v_world_mps=np.array([0.1, 0.0, -0.02]))
    v, a = current_world(3.0, GM, state)
    np.testing.assert_array_equal(v, state.v_world_mps)
    np.testing.assert_allclose(a, -(v - np.array(GM.velocity_mps)) / GM.time_constant_s)


def test_gauss_markov_same_seed_same_sequence():
    a = _gm_run(GM, dt=0.1, n=500, seed=3)
    b = _gm_run(GM, dt=0.1, n=500, seed=3)
    c = _gm_run(GM, dt=0.1, n=500, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="model"):
        CurrentParams(model="tidal")
    with pytest.raises(ValueError, match="period_s"):
        CurrentParams(model="sine", period_s=0.0)
    with pytest.raises(ValueError, match="std_mps"):
        CurrentParams(model="gauss-markov", std_mps=(0.1, -0.1, 0.0))
    with pytest.raises(ValueError, match="amplitude_mps"):
        CurrentParams(model="sine", amplitude_mps=(0.1, 0.1))


def test_params_are_hashable_and_compare_by_value():
    assert CurrentParams(model="sine", amplitude_mps=[0.1, 0.1, 0.1], period_s=50) == PAPER
    assert hash(CurrentParams(model="sine", amplitude_mps=(0.1, 0.1, 0.1))) == hash(PAPER)
