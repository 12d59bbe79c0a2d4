"""Fuzzing every bus subscriber of every process (issue 15, item 3): ``uvms bench fuzz``.

A seeded generator (:class:`Hostile`) makes, for one topic, payloads of four kinds:

* ``random``: random bytes (0 to 4 kB, some of them msgpack-looking);
* ``mutated``: a valid encoding of the topic's message with bit flips, overwritten bytes,
  truncation, extension or a spliced copy;
* ``hostile``: the message as a msgpack map with one to three fields replaced by a hostile value:
  NaN, +-inf, +-1e308, 5e-324, huge integers, wrong types, empty, wrong-length and huge arrays
  (up to 200,000 numbers), nested garbage, an old or future version ``v``, another or no kind
  tag, another or an invalid robot, an unknown field, a missing field;
* ``extreme``: a message that *decodes* (every rule of bus/messages.py holds) with hostile legal
  values: numbers up to +-1e300 and down to 1e-300, joint counts other than the robot's (0 to
  64), steps and sequence numbers up to 2**63 - 1, every mode and op. These reach the handlers.

Two levels:

* :func:`fuzz_in_process`: each subscriber's handler of each process (plant, controller,
  console, rig adapter; the node objects themselves, on a private loopback port) takes
  ``n`` payloads through the same receive path as ``BusNode.subscribe`` (codec decode with the
  topic's type, the robot check, the callback); the controller's answers go through its real law
  and publisher; every effort is checked: finite and inside the actuators' limits.
* :func:`fuzz_over_bus`: the real processes (``uvms sim``, ``uvms controller``, the console
  server) on a private rendezvous; ``n`` hostile payloads per subscribed key are published while
  the loop runs, then: every process is alive, each one's bad-message counter saw them (the
  ``bad-message`` events the node base reports), every Command the controller published is
  finite and inside the limits, and the plant kept stepping.

Counts, not speeds: the JSON it prints is what docs/bus.md's fuzzing section quotes.
"""

from __future__ import annotations

import copy
import math
import random
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import msgspec
import numpy as np

from uvms.bus.codec import BadMessage, decode, encode
from uvms.bus.keys import TOPIC_TYPES, BadKey, parse_alive_key, parse_key
from uvms.bus.messages import (
    COMMAND_MODES,
    CONTROLLER_STATES,
    MAX_ARRAY,
    OPS,
    PROTOCOL_VERSION,
    Command,
    Event,
    FaultsRequest,
    Ops,
    ParamsRequest,
    Pilot,
    Reference,
    State,
    Telemetry,
    Truth,
)
from uvms.sim.faults import FAULT_KINDS

__all__ = ["KINDS", "Hostile", "SubscriberCount", "fuzz_keys", "fuzz_in_process", "fuzz_over_bus", "bench_fuzz"]

#: The payload kinds, in the order they are drawn.
KINDS = ("random", "mutated", "hostile", "extreme")
_WEIGHTS = (0.15, 0.25, 0.35, 0.25)

_FMAX = sys.float_info.max
#: Hostile numbers: the ones a decoder must refuse and the legal ones that break naive arithmetic.
HOSTILE_NUMBERS: tuple[Any, ...] = (
    math.nan, math.inf, -math.inf, -math.nan, _FMAX, -_FMAX, 1e308, -1e308, 1e300, -1e300, 5e-324, -0.0,
    2**63 - 1, -(2**63), 2**64 - 1, -1, 0, 10**18,
)
#: Hostile values of other types.
HOSTILE_OTHERS: tuple[Any, ...] = (
    None, True, False, "", "x" * 300, "NaN", "\u0000", b"\x00\xff", [], {}, [[]], {"a": 1}, [None], ["1.0"],
)
_EXTREME = (0.0, -0.0, 1e300, -1e300, 1e-300, -1e-300, 1e150, -1e150, 1e12, -1e12, 5e-324)


def _extreme_float(rng: random.Random) -> float:
    r = rng.random()
    if r < 0.3:
        return rng.choice(_EXTREME)
    if r < 0.6:
        return rng.uniform(-1.0, 1.0) * 10.0 ** rng.uniform(-300, 300)
    return rng.gauss(0.0, 1.0)


def _unit_quaternion(rng: random.Random) -> tuple[float, float, float, float]:
    while True:
        q = [rng.gauss(0.0, 1.0) for _ in range(4)]
        n = math.sqrt(sum(x * x for x in q))
        if n > 1e-3:
            return tuple(x / n for x in q)  # type: ignore[return-value]


