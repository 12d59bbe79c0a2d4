"""Who the console blames (server/node.py ``ConsoleBus.alarm_conditions``): a ConsoleBus of its
own on a private loopback port, the plant's and the controller's liveliness tokens declared by
real Zenoh sessions, their messages handed to the console's callbacks in the orders the bus may
deliver them, and the console's clock moved by the test (nothing sleeps on it)."""

from __future__ import annotations

import time

import pytest

from uvms.bus.node import BusNode
from uvms.bus.session import BusConfig, free_port
from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.description import load_description
from uvms.server.node import ConsoleBus

from test_server_join import Clock, command, state, telemetry

#: the bound on a wait for a liveliness change over the loopback bus (a ceiling, not a timing)
CEILING_S = 30.0


def wait_alive(console: ConsoleBus, role: str, alive: bool) -> None:
    deadline = time.monotonic() + CEILING_S
    while console.node.is_alive(role) != alive:
        assert time.monotonic() < deadline, f"{role} never {'appeared' if alive else 'went'}"
        time.sleep(0.02)


@pytest.fixture()
def bus():
    """A console and two peers holding the plant's and the controller's tokens."""
    port = free_port()
    desc = load_description(console_description(load_scenario("tank")))
    console = ConsoleBus(BusConfig.local(port), desc, clock=Clock())
    peers = {role: BusNode(BusConfig(connect=(f"tcp/127.0.0.1:{port}",))) for role in ("plant", "controller")}
    try:
        for role, node in peers.items():
            node.declare_alive(role)
            wait_alive(console, role, True)
        yield console, peers
    finally:
        for node in peers.values():
            if not node.closed:
                node.close()
        console.close()


def answered_up_to(console: ConsoleBus, last_state: int, last_command: int) -> None:
    """The plant's states 0..last_state and the controller's answers 0..last_command, then the
    console's clock 3 s on (everything is old: nothing has come since)."""
    for k in range(last_state + 1):
        console._on_state(state(k))
        if k <= last_command:
            console._on_command(command(k))
            console._on_telemetry(telemetry(k))
    console._clock.t += 3.0


def test_an_unanswered_state_with_both_tokens_present_is_the_controllers_stall(bus):
    console, _ = bus
    answered_up_to(console, 10, 9)
    cond = console.alarm_conditions()
    assert cond["controller"] and cond["controller"].startswith("controller stalled"), cond
    assert cond["plant"] is None, cond  # lockstep: the plant waits for that answer


def test_a_plant_whose_token_went_is_lost_even_when_its_last_state_is_unanswered(bus):
    """A plant frozen mid-send may have given its last state to the console and not to the
    controller (one link per peer); once its token is gone, the plant is the cause."""
    console, peers = bus
    answered_up_to(console, 10, 9)
    peers["plant"].close()
    wait_alive(console, "plant", False)
    cond = console.alarm_conditions()
    assert cond["plant"] and cond["plant"].startswith("plant lost"), cond
    assert cond["controller"] is None, cond


def test_all_answered_a_silent_plant_is_the_plants_and_a_lost_controller_the_controllers(bus):
    console, peers = bus
    answered_up_to(console, 10, 10)
    cond = console.alarm_conditions()
    assert cond["plant"] and cond["plant"].startswith("plant silent"), cond
    assert cond["controller"] is None, cond
    peers["controller"].close()
    wait_alive(console, "controller", False)
    cond = console.alarm_conditions()
    assert cond["controller"] and cond["controller"].startswith("controller lost"), cond
