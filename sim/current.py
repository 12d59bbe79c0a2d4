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

import numba as nb
import numpy as np

from uvms.core.memo import IdentityMemo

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


#: the models' codes in ``current_vector`` (CURRENT_MODELS' order)
CM_NONE, CM_CONSTANT, CM_SINE, CM_GAUSS_MARKOV = range(4)
#: offsets of ``current_vector``: the model's code, the mean (3), the sine's amplitude (3), its
#: period, the Gauss-Markov std (3) and time constant
CV_MODEL, CV_MEAN, CV_AMP, CV_PERIOD, CV_STD, CV_TAU = 0, 1, 4, 7, 8, 11
N_CV = 12

_PACKED = IdentityMemo()


def current_vector(params: CurrentParams) -> np.ndarray:
    """``params`` packed for the kernels below (``CV_*`` offsets)."""
    return _PACKED(params, _pack)


def _pack(params: CurrentParams) -> np.ndarray:
    v = np.empty(N_CV)
    v[CV_MODEL] = CURRENT_MODELS.index(params.model)
    v[CV_MEAN:CV_MEAN + 3] = params.velocity_mps
    v[CV_AMP:CV_AMP + 3] = params.amplitude_mps
    v[CV_PERIOD] = params.period_s
    v[CV_STD:CV_STD + 3] = params.std_mps
    v[CV_TAU] = params.time_constant_s
    v.setflags(write=False)
    return v


@nb.njit(cache=True)
def current_world_kernel(cv, t_s, v_state):
    """(v_world_mps (3,), a_world_mps2 (3,)) at ``t_s``: see ``current_world``."""
    model = int(cv[CV_MODEL])
    if model == CM_SINE:
        amp = cv[CV_AMP:CV_AMP + 3].copy()
        w = 2.0 * math.pi / cv[CV_PERIOD]
        return amp * math.sin(w * t_s), amp * (w * math.cos(w * t_s))
    if model == CM_CONSTANT:
        return cv[CV_MEAN:CV_MEAN + 3].copy(), np.zeros(3)
    if model == CM_GAUSS_MARKOV:
        v = v_state.copy()
        # The drift part of dv = -(v - mean)/T dt + sigma dW: the white-noise part has no
        # derivative, and the process is held constant between advance_current calls anyway.
        return v, -(v - cv[CV_MEAN:CV_MEAN + 3]) / cv[CV_TAU]
    return np.zeros(3), np.zeros(3)


@nb.njit(cache=True)
def advance_current_kernel(cv, v_state, dt_s, rng):
    """The Gauss-Markov state after dt_s (``advance_current``); the others' state as it is."""
    if int(cv[CV_MODEL]) != CM_GAUSS_MARKOV:
        return v_state
    phi = math.exp(-dt_s / cv[CV_TAU])
    mean = cv[CV_MEAN:CV_MEAN + 3]
    kick = cv[CV_STD:CV_STD + 3] * math.sqrt(max(1.0 - phi * phi, 0.0))
    return mean + phi * (v_state - mean) + kick * rng.standard_normal(3)


def current_world(
    t_s: float, params: CurrentParams, state: CurrentState
) -> tuple[np.ndarray, np.ndarray]:
    """(v_world_mps (3,), a_world_mps2 (3,)): fluid velocity and its time derivative at t_s."""
    return current_world_kernel(current_vector(params), float(t_s),
                                np.ascontiguousarray(state.v_world_mps, dtype=np.float64))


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
    x = np.ascontiguousarray(state.v_world_mps, dtype=np.float64)
    return CurrentState(v_world_mps=advance_current_kernel(current_vector(params), x, float(dt_s), rng))


@nb.njit(cache=True)
def current_velocities(cv, t_s, v_states):
    """(n, 3) current velocities at the times ``t_s`` (n,) from the process states (n, 3): the
    first output of ``current_world_kernel`` at each (a run's logged ``v_c`` columns)."""
    out = np.empty((t_s.shape[0], 3))
    for k in range(t_s.shape[0]):
        v, _ = current_world_kernel(cv, t_s[k], v_states[k].copy())
        out[k, :] = v
    return out
