"""The bus's message contract: every message that crosses Zenoh, typed, in one module.

Each message is a frozen msgspec ``Struct`` (keyword-only, unknown fields rejected) tagged with
its kind in the ``msg`` field, so the type travels with the payload (``bus.codec``). Every message
starts with the same header:

* ``v``: protocol version (always 1 here; a receiver rejects any other),
* ``robot``: the robot instance it is about (one key chunk, ``[a-z0-9_-]+``, see
  :func:`validate_robot_name`),
* ``t_s``: the *source* time, s (simulated time for the plant, the controller's clock for the
  controller, the rig's clock for the rig; not wall time unless the source says so),
* ``seq``: the publisher's own sequence number (0, 1, 2, ... per publisher), to spot loss and
  reordering.

Frames, units and the zeta/tau layout are those of docs/conventions.md: world = the panel's NED
frame, body = the vehicle's (x forward, y starboard, z down), linear before angular,
``tau = [F_body (3), T_body (3), tau_joints (n_joints)]``.

Arrays are tuples of floats (msgspec checks every element's type on decode). Fixed-size arrays
(3, 4, 6) are typed with their length; variable ones (n joints, n thrusters) are checked for
consistency within a message by the validation functions below, which run both when a message
is built in Python (``__post_init__``) and when it is decoded. Every float must be finite: the
codec rejects NaN and inf on decode, naming the element. Nothing here imports the plant, the
controller or the server: this module is the contract they all import.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Annotated, Any, Literal, Union

import msgspec
import numpy as np

__all__ = [
    "PROTOCOL_VERSION",
    "ROBOT_NAME_PATTERN",
    "validate_robot_name",
    "validate_lengths",
    "validate_header",
    "validate_state",
    "validate_command",
    "validate_telemetry",
    "validate_truth",
    "MAX_ARRAY",
    "TIME_MAX_S",
    "REF_MAX_M",
    "REF_MAX_N",
    "REF_MAX_RADPS",
    "REF_MIN_PERIOD_S",
    "REF_MAX_RAD",
    "REF_SPEED_MPS",
    "Finite",
    "Time",
    "Vec3",
    "Vec4",
    "Vec6",
    "FloatArray",
    "State",
    "Command",
    "Telemetry",
    "Truth",
    "ForceReference",
    "SinePath",
    "LinePath",
    "WaypointsPath",
    "CirclePath",
    "PathReference",
    "OrientationReference",
    "Reference",
    "ParamValue",
    "PARAM_KEY_PATTERN",
    "ParamsRequest",
    "ParamsReply",
    "FaultsRequest",
    "FaultsReply",
    "FAULT_OPS",
    "FaultValue",
    "Ops",
    "Pilot",
    "Event",
    "Message",
    "MESSAGE_TYPES",
    "COMMAND_MODES",
    "EFFORT_MODES",
    "CONTROLLER_STATES",
    "EFFORT_STATES",
    "OPS",
    "SEVERITIES",
    "vec",
    "tup",
]

#: The protocol version every message carries in ``v``; a receiver rejects any other.
PROTOCOL_VERSION = 1

#: A robot name is one Zenoh key chunk: lower-case letters, digits, ``_`` and ``-``, 1-64 chars.
ROBOT_NAME_PATTERN = r"^[a-z0-9_-]{1,64}$"
_ROBOT_RE = re.compile(ROBOT_NAME_PATTERN)

_FMAX = sys.float_info.max

# msgspec cannot take infinite bounds, so "finite" is spelled as the largest double either side:
# NaN fails both comparisons, +-inf fails one. Checked in C on decode, per element.
Finite = Annotated[float, msgspec.Meta(ge=-_FMAX, le=_FMAX)]
"""A finite float (NaN and +-inf are rejected on decode)."""
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=_FMAX)]
Count = Annotated[int, msgspec.Meta(ge=0)]

# Sanity limits, not a model (like MAX_ARRAY): what no honest publisher sends, and what keeps the
# receivers' arithmetic finite (a reference evaluated at any time inside them is finite; a time of
# 1e308 s would overflow 2 pi t / period_s into inf, and math.cos(inf) raises).
#: Largest |time| on the bus, s (about 31,700 years: epoch seconds fit): ``t_s`` and every time
#: of a Reference.
TIME_MAX_S = 1e12
#: Largest |position| or length of a Reference on the panel, m (the panel is about 1 m).
REF_MAX_M = 100.0
#: Largest |force| of a Reference, N.
REF_MAX_N = 1e4
#: Largest angular frequency of a Reference, rad/s.
REF_MAX_RADPS = 1e3
#: Shortest period of a Reference, s.
REF_MIN_PERIOD_S = 1e-3
#: Largest |angle| of a circle's phase, rad.
REF_MAX_RAD = 1e3
#: Slowest and fastest waypoint speed of a Reference, m/s.
REF_SPEED_MPS = (1e-6, 100.0)

Time = Annotated[float, msgspec.Meta(ge=-TIME_MAX_S, le=TIME_MAX_S)]
"""A finite time, |t| <= TIME_MAX_S, s."""
_Duration = Annotated[float, msgspec.Meta(ge=0.0, le=TIME_MAX_S)]
_Period = Annotated[float, msgspec.Meta(ge=REF_MIN_PERIOD_S, le=TIME_MAX_S)]
_Metres = Annotated[float, msgspec.Meta(ge=-REF_MAX_M, le=REF_MAX_M)]
_Newtons = Annotated[float, msgspec.Meta(ge=-REF_MAX_N, le=REF_MAX_N)]
_RadPerS = Annotated[float, msgspec.Meta(ge=0.0, le=REF_MAX_RADPS)]
_Radians = Annotated[float, msgspec.Meta(ge=-REF_MAX_RAD, le=REF_MAX_RAD)]
_Speed = Annotated[float, msgspec.Meta(ge=REF_SPEED_MPS[0], le=REF_SPEED_MPS[1])]
_Point = tuple[_Metres, _Metres]
ShortText = Annotated[str, msgspec.Meta(max_length=256)]
LongText = Annotated[str, msgspec.Meta(max_length=4096)]

Vec3 = tuple[Finite, Finite, Finite]
Vec4 = tuple[Finite, Finite, Finite, Finite]
Vec6 = tuple[Finite, Finite, Finite, Finite, Finite, Finite]
Vec2 = tuple[Finite, Finite]
FloatArray = tuple[Finite, ...]

COMMAND_MODES = ("tracking", "breach-safe", "disarmed", "estop", "approach", "hold")
#: The Command modes whose (armed) effort a plant or rig applies: the law, its safe behaviour after
#: a breach, the approach to the panel and the hold.
EFFORT_MODES = ("tracking", "breach-safe", "approach", "hold")
CONTROLLER_STATES = ("disarmed", "armed", "estop", "breach-safe", "approach", "hold")
#: The controller states in which it sends effort.
EFFORT_STATES = ("armed", "breach-safe", "approach", "hold")
OPS = ("arm", "disarm", "estop", "reset", "hold", "approach", "pause", "resume")
SEVERITIES = ("info", "warning", "alarm")

#: Upper bound on variable array lengths (joints, thrusters, zeta): a sanity limit, not a model.
MAX_ARRAY = 64


# ----------------------------------------------------------------------------------------------
# validation functions (the rules; the codec turns their ValueError into BadMessage)


def validate_robot_name(name: object) -> str:
    """Return ``name`` if it is a valid robot name (one key chunk ``[a-z0-9_-]{1,64}``), else raise
    ``ValueError`` naming the rule."""
    if not isinstance(name, str):
        raise ValueError(f"robot: expected a string, got {type(name).__name__}")
    if not _ROBOT_RE.match(name):
        raise ValueError(
            f"robot: {name!r} is not a valid robot name (1-64 characters of a-z, 0-9, '_' and '-': "
            "one key chunk, no '/', '*', '$', '@' or upper case)"
        )
    return name


_KNOWN_ROBOTS: set[str] = set()


def _check_robot(name: str) -> None:
    # the hot path: a set lookup; the regex runs once per distinct name (bounded cache)
    if name not in _KNOWN_ROBOTS:
        validate_robot_name(name)
        if len(_KNOWN_ROBOTS) < 256:
            _KNOWN_ROBOTS.add(name)


def validate_lengths(msg: str, same: dict[str, Any], *, min_n: int = 0, offset: dict[str, int] | None = None) -> int:
    """Check that the variable-length arrays of one message agree; return their common n.

    ``same``: field name -> value; every field must have n + ``offset[field]`` items (tau has
    6 + n_j), with ``min_n <= n <= MAX_ARRAY``. Raises ``ValueError("<Msg>.<field>: ...")``
    naming the field and the rule. (Fixed 3/4/6 lengths are part of the field types and are
    checked by the decoder itself.)
    """
    offset = offset or {}
    n = -1
    first = ""
    for name, value in same.items():
        k = len(value) - offset.get(name, 0)
        if n < 0:
            n, first = k, name
            if k < min_n:
                raise ValueError(f"{msg}.{name}: expected at least {min_n + offset.get(name, 0)} numbers, got {len(value)}")
            if k > MAX_ARRAY:
                raise ValueError(f"{msg}.{name}: at most {MAX_ARRAY + offset.get(name, 0)} numbers, got {len(value)}")
        elif k != n:
            raise ValueError(
                f"{msg}.{name}: expected {n + offset.get(name, 0)} numbers to match {first} "
                f"({len(same[first])} numbers), got {len(value)}"
            )
    return max(n, 0)


def validate_header(m: Any) -> None:
    """The header rules: ``v`` is the protocol version, ``robot`` a valid robot name."""
    if m.v != PROTOCOL_VERSION:
        raise ValueError(f"unsupported protocol version {m.v}, expected {PROTOCOL_VERSION}")
    _check_robot(m.robot)


_Q_LO, _Q_HI = (1.0 - 1e-3) ** 2, (1.0 + 1e-3) ** 2


def validate_state(m: State) -> None:
    """State: header; q_joints_rad and qd_joints_radps of one length n_j <= MAX_ARRAY; a unit
    quaternion (|q| = 1 +- 1e-3)."""
    validate_header(m)
    n = len(m.q_joints_rad)
    if n > MAX_ARRAY or len(m.qd_joints_radps) != n:
        validate_lengths("State", {"q_joints_rad": m.q_joints_rad, "qd_joints_radps": m.qd_joints_radps})
    w, x, y, z = m.q_world_vehicle
    qq = w * w + x * x + y * y + z * z
    if not _Q_LO <= qq <= _Q_HI:
        raise ValueError(f"State.q_world_vehicle: must be a unit quaternion (|q| = 1 +- 1e-3), got |q| = {math.sqrt(qq):.6g}")


def validate_command(m: Command) -> None:
    """Command: header; tau has 6 + n_j items, 0 <= n_j <= MAX_ARRAY."""
    validate_header(m)
    n = len(m.tau)
    if n < 6 or n > 6 + MAX_ARRAY:
        validate_lengths("Command", {"tau": m.tau}, offset={"tau": 6})


def validate_telemetry(m: Telemetry) -> None:
    """Telemetry: header; e_zeta and rho_zeta of one length n >= 1; a breach names its channel."""
    validate_header(m)
    n = len(m.e_zeta)
    if n < 1 or n > MAX_ARRAY or len(m.rho_zeta) != n:
        validate_lengths("Telemetry", {"e_zeta": m.e_zeta, "rho_zeta": m.rho_zeta}, min_n=1)
    if m.breach and m.breach_channel is None:
        raise ValueError("Telemetry.breach_channel: must name the channel when breach is true")
    if m.breach and m.breach_t_s is None:  # the console's alarm board says when
        raise ValueError("Telemetry.breach_t_s: must give the time of the breach when breach is true")


def validate_truth(m: Truth) -> None:
    """Truth: header; u_thrust_N has at most MAX_ARRAY items."""
    validate_header(m)
    if len(m.u_thrust_N) > MAX_ARRAY:
        validate_lengths("Truth", {"u_thrust_N": m.u_thrust_N})


# ----------------------------------------------------------------------------------------------
# the messages


class _Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, tag_field="msg", gc=False):
    """Common header of every bus message."""

    #: Protocol version; always 1. A receiver rejects any other value.
    v: int = PROTOCOL_VERSION
    #: Robot instance name (one key chunk, [a-z0-9_-]{1,64}); must match the key's robot.
    robot: ShortText
    #: Source time, s (the publisher's clock: simulated time for the plant); |t_s| <= 1e12.
    t_s: Time
    #: Per-publisher sequence number, counts from 0 (no unit).
    seq: Count = 0


class State(_Message, tag="state", kw_only=True):
    """The measured state, published by the plant (``uvms sim``) or the rig adapter at every
    control sample, on ``uvms/@v1/<robot>/state``. With n_j joints (n_j may be 0)."""

    #: Plant sample index k (0, 1, ...); lockstep: the controller answers with Command.step = k.
    #: A lockstep plant sends a State it has no answer for again every 0.5 s (the same message,
    #: seq included); the controller answers the repeat with the Command it already sent.
    step: Count
    #: Vehicle position (origin CO) in world axes, m, [x, y, z] (NED, x into the panel).
    p_world_vehicle_m: Vec3
    #: Vehicle attitude, unit quaternion [w, x, y, z] (scalar first), body -> world.
    q_world_vehicle: Vec4
    #: Vehicle velocity in body axes [u, v, w (m/s), p, q, r (rad/s)], linear first.
    nu_body: Vec6
    #: Joint angles, rad, n_j values (DH joint order).
    q_joints_rad: FloatArray
    #: Joint rates, rad/s, n_j values (same length as q_joints_rad).
    qd_joints_radps: FloatArray
    #: Measured normal contact force, N (positive pushing into the panel; 0 out of contact).
    f_meas_N: Finite
    #: Optional load-cell forces, N, 4 values (rig only; None when there are no cells).
    f_cells_N: Vec4 | None = None

    def __post_init__(self) -> None:
        validate_state(self)

    @property
    def n_joints(self) -> int:
        """Number of joints n_j."""
        return len(self.q_joints_rad)


class Command(_Message, tag="command", kw_only=True):
    """The controller's effort, published on ``uvms/@v1/<robot>/command`` in answer to one State."""

    #: Generalised force, 6 + n_j values: body force [X, Y, Z] (N) and torque [K, M, N] (N m) in
    #: body axes about CO, then the joint torques (N m) (docs/conventions.md).
    tau: FloatArray
    #: The State.seq this command answers (lockstep and latency measurement).
    state_seq: Count
    #: The State.step this command answers (lockstep: the plant steps once it has step k's command).
    step: Count
    #: What the controller is doing: "tracking" | "breach-safe" | "disarmed" | "estop" |
    #: "approach" (the recovery move toward the panel, docs/method.md) | "hold" (the vehicle and the
    #: arm keep their pose, no contact task). Disarmed and estop commands carry zero tau.
    mode: Literal[COMMAND_MODES]
    #: Whether the controller is armed (the plant applies tau only from an armed controller).
    armed: bool

    def __post_init__(self) -> None:
        validate_command(self)

    @property
    def n_joints(self) -> int:
        """Number of joints n_j (len(tau) - 6)."""
        return len(self.tau) - 6


