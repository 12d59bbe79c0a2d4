"""Injected faults: the scenario's ``[[faults]]`` list, and how each fault changes the plant, its
sensors or the link to the controller (issue 15, item 1; docs/faults.md).

Two halves, both pure:

- **Settings** (frozen, strict, unknown keys refused, like every scenario section): one table per
  fault, chosen by ``kind``. Every fault has ``start_s`` (plant time, s, >= 0) and ``duration_s``
  (s, >= 0; 0 = permanent: until the run ends).
- **Models** (:class:`FaultPlan`, built once by :func:`plan_faults` with the plant's thruster
  names): pure functions of (plan, time, input, state) that the plant step (sim/plant.py), the
  ideal sensors (sim/sensors.py ``measure``), the sensor suite's samples (``fault_samples``) and
  the offline loop's link (``link_at``) call. Nothing here has a clock, an I/O or a random stream
  of its own; the little state a fault needs (the value a frozen sensor holds, the next spike) is
  an explicit :class:`FaultHold` passed in and handed back.

Kinds (docs/faults.md has the expected and the observed behaviour of each):

=======================  ========================================================================
kind                     model
=======================  ========================================================================
thruster-stuck           thruster ``thruster`` (a name of the robot's layout) commanded
                         ``command_N`` whatever the allocator asks (clipped to its limits)
thruster-lost            zero thrust at once (the produced thrust, not only the command)
thruster-efficiency      the thrust is ``efficiency`` x the command (0 <= efficiency < 1)
joint-jammed             joint ``joint`` (1-based) locked at its angle at the fault's start: its
                         rate zeroed and its angle restored after every physics step, its motor
                         torque not applied (a rigid lock's reaction is internal)
joint-friction           an extra friction torque -viscous qd - coulomb sign(qd), never more than
                         stops the joint in one physics step (no explicit-step chatter)
sensor-frozen            source ``source`` keeps delivering its last value before the fault
sensor-dropped           source ``source`` delivers nothing (the ideal sensing, which has no
                         dropouts, hands on the last value: the same as frozen)
sensor-bias              ``offset`` added to the source's value (units below)
sensor-spike             ``offset`` added to one sample every ``period_s`` (the first at start_s)
link-delay               the controller receives the plant's state ``delay_s`` late
link-loss                each state (and so its command) lost with ``loss_prob``: the plant holds
                         the last command (offline loop; the bus adds its own watchdog)
controller-restart       ``uvms up``: the controller process is killed at start_s and started
                         again after duration_s (> 0) (the offline loop has no process: refused)
=======================  ========================================================================

The ``offset`` of a sensor bias or spike, per source (SI units of the quantity): encoders: rad, one
per joint (4); force: N, the normal force (1; load cells: a quarter on each cell); imu: rad/s, the
gyro's body rates (3); camera: m, the vehicle position, world (3); dvl: m/s, the body velocity (3);
depth: m, world z (1); usbl: m, the vehicle position, world (3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Annotated, Any, Literal, Union

import msgspec
import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Tag, ValidationError, model_validator

from uvms.bus.sensing import SAMPLE_TYPES
from uvms.core.config import NonNegative, _array, _bounded, _rule, _rules, _Section, error_lines
from uvms.core.links import link_effect

__all__ = [
    "FAULT_KINDS",
    "SENSOR_SOURCES",
    "OFFSET_SIZE",
    "OFFSET_UNIT",
    "THRUSTER_NAMES",
    "N_JOINTS",
    "FaultConfig",
    "FaultsList",
    "FaultPlan",
    "FaultHold",
    "plan_faults",
    "thrust_commands",
    "thrust_state",
    "joint_torques",
    "jam_joints",
    "fault_measurement",
    "fault_samples",
    "link_at",
    "link_stream",
    "LIVE_KINDS",
    "LiveFaultError",
    "live_fault",
    "merge_plans",
    "end_plan",
    "fault_form",
    "delayed",
    "fault_marks",
    "fault_name",
]

#: The sources a sensor fault names: those of sim/sensing.py (SOURCES; that module imports numba
#: lazily only, but this one stays free of it: a test checks the two tuples are equal).
SENSOR_SOURCES: tuple[str, ...] = ("encoders", "force", "imu", "camera", "dvl", "depth", "usbl")
#: How many numbers a bias / spike ``offset`` has per source, and their unit.
OFFSET_SIZE: dict[str, int] = {"encoders": 4, "force": 1, "imu": 3, "camera": 3, "dvl": 3, "depth": 1, "usbl": 3}
OFFSET_UNIT: dict[str, str] = {"encoders": "rad per joint", "force": "N on the normal force",
                               "imu": "rad/s on the gyro's body rates", "camera": "m on the world position",
                               "dvl": "m/s on the body velocity", "depth": "m on world z",
                               "usbl": "m on the world position"}
#: Thruster names per robot preset (sim/thrusters.py's layouts; a test checks them), so that a
#: scenario is checked without building the plant.
THRUSTER_NAMES: dict[str, tuple[str, ...]] = {
    "paper-auv": ("h_fs", "h_fp", "h_as", "h_ap", "v_fs", "v_fp", "v_as", "v_ap"),
    "tank": ("h_aft_stbd", "h_aft_port", "lateral", "vertical"),
}
#: Joints of both presets' arm (joint numbers 1..N_JOINTS, as the q_1_rad.. columns).
N_JOINTS = 4

_EPS_S = 1e-9  # the loop's clock is a sum of float steps


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


class _Fault(_Section):
    kind: str
    """The fault (module docstring's table); each subclass narrows it to its own. Required."""

    start_s: NonNegative = 0.0  # type: ignore[valid-type]
    """When the fault starts, plant time, s; >= 0. Default 0."""

    duration_s: NonNegative = 0.0  # type: ignore[valid-type]
    """How long it lasts, s; >= 0, 0 = permanent (until the run ends). Default 0."""

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s == 0.0 else self.start_s + self.duration_s


def _check_thruster_name(v: str) -> str:
    if not any(v in names for names in THRUSTER_NAMES.values()):
        known = "; ".join(f"{r}: {', '.join(n)}" for r, n in THRUSTER_NAMES.items())
        raise _rule(f"unknown thruster {v!r}; thrusters per robot preset: {known}")
    return v


ThrusterName = Annotated[str, AfterValidator(_check_thruster_name)]


def _check_joint(v: int) -> int:
    if not 1 <= v <= N_JOINTS:
        raise _rule(f"must be a joint number between 1 and {N_JOINTS}, got {v}")
    return v


JointNumber = Annotated[int, AfterValidator(_check_joint)]


def _check_source(v: str) -> str:
    if v not in SENSOR_SOURCES:
        raise _rule(f"must be one of {', '.join(repr(x) for x in SENSOR_SOURCES)} (sim/sensing.py), got {v!r}")
    return v


SensorSource = Annotated[str, AfterValidator(_check_source)]


class ThrusterStuckFault(_Fault):
    """``kind = "thruster-stuck"``: the thruster runs at a fixed command, whatever is asked."""

    kind: Literal["thruster-stuck"]
    """This fault: "thruster-stuck". Required."""
    thruster: ThrusterName
    """The thruster's name in the robot's layout (sim/thrusters.py). Required."""
    command_N: _bounded(abs_le=1000.0) = 0.0  # type: ignore[valid-type]
    """The thrust it is stuck at, N (clipped to the thruster's limits); |value| <= 1000. Default 0."""


class ThrusterLostFault(_Fault):
    """``kind = "thruster-lost"``: no thrust at all (the produced thrust drops to zero at once)."""

    kind: Literal["thruster-lost"]
    """This fault: "thruster-lost". Required."""
    thruster: ThrusterName
    """The thruster's name in the robot's layout (sim/thrusters.py). Required."""


class ThrusterEfficiencyFault(_Fault):
    """``kind = "thruster-efficiency"``: the thruster gives a fraction of the thrust commanded."""

    kind: Literal["thruster-efficiency"]
    """This fault: "thruster-efficiency". Required."""
    thruster: ThrusterName
    """The thruster's name in the robot's layout (sim/thrusters.py). Required."""
    efficiency: _bounded(ge=0.0, lt=1.0) = 0.5  # type: ignore[valid-type]
    """Produced / commanded thrust, -; 0 <= efficiency < 1. Default 0.5."""


class JointJammedFault(_Fault):
    """``kind = "joint-jammed"``: the joint locks at its angle at ``start_s``."""

    kind: Literal["joint-jammed"]
    """This fault: "joint-jammed". Required."""
    joint: JointNumber
    """The joint, 1..4 (the q_1_rad.. columns). Required."""


class JointFrictionFault(_Fault):
    """``kind = "joint-friction"``: extra viscous and Coulomb friction on the joint."""

    kind: Literal["joint-friction"]
    """This fault: "joint-friction". Required."""
    joint: JointNumber
    """The joint, 1..4 (the q_1_rad.. columns). Required."""
    viscous_Nms_per_rad: _bounded(ge=0.0, le=100.0) = 0.0  # type: ignore[valid-type]
    """Viscous friction, N m s/rad; between 0 and 100. Default 0."""
    coulomb_Nm: _bounded(ge=0.0, le=100.0) = 0.0  # type: ignore[valid-type]
    """Coulomb (dry) friction, N m; between 0 and 100. Default 0."""

    @model_validator(mode="after")
    def _some_friction(self) -> JointFrictionFault:
        if self.viscous_Nms_per_rad == 0.0 and self.coulomb_Nm == 0.0:
            raise _rules([("viscous_Nms_per_rad", "viscous_Nms_per_rad or coulomb_Nm must be > 0 "
                                                  "(a friction fault with no friction does nothing)")])
        return self


class SensorFrozenFault(_Fault):
    """``kind = "sensor-frozen"``: the source repeats its last value from before ``start_s``."""

    kind: Literal["sensor-frozen"]
    """This fault: "sensor-frozen". Required."""
    source: SensorSource
    """The sensor source (sim/sensing.py): encoders, force, imu, camera, dvl, depth or usbl. Required."""


class SensorDroppedFault(_Fault):
    """``kind = "sensor-dropped"``: the source delivers nothing (ideal sensing: held, as frozen)."""

    kind: Literal["sensor-dropped"]
    """This fault: "sensor-dropped". Required."""
    source: SensorSource
    """The sensor source (sim/sensing.py): encoders, force, imu, camera, dvl, depth or usbl. Required."""


def _offset_rules(source: str, offset: tuple[float, ...]) -> None:
    n = OFFSET_SIZE[source]
    if len(offset) != n:
        raise _rules([("offset", f"expected an array of {n} number{'s' if n > 1 else ''} for source "
                                 f"{source!r} ({OFFSET_UNIT[source]}), got {len(offset)}")])


class SensorBiasFault(_Fault):
    """``kind = "sensor-bias"``: a constant offset on the source's value."""

    kind: Literal["sensor-bias"]
    """This fault: "sensor-bias". Required."""
    source: SensorSource
    """The sensor source (sim/sensing.py): encoders, force, imu, camera, dvl, depth or usbl. Required."""
    offset: _array(None, _bounded(abs_le=1000.0), min_items=1, max_items=4)  # type: ignore[valid-type]
    """The offset, in the source's unit (module docstring): e.g. [0.5] N for force. Required."""

    @model_validator(mode="after")
    def _sized(self) -> SensorBiasFault:
        _offset_rules(self.source, self.offset)
        return self


class SensorSpikeFault(_Fault):
    """``kind = "sensor-spike"``: ``offset`` on one sample every ``period_s``."""

    kind: Literal["sensor-spike"]
    """This fault: "sensor-spike". Required."""
    source: SensorSource
    """The sensor source (sim/sensing.py): encoders, force, imu, camera, dvl, depth or usbl. Required."""
    offset: _array(None, _bounded(abs_le=1000.0), min_items=1, max_items=4)  # type: ignore[valid-type]
    """The spike, in the source's unit (module docstring): e.g. [3.0] N for force. Required."""
    period_s: _bounded(gt=0.0, le=3600.0) = 1.0  # type: ignore[valid-type]
    """Time between two spikes, s; > 0 and <= 3600. Default 1."""

    @model_validator(mode="after")
    def _sized(self) -> SensorSpikeFault:
        _offset_rules(self.source, self.offset)
        return self


class LinkDelayFault(_Fault):
    """``kind = "link-delay"``: the plant's state reaches the controller ``delay_s`` late."""

    kind: Literal["link-delay"]
    """This fault: "link-delay". Required."""
    link: Literal["plant-controller"] = "plant-controller"
    """The link: "plant-controller" (the State stream). Default "plant-controller"."""
    delay_s: _bounded(gt=0.0, le=2.0) = 0.2  # type: ignore[valid-type]
    """Extra delay, s; > 0 and <= 2. Default 0.2."""


class LinkLossFault(_Fault):
    """``kind = "link-loss"``: each state is lost with ``loss_prob`` (its command with it)."""

    kind: Literal["link-loss"]
    """This fault: "link-loss". Required."""
    link: Literal["plant-controller"] = "plant-controller"
    """The link: "plant-controller" (the State stream). Default "plant-controller"."""
    loss_prob: _bounded(gt=0.0, le=1.0) = 1.0  # type: ignore[valid-type]
    """Probability that one state is lost, -; > 0 and <= 1 (1: an outage). Default 1."""


class ControllerRestartFault(_Fault):
    """``kind = "controller-restart"``: ``uvms up`` kills the controller at ``start_s`` and starts
    it again ``duration_s`` later (> 0)."""

    kind: Literal["controller-restart"]
    """This fault: "controller-restart". Required."""

    @model_validator(mode="after")
    def _down_for_a_while(self) -> ControllerRestartFault:
        if self.duration_s <= 0.0:
            raise _rules([("duration_s", "must be > 0 for a controller restart (how long the process is down, s)")])
        return self


_CLASSES: tuple[type[_Fault], ...] = (ThrusterStuckFault, ThrusterLostFault, ThrusterEfficiencyFault, JointJammedFault,
                                      JointFrictionFault, SensorFrozenFault, SensorDroppedFault, SensorBiasFault,
                                      SensorSpikeFault, LinkDelayFault, LinkLossFault, ControllerRestartFault)
FAULT_KINDS: tuple[str, ...] = tuple(c.model_fields["kind"].annotation.__args__[0] for c in _CLASSES)
"""Every fault kind, in the order of the module docstring's table."""


class _UnknownFaultKind(BaseModel):
    """Never validates: a missing or wrong ``kind`` is reported at ``faults[i].kind``."""

    model_config = ConfigDict(strict=True, extra="ignore")
    kind: Literal[FAULT_KINDS]  # type: ignore[valid-type]


def _fault_tag(v: Any) -> str | None:
    if isinstance(v, dict):
        k = v.get("kind")
        return k if isinstance(k, str) and k in FAULT_KINDS else "unknown"
    if isinstance(v, _Fault):
        return v.kind  # type: ignore[attr-defined]
    return None


FaultConfig = Annotated[
    Union[tuple(Annotated[c, Tag(k)] for c, k in zip(_CLASSES, FAULT_KINDS))
          + (Annotated[_UnknownFaultKind, Tag("unknown")],)],  # type: ignore[misc]
    Discriminator(_fault_tag, custom_error_type="uvms_rule",
                  custom_error_message="expected a table with kind = " + ", ".join(f'"{k}"' for k in FAULT_KINDS)),
]
"""One ``[[faults]]`` table, chosen by its ``kind``."""

FaultsList = _array(None, FaultConfig, max_items=64, what="fault tables ([[faults]])")
"""The scenario's ``[[faults]]`` list (empty: no fault)."""


# --------------------------------------------------------------------------------------------
# The plan: the faults resolved against one plant
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Timed:
    kind: str
    t0_s: float
    t1_s: float

    def on(self, t_s: float) -> bool:
        return self.t0_s - _EPS_S <= t_s < self.t1_s - _EPS_S


@dataclass(frozen=True)
class _ThrusterF(_Timed):
    index: int
    value: float  #: stuck: command, N; efficiency: fraction
    name: str = ""


@dataclass(frozen=True)
class _JointF(_Timed):
    index: int  #: 0-based
    viscous_Nms_per_rad: float = 0.0
    coulomb_Nm: float = 0.0


@dataclass(frozen=True)
class _SensorF(_Timed):
    source: str
    offset: tuple[float, ...] = ()
    period_s: float = 0.0
    slot: int = 0  #: this fault's place in FaultHold


@dataclass(frozen=True)
class _LinkF(_Timed):
    delay_s: float = 0.0
    loss_prob: float = 0.0


@dataclass(frozen=True)
class FaultPlan:
    """The scenario's faults resolved against one plant (thruster names -> indices). Empty
    tuples: no fault of that family (every model below is then the identity)."""

    thrusters: tuple[_ThrusterF, ...] = ()
    joints: tuple[_JointF, ...] = ()
    sensors: tuple[_SensorF, ...] = ()
    links: tuple[_LinkF, ...] = ()
    restarts: tuple[_Timed, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.thrusters or self.joints or self.sensors or self.links or self.restarts)

    @property
    def actuators(self) -> bool:
        return bool(self.thrusters or self.joints)


NO_FAULTS = FaultPlan()


def plan_faults(faults, thruster_names: tuple[str, ...], n_joints: int = N_JOINTS) -> FaultPlan:
    """The :class:`FaultPlan` of a validated ``[[faults]]`` list for a plant whose thrusters are
    ``thruster_names``; ValueError naming the fault if one names a thruster or joint it lacks."""
    th, jo, se, li, re = [], [], [], [], []
    for i, f in enumerate(faults):
        t0, t1 = f.start_s, f.end_s
        k = f.kind
        if k.startswith("thruster-"):
            if f.thruster not in thruster_names:
                raise ValueError(f"faults[{i}].thruster: {f.thruster!r} is not a thruster of this robot "
                                 f"({', '.join(thruster_names)})")
            value = f.command_N if k == "thruster-stuck" else f.efficiency if k == "thruster-efficiency" else 0.0
            th.append(_ThrusterF(k, t0, t1, thruster_names.index(f.thruster), float(value), f.thruster))
        elif k.startswith("joint-"):
            if not 1 <= f.joint <= n_joints:
                raise ValueError(f"faults[{i}].joint: {f.joint} is not a joint of this arm (1..{n_joints})")
            if k == "joint-friction":
                jo.append(_JointF(k, t0, t1, f.joint - 1, f.viscous_Nms_per_rad, f.coulomb_Nm))
            else:
                jo.append(_JointF(k, t0, t1, f.joint - 1))
        elif k.startswith("sensor-"):
            se.append(_SensorF(k, t0, t1, f.source, tuple(getattr(f, "offset", ())),
                               float(getattr(f, "period_s", 0.0)), slot=len(se)))
        elif k.startswith("link-"):
            li.append(_LinkF(k, t0, t1, float(getattr(f, "delay_s", 0.0)), float(getattr(f, "loss_prob", 0.0))))
        else:
            re.append(_Timed(k, t0, t1))
    return FaultPlan(tuple(th), tuple(jo), tuple(se), tuple(li), tuple(re))


# --------------------------------------------------------------------------------------------
# Live faults: injected into a running plant (sim/node.py's ``faults`` queryable, the console)
# --------------------------------------------------------------------------------------------

#: The kinds a running plant takes live (a controller restart is a process fault: ``uvms up``'s).
LIVE_KINDS: tuple[str, ...] = tuple(k for k in FAULT_KINDS if k != "controller-restart")


class _LiveTable(_Section):
    fault: FaultConfig  # type: ignore[valid-type]


class LiveFaultError(ValueError):
    """A live fault refused: ``reasons`` holds one line per rule broken (``fault.key: rule``)."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("; ".join(self.reasons))


def _live_table(table, instead: str) -> None:
    """A live fault's table is a table, without ``start_s`` (it starts now)."""
    if not isinstance(table, dict):
        raise LiveFaultError([f"fault: expected a table, got {type(table).__name__}"])
    if "start_s" in table:
        raise LiveFaultError([f"fault.start_s: a live fault starts now; give {instead} instead"])


def _validated(table: dict, start_s: float):
    """The fault of ``table`` starting at ``start_s``, by a scenario's rules."""
    try:
        return _LiveTable.model_validate({"fault": {**table, "start_s": start_s}}).fault
    except ValidationError as exc:
        raise LiveFaultError(error_lines(exc, _LiveTable)) from None


def live_fault(table: dict, t_now_s: float, thruster_names: tuple[str, ...], n_joints: int = N_JOINTS):
    """The fault of ``table`` (a ``[[faults]]`` table: ``kind`` and its keys, no ``start_s``)
    starting at the plant's time ``t_now_s``, checked by the same rules as a scenario's and against
    this plant's thrusters and joints. Returns (the validated fault, its one-fault plan); raises
    :class:`LiveFaultError` naming each key and rule broken."""
    _live_table(table, "duration_s (0 = until cleared)")
    if table.get("kind") == "controller-restart":
        raise LiveFaultError(["fault.kind: \"controller-restart\" is a process fault, not the plant's: "
                              "the console sends it to the supervisor of `uvms up` (its process_faults queryable); "
                              "without one, stop the controller process and start it again yourself"])
    f = _validated(table, max(float(t_now_s), 0.0))
    try:
        plan = plan_faults([f], thruster_names, n_joints)
    except ValueError as exc:
        raise LiveFaultError([str(exc).replace("faults[0].", "fault.")]) from None
    return f, plan


def live_restart(table: dict) -> ControllerRestartFault:
    """A controller restart asked for live (``uvms up``'s ``process_faults`` queryable, uvms/nodes.py):
    ``{"kind": "controller-restart", "duration_s": D}``, starting now, checked by the rules of a
    scenario's ``[[faults]]`` table (D > 0: how long the process is down). Raises
    :class:`LiveFaultError` naming each key and rule broken."""
    _live_table(table, "duration_s (how long the controller is down, s)")
    if table.get("kind") != "controller-restart":
        raise LiveFaultError([f"fault.kind: the supervisor of `uvms up` takes \"controller-restart\" only, got "
                              f"{table.get('kind')!r}: the plant takes the others (its faults queryable)"])
    return _validated(table, 0.0)


def merge_plans(a: FaultPlan, b: FaultPlan) -> FaultPlan:
    """The faults of both plans (``b``'s sensor faults after ``a``'s in the FaultHold)."""
    n = len(a.sensors)
    return FaultPlan(a.thrusters + b.thrusters, a.joints + b.joints,
                     a.sensors + tuple(replace(f, slot=f.slot + n) for f in b.sensors),
                     a.links + b.links, a.restarts + b.restarts)


def end_plan(plan: FaultPlan, t_s: float) -> FaultPlan:
    """``plan`` with every fault still on after ``t_s`` ended at ``t_s`` (a live fault cleared)."""
    def cut(fs):
        return tuple(replace(f, t1_s=t_s) if f.t1_s > t_s else f for f in fs)
    return FaultPlan(cut(plan.thrusters), cut(plan.joints), cut(plan.sensors), cut(plan.links), cut(plan.restarts))


def fault_form(thruster_names: tuple[str, ...], n_joints: int = N_JOINTS,
               kinds: tuple[str, ...] = LIVE_KINDS) -> dict:
    """What a form needs to build a live fault of ``kinds`` (default: the plant's) for this plant,
    from the settings' own fields: kind -> {"doc", "fields": [{"name", "type", "default", "doc",
    "choices"?}]}, in table order."""
    form: dict = {}
    for cls, kind in zip(_CLASSES, FAULT_KINDS):
        if kind not in kinds:
            continue
        fields = []
        for name, fi in cls.model_fields.items():
            if name in ("kind", "start_s"):
                continue
            item: dict = {"name": name, "doc": fi.description or ""}
            if name == "thruster":
                item.update(type="choice", choices=list(thruster_names))
            elif name == "joint":
                item.update(type="choice", choices=list(range(1, n_joints + 1)))
            elif name == "source":
                item.update(type="choice", choices=list(SENSOR_SOURCES))
            elif name == "link":
                item.update(type="choice", choices=["plant-controller"])
            elif name == "offset":
                item.update(type="array", sizes=dict(OFFSET_SIZE), units=dict(OFFSET_UNIT))
            else:
                item["type"] = "number"
            if not fi.is_required():
                item["default"] = fi.default
            if kind == "controller-restart" and name == "duration_s":  # no "until cleared" for a process
                item.update(doc="How long the controller process is down, s; > 0.", default=2.0)
            fields.append(item)
        doc = (cls.__doc__ or "").strip().replace("``", "")
        if kind == "controller-restart":  # live: now, not at start_s
            doc = ("uvms up kills the controller process now (SIGKILL: a crash) and starts it again duration_s "
                   "later, disarmed; meanwhile the plant's watchdog keeps the robot safe.")
        form[kind] = {"doc": doc, "fields": fields}
    return form


# --------------------------------------------------------------------------------------------
# Actuators (called by sim/plant.py's plant_step)
# --------------------------------------------------------------------------------------------


def thrust_commands(plan: FaultPlan, t_s: float, u_cmd_N: np.ndarray, u_min_N: np.ndarray,
                    u_max_N: np.ndarray) -> np.ndarray:
    """The thrust commands the thrusters act on at ``t_s``: stuck ones at their command (clipped
    to their limits), lost ones at 0, weak ones scaled by their efficiency. A new array."""
    u = np.array(u_cmd_N, dtype=float)
    for f in plan.thrusters:
        if not f.on(t_s):
            continue
        j = f.index
        if f.kind == "thruster-stuck":
            u[j] = min(max(f.value, float(u_min_N[j])), float(u_max_N[j]))
        elif f.kind == "thruster-lost":
            u[j] = 0.0
        else:
            u[j] *= f.value
    return u


def thrust_state(plan: FaultPlan, t_s: float, u_thrust_N: np.ndarray) -> np.ndarray | None:
    """The produced thrusts with every lost thruster at zero at once (None: nothing to change)."""
    lost = [f.index for f in plan.thrusters if f.kind == "thruster-lost" and f.on(t_s)]
    if not lost:
        return None
    u = np.array(u_thrust_N, dtype=float)
    u[lost] = 0.0
    return u


def joint_torques(plan: FaultPlan, t_s: float, tau_joint_Nm: np.ndarray, qd_joints_radps: np.ndarray,
                  qdd_free_radps2: np.ndarray | None = None, minv_diag: np.ndarray | None = None,
                  dt_s: float = 0.0) -> np.ndarray:
    """The joint torques applied over a step from ``t_s``: a jammed joint's motor torque dropped
    (the lock takes it), friction added. The friction torque is at most viscous |qd| + coulomb and
    at most the torque that stops the joint within the step (time-stepping Coulomb friction: it
    never reverses a motion, and a joint whose drive is below ``coulomb`` sticks):
    tau_stop = -(qd / dt + qdd_free) / (M^-1)_jj, from the joint's acceleration without friction
    ``qdd_free_radps2`` and the diagonal of the inverse mass matrix ``minv_diag`` (None: no cap)."""
    tau = np.array(tau_joint_Nm, dtype=float)
    for f in plan.joints:
        if not f.on(t_s):
            continue
        i = f.index
        if f.kind == "joint-jammed":
            tau[i] = 0.0
            continue
        qd = float(qd_joints_radps[i])
        limit = f.viscous_Nms_per_rad * abs(qd) + f.coulomb_Nm
        if qdd_free_radps2 is not None and minv_diag is not None and dt_s > 0.0:
            stop = -(qd / dt_s + float(qdd_free_radps2[i])) / float(minv_diag[i])
            tau[i] += min(max(stop, -limit), limit)
        else:
            tau[i] -= math.copysign(limit, qd) if qd != 0.0 else 0.0
    return tau


def jammed_joints(plan: FaultPlan, t_s: float) -> tuple[int, ...]:
    """0-based indices of the joints jammed at ``t_s``."""
    return tuple(f.index for f in plan.joints if f.kind == "joint-jammed" and f.on(t_s))


def jam_joints(jammed: tuple[int, ...], x_before: np.ndarray, x_after: np.ndarray, i_qj: int, i_qjd: int) -> None:
    """Hold each jammed joint at its angle of the step's start, at rest (``x_after`` in place)."""
    for i in jammed:
        x_after[i_qj + i] = x_before[i_qj + i]
        x_after[i_qjd + i] = 0.0


# --------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultHold:
    """What the sensor faults remember: per fault (``_SensorF.slot``), the value a frozen or
    dropped source holds (the last one before the fault) and the time of the next spike."""

    last: dict = field(default_factory=dict)  #: source -> its last unfaulted value (Measurement part or sample)
    held: tuple = ()  #: per sensor fault: the value held (None until the fault starts)
    next_spike_s: tuple = ()  #: per sensor fault: when its next spike is due


def _hold0(plan: FaultPlan, hold: FaultHold | None) -> FaultHold:
    n = len(plan.sensors)
    if hold is not None and len(hold.held) == n:
        return hold
    if hold is not None and len(hold.held) < n:  # faults added live (merge_plans): the old slots kept
        k = len(hold.held)
        return FaultHold(hold.last, hold.held + (None,) * (n - k),
                         hold.next_spike_s + tuple(f.t0_s for f in plan.sensors[k:]))
    return FaultHold({}, (None,) * n, tuple(f.t0_s for f in plan.sensors))


# the parts of sim.sensors.Measurement each source stands for (the ideal sensing reads them all)
def _meas_get(m, source: str):
    if source == "encoders":
        return (m.q_joints_rad.copy(), m.qd_joints_radps.copy())
    if source == "force":
        return (m.f_meas_N, None if m.f_cells_N is None else m.f_cells_N.copy())
    if source == "imu":
        return (m.q_world_vehicle.copy(), m.nu_body[3:6].copy())
    if source == "camera":
        return (m.p_world_vehicle_m.copy(), m.q_world_vehicle.copy())
    if source == "dvl":
        return m.nu_body[0:3].copy()
    if source == "depth":
        return float(m.p_world_vehicle_m[2])
    return m.p_world_vehicle_m.copy()  # usbl


def _meas_set(m, source: str, v) -> dict:
    """The Measurement fields that restore ``v`` (one source's part)."""
    if source == "encoders":
        return {"q_joints_rad": v[0].copy(), "qd_joints_radps": v[1].copy()}
    if source == "force":
        return {"f_meas_N": v[0], "f_cells_N": None if v[1] is None else v[1].copy()}
    if source == "imu":
        nu = m.nu_body.copy()
        nu[3:6] = v[1]
        return {"q_world_vehicle": v[0].copy(), "nu_body": nu}
    if source == "camera":
        return {"p_world_vehicle_m": v[0].copy(), "q_world_vehicle": v[1].copy()}
    if source == "dvl":
        nu = m.nu_body.copy()
        nu[0:3] = v
        return {"nu_body": nu}
    if source == "depth":
        p = m.p_world_vehicle_m.copy()
        p[2] = v
        return {"p_world_vehicle_m": p}
    return {"p_world_vehicle_m": v.copy()}


def _meas_offset(m, source: str, off: tuple[float, ...]) -> dict:
    """The Measurement fields with ``off`` added to the source's quantity."""
    if source == "encoders":
        return {"q_joints_rad": m.q_joints_rad + np.asarray(off)}
    if source == "force":
        cells = None if m.f_cells_N is None else m.f_cells_N + off[0] / 4.0
        return {"f_meas_N": float(m.f_meas_N) + off[0], "f_cells_N": cells}
    if source in ("imu", "dvl"):
        nu = m.nu_body.copy()
        i = 3 if source == "imu" else 0
        nu[i:i + 3] += np.asarray(off)
        return {"nu_body": nu}
    if source == "depth":
        p = m.p_world_vehicle_m.copy()
        p[2] += off[0]
        return {"p_world_vehicle_m": p}
    return {"p_world_vehicle_m": m.p_world_vehicle_m + np.asarray(off)}  # camera, usbl


def fault_measurement(plan: FaultPlan, meas, hold: FaultHold | None):
    """The ideal sensing's ``Measurement`` (sim/sensors.py) under the sensor faults active at its
    time, and the next :class:`FaultHold`. Frozen and dropped hold the source's part of the last
    measurement before the fault; bias adds the offset; a spike adds it to the first measurement
    at or after each spike time."""
    if not plan.sensors:
        return meas, hold
    h = _hold0(plan, hold)
    t = meas.t_s
    last = dict(h.last)
    held, nxt = list(h.held), list(h.next_spike_s)
    changes: dict = {}
    active_sources = set()
    for f in plan.sensors:
        if f.on(t):
            active_sources.add(f.source)
    for src in {f.source for f in plan.sensors} - active_sources:
        last[src] = _meas_get(meas, src)  # the unfaulted value, for a freeze that starts later
    out = meas
    for f in plan.sensors:
        if not f.on(t):
            if f.kind in ("sensor-frozen", "sensor-dropped"):
                held[f.slot] = None
            continue
        if f.kind in ("sensor-frozen", "sensor-dropped"):
            if held[f.slot] is None:
                held[f.slot] = last.get(f.source, _meas_get(meas, f.source))
            changes = _meas_set(out, f.source, held[f.slot])
        elif f.kind == "sensor-bias":
            changes = _meas_offset(out, f.source, f.offset)
        else:  # spike
            if t + _EPS_S < nxt[f.slot]:
                continue
            changes = _meas_offset(out, f.source, f.offset)
            nxt[f.slot] = nxt[f.slot] + f.period_s * max(1, math.floor((t + _EPS_S - nxt[f.slot]) / f.period_s) + 1)
        out = replace(out, **changes)
    return out, FaultHold(last, tuple(held), tuple(nxt))


#: the source of each sample type (its msgspec tag: "encoders", "force", ...)
_SOURCE_OF: dict[type, str] = {t: t.__struct_config__.tag for t in SAMPLE_TYPES}


# the value fields of each bus.sensing sample, and how an offset enters them
def _sample_offset(s, source: str, off: tuple[float, ...]):
    if source == "encoders":
        return msgspec.structs.replace(s, q_joints_rad=tuple(a + b for a, b in zip(s.q_joints_rad, off)))
    if source == "force":
        cells = None if s.f_cells_N is None else tuple(c + off[0] / 4.0 for c in s.f_cells_N)
        return msgspec.structs.replace(s, f_normal_N=s.f_normal_N + off[0], f_cells_N=cells)
    if source == "imu":
        return msgspec.structs.replace(s, omega_body_radps=tuple(a + b for a, b in zip(s.omega_body_radps, off)))
    if source == "dvl":
        return msgspec.structs.replace(s, v_body_mps=tuple(a + b for a, b in zip(s.v_body_mps, off)))
    if source == "depth":
        return msgspec.structs.replace(s, z_world_m=s.z_world_m + off[0])
    return msgspec.structs.replace(s, p_world_vehicle_m=tuple(a + b for a, b in zip(s.p_world_vehicle_m, off)))


def fault_samples(plan: FaultPlan, samples: list, hold: FaultHold | None) -> tuple[list, FaultHold | None]:
    """The sensor suite's samples (sim/sensing.py, bus/sensing.py types, as they become available)
    under the sensor faults active at each sample's ``t_meas_s``, and the next hold. Frozen: the
    values of the source's last sample measured before the fault, with this sample's times;
    dropped: removed; bias: offset added; spike: offset added to the first sample measured at or
    after each spike time."""
    if not plan.sensors or not samples:
        return samples, hold
    h = _hold0(plan, hold)
    last = dict(h.last)
    held, nxt = list(h.held), list(h.next_spike_s)
    out = []
    for s in samples:
        src, t = _SOURCE_OF[type(s)], s.t_meas_s
        faults = [f for f in plan.sensors if f.source == src]
        if not faults:
            out.append(s)
            continue
        if not any(f.on(t) for f in faults):
            last[src] = s
            for f in faults:
                if f.kind in ("sensor-frozen", "sensor-dropped"):
                    held[f.slot] = None
            out.append(s)
            continue
        keep = s
        for f in faults:
            if not f.on(t):
                continue
            if f.kind == "sensor-dropped":
                keep = None
                break
            if f.kind == "sensor-frozen":
                if held[f.slot] is None:
                    held[f.slot] = last.get(src)
                if held[f.slot] is None:  # nothing measured before the fault: nothing to repeat
                    keep = None
                    break
                keep = msgspec.structs.replace(held[f.slot], t_meas_s=s.t_meas_s, t_avail_s=s.t_avail_s)
            elif f.kind == "sensor-bias":
                keep = _sample_offset(keep, src, f.offset)
            elif t + _EPS_S >= nxt[f.slot]:
                keep = _sample_offset(keep, src, f.offset)
                nxt[f.slot] = nxt[f.slot] + f.period_s * max(1, math.floor((t + _EPS_S - nxt[f.slot]) / f.period_s) + 1)
        if keep is not None:
            out.append(keep)
    return out, FaultHold(last, tuple(held), tuple(nxt))


# --------------------------------------------------------------------------------------------
# The link between the plant and the controller (the offline loop's)
# --------------------------------------------------------------------------------------------


def link_at(plan: FaultPlan, t_s: float) -> tuple[float, float]:
    """(extra delay, s; loss probability) of the plant -> controller link at ``t_s`` (the largest
    of the active faults')."""
    return link_effect(plan.links, t_s)


def link_stream(seed: int) -> np.random.Generator:
    """The random stream of the link's losses, drawn from the scenario's seed (the offline loop's
    and the plant process's: the same draws in the same order)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0x11AC,)))


def delayed(history: list, t: float, delay_s: float):
    """The newest item of ``history`` ((time, item) pairs in time order) taken at or before
    ``t - delay_s`` (the oldest if none); drops the older ones, which no later call needs (its
    cutoff is later)."""
    cutoff = t - delay_s + 1e-9
    i = len(history) - 1
    while i > 0 and history[i][0] > cutoff:
        i -= 1
    del history[:i]
    return history[0][1]


def fault_marks(plan: FaultPlan, process: bool = False) -> list[tuple[float, str]]:
    """(time, text) of every fault's start and end, in time order (the run's "fault" events).
    ``process``: said by the plant process (``uvms up`` restarts the controller), else offline."""
    marks = []
    for fam in (plan.thrusters, plan.joints, plan.sensors, plan.links, plan.restarts):
        for f in fam:
            what = fault_name(f)
            if f.kind == "controller-restart":
                marks.append((f.t0_s, f"fault {what} at t = {f.t0_s:.3f} s: " + (
                    "uvms up restarts the controller process" if process else
                    "a process fault, not simulated offline (run it with uvms up)")))
                continue
            marks.append((f.t0_s, f"fault {what} starts at t = {f.t0_s:.3f} s"
                                  + ("" if np.isfinite(f.t1_s) else " (permanent)")))
            if np.isfinite(f.t1_s):
                marks.append((f.t1_s, f"fault {what} ends at t = {f.t1_s:.3f} s"))
    return sorted(marks, key=lambda m: m[0])


def fault_name(f) -> str:
    """``thruster-lost h_fs``, ``joint-jammed 2``, ``sensor-bias force [0.5]``, ``link-delay 0.2 s``."""
    k = f.kind
    if k.startswith("thruster-"):
        return f"{k} {f.name}" + (f" at {f.value:g} N" if k == "thruster-stuck" else
                                    f" at {f.value:g} x" if k == "thruster-efficiency" else "")
    if k.startswith("joint-"):
        return f"{k} joint {f.index + 1}"
    if k.startswith("sensor-"):
        return f"{k} {f.source}" + (f" {list(f.offset)}" if f.offset else "")
    if k == "link-delay":
        return f"{k} {f.delay_s:g} s"
    if k == "link-loss":
        return f"{k} p = {f.loss_prob:g}"
    return k
