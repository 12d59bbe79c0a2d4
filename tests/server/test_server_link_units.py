"""The console's own link faults (server/link.py): the rules of a table, and the edge itself with
a stepped clock (no wall clock: the delayed messages' thread is waited on by the event)."""

from __future__ import annotations

import math
import threading

import pytest

from uvms.server.link import ConsoleLink, LinkFaultError, console_link_fault


@pytest.mark.parametrize("table,says", [
    ({"kind": "link-loss", "link": "console", "loss_prob": 0.0}, "fault.loss_prob: must be > 0 and <= 1, got 0"),
    ({"kind": "link-loss", "link": "console", "loss_prob": float("nan")}, "fault.loss_prob: expected a finite number"),
    ({"kind": "link-delay", "link": "console", "delay_s": 2.5}, "fault.delay_s: must be > 0 and <= 2, got 2.5"),
    ({"kind": "link-delay", "link": "console", "loss_prob": 0.5}, "fault.loss_prob: unknown key for link-delay"),
    ({"kind": "link-loss", "link": "console", "duration_s": -1}, "fault.duration_s: must be a finite number >= 0"),
    ({"kind": "link-loss", "link": "console", "start_s": 1.0}, "fault.start_s: a live fault starts now"),
    ({"kind": "thruster-lost", "link": "console"}, "fault.kind: the console's link takes"),
])
def test_a_bad_console_link_fault_names_its_key_and_rule(table, says):
    with pytest.raises(LinkFaultError) as e:
        console_link_fault(table, 0.0, "op")
    assert any(says in r for r in e.value.reasons), e.value.reasons


def test_loss_then_delay_then_clear_at_the_edge():
    now = [100.0]
    link = ConsoleLink(clock=lambda: now[0], seed=1)
    got = []
    handler = link.inbound(got.append)
    handler(1)
    assert got == [1]  # no fault: at once, on the caller's thread
    f = console_link_fault({"kind": "link-loss", "link": "console", "duration_s": 2.0}, now[0], "op")
    assert (f.t0, f.t1, f.loss_prob) == (100.0, 102.0, 1.0)
    link.add(f)
    for k in range(50):
        handler(k)
    assert got == [1] and link.lost == 50  # an outage: everything lost
    now[0] = 102.0  # its end
    handler(2)
    assert got == [1, 2]
    # half lost: about half of 2,000 pass
    link.add(console_link_fault({"kind": "link-loss", "link": "console", "loss_prob": 0.5}, now[0], "op"))
    before = len(got)
    for k in range(2000):
        handler(k)
    assert 800 < len(got) - before < 1200
    ended = link.clear(now[0])
    assert len(ended) == 1 and math.isinf(ended[0].t1)
    assert link.live_lines(now[0])[-1].endswith("(the console's clock; ended; injected by op)")
    # a delay: handed on by the link's thread, in order, once its time has come
    link.add(console_link_fault({"kind": "link-delay", "link": "console", "delay_s": 0.5}, now[0], "op"))
    done = threading.Event()
    late = []
    h2 = link.inbound(lambda m: (late.append(m), m == "c" and done.set()))
    for m in "abc":
        h2(m)
    assert late == []
    now[0] += 0.6
    with link._lock:
        link._wake.notify()
    assert done.wait(30.0), late
    assert late == ["a", "b", "c"] and link.delayed == 3
    link.close()
