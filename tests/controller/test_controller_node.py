"""The controller node over real Zenoh sessions on loopback: an arm under a lease follows the
Pilot heartbeats (contract section 5), an arm without one does not; a live parameter change while
armed passes the design checks and the envelope check or is refused with the reasons.

The test process plays the plant (States at about 200 Hz: the tool resting on the path's start at
the desired force, so the law stays inside every envelope) and the console server (Pilot
heartbeats at 20 Hz, Ops); the controller runs in-process, the law of ``uvms run``."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from _ctrl_helpers import wait_until

from uvms.bus.messages import CirclePath, Command, Event, ForceReference, Ops, ParamsRequest, Pilot, Reference, State
from uvms.bus.session import BusConfig, BusNode, free_port
from uvms.controller.config import ReferenceConfig, SinePathConfig
from uvms.controller.kinematics import robot_description, tool_pose
from uvms.controller.node import ControllerNode, pilot_timeout_from_env
from uvms.loop import controller_tau_max
from uvms.runner import law_from_settings
from uvms.scenario import load_scenario
from uvms.sim.dynamics import build_model
from uvms.sim.presets import preset

SCENARIO = load_scenario("paper-sim")
#: hold still at the origin of the panel: the constant reference of a sine with zero amplitude
SETTINGS = SCENARIO.controller_settings().model_copy(
    update={"reference": ReferenceConfig(path=SinePathConfig(amplitude_m=(0.0, 0.0)))})
KIN, VD = robot_description(SETTINGS.robot)
TAU_MAX = controller_tau_max(build_model(preset(SCENARIO.robot.preset)), VD)
Q0 = np.array(SCENARIO.initial.joints_rad)


def _resting_state_fields() -> dict:
    """The vehicle placed so that the tool sits at the panel's origin [y, z] = 0, square on."""
    p_tool, _ = tool_pose(KIN, np.zeros(3), np.eye(3), Q0)
    return dict(p_world_vehicle_m=(0.0, -float(p_tool[1]), -float(p_tool[2])), q_world_vehicle=(1.0, 0.0, 0.0, 0.0),
                nu_body=(0.0,) * 6, q_joints_rad=tuple(Q0), qd_joints_radps=(0.0,) * 4, f_meas_N=4.0)


