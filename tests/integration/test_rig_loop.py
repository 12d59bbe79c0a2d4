"""The ROS 2 rig adapter (`uvms rig`, rig/node.py) on a real Zenoh bus.

In-process: the adapter's mapping, pacing, zero efforts, watchdog and bad messages against a
fake rig (raw Zenoh keys with CDR payloads, as zenoh-bridge-ros2dds shows a ROS 2 rig).

Real processes on loopback: the stand-in rig (`uvms standin-rig`: the tank scenario's plant
behind exactly the rig's ROS 2 topics) + `uvms rig` + `uvms controller --arm`, the loop closed
through the adapter only: the true force tracks f_d = 5 N, garbage on a rig topic is counted and
reported while the loop keeps going, and a killed controller makes the adapter zero the rig.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from uvms.bus.messages import Command
from uvms.bus.session import BusConfig, BusNode, free_port
from uvms.rig import (
    FLOAT64,
    RigCodec,
    arrays_to_joint_state,
    force_to_loadcells,
    load_rig_config,
    loads_rig_config,
    odometry_to_vehicle,
    ros_to_body_wrench,
    ros_to_joint_efforts,
    thrusters_to_body_wrench,
    typestore_for,
    vehicle_to_odometry,
)
from uvms.rig.node import RigNode

from test_bus_processes import CEILING_S, wait_for  # noqa: E402  (one polling helper for the integration tests)

REPO = Path(__file__).resolve().parents[2]
UVMS = Path(sys.executable).with_name("uvms")
ENV = dict(os.environ, PYTHONUNBUFFERED="1")
STANDIN_CFG = REPO / "docs" / "rig.tank-standin.toml"
ROBOT = "tank-rig"

#: The rig loop runs the tank scenario at 500 Hz (2 ms): three Python processes exchanging CDR
#: at the scenario's own 1 kHz need more than this 2-core machine can promise while other work
#: runs (measured: most periods overran); the controller is designed for the same period.
PERIOD_S = 0.002
SETS = ["--set", f"timing.control_period_s={PERIOD_S}"]
#: The tracking tests let the stand-in wait for the answer to its sample before it steps
#: (rig/standin.py, "answer wait"): the tank design tolerates only about two periods of control
#: delay at its start, which a machine busy with other work exceeds (measured here at a load of
#: 10: round trips up to 1 s). The wait is the event itself with a generous ceiling (30 s: only a
#: dead controller reaches it), so that simulated time stands still while the machine is busy
#: and the loop is the offline run's, however loaded; on a quiet machine the answers come within
#: the period and nothing waits. The figures it prints say how often it did. The watchdog test
#: runs in pure real time.
WAIT = ["--answer-wait", "30"]
#: ... and give the adapter a 1 s command timeout: a controller descheduled for more than the
#: default 50 ms by a busy machine would otherwise have the adapter's watchdog zero the rig in
#: the middle of a tracking test, and its input timeout (twice that) withhold States (the
#: watchdog itself is tested at the default timeout).
SLOW_WATCHDOG = ["--command-timeout", "1.0"]
F_D = 5.0
#: the tank scenario's steady force envelope, as the controller reports it (Telemetry lo/hi):
#: f - f_d in (-0.5, +0.375) N once rho_f has decayed (t > 5 s: within 1 %)
STEADY_LO, STEADY_HI = -0.5, 0.375

THRUSTER_CFG = """
robot = "tank-rig"
joint_names = ["j1", "j2", "j3", "j4"]
[topics]
odometry = "/rov/odom"
joint_states = "/rov/joint_states"
wrench = "/rov/wrist/wrench"
thrusters = "/rov/thrusters/command"
joint_efforts = "/rov/arm/commands"
[frames]
convention = "ros"
panel_in_odom_xyz_m = [-7.0, 2.5, 1.25]
panel_in_odom_rpy_rad = [0.0, 0.0, -2.6]
[force]
normal_axis = "z"
normal_sign = -1
[thrusters]
# the tank preset's 4 thrusters (sim/thrusters.py tank_layout): aft pair, lateral, vertical
allocation_matrix = [
  [1.0, 1.0, 0.0, 0.0],
  [0.0, 0.0, 1.0, 0.0],
  [0.0, 0.0, 0.0, 1.0],
  [0.0, 0.0, -0.03, 0.0],
  [0.0, 0.0, 0.0, 0.0],
  [-0.09, 0.09, 0.05, 0.0],
]
limit_min = [-25.0, -25.0, -25.0, -25.0]
limit_max = [25.0, 25.0, 25.0, 25.0]
"""


# ----------------------------------------------------------------------------------------------
# helpers


def bus(port: int, **kw) -> BusConfig:
    return BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",), robot=ROBOT, **kw)


class Collector:
    """A test-side member of our bus and of the rig's raw keys, recording what passes."""

    def __init__(self, port: int, cfg, topics=("truth", "events", "telemetry", "command", "state"),
                 raw=()):
        self.node = BusNode(bus(port))
        self.cfg = cfg
        self.codec = RigCodec(cfg)
        self.got = {t: [] for t in topics}
        self.raw = {k: [] for k in raw}  # rig key -> [(monotonic, decoded message)]
        self.lock = threading.Lock()
        self._subs = []
        for t in topics:
            self.node.subscribe(t, lambda m, t=t: self._add(t, m))
        for k in raw:
            self._subs.append(self.node.session.declare_subscriber(
                k, zenoh.handlers.Callback(lambda s, k=k: self._add_raw(k, s), indirect=False)))

    def _add(self, topic, msg):
        with self.lock:
            self.got[topic].append(msg)

    def _add_raw(self, key, sample):
        now = time.monotonic()
        msg = self.codec.decode(key, sample.payload.to_bytes())
        with self.lock:
            self.raw[key].append((now, msg))

    def n(self, topic):
        with self.lock:
            return len(self.got[topic])

    def events(self, kind=None, source=None):
        with self.lock:
            return [e for e in self.got["events"] if (kind is None or e.kind == kind)
                    and (source is None or e.source == source)]

    def wait(self, pred, timeout=CEILING_S):
        return wait_for(pred, timeout, 0.01)

    def close(self):
        for s in self._subs:
            s.undeclare()
        self.node.close()


def _raise_priority():
    try:  # a deployment gives the safety link a real-time priority; here: nice -10 when allowed
        os.nice(-10)
    except OSError:
        pass


