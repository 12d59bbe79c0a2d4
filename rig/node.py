"""The rig adapter on the bus (``uvms rig --config rig.toml``): the Zenoh edge of the rig package.

A real rig runs ROS 2 behind zenoh-bridge-ros2dds: the ROS topic ``/a/b`` is the Zenoh key
``a/b``, its payload CDR with the 4-byte encapsulation header (docs/rig.md). This process is one
:class:`~uvms.bus.node.ReportingNode` (our keys ``uvms/@v1/<robot>/...``) whose *same* Zenoh
session also subscribes to the rig's raw sensor keys and publishes raw CDR on its command keys.

**Pacing.** The adapter has no clock of its own: the rig's **odometry** drives it. Each valid
odometry message publishes one ``State`` at once, built from that odometry and the latest joint
state and force; so the control rate is the odometry rate. A
rig should publish its joint state and force *before* the odometry of the same cycle (the
stand-in rig does), otherwise the State carries the previous cycle's joints and force. ``step``
counts the States from 0; ``t_s`` is the odometry's ``header.stamp`` relative to the stamp of
the first State (integer arithmetic on sec / nanosec, so epoch stamps lose nothing). An odometry
whose stamp does not advance is refused (the controller's envelopes need a monotonic time). When
the adapter is behind (several odometry messages waiting), only the newest publishes a State
(the others are checked and counted as ``conflated``); likewise only the newest command goes to
the rig. No
State is published until a joint state and a force have arrived, nor while either is older than
``input_timeout_s`` (the controller's own stale-state watchdog then stops commanding).

**Commands.** Each ``Command`` goes straight out: ``tau[:6]`` as the body wrench
(geometry_msgs/Wrench, rig body axes) or as per-thruster commands (Float64MultiArray, through
the configured allocation), ``tau[6:]`` as the joint efforts. A command that is not armed, or
whose mode is not "tracking" / "breach-safe" / "approach", a command of the wrong length, or one the
conversions refuse (NaN can never reach the rig), sends zero efforts.

**Limits.** Before it goes out, a command is clipped to the rig's effort limits (``[limits]``:
each joint's torque, and with ``topics.body_wrench`` the body force and torque components;
rig/limits.py); per-thruster commands are held at ``[thrusters]`` ``limit_min`` / ``limit_max``
by the allocation. A command clipped or with a thruster held at a limit is counted
(``clipped_commands``, ``clipped`` per channel) and the 1st, 10th, 100th, ... are said in an
``Event(kind="limits", severity="warning")`` naming the channels, their values and limits. A
configuration without ``[limits]`` is said once at :meth:`RigNode.start`.

**Watchdog.** When no command has arrived for ``command_timeout_s`` (default 0.05 s) the
adapter sends zero efforts once per control period for as long as that lasts, so the rig is safe
even without a watchdog of its own, and says so in an ``Event`` (kind "watchdog"); another when
commands resume. The zeros go out after each odometry arrival (the rig's own clock); when the
odometry has stopped too, every 1.5 periods (the period measured from the odometry stamps; 10 ms
before any).

**Threads.** Zenoh's receive threads only hand what arrives to one worker thread, in arrival
order; the worker decodes, converts, publishes and runs the watchdog. Nothing is published from
a receive thread (a publication that waits for a congested link there stops its own link from
being read; two processes doing that to each other stall both). The hand-over costs one thread
wake-up per message (tens of microseconds; docs/rig.md section 7 has the measured figures).

**Bad messages.** A rig payload that does not decode, or decodes into something unusable (a
missing joint, a NaN, a degenerate quaternion, a stamp that goes back), is dropped and counted
per topic; the 1st, 10th, 100th, 1000th ... of a topic are reported as ``Event(kind=
"bad-message")``. Nothing raises into Zenoh's threads. Bad messages on our own keys are counted
and reported the same way, by the node base (bus/node.py), through the worker.

Liveliness: role "rig"; the controller's appearance and loss are reported as events.

Imports: ``uvms.bus``, the rig's pure modules (numpy, rosbags, pydantic, uvms.core) and zenoh
itself for the raw session's handler and QoS options; never the plant or the controller.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import sys
import threading
import time
from typing import Any, Callable

import numpy as np
import zenoh

from uvms.bus.messages import EFFORT_MODES, Command, State, tup
from uvms.bus.node import ReportingNode, reported
from uvms.bus.session import BusConfig
from uvms.bus.signals import on_stop_signals
from uvms.rig.allocation import thrust_allocation, zero_thrusters
from uvms.rig.codec import RigCodec
from uvms.rig.config import RigConfig, load_rig_config
from uvms.rig.errors import RigConfigError, RigMessageError
from uvms.rig.frames import (
    arrays_to_joint_state,
    body_to_imu,
    body_wrench_to_ros,
    force_to_loadcells,
    joint_efforts_to_ros,
    joint_state_to_arrays,
    normal_force_to_wrench,
    odometry_to_vehicle,
    vehicle_to_odometry,
    vehicle_to_pose,
    wrench_to_normal_force,
)
from uvms.rig.limits import Clip, clip_to_limits, describe_clips, saturated_thrusters
from uvms.rig.navigation import EstimatorFactory, RawNavigation

__all__ = ["DEFAULT_COMMAND_TIMEOUT_S", "RigNode", "RigNodeStats", "run_rig", "percentiles_us"]

#: Watchdog default: zero efforts after this long without a command, s.
DEFAULT_COMMAND_TIMEOUT_S = 0.05
#: The watchdog's period before the odometry has given one, s.
_DEFAULT_PERIOD_S = 0.01
_LATENCY_SAMPLES = 200_000
#: The worker's inbox: at most this many messages waiting (the oldest go first, counted).
_INBOX = 10_000


def percentiles_us(samples: Any) -> dict[str, float] | None:
    """p50 / p99 / max of a list of durations in seconds, as microseconds (None when empty)."""
    a = np.asarray(list(samples), dtype=float)
    if a.size == 0:
        return None
    return {"n": int(a.size), "p50": float(np.percentile(a, 50) * 1e6),
            "p99": float(np.percentile(a, 99) * 1e6), "max": float(a.max() * 1e6)}


@dataclasses.dataclass
class RigNodeStats:
    """What the adapter counted (printed as JSON when ``uvms rig`` stops)."""

    odometry: int = 0          #: valid odometry messages received
    joint_states: int = 0      #: valid joint state messages received (the pacing of the raw navigation)
    nonfinite_estimates: int = 0  #: estimates with a non-finite number, withheld (raw navigation; never seen)
    states: int = 0            #: States published
    withheld: int = 0          #: odometry messages that published no State (inputs missing or stale)
    conflated: int = 0         #: odometry messages passed over for a newer one (the worker was behind)
    commands: int = 0          #: Commands received from our bus
    conflated_commands: int = 0  #: of which passed over for a newer one (the worker was behind)
    rig_commands: int = 0      #: command sets (vehicle + joints) sent to the rig, zeros included
    zero_commands: int = 0     #: of which zero efforts (not armed / disarmed / estop / bad)
    watchdog_zero: int = 0     #: zero efforts sent by the watchdog
    watchdog_trips: int = 0
    inbox_overflow: int = 0    #: messages lost because the worker's inbox was full (10000 waiting)
    clipped_commands: int = 0  #: commands with an effort beyond the rig's limits, sent clipped ([limits], [thrusters])
    clipped: collections.Counter = dataclasses.field(default_factory=collections.Counter)  #: per channel
    bad: collections.Counter = dataclasses.field(default_factory=collections.Counter)  #: per rig topic
    bus_bad: collections.Counter = dataclasses.field(default_factory=collections.Counter)  #: per bus topic
    events: list = dataclasses.field(default_factory=list)
    #: odometry in -> State out (decode, convert, encode, put), s
    state_s: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=_LATENCY_SAMPLES))
    #: Command in -> rig commands out (convert, allocate, encode, put), s
    command_s: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=_LATENCY_SAMPLES))
    #: odometry in -> the rig command answering it out: the loop as the rig sees it, s
    loop_s: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=_LATENCY_SAMPLES))

    #: the first published State's stamp, ns since the epoch (its t_s = 0)
    first_state_stamp_ns: int | None = None
    #: the raw navigation's counts and the estimator's figures (rig/navigation.py), at the end
    navigation: dict | None = None

    def summary(self) -> dict[str, Any]:
        return {
            "odometry": self.odometry, "joint_states": self.joint_states, "states": self.states,
            "withheld": self.withheld, "nonfinite_estimates": self.nonfinite_estimates,
            "first_state_stamp_ns": self.first_state_stamp_ns, "navigation": self.navigation,
            "conflated": self.conflated, "commands": self.commands,
            "conflated_commands": self.conflated_commands, "rig_commands": self.rig_commands,
            "zero_commands": self.zero_commands, "watchdog_zero": self.watchdog_zero,
            "watchdog_trips": self.watchdog_trips, "inbox_overflow": self.inbox_overflow,
            "clipped_commands": self.clipped_commands, "clipped": dict(self.clipped),
            "bad": dict(self.bad), "bus_bad": dict(self.bus_bad),
            "latency_us": {"odometry_to_state": percentiles_us(self.state_s),
                           "command_to_rig": percentiles_us(self.command_s),
                           "odometry_to_rig_command": percentiles_us(self.loop_s)},
        }


class RigNode:
    """One adapter process: our bus on one side, the rig's raw ROS 2 keys on the other, through
    one Zenoh session.

    Zenoh's receive threads only hand what arrives (raw rig payloads, decoded Commands) to one
    worker thread, in arrival order; the worker decodes, converts and publishes. Nothing blocks
    or publishes on a receive thread: a publication that waits there (congestion control BLOCK)
    stops that link from being read, and two processes doing so to each other stall both links.
    The worker also runs the watchdog once :meth:`start` has been called. :meth:`close` sends
    the rig zero efforts, undeclares everything (raw keys first) and closes the session."""

    def __init__(self, cfg: RigConfig, bus: BusConfig, *,
                 command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S,
                 input_timeout_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 estimator_factory: EstimatorFactory | None = None):
        if not (math.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ValueError(f"command_timeout_s: must be a finite time > 0 s, got {command_timeout_s!r}")
        self.cfg = cfg
        # the raw navigation: the estimator comes from the composition root (rig never imports
        # the controller); the joint state stream paces it (see _on_raw_joints)
        self._nav: RawNavigation | None = None
        if cfg.navigation.source == "raw":
            if estimator_factory is None:
                raise ValueError('[navigation] source = "raw" needs the state estimator, which the composition '
                                 "root hands the adapter (estimator_factory); this command was not given one")
            self._nav = RawNavigation(cfg, estimator_factory(cfg.navigation.estimator_params(), cfg.n_joints))
        self._pacing = "joint_states" if self._nav is not None else "odometry"
        self._imu_wall: float | None = None
        self.codec = RigCodec(cfg)
        self.n_joints = cfg.n_joints
        self.command_timeout_s = float(command_timeout_s)
        self.input_timeout_s = float(input_timeout_s) if input_timeout_s is not None else max(0.1, 2 * command_timeout_s)
        self.stats = RigNodeStats()
        self._clock = clock
        self._stop = threading.Event()
        self._inbox: collections.deque = collections.deque(maxlen=_INBOX)
        self._inbox_cv = threading.Condition()
        # the worker's own state (only the worker thread touches it)
        self._joints: tuple[np.ndarray, np.ndarray, float] | None = None
        self._force: tuple[float, float] | None = None
        self._cells: list[float | None] = [None] * 4
        self._cells_wall: list[float] = [0.0] * 4
        self._stamp0: tuple[int, int] | None = None     # (sec, nanosec) of the first State
        self._last_stamp: tuple[int, int] | None = None  # of the last valid odometry
        self._periods: collections.deque = collections.deque(maxlen=64)
        self._step = 0
        self._t_s = 0.0
        self._waiting: str | None = None    # why States are withheld (reported once)
        self._pending: collections.OrderedDict[int, float] = collections.OrderedDict()  # State seq -> odometry arrival
        self._watching = False              # the watchdog runs from start()
        self._last_cmd_wall = clock()
        self._tripped = False
        self._last_zero_wall = 0.0
        self._zero_payloads = self._encode(None)
        self._raw: list[Any] = []
        self._warm_up()

        # events stamped with the rig's time; the bad-message and liveliness reports raised on
        # Zenoh's threads are handed to the worker (nothing is published from a receive thread)
        self.node = ReportingNode(
            dataclasses.replace(bus, robot=cfg.robot), source="rig", clock=lambda: self._t_s,
            log=self.stats.events, bad_seen=self.stats.bus_bad,
            deliver=lambda kind, severity, text: self._hand_over(("event", kind, severity, text)))
        n = self.node
        try:
            self.pub_state = n.publisher("state", express=True)
            s = n.session
            self._rig_pubs = {
                key: self._keep(s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                    priority=zenoh.Priority.REAL_TIME, express=True))
                for key in self.codec.outputs}
            for key, route in self.codec.inputs.items():
                self._keep(s.declare_subscriber(
                    key, zenoh.handlers.Callback(self._receiver(route), indirect=False)))
            n.subscribe("command", self._on_command)
            n.declare_alive("rig")
            n.report_alive("controller")
        except BaseException:
            self.close()
            raise
        self._worker = threading.Thread(target=self._work, name="rig-adapter", daemon=True)
        self._worker.start()

    # -- lifecycle ----------------------------------------------------------------------------

    def _keep(self, obj: Any) -> Any:
        self._raw.append(obj)
        return obj

    def _warm_up(self) -> None:
        """Encode and decode one message of every type once: rosbags builds its (de)serialisers
        on first use, which would otherwise stall the first samples of the loop."""
        cfg, codec = self.cfg, self.codec
        n = self.n_joints
        q1 = np.array([1.0, 0, 0, 0])
        samples = {cfg.topics.joint_states: arrays_to_joint_state(np.zeros(n), np.zeros(n), cfg)}
        if cfg.topics.odometry is not None:
            samples[cfg.topics.odometry] = vehicle_to_odometry(np.zeros(3), q1, np.zeros(6), cfg)
        else:
            samples[cfg.topics.imu] = body_to_imu(q1, np.zeros(3), np.zeros(3), cfg)
            samples[cfg.topics.pose] = vehicle_to_pose(np.zeros(3), q1, cfg)
        if cfg.topics.wrench is not None:
            samples[cfg.topics.wrench] = normal_force_to_wrench(1.0, cfg)
        else:
            samples[cfg.topics.loadcells[0]] = force_to_loadcells(1.0, cfg)[0]
        for topic, msg in samples.items():
            codec.decode(topic[1:], codec.encode(msg))
        for key, data in self._encode(np.ones(6 + n)):
            codec.decode(key, data)

    def start(self) -> None:
        """Arm the command watchdog (zero efforts while no command arrives); the timeout counts
        from here."""
        if self.cfg.limits is None:
            self.event("limits", "warning", "the rig configuration has no [limits]: joint efforts go to the rig "
                       "unclipped; add [limits] joint_effort_max_Nm (docs/rig.md)")
        with self._inbox_cv:
            self._last_cmd_wall = self._clock()
            self._watching = True
            self._inbox_cv.notify()

    def stop(self) -> None:
        self._stop.set()
        with self._inbox_cv:
            self._inbox_cv.notify()

    def close(self) -> None:
        """Stop the worker, send the rig zero efforts one last time, undeclare the raw keys and
        close the bus session (idempotent)."""
        self.stop()
        worker = getattr(self, "_worker", None)
        if worker is not None and worker.is_alive():
            worker.join(timeout=2.0)
        nav = getattr(self, "_nav", None)
        if nav is not None and (worker is None or not worker.is_alive()):
            try:
                self.stats.navigation = nav.summary()
            except Exception as e:  # the counts are said, whatever the estimator does
                self.stats.navigation = {"error": f"{type(e).__name__}: {e}"}
        node = getattr(self, "node", None)
        if node is not None and not node.closed and getattr(self, "_rig_pubs", None):
            try:  # leave the rig with zero efforts: we are going away
                self._put(self._zero_payloads)
            except Exception:
                pass
        while self._raw:
            obj = self._raw.pop()
            try:
                obj.undeclare()
            except Exception:
                pass
        if node is not None:
            node.close()

    # -- events and bad messages --------------------------------------------------------------

    def event(self, kind: str, severity: str, text: str) -> None:
        """An event from the rig (stamped with the rig's time; never raises)."""
        self.node.event(kind, severity, text)

    def _bad(self, topic: str, reason: str) -> None:
        """A rig message dropped: count it, report the 1st, 10th, 100th... (worker thread)"""
        n = self.node.count(self.stats.bad, topic)
        if reported(n):
            self.event("bad-message", "warning", f"{topic}: dropped {n} unusable rig message(s); last: {reason}")

    # -- Zenoh's threads: hand over, never block ------------------------------------------------

    def _hand_over(self, item: tuple) -> None:
        with self._inbox_cv:
            if len(self._inbox) == self._inbox.maxlen:
                self.stats.inbox_overflow += 1  # the oldest waiting message is lost
            self._inbox.append(item)
            self._inbox_cv.notify()

    def _receiver(self, route: Any) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            t_in = time.perf_counter()
            try:
                data = sample.payload.to_bytes() if sample.kind == zenoh.SampleKind.PUT else None
            except Exception:  # pragma: no cover
                data = None
            self._hand_over(("rig", route, data, t_in))

        return on_sample

    def _on_command(self, cmd: Command) -> None:
        self._hand_over(("command", cmd, time.perf_counter()))

    # -- the worker -----------------------------------------------------------------------------

    def _work(self) -> None:
        while not self._stop.is_set():
            with self._inbox_cv:
                if not self._inbox:
                    self._inbox_cv.wait(self._backup_period())
                items = list(self._inbox)
                self._inbox.clear()
            # Behind (a busy machine): every message is still decoded and checked (the counts of
            # bad ones do not depend on the load), but only the newest odometry publishes a State
            # and only the newest command goes to the rig: older ones are stale already.
            last_odo = last_cmd = -1
            for i, item in enumerate(items):
                if item[0] == "rig" and item[1].role == self._pacing:
                    last_odo = i
                elif item[0] == "command":
                    last_cmd = i
            odometry = False
            for i, item in enumerate(items):
                try:
                    kind = item[0]
                    if kind == "rig":
                        odometry |= self._on_rig(*item[1:], publish=i == last_odo)
                    elif kind == "command":
                        if i == last_cmd:
                            self._apply_command(*item[1:])
                        else:
                            self.stats.commands += 1
                            self.stats.conflated_commands += 1
                    else:
                        self.event(*item[1:])
                except Exception as e:  # never die: say it, go on
                    self.event("error", "alarm", f"rig adapter: {type(e).__name__}: {e}")
            if self._watching:
                try:
                    self._watchdog(self._clock(), backup=not odometry)
                except Exception:  # the session is closing
                    return

    def _on_rig(self, route: Any, data: bytes | None, t_in: float, publish: bool = True) -> bool:
        """One rig message; True if it was a valid odometry (a control period). An odometry
        with ``publish`` false is checked and counted but publishes no State (a newer one is
        already waiting)."""
        topic = route.topic
        try:
            if data is None:
                raise RigMessageError(f"{topic}: delete sample (no payload)")
            msg = self.codec.decode(route.key, data)
            role = route.role
            nav = self._nav
            if role == "odometry":
                self._on_odometry(msg, t_in, publish)
                return True
            if role == "joint_states":
                if nav is not None:
                    self._on_raw_joints(msg, t_in, publish)
                    return True
                q, qd = joint_state_to_arrays(msg, self.cfg)
                self._joints = (q, qd, self._clock())
            elif role == "imu":
                nav.on_imu(msg)
                self._imu_wall = self._clock()
            elif role == "pose":
                nav.on_pose(msg)
            elif role == "wrench":
                f = wrench_to_normal_force(msg, self.cfg)
                if nav is not None:
                    nav.on_force(f, int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
                self._force = (f, self._clock())
            else:  # loadcell_<i>
                i = int(role.rsplit("_", 1)[1])
                self._on_cell(i, msg.data)
                if nav is not None and i == 3 and self._force is not None:
                    nav.on_force(self._force[0], None)  # the 4 cells of one cycle: taken at the newest stamp
        except RigMessageError as e:
            self._bad(topic, str(e))
        except Exception as e:  # whatever the payload made the conversion do
            self._bad(topic, f"{type(e).__name__}: {e}")
        return False

    def _on_cell(self, i: int, value: Any) -> None:
        v = float(value)
        if not math.isfinite(v):
            raise RigMessageError(f"loadcell {i}: non-finite value {v!r}")
        self._cells[i] = v
        self._cells_wall[i] = self._clock()
        if all(c is not None for c in self._cells):
            # the force is as old as its oldest cell
            self._force = (float(sum(self._cells)), min(self._cells_wall))  # type: ignore[arg-type]

    def _on_odometry(self, msg: Any, t_in: float, publish: bool = True) -> None:
        stamp = (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec))
        p, q, nu = odometry_to_vehicle(msg, self.cfg)  # RigMessageError for NaN / bad quaternion
        last = self._last_stamp
        if last is not None and stamp <= last:
            raise RigMessageError(
                f"odometry: header stamp {stamp[0]}.{stamp[1]:09d} s does not advance "
                f"(last {last[0]}.{last[1]:09d} s); the adapter needs increasing stamps")
        if last is not None:
            self._periods.append(((stamp[0] - last[0]) * 1_000_000_000 + stamp[1] - last[1]) * 1e-9)
        self._last_stamp = stamp
        self.stats.odometry += 1
        if not publish:
            self.stats.conflated += 1
            return
        now = self._clock()
        why = None
        if self._joints is None or self._force is None:
            why = "waiting for " + " and ".join(
                name for name, v in (("joint states", self._joints), ("force", self._force)) if v is None)
        elif now - self._joints[2] > self.input_timeout_s:
            why = f"joint states stale (last {1e3 * (now - self._joints[2]):.0f} ms ago)"
        elif now - self._force[1] > self.input_timeout_s:
            why = f"force stale (last {1e3 * (now - self._force[1]):.0f} ms ago)"
        if why is not None:
            self.stats.withheld += 1
            reason = why.split(" (")[0]
            if self._waiting != reason:
                self._waiting = reason
                self.event("rig", "warning", f"no state published: {why} (the odometry is arriving; a State "
                           f"needs joint states and force younger than {self.input_timeout_s * 1e3:.0f} ms)")
            return
        qj, qdj, _ = self._joints
        self._publish_state(stamp, p, q, nu, qj, qdj, self._force[0], t_in)

    def _withhold(self, why: str | None) -> bool:
        """Withhold this period's State when ``why`` says so (said once per reason)."""
        if why is None:
            return False
        self.stats.withheld += 1
        reason = why.split(" (")[0]
        if self._waiting != reason:
            self._waiting = reason
            source = "the joint states are" if self._nav is not None else "the odometry is"
            self.event("rig", "warning", f"no state published: {why} ({source} arriving; a State "
                       f"needs inputs younger than {self.input_timeout_s * 1e3:.0f} ms)")
        return True

    def _on_raw_joints(self, msg: Any, t_in: float, publish: bool) -> None:
        """The raw navigation's control period: one valid JointState. The joint state stream
        paces the adapter, not the IMU: the encoders come at the control rate (the tank's at
        1 kHz, the stand-in's every control period) and the controller's gains are designed for
        its own period, where the AHRS gives 100 Hz only and the camera 30 Hz; so the joint
        stream is the rig's control clock here as the odometry is in "odometry" mode. The State
        is the estimate at the joint state's stamp, after everything that arrived before it."""
        nav = self._nav
        t, ns = nav.on_joints(msg)  # RigMessageError for a bad one
        stamp = divmod(ns, 1_000_000_000)
        last = self._last_stamp
        if last is not None:
            self._periods.append(((stamp[0] - last[0]) * 1_000_000_000 + stamp[1] - last[1]) * 1e-9)
        self._last_stamp = stamp
        self.stats.joint_states += 1
        for severity, text in nav.check(t):
            self.event("navigation", severity, text)
        if not publish:
            self.stats.conflated += 1
            return
        now = self._clock()
        why = None
        if self._force is None or self._imu_wall is None:
            why = "waiting for " + " and ".join(
                name for name, v in (("the IMU", self._imu_wall), ("force", self._force)) if v is None)
        elif now - self._force[1] > self.input_timeout_s:
            why = f"force stale (last {1e3 * (now - self._force[1]):.0f} ms ago)"
        elif now - self._imu_wall > self.input_timeout_s:
            why = f"IMU stale (last {1e3 * (now - self._imu_wall):.0f} ms ago)"
        elif not nav.trusted:
            nav.check(t, force=True)
            if not nav.trusted:
                h = nav._health
                why = (f"navigation converging (position std {h.position_std_m * 1e3:.1f} mm, attitude std "
                       f"{math.degrees(h.attitude_std_rad):.2f} deg, velocity std {h.velocity_std_mps * 1e3:.1f} "
                       f"mm/s; stale: {', '.join(h.stale_sources) or 'none'}; a State needs the estimate converged "
                       "and every sensor fresh once)")
        if self._withhold(why):
            return
        inp = nav.estimate(t)
        vals = (inp.p_world_vehicle_m, inp.q_world_vehicle, inp.nu_body, inp.q_joints_rad, inp.qd_joints_radps)
        if not (all(np.isfinite(v).all() for v in vals) and math.isfinite(inp.f_meas_N)):
            self.stats.nonfinite_estimates += 1  # the estimator promises finite numbers: never reaches the bus
            self._withhold("non-finite estimate")
            return
        self._publish_state(stamp, *vals, float(inp.f_meas_N), t_in)

    def _publish_state(self, stamp: tuple[int, int], p: Any, q: Any, nu: Any, qj: Any, qdj: Any, f_N: float,
                       t_in: float) -> None:
        """One State at ``stamp`` (sec, nanosec): t_s from the first State's stamp."""
        if self._waiting is not None and self._stamp0 is not None:
            self.event("rig", "info", "state published again")
        self._waiting = None
        if self._stamp0 is None:
            self._stamp0 = stamp
            self.stats.first_state_stamp_ns = stamp[0] * 1_000_000_000 + stamp[1]
        s0 = self._stamp0
        t_s = ((stamp[0] - s0[0]) * 1_000_000_000 + stamp[1] - s0[1]) * 1e-9
        self._t_s = t_s
        step = self._step
        self._step += 1
        cells = tuple(self._cells) if self.cfg.topics.loadcells is not None else None
        seq = self.pub_state.next_seq()
        state = State(robot=self.node.robot, t_s=t_s, seq=seq, step=step,
                      p_world_vehicle_m=tup(p), q_world_vehicle=tup(q), nu_body=tup(nu),
                      q_joints_rad=tup(qj), qd_joints_radps=tup(qdj), f_meas_N=f_N, f_cells_N=cells)
        self._pending[seq] = t_in
        while len(self._pending) > 256:
            self._pending.popitem(last=False)
        self.pub_state.put(state)
        self.stats.states += 1
        self.stats.state_s.append(time.perf_counter() - t_in)

    # -- us -> rig ----------------------------------------------------------------------------

    def _encode(self, tau: np.ndarray | None) -> list[tuple[str, bytes]]:
        """The rig payloads of an effort (None: zero efforts), in publication order: vehicle
        command first, joint efforts last. Raises RigMessageError for a NaN or a wrong shape."""
        cfg, codec, t = self.cfg, self.codec, self.cfg.topics
        out: list[tuple[str, bytes]] = []
        n = self.n_joints
        if tau is None:
            body = np.zeros(6)
            joints = np.zeros(n)
        else:
            if tau.shape != (6 + n,):
                raise RigMessageError(f"command: tau has {tau.size} values, this rig takes 6 + {n} = {6 + n}")
            body, joints = tau[:6], tau[6:]
        if t.body_wrench is not None:
            out.append((t.body_wrench[1:], codec.encode(body_wrench_to_ros(body, cfg))))
        else:
            assert t.thrusters is not None and cfg.thrusters is not None
            # zero efforts are literal zeros, whatever the limits (no allocation, no clipping)
            msg = zero_thrusters(cfg) if tau is None else thrust_allocation(body, cfg)
            out.append((t.thrusters[1:], codec.encode(msg)))
        out.append((t.joint_efforts[1:], codec.encode(joint_efforts_to_ros(joints, cfg))))
        return out

    def _put(self, payloads: list[tuple[str, bytes]]) -> None:
        for key, data in payloads:
            self._rig_pubs[key].put(data)
        self.stats.rig_commands += 1

    def _apply_command(self, cmd: Command, t_in: float) -> None:
        usable = cmd.armed and cmd.mode in EFFORT_MODES
        payloads = self._zero_payloads
        problem = None
        clipped: list[Clip] = []
        if usable:
            try:
                tau = np.asarray(cmd.tau, dtype=float)
                if tau.shape == (6 + self.n_joints,) and np.isfinite(tau).all():  # else _encode says why
                    tau, clipped = clip_to_limits(tau, self.cfg)
                    clipped += saturated_thrusters(tau[:6], self.cfg)
                payloads = self._encode(tau)
            except RigMessageError as e:
                problem, clipped = str(e), []
        self._last_cmd_wall = self._clock()
        resumed = self._tripped
        self._tripped = False
        self._put(payloads)
        self.stats.commands += 1
        if payloads is self._zero_payloads:
            self.stats.zero_commands += 1
        t_out = time.perf_counter()
        self.stats.command_s.append(t_out - t_in)
        t_odo = self._pending.pop(cmd.state_seq, None)
        if t_odo is not None:
            self.stats.loop_s.append(t_out - t_odo)
        if problem is not None:
            n = self.node.count(self.stats.bus_bad, "command")
            if reported(n):
                self.event("bad-message", "warning", f"command: {problem}; zero efforts sent")
        if clipped:
            self._clipped(clipped)
        if resumed:
            self.event("watchdog", "info", f"commands resumed at t = {self._t_s:.3f} s")

    def _clipped(self, clipped: list[Clip]) -> None:
        """A command beyond the rig's limits went out clipped: count it (per channel) and say the
        1st, 10th, 100th, ... (worker thread)."""
        self.stats.clipped_commands += 1
        for c in clipped:
            self.stats.clipped[c.channel] += 1
        n = self.stats.clipped_commands
        if reported(n):
            self.event("limits", "warning",
                       f"command at t = {self._t_s:.3f} s beyond the rig's limits, sent clipped "
                       f"({describe_clips(clipped)}); {n} command(s) clipped so far: the controller asks for "
                       "more than the rig allows: give it the rig's effort limits or lower its gains")

    # -- the watchdog ---------------------------------------------------------------------------

    def period_s(self) -> float:
        """The control period: the median odometry stamp interval (10 ms before any)."""
        periods = list(self._periods)
        return float(np.median(periods)) if periods else _DEFAULT_PERIOD_S

    def _backup_period(self) -> float:
        return min(max(1.5 * self.period_s(), 5e-4), self.command_timeout_s)

    def _watchdog(self, now: float, *, backup: bool) -> None:
        """Zero efforts when no command arrived for the timeout: after each odometry (once per
        control period, on the rig's own clock) or, when no odometry came for 1.5 periods, at
        that backup rate (a rig whose odometry stopped still gets its zeros)."""
        age = now - self._last_cmd_wall
        if age <= self.command_timeout_s:
            return
        if backup and now - self._last_zero_wall < 0.9 * self._backup_period():
            return  # woken early by something that was not an odometry
        tripped_now = not self._tripped
        if tripped_now:
            self._tripped = True
            self.stats.watchdog_trips += 1
        self._put(self._zero_payloads)
        self._last_zero_wall = now
        self.stats.watchdog_zero += 1
        if tripped_now:
            self.event("watchdog", "alarm",
                       f"no command for {age * 1e3:.0f} ms (timeout {self.command_timeout_s * 1e3:.0f} ms) "
                       f"at t = {self._t_s:.3f} s: zero efforts to the rig every period until commands resume")


# ----------------------------------------------------------------------------------------------
# the process: `uvms rig`


def run_rig(config_path: str, bus: BusConfig, *, command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S,
            input_timeout_s: float | None = None, duration_s: float | None = None,
            robot_flag: str | None = None, stream=sys.stdout,
            estimator_factory: EstimatorFactory | None = None) -> int:
    """``uvms rig``: run the adapter until SIGINT / SIGTERM (or ``duration_s``); print what it
    counted as one JSON line (``rig: {...}``). Returns the exit status (2: a bad configuration,
    or a raw navigation without ``estimator_factory``: the composition root's, rig/navigation.py)."""
    try:
        cfg = load_rig_config(config_path)
    except RigConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if robot_flag is not None and robot_flag != cfg.robot:
        print(f"--robot {robot_flag!r} disagrees with {config_path}: robot = {cfg.robot!r} "
              "(the configuration names the robot; leave --robot out)", file=sys.stderr)
        return 2
    done = threading.Event()

    on_stop_signals(done.set)
    try:
        node = RigNode(cfg, bus, command_timeout_s=command_timeout_s, input_timeout_s=input_timeout_s,
                       estimator_factory=estimator_factory)
    except ValueError as exc:
        print(f"uvms rig: {exc}", file=sys.stderr)
        return 2
    t_end = None if duration_s is None else time.monotonic() + duration_s
    try:
        node.start()
        ins = ", ".join(r.topic for r in node.codec.inputs.values())
        outs = ", ".join(r.topic for r in node.codec.outputs.values())
        print(f"uvms rig: robot {cfg.robot} on {', '.join(node.node.listen_endpoints) or '-'}; "
              f"rig in: {ins}; rig out: {outs}; command timeout {command_timeout_s * 1e3:.0f} ms",
              file=stream, flush=True)
        while not done.wait(0.1):
            if t_end is not None and time.monotonic() >= t_end:
                break
    finally:
        node.close()
        print("rig: " + json.dumps(node.stats.summary()), file=stream, flush=True)
    return 0
