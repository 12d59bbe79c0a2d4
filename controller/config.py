"""Controller-side scenario settings: the ``[reference.force]``, ``[reference.path]``,
``[reference.orientation]``, ``[performance]`` and ``[controller]`` sections of a scenario file
(docs/scenario.md).

Every model is frozen, rejects unknown keys and uses strict types (an integer is accepted where a
float is expected, nothing else is coerced). Arrays are tuples. Every field's docstring states its
unit, range and default; range violations raise a message that names the rule.

Nothing here imports the plant package (README.md's Layout): the validation helpers are shared with
``sim/config.py`` through ``uvms.core.config`` (same error conventions, read by ``uvms/scenario.py``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    model_validator,
)

__all__ = [
    "ForceReferenceConfig",
    "SinePathConfig",
    "LinePathConfig",
    "WaypointsPathConfig",
    "CirclePathConfig",
    "PathConfig",
    "OrientationReferenceConfig",
    "ReferenceConfig",
    "EnvelopeConfig",
    "VelocityEnvelopeConfig",
    "PerformanceConfig",
    "GainsConfig",
    "ControllerConfig",
    "ControllerSettings",
    "ApproachConfig",
    "DesignConfig",
    "DEFAULT_ENVELOPES",
    "ControllerMode",
    "BreachAction",
]

from uvms.core.config import (  # noqa: E402  (shared with sim.config, see core/config.py)
    Finite,
    _bounded,
    NonNegative,
    Positive,
    Tilt,
    _array,
    _num,
    _rules,
    _Section,
)


def _auto_number_or_list(what: str) -> Any:
    """``"auto"`` | a number > 0 | an array of numbers > 0 (its length is checked by the loader,
    which knows the robot), with one clear error for anything else."""

    def tag(v: Any) -> str | None:
        if isinstance(v, str):
            return "auto"
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return "number"
        if isinstance(v, (list, tuple)):
            return "list"
        return None

    return Annotated[
        Union[
            Annotated[Literal["auto"], Tag("auto")],
            Annotated[Positive, Tag("number")],
            Annotated[_array(None, Positive, what="numbers > 0"), Tag("list")],
        ],
        Discriminator(
            tag,
            custom_error_type="uvms_rule",
            custom_error_message=f'expected "auto", a number > 0 or an array of numbers > 0 ({what})',
        ),
    ]


def _number_or_list(what: str) -> Any:
    def tag(v: Any) -> str | None:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return "number"
        if isinstance(v, (list, tuple)):
            return "list"
        return None

    return Annotated[
        Union[
            Annotated[Positive, Tag("number")],
            Annotated[_array(None, Positive, what="numbers > 0"), Tag("list")],
        ],
        Discriminator(
            tag,
            custom_error_type="uvms_rule",
            custom_error_message=f"expected a number > 0 or an array of numbers > 0 ({what})",
        ),
    ]


# --------------------------------------------------------------------------------------------
# [reference.*]
# --------------------------------------------------------------------------------------------


class ForceReferenceConfig(_Section):
    """``[reference.force]``: the desired normal contact force f_d(t), N."""

    type: Literal["constant", "sine", "step"] = "constant"
    """"constant" (f_d = value_N), "sine" (f_d = value_N + amplitude_N sin(frequency_radps t)) or
    "step" (value_N, then value_N + step_N from at_s on, smoothed over 0.5 s by
    ``controller.references``). f_d(0) = value_N in every case. Default "constant"."""

    value_N: Positive = 4.0  # type: ignore[valid-type]
    """The constant, mean or initial desired force, N; > 0. Default 4 (paper section 4.1)."""

    amplitude_N: Finite = 0.0  # type: ignore[valid-type]
    """Sine: amplitude, N; |amplitude_N| < value_N so that f_d stays > 0. Default 0."""

    frequency_radps: NonNegative = 0.0  # type: ignore[valid-type]
    """Sine: angular frequency, rad/s; >= 0. Default 0."""

    step_N: Finite = 0.0  # type: ignore[valid-type]
    """Step: the change of f_d at at_s, N; value_N + step_N must stay > 0. Default 0."""

    at_s: NonNegative = 0.0  # type: ignore[valid-type]
    """Step: when the step happens, s; >= 0. Default 0."""

    @model_validator(mode="after")
    def _stays_positive(self) -> ForceReferenceConfig:
        if self.type == "sine" and abs(self.amplitude_N) >= self.value_N:
            raise _rules(
                [("amplitude_N", f"|amplitude_N| must be < value_N ({_num(self.value_N)}) so that f_d(t) "
                                 f"stays > 0 (contact), got {self.amplitude_N!r}")]
            )
        if self.type == "step" and self.value_N + self.step_N <= 0.0:
            raise _rules(
                [("step_N", f"value_N + step_N must be > 0 so that f_d(t) stays > 0 (contact), "
                            f"got {self.value_N!r} + {self.step_N!r}")]
            )
        return self


class SinePathConfig(_Section):
    """``[reference.path]`` with ``type = "sine"``: y_d = a_y sin(w_y t), z_d = a_z sin(w_z t)."""

    type: Literal["sine"] = "sine"
    """The path family: "sine", "line", "waypoints" or "circle". Default "sine"."""

    amplitude_m: _array(2, Finite) = (0.1, 0.05)  # type: ignore[valid-type]
    """Amplitudes [a_y, a_z] on the panel, world axes, m. Default [0.1, 0.05]."""

    frequency_radps: _array(2, NonNegative) = (0.2, 0.1)  # type: ignore[valid-type]
    """Angular frequencies [w_y, w_z], rad/s; each >= 0 (0 holds that coordinate at 0).
    Default [0.2, 0.1]."""


class LinePathConfig(_Section):
    """``[reference.path]`` with ``type = "line"``: a smooth back-and-forth along a segment,
    p_d(t) = start + (end - start) (1 - cos(2 pi t / period_s)) / 2."""

    type: Literal["line"] = "line"
    """The path family: "line" (must be given to choose this family)."""

    start_m: _array(2, Finite) = (-0.05, 0.0)  # type: ignore[valid-type]
    """Where the path starts (and returns to), [y, z] on the panel, world axes, m.
    Default [-0.05, 0]."""

    end_m: _array(2, Finite) = (0.05, 0.0)  # type: ignore[valid-type]
    """The far end, reached at period_s / 2, [y, z] on the panel, world axes, m. Default [0.05, 0]."""

    period_s: Positive = 20.0  # type: ignore[valid-type]
    """Time for one start-end-start cycle, s; > 0. Default 20."""


class WaypointsPathConfig(_Section):
    """``[reference.path]`` with ``type = "waypoints"``: through the points in order, one
    minimum-jerk segment per pair (average speed speed_mps, at rest at every point), then holding
    the last one."""

    type: Literal["waypoints"] = "waypoints"
    """The path family: "waypoints" (must be given to choose this family)."""

    points_m: _array(None, _array(2, Finite), min_items=2, what="[y, z] points")  # type: ignore[valid-type]
    """The waypoints, an array of at least 2 [y, z] pairs on the panel, world axes, m. Required."""

    speed_mps: Positive = 0.02  # type: ignore[valid-type]
    """Average speed along each segment, m/s; > 0. Default 0.02."""


class CirclePathConfig(_Section):
    """``[reference.path]`` with ``type = "circle"``: p_d = center + radius (cos theta, sin theta)
    on the panel, theta(0) = phase_rad, the angular rate rising from 0 to 2 pi / period_s with a
    raised cosine over ramp_s (``controller.references``: the reference starts at rest)."""

    type: Literal["circle"] = "circle"
    """The path family: "circle" (must be given to choose this family)."""

    center_m: _array(2, Finite) = (0.0, 0.0)  # type: ignore[valid-type]
    """The centre [y, z] on the panel, world axes, m. Default [0, 0]."""

    radius_m: Positive = 0.03  # type: ignore[valid-type]
    """The radius, m; > 0. Default 0.03."""

    period_s: Positive = 20.0  # type: ignore[valid-type]
    """Time of one revolution at full rate, s; > 0. Default 20."""

    phase_rad: Finite = 0.0  # type: ignore[valid-type]
    """Angle of the start point from the centre, rad: 0 = +y, pi/2 = +z (down). Default 0."""

    clockwise: bool = False
    """Direction seen looking along +x (from the vehicle at the panel): true = clockwise (from +y
    towards +z, theta increasing), false = counter-clockwise (theta decreasing). Default false."""

    ramp_s: NonNegative = 2.0  # type: ignore[valid-type]
    """Duration of the raised-cosine rise of the angular rate from 0 to 2 pi / period_s, s; >= 0
    (0 starts at full rate, with a velocity jump). Default 2."""


class _UnknownPathType(BaseModel):
    """Never validates: it exists so that a wrong ``type`` is reported at ``reference.path.type``."""

    model_config = ConfigDict(strict=True, extra="ignore")
    type: Literal["sine", "line", "waypoints", "circle"]


_PATH_TYPES = ("sine", "line", "waypoints", "circle")


def _path_tag(v: Any) -> str | None:
    if isinstance(v, dict):
        t = v.get("type", "sine")
        return t if isinstance(t, str) and t in _PATH_TYPES else "unknown"
    if isinstance(v, (SinePathConfig, LinePathConfig, WaypointsPathConfig, CirclePathConfig)):
        return v.type
    return None


PathConfig = Annotated[
    Union[
        Annotated[SinePathConfig, Tag("sine")],
        Annotated[LinePathConfig, Tag("line")],
        Annotated[WaypointsPathConfig, Tag("waypoints")],
        Annotated[CirclePathConfig, Tag("circle")],
        Annotated[_UnknownPathType, Tag("unknown")],
    ],
    Discriminator(
        _path_tag,
        custom_error_type="uvms_rule",
        custom_error_message='expected a table with type = "sine", "line", "waypoints" or "circle"',
    ),
]
"""``[reference.path]``: one of the four path families, chosen by ``type`` (default "sine")."""


class OrientationReferenceConfig(_Section):
    """``[reference.orientation]``: the desired tool orientation R_d."""

    rpy_rad: _array(3, Tilt) = (0.0, 0.0, 0.0)  # type: ignore[valid-type]
    """R_d as roll, pitch, yaw (ZYX, world to tool), rad; each |angle| < pi/2. [0, 0, 0] faces
    the panel square on (paper section 4.1: R_d = I). Default [0, 0, 0]."""


class ReferenceConfig(_Section):
    """``[reference]``: the desired force, path on the panel and tool orientation."""

    force: ForceReferenceConfig = Field(default_factory=ForceReferenceConfig)
    """``[reference.force]``: the desired force. Default: constant 4 N."""

    path: PathConfig = Field(default_factory=SinePathConfig)  # type: ignore[valid-type]
    """``[reference.path]``: the desired path on the panel. Default: the sine path's defaults."""

    orientation: OrientationReferenceConfig = Field(default_factory=OrientationReferenceConfig)
    """``[reference.orientation]``: the desired tool orientation. Default: R_d = I."""