class Telemetry(_Message, tag="telemetry", kw_only=True):
    """The controller's view of the law at one sample, on ``uvms/@v1/<robot>/telemetry``. The six
    first-level channels are ordered (f, y, z, o1, o2, o3); the n second-level ones are zeta_1..n
    (n = 6 + n_j)."""

    #: First-level errors e (eq. 8): [f (N), y, z (m), o1, o2, o3 (dimensionless)].
    e: Vec6
    #: Performance functions rho(t) (eq. 12), same units as e.
    rho: Vec6
    #: Lower envelope bounds -M_lower rho, same units as e.
    lo: Vec6
    #: Upper envelope bounds M_upper rho, same units as e.
    hi: Vec6
    #: Normalised errors xi = e / rho (eq. 13 argument), dimensionless; a breach leaves (-M_lower, M_upper).
    xi: Vec6
    #: Velocity errors e_zeta (eq. 19), n values: m/s for linear, rad/s for angular and joint rates.
    e_zeta: FloatArray
    #: Velocity envelopes rho_zeta(t) (eq. 20), n values, same units as e_zeta.
    rho_zeta: FloatArray
    #: The filtered force that entered the law, N.
    f_filt_N: Finite
    #: A breach is latched (an error reached its envelope).
    breach: bool
    #: Channel of the first breach ("f", "y", ..., "zeta_3", "input:<field>", ...), None if none.
    breach_channel: ShortText | None = None
    #: Time of the first breach on the controller's clock, s; None if none.
    breach_t_s: Finite | None = None
    #: The offending value at the first breach (xi for an envelope), None if none.
    breach_value: Finite | None = None
    #: Supervisory state: "disarmed" | "armed" | "estop" | "breach-safe" | "approach" (moving toward
    #: the panel to recover contact; e, xi are then against the law's start window, rho = 1) |
    #: "hold" (keeping the pose; e, xi as for "approach").
    controller_state: Literal[CONTROLLER_STATES]
    #: Measured control loop rate, Hz (>= 0).
    loop_rate_hz: NonNegative
    #: Plant sample index k of the State this view answers (State.step; no unit): the console
    #: joins it with the Truth of the same k. 0 from a publisher that does not count samples.
    sample: Count = 0

    def __post_init__(self) -> None:
        validate_telemetry(self)


