"""A simulator pretending to be the ROS 2 rig (``uvms standin-rig --config rig.toml --scenario NAME``).

A plant (a :class:`StandinPlant`; the composition root gives the scenario's, uvms/nodes.py
``ScenarioPlant``, built with the very ``plant_from_scenario`` / ``plant_step`` / ``measure`` of
the offline loop: the rig package itself never imports the plant) behind *exactly* the rig's
ROS 2 topics, as zenoh-bridge-ros2dds would show them: raw Zenoh keys (the topic without its
leading slash) carrying CDR with its 4-byte header, in ROS
conventions (odometry ENU / body FLU for ``frames.convention = "ros"``, the panel placed in the
odometry frame by the configured transform). Nothing of our bus is used for the loop: the rig
adapter (``uvms rig``) is what connects it to the controller.

Each control period, in real time:

1. sample the sensors (``plant.sample()``: the scenario's noise and force sensor);
2. publish the joint state, the force (one WrenchStamped, or the 4 load-cell Float64s), then the
   odometry (last: the adapter publishes our State on the odometry, so the other two of the same
   cycle are already there), all stamped with the same ``header.stamp`` (Unix time of the start
   plus k periods, exact in nanoseconds);
3. just before the period ends, step the plant over it with the latest commands received on the
   command topics (zero when none): the body wrench (or B u of the thruster commands) and the
   joint efforts, converted back to our FRD tau by rig/frames.py's stand-in inverses.

**Answer wait** (``answer_wait_s``, default 0: pure real time). A simulator can do what a rig
cannot: wait, before stepping, for the command that answers the sample it published, up to
``answer_wait_s`` (simulated time stands still meanwhile, the wall-clock pacing slips; counted in
``waited``). A zero command does not end the wait (it is what the adapter's watchdog sends when
the controller is late: the wait is for the controller's answer). The closed-loop tests use it so that a machine busy with other work cannot turn a
late answer into a longer control delay than the design allows (the tank design tolerates
about two 2 ms periods of delay at its start).

It has **no watchdog of its own** (it applies the last command for ever): the worst case rig, so
that a test proves the adapter's watchdog is what makes it safe.

**Hold.** Until the first non-zero command arrives (or ``hold_s`` passes) the plant is held
where the scenario places it (in contact, at rest) while the samples keep coming with advancing
stamps: a controller that is still loading (or the adapter's watchdog zeros before it answers)
would otherwise let the spring push the vehicle off the panel before the loop is closed.

For the console and the tests it also publishes our ``Truth`` on ``uvms/@v1/<robot>/truth``
(``t_s`` = the stamp relative to the first sample, the adapter's ``t_s``), and can write a CSV
log of every sample (``--log``): what it measured, the true force, and the effort it applied.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zenoh

from uvms.bus.messages import Truth, tup
from uvms.bus.sensing import CameraFix, ForceSample, ImuSample, JointSample
from uvms.bus.node import reported
from uvms.bus.session import BusConfig, BusNode
from uvms.bus.signals import on_stop_signals
from uvms.rig.allocation import thrusters_to_body_wrench
from uvms.rig.codec import RigCodec
from uvms.rig.config import RigConfig
from uvms.rig.frames import (
    arrays_to_joint_state,
    body_to_imu,
    force_to_loadcells,
    normal_force_to_wrench,
    ros_to_body_wrench,
    ros_to_joint_efforts,
    vehicle_to_odometry,
    vehicle_to_pose,
)
from uvms.rig.node import percentiles_us

__all__ = ["StandinPlant", "RawStandinPlant", "StandinRig", "StandinStats", "run_standin"]


class StandinPlant(Protocol):
    """The plant behind the stand-in's topics (uvms/nodes.py ``ScenarioPlant`` is a scenario's).

    Each period the stand-in calls :meth:`sample`, publishes it, :meth:`truth`, then
    :meth:`step` (or :meth:`hold` while it holds the plant), in that order."""

    name: str  #: what the plant is, for messages (the scenario's name)
    n_joints: int  #: arm joints (must equal the rig configuration's)
    period_s: float  #: the control period, s
    n_samples: int  #: the default number of periods to run (the scenario's duration)

    def sample(self) -> tuple[Any, float]:
        """The sensors now: (the measurement, with ``p_world_vehicle_m``, ``q_world_vehicle``,
        ``nu_body``, ``q_joints_rad``, ``qd_joints_radps``, ``f_meas_N`` and ``f_cells_N`` (None
        without cells), the same fields as our State; the true contact force, N)."""

    def truth(self) -> dict[str, Any]:
        """The truth now, as ``Truth`` fields: ``f_true_N``, ``p_world_tool_m``, ``e_true``,
        ``u_thrust_N``, ``current_world_mps``."""

    def step(self, tau: np.ndarray) -> None:
        """Advance one period applying ``tau`` (6 + n: body wrench FRD, joint torques)."""

    def hold(self) -> None:
        """Advance one period with the plant held where it is (time goes on)."""

    def use_reference(self, msg: Any) -> None:
        """The reference the controller accepted (topic ``active_reference``): the true errors
        follow it."""


class RawStandinPlant(StandinPlant, Protocol):
    """A plant with real sensors, for a rig configuration with ``[navigation] source = "raw"``
    (the composition root gives one: the scenario's sensor suite, sim/sensing.py, as the
    offline loop samples it). The stand-in calls :meth:`sense` instead of ``sample``."""

    def sense(self) -> tuple[list[Any], Any]:
        """(the bus/sensing.py samples that became available now, oldest first: their
        ``t_meas_s`` / ``t_avail_s`` on the plant's clock, s; the true signals now, with
        ``p_world_vehicle_m``, ``q_world_vehicle``, ``nu_body`` and ``f_contact_N``)."""


@dataclasses.dataclass
class StandinStats:
    samples: int = 0          #: samples published
    held: int = 0             #: of which with the plant held (before the first command)
    vehicle_commands: int = 0
    joint_commands: int = 0
    zero_commands: int = 0    #: command sets (joint efforts) that were all zero, vehicle too
    answered: int = 0         #: steps whose joint command arrived after that sample's odometry
    waited: int = 0           #: steps that waited for their answer (answer_wait_s > 0 only)
    waited_s: float = 0.0     #: the time spent waiting, s
    deadline_misses: int = 0  #: periods that overran
    #: raw navigation: messages published per ROS topic role (imu, pose, joint_states, force)
    raw: dict = dataclasses.field(default_factory=dict)
    bad: dict = dataclasses.field(default_factory=dict)
    #: odometry published -> the next joint efforts command received (the loop through the
    #: bridge keys, the adapter and the controller), s
    rtt_s: list = dataclasses.field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {"samples": self.samples, "held": self.held, "vehicle_commands": self.vehicle_commands,
                "joint_commands": self.joint_commands, "zero_commands": self.zero_commands,
                "answered": self.answered, "waited": self.waited, "waited_s": round(self.waited_s, 6),
                "deadline_misses": self.deadline_misses, "bad": dict(self.bad), "raw": dict(self.raw),
                "rtt_us": percentiles_us(self.rtt_s)}


class StandinRig:
    """``plant`` behind the ROS 2 topics of ``cfg``; :meth:`run` runs it."""

    def __init__(self, cfg: RigConfig, plant: StandinPlant, bus: BusConfig, *, truth: bool = True,
                 hold_s: float = 10.0, log_path: str | Path | None = None, answer_wait_s: float = 0.0):
        self.cfg = cfg
        self.codec = RigCodec(cfg)
        self.plant = plant
        if plant.n_joints != cfg.n_joints:
            raise ValueError(f"scenario {plant.name!r} has {plant.n_joints} joints, the rig configuration "
                             f"{cfg.n_joints} ({list(cfg.joint_names)})")
        self.period = plant.period_s
        self.n_samples = plant.n_samples
        self.hold_s = hold_s
        self.answer_wait_s = float(answer_wait_s)
        self.log_path = Path(log_path) if log_path else None
        self.stats = StandinStats()
        self._lock = threading.Lock()
        self._answer = threading.Condition(self._lock)
        self._stop = threading.Event()
        n = plant.n_joints
        self._tau_body = np.zeros(6)
        self._tau_joints = np.zeros(n)
        self._any_nonzero = False
        self._awaiting: float | None = None  # perf_counter of the last odometry not yet answered
        self._answered = False
        self._nonzero_answer = False
        self._raw: list[Any] = []
        self.node = BusNode(dataclasses.replace(bus, robot=cfg.robot))
        try:
            s = self.node.session
            t = cfg.topics

            def pub(topic: str) -> Any:
                p = s.declare_publisher(topic[1:], congestion_control=zenoh.CongestionControl.BLOCK,
                                        priority=zenoh.Priority.REAL_TIME, express=True)
                self._raw.append(p)
                return p

            self.raw_navigation = cfg.navigation.source == "raw"
            if self.raw_navigation and not callable(getattr(plant, "sense", None)):
                raise ValueError(f'[navigation] source = "raw" needs a plant with real sensors (sense()); '
                                 f"{plant.name!r} has none")
            self.pub_odometry = pub(t.odometry) if t.odometry is not None else None
            self.pub_imu = pub(t.imu) if t.imu is not None else None
            self.pub_pose = pub(t.pose) if t.pose is not None else None
            self.pub_joints = pub(t.joint_states)
            self.pub_wrench = pub(t.wrench) if t.wrench is not None else None
            self.pub_cells = [pub(c) for c in t.loadcells] if t.loadcells is not None else None
            vehicle_topic = t.body_wrench if t.body_wrench is not None else t.thrusters
            assert vehicle_topic is not None
            for topic, fn in ((vehicle_topic, self._on_vehicle), (t.joint_efforts, self._on_joints)):
                self._raw.append(s.declare_subscriber(
                    topic[1:], zenoh.handlers.Callback(self._guard(topic, fn), indirect=False)))
            self.pub_truth = self.node.publisher("truth") if truth else None
            if truth:  # its true errors follow the reference the controller accepted, as the plant's
                self.node.subscribe("active_reference", plant.use_reference, inline=False)
        except BaseException:
            self.close()
            raise

    # -- commands (Zenoh's thread) ------------------------------------------------------------

    def _guard(self, topic: str, fn: Any) -> Any:
        key = topic[1:]

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                fn(self.codec.decode(key, sample.payload.to_bytes()))
            except Exception as e:  # garbage on a command topic: keep the last good command
                with self._lock:
                    self.stats.bad[topic] = n = self.stats.bad.get(topic, 0) + 1
                if reported(n):  # the node base's throttle (bus/node.py); said on stderr, not the bus
                    print(f"standin-rig: {topic}: dropped {n} bad command(s): "
                          f"{type(e).__name__}: {e}", file=sys.stderr, flush=True)

        return on_sample

    def _on_vehicle(self, msg: Any) -> None:
        if self.cfg.topics.body_wrench is not None:
            tau = ros_to_body_wrench(msg, self.cfg)
        else:
            tau = thrusters_to_body_wrench(msg, self.cfg)
        with self._lock:
            self._tau_body = tau
            self.stats.vehicle_commands += 1

    def _on_joints(self, msg: Any) -> None:
        tau = ros_to_joint_efforts(msg, self.cfg)
        now = time.perf_counter()
        with self._lock:
            self._tau_joints = tau
            self.stats.joint_commands += 1
            zero = not np.any(tau) and not np.any(self._tau_body)
            if zero:
                self.stats.zero_commands += 1
            else:
                self._any_nonzero = True
            if self._awaiting is not None:
                self.stats.rtt_s.append(now - self._awaiting)
                self._awaiting = None
                self._answered = True
            if not zero:
                self._nonzero_answer = True
                self._answer.notify_all()

    # -- the loop -----------------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            self._answer.notify_all()

    def close(self) -> None:
        while self._raw:
            obj = self._raw.pop()
            try:
                obj.undeclare()
            except Exception:
                pass
        node = getattr(self, "node", None)
        if node is not None:
            node.close()

    def wait_for_adapter(self, timeout_s: float = 10.0) -> bool:
        """Wait until something subscribes to every topic we publish (the adapter, through the
        bridge): samples published before that are lost."""
        pubs = [self.pub_odometry, self.pub_imu, self.pub_pose, self.pub_joints, self.pub_wrench,
                *(self.pub_cells or [])]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(_matching(p) for p in pubs if p is not None):
                return True
            time.sleep(0.005)
        return False

    def _publish(self, k: int, stamp_ns: int, meas: Any) -> None:
        cfg, enc = self.cfg, self.codec.encode
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        js = arrays_to_joint_state(meas.q_joints_rad, meas.qd_joints_radps, cfg, frame_id="")
        _stamp(js, sec, nsec)
        self.pub_joints.put(enc(js))
        self._publish_force(meas.f_meas_N, meas.f_cells_N, sec, nsec)
        odo = vehicle_to_odometry(meas.p_world_vehicle_m, meas.q_world_vehicle, meas.nu_body, cfg)
        _stamp(odo, sec, nsec)
        data = enc(odo)
        with self._lock:
            self._awaiting = time.perf_counter()
            self._answered = False
            self._nonzero_answer = False
        self.pub_odometry.put(data)

    def _publish_force(self, f_normal_N: float, f_cells_N: Any, sec: int, nsec: int) -> None:
        """The normal force as the rig gives it: a stamped wrench, or the load cells (unstamped)."""
        cfg, enc = self.cfg, self.codec.encode
        if self.pub_wrench is not None:
            w = normal_force_to_wrench(f_normal_N, cfg)
            _stamp(w, sec, nsec)
            self.pub_wrench.put(enc(w))
        else:
            cells = f_cells_N if f_cells_N is not None else f_normal_N
            for p, m in zip(self.pub_cells, force_to_loadcells(cells, cfg)):
                p.put(enc(m))

    def _publish_raw(self, epoch0_ns: int, samples: list[Any]) -> tuple[bool, float]:
        """The raw navigation's cycle: each sample that became available, stamped with its
        ``t_meas_s`` (epoch0 + t, exact in ns), through rig/frames.py's inverses: the IMU, the
        camera's pose, the force, then the joint states last (they pace the adapter, as the
        odometry does otherwise). (whether a joint state went out, the last force, N or NaN)."""
        cfg, enc, st = self.cfg, self.codec.encode, self.stats.raw

        def stamp_of(sample: Any) -> tuple[float, int, int]:
            ns = epoch0_ns + int(round(sample.t_meas_s * 1e9))
            return ns * 1e-9, *divmod(ns, 1_000_000_000)

        def count(role: str) -> None:
            st[role] = st.get(role, 0) + 1

        joints = []
        f_last = float("nan")
        for sm in samples:
            _, sec, nsec = stamp_of(sm)
            if isinstance(sm, JointSample):
                joints.append(sm)
            elif isinstance(sm, ImuSample):
                msg = body_to_imu(sm.q_world_body, sm.omega_body_radps, sm.f_specific_body_mps2, cfg)
                _stamp(msg, sec, nsec)
                self.pub_imu.put(enc(msg))
                count("imu")
            elif isinstance(sm, CameraFix):
                msg = vehicle_to_pose(sm.p_world_vehicle_m, sm.q_world_vehicle, cfg)
                _stamp(msg, sec, nsec)
                self.pub_pose.put(enc(msg))
                count("pose")
            elif isinstance(sm, ForceSample):
                f_last = float(sm.f_normal_N)
                self._publish_force(sm.f_normal_N, sm.f_cells_N, sec, nsec)
                count("force")
            else:  # a DVL, depth or USBL sample: no topic for it in a rig configuration
                count("unpublished")
        for i, sm in enumerate(joints):
            _, sec, nsec = stamp_of(sm)
            qd = sm.qd_joints_radps
            js = arrays_to_joint_state(sm.q_joints_rad, qd if qd is not None else np.zeros(cfg.n_joints), cfg)
            if qd is None:
                js.velocity = np.zeros(0)
            _stamp(js, sec, nsec)
            data = enc(js)
            if i == len(joints) - 1:
                with self._lock:
                    self._awaiting = time.perf_counter()
                    self._answered = False
                    self._nonzero_answer = False
            self.pub_joints.put(data)
            count("joint_states")
        return bool(joints), f_last

    def _truth(self, k: int) -> None:
        """Truth of sample k, as the plant's (sim/node.py): ``sample`` = k, the console's join key
        with Telemetry.sample. It is the adapter's State.step of this k's odometry while the
        adapter publishes one State per odometry, from the first (rig/node.py: its ``conflated``
        and ``withheld`` counts say when it did not); ``t_s`` = k periods, the State's t_s."""
        if self.pub_truth is None:
            return
        try:
            t = self.plant.truth()
            self.pub_truth.put(Truth(
                robot=self.node.robot, t_s=k * self.period, seq=k, f_true_N=float(t["f_true_N"]),
                p_world_tool_m=tup(t["p_world_tool_m"]), e_true=tup(t["e_true"]),
                u_thrust_N=tup(t["u_thrust_N"]), current_world_mps=tup(t["current_world_mps"]), sample=k))
        except Exception:
            pass

    def run(self, n_samples: int | None = None) -> None:
        """Run ``n_samples`` periods (default: the plant's, the scenario's duration) or until
        ``stop()``."""
        plant = self.plant
        n_samples = self.n_samples if n_samples is None else n_samples
        T = self.period
        period_ns = int(round(T * 1e9))
        epoch0_ns = time.time_ns()
        log = open(self.log_path, "w", buffering=1 << 20) if self.log_path else None
        n = plant.n_joints
        raw = self.raw_navigation
        if log is not None:
            log.write(",".join(["k", "t_s", "wall_s", "held", "fresh", "f_true_N", "f_meas_N",
                                *[f"tau_{i + 1}" for i in range(6 + n)],
                                # raw navigation: this sample's stamp and the vehicle's true pose
                                *(["stamp_ns", "p_x_m", "p_y_m", "p_z_m", "q_w", "q_x", "q_y", "q_z",
                                   "u_mps", "v_mps", "w_mps"] if raw else [])]) + "\n")
        held = True
        t_hold_end = time.monotonic() + self.hold_s
        step_budget = 3e-4  # how early to start the step before the period ends (measured below)
        wall0 = time.monotonic()
        k = 0
        try:
            while k < n_samples and not self._stop.is_set():
                if raw:
                    samples, true = plant.sense()
                    f_true_N = float(true.f_contact_N)
                    paced, f_meas = self._publish_raw(epoch0_ns, samples)
                else:
                    meas, f_true_N = plant.sample()
                    self._publish(k, epoch0_ns + k * period_ns, meas)
                    paced, f_meas = True, float(meas.f_meas_N)
                self._truth(k)
                self.stats.samples = k + 1
                t_next = wall0 + (k + 1) * T
                _sleep_until(t_next - step_budget)
                with self._lock:
                    if self.answer_wait_s > 0 and not held and paced and not self._nonzero_answer:
                        t_w = time.perf_counter()
                        self._answer.wait_for(lambda: self._nonzero_answer or self._stop.is_set(),
                                              self.answer_wait_s)
                        self.stats.waited += 1
                        self.stats.waited_s += time.perf_counter() - t_w
                    tau = np.concatenate([self._tau_body, self._tau_joints])
                    fresh = self._answered
                    nonzero = self._any_nonzero
                if held and (nonzero or time.monotonic() >= t_hold_end):
                    held = False
                t0 = time.perf_counter()
                if held:
                    self.stats.held += 1
                    plant.hold()  # held in place, time goes on
                    applied = np.zeros(6 + n)
                else:
                    plant.step(tau)
                    applied = tau
                    self.stats.answered += bool(fresh)
                step_budget = min(0.5 * T, max(step_budget * 0.9, 1.5 * (time.perf_counter() - t0) + 1e-4))
                if log is not None:
                    extra = ""
                    if raw:
                        pose = [*np.asarray(true.p_world_vehicle_m, dtype=float), *np.asarray(true.q_world_vehicle, dtype=float),
                                *np.asarray(true.nu_body, dtype=float)[:3]]
                        extra = f",{epoch0_ns + k * period_ns}," + ",".join(f"{v:.12g}" for v in pose)
                    log.write(f"{k},{k * T:.9g},{time.monotonic():.6f},{int(held)},{int(fresh)},"
                              f"{float(f_true_N):.9g},{f_meas:.9g},"
                              + ",".join(f"{v:.9g}" for v in applied) + extra + "\n")
                k += 1
                late = time.monotonic() - t_next
                if late > 0:
                    self.stats.deadline_misses += 1
                    if late > T:  # do not try to catch a backlog up
                        wall0 += late
                else:
                    _sleep_until(t_next)
        finally:
            if log is not None:
                log.close()