# --------------------------------------------------------------------------------------------
# [performance]
# --------------------------------------------------------------------------------------------


class EnvelopeConfig(_Section):
    """A first-level performance envelope (paper eqs. 11-12): -M_lower rho(t) < e(t) < M_upper rho(t)
    with rho(t) = (1 - rho_inf / max(M_lower, M_upper)) exp(-decay t) + rho_inf / max(M_lower, M_upper)."""

    M_lower: Positive  # type: ignore[valid-type]
    """Lower bound factor (the error may start as low as -M_lower), in the channel's unit
    (N, m or dimensionless for orientation); > 0. Default: the channel's (see PerformanceConfig)."""

    M_upper: Positive  # type: ignore[valid-type]
    """Upper bound factor (the error may start as high as M_upper), in the channel's unit; > 0.
    Default: the channel's."""

    rho_inf: Positive  # type: ignore[valid-type]
    """Steady-state envelope width, in the channel's unit; > 0 and <= max(M_lower, M_upper)
    (eq. 12 divides it by max M: the normalised rho(t) must decrease from 1). Default: the channel's."""

    decay: Positive  # type: ignore[valid-type]
    """Exponential decay rate l of rho(t), 1/s; > 0. Default: the channel's."""

    @model_validator(mode="after")
    def _decreasing(self) -> EnvelopeConfig:
        m = max(self.M_lower, self.M_upper)
        if self.rho_inf > m:
            raise _rules(
                [("rho_inf", f"must be <= max(M_lower, M_upper) = {_num(m)} so that rho(t) of eq. 12 "
                             f"decreases from 1 (rho_inf / max(M) <= 1), got {self.rho_inf!r}")]
            )
        return self