class Rig:
    """The test's side of the bus: a plant stand-in, a console stand-in, and what came back."""

    def __init__(self, pilot_timeout_s: float, f_meas_N: float = 4.0, approach=None, telemetry_every: int = 1000):
        port = free_port()
        self.f_meas_N = f_meas_N  #: the force the plant stand-in measures (the test may change it)
        self.offset_m = (0.0, 0.0, 0.0)  #: m, where the stand-in's vehicle is from its resting place
        self.bus = BusNode(BusConfig.local(port))
        self.ctrl = ControllerNode(SETTINGS, lambda s: law_from_settings(s, TAU_MAX), BusConfig.local(port),
                                   telemetry_every=telemetry_every, stale_after_s=5.0, pilot_timeout_s=pilot_timeout_s,
                                   approach=approach)
        self.lock = threading.Lock()
        self.commands: list[Command] = []
        self.events: list[Event] = []
        self.telemetry: list = []
        self.pilot: tuple[str, str] | None = None  # (holder, lease) the console stand-in sends, None: silent
        self.pilot_sent = 0
        self.bus.subscribe("command", self._on_command)
        self.bus.subscribe("events", self._on_event)
        self.bus.subscribe("telemetry", self._on_telemetry)
        self.pub_state = self.bus.publisher("state")
        self.pub_pilot = self.bus.publisher("pilot")
        self.pub_ops = self.bus.publisher("ops")
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._states, daemon=True),
                         threading.Thread(target=self._pilots, daemon=True)]
        self.ctrl.start()
        for t in self._threads:
            t.start()
        assert self.pub_ops.wait_matching(10.0) and self.pub_pilot.wait_matching(10.0)
        assert wait_until(lambda: len(self.commands) > 20, 20.0), "the controller does not answer"

    def _on_command(self, c: Command) -> None:
        with self.lock:
            self.commands.append(c)

    def _on_event(self, e: Event) -> None:
        with self.lock:
            self.events.append(e)

    def _on_telemetry(self, t) -> None:
        with self.lock:
            self.telemetry.append(t)

    def _states(self) -> None:
        fields, k = _resting_state_fields(), 0
        rest = fields["p_world_vehicle_m"]
        while not self._stop.wait(0.005):
            fields["f_meas_N"] = self.f_meas_N
            fields["p_world_vehicle_m"] = tuple(float(a + b) for a, b in zip(rest, self.offset_m))
            self.pub_state.put(State(robot="uvms", t_s=k * 1e-3, seq=k, step=k, **fields))
            k += 1

    def _pilots(self) -> None:
        while not self._stop.wait(0.05):
            p = self.pilot
            if p is not None:
                self.pub_pilot.put(Pilot(robot="uvms", t_s=0.0, seq=self.pub_pilot.next_seq(), holder=p[0], lease=p[1],
                                         ttl_s=3.0))
                self.pilot_sent += 1

    def op(self, op: str, lease: str = "") -> None:
        self.pub_ops.put(Ops(robot="uvms", t_s=0.0, seq=self.pub_ops.next_seq(), op=op, by="test", lease=lease))

    def find(self, kind: str, text: str) -> list[Event]:
        with self.lock:
            return [e for e in self.events if e.kind == kind and text in e.text]

    def wait_event(self, kind: str, text: str, timeout_s: float = 10.0) -> Event:
        assert wait_until(lambda: self.find(kind, text), timeout_s), (kind, text, [e.text for e in self.events])
        return self.find(kind, text)[0]

    def commands_after(self, n: int) -> list[Command]:
        with self.lock:
            return self.commands[n:]

    def n_commands(self) -> int:
        with self.lock:
            return len(self.commands)

    def wait_pilots(self, n: int) -> None:
        start = self.pilot_sent
        assert wait_until(lambda: self.pilot_sent >= start + n, 30.0)

    def arm_under(self, lease: str) -> None:
        """Arm under ``lease`` once the controller has seen the current Pilot."""
        holder = self.pilot[0] if self.pilot else None
        assert wait_until(lambda: self.ctrl.pilot is not None and self.ctrl.pilot.holder == holder, 10.0)
        self.op("arm", lease)
        self.wait_event("audit", f"arm by test under lease {lease!r}: accepted")
        n = self.n_commands()
        assert wait_until(lambda: any(c.armed for c in self.commands_after(n)), 10.0)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.ctrl.close()
        self.bus.close()


@pytest.fixture
def rig():
    r = Rig(pilot_timeout_s=1.0)
    yield r
    r.close()


def _disarmed_with_zero_effort(rig: Rig, n0: int) -> None:
    """After the disarm (the event has arrived), every command is disarmed with zero effort."""
    n1 = rig.n_commands()
    assert wait_until(lambda: len(rig.commands_after(n1)) >= 30, 10.0)
    after = rig.commands_after(n1)[1:]  # one command computed just before the disarm may be in flight
    assert all(not c.armed and c.mode == "disarmed" and not any(c.tau) for c in after)
    assert any(c.armed for c in rig.commands_after(n0)[: n1 - n0])  # armed until the stream failed


def test_armed_under_a_lease_stays_armed_with_heartbeats_and_across_a_hand_over(rig):
    rig.pilot = ("alice", "L-1")
    rig.arm_under("L-1")
    n0 = rig.n_commands()
    rig.wait_pilots(50)  # 2.5 s of heartbeats at 20 Hz: more than twice the 1 s timeout
    assert not rig.find("pilot", "disarmed")
    after = rig.commands_after(n0)
    assert len(after) > 50 and all(c.armed and c.mode == "tracking" for c in after)
    assert any(any(c.tau) for c in after)  # the law's effort is sent
    rig.pilot = ("bob", "L-2")  # the server hands control over
    ev = rig.wait_event("pilot", "handed over")
    assert ev.severity == "info" and "alice" in ev.text and "bob" in ev.text
    n1 = rig.n_commands()
    rig.wait_pilots(30)
    assert not rig.find("pilot", "disarmed")
    assert all(c.armed for c in rig.commands_after(n1)) and rig.ctrl.sup.holder == "bob"


