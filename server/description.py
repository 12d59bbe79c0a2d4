"""What the console knows of the robot: a small description handed over by the composition root.

The server imports the bus and nothing of the plant or the controller, yet it must draw the arm,
the hull, the thrusters and the panel, scale the effort plots and label every parameter. The
composition root (``uvms.nodes.console_description``), which may import everything, writes this
description as JSON; the server reads it here (``--description FILE``), strictly typed
(unknown keys rejected, lengths checked).

Frames and units are those of docs/conventions.md (world NED with x into the panel, body x
forward, standard DH rows ``(d_m, theta_offset_rad, a_m, alpha_rad)``).

``PARAMS`` is the console's table of the controller's live parameters (the ``performance.*`` and
``controller.*`` dotted keys of docs/scenario.md): unit, range and a one-line meaning, for the
operator entry form, grouped and labelled. The console refuses a change outside these ranges,
beyond a limit of the robot description (:func:`robot_limits`: the force band) or with a lower
bound above its upper bound (:func:`check_param_changes`), naming the key sent; the controller's
``params`` queryable then validates every change it is sent (the envelopes, the design checks) and
gives its reasons.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import msgspec

__all__ = ["ArmDescription", "ThrusterDescription", "PanelDescription", "ConsoleDescription",
           "load_description", "PARAMS", "GROUPS", "ORDERED", "ENVELOPES", "param_meta", "robot_limits",
           "check_param_changes"]

Vec3 = tuple[float, float, float]


class _S(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    pass


class ArmDescription(_S, kw_only=True):
    #: DH rows (d_m, theta_offset_rad, a_m, alpha_rad), one per joint.
    dh: list[tuple[float, float, float, float]]
    #: Origin of the arm base frame {0} in body axes, m.
    r_body_arm0_m: Vec3
    #: Rotation {0} -> {B} (rows).
    R_body_arm0: tuple[Vec3, Vec3, Vec3]
    #: Link diameter, m (links drawn as cylinders between frame origins).
    link_diameter_m: float = 0.06
    #: Joint limits, rad.
    q_min_rad: list[float] = msgspec.field(default_factory=list)
    q_max_rad: list[float] = msgspec.field(default_factory=list)


class ThrusterDescription(_S, kw_only=True):
    positions_body_m: list[Vec3]
    directions_body: list[Vec3]
    thrust_max_N: list[float]


class PanelDescription(_S, kw_only=True):
    #: The panel surface is the plane x = x_m (world).
    x_m: float = 0.0
    #: Drawn size [y, z], m, centred at center_yz_m.
    size_m: tuple[float, float] = (1.0, 1.0)
    center_yz_m: tuple[float, float] = (0.0, 0.0)


class ConsoleDescription(_S, kw_only=True):
    robot: str = "uvms"
    scenario: str = ""
    preset: str = ""
    control_period_s: float = 0.001
    hull_m: Vec3 = (0.64, 0.4, 0.3)
    arm: ArmDescription
    thrusters: ThrusterDescription
    panel: PanelDescription = msgspec.field(default_factory=PanelDescription)
    #: Contact maintenance floor and ceiling, N (the f_min / f_max lines).
    force_min_N: float = 0.1
    force_max_N: float = 5.0
    #: Names of zeta's entries (controlled vehicle DoFs then q1..qn), e.g. ["u","v","w","r","q1",..].
    dofs: list[str] = msgspec.field(default_factory=list)
    #: Indices of the controlled vehicle DoFs in (u, v, w, p, q, r).
    vehicle_dofs: list[int] = msgspec.field(default_factory=list)
    #: Limits of the 6 + n_j entries of Command.tau (N, N m), for the effort plots.
    tau_max: list[float] = msgspec.field(default_factory=list)
    #: The scenario's reference (force, path, orientation), as the bus Reference fields.
    reference: dict[str, Any] = msgspec.field(default_factory=dict)
    #: The robot as URDF text (sim/urdf.py robot_urdf; root base_link = body), drawn by the 3D view.
    urdf: str = ""
    #: The panel as URDF text (sim/urdf.py panel_urdf; root world).
    panel_urdf: str = ""

    def __post_init__(self) -> None:
        n = len(self.arm.dh)
        t = self.thrusters
        if not (len(t.positions_body_m) == len(t.directions_body) == len(t.thrust_max_N)):
            raise ValueError("thrusters: positions_body_m, directions_body and thrust_max_N must have one "
                             "entry per thruster")
        if self.tau_max and len(self.tau_max) != 6 + n:
            raise ValueError(f"tau_max: expected 6 + {n} values, got {len(self.tau_max)}")
        if self.dofs and len(self.dofs) != len(self.vehicle_dofs) + n:
            raise ValueError(f"dofs: expected {len(self.vehicle_dofs)} + {n} names, got {len(self.dofs)}")

    @property
    def n_joints(self) -> int:
        return len(self.arm.dh)

    @property
    def n_thrusters(self) -> int:
        return len(self.thrusters.thrust_max_N)


def load_description(source: str | Path | dict) -> ConsoleDescription:
    """A ConsoleDescription from a JSON file path, a JSON string or a dict (ValueError naming the
    field when it does not fit)."""
    if isinstance(source, dict):
        data = source
    else:
        text = str(source)
        if not text.lstrip().startswith("{"):
            text = Path(text).read_text()
        data = json.loads(text)
    try:
        return msgspec.convert(data, ConsoleDescription)
    except msgspec.ValidationError as e:
        raise ValueError(f"console description: {e}") from None


def _p(group: str, label: str, unit: str, lo: float | None, hi: float | None, text: str,
       choices: tuple[str, ...] = ()) -> dict:
    return {"group": group, "label": label, "unit": unit, "min": lo, "max": hi, "text": text,
            "choices": list(choices), "limit": ""}


#: The form's groups, in the order the page shows them.
GROUPS: tuple[str, ...] = ("Force band", "Force envelope", "Position envelope (y, z)", "Orientation envelope",
                           "Velocity envelopes (level II)", "Control law", "Approach", "Approach guards",
                           "Design assumptions", "Other")

_FB, _FE, _PE, _OE, _VE, _CL, _AP, _AG, _DA = GROUPS[:9]

#: The controller's live parameters, for the form: group, label, unit, guide range (None: open),
#: meaning. Orientation errors (eq. 8c) are about radians for small angles.
PARAMS: dict[str, dict] = {
    "performance.force_min_N": _p(_FB, "floor f_min", "N", 0.0, None, "contact maintenance floor (f_min line)"),
    "performance.force_max_N": _p(_FB, "ceiling f_max", "N", 0.0, None, "excessive force ceiling (f_max line)"),
    "performance.force.M_lower": _p(_FE, "M lower", "N", 0.0, None, "force envelope: lower bound -M_lower rho_f"),
    "performance.force.M_upper": _p(_FE, "M upper", "N", 0.0, None, "force envelope: upper bound M_upper rho_f"),
    "performance.force.rho_inf": _p(_FE, "steady width rho_inf", "N", 0.0, None, "force envelope: steady width, <= max M"),
    "performance.force.decay": _p(_FE, "decay rate", "1/s", 0.0, None, "force envelope: convergence rate"),
    "performance.position.M_lower": _p(_PE, "M lower", "m", 0.0, None, "position envelope (y, z): lower bound"),
    "performance.position.M_upper": _p(_PE, "M upper", "m", 0.0, None, "position envelope (y, z): upper bound"),
    "performance.position.rho_inf": _p(_PE, "steady width rho_inf", "m", 0.0, None, "position envelope: steady width, <= max M"),
    "performance.position.decay": _p(_PE, "decay rate", "1/s", 0.0, None, "position envelope: convergence rate"),
    "performance.orientation.M_lower": _p(_OE, "M lower", "~rad", 0.0, None, "orientation envelope (eq. 8c): lower bound"),
    "performance.orientation.M_upper": _p(_OE, "M upper", "~rad", 0.0, None, "orientation envelope (eq. 8c): upper bound"),
    "performance.orientation.rho_inf": _p(_OE, "steady width rho_inf", "~rad", 0.0, None, "orientation envelope: steady width"),
    "performance.orientation.decay": _p(_OE, "decay rate", "1/s", 0.0, None, "orientation envelope: convergence rate"),
    "performance.velocity.rho0": _p(_VE, "width at start rho0", "m/s | rad/s", 0.0, None,
                                    "velocity envelopes at t = 0 (\"auto\" or n numbers)"),
    "performance.velocity.rho_inf": _p(_VE, "steady width rho_inf", "m/s | rad/s", 0.0, None,
                                       "velocity envelopes, steady (\"auto\" or n numbers)"),
    "performance.velocity.decay": _p(_VE, "decay rate", "1/s", 0.0, None, "velocity envelopes: convergence rate"),
    "controller.mode": _p(_CL, "control law", "", None, None, "control law (only while disarmed)",
                          ("hardened", "paper", "baseline-pi", "baseline-impedance")),
    "controller.gains": _p(_CL, "gains", "", None, None, "\"auto\" or the gains table"),
    "controller.force_filter_hz": _p(_CL, "force filter", "Hz", 0.0, None, "low-pass on the measured force"),
    "controller.velocity_filter_hz": _p(_CL, "velocity filter", "Hz", 0.0, None, "low-pass on the measured velocities"),
    "controller.stiffness_bound_Npm": _p(_CL, "panel stiffness bound", "N/m", 0.0, None,
                                         "panel stiffness bound for the gain design (\"auto\" or a number)"),
    "controller.breach_action": _p(_CL, "on a breach", "", None, None, "what a breach does", ("hold", "retract", "disarm")),
    # [controller.approach]: the guarded approach that arm starts off the panel (docs/scenario.md)
    "controller.approach.speed_mps": _p(_AP, "speed", "m/s", 0.0, None, "approach: bound of the speed along the normal"),
    "controller.approach.max_distance_m": _p(_AG, "longest travel", "m", 0.0, None, "approach guard: longest travel"),
    "controller.approach.max_time_s": _p(_AG, "longest time", "s", 0.0, None, "approach guard: longest time (\"auto\" or a number)"),
    "controller.approach.dwell_s": _p(_AP, "dwell in the window", "s", 0.0, None, "approach: time inside the contact window before contact"),
    "controller.approach.margin_N": _p(_AP, "window margin", "N", 0.0, None, "approach: margin of the contact window (\"auto\" or a number)"),
    "controller.approach.target_force_N": _p(_AP, "rest force", "N", 0.0, None, "approach: force where the move comes to rest (\"auto\")"),
    "controller.approach.speed_limit_mps": _p(_AG, "speed that stops it", "m/s", 0.0, None, "approach guard: measured speed that stops it (\"auto\")"),
    "controller.approach.lateral_tolerance_m": _p(_AG, "y, z drift", "m", 0.0, None, "approach guard: y or z drift"),
    "controller.approach.orientation_tolerance": _p(_AG, "orientation drift", "rad", 0.0, None, "approach guard: the tool's turn away from the orientation held"),
    "controller.approach.hold_gain_per_s": _p(_AP, "hold gain", "1/s", 0.0, None, "approach: gain of the y, z, orientation hold"),
    "controller.approach.turn_rate_radps": _p(_AP, "turn-back rate", "rad/s", 0.0, None, "approach: bound of the tool's turn back to the reference's orientation"),
    "controller.approach.hold_window_fraction": _p(_AP, "hold window share", "-", 0.0, 1.0, "approach: share of the start window y, z keep to"),
    "controller.approach.force_filter_hz": _p(_AP, "force filter", "Hz", 0.0, None, "approach: its force filter (0: none)"),
    "controller.approach.settle_s": _p(_AP, "settle time", "s", 0.0, None, "approach: the speed and drift guards start after this"),
    "controller.approach.stop_speed_mps": _p(_AP, "stopped below", "m/s", 0.0, None, "approach: a stop is over below this speed"),
    "controller.approach.stop_time_s": _p(_AP, "stop time", "s", 0.0, None, "approach: ... or after this long"),
    # [controller.design]: what the designer assumes ("nominal" or a number; docs/method.md section 14)
    "controller.design.stiffness_bound_Npm": _p(_DA, "panel stiffness bound", "N/m", 0.0, None, "design: bound of the panel's df/dchi"),
    "controller.design.vehicle_mass_kg": _p(_DA, "vehicle mass, at least", "kg", 0.0, None, "design: lower bound of the vehicle's mass"),
    "controller.design.vehicle_inertia_kgm2": _p(_DA, "vehicle inertias, at least", "kg m^2", 0.0, None, "design: lower bounds of the vehicle's inertias"),
    "controller.design.joint_inertia_kgm2": _p(_DA, "joint inertias, at least", "kg m^2", 0.0, None, "design: lower bounds of the joints' inertias"),
    "controller.design.thruster_lag_s": _p(_DA, "thruster lag", "s", 0.0, None, "design: the thrusters' lag"),
    "controller.design.joint_lag_s": _p(_DA, "joint drive lag", "s", 0.0, None, "design: the joint drives' lag"),
    "controller.design.force_latency_s": _p(_DA, "force latency", "s", 0.0, None, "design: latency of the force signal"),
    "controller.design.joint_latency_s": _p(_DA, "joint latency", "s", 0.0, None, "design: latency of the joint signals"),
    "controller.design.navigation_latency_s": _p(_DA, "navigation latency", "s", 0.0, None, "design: latency of the vehicle navigation"),
    "controller.design.force_noise_std_N": _p(_DA, "force noise (std)", "N", 0.0, None, "design: force noise per control sample"),
    "controller.design.noise_excursions": _p(_DA, "noise excursions per run", "-", 0.0, None, "design: expected noise excursions accepted per run"),
}


def robot_limits(desc: ConsoleDescription) -> dict[str, tuple[float, float, str]]:
    """The limits of the robot description on the live parameters: key -> (lowest, highest, what
    the limit is). The force band [force_min_N, force_max_N] of the description is the robot's
    (docs/console.md#parameters): a live change may narrow it, never widen it, and the approach
    comes to rest inside it."""
    lo, hi = float(desc.force_min_N), float(desc.force_max_N)
    band = f"the robot's force band [{lo:g}, {hi:g}] N"
    return {
        "performance.force_min_N": (lo, hi, band),
        "performance.force_max_N": (lo, hi, band),
        "controller.approach.target_force_N": (lo, hi, band),
    }


def param_meta(key: str, desc: ConsoleDescription | None = None) -> dict:
    """The form entry of a parameter key (a generic one for keys not in PARAMS), its range
    narrowed to the robot description's limits when ``desc`` is given."""
    if key in PARAMS:
        m = dict(PARAMS[key])
    elif key.startswith("controller.gains."):
        m = _p(_CL, key.rsplit(".", 1)[-1], "", 0.0, None, "gain")
    else:
        m = _p(GROUPS[-1], key.rsplit(".", 1)[-1], "", None, None, "")
    lim = robot_limits(desc).get(key) if desc is not None else None
    if lim is not None:
        lo, hi, what = lim
        m["min"] = lo if m["min"] is None else max(m["min"], lo)
        m["max"] = hi if m["max"] is None else min(m["max"], hi)
        m["limit"] = what
    return m


#: Ordered pairs of the live parameters: (lower key, upper key, strict). The controller checks
#: them too (controller/config.py); the console checks them first to name the key that was sent.
ORDERED: tuple[tuple[str, str, bool], ...] = (
    ("performance.force_min_N", "performance.force_max_N", True),
    ("controller.approach.speed_mps", "controller.approach.speed_limit_mps", True),
    ("performance.velocity.rho_inf", "performance.velocity.rho0", False),
)


#: The first-level envelopes whose rho_inf may not exceed max(M_lower, M_upper) (controller/config.py).
ENVELOPES: tuple[str, ...] = ("force", "position", "orientation")


def _numbers(value: Any) -> list[float] | None:
    """The numbers of a value (one number or a list of them); None for a word ("auto")."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return None


def _fmt(x: float, unit: str) -> str:
    return f"{x:g} {unit}".rstrip() if unit not in ("", "-") else f"{x:g}"


def check_param_changes(changes: dict[str, Any], current: dict[str, Any],
                        desc: ConsoleDescription) -> list[str]:
    """Why the console refuses a parameter change before the controller sees it, one reason per
    broken rule, each naming the key that was sent, the limit with its unit and what to do: a
    number that is not finite, a value outside its range (PARAMS) or beyond a limit of the robot
    description (:func:`robot_limits`), a lower bound sent above its upper bound or the reverse
    (:data:`ORDERED`, against the current value of the one not sent), an envelope's rho_inf above
    the larger of its M_lower and M_upper (:data:`ENVELOPES`, eq. 12). Keys the console does not
    know are the controller's to refuse (its reasons list the known keys)."""
    reasons: list[str] = []
    for key, value in changes.items():
        if key not in current and key not in PARAMS:
            continue
        nums = _numbers(value)
        if nums is None:
            continue
        m = param_meta(key, desc)
        unit, where = m["unit"], (f" ({m['limit']})" if m["limit"] else "")
        for x in nums:
            if not math.isfinite(x):
                reasons.append(f"{key}: {x!r} is not a number; enter a finite value")
                break
            if m["min"] is not None and x < m["min"]:
                reasons.append(f"{key}: {_fmt(x, unit)} is below the lowest allowed value {_fmt(m['min'], unit)}"
                               f"{where}; enter at least {_fmt(m['min'], unit)}")
                break
            if m["max"] is not None and x > m["max"]:
                reasons.append(f"{key}: {_fmt(x, unit)} is above the highest allowed value {_fmt(m['max'], unit)}"
                               f"{where}; enter at most {_fmt(m['max'], unit)}")
                break
    if reasons:
        return reasons
    merged = {**current, **changes}
    for lo_key, hi_key, strict in ORDERED:
        if lo_key not in changes and hi_key not in changes:
            continue
        lo, hi = _numbers(merged.get(lo_key)), _numbers(merged.get(hi_key))
        if lo is None or hi is None:
            continue
        if len(lo) == 1 and len(hi) > 1:
            lo = lo * len(hi)
        if len(hi) == 1 and len(lo) > 1:
            hi = hi * len(lo)
        if len(lo) != len(hi):
            continue
        bad = [i for i, (a, b) in enumerate(zip(lo, hi)) if (a >= b if strict else a > b)]
        if not bad:
            continue
        i, rel = bad[0], ("below" if strict else "at most")
        unit = param_meta(lo_key)["unit"]
        unit = "" if "|" in unit else unit
        item = f" (item {i + 1})" if len(lo) > 1 else ""
        if lo_key in changes and hi_key in changes:
            reasons.append(f"{lo_key}: {_fmt(lo[i], unit)}{item} must be {rel} {hi_key} "
                           f"({_fmt(hi[i], unit)}, sent with it); send a lower bound {rel} the upper one")
        elif lo_key in changes:
            reasons.append(f"{lo_key}: {_fmt(lo[i], unit)}{item} must be {rel} {hi_key} "
                           f"({_fmt(hi[i], unit)}, unchanged); enter less, or change {hi_key} first")
        else:
            reasons.append(f"{hi_key}: {_fmt(hi[i], unit)}{item} must be {'above' if strict else 'at least'} "
                           f"{lo_key} ({_fmt(lo[i], unit)}, unchanged); enter more, or change {lo_key} first")
    for ch in ENVELOPES:  # rho_inf <= max(M_lower, M_upper) (eq. 12: rho decreases from 1)
        keys = [f"performance.{ch}.{k}" for k in ("M_lower", "M_upper", "rho_inf")]
        sent = [k for k in keys if k in changes]
        vals = [_numbers(merged.get(k)) for k in keys]
        if not sent or any(v is None or len(v) != 1 for v in vals):
            continue
        m_lo, m_hi, r_inf = (v[0] for v in vals)
        if r_inf <= max(m_lo, m_hi):
            continue
        unit = param_meta(keys[2])["unit"]
        if keys[2] in sent:
            reasons.append(f"{keys[2]}: {_fmt(r_inf, unit)} must be at most the larger of M_lower and M_upper "
                           f"({_fmt(max(m_lo, m_hi), unit)}, eq. 12); enter at most {_fmt(max(m_lo, m_hi), unit)}")
        else:
            named = " and ".join(sent)
            reasons.append(f"{named}: the larger of M_lower and M_upper ({_fmt(max(m_lo, m_hi), unit)}) must be at "
                           f"least performance.{ch}.rho_inf ({_fmt(r_inf, unit)}, unchanged, eq. 12); enter at least "
                           f"{_fmt(r_inf, unit)}, or lower rho_inf first")
    return reasons