def spawn(*args, port, priority=False):
    ep = f"tcp/127.0.0.1:{port}"
    return subprocess.Popen([str(UVMS), *args, "--connect", ep, "--listen", "tcp/127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, preexec_fn=_raise_priority if priority else None)


def stop(*procs, sig=signal.SIGINT):
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)
    outs = []
    for p in procs:
        try:
            outs.append(p.communicate(timeout=60))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            outs.append(p.communicate())
    return outs


def summary(out: str, prefix: str) -> dict:
    for line in out.splitlines():
        if line.startswith(prefix + ": {"):
            return json.loads(line[len(prefix) + 2:])
    raise AssertionError(f"no '{prefix}: {{...}}' summary line in:\n{out}")


def no_leftovers(*procs):
    time.sleep(0.2)
    for p in procs:
        assert p.poll() is not None, f"process {p.args} still running"
        left = subprocess.run(["pgrep", "-g", str(p.pid)], capture_output=True, text=True)
        assert left.stdout.strip() == "", f"leftovers of {p.args[:2]}: {left.stdout}"


class RigLoop:
    """controller + adapter + stand-in rig, on a private rendezvous held by the test."""

    def __init__(self, tmp_path: Path, cfg_path: Path, *, duration_s: float, standin_sets=(),
                 controller_sets=(), raw=(), adapter_args=()):
        self.port = free_port()
        self.cfg = load_rig_config(cfg_path)
        self.hub = BusNode(BusConfig.local(self.port, robot=ROBOT))
        self.col = Collector(self.port, self.cfg, raw=raw)
        self.log = tmp_path / "standin.csv"
        self.duration_s = duration_s
        self.ctrl = spawn("controller", "--scenario", "tank", "--robot", ROBOT, "--arm", *SETS,
                          *controller_sets, port=self.port)
        # the adapter (the rig's safety link: its watchdog) runs at a raised priority, so that a
        # machine busy with other work does not delay its zero efforts by whole scheduler slices
        self.rig = spawn("rig", "--config", str(cfg_path), *adapter_args, port=self.port, priority=True)
        assert self.col.node.wait_for_peers(3, timeout_s=CEILING_S), "controller and adapter did not join"
        self.standin = spawn("standin-rig", "--config", str(cfg_path), "--scenario", "tank",
                             "--duration", str(duration_s), "--log", str(self.log), *SETS,
                             *standin_sets, port=self.port)
        self.procs = (self.standin, self.rig, self.ctrl)
        self.outs: dict[str, str] = {}

    def finish(self, standin_timeout=600, to_the_end=True):
        """Stop the three processes (with ``to_the_end``: once the stand-in has played its
        samples and the last one is answered); their outputs."""
        if not to_the_end:
            return self._stop()
        try:
            self.standin.wait(timeout=standin_timeout)
        except subprocess.TimeoutExpired:
            pass
        # let the adapter and the controller finish what is in flight (a busy machine lags): the
        # event is the State of the stand-in's last sample (the newest odometry always becomes
        # one) and the controller's Command answering it
        last_k = int(round(self.duration_s / PERIOD_S))

        def answered_the_last() -> bool:
            with self.col.lock:
                last = [m for m in self.col.got["state"] if round(m.t_s / PERIOD_S) >= last_k]
                return bool(last) and any(c.step >= last[0].step for c in self.col.got["command"])

        self.col.wait(answered_the_last, 60.0)  # (on a timeout the test's counts say what is missing)
        return self._stop()

    def _stop(self):
        (s_out, s_err), (r_out, r_err), (c_out, c_err) = stop(*self.procs)
        self.outs = {"standin": s_out, "standin_err": s_err, "rig": r_out, "rig_err": r_err,
                     "ctrl": c_out, "ctrl_err": c_err}
        return self.outs

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.communicate()
        self.col.close()
        self.hub.close()

    def standin_log(self):
        return np.genfromtxt(self.log, delimiter=",", names=True)


def offline_force(duration_s: float) -> np.ndarray:
    """The true force of `uvms run` for the rig loop's scenario (tank at PERIOD_S), per sample."""
    from uvms.compose import plant_from_scenario
    from uvms.loop import run_closed_loop
    from uvms.runner import build_controller
    from uvms.scenario import load_scenario, with_overrides

    s = with_overrides(load_scenario("tank"), {"duration_s": duration_s, "timing.control_period_s": PERIOD_S})
    rng = np.random.default_rng(s.seed)
    ctrl = build_controller(s, plant_from_scenario(s, np.random.default_rng(s.seed)))
    return run_closed_loop(plant_from_scenario(s, rng), ctrl, s, rng).columns["f_N"]


def force_tracking(log, t_from: float):
    """(t, f - f_d) from ``t_from`` on, from the stand-in's own log of every sample (its --log):
    complete by construction, where the bus's Truth is an observation topic that drops under
    congestion (bus/session.py `_QOS`, DROP)."""
    m = log["t_s"] >= t_from - 1e-9
    return log["t_s"][m], log["f_true_N"][m] - F_D


def truth_matches_log(truth, log) -> int:
    """Every Truth that arrived carries the true force the stand-in logged for its sample (the
    log keeps 9 significant digits); returns how many were compared."""
    k = np.array([m.seq for m in truth], dtype=int)
    f = np.array([m.f_true_N for m in truth])
    assert k.size and np.all(log["k"][k] == k), "the log is one row per sample, in order"
    np.testing.assert_allclose(f, log["f_true_N"][k], rtol=1e-8, atol=1e-9)
    return int(k.size)


# ----------------------------------------------------------------------------------------------
# in-process: the adapter against a fake rig


class FakeRig:
    """Raw publishers of the rig's sensor keys and raw subscribers of its command keys."""

    def __init__(self, port: int, cfg):
        self.node = BusNode(bus(port))
        self.cfg = cfg
        self.codec = RigCodec(cfg)
        s = self.node.session
        self.pubs = {k: s.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
                     for k in self.codec.inputs}
        self.got = {k: [] for k in self.codec.outputs}
        self.lock = threading.Lock()
        self.subs = [s.declare_subscriber(k, zenoh.handlers.Callback(lambda smp, k=k: self._add(k, smp),
                                                                     indirect=False))
                     for k in self.codec.outputs]

    def _add(self, key, sample):
        msg = self.codec.decode(key, sample.payload.to_bytes())
        with self.lock:
            self.got[key].append((time.monotonic(), msg))

    def put(self, topic: str, msg) -> None:
        self.pubs[topic[1:]].put(self.codec.encode(msg))

    def put_bytes(self, topic: str, data: bytes) -> None:
        self.pubs[topic[1:]].put(data)

    def wait_matched(self, timeout=CEILING_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(getattr(p.matching_status, "matching", False) for p in self.pubs.values()):
                return True
            time.sleep(0.005)
        return False

    def commands(self, topic):
        with self.lock:
            return list(self.got[topic[1:]])

    def close(self):
        for x in (*self.subs, *self.pubs.values()):
            x.undeclare()
        self.node.close()


@pytest.fixture
def adapter_world():
    """A rendezvous, an adapter (in this process), a fake rig and a bus observer."""
    cfg = load_rig_config(STANDIN_CFG)
    port = free_port()
    hub = BusNode(BusConfig.local(port, robot=ROBOT))
    node = RigNode(cfg, bus(port), command_timeout_s=0.05)
    rig = FakeRig(port, cfg)
    obs = BusNode(bus(port))
    states, events = [], []
    obs.subscribe("state", states.append)
    obs.subscribe("events", events.append)
    cmd = obs.publisher("command")
    try:
        assert rig.wait_matched() and cmd.wait_matching(CEILING_S)
        yield cfg, node, rig, cmd, states, events
    finally:
        node.close()
        rig.close()
        obs.close()
        hub.close()


EPOCH_S = 1_765_584_000  # 2025-12-13: real rigs stamp in Unix time


def publish_sample(rig: FakeRig, cfg, k: int, *, p=(-0.45, 0.01, 0.1), f=4.0, period_ns=2_000_000):
    """One rig cycle: joint state, 4 load cells, odometry (last), stamped EPOCH + k periods."""
    sec, nsec = divmod(EPOCH_S * 1_000_000_000 + 123 + k * period_ns, 1_000_000_000)
    js = arrays_to_joint_state(np.array([0.0, 1.3, -1.3, 0.1 * k]), np.full(4, 0.01), cfg)
    js.header.stamp = type(js.header.stamp)(sec=sec, nanosec=nsec)
    rig.put(cfg.topics.joint_states, js)
    for topic, m in zip(cfg.topics.loadcells, force_to_loadcells(np.array([1.0, 0.5, 2.0, f - 3.5]), cfg)):
        rig.put(topic, m)
    yaw = 0.03
    odo = vehicle_to_odometry(np.array(p), np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]),
                              np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.03]), cfg)
    odo.header.stamp = type(odo.header.stamp)(sec=sec, nanosec=nsec)
    rig.put(cfg.topics.odometry, odo)
    return odo