class Truth(_Message, tag="truth", kw_only=True):
    """What only the simulator knows (for the console and tests), on ``uvms/@v1/<robot>/truth``."""

    #: True normal contact force, N.
    f_true_N: Finite
    #: Tool (contact point) position in world axes, m, [x, y, z].
    p_world_tool_m: Vec3
    #: True first-level errors, same layout and units as Telemetry.e.
    e_true: Vec6
    #: Thruster forces, N, n_thr values (thruster order of the robot preset).
    u_thrust_N: FloatArray
    #: Water current velocity in world axes, m/s.
    current_world_mps: Vec3
    #: Plant sample index k (the State.step published with it; no unit): the console joins it
    #: with the Telemetry of the same k. 0 from a publisher that does not count samples.
    sample: Count = 0

    def __post_init__(self) -> None:
        validate_truth(self)


# --- references: the specifications of the scenario's [reference.*] sections --------------------


class _Spec(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, gc=False):
    """A reference specification (a scenario sub-table), not a message on its own."""


class _PathSpec(_Spec, kw_only=True):
    """A ``[reference.path]`` family; its ``type`` (the tag) reads like the scenario's key."""

    @property
    def type(self) -> str:
        """The path family ("sine" | "line" | "waypoints" | "circle"), as in the scenario file."""
        return self.__struct_config__.tag  # type: ignore[return-value]