def test_heartbeats_that_stop_disarm_with_an_alarm_and_zero_effort(rig):
    rig.pilot = ("alice", "L-1")
    rig.arm_under("L-1")
    n0 = rig.n_commands()
    rig.pilot = None  # the server (or its link) is gone
    ev = rig.wait_event("pilot", "disarmed: no pilot heartbeat for")
    assert ev.severity == "alarm" and "(timeout 1 s)" in ev.text and "'L-1' of alice" in ev.text
    _disarmed_with_zero_effort(rig, n0)
    assert rig.ctrl.sup.state == "disarmed" and rig.ctrl.sup.reason.startswith("pilot: no pilot heartbeat")


def test_a_pilot_stream_saying_nobody_disarms_at_once(rig):
    rig.pilot = ("alice", "L-1")
    rig.arm_under("L-1")
    n0 = rig.n_commands()
    rig.pilot = ("", "")  # the lease expired or was released
    ev = rig.wait_event("pilot", "says nobody holds control")
    assert ev.severity == "alarm" and ev.text.startswith("disarmed:")
    _disarmed_with_zero_effort(rig, n0)


def test_an_arm_under_a_lease_without_a_pilot_heartbeat_is_refused(rig):
    n0 = rig.n_commands()
    rig.op("arm", "L-9")  # no Pilot ever sent
    ev = rig.wait_event("audit", "arm by test under lease 'L-9': refused")
    assert "no pilot heartbeat" in ev.text and ev.severity == "warning"
    rig.pilot = ("", "")  # a stream that says nobody: refused too
    assert wait_until(lambda: rig.ctrl.pilot is not None, 10.0)
    rig.op("arm", "L-9")
    assert rig.wait_event("audit", "nobody holds control")
    assert all(not c.armed for c in rig.commands_after(n0))


def test_an_arm_without_a_lease_is_not_bound_to_the_pilot_stream(rig):
    rig.op("arm")  # bus tools, uvms up --arm, tests: no lease, no Pilot needed
    rig.wait_event("audit", "arm by test: accepted")
    n0 = rig.n_commands()
    rig.pilot = ("", "")  # even a stream that says nobody does not touch it
    rig.wait_pilots(50)
    time.sleep(1.5)  # and then silence for longer than the timeout
    rig.pilot = None
    time.sleep(1.5)
    after = rig.commands_after(n0)
    assert len(after) > 50 and all(c.armed for c in after) and not rig.find("pilot", "")


def test_a_live_change_while_armed_must_pass_the_design_checks(rig):
    rig.op("arm")
    rig.wait_event("audit", "arm by test: accepted")
    ask = lambda **ch: rig.bus.query("params", ParamsRequest(robot="uvms", t_s=0.0, op="set", by="test",  # noqa: E731
                                                             changes=ch), timeout_s=20.0)
    before = rig.bus.query("params", ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=20.0).params
    refused = ask(**{"performance.force.M_upper": 1.2})  # f_d + 1.2 rho_f(0) = 5.2 N > f_max = 5 N
    assert not refused.accepted and refused.reasons[0].startswith("design force-ceiling (f)")
    assert refused.params == before  # nothing changed
    ok = ask(**{"performance.force.M_upper": 0.999})
    assert ok.accepted and ok.params["performance.force.M_upper"] == 0.999
    n = rig.n_commands()  # still armed after the change (a command computed before the arm may have
    assert wait_until(lambda: len(rig.commands_after(n)) >= 5, 10.0)  # been the last one so far: wait)
    assert all(c.armed for c in rig.commands_after(n + 1))


def test_a_new_reference_while_armed_must_keep_the_force_band(rig):
    rig.op("arm")
    rig.wait_event("audit", "arm by test: accepted")
    pub = rig.bus.publisher("reference")
    assert pub.wait_matching(10.0)
    pub.put(Reference(robot="uvms", t_s=0.0, force=ForceReference(value_N=0.4), path=CirclePath(center_m=(-0.03, 0.0))))
    ev = rig.wait_event("reference", "reference refused")
    assert "design contact-floor (f)" in ev.text and ev.severity == "warning"
    # a circle from the tool's point at the same force: accepted, and the law tracks it
    pub.put(Reference(robot="uvms", t_s=0.0, path=CirclePath(center_m=(-0.03, 0.0)), start_t_s=0.0))
    rig.wait_event("reference", "new reference")
    assert rig.ctrl.settings.reference.path.type == "circle"