class Hostile:
    """Seeded hostile payloads for the topics of one robot.

    ``templates``: topic -> a valid message of that topic (the realistic one the mutations start
    from: the robot's joint count, its thrusters). ``next(topic) -> (kind, bytes)``."""

    def __init__(self, templates: dict[str, Any], seed: int = 0, robot: str = "uvms"):
        self.templates = templates
        self.rng = random.Random(seed)
        self.robot = robot
        self.n_joints = len(templates["state"].q_joints_rad) if "state" in templates else 4

    # -- the four kinds ---------------------------------------------------------------------------

    def next(self, topic: str) -> tuple[str, bytes]:
        kind = self.rng.choices(KINDS, _WEIGHTS)[0]
        return kind, getattr(self, "_" + kind)(topic)

    def payloads(self, topic: str, n: int) -> Iterator[tuple[str, bytes]]:
        for _ in range(n):
            yield self.next(topic)

    def _random(self, topic: str) -> bytes:
        rng = self.rng
        n = rng.choice((0, 1, 2, 8, 64, 512, 4096))
        data = rng.randbytes(rng.randint(0, n))
        if rng.random() < 0.5 and data:  # looks like a msgpack map
            data = bytes([0x80 | rng.randint(0, 15)]) + data
        return data

    def _mutated(self, topic: str) -> bytes:
        rng = self.rng
        data = bytearray(encode(self.templates[topic]))
        for _ in range(rng.randint(1, 3)):
            op = rng.randrange(5)
            if op == 0 and data:  # bit flips
                for _ in range(rng.randint(1, 8)):
                    i = rng.randrange(len(data))
                    data[i] ^= 1 << rng.randrange(8)
            elif op == 1 and data:  # overwritten bytes
                for _ in range(rng.randint(1, 4)):
                    data[rng.randrange(len(data))] = rng.getrandbits(8)
            elif op == 2 and data:  # truncation
                del data[rng.randrange(len(data)):]
            elif op == 3:  # extension
                data += rng.randbytes(rng.randint(1, 64))
            elif data:  # a slice copied elsewhere
                i, j = sorted(rng.randrange(len(data) + 1) for _ in range(2))
                k = rng.randrange(len(data) + 1)
                data[k:k] = data[i:j]
        return bytes(data)

    def _hostile(self, topic: str) -> bytes:
        rng = self.rng
        raw = msgspec.to_builtins(self.templates[topic])
        for _ in range(rng.randint(1, 3)):
            self._spoil(raw)
        try:
            return msgspec.msgpack.encode(raw)
        except (OverflowError, TypeError, RecursionError):
            return msgspec.msgpack.encode({"msg": raw.get("msg"), "v": None})

    def _spoil(self, raw: dict) -> None:
        rng = self.rng
        r = rng.random()
        if r < 0.08:  # the version: old, future, wrong type, missing (the default 1 is then valid)
            choice = rng.choice((0, 2, -1, 255, 2**64 - 1, "1", 1.5, None, True, "missing"))
            if choice == "missing":
                raw.pop("v", None)
            else:
                raw["v"] = choice
        elif r < 0.14:  # the kind tag
            choice = rng.choice(tuple(t.__struct_config__.tag for t in TOPIC_TYPES.values())
                                + ("state2", "", None, 1, "STATE", "missing"))
            if choice == "missing":
                raw.pop("msg", None)
            else:
                raw["msg"] = choice
        elif r < 0.2:  # the robot: another one (counted as not ours), an invalid one
            raw["robot"] = rng.choice(("other", "UVMS", "a/b", "", "x" * 65, "uvms*", "@v1", None, 7))
        elif r < 0.25:
            raw[rng.choice(("extra", "tau2", "V", ""))] = rng.choice(HOSTILE_NUMBERS)
        elif r < 0.3:
            names = [k for k in raw if k not in ("msg",)]
            if names:
                raw.pop(rng.choice(names))
        else:  # a field's value
            path, parent, key = self._leaf(raw)
            value = parent[key]
            if isinstance(value, list) and rng.random() < 0.6:
                parent[key] = self._bad_array(value)
            elif rng.random() < 0.7:
                parent[key] = rng.choice(HOSTILE_NUMBERS)
            else:  # a fresh copy: a shared one could end up inside itself
                parent[key] = copy.deepcopy(rng.choice(HOSTILE_OTHERS))

    def _leaf(self, raw: Any) -> tuple[str, Any, Any]:
        """A random (path, container, key) inside the message, nested maps and lists included."""
        rng = self.rng
        parent, key, path = raw, rng.choice([k for k in raw if k != "msg"] or ["msg"]), ""
        while True:
            value = parent[key]
            path += f".{key}"
            if isinstance(value, dict) and value and rng.random() < 0.7:
                parent, key = value, rng.choice(list(value))
            elif isinstance(value, list) and value and rng.random() < 0.3:
                parent, key = value, rng.randrange(len(value))
            else:
                return path, parent, key

    def _bad_array(self, value: list) -> Any:
        rng = self.rng
        n = len(value)
        r = rng.random()
        if r < 0.25:  # wrong length
            m = rng.choice((0, 1, max(0, n - 1), n + 1, MAX_ARRAY + 1, MAX_ARRAY + 7, 1000))
            return [rng.gauss(0.0, 1.0) for _ in range(m)]
        if r < 0.35:  # huge
            return [0.0] * rng.choice((10_000, 200_000))
        if r < 0.75 and n:  # one element hostile
            out = list(value)
            out[rng.randrange(n)] = copy.deepcopy(rng.choice(HOSTILE_NUMBERS + HOSTILE_OTHERS))
            return out
        if r < 0.9:  # every element hostile
            return [rng.choice(HOSTILE_NUMBERS) for _ in range(n)]
        return rng.choice(({}, "[]", None, [[0.0] for _ in range(n)], [True] * n))

    def _extreme(self, topic: str) -> bytes:
        """A message that decodes, with hostile legal values."""
        for _ in range(20):
            try:
                msg = self._extreme_message(topic)
            except (ValueError, TypeError):
                continue
            return encode(msg)
        return encode(self.templates[topic])

    def _extreme_message(self, topic: str) -> Any:
        rng = self.rng
        t = self.templates[topic]
        f = lambda: _extreme_float(rng)  # noqa: E731
        big = lambda: rng.choice((0, 1, 2**31, 2**63 - 1, rng.randrange(2**63)))  # noqa: E731
        n = self.n_joints if rng.random() < 0.5 else rng.randint(0, MAX_ARRAY)

        def some(k: int) -> tuple[float, ...]:
            if rng.random() < 0.3:  # one extreme element among the template's
                base = [rng.gauss(0.0, 1.0) for _ in range(k)]
                if k:
                    base[rng.randrange(k)] = f()
                return tuple(base)
            return tuple(f() for _ in range(k))

        hdr = dict(robot=self.robot, t_s=f(), seq=big())
        if isinstance(t, State):
            return State(**hdr, step=big(), p_world_vehicle_m=some(3), q_world_vehicle=_unit_quaternion(rng),
                         nu_body=some(6), q_joints_rad=some(n), qd_joints_radps=some(n), f_meas_N=f(),
                         f_cells_N=rng.choice((None, some(4))))
        if isinstance(t, Command):
            return Command(**hdr, tau=some(6 + n), state_seq=big(), step=big(),
                           mode=rng.choice(COMMAND_MODES),
                           armed=rng.random() < 0.8)
        if isinstance(t, Telemetry):
            k = rng.randint(1, MAX_ARRAY)
            breach = rng.random() < 0.3
            return Telemetry(**hdr, e=some(6), rho=some(6), lo=some(6), hi=some(6), xi=some(6), e_zeta=some(k),
                             rho_zeta=some(k), f_filt_N=f(), breach=breach,
                             breach_channel=rng.choice(("f", "zeta_9", "x" * 256)) if breach else None,
                             breach_t_s=f() if breach else rng.choice((None, f())),
                             breach_value=f() if breach else rng.choice((None, f())),
                             controller_state=rng.choice(CONTROLLER_STATES),
                             loop_rate_hz=abs(f()), sample=big())
        if isinstance(t, Truth):
            return Truth(**hdr, f_true_N=f(), p_world_tool_m=some(3), e_true=some(6),
                         u_thrust_N=some(rng.randint(0, MAX_ARRAY)), current_world_mps=some(3), sample=big())
        if isinstance(t, Reference):
            return self._extreme_reference(hdr)
        if isinstance(t, Ops):
            return Ops(**hdr, op=rng.choice(OPS),
                       by=rng.choice(("", "fuzz", "x" * 256, "\u202e")), lease=rng.choice(("", "L", "x" * 256)))
        if isinstance(t, Pilot):
            holder = rng.choice(("", "alice", "x" * 256))
            return Pilot(**hdr, holder=holder, lease="" if not holder else rng.choice(("L", "x" * 256)),
                         ttl_s=abs(f()))
        if isinstance(t, Event):
            return Event(**hdr, kind=rng.choice(("breach", "x" * 256, "")), severity=rng.choice(("info", "warning", "alarm")),
                         text="\u202e" * rng.randint(0, 4096), source=rng.choice(("plant", "")))
        if isinstance(t, ParamsRequest):
            return self._extreme_params(hdr)
        if isinstance(t, FaultsRequest):
            return self._extreme_fault(hdr)
        raise TypeError(type(t).__name__)

    def _extreme_reference(self, hdr: dict) -> Reference:
        rng = self.rng
        f = lambda: _extreme_float(rng)  # noqa: E731
        pos = lambda: abs(f()) or 1e-300  # noqa: E731
        value = pos()
        force = {"type": rng.choice(("constant", "sine", "step")), "value_N": value,
                 "amplitude_N": rng.uniform(-0.999, 0.999) * value, "frequency_radps": abs(f()),
                 "step_N": rng.uniform(-0.999, 1e3) * value, "at_s": abs(f())}
        kind = rng.choice(("sine", "line", "waypoints", "circle"))
        if kind == "sine":
            path = {"type": kind, "amplitude_m": [f(), f()], "frequency_radps": [abs(f()), abs(f())]}
        elif kind == "line":
            path = {"type": kind, "start_m": [f(), f()], "end_m": [f(), f()], "period_s": pos()}
        elif kind == "waypoints":
            path = {"type": kind, "points_m": [[f(), f()] for _ in range(rng.choice((2, 3, 50, 1024)))],
                    "speed_mps": pos()}
        else:
            path = {"type": kind, "center_m": [f(), f()], "radius_m": pos(), "period_s": pos(), "phase_rad": f(),
                    "clockwise": rng.random() < 0.5, "ramp_s": abs(f())}
        rpy = [rng.uniform(-1.5707, 1.5707) for _ in range(3)]
        return msgspec.convert({**hdr, "force": force, "path": path, "orientation": {"rpy_rad": rpy},
                                "start_t_s": f()}, Reference)

    def _extreme_params(self, hdr: dict) -> ParamsRequest:
        rng = self.rng
        keys = list(msgspec.to_builtins(self.templates.get("params_keys", ["performance.force.rho_inf"])))
        op = rng.choice(("get", "set", "set", "set"))
        changes = {}
        if op == "set":
            for _ in range(rng.randint(1, 4)):
                k = rng.choice(keys) if rng.random() < 0.8 else rng.choice(("a", "controller.x", "performance"))
                changes[k] = rng.choice((_extreme_float(rng), [_extreme_float(rng) for _ in range(rng.randint(0, 12))],
                                         "auto", "", "x" * 256))
        return ParamsRequest(**hdr, op=op, changes=changes, by="fuzz")


    def _extreme_fault(self, hdr: dict) -> FaultsRequest:
        """A live fault with legal but hostile values: every kind, any thruster / joint / source
        name, extreme numbers and array lengths, unknown keys (the plant's queryable checks them)."""
        rng = self.rng
        op = rng.choice(("inject", "inject", "inject", "clear", "list"))
        if op != "inject":
            return FaultsRequest(**hdr, op=op, by="fuzz")
        f = lambda: _extreme_float(rng)  # noqa: E731
        fault: dict = {"kind": rng.choice(FAULT_KINDS + ("", "x" * 256, "thruster"))}
        for _ in range(rng.randint(0, 5)):
            k = rng.choice(("thruster", "joint", "source", "command_N", "efficiency", "viscous_Nms_per_rad",
                            "coulomb_Nm", "offset", "period_s", "delay_s", "loss_prob", "duration_s", "start_s",
                            "link", "x"))
            fault[k] = rng.choice((f(), rng.randint(-2**62, 2**62), [f() for _ in range(rng.choice((0, 1, 3, 4, 64)))],
                                   rng.choice(("h_fs", "lateral", "force", "encoders", "plant-controller", "", "x" * 256))))
        return FaultsRequest(**hdr, op="inject", fault=fault, by=rng.choice(("", "fuzz", "x" * 256)))