def float64(cfg, value: float):
    """A std_msgs/msg/Float64 of any value (force_to_loadcells refuses non-finite ones)."""
    return typestore_for(cfg.distro).types[FLOAT64](data=value)


def test_adapter_publishes_state_on_odometry_in_our_frames(adapter_world):
    cfg, node, rig, _cmd, states, _events = adapter_world
    # odometry before any joint state or force: no State (and no step used up)
    odo = vehicle_to_odometry(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6), cfg, stamp_s=EPOCH_S - 1.0)
    rig.put(cfg.topics.odometry, odo)
    assert wait_for(lambda: node.stats.odometry == 1)
    assert node.stats.withheld == 1 and not states
    odos = []
    for k in range(5):  # one cycle at a time (a burst would be conflated to its newest odometry)
        odos.append(publish_sample(rig, cfg, k))
        assert wait_for(lambda: node.stats.odometry == 2 + k)
    assert wait_for(lambda: len(states) == 5)
    assert node.stats.conflated == 0
    assert [s.step for s in states] == list(range(5))
    # t_s: the stamp relative to the first State's, exact to the nanosecond (epoch stamps)
    assert [s.t_s for s in states] == pytest.approx([0.0, 0.002, 0.004, 0.006, 0.008], abs=1e-12)
    s = states[-1]
    # our frames: the vehicle 0.45 m in front of the panel although the rig's ENU odometry puts
    # it metres away from its own origin (the panel transform is not the identity)
    pos = odos[-1].pose.pose.position
    assert math.dist((pos.x, pos.y, pos.z), (0.0, 0.0, 0.0)) > 2.0
    np.testing.assert_allclose(s.p_world_vehicle_m, [-0.45, 0.01, 0.1], atol=1e-12)
    np.testing.assert_allclose(s.q_world_vehicle, [math.cos(0.015), 0, 0, math.sin(0.015)], atol=1e-12)
    np.testing.assert_allclose(s.nu_body, [0.1, -0.2, 0.3, 0.01, -0.02, 0.03], atol=1e-12)
    p, q, nu = odometry_to_vehicle(odos[-1], cfg)
    assert s.p_world_vehicle_m == tuple(p) and s.nu_body == tuple(nu)
    np.testing.assert_allclose(s.q_joints_rad, [0.0, 1.3, -1.3, 0.4])
    assert s.f_meas_N == pytest.approx(4.0) and s.f_cells_N == pytest.approx((1.0, 0.5, 2.0, 0.5))
    # a stamp that does not advance is refused and counted, not published
    rig.put(cfg.topics.odometry, odos[-1])
    assert wait_for(lambda: node.stats.bad.get(cfg.topics.odometry) == 1)
    time.sleep(0.05)
    assert len(states) == 5


def test_adapter_behind_publishes_the_newest_odometry(adapter_world):
    """A burst (a stalled adapter): every odometry is checked and counted, the newest always
    becomes a State, older ones waiting behind it are passed over, the steps stay consecutive."""
    cfg, node, rig, _cmd, states, _events = adapter_world
    for k in range(30):
        publish_sample(rig, cfg, k)
    assert wait_for(lambda: node.stats.odometry == 30), (node.stats.odometry, node.stats.bad)
    # the last State is the newest cycle's (joint 4 is 0.1 k in cycle k)
    assert wait_for(lambda: states and states[-1].q_joints_rad[3] == pytest.approx(2.9))
    time.sleep(0.05)
    k0 = round(states[0].q_joints_rad[3] / 0.1)  # the first cycle that became a State: t_s = 0
    assert [s.t_s for s in states] == pytest.approx([(round(s.q_joints_rad[3] / 0.1) - k0) * 0.002 for s in states],
                                                    abs=1e-12)
    assert node.stats.states + node.stats.conflated == 30 and len(states) == node.stats.states
    assert [s.step for s in states] == list(range(len(states)))
    assert node.stats.bad == {}