DEFAULT_ENVELOPES: dict[str, dict[str, float]] = {
    "force": {"M_lower": 3.9, "M_upper": 1.0, "rho_inf": 0.4, "decay": 2.0},
    "position": {"M_lower": 0.2, "M_upper": 0.2, "rho_inf": 0.03, "decay": 2.0},
    "orientation": {"M_lower": 0.3, "M_upper": 0.3, "rho_inf": 0.07, "decay": 2.0},
}
"""The paper's values (section 4.1 and table 4); a partial inline table is completed from these."""


class VelocityEnvelopeConfig(_Section):
    """The second-level (velocity) envelopes (paper eqs. 20-21): |e_zeta_i| < rho_zeta_i(t) with
    rho_zeta_i(t) = (rho0_i - rho_inf_i) exp(-decay t) + rho_inf_i."""

    rho0: _auto_number_or_list("rho0") = "auto"  # type: ignore[valid-type]
    """rho_zeta(0), in each DoF's unit (m/s, rad/s): "auto" (the controller's design, above the
    initial reference velocity), one number > 0 for every DoF, or an array of n numbers > 0
    (n = 10 for paper-auv, 8 for tank). Default "auto"."""

    rho_inf: _auto_number_or_list("rho_inf") = "auto"  # type: ignore[valid-type]
    """rho_zeta at steady state: "auto", a number > 0 or an array of n numbers > 0; where rho0 is
    a number too, rho_inf <= rho0. Default "auto"."""

    decay: Positive = 0.5  # type: ignore[valid-type]
    """Decay rate l_zeta, 1/s; > 0. Default 0.5."""

    @model_validator(mode="after")
    def _decreasing(self) -> VelocityEnvelopeConfig:
        a, b = self.rho0, self.rho_inf
        if isinstance(a, str) or isinstance(b, str):
            return self
        if isinstance(a, tuple) and isinstance(b, tuple) and len(a) != len(b):
            raise _rules([("rho_inf", f"must have as many items as rho0 ({len(a)}), got {len(b)}")])
        n = max(len(a) if isinstance(a, tuple) else 1, len(b) if isinstance(b, tuple) else 1)
        aa = a if isinstance(a, tuple) else (a,) * n
        bb = b if isinstance(b, tuple) else (b,) * n
        bad = [i for i in range(n) if bb[i] > aa[i]]
        if bad:
            i = bad[0]
            raise _rules(
                [("rho_inf", f"must be <= rho0 so that rho_zeta(t) decreases (eq. 20), got rho_inf "
                             f"{bb[i]!r} > rho0 {aa[i]!r} for DoF {i + 1}")]
            )
        return self