# ----------------------------------------------------------------------------------------------
# counting


@dataclass
class SubscriberCount:
    """What one subscriber did with its fuzzed payloads."""

    process: str
    topic: str
    messages: int = 0        #: payloads delivered
    rejected: int = 0        #: refused at decode (BadMessage) or as another robot's: counted as bad
    handled: int = 0         #: decoded and given to the handler
    handler_errors: int = 0  #: exceptions out of the handler (the node base would count them)
    by_kind: dict = field(default_factory=dict)  #: kind -> [delivered, rejected]
    errors: list = field(default_factory=list)   #: the first handler errors, as text

    def as_dict(self) -> dict[str, Any]:
        return {"process": self.process, "topic": self.topic, "messages": self.messages, "rejected": self.rejected,
                "handled": self.handled, "handler_errors": self.handler_errors, "by_kind": self.by_kind,
                "errors": self.errors[:5]}


def deliver(data: bytes, topic: str, robot: str, callback: Callable[[Any], None], count: SubscriberCount,
            kind: str = "?", expected: type | None = None) -> Any:
    """One payload through the receive path of ``BusNode.subscribe`` (bus/session.py): decode with
    the topic's type, refuse another robot's, hand the message to ``callback``. Returns the message
    handled (None when refused); a handler exception is counted, never raised."""
    count.messages += 1
    seen = count.by_kind.setdefault(kind, [0, 0])
    seen[0] += 1
    try:
        msg = decode(data, expected or TOPIC_TYPES[topic])
        if msg.robot != robot:
            raise BadMessage(f"robot: message is for robot {msg.robot!r}, this node serves {robot!r}")
    except BadMessage:
        count.rejected += 1
        seen[1] += 1
        return None
    try:
        callback(msg)
    except BadMessage:  # the receiver's own rule refused it (BusNode counts it as bad)
        count.rejected += 1
        seen[1] += 1
        return None
    except Exception as e:  # noqa: BLE001 - counted: the test asserts there is none
        count.handler_errors += 1
        if len(count.errors) < 5:
            count.errors.append(f"{type(e).__name__}: {e}")
    count.handled += 1
    return msg