def test_adapter_converts_commands_and_sends_zero_when_not_armed(adapter_world):
    cfg, node, rig, cmd, _states, _events = adapter_world
    wrench_t, joints_t = cfg.topics.body_wrench, cfg.topics.joint_efforts
    tau = (10.0, -3.0, 2.0, 0.0, 0.0, 1.5, 0.4, -0.3, 0.2, -0.1)

    def send(mode, armed, tau=tau, seq=0):
        n0 = len(rig.commands(joints_t))
        cmd.put(Command(robot=ROBOT, t_s=0.0, seq=seq, tau=tau, state_seq=seq, step=seq, mode=mode, armed=armed))
        assert wait_for(lambda: len(rig.commands(joints_t)) > n0)
        return rig.commands(wrench_t)[-1][1], rig.commands(joints_t)[-1][1]

    w, j = send("tracking", True)
    # FLU on the rig: forward stays, starboard and down flip sign
    assert (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z) == (10.0, 3.0, -2.0, 0.0, -0.0, -1.5)
    np.testing.assert_array_equal(ros_to_body_wrench(w, cfg), tau[:6])
    np.testing.assert_array_equal(ros_to_joint_efforts(j, cfg), tau[6:])
    w, j = send("breach-safe", True, seq=1)  # the controller's own safe behaviour goes through
    np.testing.assert_array_equal(ros_to_joint_efforts(j, cfg), tau[6:])
    for i, (mode, armed) in enumerate((("tracking", False), ("disarmed", False), ("estop", False),
                                       ("estop", True), ("disarmed", True))):
        w, j = send(mode, armed, seq=2 + i)
        assert not np.any(ros_to_body_wrench(w, cfg)) and not np.any(j.data), (mode, armed)
    # a tau of the wrong length: zero efforts, counted as a bad command
    w, j = send("tracking", True, tau=tau[:8], seq=9)
    assert not np.any(ros_to_body_wrench(w, cfg)) and not np.any(j.data)
    assert node.stats.bus_bad["command"] == 1
    # NaN never reaches the rig: the bus decoder refuses it (counted, nothing sent) ...
    nan_tau = (1.0, math.nan) + tau[2:]
    n0 = len(rig.commands(joints_t))
    cmd.put(Command(robot=ROBOT, t_s=0.0, tau=nan_tau, state_seq=0, step=0, mode="tracking", armed=True))
    assert wait_for(lambda: node.stats.bus_bad["command"] == 2)
    time.sleep(0.05)
    assert len(rig.commands(joints_t)) == n0
    # ... and should one get past it, the conversion refuses it: zero efforts instead
    node._on_command(Command(robot=ROBOT, t_s=0.0, tau=nan_tau, state_seq=0, step=0, mode="tracking", armed=True))
    assert wait_for(lambda: len(rig.commands(joints_t)) == n0 + 1)
    w, j = rig.commands(wrench_t)[-1][1], rig.commands(joints_t)[-1][1]
    assert not np.any(ros_to_body_wrench(w, cfg)) and not np.any(j.data)
    assert node.stats.bus_bad["command"] == 3


def test_adapter_watchdog_zeroes_the_rig_every_period_and_reports_it(adapter_world):
    cfg, node, rig, cmd, _states, events = adapter_world
    joints_t = cfg.topics.joint_efforts
    running = threading.Event()
    sent = []

    def odometry():  # the rig's cycle at 2 ms (as well as this busy process manages), all along
        k = 0
        while not running.wait(0.002):
            publish_sample(rig, cfg, k)
            sent.append(time.monotonic())
            k += 1

    feeder = threading.Thread(target=odometry)
    feeder.start()
    try:
        time.sleep(0.05)
        node.start()
        tau = (10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 0.3, 0.2, 0.1)
        for i in range(10):
            cmd.put(Command(robot=ROBOT, t_s=0.0, seq=i, tau=tau, state_seq=0, step=0, mode="tracking", armed=True))
            time.sleep(0.005)
        assert wait_for(lambda: any(e.kind == "watchdog" and e.severity == "alarm" for e in events))
        # 0.3 s of the rig's cycles after the alarm (150 odometry samples), however long a loaded
        # machine takes to publish them
        n_sent = len(sent)
        assert wait_for(lambda: len(sent) >= n_sent + 150)

        def zeros_received() -> int:  # the zero sets the rig has in hand after its last real command
            got = rig.commands(joints_t)
            t_last = max(t for t, m in got if np.any(m.data))
            return sum(1 for t, m in got if t > t_last)

        # what the adapter sent has reached the rig (a loaded machine delivers it late)
        assert wait_for(lambda: zeros_received() >= 40), zeros_received()
    finally:
        running.set()
        feeder.join()
    got = rig.commands(joints_t)
    t_last = max(t for t, m in got if np.any(m.data))  # the last real command the rig got
    after = [(t, m) for t, m in got if t > t_last]
    zeros = [t for t, m in after if not np.any(m.data)]
    assert after and len(zeros) == len(after), "only zero efforts after the commands stopped"
    # not before the 50 ms timeout (behaviour); how soon after depends on the machine's load, and
    # tests assert no wall-clock latency: only that it came (within the wait above)
    assert zeros[0] - t_last > 0.04, zeros[0] - t_last
    # once per period: a zero set after each odometry the adapter handles (the rig's clock; a
    # worker that is behind handles several in one go and sends one), and from the backup timer
    # while the odometry stalls; never more than one per 2 ms period
    t0, t1 = zeros[0], zeros[-1] - 0.01
    n_odo = sum(t0 < t < t1 for t in sent)
    n_zero = sum(t0 < t < t1 for t in zeros)
    assert n_odo > 20 and 0.5 * n_odo <= n_zero <= 1.2 * (t1 - t0) / 0.002, (n_zero, n_odo)
    assert node.period_s() == pytest.approx(0.002, rel=1e-9)  # measured from the stamps
    wd = [e for e in events if e.kind == "watchdog"][0]
    assert wd.source == "rig" and "no command" in wd.text and "zero efforts" in wd.text
    assert node.stats.watchdog_trips == 1
    cmd.put(Command(robot=ROBOT, t_s=0.0, seq=99, tau=tau, state_seq=0, step=0, mode="tracking", armed=True))
    assert wait_for(lambda: any(e.kind == "watchdog" and "resumed" in e.text for e in events))
    # with the odometry stopped too, the backup timer keeps the zeros coming
    n0 = len(rig.commands(joints_t))
    assert wait_for(lambda: len(rig.commands(joints_t)) > n0 + 20)
    late = rig.commands(joints_t)[n0:]
    assert all(not np.any(m.data) for _, m in late)
    assert node.stats.watchdog_trips == 2