class ForceReference(_Spec, kw_only=True):
    """``[reference.force]``: the desired normal force f_d(t), N."""

    #: "constant" (value_N) | "sine" (value_N + amplitude_N sin(frequency_radps t)) |
    #: "step" (value_N, then value_N + step_N from at_s on, smoothed by the controller).
    type: Literal["constant", "sine", "step"] = "constant"
    #: Constant, mean or initial desired force, N; 0 < value_N <= 1e4.
    value_N: _Newtons = 4.0
    #: Sine amplitude, N; |amplitude_N| < value_N.
    amplitude_N: _Newtons = 0.0
    #: Sine angular frequency, rad/s; 0 <= frequency_radps <= 1e3.
    frequency_radps: _RadPerS = 0.0
    #: Step size, N; value_N + step_N > 0, |step_N| <= 1e4.
    step_N: _Newtons = 0.0
    #: Step time (relative to Reference.start_t_s), s; 0 <= at_s <= 1e12.
    at_s: _Duration = 0.0

    def __post_init__(self) -> None:
        if not self.value_N > 0:
            raise ValueError(f"ForceReference.value_N: must be > 0 (contact), got {self.value_N!r}")
        if self.type == "sine" and not abs(self.amplitude_N) < self.value_N:
            raise ValueError(
                f"ForceReference.amplitude_N: |amplitude_N| must be < value_N ({self.value_N!r}), got {self.amplitude_N!r}"
            )
        if self.type == "step" and not self.value_N + self.step_N > 0:
            raise ValueError(
                f"ForceReference.step_N: value_N + step_N must be > 0, got {self.value_N!r} + {self.step_N!r}"
            )