def fuzz_keys(n: int, seed: int = 0) -> dict[str, int]:
    """``n`` random and mutated key expressions through ``parse_key`` / ``parse_alive_key`` (the
    liveliness subscribers' only input): each must parse or raise ``BadKey``, nothing else."""
    rng = random.Random(seed)
    chunks = ("uvms", "@v1", "@v2", "uvms", "*", "**", "", "alive", "state", "plant", "x" * 70, "UV", "a b", "$", "🙂")
    good = ("uvms/@v1/uvms/state", "uvms/@v1/uvms/alive/plant")
    parsed = refused = other = 0
    for _ in range(n):
        if rng.random() < 0.5:
            k = "/".join(rng.choice(chunks) for _ in range(rng.randint(0, 7)))
        else:
            k = list(rng.choice(good))
            for _ in range(rng.randint(1, 3)):
                k[rng.randrange(len(k))] = chr(rng.randrange(32, 0x2FF))
            k = "".join(k)
        for fn in (parse_key, parse_alive_key):
            try:
                fn(k, "uvms")
                parsed += 1
            except BadKey:
                refused += 1
            except Exception:  # noqa: BLE001
                other += 1
    return {"keys": n, "parsed": parsed, "refused": refused, "other_exceptions": other}


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    """A byte-level mutation of ``data`` (the raw rig payloads: CDR): flips, overwrites,
    truncation, extension or random bytes."""
    out = bytearray(data)
    op = rng.randrange(5)
    if op == 0 and out:
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(out))
            out[i] ^= 1 << rng.randrange(8)
    elif op == 1 and out:
        for _ in range(rng.randint(1, 4)):
            out[rng.randrange(len(out))] = rng.getrandbits(8)
    elif op == 2:
        del out[rng.randrange(len(out) + 1):]
    elif op == 3:
        out += rng.randbytes(rng.randint(1, 256))
    else:
        out = bytearray(rng.randbytes(rng.randint(0, 512)))
    return bytes(out)


# ----------------------------------------------------------------------------------------------
# level (a): every subscriber's handler, in process


def _finite(x: Any) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


def _templates(scenario, robot: str) -> dict[str, Any]:
    """One realistic, valid message per topic for ``scenario``'s robot (the mutations' start)."""
    from uvms.bus.messages import tup
    from uvms.compose import plant_from_scenario
    from uvms.controller.params import flatten
    from uvms.sim.plant import true_signals

    setup = plant_from_scenario(scenario, np.random.default_rng(0))
    tr = true_signals(setup.model, setup.state0)
    n, n_thr = setup.model.n_joints, len(setup.state0.x[setup.model.layout.thr])
    ref = {"force": scenario.reference.force.model_dump(mode="json"),
           "path": scenario.reference.path.model_dump(mode="json"),
           "orientation": scenario.reference.orientation.model_dump(mode="json")}
    reference = msgspec.convert({"robot": robot, "t_s": 0.0, **ref}, Reference)
    return {
        "state": State(robot=robot, t_s=0.0, step=0, p_world_vehicle_m=tup(tr.p_world_vehicle_m),
                       q_world_vehicle=tup(tr.q_world_vehicle), nu_body=tup(tr.nu_body),
                       q_joints_rad=tup(tr.q_joints_rad), qd_joints_radps=tup(tr.qd_joints_radps),
                       f_meas_N=float(tr.f_contact_N)),
        "command": Command(robot=robot, t_s=0.0, tau=(0.5,) * (6 + n), state_seq=0, step=0, mode="tracking",
                           armed=True),
        "telemetry": Telemetry(robot=robot, t_s=0.0, e=(0.01,) * 6, rho=(1.0,) * 6, lo=(-1.0,) * 6, hi=(1.0,) * 6,
                               xi=(0.01,) * 6, e_zeta=(0.0,) * (4 + n), rho_zeta=(1.0,) * (4 + n), f_filt_N=3.9,
                               breach=False, controller_state="armed", loop_rate_hz=1000.0),
        "truth": Truth(robot=robot, t_s=0.0, f_true_N=4.0, p_world_tool_m=(0.5, 0.0, 0.0), e_true=(0.0,) * 6,
                       u_thrust_N=(0.0,) * n_thr, current_world_mps=(0.0,) * 3),
        "reference": reference,
        "active_reference": reference,
        "ops": Ops(robot=robot, t_s=0.0, op="arm", by="fuzz"),
        "pilot": Pilot(robot=robot, t_s=0.0, holder="alice", lease="L1", ttl_s=1.0),
        "events": Event(robot=robot, t_s=0.0, kind="breach", severity="alarm", text="breach on f", source="controller"),
        "params": ParamsRequest(robot=robot, t_s=0.0, op="set", changes={"performance.force.rho_inf": 0.1}),
        "faults": FaultsRequest(robot=robot, t_s=0.0, op="inject",
                                fault={"kind": "thruster-efficiency", "thruster": setup.model.params.thrusters.names[0],
                                       "efficiency": 0.5, "duration_s": 0.5}),
        "process_faults": FaultsRequest(robot=robot, t_s=0.0, op="inject",
                                        fault={"kind": "controller-restart", "duration_s": 2.0}),
        "params_keys": sorted(flatten(scenario.controller_settings())),
    }


def _limits(scenario) -> np.ndarray:
    """The limits of Command.tau's 6 + n_j entries (N, N m): the console's (uvms/nodes.py)."""
    from uvms.nodes import console_description

    return np.asarray(console_description(scenario)["tau_max"], dtype=float)


class EffortCheck:
    """Every effort seen: finite, and inside ``limits`` (with a relative margin for rounding)."""

    def __init__(self, limits: np.ndarray | None):
        self.limits = limits
        self.efforts = 0
        self.nonfinite = 0
        self.over_limit = 0
        self.worst_ratio = 0.0
        self.nonzero = 0

    def __call__(self, tau: Any) -> None:
        a = np.asarray(tau, dtype=float)
        self.efforts += 1
        if not _finite(a):
            self.nonfinite += 1
            return
        if np.any(a != 0.0):
            self.nonzero += 1
        if self.limits is not None and a.shape == self.limits.shape:
            with np.errstate(divide="ignore", invalid="ignore"):  # a limit of 0: an uncontrolled DoF
                r = np.where(self.limits > 0, np.abs(a) / np.where(self.limits > 0, self.limits, 1.0),
                             np.where(a != 0.0, np.inf, 0.0))
            ratio = float(np.max(r))
            self.worst_ratio = max(self.worst_ratio, ratio)
            if ratio > 1.0 + 1e-9:
                self.over_limit += 1
        elif self.limits is not None:
            self.over_limit += 1  # a wrong length is not an effort the actuators take

    def as_dict(self) -> dict[str, Any]:
        return {"efforts": self.efforts, "nonzero": self.nonzero, "nonfinite": self.nonfinite,
                "over_limit": self.over_limit, "worst_abs_over_limit": round(self.worst_ratio, 6)}


