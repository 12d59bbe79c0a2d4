"""The plant's watchdog (sim/node.py): a late command is applied and counted, not an alarm; only
a sustained loss (COMMAND_TIMEOUT_S, the rig adapter's own default) makes the plant safe with an
alarm event; a disarmed controller's safe state is an info event. The real PlantNode on a real
loopback bus, its command in hand set as its subscriber would set it."""

from __future__ import annotations

import time

import msgspec
import numpy as np
import pytest

from uvms.bus.messages import Command, State
from uvms.bus.session import BusConfig, BusNode, free_port
from uvms.nodes import plant_node
from uvms.rig.node import DEFAULT_COMMAND_TIMEOUT_S
from uvms.scenario import load_scenario
from uvms.sim.node import COMMAND_TIMEOUT_S, LATE_PERIODS, RESEND_S


@pytest.fixture
def plant():
    node = plant_node(load_scenario("tank"), BusConfig.local(free_port()), lockstep=False)
    try:
        yield node
    finally:
        node.close()


def hand(node, step: int, age_s: float, *, armed: bool = True, mode: str = "tracking", tau=None) -> np.ndarray:
    n = 6 + node.setup.model.n_joints
    tau = np.full(n, 0.5) if tau is None else tau
    node._cmd = Command(robot="uvms", t_s=0.0, tau=tuple(tau), state_seq=step, step=step, mode=mode, armed=armed)
    node._cmd_wall = time.monotonic() - age_s
    return tau


def test_the_plant_keeps_the_rigs_command_timeout():
    assert COMMAND_TIMEOUT_S == DEFAULT_COMMAND_TIMEOUT_S


def test_a_late_command_is_applied_and_counted_a_lost_one_makes_the_plant_safe(plant):
    st = plant.setup.state0
    late = LATE_PERIODS * plant.period * 2  # late, but far inside the timeout
    tau = hand(plant, 5, late)
    np.testing.assert_array_equal(plant._command_for(6, st), tau)
    assert plant.stats.late_commands == 1 and plant.stats.safe_steps == 0 and plant.stats.events == []
    hand(plant, 6, COMMAND_TIMEOUT_S * 2)  # a sustained loss
    safe = plant._command_for(7, st)
    assert not np.any(safe[:6]) and plant.stats.safe_steps == 1
    (kind, severity, text), = plant.stats.events
    assert kind == "watchdog" and severity == "alarm" and "plant safe" in text and "controller" in text
    tau = hand(plant, 7, 0.0)
    np.testing.assert_array_equal(plant._command_for(8, st), tau)
    assert plant.stats.events[-1][:2] == ("watchdog", "info") and "resumed" in plant.stats.events[-1][2]


def test_a_disarmed_controller_makes_the_plant_safe_as_an_info_event(plant):
    hand(plant, 3, 0.0, armed=False, mode="disarmed")
    safe = plant._command_for(4, plant.setup.state0)
    assert not np.any(safe[:6])
    (kind, severity, text), = plant.stats.events
    assert kind == "watchdog" and severity == "info" and "disarmed" in text
    # its commands then stop: that is an alarm; back (still disarmed): the loss is over, said
    hand(plant, 4, COMMAND_TIMEOUT_S * 2, armed=False, mode="disarmed")
    plant._command_for(5, plant.setup.state0)
    assert plant.stats.events[-1][1] == "alarm" and "no command for" in plant.stats.events[-1][2]
    hand(plant, 5, 0.0, armed=False, mode="disarmed")
    plant._command_for(6, plant.setup.state0)
    assert plant.stats.events[-1][1] == "info" and "resumed" in plant.stats.events[-1][2]
    assert "stays safe" in plant.stats.events[-1][2] and len(plant.stats.events) == 3