def test_pilot_timeout_setting():
    assert pilot_timeout_from_env({}) == 1.0
    assert pilot_timeout_from_env({"UVMS_PILOT_TIMEOUT_S": "2.5"}) == 2.5
    for bad in ("0", "-1", "soon", "inf"):
        with pytest.raises(ValueError, match="UVMS_PILOT_TIMEOUT_S"):
            pilot_timeout_from_env({"UVMS_PILOT_TIMEOUT_S": bad})


# ----------------------------------------------------------------------------------------------
# recovery (docs/method.md, "Recovery"): an arm without contact approaches the panel


def _approach_rig(**approach) -> Rig:
    from uvms.controller.approach import ApproachParams

    return Rig(pilot_timeout_s=1.0, f_meas_N=0.0, approach=ApproachParams(**approach), telemetry_every=10)


def test_an_arm_without_contact_approaches_and_hands_over_at_contact():
    rig = _approach_rig(dwell_s=0.05)
    try:
        rig.op("arm")
        ev = rig.wait_event("recovery", "approach started")
        assert ev.severity == "info" and "force 0 N not inside the contact window (0.59, 4.51) N" in ev.text
        assert "0.02 m/s" in ev.text
        rig.wait_event("audit", "arm by test: accepted (no usable contact")
        n0 = rig.n_commands()
        assert wait_until(lambda: len(rig.commands_after(n0)) > 30, 10.0)
        moving = rig.commands_after(n0 + 1)
        assert all(c.mode == "approach" and c.armed for c in moving) and any(any(c.tau) for c in moving)
        assert wait_until(lambda: any(t.controller_state == "approach" for t in rig.telemetry), 10.0)
        # a parameter change while approaching is refused, with the reason
        reply = rig.bus.query("params", ParamsRequest(robot="uvms", t_s=0.0, op="set", by="test",
                                                      changes={"controller.force_filter_hz": 3.0}), timeout_s=20.0)
        assert not reply.accepted and "approaching the panel" in reply.reasons[0]
        rig.f_meas_N = 2.0  # the tool touches the panel: inside the window for the dwell, then the hand-over
        ev = rig.wait_event("recovery", "law re-initialised")
        assert ev.severity == "info" and "contact: force" in ev.text and ev.text.endswith("tracking")
        n1 = rig.n_commands()
        assert wait_until(lambda: len(rig.commands_after(n1)) > 30, 10.0)
        assert all(c.mode == "tracking" and c.armed for c in rig.commands_after(n1))
        assert rig.ctrl.sup.state == "armed" and rig.ctrl._cst.breach is None
        assert rig.ctrl._t0 == pytest.approx(float(ev.t_s))  # the envelopes start at contact
    finally:
        rig.close()


def test_an_approach_that_finds_no_panel_stops_with_an_alarm_and_disarms():
    rig = _approach_rig(max_time_s=0.3, stop_time_s=0.05)
    try:
        rig.op("arm")
        rig.wait_event("recovery", "approach started")
        ev = rig.wait_event("recovery", "approach stopped: no contact within 0.3 s")
        assert ev.severity == "alarm"
        ev = rig.wait_event("recovery", "approach failed")
        assert ev.severity == "alarm" and ev.text.endswith("disarmed")
        n0 = rig.n_commands()
        assert wait_until(lambda: len(rig.commands_after(n0)) > 30, 10.0)
        after = rig.commands_after(n0 + 1)
        assert all(c.mode == "disarmed" and not c.armed and not any(c.tau) for c in after)
        assert rig.ctrl.sup.state == "disarmed" and "approach failed" in rig.ctrl.sup.reason
    finally:
        rig.close()