class PerformanceConfig(_Section):
    """``[performance]``: the prescribed performance, first level (force, position, orientation)
    and second level (velocity)."""

    force_min_N: Positive = 0.1  # type: ignore[valid-type]
    """Contact maintenance floor f_min, N; > 0: the force envelope must keep f > f_min.
    Default 0.1 (section 4.1)."""

    force_max_N: Positive = 5.0  # type: ignore[valid-type]
    """Excessive-force ceiling f_max, N; > force_min_N. Default 5 (section 4.1)."""

    force: EnvelopeConfig = Field(default_factory=lambda: EnvelopeConfig(**DEFAULT_ENVELOPES["force"]))
    """Force error envelope, N. Default {M_lower 3.9, M_upper 1.0, rho_inf 0.4, decay 2.0}
    (section 4.1, table 4)."""

    position: EnvelopeConfig = Field(default_factory=lambda: EnvelopeConfig(**DEFAULT_ENVELOPES["position"]))
    """Position error envelope (y and z), m. Default {0.2, 0.2, 0.03, 2.0} (table 4)."""

    orientation: EnvelopeConfig = Field(
        default_factory=lambda: EnvelopeConfig(**DEFAULT_ENVELOPES["orientation"])
    )
    """Orientation error envelope (eq. 8c, three components), dimensionless. Default
    {0.3, 0.3, 0.07, 2.0} (table 4)."""

    velocity: VelocityEnvelopeConfig = Field(default_factory=lambda: VelocityEnvelopeConfig())
    """Velocity error envelopes. Default {rho0 "auto", rho_inf "auto", decay 0.5}."""

    @model_validator(mode="before")
    @classmethod
    def _complete_envelopes(cls, data: Any) -> Any:
        if isinstance(data, dict):
            data = dict(data)
            for channel, defaults in DEFAULT_ENVELOPES.items():
                given = data.get(channel)
                if isinstance(given, dict):
                    data[channel] = {**defaults, **given}
        return data

    @model_validator(mode="after")
    def _ordered(self) -> PerformanceConfig:
        if self.force_max_N <= self.force_min_N:
            raise _rules(
                [("force_max_N", f"must be > force_min_N ({_num(self.force_min_N)}), got {self.force_max_N!r}")]
            )
        return self