class SinePath(_PathSpec, tag="sine", tag_field="type", kw_only=True):
    """``[reference.path]`` type "sine": y_d = a_y sin(w_y t), z_d = a_z sin(w_z t) (world axes, m)."""

    #: Amplitudes [a_y, a_z], m; each |a| <= 100.
    amplitude_m: _Point = (0.1, 0.05)
    #: Angular frequencies [w_y, w_z], rad/s; each 0 <= w <= 1e3.
    frequency_radps: tuple[_RadPerS, _RadPerS] = (0.2, 0.1)


class LinePath(_PathSpec, tag="line", tag_field="type", kw_only=True):
    """``[reference.path]`` type "line": p_d = start + (end - start)(1 - cos(2 pi t / period_s)) / 2."""

    #: Start (and return) point [y, z] on the panel, world axes, m; each |.| <= 100.
    start_m: _Point = (-0.05, 0.0)
    #: Far end [y, z], reached at period_s / 2, world axes, m; each |.| <= 100.
    end_m: _Point = (0.05, 0.0)
    #: Duration of one start-end-start cycle, s; 1e-3 <= period_s <= 1e12.
    period_s: _Period = 20.0

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"LinePath.period_s: must be > 0, got {self.period_s!r}")


class WaypointsPath(_PathSpec, tag="waypoints", tag_field="type", kw_only=True):
    """``[reference.path]`` type "waypoints": minimum-jerk segments through the points, then hold."""

    #: At least 2 (at most 1024) points [y, z] on the panel, world axes, m; each |.| <= 100.
    points_m: Annotated[tuple[_Point, ...], msgspec.Meta(max_length=1024)]
    #: Average speed along each segment, m/s; 1e-6 <= speed_mps <= 100.
    speed_mps: _Speed = 0.02

    def __post_init__(self) -> None:
        if len(self.points_m) < 2:
            raise ValueError(f"WaypointsPath.points_m: expected at least 2 [y, z] points, got {len(self.points_m)}")
        if len(self.points_m) > 1024:
            raise ValueError(f"WaypointsPath.points_m: at most 1024 points, got {len(self.points_m)}")
        if not self.speed_mps > 0:
            raise ValueError(f"WaypointsPath.speed_mps: must be > 0, got {self.speed_mps!r}")


