"""Recovery: a guarded, model-free approach of the tool to the panel, and the contact test that
decides when the prescribed-performance law can take over (docs/method.md, "Recovery").

Why. The force envelope needs f_min < f(0) < f_max and, at the law's start (rho(0) = 1),
-M_lower < f(0) - f_d < M_upper (eqs. 11-12): without contact (f = 0) the law cannot start. After a
breach or an e-stop with the tool off the panel, ``arm`` therefore runs this approach first:

* **the move**: the tool's reference velocity along the panel normal (world x, the law's force
  row) is ``v_n = v_max sat((f_target - f) / f_target)``: ``v_max`` (``speed_mps``, a few cm/s)
  while there is no force, slowing down linearly as the force builds up, backing off above
  ``f_target`` (a saturated proportional force loop, no stiffness needed). y, z and the orientation
  are held where the approach started: ``ydot_r, zdot_r = sat(-k_h (p - p_hold), v_max)`` and
  ``omega_r = -k_h phi`` (``phi`` the rotation vector from ``R_hold`` to the tool's orientation,
  world axes: to first order the corrected eq. 9c's ``L^T omega_r = -k_h e_o``, and right at any
  angle, where L is singular at 90 deg), ``k_h = hold_gain_per_s``, where
  ``R_hold`` is the start's orientation, or the reference's when the start's orientation error is
  outside ``hold_window_fraction`` of the law's orientation window or the start is more than
  90 deg off (a disarmed vehicle that drifted and turned, a wrist spun: the law could not start
  there; the hand-over also needs the orientation errors inside that window and the angle below
  90 deg, e_o being blind at 180 deg); that turn back is bounded by ``turn_rate_radps`` and made
  before the tool moves toward the panel; the orientation guard and the time guard allow for it), and
  ``p_hold`` is the start point kept within ``hold_window_fraction`` of the law's start window around
  the path reference, ``p_hold = p_d + clip(p_start - p_d, -h M_lower, h M_upper)`` (with the reference's
  rate fed forward while clipped): a start inside that window is held where it is; one outside (the
  vehicle drifted along the panel too) is brought back to its edge, so the law can start at contact;
* **the inner loop** is the hardened PPC's, linearised (as the baselines use it): the task
  velocity resolved by the same weighted inverse and posture task (eq. 18), the arm's compensation
  of the vehicle's measured velocity error, then ``tau = g (zeta_r - zeta) + d_hat + J^T [f n; 0]``
  with ``g = 4 K_zeta / rho_zeta_inf^2`` (the level-II law's linear gain at xi_zeta = 0), the same
  bounded integral ``d_hat`` and the same clamp at ``tau_max``;
* **contact**: the (filtered) force strictly inside the contact window (:func:`contact_window`:
  the design's (f_min, f_max) and the law's start window (f_d - M_lower, f_d + M_upper), shrunk by
  ``margin_N`` on each side) and the y, z errors inside the law's start window with the same
  fraction of room ((h + 1) / 2 of it), for ``dwell_s`` without interruption; the node then
  re-initialises the law at that sample (new envelopes from the current errors) and hands over;
* **guards** (after ``settle_s``, except the force ceiling and non-finite inputs, checked from the
  first sample): distance travelled along the normal > ``max_distance_m``,
  force >= f_max, tool speed toward the panel > ``speed_limit_mps``, y/z drift > ``lateral_tolerance_m``,
  time > ``max_time_s`` plus the time the way back along the panel takes (the start's distance from
  ``p_hold`` at ``speed_mps``: a "return to panel" from far along it is not cut short),
  orientation drift (the angle from ``R_hold``) > ``orientation_tolerance`` plus the turn back; the y/z drift is measured
  from ``p_hold`` beyond the distance the start had from it. Any of these stops the
  approach: the tool's velocity is damped to zero by the same inner loop (``zeta_r = 0``) until its
  speed is below ``stop_speed_mps`` or ``stop_time_s`` passed, then the outcome is ``failed`` (the
  node disarms and raises an alarm). A non-finite input fails at once with zero effort.

Pure: ``approach_step(P, A, state, inp, ref)`` is a function of the measurement, the reference and
the parameters; time is ``inp.t_s``; the state (filters, the integral, the start pose, the dwell)
is passed in and returned. No bus, no clock.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from . import approach_kernel as K
from .ppc import ControllerInput, PPCParams, measure_tool, pack_input
from .references import Reference

__all__ = [
    "ApproachParams",
    "approach_params",
    "ApproachState",
    "ApproachTelemetry",
    "Phase",
    "approach_init",
    "approach_step",
    "contact_problem",
    "contact_window",
    "inner_loop",
]

Phase = Literal["moving", "stopping", "contact", "failed"]


def _pos(name: str, v: float, zero_ok: bool = False) -> float:
    v = float(v)
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ValueError(f"ApproachParams.{name}: must be finite and {'>=' if zero_ok else '>'} 0, got {v!r}")
    return v


@dataclass(frozen=True)
class ApproachParams:
    """The approach's settings (SI units). ``None`` fields are resolved in ``__post_init__``.

    speed_mps : m/s, the bound of the commanded normal speed (default 0.02).
    max_distance_m : m, the largest travel along the normal from the start (default 0.25).
    max_time_s : s, the longest approach; None = 2 max_distance / speed + 5 s.
    dwell_s : s, how long the force must stay inside the contact window (default 0.1).
    margin_N : N, the window's margin on each side; None = 10 % of the unshrunk window.
    target_force_N : N, where the move would come to rest; None = the window's middle.
    speed_limit_mps : m/s, the tool's measured speed toward the panel that stops the approach;
        None = 2 speed_mps.
    lateral_tolerance_m : m, the y/z drift from the start that stops it (default 0.05).
    orientation_tolerance : rad, the tool's rotation away from the orientation held that stops it
        (0.15; for small angles |e_o| of eq. 8c).
    hold_gain_per_s : 1/s, the y, z and orientation hold (default 1).
    turn_rate_radps : rad/s, the bound of the tool's angular speed while it turns back to the
        reference's orientation (default 0.3: a faster turn swings the tool into the panel).
    hold_window_fraction : h in (0, 1): y and z are held at the start, kept within h of the law's
        start window (-M_lower, M_upper) around the path reference (default 0.5).
    force_filter_hz : Hz, the approach's own force filter (default 10; 0 = none).
    settle_s : s, the speed, distance-independent drift guards start after this (default 0.5): the
        vehicle may still be moving when the approach starts.
    stop_speed_mps : m/s, a stopping approach is stopped below this tool speed (default 0.005).
    stop_time_s : s, ... or after this long (default 1).
    force_min_N, force_max_N : N, the design's contact floor and force ceiling (the node sets them
        from ``[performance]``).
    """

    speed_mps: float = 0.02
    max_distance_m: float = 0.25
    max_time_s: float | None = None
    dwell_s: float = 0.1
    margin_N: float | None = None
    target_force_N: float | None = None
    speed_limit_mps: float | None = None
    lateral_tolerance_m: float = 0.05
    orientation_tolerance: float = 0.15
    hold_gain_per_s: float = 1.0
    turn_rate_radps: float = 0.3
    hold_window_fraction: float = 0.5
    force_filter_hz: float = 10.0
    settle_s: float = 0.5
    stop_speed_mps: float = 0.005
    stop_time_s: float = 1.0
    force_min_N: float = 0.1
    force_max_N: float = 5.0
    #: rad, the arm posture the approach's null-space posture task pulls to (n_j values); None =
    #: the posture at the approach's start. The controller gives the scenario's initial joints, the
    #: law's own nominal posture: a start after a retract or a drift has the arm twisted to hold the
    #: tool while the vehicle turned, and the turn back resolved by the cheap arm joints twists it
    #: further (joints 1 and 4 counter-rotated by 1.2 rad in the tank, and the law then breached
    #: 0.2 s after the hand-over); pulled to the nominal posture, the vehicle takes the turn instead
    posture_rad: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        st = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if self.posture_rad is not None:
            q = tuple(float(x) for x in self.posture_rad)
            if not q or not all(math.isfinite(x) for x in q):
                raise ValueError(f"ApproachParams.posture_rad: finite angles in rad, got {self.posture_rad!r}")
            st("posture_rad", q)
        for name in ("speed_mps", "max_distance_m", "dwell_s", "lateral_tolerance_m", "orientation_tolerance",
                     "hold_gain_per_s", "turn_rate_radps", "stop_speed_mps", "stop_time_s"):
            st(name, _pos(name, getattr(self, name)))
        for name in ("force_filter_hz", "settle_s", "force_min_N"):
            st(name, _pos(name, getattr(self, name), zero_ok=True))
        st("force_max_N", _pos("force_max_N", self.force_max_N))
        if not self.force_max_N > self.force_min_N:
            raise ValueError("ApproachParams: force_max_N must be > force_min_N")
        st("max_time_s", _pos("max_time_s", 2.0 * self.max_distance_m / self.speed_mps + 5.0
                              if self.max_time_s is None else self.max_time_s))
        st("speed_limit_mps", _pos("speed_limit_mps", 2.0 * self.speed_mps if self.speed_limit_mps is None
                                   else self.speed_limit_mps))
        if not 0.0 < float(self.hold_window_fraction) < 1.0:
            raise ValueError(f"ApproachParams.hold_window_fraction: must be in (0, 1), got {self.hold_window_fraction!r}")
        if self.speed_limit_mps <= self.speed_mps:
            raise ValueError("ApproachParams.speed_limit_mps: must be > speed_mps")
        for name in ("margin_N", "target_force_N"):
            if getattr(self, name) is not None:
                st(name, _pos(name, getattr(self, name), zero_ok=name == "margin_N"))


def approach_params(cfg, speed_mps: float | None = None) -> ApproachParams:
    """The ApproachParams of a scenario's ``[controller.approach]`` (controller.config.ApproachConfig;
    "auto" -> None, resolved by ApproachParams); ``speed_mps`` overrides its speed when given."""
    d = {k: (None if v == "auto" else v) for k, v in cfg.model_dump().items()}
    if speed_mps is not None:
        d["speed_mps"] = speed_mps
        if cfg.speed_limit_mps == "auto":
            d["speed_limit_mps"] = None
    return ApproachParams(**d)


def contact_window(P: PPCParams, A: ApproachParams, f_d_N: float) -> tuple[float, float]:
    """The forces (N) at which the law may start: strictly inside (f_min, f_max) and inside its
    start window (f_d - M_lower, f_d + M_upper) (rho(0) = 1, eqs. 11-12), each side shrunk by
    ``A.margin_N`` (None: 10 % of the unshrunk width). Empty (lo >= hi) if there is no such force."""
    lo = max(A.force_min_N, f_d_N - float(P.M_lower[0]))
    hi = min(A.force_max_N, f_d_N + float(P.M_upper[0]))
    m = 0.1 * (hi - lo) if A.margin_N is None else A.margin_N
    return lo + m, hi - m


def contact_problem(P: PPCParams, A: ApproachParams, f_N: float, f_d_N: float) -> str | None:
    """Why the force ``f_N`` is no usable contact for the law at the reference force ``f_d_N``
    (None when it is strictly inside :func:`contact_window`)."""
    lo, hi = contact_window(P, A, f_d_N)
    if not lo < hi:
        return f"no force can start the law: the contact window ({lo:.3g}, {hi:.3g}) N is empty"
    if not (math.isfinite(f_N) and lo < f_N < hi):
        return f"force {f_N:.3g} N not inside the contact window ({lo:.3g}, {hi:.3g}) N"
    return None


@dataclass(frozen=True)
class ApproachState:
    """The approach's memory. t0_s (s): its start; phase; f_filt_N (N), zeta_filt (n,), p_filt_m (3,)
    and R_filt (3, 3): the filters; p_start_m (3,), R_start (3, 3): the pose held (tool, world);
    dwell_since_s: when the force entered the window (None: outside); stop_since_s: when the
    approach began stopping; d_hat (n,): the inner loop's load estimate; q_nom (n_j,): the posture
    task's target; reason: why it stopped (or what it found)."""

    t0_s: float
    phase: Phase
    f_filt_N: float
    zeta_filt: np.ndarray
    p_filt_m: np.ndarray
    R_filt: np.ndarray
    p_start_m: np.ndarray
    R_start: np.ndarray
    d_hat: np.ndarray
    q_nom: np.ndarray
    dwell_since_s: float | None = None
    stop_since_s: float | None = None
    reason: str = ""
    yz_excess_m: float | None = None  #: m, how far the start was from p_hold (set at the first step)
    #: the orientation held (world, tool): the start's, or the reference's when the start is outside
    #: the hold window of the law's orientation window (set at the first step; None before)
    R_hold: np.ndarray | None = None
    o_excess: float | None = None  #: |e_o| of the start against R_hold (set at the first step)