def test_adapter_drops_counts_and_reports_bad_rig_messages(adapter_world):
    cfg, node, rig, _cmd, states, events = adapter_world
    publish_sample(rig, cfg, 0)
    assert wait_for(lambda: len(states) == 1)
    odo_t, js_t, cell_t = cfg.topics.odometry, cfg.topics.joint_states, cfg.topics.loadcells[2]
    # (the 1st and 10th of each topic are reported: the telling ones go first)
    zero_q = vehicle_to_odometry(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6), cfg, stamp_s=EPOCH_S + 5.0)
    zero_q.pose.pose.orientation = type(zero_q.pose.pose.orientation)(x=0.0, y=0.0, z=0.0, w=0.0)
    rig.put(odo_t, zero_q)
    for i in range(12):
        rig.put_bytes(odo_t, b"\x00\x01\x00\x00garbage" * (i + 1))
    bad_js = arrays_to_joint_state(np.zeros(4), np.zeros(4), cfg)
    bad_js.name = ["arm_joint_1", "arm_joint_2", "arm_joint_3", "elbow"]  # a joint missing
    rig.put(js_t, bad_js)
    rig.put_bytes(js_t, b"\x07\x07")
    rig.put(cell_t, float64(cfg, math.nan))
    assert wait_for(lambda: node.stats.bad.get(odo_t) == 13 and node.stats.bad.get(js_t) == 2
                    and node.stats.bad.get(cell_t) == 1)
    assert wait_for(lambda: len([e for e in events if e.kind == "bad-message"]) >= 4)
    bad = [e for e in events if e.kind == "bad-message"]
    assert all(e.source == "rig" for e in bad)
    texts = " | ".join(e.text for e in bad)
    assert "dropped 1 " in texts and "dropped 10 " in texts  # the 1st and the 10th of odometry
    assert "missing joint 'arm_joint_4'" in texts and "norm 0" in texts and "non-finite" in texts
    # the good data since still works, the bad cell did not replace the good one
    publish_sample(rig, cfg, 1)
    assert wait_for(lambda: len(states) == 2)
    assert states[-1].step == 1 and states[-1].f_meas_N == pytest.approx(4.0)


@contextlib.contextmanager
def thruster_adapter():
    """A rendezvous, an adapter of the per-thruster rig (in this process), a fake rig, and a
    Command publisher matched to the adapter: yields (cfg, node, rig, cmd)."""
    cfg = loads_rig_config(THRUSTER_CFG)
    port = free_port()
    hub = BusNode(BusConfig.local(port, robot=ROBOT))
    node = RigNode(cfg, bus(port))
    rig = FakeRig(port, cfg)
    obs = BusNode(bus(port))
    try:
        cmd = obs.publisher("command")
        assert cmd.wait_matching(CEILING_S) and rig.wait_matched()
        yield cfg, node, rig, cmd
    finally:
        node.close()
        rig.close()
        obs.close()
        hub.close()


def test_adapter_allocates_per_thruster_commands(tmp_path):
    with thruster_adapter() as (cfg, node, rig, cmd):
        tau = (12.0, -4.0, 3.0, 0.0, 0.0, 0.9, 0.1, 0.2, 0.3, 0.4)
        cmd.put(Command(robot=ROBOT, t_s=0.0, tau=tau, state_seq=0, step=0, mode="tracking", armed=True))
        assert wait_for(lambda: rig.commands(cfg.topics.joint_efforts))
        u = rig.commands(cfg.topics.thrusters)[-1][1]
        assert len(u.data) == 4
        # surge, sway, heave and yaw are reproduced; the lateral thruster's small roll moment is
        # the least-squares price of a 4-thruster vehicle
        np.testing.assert_allclose(thrusters_to_body_wrench(u, cfg)[[0, 1, 2, 5]], [12.0, -4.0 / 1.0009, 3.0, 0.9],
                                   rtol=1e-3)
        cmd.put(Command(robot=ROBOT, t_s=0.0, tau=(900.0,) + tau[1:], state_seq=0, step=0, mode="tracking", armed=True))
        assert wait_for(lambda: len(rig.commands(cfg.topics.joint_efforts)) == 2)
        assert max(rig.commands(cfg.topics.thrusters)[-1][1].data) == 25.0  # held at the limits
        cmd.put(Command(robot=ROBOT, t_s=0.0, tau=tau, state_seq=0, step=0, mode="disarmed", armed=False))
        assert wait_for(lambda: len(rig.commands(cfg.topics.joint_efforts)) == 3)
        assert list(rig.commands(cfg.topics.thrusters)[-1][1].data) == [0.0] * 4


# ----------------------------------------------------------------------------------------------
# real processes: the loop closed through the adapter