def test_a_command_of_the_wrong_length_is_a_bad_message_said_once_and_never_applied(plant):
    """Another robot's command (not 6 + n_joints efforts) is dropped and counted as a bad message,
    said in one "warning" event naming both lengths and what to do (then at the 10th, 100th, ...:
    bus/node.py); the command in hand stays the last fitting one, so the watchdog goes safe, and
    nothing but finite, braked effort reaches the actuators."""
    n = 6 + plant.setup.model.n_joints
    st = plant.setup.state0
    good = hand(plant, 5, 0.0)
    for step, length in ((6, n - 1), (7, n + 3), (8, 6)):
        plant._on_command(Command(robot="uvms", t_s=0.0, tau=(0.7,) * length, state_seq=step, step=step,
                                  mode="tracking", armed=True))
    assert plant.node.bad_seen["command"] == 3 and plant.stats.commands == 0
    assert plant._cmd.step == 5 and plant._cmd.tau == tuple(good)  # the last fitting one is kept
    (kind, severity, text), = plant.stats.events  # said once, not three times
    assert (kind, severity) == ("bad-message", "warning")
    assert f"a command of {n - 1} efforts, this plant takes {n}" in text
    assert "ignored" in text and "start the controller with the plant's scenario" in text
    np.testing.assert_array_equal(plant._command_for(6, st), good)  # the fitting one, while fresh
    plant._cmd_wall -= COMMAND_TIMEOUT_S * 2  # then only wrong ones came: the watchdog goes safe
    safe = plant._command_for(7, st)
    assert np.all(np.isfinite(safe)) and not np.any(safe[:6]) and len(safe) == n
    assert plant.stats.events[-1][1] == "alarm" and "plant safe" in plant.stats.events[-1][2]
    for step in range(9, 16):  # the 10th is said again, with the count
        plant._on_command(Command(robot="uvms", t_s=0.0, tau=(0.7,) * (n + 1), state_seq=step, step=step,
                                  mode="tracking", armed=True))
    bad = [e for e in plant.stats.events if e[0] == "bad-message"]
    assert plant.node.bad_seen["command"] == 10 and len(bad) == 2 and "dropped 10 malformed" in bad[-1][2]


def test_plant_step_zeroes_a_wrong_length_command_given_directly():
    from uvms.sim.plant import plant_step

    node = plant_node(load_scenario("tank"), BusConfig.local(free_port()), lockstep=False)
    try:
        s = node.setup
        st = plant_step(s.model, s.state0, np.full(3, 1e6), s.step, s.current, np.random.default_rng(0))
        ref = plant_step(s.model, s.state0, np.zeros(6 + s.model.n_joints), s.step, s.current,
                         np.random.default_rng(0))
    finally:
        node.close()
    assert np.all(np.isfinite(st.x)) and not np.any(st.u_thr_cmd_N) and not np.any(st.tau_joint_cmd_Nm)
    np.testing.assert_array_equal(st.x, ref.x)


def test_a_lockstep_plant_names_the_sample_it_waited_for():
    """Lockstep waits for this sample's own command; when it does not come the alarm says which
    sample and how long, not a command age against the real-time limit."""
    node = plant_node(load_scenario("tank"), BusConfig.local(free_port()), lockstep=True)
    try:
        node.lockstep_timeout_s = 0.2
        hand(node, 5, 0.0)
        safe = node._command_for(6, node.setup.state0)
        assert not np.any(safe[:6]) and node.stats.lockstep_timeouts == 1
        kind, severity, text = node.stats.events[-1]
        assert (kind, severity) == ("watchdog", "alarm")
        assert "no command for sample 6 within 0.2 s (the last one answered sample 5)" in text, text
    finally:
        node.close()


def test_a_lockstep_plant_sends_its_unanswered_state_again_until_the_answer_comes():
    """A State lost on its way (a plant frozen mid-send: one link per peer) would leave lockstep
    waiting out its whole timeout: the plant sends the same State again every RESEND_S of its own
    waiting (the same message, seq included), and stops once the answer is in hand."""
    port = free_port()
    node = plant_node(load_scenario("tank"), BusConfig.local(port), lockstep=True)
    peer = BusNode(BusConfig.local(port))
    seen: list[State] = []
    peer.subscribe("state", seen.append)
    try:
        assert node.pub_state.wait_matching(10.0)
        node.lockstep_timeout_s = 5 * RESEND_S
        hand(node, 5, 0.0)
        n = node.setup.model.n_joints
        node._last_sent = State(robot="uvms", t_s=0.006, seq=41, step=6, p_world_vehicle_m=(0.0,) * 3,
                                q_world_vehicle=(1.0, 0.0, 0.0, 0.0), nu_body=(0.0,) * 6,
                                q_joints_rad=(0.0,) * n, qd_joints_radps=(0.0,) * n, f_meas_N=1.0)
        # nobody answers: it times out, having sent the State again meanwhile
        node._command_for(6, node.setup.state0)
        assert node.stats.lockstep_timeouts == 1 and node.stats.resent_states >= 2, node.stats
        deadline = time.monotonic() + 30.0
        while len(seen) < node.stats.resent_states and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(seen) == node.stats.resent_states and all(s == node._last_sent for s in seen)
        # answered at its first repeat (a controller that missed the first copy): no more repeats
        resent = node.stats.resent_states
        peer.subscribe("state", lambda s: node._on_command(Command(
            robot="uvms", t_s=s.t_s, tau=(0.5,) * (6 + n), state_seq=s.seq, step=s.step, mode="tracking", armed=True)))
        node._last_sent = msgspec.structs.replace(node._last_sent, seq=42, step=7)
        tau = node._command_for(7, node.setup.state0)
        assert np.all(tau == 0.5) and node.stats.resent_states == resent + 1 and node.stats.lockstep_timeouts == 1
    finally:
        peer.close()
        node.close()