@dataclass(frozen=True)
class ApproachTelemetry:
    """One approach step. e (6,): the law's errors against the reference (eq. 8, filtered force);
    e_zeta, zeta_r (n,); f_filt_N (N); v_normal_mps: the tool's speed along the normal (+ toward
    the panel); distance_m: travelled along the normal; hold_m: p_hold (y, z), m; window_N: the contact window; phase;
    new_phase: the phase changed at this step (None if not); reason: why."""

    t_s: float
    e: np.ndarray
    e_zeta: np.ndarray
    zeta_r: np.ndarray
    f_filt_N: float
    v_normal_mps: float
    distance_m: float
    window_N: tuple[float, float]
    hold_m: np.ndarray
    phase: Phase
    new_phase: Phase | None = None
    reason: str = ""


@functools.lru_cache(maxsize=64)  # called with the same few (cut-off, period) pairs at every sample
def _alpha(fc_hz: float, dt_s: float) -> float:
    return 1.0 if fc_hz <= 0 else float(1.0 - np.exp(-2.0 * np.pi * fc_hz * dt_s))


def approach_init(P: PPCParams, A: ApproachParams, inp: ControllerInput) -> ApproachState:
    """The approach starting at ``inp``: the pose to hold is the tool's now, filters at the
    measurement, the integral at zero. A non-finite input starts it ``failed``."""
    n, nj = P.n, P.kin.n_joints
    u = np.asarray(pack_input(inp, Reference(0.0, 0.0, 0.0, np.zeros(2), np.zeros(2), np.eye(3), np.zeros(3))))
    if not np.all(np.isfinite(u)) or float(np.dot(inp.q_world_vehicle, inp.q_world_vehicle)) < 1e-12:
        z = np.zeros(3)
        return ApproachState(0.0, "failed", 0.0, np.zeros(n), z, np.eye(3), z, np.eye(3), np.zeros(n),
                             np.zeros(nj), reason="a non-finite input at the start")
    _, q, _, p_t, R_e, zeta = measure_tool(P.kin, P.vehicle_dofs, inp)
    q_nom = (np.asarray(P.posture_target, dtype=float) if P.posture_target is not None
             else np.asarray(A.posture_rad, dtype=float) if A.posture_rad is not None and len(A.posture_rad) == nj
             else q.copy())
    return ApproachState(float(inp.t_s), "moving", float(inp.f_meas_N), zeta, p_t, R_e, p_t.copy(), R_e.copy(),
                         np.zeros(n), q_nom)