def test_estop_and_disarm_end_an_approach_at_once():
    rig = _approach_rig()
    try:
        for stop_op, mode in (("estop", "estop"), ("disarm", "disarmed")):
            if stop_op == "disarm":
                rig.op("reset")
                rig.wait_event("audit", "reset by test: accepted")
            rig.op("arm")
            assert wait_until(lambda: rig.ctrl.sup.state == "approach", 10.0)
            rig.op(stop_op)
            ev = rig.wait_event("recovery", f"approach ended by {stop_op}")
            assert ev.severity == "warning"
            n0 = rig.n_commands()
            assert wait_until(lambda: len(rig.commands_after(n0)) > 20, 10.0)
            assert all(c.mode == mode and not c.armed and not any(c.tau) for c in rig.commands_after(n0 + 1))
            with rig.lock:
                rig.events.clear()
    finally:
        rig.close()


def test_approach_speed_setting():
    from uvms.controller.node import approach_from_env

    assert approach_from_env({}).speed_mps == 0.02
    assert approach_from_env({"UVMS_APPROACH_SPEED_MPS": "0.04"}).speed_mps == 0.04
    for bad in ("0", "-0.1", "fast", "nan"):
        with pytest.raises(ValueError, match="UVMS_APPROACH_SPEED_MPS"):
            approach_from_env({"UVMS_APPROACH_SPEED_MPS": bad})


def test_the_node_takes_the_scenarios_approach_and_the_env_overrides_its_speed():
    from uvms.controller.config import ApproachConfig
    from uvms.controller.node import approach_from_env

    cfg = ApproachConfig(speed_mps=0.01, max_distance_m=0.1)
    assert (approach_from_env({}, cfg).speed_mps, approach_from_env({}, cfg).max_distance_m) == (0.01, 0.1)
    both = approach_from_env({"UVMS_APPROACH_SPEED_MPS": "0.03"}, cfg)
    assert (both.speed_mps, both.max_distance_m) == (0.03, 0.1)


def test_a_live_approach_setting_takes_effect_at_the_next_approach(rig):
    """controller.approach.* are live parameters (the console's form lists them): a change goes
    through the scenario's rules and the next approach uses it; a refused one changes nothing."""
    ask = lambda **ch: rig.bus.query("params", ParamsRequest(robot="uvms", t_s=0.0, op="set", by="test",  # noqa: E731
                                                             changes=ch), timeout_s=20.0)
    ok = ask(**{"controller.approach.speed_mps": 0.01, "controller.approach.max_time_s": 20.0})
    assert ok.accepted and ok.params["controller.approach.speed_mps"] == 0.01
    A = rig.ctrl._approach()
    assert (A.speed_mps, A.max_time_s, A.speed_limit_mps) == (0.01, 20.0, 0.02)  # "auto" limit follows
    bad = ask(**{"controller.approach.speed_limit_mps": 0.005})
    assert not bad.accepted and "speed_limit_mps: must be > speed_mps (0.01)" in bad.reasons[0]
    assert rig.ctrl._approach().speed_limit_mps == 0.02 and bad.params == ok.params


# ----------------------------------------------------------------------------------------------
# hold (controller.hold) and return to panel (the op "approach")


def test_hold_keeps_the_pose_armed_and_arm_restarts_the_law(rig):
    rig.op("hold")
    ev = rig.wait_event("recovery", "holding the pose")
    assert ev.severity == "info" and "was disarmed" in ev.text and "arm to press again" in ev.text
    rig.wait_event("audit", "hold by test: accepted (holding the pose); disarmed -> hold")
    n0 = rig.n_commands()
    assert wait_until(lambda: len(rig.commands_after(n0)) > 20, 10.0)
    assert all(c.mode == "hold" and c.armed for c in rig.commands_after(n0 + 1))
    # pushed 5 cm along world x (= body x here) from where it was held: the surge force pulls it back
    rig.offset_m = (0.05, 0.0, 0.0)
    n1 = rig.n_commands()
    assert wait_until(lambda: len(rig.commands_after(n1)) > 40, 10.0)
    late = rig.commands_after(n1 + 5)
    assert all(c.mode == "hold" and c.tau[0] < 0.0 for c in late) and all(abs(t) <= m + 1e-9 for c in late
                                                                       for t, m in zip(c.tau, TAU_MAX))
    # a parameter change while holding is checked as while disarmed (the law restarts at arm)
    reply = rig.bus.query("params", ParamsRequest(robot="uvms", t_s=0.0, op="set", by="test",
                                                  changes={"controller.force_filter_hz": 3.0}), timeout_s=20.0)
    assert reply.accepted, reply.reasons
    # back where it was, touching the panel: arm starts the law afresh at this sample
    rig.offset_m = (0.0, 0.0, 0.0)
    t_before = rig.ctrl._last_inp.t_s
    rig.op("arm")
    rig.wait_event("audit", "arm by test: accepted (armed); hold -> armed")
    n2 = rig.n_commands()
    assert wait_until(lambda: len(rig.commands_after(n2)) > 20, 10.0)
    assert all(c.mode == "tracking" and c.armed for c in rig.commands_after(n2 + 1))
    assert rig.ctrl._t0 >= t_before and rig.ctrl._cst.breach is None


