"""Ocean current models, world frame {I} (x into the panel, z down).

The paper's section 4.1 disturbs the UVMS with v_i = 0.1 sin(pi t / 25) m/s on x, y and z: the
"sine" model with amplitude 0.1 m/s and period 50 s. The plant needs the fluid velocity and its
time derivative (the added-mass force acts on the relative acceleration), so every model returns
both. "gauss-markov" is a first-order Gauss-Markov (Ornstein-Uhlenbeck) process per axis, the
usual slowly varying current model (Fossen 2011, section 8.3), advanced with its exact
discretisation outside the integrator (it is held constant over a physics step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CURRENT_MODELS = ("none", "constant", "sine", "gauss-markov")


def _vec3(name: str, value) -> tuple[float, float, float]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class CurrentParams:
    """Current model settings (vectors are stored as tuples: hashable and immutable).

    Attributes:
        model: "none" | "constant" | "sine" | "gauss-markov".
        velocity_mps: (3,) world-frame current velocity, m/s: the "constant" value and the
            "gauss-markov" mean. Ignored by "sine" and "none".
        amplitude_mps: (3,) "sine" amplitude per world axis, m/s.
        period_s: "sine" period, s (> 0). The paper's sin(pi t / 25) has period 50 s.
        std_mps: (3,) "gauss-markov" stationary standard deviation per axis, m/s (>= 0).
        time_constant_s: "gauss-markov" correlation time T, s (> 0).
    """

    model: str = "none"
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period_s: float = 50.0
    std_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    time_constant_s: float = 60.0

    def __post_init__(self) -> None:
        if self.model not in CURRENT_MODELS:
            raise ValueError(f"model must be one of {CURRENT_MODELS}, got {self.model!r}")
        object.__setattr__(self, "velocity_mps", _vec3("velocity_mps", self.velocity_mps))
        object.__setattr__(self, "amplitude_mps", _vec3("amplitude_mps", self.amplitude_mps))
        std = _vec3("std_mps", self.std_mps)
        if min(std) < 0.0:
            raise ValueError(f"std_mps must be >= 0, got {std}")
        object.__setattr__(self, "std_mps", std)
        for name in ("period_s", "time_constant_s"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True, eq=False)
class CurrentState:
    """Gauss-Markov process state: the current velocity v_world_mps (3,), m/s, world axes.

    The other models ignore it. Equality is identity (it holds an array).
    """

    v_world_mps: np.ndarray


def initial_current_state(params: CurrentParams, rng: np.random.Generator) -> CurrentState:
    """Gauss-Markov: a draw from the stationary distribution, mean + std * N(0, 1) per axis.

    Starting at the mean would make the first ~T seconds of every run less variable than the
    rest. The other models return the mean without touching rng.
    """
    mean = np.array(params.velocity_mps)
    if params.model != "gauss-markov":
        return CurrentState(v_world_mps=mean)
    return CurrentState(v_world_mps=mean + np.array(params.std_mps) * rng.standard_normal(3))


def current_world(
    t_s: float, params: CurrentParams, state: CurrentState
) -> tuple[np.ndarray, np.ndarray]:
    """(v_world_mps (3,), a_world_mps2 (3,)): fluid velocity and its time derivative at t_s."""
    model = params.model
    if model == "sine":
        amp = np.array(params.amplitude_mps)
        w = 2.0 * math.pi / params.period_s
        return amp * math.sin(w * t_s), amp * (w * math.cos(w * t_s))
    if model == "constant":
        return np.array(params.velocity_mps), np.zeros(3)
    if model == "gauss-markov":
        v = np.array(state.v_world_mps, dtype=float)
        # The drift part of dv = -(v - mean)/T dt + sigma dW: the white-noise part has no
        # derivative, and the process is held constant between advance_current calls anyway.
        return v, -(v - np.array(params.velocity_mps)) / params.time_constant_s
    return np.zeros(3), np.zeros(3)


def advance_current(
    params: CurrentParams, state: CurrentState, dt_s: float, rng: np.random.Generator
) -> CurrentState:
    """State after dt_s: the exact discretisation of the Ornstein-Uhlenbeck process.

    x_{k+1} = mean + phi (x_k - mean) + std sqrt(1 - phi^2) n, phi = exp(-dt/T), n ~ N(0, I):
    stationary N(mean, std^2) and lag-k autocorrelation phi^k for any dt. Other models return
    the state unchanged (and draw nothing).
    """
    if params.model != "gauss-markov":
        return state
    phi = math.exp(-float(dt_s) / params.time_constant_s)
    mean = np.array(params.velocity_mps)
    std = np.array(params.std_mps)
    x = np.asarray(state.v_world_mps, dtype=float)
    kick = std * math.sqrt(max(1.0 - phi * phi, 0.0))
    x_next = mean + phi * (x - mean) + kick * rng.standard_normal(3)
    return CurrentState(v_world_mps=x_next)