@functools.lru_cache(maxsize=64)  # one per (ApproachParams, control period): the same few at every sample
def _packed(A: ApproachParams, dt_s: float) -> np.ndarray:
    """The approach's scalars for controller/approach_kernel.py (its ``AP_*`` offsets; NaN: None)."""
    ap = np.empty(K.N_AP)
    nan = float("nan")
    for i, v in ((K.AP_AF, _alpha(A.force_filter_hz, dt_s)), (K.AP_HOLD_FRAC, A.hold_window_fraction),
                 (K.AP_SPEED, A.speed_mps), (K.AP_HOLD_GAIN, A.hold_gain_per_s), (K.AP_TURN_RATE, A.turn_rate_radps),
                 (K.AP_TARGET_F, nan if A.target_force_N is None else A.target_force_N),
                 (K.AP_F_MIN, A.force_min_N), (K.AP_F_MAX, A.force_max_N),
                 (K.AP_MARGIN, nan if A.margin_N is None else A.margin_N), (K.AP_SPEED_LIMIT, A.speed_limit_mps),
                 (K.AP_LATERAL_TOL, A.lateral_tolerance_m), (K.AP_ORIENT_TOL, A.orientation_tolerance),
                 (K.AP_MAX_DIST, A.max_distance_m), (K.AP_MAX_TIME, A.max_time_s), (K.AP_SETTLE, A.settle_s),
                 (K.AP_STOP_SPEED, A.stop_speed_mps), (K.AP_STOP_TIME, A.stop_time_s), (K.AP_DWELL, A.dwell_s)):
        ap[i] = v
    ap.setflags(write=False)
    return ap