# --------------------------------------------------------------------------------------------
# [controller]
# --------------------------------------------------------------------------------------------

ControllerMode = Literal["hardened", "paper", "baseline-pi", "baseline-impedance"]
BreachAction = Literal["hold", "retract", "disarm"]
#: The hardening additions of docs/method.md section 4 that ``controller.ablate`` switches off, one
#: at a time (the ablation; ``controller.design.ablation`` maps each to the law's parameters).
Ablation = Literal["none", "feedforward", "weighted-pinv", "vehicle-compensation", "posture-task",
                   "integral", "filters", "force-filter-schedule", "gain-schedule", "contact-feedforward",
                   "velocity-envelope-start"]


class GainsConfig(_Section):
    """Explicit control gains (``gains = { k = [...], k_zeta = ... }``); missing keys take the
    paper's values (section 4.1)."""

    k: _array(6, Positive) = (0.2, 0.2, 0.2, 0.2, 0.2, 0.2)  # type: ignore[valid-type]
    """First-level gains [k_f, k_y, k_z, k_o1, k_o2, k_o3] (eq. 15), each > 0; k_f in
    m/(N s) and the rest in 1/s. Default 0.2 each (section 4.1)."""

    k_zeta: _number_or_list("k_zeta") = 2.0  # type: ignore[valid-type]
    """Second-level gain K_zeta (eq. 24), N or N m per unit of the transformed error: one number
    > 0 for every DoF or an array of n numbers > 0 (n = 10 for paper-auv, 8 for tank).
    Default 2 (section 4.1)."""


def _gains_tag(v: Any) -> str | None:
    if isinstance(v, str):
        return "auto"
    if isinstance(v, (dict, GainsConfig)):
        return "table"
    return None


_Auto = Literal["auto"]
_Fraction = _bounded(gt=0.0, lt=1.0)


class ApproachConfig(_Section):
    """``[controller.approach]``: the guarded approach that ``arm`` starts when there is no usable
    contact (docs/method.md section 13, controller/approach.py). It moves the tool along the
    panel normal until the force has stayed inside the contact window for ``dwell_s``, then the
    law starts there. The window lies inside [performance]'s force_min_N and force_max_N."""

    speed_mps: Positive = 0.02  # type: ignore[valid-type]
    """Bound of the commanded speed along the normal, m/s; > 0. It slows down as the force builds
    up. Default 0.02."""
    max_distance_m: Positive = 0.25  # type: ignore[valid-type]
    """Longest travel along the normal from the start, m; > 0 (a guard). Default 0.25."""
    max_time_s: Union[_Auto, Positive] = "auto"  # type: ignore[valid-type]
    """Longest approach, s; > 0, or "auto": 2 max_distance_m / speed_mps + 5 s. Default "auto"."""
    dwell_s: Positive = 0.1  # type: ignore[valid-type]
    """How long the force must stay inside the contact window, s; > 0. Default 0.1."""
    margin_N: Union[_Auto, NonNegative] = "auto"  # type: ignore[valid-type]
    """Margin of the contact window on each side, N; >= 0, or "auto": 10 % of the window.
    Default "auto"."""
    target_force_N: Union[_Auto, Positive] = "auto"  # type: ignore[valid-type]
    """Force at which the move would come to rest, N; > 0, or "auto": the window's middle.
    Default "auto"."""
    speed_limit_mps: Union[_Auto, Positive] = "auto"  # type: ignore[valid-type]
    """Measured tool speed toward the panel that stops the approach, m/s; > speed_mps, or "auto":
    2 speed_mps (a guard). Default "auto"."""
    lateral_tolerance_m: Positive = 0.05  # type: ignore[valid-type]
    """Drift in y or z from the start that stops the approach, m; > 0 (a guard). Default 0.05."""
    orientation_tolerance: Positive = 0.15  # type: ignore[valid-type]
    """Rotation of the tool away from the orientation held that stops the approach, rad; > 0 (a
    guard; for small angles |e_o| of eq. 8c). Default 0.15."""
    hold_gain_per_s: Positive = 1.0  # type: ignore[valid-type]
    """Gain of the y, z and orientation hold during the approach, 1/s; > 0. Default 1."""
    turn_rate_radps: Positive = 0.3  # type: ignore[valid-type]
    """Bound of the tool's angular speed while it turns back to the reference's orientation (a
    start turned outside the law's window), rad/s; > 0. The approach turns first, then moves.
    Default 0.3."""
    hold_window_fraction: _Fraction = 0.5  # type: ignore[valid-type]
    """y and z are held at the start, kept within this fraction of the law's start window
    (-M_lower, M_upper) around the path reference; in (0, 1). Default 0.5."""
    force_filter_hz: NonNegative = 10.0  # type: ignore[valid-type]
    """Cut-off of the approach's own force filter, Hz; >= 0 (0: none). Default 10."""
    settle_s: NonNegative = 0.5  # type: ignore[valid-type]
    """The speed and drift guards start after this, s; >= 0 (the vehicle may still be moving
    when the approach starts). Default 0.5."""
    stop_speed_mps: Positive = 0.005  # type: ignore[valid-type]
    """A stopping approach is over below this tool speed, m/s; > 0. Default 0.005."""
    stop_time_s: Positive = 1.0  # type: ignore[valid-type]
    """... or after this long, s; > 0. Default 1."""

    @model_validator(mode="after")
    def _speeds(self) -> ApproachConfig:
        if self.speed_limit_mps != "auto" and self.speed_limit_mps <= self.speed_mps:
            raise _rules([("speed_limit_mps", f"must be > speed_mps ({_num(self.speed_mps)}), "
                                               f"got {self.speed_limit_mps!r}")])
        return self


