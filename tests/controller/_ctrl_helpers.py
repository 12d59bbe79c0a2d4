"""Shared helpers of the controller tests (rotations, finite differences, waiting on the bus)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

# wait_until: the bus tests' helper (poll a predicate within a bound: no timing assertion)
sys.path.insert(0, str(Path(__file__).parents[1] / "bus"))
from bus_helpers import wait_until  # noqa: E402,F401


def expm_so3(w) -> np.ndarray:
    """Rodrigues: exp(S(w))."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w)
    S = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        return np.eye(3) + S
    return np.eye(3) + np.sin(th) / th * S + (1 - np.cos(th)) / th**2 * S @ S


def log_so3(R) -> np.ndarray:
    """vee(log R) for rotations away from pi."""
    c = np.clip((np.trace(R) - 1) / 2, -1, 1)
    th = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    if th < 1e-9:
        return v
    return v * th / np.sin(th)


def random_rotation(rng, max_angle=np.pi) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return expm_so3(axis * rng.uniform(-max_angle, max_angle))