def _matching(pub: Any) -> bool:
    status = pub.matching_status
    return bool(getattr(status, "matching", status))


def _stamp(msg: Any, sec: int, nsec: int) -> None:
    stamp = msg.header.stamp
    msg.header.stamp = type(stamp)(sec=sec, nanosec=nsec)


def _sleep_until(t_wall: float) -> None:
    left = t_wall - time.monotonic()
    if left > 0:
        time.sleep(left)


# ----------------------------------------------------------------------------------------------
# the process


def run_standin(cfg: RigConfig, plant: StandinPlant, bus: BusConfig, *, truth: bool = True, hold_s: float = 10.0,
                log_path: str | None = None, answer_wait_s: float = 0.0, wait_s: float = 10.0,
                stream=sys.stdout) -> int:
    """``uvms standin-rig``: ``plant`` behind the rig's topics until its duration ends or SIGINT /
    SIGTERM; prints what it counted as one JSON line (``standin-rig: {...}``)."""
    rig = StandinRig(cfg, plant, bus, truth=truth, hold_s=hold_s, log_path=log_path,
                     answer_wait_s=answer_wait_s)

    on_stop_signals(rig.stop)
    try:
        if not rig.wait_for_adapter(wait_s):
            print(f"standin-rig: nobody subscribed to the rig's topics after {wait_s:g} s; publishing anyway",
                  file=sys.stderr, flush=True)
        print(f"standin-rig: scenario {plant.name}, {rig.n_samples} samples at "
              f"{1.0 / rig.period:.0f} Hz, robot {cfg.robot}", file=stream, flush=True)
        rig.run()
    finally:
        rig.close()
        print("standin-rig: " + json.dumps(rig.stats.summary()), file=stream, flush=True)
    return 0
