"""Live faults from the console (issue 15 item 1, docs/faults.md "Live faults"), against real
processes: a real uvicorn server, the controller and the plant on a private loopback bus.

- who may: operators and admins inject and clear (no lease needed); a viewer is refused (403),
  an anonymous caller too (401); every request is audited, accepted or refused;
- a bad table is refused by the plant with the scenario's rules, naming the key and the rule,
  and nothing is injected;
- an injected fault acts in the plant at once, at the plant's time of the request (a lost thruster
  gives no thrust from then on, and again after it ends), the plant says its start and end as
  events, and the console logs the operator's request (the event log and the audit).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from console_helpers import started_system  # noqa: E402
from test_server_api import CEILING_S, answered, frames  # noqa: E402

#: the tank's thrusters (sim/thrusters.py's layout), the third the lateral one
TANK_THRUSTERS = ["h_aft_stbd", "h_aft_port", "lateral", "vertical"]


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("console"), scenario="tank", viser=False, record=True,
                        lease_s=60.0) as s:
        yield s


def test_the_form_is_the_plants_own_and_only_operators_and_admins_inject(system):
    viewer = system.login("viewer")
    r = answered(viewer, "GET", "/api/faults")  # anyone logged in sees the live faults and the form
    assert r.status_code == 200, r.text
    form = r.json()["form"]
    assert "thruster-lost" in form and "sensor-bias" in form and "link-loss" in form
    assert "controller-restart" not in form  # a process fault: uvms up's supervisor's, and none runs here
    thr = next(f for f in form["thruster-lost"]["fields"] if f["name"] == "thruster")
    assert thr["choices"] == TANK_THRUSTERS  # this robot's names, not another preset's
    offset = next(f for f in form["sensor-bias"]["fields"] if f["name"] == "offset")
    assert offset["sizes"]["force"] == 1 and offset["sizes"]["encoders"] == 4
    lost = {"kind": "thruster-lost", "thruster": "lateral", "duration_s": 1.0}
    # a viewer and an anonymous caller are refused, and nothing is injected
    assert viewer.command("POST", "/api/faults/inject", {"fault": lost}).status_code == 403
    anon = system.client()
    assert anon.post("/api/faults/inject", json={"fault": lost}).status_code in (401, 403)
    op = system.login("op")
    # a bad table: refused by the plant with the scenario's rules, each naming its key
    for table, says in (({"kind": "thruster-lost", "thruster": "h_fs"}, "fault.thruster: 'h_fs' is not a thruster"),
                        ({"kind": "joint-jammed", "joint": 9}, "fault.joint: must be a joint number between 1 and 4"),
                        ({"kind": "sensor-bias", "source": "force", "offset": [0.1, 0.2]},
                         "fault.offset: expected an array of 1 number for source 'force'"),
                        ({"kind": "link-delay", "delay_s": 0.1, "start_s": 3.0}, "fault.start_s: a live fault starts now"),
                        ({"kind": "thruster-efficiency", "thruster": "lateral", "efficiency": 1.5},
                         "fault.efficiency"),
                        ({"thruster": "lateral"}, "fault.kind: required")):
        r = answered(op, "POST", "/api/faults/inject", {"fault": table})
        assert r.status_code == 422, (table, r.text)
        detail = r.json()["detail"]
        assert detail["accepted"] is False and any(says in x for x in detail["reasons"]), (table, detail)
    # a controller restart is a process fault: here no `uvms up` supervises the processes
    r = op.command("POST", "/api/faults/inject", {"fault": {"kind": "controller-restart", "duration_s": 1.0}})
    assert r.status_code == 503 and "no supervisor answers" in r.json()["detail"], r.text
    assert "start it again yourself" in r.json()["detail"]
    assert answered(op, "GET", "/api/faults").json()["live"] == []  # nothing injected by any of them
    audit = system.audit()
    assert any(a["what"] == "POST /api/faults/inject" and a["who"] == "viewer" and a["outcome"] == "refused"
               and "viewers command nothing" in a["why"] for a in audit)
    refused = [a for a in audit if a["what"] == "fault inject" and a["who"] == "op" and a["outcome"] == "refused"]
    assert len(refused) >= 7 and any("fault.thruster" in a["why"] for a in refused), refused


def test_a_lost_thruster_acts_at_once_ends_on_time_and_is_said_and_audited(system):
    system.armed_and_tracking(CEILING_S)
    op = system.login("op")  # an operator not holding control (the admin flies): no lease needed
    r = answered(op, "POST", "/api/faults/inject", {"fault": {"kind": "thruster-lost", "thruster": "lateral",
                                                       "duration_s": 1.5}})
    assert r.status_code == 200, r.text
    ans = r.json()
    t0 = ans["t_plant_s"]
    assert ans["accepted"] and ans["live"][-1].startswith(f"thruster-lost lateral from t = {t0:.3f} s to t = "
                                                          f"{t0 + 1.5:.3f} s"), ans
    # the plant's thrust: zero on the lateral thruster from the fault's start to its end
    got = frames(system, lambda fs: fs[-1]["t_s"] > t0 + 3.0)
    samples = [s for f in got for s in f["samples"] if s["u_thrust_N"]]
    during = [s["u_thrust_N"][2] for s in samples if t0 + 0.01 < s["t_s"] < t0 + 1.49]
    after = [s["u_thrust_N"][2] for s in samples if t0 + 1.6 < s["t_s"]]
    assert len(during) > 100 and all(u == 0.0 for u in during), during[:20]
    others = [s["u_thrust_N"][0] for s in samples if t0 + 0.01 < s["t_s"] < t0 + 1.49]
    assert any(u != 0.0 for u in others)  # the others still run
    assert len(after) > 100 and any(u != 0.0 for u in after)  # the thruster is back
    # said by the plant (start and end) and by the console (the operator's request)
    texts = [e["text"] for e in op.get("/api/events").json() if e["kind"] in ("fault", "operator")]
    assert any(f"fault thruster-lost lateral injected live by op at t = {t0:.3f} s, until t = {t0 + 1.5:.3f} s"
               in t for t in texts), texts[-10:]
    assert any(f"fault thruster-lost lateral ends at t = {t0 + 1.5:.3f} s" in t for t in texts), texts[-10:]
    assert any("op: fault inject" in t and "accepted" in t for t in texts), texts[-10:]
    assert any(a["what"] == "fault inject" and a["who"] == "op" and a["outcome"] == "accepted"
               for a in system.audit())
    # the list says it ended
    live = answered(op, "GET", "/api/faults").json()["live"]
    assert live[-1].endswith("(ended; injected by op)"), live


def test_clear_ends_a_permanent_fault_now(system):
    op = system.login("op2")
    r = answered(op, "POST", "/api/faults/inject", {"fault": {"kind": "sensor-bias", "source": "force", "offset": [0.05]}})
    assert r.status_code == 200, r.text
    t0 = r.json()["t_plant_s"]
    assert r.json()["live"][-1].startswith(f"sensor-bias force [0.05] from t = {t0:.3f} s, until cleared")
    frames(system, lambda fs: fs[-1]["t_s"] > t0 + 0.5)
    r = answered(op, "POST", "/api/faults/clear", {})
    assert r.status_code == 200, r.text
    t1 = r.json()["t_plant_s"]
    assert t1 > t0 and r.json()["live"][-1] == (f"sensor-bias force [0.05] from t = {t0:.3f} s to t = {t1:.3f} s "
                                                "(ended; injected by op2)")
    frames(system, lambda fs: fs[-1]["t_s"] > t1 + 0.2)
    texts = [e["text"] for e in op.get("/api/events").json() if e["kind"] == "fault"]
    assert any(f"fault sensor-bias force [0.05] cleared by op2 at t = {t1:.3f} s" in t for t in texts), texts[-5:]
    assert any(a["what"] == "faults clear" and a["who"] == "op2" and a["outcome"] == "accepted"
               for a in system.audit())


def test_the_consoles_link_lost_disarms_a_robot_armed_under_the_lease_then_data_is_live_again(system):
    """The console's own link (``link = "console"``, server/link.py) lost both ways for 3 s of
    the console's clock while the pilot has the robot armed under the lease: nothing reaches the
    console (its telemetry and state go stale), the pilot stream stops reaching the controller,
    which disarms itself (its 1 s pilot timeout), and the plant runs on; when the link returns the
    data is fresh again and shows the controller disarmed."""
    admin = system.admin()
    system.ensure_lease(admin)
    # armed by the admin's arm under the lease (the harness's `--arm` start is bound to no lease)
    admin.command("POST", "/api/ops", {"op": "disarm", "by": "test"})
    system.wait(lambda s: s["controller_state"] == "disarmed", CEILING_S, "disarmed")
    system.armed_and_tracking(CEILING_S, client=admin)
    op = system.login("op")
    for bad, says in (({"kind": "link-loss", "link": "console", "loss_prob": 0.0}, "fault.loss_prob: must be > 0"),
                      ({"kind": "link-delay", "link": "console", "delay_s": 3.0}, "fault.delay_s: must be > 0 and <= 2"),
                      ({"kind": "link-loss", "link": "console", "jitter": 1.0}, "fault.jitter: unknown key")):
        r = op.command("POST", "/api/faults/inject", {"fault": bad})
        assert r.status_code == 422 and any(says in x for x in r.json()["detail"]["reasons"]), (bad, r.text)
    t_plant_before = system.status()["t_s"]
    r = op.command("POST", "/api/faults/inject", {"fault": {"kind": "link-loss", "link": "console",
                                                           "loss_prob": 1.0, "duration_s": 3.0}})
    assert r.status_code == 200, r.text
    assert any(x.startswith("link-loss console p = 1, for 3.0 s") for x in r.json()["live"]), r.json()
    # during the outage: nothing fresh reaches the console
    st = system.wait(lambda s: not s["links"]["telemetry_fresh"] and not s["links"]["state_fresh"], CEILING_S,
                     "the console's data stale")
    # after it: fresh again, and the controller disarmed itself when the pilot stream stopped
    st = system.wait(lambda s: s["links"]["telemetry_fresh"] and s["controller_state"] != "armed", CEILING_S,
                     "fresh data after the outage, the controller no longer armed")
    assert st["controller_state"] == "disarmed" and not st["armed"], st
    assert st["t_s"] > t_plant_before  # the plant ran on
    texts = [e["text"] for e in op.get("/api/events").json() if e["kind"] == "fault"]
    assert any("fault link-loss console p = 1 injected live by op, for 3 s" in t for t in texts), texts[-5:]
    assert any(a["what"] == "fault inject" and a["who"] == "op" and a["outcome"] == "accepted"
               and a["after"].get("link") == "console" for a in system.audit())