def _wait(pred: Callable[[], bool], timeout_s: float) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _alone(port_fn: Callable[[], int]) -> tuple[Any, Any]:
    """A private rendezvous (BusConfig listening on a free port) and a peer config connecting to it."""
    from uvms.bus.session import BusConfig

    port = port_fn()
    return BusConfig.local(port), BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",))


def _fuzz_plant(scenario, n: int, seed: int, templates: dict) -> dict[str, Any]:
    """The plant's subscribers (sim/node.py: command, ops, active_reference and the faults
    queryable), each payload followed by one sample of its loop (the live faults taken, sensors,
    State and Truth published, the effort chosen, one plant step), as ``PlantNode.run`` does in
    real time."""
    from uvms.bus.session import free_port
    from uvms.nodes import plant_node
    from uvms.sim.plant import plant_step, true_signals
    from uvms.sim.sensors import measure

    cfg, _ = _alone(free_port)
    node = plant_node(scenario, cfg, lockstep=False)
    s = node.setup
    thrust_max = np.asarray(s.model.params.thrusters.thrust_max_N, dtype=float)
    robot = node.node.robot
    out: dict[str, Any] = {"process": "plant", "subscribers": [], "steps": 0, "nonfinite_states": 0,
                           "thrust_over_limit": 0, "loop_errors": [], "pauses": 0}
    gen = Hostile(templates, seed=seed, robot=robot)
    try:
        def on_faults(req: FaultsRequest) -> None:
            reply = node._on_faults(req)  # the queryable's handler; its reply must encode
            encode(reply)
            out["faults_accepted"] += bool(reply.accepted and req.op == "inject")

        out["faults_accepted"] = 0
        for topic, handler in (("command", node._on_command), ("ops", node._on_ops),
                               ("active_reference", node.true_errors.use), ("faults", on_faults)):
            count = SubscriberCount("plant", topic)
            st, sst, k = s.state0, s.sensor_state0, 1
            for kind, data in gen.payloads(topic, n):
                deliver(data, topic, robot, handler, count, kind)
                if node._paused:  # a valid "pause": the loop would wait for "resume"; go on
                    out["pauses"] += 1
                    node._paused = False
                node._t = st.t_s
                if node._new_plan is not None:  # as the loop: the live faults from this sample on
                    node._take_faults()
                    s = node.setup
                try:
                    true = true_signals(s.model, st)
                    meas, sst = measure(true, s.sensor_kind, s.noise, s.loadcells, sst, node.period, node.rng)
                    node._publish(k, st, meas, true)
                    tau = node._command_for(k, st)
                    st = plant_step(s.model, st, tau, s.step, s.current, node.rng)
                except Exception as e:  # noqa: BLE001 - would end the plant's loop: counted
                    if len(out["loop_errors"]) < 5:
                        out["loop_errors"].append(f"{topic}: {type(e).__name__}: {e}")
                    out.setdefault("loop_error_count", 0)
                    out["loop_error_count"] += 1
                    continue
                k += 1
                out["steps"] += 1
                if not _finite(st.x):
                    out["nonfinite_states"] += 1
                    st, sst = s.state0, s.sensor_state0
                if np.any(np.abs(st.u_thr_cmd_N) > thrust_max * (1 + 1e-9)):
                    out["thrust_over_limit"] += 1
            out["subscribers"].append(count.as_dict())
    finally:
        node.close()
    return out


