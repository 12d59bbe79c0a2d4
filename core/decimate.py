"""Fewer samples of a long series, each way with a stated guarantee (pure numpy).

- :func:`minmax_indices`: each bucket's min and max sample (and the first and last): a line through
  them keeps every excursion, however short (the figures, uvms/report.py; the recordings' noisy
  second-level signals, uvms/record.py).
- :func:`stride_indices`: every k-th sample (and the last): for bands known to be smooth.
- :func:`bounded_indices`: as few samples as keep the straight line between kept samples within
  ``tol`` of *every* dropped one (the recordings, uvms/record.py and server/recorder.py). A smooth
  envelope needs a few hundred samples a minute; a jump or a contact transient keeps every sample
  around it.

All return sorted, unique indices into the series, with its first and last sample.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["bounded_indices", "minmax_indices", "stride_indices", "tolerance"]

#: bounded_indices' refinement: candidate strides, coarse to fine (the last must be 1)
_STRIDES = (256, 64, 16, 4, 1)


def minmax_indices(y: np.ndarray, max_points: int) -> np.ndarray:
    """Sorted sample indices keeping each bucket's min and max (and the first and last sample):
    at most ``max_points`` (+2) of them, so a plotted line keeps every excursion. NaN is neither
    a min nor a max."""
    y = np.asarray(y, float)
    n = y.shape[0]
    if n <= max_points:
        return np.arange(n)
    b = math.ceil(n / (max_points // 2))
    m = (n // b) * b
    Y = y[:m].reshape(-1, b)
    nan = np.isnan(Y)
    imin = np.argmin(np.where(nan, np.inf, Y), axis=1)
    imax = np.argmax(np.where(nan, -np.inf, Y), axis=1)
    base = np.arange(Y.shape[0]) * b
    idx = np.concatenate([[0], base + imin, base + imax, np.arange(m, n, b), [n - 1]])
    return np.unique(idx)


def stride_indices(n: int, max_points: int) -> np.ndarray:
    """Every k-th index (and the last) so that at most ``max_points`` remain: for smooth bands."""
    if n <= max_points:
        return np.arange(n)
    step = math.ceil(n / max_points)
    return np.unique(np.r_[np.arange(0, n, step), n - 1])


def tolerance(y: np.ndarray, rel: float, of_range: float, scale: float | None = None) -> np.ndarray:
    """A per-sample tolerance ``rel * |y| + of_range * R``: relative to the value (a decaying
    envelope stays as exact late as early) plus a floor of the range ``R`` (the finite max - min of
    ``y``, or ``scale`` when given: the range of the plot it shares). Zero where ``y`` is not
    finite."""
    y = np.asarray(y, float)
    fin = np.isfinite(y)
    if scale is None:
        scale = float(np.ptp(y[fin])) if fin.any() else 0.0
    return np.where(fin, rel * np.abs(np.where(fin, y, 0.0)) + of_range * scale, 0.0)


def bounded_indices(y: np.ndarray, tol: np.ndarray | float, t: np.ndarray | None = None) -> np.ndarray:
    """Sorted indices ``k`` such that ``np.interp(t[i], t[k], y[k])`` is within ``tol[i]`` of
    ``y[i]`` at every finite sample ``i``: ``t`` the sample times, increasing (default the
    indices, as for a fixed control period).

    Coarse to fine: keep every 256th sample; every stretch between two kept samples whose line
    misses a sample by more than the tolerance is refined to every 64th sample inside it, then
    16th, 4th and every one. Non-finite samples are gaps: the first and last of each gap and its
    neighbours are kept (a plot breaks the line there), a stretch touching a gap is refined."""
    y = np.asarray(y, float)
    n = y.shape[0]
    if n <= 2:
        return np.arange(n)
    tol = np.broadcast_to(np.asarray(tol, float), (n,))
    fin = np.isfinite(y)
    keep = np.zeros(n, bool)
    keep[::_STRIDES[0]] = True
    keep[-1] = True
    edges = np.flatnonzero(np.diff(fin.astype(np.int8)))
    keep[edges] = True
    keep[edges + 1] = True
    x = np.arange(n, dtype=np.float64) if t is None else np.asarray(t, dtype=np.float64)
    for stride in _STRIDES[1:]:
        k = np.flatnonzero(keep)
        line = np.interp(x, x[k], y[k])  # NaN wherever a kept end is NaN: refined below
        bad = fin & ~(np.abs(line - y) <= tol)
        if not bad.any():
            break
        j = np.unique(np.searchsorted(k, np.flatnonzero(bad), side="right") - 1)
        start, end = k[j], k[np.minimum(j + 1, k.size - 1)]
        count = np.maximum((end - start + stride - 1) // stride, 1)
        step = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        keep[np.repeat(start, count) + stride * step] = True
    return np.flatnonzero(keep)