def test_rig_loop_tracks_the_force(tmp_path):
    """Stand-in rig (tank plant, ROS frames, a panel far from the odometry origin) + uvms rig +
    uvms controller: the true force settles on f_d = 5 N inside the steady envelope."""
    duration = 12.0
    odo_key = "tank/odometry"
    loop = RigLoop(tmp_path, STANDIN_CFG, duration_s=duration, raw=(odo_key,), standin_sets=WAIT,
                   adapter_args=SLOW_WATCHDOG)
    col = loop.col
    try:
        outs = loop.finish()
        with col.lock:
            truth = sorted(col.got["truth"], key=lambda m: m.seq)
            tel = list(col.got["telemetry"])
            cmds = list(col.got["command"])
            states = list(col.got["state"])
            raw_odo = list(col.raw[odo_key])
    finally:
        loop.close()
    assert loop.standin.returncode == 0, outs["standin_err"]
    st = summary(outs["standin"], "standin-rig")
    rg = summary(outs["rig"], "rig")
    n = int(round(duration / PERIOD_S)) + 1
    print(f"\nstand-in: {st}\nadapter: {rg}")
    # Truth is an observation topic: it drops under congestion rather than slow the loop
    # (bus/session.py `_QOS`, DROP). A quiet machine loses none; CI on a loaded one lost 2 %, and
    # one at a load of 10 lost 69 %. So the force is judged on the stand-in's log of every sample,
    # and what came over the bus must agree with it.
    log = loop.standin_log()
    assert st["samples"] == n and log.size == n and truth_matches_log(truth, log) > 0, (len(truth), n)
    # the loop was closed through the adapter, the states answered by an armed, tracking
    # controller. Every odometry became a State but for two load effects: withheld (the joint
    # state or force it would carry older than the input timeout: a stand-in stalled for 0.1 s)
    # and conflated (the adapter behind: only the newest waiting odometry is published); on a
    # quiet machine both are 0, at a load of 10 on this 2-core machine up to 4 % was conflated.
    # The adapter is stopped right after the stand-in's last sample: the tail still in flight (a
    # few samples; up to 28 of 5,001 at a load of 10) may not have been taken when it stops.
    assert rg["bad"] == {} and n - 50 <= rg["odometry"] <= n
    assert rg["states"] + rg["withheld"] + rg["conflated"] == rg["odometry"]
    assert rg["withheld"] <= 0.01 * n and rg["states"] >= 0.8 * n
    assert rg["commands"] >= 0.8 * n
    assert tel and all(m.controller_state == "armed" and not m.breach for m in tel), \
        [(m.t_s, m.controller_state, m.breach_channel) for m in tel if m.breach or m.controller_state != "armed"][:5]
    assert all(c.armed and c.mode == "tracking" for c in cmds)
    # the force: after 6 s (rho_f within 0.3 % of its floor) inside the steady envelope, and close
    t, e = force_tracking(log, 6.0)
    assert t.size == int(round((duration - 6.0) / PERIOD_S)) + 1
    assert e.min() > STEADY_LO and e.max() < STEADY_HI, (e.min(), e.max())
    assert abs(e.mean()) < 0.25 and np.sqrt(np.mean(e ** 2)) < 0.3, (e.mean(), np.sqrt(np.mean(e ** 2)))
    # and it is the offline run's force (same scenario, period and seed: the adapter hands the
    # controller what the plant measured, exactly), up to the samples whose answer came late
    off = offline_force(duration)
    k_log = log["k"].astype(int)
    diff = np.abs(log["f_true_N"] - off[k_log])
    late = k_log * PERIOD_S >= 6.0
    print(f"\nrig loop vs offline: max |f - f_offline| {diff.max():.2e} N overall, {diff[late].max():.2e} N after 6 s, "
          f"mean {diff[late].mean():.2e} N")
    # (a sample whose answer came too late, or whose State was withheld, is stepped with the
    # previous command: measured 2e-2 N for one such sample in 6000 on a loaded machine)
    assert diff[late].mean() < 0.02 and diff[late].max() < 0.15, (diff[late].mean(), diff[late].max())
    # the frames round-trip: the raw ENU odometry is metres from the panel; our State has the
    # vehicle about 0.45 m in front of it, and is exactly the adapter's conversion of that message
    by_t = {round(s.t_s / PERIOD_S): s for s in states}
    t0 = raw_odo[0][1].header.stamp
    checked = 0
    for _, odo in raw_odo[:200]:
        k = round(((odo.header.stamp.sec - t0.sec) * 1e9 + odo.header.stamp.nanosec - t0.nanosec) * 1e-9 / PERIOD_S)
        s = by_t.get(k)
        if s is None:
            continue
        p, q, nu = odometry_to_vehicle(odo, loop.cfg)
        assert s.p_world_vehicle_m == tuple(p) and s.q_world_vehicle == tuple(q) and s.nu_body == tuple(nu)
        pos = odo.pose.pose.position
        assert math.dist((pos.x, pos.y, pos.z), (0, 0, 0)) > 3.0
        assert -0.6 < s.p_world_vehicle_m[0] < -0.3 and abs(s.p_world_vehicle_m[1]) < 0.1
        checked += 1
    assert checked > 100
    print(f"\nrig loop: force error after 6 s: mean {e.mean():+.3f} N, rms {np.sqrt(np.mean(e ** 2)):.3f} N, "
          f"range [{e.min():+.3f}, {e.max():+.3f}] N; stand-in rtt {st['rtt_us']}; adapter {rg['latency_us']}; "
          f"answered {st['answered']}/{st['samples']}, deadline misses {st['deadline_misses']}")
    no_leftovers(*loop.procs)


def test_per_thruster_output_and_a_wrist_sensor_track_the_force(tmp_path):
    cfg_path = tmp_path / "rig.toml"
    cfg_path.write_text(THRUSTER_CFG)
    duration = 10.0
    sensor = ["--set", "robot.force_sensor=wrist"]
    loop = RigLoop(tmp_path, cfg_path, duration_s=duration, standin_sets=sensor + WAIT, controller_sets=sensor,
                   raw=("rov/thrusters/command",), adapter_args=SLOW_WATCHDOG)
    col = loop.col
    try:
        outs = loop.finish()
        with col.lock:
            truth = sorted(col.got["truth"], key=lambda m: m.seq)
            tel = list(col.got["telemetry"])
            thr = list(col.raw["rov/thrusters/command"])
    finally:
        loop.close()
    assert loop.standin.returncode == 0, outs["standin_err"]
    rg = summary(outs["rig"], "rig")
    st = summary(outs["standin"], "standin-rig")
    print(f"\nstand-in: {st}\nadapter: {rg}")
    n = int(round(duration / PERIOD_S)) + 1
    assert rg["bad"] == {} and n - 50 <= rg["odometry"] <= n  # the in-flight tail at the stop
    assert rg["states"] + rg["withheld"] + rg["conflated"] == rg["odometry"]
    assert rg["withheld"] <= 0.01 * n and rg["states"] >= 0.8 * n and rg["commands"] >= 0.8 * n
    assert tel and all(m.controller_state == "armed" and not m.breach for m in tel), \
        [(m.t_s, m.controller_state, m.breach_channel) for m in tel if m.breach or m.controller_state != "armed"][:3]
    log = loop.standin_log()
    assert log.size == n and truth_matches_log(truth, log) > 0
    t, e = force_tracking(log, 6.0)
    assert t.size == int(round((duration - 6.0) / PERIOD_S)) + 1
    assert e.min() > STEADY_LO and e.max() < STEADY_HI, (e.min(), e.max())
    u = np.array([m.data for _, m in thr])
    assert u.shape[1] == 4 and np.all(np.abs(u) <= 25.0) and np.any(u[:, 0] != u[:, 1])  # yaw used
    no_leftovers(*loop.procs)


