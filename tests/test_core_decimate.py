"""core/decimate.py: bounded_indices keeps the line within its tolerance of every sample."""

import numpy as np
import pytest

from uvms.core.decimate import bounded_indices, tolerance


def _line(y, k):
    return np.interp(np.arange(y.size), k, y[k])


@pytest.mark.parametrize("seed", range(5))
def test_the_line_through_the_kept_samples_is_within_the_tolerance_of_every_sample(seed):
    """Smooth, noisy, stepped and gappy pieces in one series: every finite sample is within its
    tolerance of the line; the first and last are kept; the smooth piece needs few samples."""
    rng = np.random.default_rng(seed)
    n = 30_000
    t = np.arange(n) * 1e-3
    y = np.exp(-t)                                         # smooth
    y[10_000:14_000] += 0.05 * rng.standard_normal(4000)   # noisy
    y[17_000:] += 0.3                                      # a step
    y[21_000:21_500] = np.nan                              # a gap
    y[25_000] = 4.0                                        # a one-sample spike
    tol = tolerance(y, 1e-3, 1e-4)
    k = bounded_indices(y, tol)
    assert k[0] == 0 and k[-1] == n - 1 and np.all(np.diff(k) > 0)
    fin = np.isfinite(y)
    line = _line(y, k)
    assert np.all(np.abs(line - y)[fin] <= tol[fin])
    assert {16_999, 17_000, 25_000} <= set(k.tolist())
    assert {20_999, 21_000, 21_499, 21_500} <= set(k.tolist())  # the gap's edges: the line breaks
    assert np.sum(k < 10_000) < 300                             # the smooth 10 s: a few hundred


def test_a_constant_keeps_the_coarse_grid_only_and_a_short_series_is_whole():
    assert bounded_indices(np.full(5000, 2.5), 0.0).tolist() == list(range(0, 5000, 256)) + [4999]
    assert bounded_indices(np.array([1.0, 2.0]), 0.0).tolist() == [0, 1]


def test_a_zero_tolerance_keeps_every_sample_off_a_straight_line():
    y = np.random.default_rng(1).standard_normal(1000)
    assert bounded_indices(y, 0.0).size == 1000
    ramp = np.arange(1000.0)
    assert bounded_indices(ramp, 0.0).size < 10


def test_the_tolerance_is_relative_plus_a_floor_of_the_range():
    y = np.array([0.0, 1.0, -10.0, np.nan])
    np.testing.assert_allclose(tolerance(y, 0.1, 0.01), [0.11, 0.21, 1.11, 0.0])
    np.testing.assert_allclose(tolerance(y, 0.1, 0.01, scale=100.0), [1.0, 1.1, 2.0, 0.0])


def test_irregular_sample_times_are_drawn_in_time():
    """Live samples come unevenly (a dropped telemetry message): the bound holds over the times
    themselves, not over the indices."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.choice([0.01, 0.01, 0.01, 0.05], size=3000))
    y = np.sin(0.2 * t) + (t > 12.0) * 0.5
    tol = tolerance(y, 1e-3, 1e-4)
    k = bounded_indices(y, tol, t)
    assert np.all(np.abs(np.interp(t, t[k], y[k]) - y) <= tol)
    assert k.size < t.size / 2