class _CheckedPublisher:
    """A command publisher that checks each effort as it is put (the rest is the wrapped one's)."""

    def __init__(self, pub: Any, check: EffortCheck):
        self._pub, self._check = pub, check

    def put(self, msg: Any) -> None:
        self._check(msg.tau)
        self._pub.put(msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


def _fuzz_controller(scenario, n: int, seed: int, templates: dict) -> dict[str, Any]:
    """The controller's subscribers (controller/node.py: state, ops, pilot, reference and the params
    queryable), each payload followed by one plausible State answered by the law: every Command
    it publishes is checked as it is put on the bus (a second node also counts what arrives: the
    first few may go before its subscription has reached the publisher, so that count is a
    figure, not the check)."""
    from uvms.bus.session import BusNode, free_port
    from uvms.nodes import controller_node

    cfg, peer = _alone(free_port)
    node = controller_node(scenario, cfg, arm=True)
    robot = node.node.robot
    col = BusNode(dataclasses_replace(peer, robot=robot))
    check = EffortCheck(_limits(scenario))
    got = {"command": 0}
    col.subscribe("command", lambda m: got.__setitem__("command", got["command"] + 1))
    node.pub_cmd = _CheckedPublisher(node.pub_cmd, check)
    out: dict[str, Any] = {"process": "controller", "subscribers": [], "step_failures": 0, "step_errors": []}
    gen = Hostile(templates, seed=seed, robot=robot)
    base = templates["state"]
    t = [0.0, 0]

    def answer_inbox() -> None:
        while True:
            try:
                m = node._inbox.get_nowait()
            except Exception:  # noqa: BLE001 - queue.Empty
                return
            try:
                node._answer(m)
            except Exception as e:  # noqa: BLE001 - the worker says it and goes on: counted
                out["step_failures"] += 1
                if len(out["step_errors"]) < 5:
                    out["step_errors"].append(f"{type(e).__name__}: {e}")

    def plausible() -> None:
        t[0] += 1e-3
        t[1] += 1
        node._on_state(msgspec.structs.replace(base, t_s=t[0], seq=t[1], step=t[1]))
        answer_inbox()

    def on_params(req: ParamsRequest) -> None:
        reply = node._on_params(req)  # the queryable's handler; its reply must encode
        encode(reply)

    try:
        node.warm_up()
        assert col.wait_for_peers(1, 10.0)
        for topic, handler in (("state", node._on_state), ("ops", node._on_ops), ("pilot", node._on_pilot),
                               ("reference", node._on_reference), ("params", on_params)):
            count = SubscriberCount("controller", topic)
            for i, (kind, data) in enumerate(gen.payloads(topic, n)):
                deliver(data, topic, robot, handler, count, kind)
                answer_inbox()
                plausible()
                if i % 100 == 99:  # back to armed now and then, so that the law's effort is sent
                    for op in ("reset", "arm"):
                        node._on_ops(Ops(robot=robot, t_s=t[0], op=op, by="fuzz"))
            out["subscribers"].append(count.as_dict())
        out["commands_published"] = node.stats.commands
        _wait(lambda: got["command"] >= node.stats.commands, 10.0)
        out["commands_received_on_bus"] = got["command"]
        out["efforts"] = check.as_dict()
    finally:
        node.close()
        col.close()
    return out


def dataclasses_replace(obj: Any, **kw: Any) -> Any:
    import dataclasses

    return dataclasses.replace(obj, **kw)


def _fuzz_console(scenario, n: int, seed: int, templates: dict) -> dict[str, Any]:
    """The console's subscribers (server/node.py: telemetry, truth, state, command, events): each
    joined Sample goes to a sink that encodes it as the websocket's frame (bus/frames.py)."""
    from uvms.bus.frames import Sample
    from uvms.bus.session import free_port
    from uvms.nodes import console_description
    from uvms.server.description import load_description
    from uvms.server.node import ConsoleBus

    cfg, _ = _alone(free_port)
    c = ConsoleBus(cfg, load_description(console_description(scenario)))
    robot = c.robot
    out: dict[str, Any] = {"process": "console", "subscribers": [], "samples": 0, "nonfinite_samples": 0,
                           "sink_errors": 0}
    gen = Hostile(templates, seed=seed, robot=robot)

    def sink(sample: Sample) -> None:
        out["samples"] += 1
        values = [v for name in Sample.__struct_fields__ for v in np.ravel(np.asarray(
            getattr(sample, name) if isinstance(getattr(sample, name), (int, float, tuple)) and
            not isinstance(getattr(sample, name), bool) else 0.0, dtype=float))]
        if not _finite(values):
            out["nonfinite_samples"] += 1
        try:
            msgspec.json.encode(sample)
        except Exception:  # noqa: BLE001
            out["sink_errors"] += 1

    c.add_sample_sink(sink)
    try:
        for topic, handler in (("telemetry", c._on_telemetry), ("truth", c._on_truth), ("state", c._on_state),
                               ("command", c._on_command), ("events", c._on_event)):
            count = SubscriberCount("console", topic)
            for kind, data in gen.payloads(topic, n):
                deliver(data, topic, robot, handler, count, kind)
                if topic != "telemetry":  # a plausible telemetry joins what the topic left
                    c._on_telemetry(templates["telemetry"])
            out["subscribers"].append(count.as_dict())
        try:
            c.status()
        except AttributeError:
            pass
    finally:
        c.close()
    return out


def _fuzz_rig(n: int, seed: int, templates: dict) -> dict[str, Any]:
    """The rig adapter's subscribers (rig/node.py): our ``command`` (each one converted and sent to
    the rig's command keys, collected there by a raw subscriber and checked finite) and the rig's
    raw CDR inputs (odometry, joint states, load cells), fuzzed at byte level."""
    import time
    from pathlib import Path

    import zenoh

    from uvms.bus.session import BusNode, free_port
    from uvms.rig.config import load_rig_config
    from uvms.rig.node import RigNode

    cfg_path = Path(__file__).resolve().parent.parent / "docs" / "rig.tank-standin.toml"
    rcfg = load_rig_config(cfg_path)
    bus, peer = _alone(free_port)
    node = RigNode(rcfg, dataclasses_replace(bus, robot=rcfg.robot))
    robot = node.node.robot
    col = BusNode(dataclasses_replace(peer, robot=robot))
    sent = {"payloads": 0, "nonfinite": 0, "undecodable": 0}

    def on_raw(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = node.codec.decode(key, sample.payload.to_bytes())
        except Exception:  # noqa: BLE001
            sent["undecodable"] += 1
            return
        sent["payloads"] += 1
        vals = [msg.force.x, msg.force.y, msg.force.z, msg.torque.x, msg.torque.y, msg.torque.z] \
            if hasattr(msg, "force") else list(np.asarray(msg.data, dtype=float))
        if not _finite(vals):
            sent["nonfinite"] += 1

    raws = [col.session.declare_subscriber(k, zenoh.handlers.Callback(on_raw, indirect=False))
            for k in node.codec.outputs]
    out: dict[str, Any] = {"process": "rig", "subscribers": []}
    tmpl = dict(templates)
    n_j = rcfg.n_joints
    tmpl["command"] = msgspec.structs.replace(templates["command"], robot=robot, tau=(0.5,) * (6 + n_j))
    tmpl["state"] = msgspec.structs.replace(templates["state"], robot=robot)
    gen = Hostile(tmpl, seed=seed, robot=robot)
    rng = random.Random(seed)
    try:
        assert col.wait_for_peers(1, 10.0)
        count = SubscriberCount("rig", "command")
        for kind, data in gen.payloads("command", n):
            deliver(data, "command", robot, lambda m: node._apply_command(m, time.perf_counter()), count, kind)
        out["subscribers"].append(count.as_dict())
        # the rig's own inputs: valid CDR of each, mutated
        samples = {}
        for key, route in node.codec.inputs.items():
            if route.role == "odometry":
                from uvms.rig.frames import vehicle_to_odometry
                samples[key] = node.codec.encode(vehicle_to_odometry(np.zeros(3), np.array([1.0, 0, 0, 0]),
                                                                     np.zeros(6), rcfg, stamp_s=1.0))
            elif route.role == "joint_states":
                from uvms.rig.frames import arrays_to_joint_state
                samples[key] = node.codec.encode(arrays_to_joint_state(np.zeros(n_j), np.zeros(n_j), rcfg))
            elif route.role.startswith("loadcell_"):
                from uvms.rig.frames import force_to_loadcells
                samples[key] = node.codec.encode(force_to_loadcells(1.0, rcfg)[0])
        for key, route in node.codec.inputs.items():
            if key not in samples:
                continue
            count = SubscriberCount("rig", route.topic)
            before = node.stats.bad[route.topic]
            for _ in range(n):
                count.messages += 1
                try:
                    node._on_rig(route, mutate_bytes(samples[key], rng), time.perf_counter())
                except Exception as e:  # noqa: BLE001
                    count.handler_errors += 1
                    if len(count.errors) < 5:
                        count.errors.append(f"{type(e).__name__}: {e}")
            count.rejected = node.stats.bad[route.topic] - before
            count.handled = count.messages - count.rejected
            out["subscribers"].append(count.as_dict())
        _wait(lambda: sent["payloads"] + sent["undecodable"] >= 2 * node.stats.rig_commands, 5.0)
        out["rig_commands"] = node.stats.rig_commands
        out["rig_payloads"] = sent
    finally:
        for r in raws:
            r.undeclare()
        node.close()
        col.close()
    return out


def _fuzz_supervisor(n: int, seed: int, templates: dict) -> dict[str, Any]:
    """``uvms up``'s supervisor (uvms/nodes.py ``up``): its telemetry, truth and events subscribers
    (the status line and the event lines it prints) and its ``process_faults`` queryable
    (``RestartDesk``, the live controller restart). After each payload the desk is served as the
    loop serves it: a restart asked for is taken and the controller counted back at once."""
    import io

    from uvms.nodes import RestartDesk, print_event, status_line

    robot = "uvms"
    last: dict[str, Any] = {"tel": None, "truth": None}
    desk = RestartDesk(robot, lambda: last["truth"].t_s if last["truth"] is not None else 0.0)
    sink = io.StringIO()
    out: dict[str, Any] = {"process": "supervisor", "subscribers": [], "restarts_accepted": 0}
    gen = Hostile(templates, seed=seed, robot=robot)

    def on_telemetry(m: Telemetry) -> None:
        last["tel"] = m
        sink.write(status_line(m, last["truth"]))

    def on_truth(m: Truth) -> None:
        last["truth"] = m
        if last["tel"] is not None:
            sink.write(status_line(last["tel"], m))

    def on_process_faults(req: FaultsRequest) -> None:
        encode(desk.on_query(req))  # the queryable's reply must encode
        if desk.take() is not None:
            out["restarts_accepted"] += 1
            with desk.lock:
                desk.down = False

    for topic, handler in (("telemetry", on_telemetry), ("truth", on_truth),
                           ("events", lambda m: print_event(m, sink)), ("process_faults", on_process_faults)):
        count = SubscriberCount("supervisor", topic)
        for kind, data in gen.payloads(topic, n):
            deliver(data, topic, robot, handler, count, kind)
            sink.seek(0)
            sink.truncate()
        out["subscribers"].append(count.as_dict())
    return out


def fuzz_in_process(n: int = 10_000, seed: int = 0, scenario_name: str = "tank",
                    processes: tuple[str, ...] = ("plant", "controller", "console", "rig", "supervisor")
                    ) -> dict[str, Any]:
    """Level (a): ``n`` payloads to every subscriber of every process, in process (module
    docstring); the counts per subscriber, the efforts checked, and ``crashes``: handler and loop
    exceptions, which must be 0."""
    import warnings

    from uvms.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    templates = _templates(scenario, "uvms")
    out: dict[str, Any] = {"scenario": scenario_name, "seed": seed, "messages_per_subscriber": n,
                           "keys": fuzz_keys(n, seed)}
    runs = {"plant": lambda: _fuzz_plant(scenario, n, seed, templates),
            "controller": lambda: _fuzz_controller(scenario, n, seed + 1, templates),
            "console": lambda: _fuzz_console(scenario, n, seed + 2, templates),
            "rig": lambda: _fuzz_rig(n, seed + 3, templates),
            "supervisor": lambda: _fuzz_supervisor(n, seed + 4, templates)}
    with warnings.catch_warnings():  # numpy's overflow warnings of the hostile values: counted below instead
        warnings.simplefilter("ignore", RuntimeWarning)
        for name in processes:
            out[name] = runs[name]()
    subs = [s for name in processes for s in out[name]["subscribers"]]
    out["subscribers"] = len(subs)
    out["messages"] = sum(s["messages"] for s in subs)
    out["crashes"] = (sum(s["handler_errors"] for s in subs) + out.get("plant", {}).get("loop_error_count", 0)
                      + out["keys"]["other_exceptions"])
    c = out.get("controller", {})
    out["nonfinite_efforts"] = c.get("efforts", {}).get("nonfinite", 0) + out.get("rig", {}).get(
        "rig_payloads", {}).get("nonfinite", 0)
    return out


# ----------------------------------------------------------------------------------------------
# level (b): the real processes over real Zenoh on loopback

#: The keys each process subscribes to (the over-the-bus run fuzzes each once, per phase).
CONTROLLER_KEYS = ("state", "ops", "pilot", "reference")
OTHER_KEYS = ("command", "active_reference", "telemetry", "truth", "events")


def _predicted_bad(data: bytes, topic: str, robot: str, n_joints: int) -> bool:
    """Whether a receiver counts ``data`` as bad (decode, the robot, the joint count: the
    controller's for a State, the plant's for a Command's efforts, sim/node.py ``_on_command``)."""
    try:
        m = decode(data, TOPIC_TYPES[topic])
    except BadMessage:
        return True
    if m.robot != robot:
        return True
    if topic == "command":
        return len(m.tau) != 6 + n_joints
    return topic == "state" and len(m.q_joints_rad) != n_joints


def fuzz_over_bus(n: int = 2000, seed: int = 0, scenario_name: str = "tank", queries: int = 200,
                  tmp_dir: str | None = None) -> dict[str, Any]:
    """Level (b): ``uvms controller --arm``, ``uvms sim`` (real time) and the console server as
    processes on a private rendezvous; ``n`` hostile payloads on every key they subscribe to and
    ``queries`` hostile params queries. Phase 1 fuzzes the controller's keys while every Command
    on the bus is the controller's (each checked finite and inside the limits); phase 2 the
    plant's and the console's keys; then a valid "resume" (a fuzzed "pause" may have paused the
    plant) and the plant must step again. Returns the counts and ``alive``."""
    import json
    import os
    import signal
    import subprocess
    import tempfile
    import threading
    import time
    from pathlib import Path

    from uvms.bus.session import BusConfig, BusNode, free_port
    from uvms.nodes import console_description
    from uvms.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    templates = _templates(scenario, "uvms")
    limits = _limits(scenario)
    n_joints = len(templates["state"].q_joints_rad)
    exe = Path(sys.executable).with_name("uvms")
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    busargs = ["--connect", ep, "--listen", "tcp/127.0.0.1:0"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    tmp = Path(tmp_dir or tempfile.mkdtemp(prefix="uvms-fuzz-"))
    hub = BusNode(BusConfig.local(port))
    peer = BusConfig(connect=(ep,), listen=("tcp/127.0.0.1:0",))
    col = BusNode(peer)
    evil = BusNode(peer)
    lock = threading.Lock()
    seen = {"commands": 0, "truth": 0, "last_truth_t": 0.0, "events": []}
    check = EffortCheck(limits)
    phase = ["start"]

    def on_command(m: Command) -> None:
        with lock:
            seen["commands"] += 1
            if phase[0] in ("start", "controller"):
                check(m.tau)

    def on_truth(m: Truth) -> None:
        with lock:
            seen["truth"] += 1
            seen["last_truth_t"] = m.t_s

    col.subscribe("command", on_command)
    col.subscribe("truth", on_truth)
    col.subscribe("events", lambda m: seen["events"].append((m.source, m.kind, m.text)))
    col.watch_alive("*")
    procs = {
        "controller": subprocess.Popen([str(exe), "controller", "--scenario", scenario_name, "--arm", *busargs],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env),
        "plant": subprocess.Popen([str(exe), "sim", "--scenario", scenario_name, "--duration", "3600", *busargs],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env),
        "console": subprocess.Popen([sys.executable, "-m", "uvms.server", "--description",
                                     json.dumps(console_description(scenario)), "--port", "0", "--no-3d",
                                     "--no-record", "--users", str(tmp / "users.toml"), "--audit",
                                     str(tmp / "audit.jsonl"), *busargs],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env),
    }
    out: dict[str, Any] = {"scenario": scenario_name, "seed": seed, "messages_per_key": n}
    gen = Hostile(templates, seed=seed)
    sent: dict[str, int] = {}
    predicted: dict[str, int] = {}
    try:
        # the loop runs (Truth from the plant, Commands from the controller) and the console is up
        ok = _wait(lambda: seen["truth"] > 200 and seen["commands"] > 200 and "server" in col.alive_roles(), 300.0)
        out["started"] = ok
        if not ok:
            raise RuntimeError(f"the processes did not start: alive {sorted(col.alive_roles())}, "
                               f"{seen['truth']} Truth")
        pubs = {t: evil.publisher(t) for t in CONTROLLER_KEYS + OTHER_KEYS}
        for p in pubs.values():
            p.wait_matching(10.0)
        for ph, keys in (("controller", CONTROLLER_KEYS), ("others", OTHER_KEYS)):
            phase[0] = ph
            for topic in keys:
                for i, (_kind, data) in enumerate(gen.payloads(topic, n)):
                    pubs[topic].put_bytes(data)
                    sent[topic] = sent.get(topic, 0) + 1
                    predicted[topic] = predicted.get(topic, 0) + _predicted_bad(data, topic, "uvms", n_joints)
                    if i % 200 == 199:
                        time.sleep(0.01)  # let the loop breathe: the point is hostility, not a flood
            if ph == "controller":
                # hostile params queries to the controller's queryable (each answered or refused)
                answered = 0
                for _ in range(queries):
                    _kind, data = gen.next("params")
                    try:
                        for reply in evil.session.get(evil.key("params"), payload=data, timeout=2.0):
                            answered += 1
                    except Exception:  # noqa: BLE001
                        pass
                out["params_queries"] = {"sent": queries, "replies": answered}
                _wait(lambda: False, 0.5)  # the last commands of phase 1 arrive
        phase[0] = "end"
        # a fuzzed "pause" may have paused the plant: resume it (a valid op), then it must step
        evil.publisher("ops").put(Ops(robot="uvms", t_s=0.0, op="resume", by="fuzz"))
        with lock:
            n_truth = seen["truth"]
        out["plant_steps_after"] = _wait(lambda: seen["truth"] > n_truth + 500, 60.0)
        out["alive_roles"] = sorted(col.alive_roles())
        out["alive"] = {name: p.poll() is None for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        logs = {}
        for name, p in procs.items():
            try:
                logs[name] = p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                logs[name] = p.communicate()
        out["exit_codes"] = {name: p.returncode for name, p in procs.items()}
        out["stdout"] = {name: (o or "").strip().splitlines()[-1:] for name, (o, _e) in logs.items()}
        out["tracebacks"] = {name: "Traceback" in (e or "") for name, (_o, e) in logs.items()}
        out["stderr_tail"] = {name: (e or "")[-600:] for name, (_o, e) in logs.items() if "Traceback" in (e or "")
                              or not out.get("started")}
        if not out.get("started"):
            print(json.dumps(out, indent=1), file=sys.stderr)
        evil.close()
        col.close()
        hub.close()
    out["sent"] = sent
    out["predicted_bad"] = predicted
    # the node base's reports: "<topic>: dropped <n> malformed message(s)" at n = 1, 10, 100, 1000, ...
    reported: dict[str, dict[str, int]] = {}
    for source, kind, text in seen["events"]:
        if kind == "bad-message" and ": dropped " in text:
            topic, rest = text.split(": dropped ", 1)
            k = int(rest.split(" ", 1)[0])
            r = reported.setdefault(source, {})
            r[topic] = max(r.get(topic, 0), k)
    out["bad_reported"] = reported
    out["commands"] = seen["commands"]
    out["efforts_phase1"] = check.as_dict()
    return out


def bench_fuzz(messages: int = 10_000, bus_messages: int = 2_000, seed: int = 0, scenario: str = "tank",
               queries: int = 500) -> dict[str, Any]:
    """Both levels: ``messages`` payloads per subscriber in process, ``bus_messages`` per key over
    the bus (and ``queries`` params queries); the JSON docs/bus.md quotes."""
    import warnings

    r_in = fuzz_in_process(messages, seed, scenario)
    for p in ("plant", "controller", "console", "rig"):
        for s in r_in[p]["subscribers"]:
            s.pop("by_kind", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r_bus = fuzz_over_bus(bus_messages, seed, scenario, queries=queries)
    return {"in_process": r_in, "over_bus": r_bus}


if __name__ == "__main__":  # python -m uvms.benchmarks.fuzz [--messages N] [--bus-messages N] [--seed S]
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m uvms.benchmarks.fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=10_000, help="payloads per subscriber, in process (10000)")
    ap.add_argument("--bus-messages", type=int, default=2_000, help="payloads per key over the bus (2000)")
    ap.add_argument("--queries", type=int, default=500, help="params queries over the bus (500)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default="tank")
    a = ap.parse_args()
    print(json.dumps(bench_fuzz(a.messages, a.bus_messages, a.seed, a.scenario, a.queries), indent=1, default=str))