def _nominal_or(inner: Any, what: str) -> Any:
    """``"nominal"`` | ``inner`` (a number or an array), with one clear error for anything else."""

    def tag(v: Any) -> str | None:
        if isinstance(v, str):
            return "nominal"
        if isinstance(v, (int, float, list, tuple)) and not isinstance(v, bool):
            return "value"
        return None

    return Annotated[
        Union[Annotated[Literal["nominal"], Tag("nominal")], Annotated[inner, Tag("value")]],
        Discriminator(tag, custom_error_type="uvms_rule",
                      custom_error_message=f'expected "nominal" or {what}'),
    ]


_Latency = _bounded(ge=0.0, le=10.0)


class DesignConfig(_Section):
    """``[controller.design]``: what the designer assumes about the robot, the panel and the
    sensing (docs/method.md, "What the design assumes and what sensing allows"). The gain design
    and the design assistant read these and nothing of the plant: the plant's own ``[contact]``,
    masses and sensors may differ from them (that is what robustness is measured against).
    "nominal" takes the documented value of ``controller.design``'s nominal knowledge for the
    robot preset (the robot and the panel) or the scenario's declared sensing ([timing], [noise],
    [sensors]: the sensors' datasheet figures)."""

    stiffness_bound_Npm: _nominal_or(Positive, "a number > 0 (N/m)") = "nominal"  # type: ignore[valid-type]
    """Upper bound of the panel's stiffness df/dchi over the force range, N/m; > 0 (Remark 2:
    model-free is not bound-free). "nominal": 77.46 N/m for paper-auv (section 4.1's panel,
    f = 300 chi^2 up to 5 N: 2 sqrt(300 x 5)), 250 N/m for tank (its spring end-effector as a
    250 N/m spring). Default "nominal"."""

    vehicle_mass_kg: _nominal_or(Positive, "a number > 0 (kg)") = "nominal"  # type: ignore[valid-type]
    """Lower bound of the vehicle's mass for its translations, kg; > 0 (added mass and the arm only
    add to it). "nominal": the dry hull, 12 kg for paper-auv (table 1), 11 kg for tank
    (section 4.2). Default "nominal"."""

    vehicle_inertia_kgm2: _nominal_or(_array(3, Positive, what="numbers > 0"),  # type: ignore[valid-type]
                                      "an array of 3 numbers > 0 (kg m^2)") = "nominal"
    """Lower bounds of the vehicle's moments of inertia about its body axes [Ixx, Iyy, Izz],
    kg m^2; each > 0 (tank: only Izz is used, roll and pitch are passive). "nominal": the dry hull
    as a box, [0.12, 0.47, 0.47] for paper-auv, [0.11, 0.32, 0.31] for tank. Default "nominal"."""

    joint_inertia_kgm2: _nominal_or(_array(4, Positive, what="numbers > 0"),  # type: ignore[valid-type]
                                    "an array of 4 numbers > 0 (kg m^2)") = "nominal"
    """Lower bounds of the inertia each of the 4 joints drives, kg m^2; each > 0. "nominal": table
    3's link masses as point masses about each joint axis at the design posture plus 2e-3 kg m^2 of
    reflected actuator inertia (``controller.design.arm_inertia_lower``). Default "nominal"."""

    thruster_lag_s: _nominal_or(_Latency, "a number between 0 and 10 (s)") = "nominal"  # type: ignore[valid-type]
    """Time constant of the thrusters (the vehicle DoFs' actuators), s; 0 to 10. "nominal": 0.05
    (a small brushless thruster's speed loop). Default "nominal"."""

    joint_lag_s: _nominal_or(_Latency, "a number between 0 and 10 (s)") = "nominal"  # type: ignore[valid-type]
    """Time constant of the joint actuators, s; 0 to 10. "nominal": 0 (a current-controlled joint
    motor responds within a sample). Default "nominal"."""

    force_latency_s: _nominal_or(_Latency, "a number between 0 and 10 (s)") = "nominal"  # type: ignore[valid-type]
    """Delay from the contact force to its measurement reaching the law, s; 0 to 10. "nominal":
    the force sensor's [sensors.force] latency_s (plus half its jitter), 0 with the ideal sensing.
    Default "nominal"."""

    joint_latency_s: _nominal_or(_Latency, "a number between 0 and 10 (s)") = "nominal"  # type: ignore[valid-type]
    """Delay of the joint angles and rates, s; 0 to 10. "nominal": [sensors.encoders] latency_s
    (plus half its jitter), 0 with the ideal sensing. Default "nominal"."""

    navigation_latency_s: _nominal_or(_Latency, "a number between 0 and 10 (s)") = "nominal"  # type: ignore[valid-type]
    """Delay of the vehicle's pose and velocity as the law gets them, s; 0 to 10. "nominal": the
    latency of the AHRS the estimator propagates with (plus half its jitter; the slower fixes are
    re-propagated, so they cost bandwidth, not delay), 0 with the ideal sensing. Default "nominal"."""

    force_noise_std_N: _nominal_or(NonNegative, "a number >= 0 (N)") = "nominal"  # type: ignore[valid-type]
    """Standard deviation of the measured normal force per control sample, before the law's
    filter, N; >= 0. "nominal": [noise] relative_std times the largest f_d with the ideal sensing,
    or the force sensor's white noise at its rate ([sensors.force], 4 load cells summed).
    Default "nominal"."""

    noise_excursions: _bounded(gt=0.0, lt=1.0) = 0.1  # type: ignore[valid-type]
    """The largest expected number of excursions of the filtered measurement noise beyond 0.8 of
    a channel's envelope margin over the whole run that the assistant accepts (about the
    probability that noise alone breaks the run); strictly between 0 and 1. Default 0.1 (calibrated
    in docs/method.md: what it accepts held, what it refuses broke)."""


