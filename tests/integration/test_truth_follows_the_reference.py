"""The plant's Truth errors follow the reference the controller accepted (topic
``active_reference``), not the scenario's: a live reference change shows in ``Truth.e_true``.

Plant and controller nodes in this process on a private loopback bus, in lockstep (the plant
steps when the command for its sample is in hand), the tank scenario (f_d = 5 N). The new
reference is the scenario's own with a force step of -0.2 N (smooth) half a second after it is sent, the
path and its time origin unchanged, so the controller accepts it; from then on the truth's force
error is f_true - f_d(t) of the new reference, to the last bit."""

from __future__ import annotations

import threading
import time

import msgspec
import numpy as np

from uvms.bus.messages import ForceReference, Reference
from uvms.bus.session import BusConfig, BusNode, free_port
from uvms.controller.node import reference_from_message
from uvms.nodes import console_description, controller_node, plant_node
from uvms.scenario import load_scenario, with_overrides

STEP_N = -0.2


def test_truth_errors_follow_an_accepted_live_reference():
    scenario = with_overrides(load_scenario("tank"), {"duration_s": 3.0})
    port = free_port()
    hub = BusNode(BusConfig.local(port))
    ctrl = controller_node(scenario, BusConfig.local(port), arm=True)
    plant = plant_node(scenario, BusConfig.local(port), lockstep=True)
    truths, actives, events = [], [], []
    lock = threading.Lock()

    def on_truth(m):
        with lock:
            truths.append((m.t_s, m.f_true_N, m.e_true[0]))

    hub.subscribe("truth", on_truth)
    hub.subscribe("active_reference", actives.append)
    hub.subscribe("events", lambda e: events.append(e) if e.kind == "reference" else None)
    pub = hub.publisher("reference")
    runner = threading.Thread(target=plant.run, args=(3001,), daemon=True)
    try:
        ctrl.start()
        assert plant.wait_for_controller(20.0) and pub.wait_matching(10.0)
        runner.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not truths or truths[-1][0] < 1.0):
            time.sleep(0.01)
        r = console_description(scenario)["reference"]
        now = truths[-1][0]
        at_s = now + 0.5
        ref = msgspec.convert({"robot": "uvms", "t_s": now, **r, "start_t_s": 0.0}, Reference)
        ref = msgspec.structs.replace(ref, force=ForceReference(type="step", value_N=5.0, step_N=STEP_N, at_s=at_s))
        pub.put(ref)
        runner.join(timeout=240)
        assert not runner.is_alive(), "the plant did not finish its samples"
    finally:
        plant.stop()
        ctrl.close()
        plant.close()
        hub.close()
    assert [e.severity for e in events] == ["info"], [e.text for e in events]  # accepted
    assert len(actives) == 1 and actives[0].force.step_N == STEP_N
    t, f, e_f = (np.array(x) for x in zip(*truths))
    before, after = t < now, t > at_s + 1e-9
    assert before.sum() > 500 and after.sum() > 500
    # before: against the scenario's 5 N; after the step: against 4.8 N (the old code kept 5 N)
    assert np.array_equal(e_f[before], f[before] - 5.0)
    _, ref_fn = reference_from_message(ref)  # the step is smooth: f_d(t) from the law's own reference
    fd = np.array([ref_fn(x).f_d_N for x in t[after]])
    assert np.array_equal(e_f[after], f[after] - fd)
    assert fd[-1] == 5.0 + STEP_N and np.all(e_f[after][-100:] - (f[after][-100:] - 5.0) > 0.19)