class CirclePath(_PathSpec, tag="circle", tag_field="type", kw_only=True):
    """``[reference.path]`` type "circle": p_d = center + radius (cos theta, sin theta) on the panel
    (world [y, z], m), theta(0) = phase_rad; the angular rate rises from 0 to 2 pi / period_s with
    a raised cosine over ramp_s, so the reference starts at rest (controller.references)."""

    #: Centre [y, z] on the panel, world axes, m; each |.| <= 100.
    center_m: _Point = (0.0, 0.0)
    #: Radius, m; 0 < radius_m <= 100.
    radius_m: _Metres = 0.03
    #: Time of one revolution at full rate, s; 1e-3 <= period_s <= 1e12.
    period_s: _Period = 20.0
    #: Angle of the start point, rad: 0 = +y from the centre, pi/2 = +z (down); |.| <= 1e3.
    phase_rad: _Radians = 0.0
    #: Direction seen looking along +x (from the vehicle at the panel): true = clockwise
    #: (+y towards +z, theta increasing), false = counter-clockwise (theta decreasing).
    clockwise: bool = False
    #: Duration of the raised-cosine rise of the angular rate from 0, s; 0 <= ramp_s <= 1e12 (0: full
    #: rate at once).
    ramp_s: _Duration = 2.0

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError(f"CirclePath.radius_m: must be > 0, got {self.radius_m!r}")
        if not self.period_s > 0:
            raise ValueError(f"CirclePath.period_s: must be > 0, got {self.period_s!r}")


PathReference = Union[SinePath, LinePath, WaypointsPath, CirclePath]
"""``[reference.path]``: one of the four path families, tagged by ``type``."""


class OrientationReference(_Spec, kw_only=True):
    """``[reference.orientation]``: the desired tool orientation R_d."""

    #: R_d as roll, pitch, yaw (ZYX, world to tool), rad; each |angle| < pi/2.
    rpy_rad: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for i, a in enumerate(self.rpy_rad):
            if not abs(a) < math.pi / 2:
                raise ValueError(f"OrientationReference.rpy_rad[{i}]: |angle| must be < pi/2, got {a!r}")


class Reference(_Message, tag="reference", kw_only=True):
    """A complete reference specification from the server/operator, on
    ``uvms/@v1/<robot>/reference``: the scenario's ``[reference.force]``, ``[reference.path]`` and
    ``[reference.orientation]`` (same field names, so the controller's reference builder reads it
    as it reads a scenario), and when its time origin is. It replaces the current reference."""

    #: The desired force specification.
    force: ForceReference = msgspec.field(default_factory=ForceReference)
    #: The desired path on the panel (tagged by its "type": "sine" | "line" | "waypoints" | "circle").
    path: PathReference = msgspec.field(default_factory=SinePath)
    #: The desired tool orientation.
    orientation: OrientationReference = msgspec.field(default_factory=OrientationReference)
    #: Time origin of the reference on the controller's clock, s (the reference is evaluated at
    #: t - start_t_s; before start_t_s it holds its t = 0 value); |start_t_s| <= 1e12.
    start_t_s: Time = 0.0

    def __post_init__(self) -> None:
        validate_header(self)