def test_a_hold_bound_to_a_lease_ends_with_the_pilot_stream(rig):
    rig.pilot = ("alice", "L-1")
    assert wait_until(lambda: rig.ctrl.pilot is not None and rig.ctrl.pilot.holder == "alice", 10.0)
    rig.op("hold", "L-1")
    rig.wait_event("audit", "hold by test under lease 'L-1': accepted")
    assert wait_until(lambda: rig.ctrl.sup.state == "hold", 10.0)
    n0 = rig.n_commands()
    rig.pilot = None  # the console stops vouching
    ev = rig.wait_event("pilot", "disarmed: no pilot heartbeat")
    assert ev.severity == "alarm"
    _disarmed_with_zero_effort(rig, n0)


def test_return_to_panel_from_contact_hands_over_to_the_law():
    """The op "approach" starts the approach whatever the contact; on the panel already it hands
    over after the dwell."""
    rig = _approach_rig(dwell_s=0.05)
    try:
        rig.f_meas_N = 2.0  # inside the contact window
        rig.op("approach")
        ev = rig.wait_event("recovery", "approach started: return to panel asked by test")
        assert ev.severity == "info"
        ev = rig.wait_event("recovery", "law re-initialised")
        assert ev.text.endswith("tracking") and rig.ctrl.sup.state == "armed"
    finally:
        rig.close()


def test_a_state_sent_again_gets_the_same_command_and_the_law_steps_once():
    """A plant resends a State it has no answer for (sim/node.py RESEND_S): the controller answers
    the repeat with the Command it already sent (same seq, same effort), without stepping its
    law on the same sample twice; the next sample is a new step."""
    port = free_port()
    bus = BusNode(BusConfig.local(port))
    ctrl = ControllerNode(SETTINGS, lambda s: law_from_settings(s, TAU_MAX), BusConfig.local(port),
                          telemetry_every=1, stale_after_s=30.0, pilot_timeout_s=1.0, arm=True)
    got: list[Command] = []
    bus.subscribe("command", got.append)
    pub = bus.publisher("state")
    try:
        ctrl.start()
        assert pub.wait_matching(10.0)
        fields = _resting_state_fields()
        first = State(robot="uvms", t_s=0.0, seq=7, step=0, **fields)
        pub.put(first)
        assert wait_until(lambda: len(got) >= 1, 30.0), "the controller does not answer"
        pub.put(first)  # the same message again
        assert wait_until(lambda: len(got) >= 2, 30.0), "the repeat got no answer"
        assert got[1] == got[0] and got[0].step == 0 and got[0].armed
        assert ctrl.stats.repeats == 1 and ctrl.stats.states == 1
        pub.put(State(robot="uvms", t_s=1e-3, seq=8, step=1, **fields))
        assert wait_until(lambda: len(got) >= 3, 30.0)
        assert got[2].step == 1 and got[2].seq == got[0].seq + 1 and ctrl.stats.states == 2
        # a State of the same step that differs (another plant's) is not a repeat
        pub.put(State(robot="uvms", t_s=1e-3, seq=9, step=1, **fields))
        assert wait_until(lambda: len(got) >= 4, 30.0)
        assert ctrl.stats.states == 3 and ctrl.stats.repeats == 1
    finally:
        ctrl.close()
        bus.close()