_PHASE_CODE = {name: i for i, name in enumerate(K.PHASES)}


def _none(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _reason(A: ApproachParams, why: int, o: np.ndarray) -> str:
    """The words of a phase change (controller/approach_kernel.py ``WHY_*``), for the pilot."""
    f, excess, o_excess = o[K.O_F], o[K.O_EXCESS], o[K.O_O_EXCESS]
    if why == K.WHY_FORCE_CEILING:
        return f"force {f:.3g} N reached the ceiling f_max = {A.force_max_N:g} N"
    if why == K.WHY_SPEED:
        return f"tool speed toward the panel {o[K.O_V_N]:.3g} m/s above the limit {A.speed_limit_mps:g} m/s"
    if why == K.WHY_DRIFT:
        return (f"the tool drifted {1e3 * o[K.O_DRIFT]:.0f} mm along the panel "
                f"from where it is held (tolerance {1e3 * (A.lateral_tolerance_m + excess):.0f} mm)")
    if why == K.WHY_ORIENTATION:
        return (f"the tool's orientation drifted {o[K.O_PHI]:.3g} rad from the "
                f"orientation held (tolerance {A.orientation_tolerance + o_excess:.3g} rad)")
    if why == K.WHY_DISTANCE:
        return f"no contact within {A.max_distance_m:g} m of travel"
    if why == K.WHY_TIME:  # plus the way back along the panel, and the turn back when it must
        return f"no contact within {A.max_time_s + excess / A.speed_mps + K.turn_time_s(A.turn_rate_radps, A.hold_gain_per_s, o_excess):.3g} s"
    if why == K.WHY_CONTACT:
        return (f"contact: force {f:.3g} N inside ({o[K.O_LO]:.3g}, {o[K.O_HI]:.3g}) N for {A.dwell_s:g} s, "
                f"after {o[K.O_DIST] * 1e3:.0f} mm and {o[K.O_ELAPSED]:.2f} s")
    if why == K.WHY_NONFINITE:
        return "a non-finite input: zero effort"
    return "a numerical failure in the approach law"


def approach_step(P: PPCParams, A: ApproachParams, state: ApproachState, inp: ControllerInput, ref: Reference):
    """One sample of the approach: (tau (6 + n_j,), ApproachTelemetry, new ApproachState).

    tau = [F_body, T_body, tau_joints] as ``ppc_step``: finite and within +-tau_max; zero once
    the phase is ``contact`` or ``failed`` (the node hands over or disarms). The numerics are one
    call of controller/approach_kernel.py; this function keeps the state and the words."""
    n, nj = P.n, P.kin.n_joints
    if state.phase in ("contact", "failed"):
        zn = np.zeros(n)
        lo, hi = contact_window(P, A, float(ref.f_d_N)) if math.isfinite(ref.f_d_N) else (np.nan, np.nan)
        t = float(inp.t_s)
        return np.zeros(6 + nj), ApproachTelemetry(t if math.isfinite(t) else state.t0_s, np.zeros(6), zn, zn,
                                                   state.f_filt_N, 0.0, 0.0, (lo, hi), np.full(2, np.nan),
                                                   state.phase, None, state.reason), state
    kin = P.kin
    nan = float("nan")
    ms = np.array((_PHASE_CODE[state.phase], state.t0_s, state.f_filt_N,
                   nan if state.dwell_since_s is None else state.dwell_since_s,
                   nan if state.stop_since_s is None else state.stop_since_s,
                   nan if state.yz_excess_m is None else state.yz_excess_m,
                   nan if state.o_excess is None else state.o_excess))
    has_hold = state.R_hold is not None
    o, tau, e, ez, zr, hold, zf, p_f, R_f, d_hat, R_hold = K.approach_kernel(
        P._sc, P._ch, P._dv, P._vidx, kin.dh, kin.r_body_arm0_m, kin.R_body_arm0, kin.R_link4_tool,
        _packed(A, P.dt_s), pack_input(inp, ref), ms, state.zeta_filt, state.p_filt_m, state.R_filt,
        state.p_start_m, state.R_start, state.R_hold if has_hold else state.R_start, has_hold, state.d_hat,
        state.q_nom)
    why = int(o[K.O_WHY])
    window = (float(o[K.O_LO]), float(o[K.O_HI]))
    if why == K.WHY_NONFINITE:
        new = replace(state, phase="failed", reason=_reason(A, why, o))
        zn = np.zeros(n)
        return tau, ApproachTelemetry(float(o[K.O_T_TEL]), e, zn, zn, new.f_filt_N, 0.0, 0.0, window, hold,
                                      "failed", "failed", new.reason), new
    phase = K.PHASES[int(o[K.O_PHASE])]
    new_phase = None if o[K.O_NEW_PHASE] < 0 else K.PHASES[int(o[K.O_NEW_PHASE])]
    reason = state.reason
    if why != K.WHY_NONE:
        reason = _reason(A, why, o)
    new_state = ApproachState(state.t0_s, phase, float(o[K.O_F]), zf, p_f, R_f, state.p_start_m, state.R_start,
                              d_hat, state.q_nom, _none(o[K.O_DWELL]), _none(o[K.O_STOP_SINCE]), reason,
                              float(o[K.O_EXCESS]), R_hold, float(o[K.O_O_EXCESS]))
    tel = ApproachTelemetry(float(o[K.O_T_TEL]), e, ez, zr, new_state.f_filt_N, float(o[K.O_V_N]),
                            float(o[K.O_DIST]), window, hold, phase, new_phase, reason)
    return tau, tel, new_state


def inner_loop(P: PPCParams, d_hat: np.ndarray, zr: np.ndarray, zf: np.ndarray, tau_ff: np.ndarray | None = None,
               ok: bool = True) -> tuple[np.ndarray, np.ndarray, bool]:
    """The hardened level II linearised (the approach's and the hold's inner loop): (tau (n,),
    new d_hat (n,), ok). tau = g (zeta_r - zeta) + d_hat (+ tau_ff), g = 4 K_zeta / rho_zeta_inf^2
    (the level-II law's linear gain at xi_zeta = 0), the bounded integral d_hat with anti-windup,
    clamped at +-tau_max. ``ok`` False (or a non-finite result): tau is zero and d_hat unchanged.
    (controller/approach_kernel.py ``inner_loop_kernel``.)"""
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    use_ff = tau_ff is not None
    return K.inner_loop_kernel(P._dv, P.dt_s, f(d_hat), f(zr), f(zf), f(tau_ff) if use_ff else f(zr), use_ff,
                               bool(ok))