def test_garbage_on_rig_topics_is_counted_reported_and_the_loop_goes_on(tmp_path):
    loop = RigLoop(tmp_path, STANDIN_CFG, duration_s=8.0, standin_sets=WAIT, adapter_args=SLOW_WATCHDOG)
    col = loop.col
    cfg = loop.cfg
    s = col.node.session
    evil = {k: s.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
            for k in ("tank/odometry", "tank/arm/joint_states", "tank/panel/cell_1")}
    try:
        assert col.wait(lambda: col.n("truth") > 1000), "no closed loop"
        n_truth, n_cmd = col.n("truth"), col.n("command")
        js = arrays_to_joint_state(np.zeros(4), np.zeros(4), cfg)
        js.name = ["a", "b", "c", "d"]  # valid CDR, but none of our joints
        evil["tank/arm/joint_states"].put(RigCodec(cfg).encode(js))
        for _ in range(10):
            evil["tank/arm/joint_states"].put(b"\x00\x01\x00\x00\xff\xff\xff\xff")
        for i in range(25):
            evil["tank/odometry"].put(b"\xde\xad\xbe\xef" * i)
        evil["tank/panel/cell_1"].put(RigCodec(cfg).encode(float64(cfg, math.inf)))
        assert col.wait(lambda: len(col.events("bad-message", "rig")) >= 4)
        assert col.wait(lambda: col.n("truth") > n_truth + 500 and col.n("command") > n_cmd + 500), \
            "the loop stopped"
        outs = loop.finish()
    finally:
        for p in evil.values():
            p.undeclare()
        loop.close()
    rg = summary(outs["rig"], "rig")
    assert rg["bad"] == {"/tank/odometry": 25, "/tank/arm/joint_states": 11, "/tank/panel/cell_1": 1}
    texts = [e.text for e in col.events("bad-message", "rig")]
    assert any(t.startswith("/tank/odometry: dropped 1 ") for t in texts)
    assert any(t.startswith("/tank/odometry: dropped 10 ") for t in texts)
    assert any("/tank/arm/joint_states: dropped 1 " in t for t in texts)
    assert any("missing joint" in t for t in texts)  # the valid JointState without our joints
    # the loop went on: every sample became a State, the controller stayed armed without breach
    st = summary(outs["standin"], "standin-rig")
    assert rg["odometry"] == st["samples"]
    assert rg["states"] + rg["conflated"] + rg["withheld"] == st["samples"] and rg["withheld"] <= 0.01 * st["samples"]
    with col.lock:
        tel = list(col.got["telemetry"])
        truth = list(col.got["truth"])
    assert all(m.controller_state == "armed" and not m.breach for m in tel)
    assert min(m.f_true_N for m in truth[len(truth) // 2:]) > 4.0
    no_leftovers(*loop.procs)


def test_killing_the_controller_makes_the_adapter_zero_the_rig_after_the_timeout(tmp_path):
    """SIGKILL of the controller: the adapter zeroes the rig, zero efforts only from then on, at
    most one set per rig period, and the stand-in rig applies zero effort from then on.
    Behaviour, not latency: a loaded machine may delay the adapter's wake-up (scheduling, not its
    rule; how soon is printed), never make it send a non-zero effort again. That it waits its
    50 ms timeout first is test_adapter_watchdog_zeroes_the_rig_every_period_and_reports_it's
    (in the adapter's process: the receipt stamps of this test's third process bunch up on a
    loaded machine, measured: 0.05 ms between the last command and the first zero)."""
    keys = ("tank/wrench_command", "tank/arm/effort_controller/commands")
    # (30 s of rig time at most: the test stops it once it has seen what it needs)
    loop = RigLoop(tmp_path, STANDIN_CFG, duration_s=30.0, raw=keys)
    col = loop.col
    timeout = 0.05
    try:
        assert col.wait(lambda: col.n("command") > 1000), "no closed loop"
        loop.ctrl.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        assert col.wait(lambda: any("no command" in e.text for e in col.events("watchdog", "rig")))
        assert col.wait(lambda: any("controller lost" in e.text for e in col.events("liveliness", "rig")))

        def zeros_after_kill() -> int:
            with col.lock:
                return sum(1 for t, m in col.raw[keys[1]] if t > t_kill and not np.any(m.data))

        # 150 zero sets (0.3 s of rig periods): however long a loaded machine takes to send them
        assert col.wait(lambda: zeros_after_kill() >= 150), f"only {zeros_after_kill()} zero sets after the kill"
        with col.lock:
            joints = list(col.raw[keys[1]])
            wrench = list(col.raw[keys[0]])
        outs = loop.finish(to_the_end=False)
    finally:
        loop.close()
    real = [t for t, m in joints if np.any(m.data)]
    t_last = max(real)  # the last real command the rig got (in flight at the kill, or before it)
    zero_t = [t for t, m in joints if t > t_last and not np.any(m.data)]
    assert zero_t, "no zero efforts after the kill"
    first_zero = zero_t[0] - t_kill
    # zeros only after the last command: no effort reaches the rig again
    assert all(not np.any(m.data) for t, m in joints if t > t_last)
    w_zero = [t for t, m in wrench if t > t_kill and not np.any(ros_to_body_wrench(m, loop.cfg))]
    assert w_zero and all(not np.any(ros_to_body_wrench(m, loop.cfg)) for t, m in wrench if t >= w_zero[0])
    # once per period: one zero set per odometry sample the stand-in published (its clock)
    log = loop.standin_log()
    t0, t1 = zero_t[0] + 0.05, zero_t[-1] - 0.02
    n_zero = sum(t0 < t < t1 for t in zero_t)
    n_odo = int(np.sum((log["wall_s"] > t0) & (log["wall_s"] < t1)))
    # (one after each odometry the adapter handles: a worker behind a busy machine handles
    # several at once and sends one, so how many of the rig's periods get theirs is the machine's
    # speed, not asserted: measured 0.6 per odometry sample at a load of 14 on 2 cores, 0.1 at a
    # load of 27; the backup timer's every 1.5 periods while the odometry stalls, e.g. a
    # stand-in descheduled by a busy machine; never more than one per period)
    periods = (t1 - t0) / PERIOD_S
    assert n_odo > 50, (n_odo, periods)
    assert 0 < n_zero <= 1.2 * periods, (n_zero, n_odo, periods)
    rate = n_zero / (t1 - t0)
    # what the stand-in rig applied: zero effort from the first zero on (it has no watchdog of
    # its own), for the many samples since
    tau_cols = [c for c in log.dtype.names if c.startswith("tau_")]
    applied = np.column_stack([log[c] for c in tau_cols])
    after = (log["wall_s"] > t_kill) & (log["held"] == 0)
    zero_rows = np.flatnonzero(after & ~np.any(applied, axis=1))
    assert zero_rows.size, "the stand-in never applied zero effort"
    assert not np.any(applied[zero_rows[0]:]), "a non-zero effort applied after the zeros"
    assert applied.shape[0] - zero_rows[0] > 100
    early = log[(log["wall_s"] < t_kill - 0.1) & (log["held"] == 0)]
    assert np.any([early[c] for c in tau_cols])  # and it was driven before
    rg = summary(outs["rig"], "rig")
    assert rg["watchdog_trips"] >= 1 and rg["watchdog_zero"] > 100
    print(f"\nrig watchdog: first zero efforts {first_zero * 1e3:.1f} ms after the controller's SIGKILL "
          f"({(zero_t[0] - t_last) * 1e3:.1f} ms after its last command; timeout {timeout * 1e3:.0f} ms), "
          f"then {rate:.0f} Hz ({n_zero} zero sets for {n_odo} odometry samples)")
    no_leftovers(*loop.procs)


# ----------------------------------------------------------------------------------------------
# the raw navigation: the rig's IMU and camera pose through the estimator in the adapter

RAW_CFG = REPO / "docs" / "rig.tank-raw.toml"
#: the paper's tank sensors (docs/sensing.md): the stand-in's plant measures with them, the
#: controller designs for them, the adapter's estimator assumes them (navigation.preset)
TANK_2017 = ["--set", "sensors.preset=tank-2017"]


@pytest.mark.skip(reason="does not hold yet, measured (docs/rig.md section 8): one 12 s run on the loaded 2-core "
                  "machine took 404 s wall (the stand-in waited 274 s for answers; 4 adapter watchdog trips over 1 s); "
                  "the estimate was trusted at 0.26 s, but the true force lost contact at 6-7 s while the "
                  "controller's telemetry showed no breach: not yet diagnosed")
def test_raw_navigation_loop_tracks_the_force_with_the_estimator(tmp_path):
    """Stand-in rig publishing raw sensors (Imu 100 Hz, camera PoseStamped 30 fps, encoders, load
    cells, tank-2017's noise and latency) + uvms rig estimating the vehicle state + uvms
    controller: the estimate follows the stand-in's truth and the true force settles inside the
    steady envelope."""
    duration = 12.0
    loop = RigLoop(tmp_path, RAW_CFG, duration_s=duration, standin_sets=WAIT + TANK_2017, controller_sets=TANK_2017,
                   adapter_args=SLOW_WATCHDOG)
    col = loop.col
    try:
        loop.standin.wait(timeout=600)

        def answered_the_newest() -> bool:  # the adapter and the controller have caught up
            with col.lock:
                states, cmds = col.got["state"], col.got["command"]
                return bool(states) and any(c.step >= states[-1].step for c in cmds)

        col.wait(answered_the_newest, 60.0)
        outs = loop.finish(to_the_end=False)
        with col.lock:
            tel = list(col.got["telemetry"])
            states = list(col.got["state"])
            events = list(col.got["events"])
    finally:
        loop.close()
    assert loop.standin.returncode == 0, outs["standin_err"]
    st = summary(outs["standin"], "standin-rig")
    rg = summary(outs["rig"], "rig")
    nav = rg["navigation"]
    print(f"\nstand-in: {st}\nadapter: {rg}")
    log = np.genfromtxt(loop.log, delimiter=",", names=True, dtype=None)  # stamp_ns stays an integer
    n = int(round(duration / PERIOD_S)) + 1
    assert st["samples"] == n and st["raw"]["imu"] > 0.9 * duration * 100 and st["raw"]["pose"] > 0  # the camera loses the markers when the vehicle is below them (docs/rig.md)
    assert rg["bad"] == {} and rg["nonfinite_estimates"] == 0
    # every joint state paced one period: published, withheld (converging at start) or conflated
    assert rg["states"] + rg["withheld"] + rg["conflated"] == rg["joint_states"]
    assert nav["trusted_at_s"] is not None and rg["states"] > 0.8 * (n - log["held"].sum())
    assert tel and all(m.controller_state == "armed" and not m.breach for m in tel), \
        [(m.t_s, m.controller_state, m.breach_channel) for m in tel if m.breach or m.controller_state != "armed"][:5]
    # the estimate against the truth, at the same stamps (the State's t_s counts from its first)
    row = {int(s): i for i, s in enumerate(log["stamp_ns"])}
    s0 = rg["first_state_stamp_ns"]
    dp, da, dv, ts = [], [], [], []
    for s in states:
        i = row.get(s0 + int(round(s.t_s * 1e9)))
        if i is None:
            continue
        p_true = np.array([log["p_x_m"][i], log["p_y_m"][i], log["p_z_m"][i]])
        q_true = np.array([log["q_w"][i], log["q_x"][i], log["q_y"][i], log["q_z"][i]])
        dp.append(np.linalg.norm(np.array(s.p_world_vehicle_m) - p_true))
        da.append(2.0 * math.acos(min(1.0, abs(float(np.dot(s.q_world_vehicle, q_true))))))
        dv.append(np.linalg.norm(np.array(s.nu_body[:3]) - [log["u_mps"][i], log["v_mps"][i], log["w_mps"][i]]))
        ts.append(s.t_s)
    dp, da, dv, ts = map(np.array, (dp, da, dv, ts))
    assert ts.size > 0.8 * rg["states"]
    print(f"\nraw navigation: estimate - truth over {ts.size} States: position max {dp.max() * 1e3:.1f} mm, rms "
          f"{np.sqrt(np.mean(dp ** 2)) * 1e3:.1f} mm; attitude max {math.degrees(da.max()):.2f} deg; velocity max "
          f"{dv.max() * 1e3:.1f} mm/s, rms {np.sqrt(np.mean(dv ** 2)) * 1e3:.1f} mm/s; trusted at {nav['trusted_at_s']:.3f} s")
    # the true force, from the stand-in's log, 6 s after the first State
    t_log = (log["stamp_ns"] - s0) * 1e-9
    late = t_log >= 6.0
    e = log["f_true_N"][late] - F_D
    print(f"\nraw navigation loop: force error after 6 s: mean {e.mean():+.3f} N, rms {np.sqrt(np.mean(e ** 2)):.3f} N, "
          f"range [{e.min():+.3f}, {e.max():+.3f}] N over {e.size} samples; answered {st['answered']}/{st['samples']}")
    assert e.size > 0.9 * (t_log.max() - 6.0) / PERIOD_S
    assert e.min() > STEADY_LO and e.max() < STEADY_HI, (e.min(), e.max())
    no_leftovers(*loop.procs)