class ControllerConfig(_Section):
    """``[controller]``: which law runs and how it treats its measurements and breaches."""

    mode: ControllerMode = "hardened"
    """"hardened" (errata fixed, sampled-data gains, filters, weighted inverse, breach handling),
    "paper" (eqs. 8-25 literally, errata included), "baseline-pi" or "baseline-impedance".
    Default "hardened"."""

    gains: Annotated[  # type: ignore[valid-type]
        Union[Annotated[Literal["auto"], Tag("auto")], Annotated[GainsConfig, Tag("table")]],
        Discriminator(
            _gains_tag,
            custom_error_type="uvms_rule",
            custom_error_message='expected "auto" or a table { k = [6 numbers], k_zeta = ... }',
        ),
    ] = "auto"
    """"auto" (the mode's own gain design) or a table { k = [6 numbers > 0], k_zeta = number > 0
    or [n numbers > 0] }. Default "auto"."""

    force_filter_hz: Positive = 2.0  # type: ignore[valid-type]
    """Steady cut-off of the low-pass filter on the measured force before it enters the law, Hz;
    > 0 (hardened mode; the paper mode has no filters). While the force envelope is wide the
    hardened law widens it as (rho_f / rho_f,min)^2 (docs/method.md). Default 2: the paper's 5 %
    noise at 4 N filtered to 0.016 N, 6.5 standard deviations inside table 4's 0.103 N upper margin
    (the law checks its envelope on the filtered force)."""

    velocity_filter_hz: Positive = 200.0  # type: ignore[valid-type]
    """Cut-off of the low-pass filter on the measured velocities, Hz; > 0 (hardened mode). Default
    200: the level-II loop is a proportional-integral velocity loop, so lag on zeta costs it
    directly, while 5 % multiplicative noise is small at contact-task speeds."""

    stiffness_bound_Npm: Union[Literal["auto"], Positive] = "auto"  # type: ignore[valid-type]
    """An upper bound of the panel's stiffness df/dchi over the force range, N/m, used by the gain
    design (model-free is not bound-free: Remark 2). "auto" leaves it to [controller.design]
    stiffness_bound_Npm (the place for it now; this older key is kept for existing files and the
    console's parameter, and may not be given with it). Default "auto"."""

    breach_action: BreachAction = "retract"
    """What the controller does when a normalised error reaches its bound: "hold" (keep station,
    zero the interaction), "retract" (back away from the panel) or "disarm" (zero effort).
    Default "retract"."""

    ablate: Ablation = "none"
    """One hardening addition of the hardened law switched off, for the ablation (docs/method.md
    section 4's table; the design assistant then judges what is left): "feedforward" (the
    reference rates' and the force rate's), "weighted-pinv" (J# unweighted), "vehicle-compensation",
    "posture-task" (back to the joint-limit and levelling tasks), "integral" (level II), "filters"
    (force, velocity and pose), "force-filter-schedule" (a fixed cut-off), "gain-schedule" (the
    paper's 1/rho gains for the constant-pole ones), "contact-feedforward" or
    "velocity-envelope-start" (rho_zeta(0) as given). Only with mode = "hardened". Default "none"."""

    errata_fixed: bool = False
    """The paper mode with the errata of docs/method.md section 3 fixed (the corrected R of eq. 16
    and the orientation rows' L^T), the paper's gains and nothing else of the hardening: the
    ablation's "paper's gains with the errata fixed". Only with mode = "paper" (the hardened law
    always has them fixed). Default false."""

    approach: ApproachConfig = Field(default_factory=ApproachConfig)
    """``[controller.approach]``: the guarded approach to the panel. Default: every key at its
    default."""

    design: DesignConfig = Field(default_factory=DesignConfig)
    """``[controller.design]``: the designer's knowledge of the robot, the panel and the sensing.
    Default: every key "nominal"."""

    @model_validator(mode="after")
    def _ablate_hardened_only(self) -> ControllerConfig:
        if self.ablate != "none" and self.mode != "hardened":
            raise _rules([("ablate", f'switches off an addition of the hardened law: needs mode = "hardened" '
                                     f'(got mode = "{self.mode}"), or ablate = "none"')])
        if self.errata_fixed and self.mode != "paper":
            raise _rules([("errata_fixed", f'fixes the errata of the paper\'s law: needs mode = "paper" (got mode = '
                                           f'"{self.mode}", whose law has them fixed or has none), or errata_fixed = false')])
        return self

    @model_validator(mode="after")
    def _one_stiffness_bound(self) -> ControllerConfig:
        if self.stiffness_bound_Npm != "auto" and self.design.stiffness_bound_Npm != "nominal":
            raise _rules([("design.stiffness_bound_Npm",
                           "the stiffness bound is given twice: keep [controller.design] stiffness_bound_Npm "
                           f"and remove [controller] stiffness_bound_Npm ({_num(self.stiffness_bound_Npm)}), "
                           "the older key")])
        return self


class ControllerSettings(_Section):
    """Everything the controller needs from a scenario (``Scenario.controller_settings()``): no
    plant model, only the robot's name (for its kinematics), its velocity dimension and the
    sample period."""

    reference: ReferenceConfig = Field(default_factory=ReferenceConfig)
    performance: PerformanceConfig = Field(default_factory=PerformanceConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    robot: str = "paper-auv"
    """The robot preset name (for the controller's kinematic description)."""
    n_zeta: int = Field(default=10, ge=1)
    """Dimension n of zeta = [vehicle velocities, joint rates] (10 for paper-auv, 8 for tank)."""
    control_period_s: float = Field(default=1e-3, gt=0.0)
    """The controller's sample period, s."""