# --- parameters (query/reply on uvms/@v1/<robot>/params) -----------------------------------------

ParamValue = Union[Finite, list[Finite], ShortText]
"""A parameter value: a finite number, an array of finite numbers, or a string (e.g. "auto")."""
PARAM_KEY_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
ParamKey = Annotated[str, msgspec.Meta(pattern=PARAM_KEY_PATTERN, max_length=128)]


class ParamsRequest(_Message, tag="params-request", kw_only=True):
    """A query to the controller's ``params`` queryable: get the current parameters, or set some.
    Keys are dotted scenario paths ("performance.force.rho_inf", "controller.force_filter_hz")."""

    #: "get" (changes must be empty) | "set".
    op: Literal["get", "set"]
    #: Dotted scenario path -> new value (in the scenario's units); empty for "get".
    changes: dict[ParamKey, ParamValue] = msgspec.field(default_factory=dict)
    #: Who asks (operator or process name), for the audit log.
    by: ShortText = ""

    def __post_init__(self) -> None:
        validate_header(self)
        if self.op == "get" and self.changes:
            raise ValueError("ParamsRequest.changes: must be empty for op 'get'")
        if self.op == "set" and not self.changes:
            raise ValueError("ParamsRequest.changes: must name at least one parameter for op 'set'")


class ParamsReply(_Message, tag="params-reply", kw_only=True):
    """The controller's answer to a ParamsRequest."""

    #: Whether the request was accepted ("get" is always accepted; "set" applies all or nothing).
    accepted: bool
    #: Why a change was refused, one reason per rule (names the key and the rule); empty if accepted.
    reasons: list[LongText] = msgspec.field(default_factory=list)
    #: The parameters in force after the request, dotted scenario path -> value.
    params: dict[ParamKey, ParamValue] = msgspec.field(default_factory=dict)

    def __post_init__(self) -> None:
        validate_header(self)
        if not self.accepted and not self.reasons:
            raise ValueError("ParamsReply.reasons: a refusal must give at least one reason")


#: What a ``faults`` query does (the simulated plant's live faults, docs/faults.md "Live faults").
FAULT_OPS = ("inject", "clear", "list")
#: One value of a live fault's table: an integer (a joint), a number, an array (an offset) or a name.
FaultValue = Union[int, Finite, list[Finite], ShortText]


class FaultsRequest(_Message, tag="faults-request", kw_only=True):
    """A query to the simulated plant's ``faults`` queryable: inject a fault now, clear the faults
    injected live (each ends now), or list them. The plant checks the table by the rules of a
    scenario's ``[[faults]]`` table (sim/faults.py) and against its own thrusters and joints. On
    ``process_faults`` the same request goes to ``uvms up``'s supervisor, which takes the process
    fault ``controller-restart`` only (uvms/nodes.py)."""

    #: "inject" (``fault`` names its kind and keys) | "clear" | "list" (``fault`` empty).
    op: Literal[FAULT_OPS]
    #: inject: a ``[[faults]]`` table without ``start_s`` (the fault starts at the plant's time
    #: now), e.g. {"kind": "thruster-lost", "thruster": "lateral", "duration_s": 5.0}.
    fault: dict[ParamKey, FaultValue] = msgspec.field(default_factory=dict)
    #: Who asks (operator name or process), for the plant's event.
    by: ShortText = ""

    def __post_init__(self) -> None:
        validate_header(self)
        if self.op == "inject" and "kind" not in self.fault:
            raise ValueError("FaultsRequest.fault: an inject names the fault's kind (fault.kind)")
        if self.op != "inject" and self.fault:
            raise ValueError(f"FaultsRequest.fault: must be empty for op {self.op!r}")


class FaultsReply(_Message, tag="faults-reply", kw_only=True):
    """The plant's answer to a FaultsRequest."""

    #: Whether the request was done (a refused inject changes nothing).
    accepted: bool
    #: Why it was refused, one reason per rule (``fault.key: rule``); empty if accepted.
    reasons: list[LongText] = msgspec.field(default_factory=list)
    #: The faults injected live in this run, one sentence each, oldest first, with its times
    #: ("thruster-lost lateral from t = 12.300 s, until cleared"; "... ended at t = 15.000 s").
    live: list[LongText] = msgspec.field(default_factory=list)
    #: The plant's time when it answered, s.
    t_plant_s: Finite = 0.0
    #: What a form needs to build a fault for this plant (JSON: kind -> its doc and fields, with
    #: the thruster names, joints and sensor sources to choose from); sim/faults.py fault_form.
    form: Annotated[str, msgspec.Meta(max_length=65536)] = ""

    def __post_init__(self) -> None:
        validate_header(self)
        if not self.accepted and not self.reasons:
            raise ValueError("FaultsReply.reasons: a refusal must give at least one reason")


# --- operations and events -------------------------------------------------------------------------


class Ops(_Message, tag="ops", kw_only=True):
    """An operator command to the controller (and plant), on ``uvms/@v1/<robot>/ops``."""

    #: "arm" | "disarm" | "estop" (latched until "reset") | "reset" | "hold" (keep the pose, armed) |
    #: "approach" (return to the panel, then track) | "pause" | "resume".
    op: Literal[OPS]
    #: Who asked (operator name or process), for the audit log.
    by: ShortText
    #: The pilot lease the op was sent under (the server fills it for every op of a pilot; see
    #: Pilot), "" for none. An "arm" with a lease binds the armed state to the Pilot stream.
    lease: ShortText = ""

    def __post_init__(self) -> None:
        validate_header(self)


class Pilot(_Message, tag="pilot", kw_only=True):
    """Who holds control of the robot, published by the console server at 5 Hz, always, on
    ``uvms/@v1/<robot>/pilot`` (``holder`` and ``lease`` empty when nobody holds it). A controller
    armed under a lease stays armed only while this stream is fresh and names a holder."""

    #: The user holding the pilot lease, "" = nobody.
    holder: ShortText
    #: The lease id, "" = nobody (empty exactly when holder is empty).
    lease: ShortText
    #: Time to live, s; >= 0: the lease expires this long after t_s unless renewed.
    ttl_s: NonNegative

    def __post_init__(self) -> None:
        validate_header(self)
        if (self.holder == "") != (self.lease == ""):
            raise ValueError(
                f"Pilot.lease: holder and lease are both empty (nobody) or both set, got holder "
                f"{self.holder!r} and lease {self.lease!r}"
            )


class Event(_Message, tag="event", kw_only=True):
    """Something worth telling an operator (alarms, watchdogs, bad messages, audit), on
    ``uvms/@v1/<robot>/events``."""

    #: What happened, a short machine-readable kind ("watchdog", "breach", "bad-message",
    #: "liveliness", "audit", ...).
    kind: ShortText
    #: "info" | "warning" | "alarm".
    severity: Literal["info", "warning", "alarm"]
    #: Human-readable description.
    text: LongText
    #: The process or role that raised it ("plant", "controller", "server", "rig", ...).
    source: ShortText

    def __post_init__(self) -> None:
        validate_header(self)


Message = Union[State, Command, Telemetry, Truth, Reference, ParamsRequest, ParamsReply, FaultsRequest, FaultsReply, Ops,
                Pilot, Event]
"""Any bus message (the codec's tagged union)."""

MESSAGE_TYPES: tuple[type, ...] = (State, Command, Telemetry, Truth, Reference, ParamsRequest, ParamsReply,
                                   FaultsRequest, FaultsReply, Ops, Pilot, Event)


# ----------------------------------------------------------------------------------------------
# numpy helpers


def vec(x: Any) -> np.ndarray:
    """A message array (tuple of floats) as a float64 numpy array (a fresh, writable copy)."""
    return np.array(x, dtype=np.float64)


def tup(a: Any) -> tuple[float, ...]:
    """A numpy array (or any sequence of numbers) as a message array: a tuple of Python floats."""
    if isinstance(a, np.ndarray):
        return tuple(a.astype(np.float64, copy=False).ravel().tolist())
    return tuple(float(x) for x in a)
