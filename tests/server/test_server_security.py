"""Who may command the robot (issue 6), against the real server: ``python -m uvms.server`` under
uvicorn with the controller and the plant on a private loopback bus, logged in as real users.

Every state-changing route (enumerated from the app's own OpenAPI, so that a new one cannot be
forgotten) refuses anonymous callers and viewers; websockets with a forged Origin or without a
session are refused at the handshake; CSRF, replays, stale commands, the rate limit (not the
e-stop), brute-force throttling; one pilot at a time with takeover asked, refused, accepted and
forced; a silent pilot's lease expires and the controller disarms; the audit log says each of
these with its outcome; a first start makes a one-time admin password that must be changed."""

from __future__ import annotations

import asyncio
import json
import re
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import websockets

sys.path.insert(0, str(Path(__file__).parent))

from console_helpers import ConsoleSystem, started_system  # noqa: E402

LEASE_S = 1.5


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with started_system(tmp_path_factory.mktemp("security"), scenario="tank", viser=True, record=False,
                      lease_s=LEASE_S) as s:
        yield s


def audit_after(system, mark: int, **match) -> list[dict]:
    """Audit entries after id ``mark`` whose fields contain (``what``, ``why``) or equal the
    others."""
    out = []
    for e in system.audit():
        if e["id"] <= mark:
            continue
        if all((v in (e.get(k) or "")) if k in ("what", "why") else e.get(k) == v for k, v in match.items()):
            out.append(e)
    return out


def last_id(system) -> int:
    a = system.audit()
    return a[-1]["id"] if a else 0


def arm(c, tries: int = 30) -> dict:
    """Arm as ``c`` (under its lease): on a starved machine the controller may find the plant's
    state stale for a moment, which refuses an arm; that is not what these tests look at."""
    for _ in range(tries):
        r = c.command("POST", "/api/ops", {"op": "arm"})
        body = r.json()
        if r.status_code != 200 or body["accepted"] is not False or "no fresh state" not in body["detail"]:
            return body
        time.sleep(0.3)
    return body


def concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "op2", path)


def test_every_state_changing_endpoint_refuses_anonymous_callers_and_viewers(system):
    spec = system.admin().get("/api/openapi.json").json()
    changing = sorted((m.upper(), p) for p, ops in spec["paths"].items() for m in ops
                      if m.upper() in ("POST", "DELETE", "PUT", "PATCH"))
    # the enumeration is the app's own: a sanity floor, not the list
    assert {("POST", "/api/ops"), ("POST", "/api/params"), ("POST", "/api/reference"),
            ("POST", "/api/lease/request"), ("POST", "/api/users"), ("DELETE", "/api/users/{name}")} <= set(changing)
    anon = system.client()
    viewer = system.login("viewer")
    mark = last_id(system)
    for method, path in changing:
        url = concrete(path)
        r = anon.request(method, url, json={}, headers={"Origin": system.url})
        if path == "/api/login":
            assert r.status_code in (401, 422), (path, r.status_code)  # the door itself
            continue
        assert r.status_code == 401 and r.json()["detail"]["code"] == "login", (method, path, r.text)
        if path in ("/api/logout", "/api/password"):
            continue  # a viewer's own session: not commands
        r = viewer.command(method, url, json={})
        assert r.status_code == 403 and r.json()["detail"]["code"] == "role", (method, path, r.text)
    # and every GET of the API but the session needs a session too
    for p, ops in spec["paths"].items():
        if "get" in ops and p != "/api/session":
            assert anon.get(concrete(p)).status_code == 401, p
    assert anon.get("/api/openapi.json").status_code == 401
    assert system.get("/").status_code == 200  # the page (and its login) is public
    refused = audit_after(system, mark, outcome="refused")
    assert any(e["who"] == "" and e["what"] == "POST /api/ops" and e["why"].startswith("login") for e in refused)
    assert any(e["who"] == "viewer" and e["role"] == "viewer" and e["what"] == "POST /api/ops"
               and e["why"].startswith("role") for e in refused)


def test_the_session_cookie_is_httponly_samesite_strict_and_unguessable(system):
    c = system.client()
    r = c.login("viewer", system.users["viewer"][1])
    cookie = r.headers["set-cookie"]
    attrs = {a.strip().split("=")[0].lower() for a in cookie.split(";")}
    assert {"httponly", "path"} <= attrs and "samesite=strict" in cookie.lower() and "secure" not in attrs
    sid = cookie.split(";")[0].split("=", 1)[1]
    assert len(sid) >= 40 and sid != r.json()["csrf"]
    assert c.get("/api/session").json()["user"] == "viewer"
    c.command("POST", "/api/logout")
    assert c.get("/api/session").status_code == 401
    r = system.get("/api/session", headers={"Cookie": f"uvms_session={sid}"})
    assert r.status_code == 401  # a logged-out session id is dead, whoever replays it


def test_a_viewer_sees_everything(system):
    v = system.login("viewer")
    for p in ("/api/status", "/api/params", "/api/reference", "/api/events", "/api/lease", "/api/description",
              "/api/recordings", "/viser/"):
        assert v.get(p).status_code == 200, p
    assert v.get("/api/users").status_code == 403 and v.get("/api/audit").status_code == 403


def ws_status(url: str, headers: dict, subprotocols=None) -> int:
    async def go() -> int:
        try:
            async with websockets.connect(url, additional_headers=headers, subprotocols=subprotocols,
                                          max_size=None, open_timeout=10):
                return 101
        except websockets.exceptions.InvalidStatus as e:
            return e.response.status_code
    return asyncio.run(go())


def test_a_forged_origin_or_no_session_is_refused_on_the_websockets(system):
    import viser

    op = system.login("op")
    base = system.url.replace("http", "ws")
    good = op.ws_headers()
    mark = last_id(system)
    for path, proto in (("/ws/telemetry", None), ("/viser", [f"viser-v{viser.__version__}"])):
        assert ws_status(base + path, good, proto) == 101, path
        assert ws_status(base + path, op.ws_headers(origin="http://evil.example"), proto) == 403, path
        assert ws_status(base + path, {"Cookie": good["Cookie"]}, proto) == 403, path  # no Origin at all
        assert ws_status(base + path, {"Origin": system.url}, proto) == 403, path  # no session
        assert ws_status(base + path, {"Origin": system.url, "Cookie": "uvms_session=forged"}, proto) == 403
    refused = audit_after(system, mark, outcome="refused")
    assert any(e["who"] == "op" and e["what"] == "websocket /ws/telemetry" and "evil.example" in e["why"]
               for e in refused)
    assert any(e["who"] == "op" and e["what"] == "websocket /viser" and e["why"].startswith("origin")
               for e in refused)
    assert any(e["who"] == "" and e["what"] == "websocket /viser" and e["why"].startswith("login") for e in refused)


def test_a_missing_or_wrong_csrf_token_or_a_foreign_origin_is_refused(system):
    op = system.login("op")
    mark = last_id(system)
    h = op.headers_for()
    del h["X-CSRF-Token"]
    r = op.post("/api/reference/preview", json={"path": {"type": "sine"}}, headers=h)
    assert r.status_code == 403 and r.json()["detail"]["code"] == "csrf"
    r = op.command("POST", "/api/reference/preview", {"path": {"type": "sine"}},
                   headers={"X-CSRF-Token": "guessed"})
    assert r.status_code == 403 and r.json()["detail"]["code"] == "csrf"
    r = op.command("POST", "/api/reference/preview", {"path": {"type": "sine"}},
                   headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and r.json()["detail"]["code"] == "origin"
    other = system.login("op2")  # another session's token is no good either
    r = op.command("POST", "/api/reference/preview", {"path": {"type": "sine"}}, headers={"X-CSRF-Token": other.csrf})
    assert r.status_code == 403 and r.json()["detail"]["code"] == "csrf"
    assert op.command("POST", "/api/reference/preview", {"path": {"type": "sine"}}).status_code == 200
    refused = audit_after(system, mark, who="op", outcome="refused", what="POST /api/reference/preview")
    assert [e["why"].split(":")[0] for e in refused] == ["csrf", "csrf", "origin", "csrf"]


def test_a_replayed_or_stale_command_is_refused(system):
    # the pilot re-arms (armed already: the arm rebinds it to this lease); replays of a disarm
    # would disarm it: none may pass
    system.armed_and_tracking()
    adm = system.admin()
    mark = last_id(system)
    assert arm(adm)["accepted"] is True
    seq = adm.seq  # the accepted arm's
    for n in (seq, seq - 1):
        r = adm.command("POST", "/api/ops", {"op": "disarm"}, seq=n)
        assert r.status_code == 409 and r.json()["detail"]["code"] == "replay", r.text
    r = adm.command("POST", "/api/ops", {"op": "disarm"}, seq=seq + 1, sent_ms=adm.server_ms() - 60_000)
    assert r.status_code == 409 and r.json()["detail"]["code"] == "stale"
    assert "-60" in r.json()["detail"]["reasons"][0]
    h = adm.headers_for(seq=seq + 2)
    del h["X-Seq"]
    r = adm.post("/api/ops", json={"op": "disarm"}, headers=h)
    assert r.status_code == 409 and r.json()["detail"]["reasons"][0].startswith("X-Seq: header missing")
    time.sleep(0.3)
    assert system.status()["controller_state"] == "armed"  # none of them disarmed it
    a = audit_after(system, mark, who="admin", what="op ")[-5:]
    assert [(e["what"], e["outcome"]) for e in a] == [("op arm", "accepted")] + [("op disarm", "refused")] * 4
    assert [e["why"].split(":")[0] for e in a[1:]] == ["replay", "replay", "stale", "headers"]


def test_brute_force_login_is_throttled_even_for_the_right_password(system):
    mark = last_id(system)
    c = system.client()
    for _ in range(4):
        r = c.login("op2", "not-the-password")
        assert r.status_code == 401 and r.json()["detail"]["reasons"] == ["wrong user name or password"]
    r = c.login("op2", "not-the-password")  # the fifth starts the lockout and says so
    assert r.status_code == 429 and r.json()["detail"]["code"] == "throttled"
    assert r.json()["detail"]["reasons"] == ["wrong user name or password; too many failed logins: try again in 2 s"]
    assert r.headers["Retry-After"] == "2"
    r = c.login("nobody", "not-the-password")  # a wrong name reads the same
    assert r.status_code in (401, 429)
    r = c.login("op2", system.users["op2"][1])
    assert r.status_code == 429 and r.json()["detail"]["code"] == "throttled"
    wait_s = int(r.headers["Retry-After"])
    assert 1 <= wait_s <= 300
    time.sleep(wait_s + 0.2)
    r = c.login("op2", system.users["op2"][1])
    assert r.status_code == 200, r.text
    a = audit_after(system, mark, what="login")
    mine = [e for e in a if e["who"] == "op2"]
    assert [e["outcome"] for e in mine] == ["refused"] * 6 + ["accepted"]
    assert mine[4]["why"] == "wrong user name or password; locked for 2 s"
    assert mine[5]["why"].startswith("throttled")
    text = system.audit_file.read_text()
    assert "not-the-password" not in text and system.users["op2"][1] not in text  # no password in the log


def hand_over(system, to) -> None:
    """The admin helper (holding the lease, the controller armed) hands the lease to ``to`` on
    request: the controller stays armed (releasing would disarm it, and the tank scenario loses
    its contact when disarmed)."""
    system.armed_and_tracking()
    adm = system.admin()
    to.keep_lease()
    r = to.command("POST", "/api/lease/request")
    assert r.status_code == 202 and r.json()["text"] == "asked admin", r.text
    assert adm.command("POST", "/api/lease/answer", {"accept": True}).json()["accepted"] is True
    assert arm(to)["accepted"] is True  # bound to its lease
    system.wait(lambda s: s["controller_state"] == "armed" and s["pilot"]["user"] == to.user, 10.0)


def test_two_operators_cannot_both_command_and_a_takeover_asks_the_holder(system):
    a, b = system.login("op"), system.login("op2")
    b.keep_lease()
    try:
        hand_over(system, a)
        mark = last_id(system)
        r = b.command("POST", "/api/ops", {"op": "disarm"})
        assert r.status_code == 403 and r.json()["detail"]["code"] == "lease" and "op holds" in r.text
        # the takeover asks the holder, who refuses: nothing moves
        r = b.command("POST", "/api/lease/request")
        assert r.status_code == 202 and r.json() == {"granted": False, "pending": True, "text": "asked op",
                                                    "lapses_in_s": 15.0}
        st = system.status()
        assert st["pilot"]["user"] == "op" and st["pilot"]["client"] == a.client_id
        assert st["lease_request"]["user"] == "op2"
        assert b.command("POST", "/api/lease/answer", {"accept": True}).status_code == 403  # not the holder
        assert a.command("POST", "/api/lease/answer", {"accept": False}).json()["accepted"] is False
        assert system.status()["pilot"]["user"] == "op" and system.status()["lease_request"] is None
        assert b.command("POST", "/api/ops", {"op": "disarm"}).status_code == 403
        # asked again, the holder accepts: the lease moves, the controller stays armed
        assert b.command("POST", "/api/lease/request").status_code == 202
        assert a.command("POST", "/api/lease/answer", {"accept": True}).json()["accepted"] is True
        st = system.status()
        assert st["pilot"]["user"] == "op2" and st["pilot"]["client"] == b.client_id
        r = a.command("POST", "/api/ops", {"op": "disarm"})
        assert r.status_code == 403 and "op2 holds" in r.text
        assert b.get("/api/session", headers={"X-Client-Id": b.client_id}).json()["holder"] is True
        assert a.get("/api/session", headers={"X-Client-Id": a.client_id}).json()["holder"] is False
        time.sleep(1.0)
        assert system.status()["controller_state"] == "armed"  # a hand-over keeps it armed
        # an operator cannot force; an admin can, at once
        r = a.command("POST", "/api/lease/force")
        assert r.status_code == 403 and r.json()["detail"]["code"] == "role"
        adm = system.admin()
        assert adm.command("POST", "/api/lease/force").json()["pilot"]["user"] == "admin"
        adm.keep_lease()
        assert b.command("POST", "/api/ops", {"op": "disarm"}).status_code == 403
        time.sleep(1.0)
        assert system.status()["controller_state"] == "armed"
        a_ = audit_after(system, mark)
        seq = [(e["who"], e["what"], e["outcome"]) for e in a_ if e["what"].startswith("lease")
               and e["what"] != "lease heartbeat"]
        assert seq == [("op2", "lease request", "accepted"),
                       ("op2", "lease answer accept", "refused"), ("op", "lease answer refuse", "accepted"),
                       ("op2", "lease request", "accepted"), ("op", "lease answer accept", "accepted"),
                       ("op", "lease force", "refused"), ("admin", "lease force", "accepted")], seq
        forced = [e for e in a_ if e["what"] == "lease force" and e["outcome"] == "accepted"][0]
        assert forced["before"]["user"] == "op2" and forced["after"]["user"] == "admin"
        assert any(e["who"] == "op2" and e["what"] == "op disarm" and e["why"].startswith("lease: op disarm: op holds")
                   for e in a_)
    finally:
        a.stop_heartbeats()
        b.stop_heartbeats()


def test_the_pilot_stream_and_every_status_name_the_holder(system):
    from uvms.bus.session import BusConfig, BusNode

    adm = system.admin()
    system.armed_and_tracking()  # the admin's helper holds the lease
    got: list = []
    node = BusNode(BusConfig(connect=(f"tcp/127.0.0.1:{system.bus_port}",), listen=("tcp/127.0.0.1:0",)))
    try:
        node.subscribe("pilot", got.append)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(got) < 5:
            time.sleep(0.1)
    finally:
        node.close()
    st = system.status()
    assert len(got) >= 5 and all(m.holder == "admin" and m.lease == st["pilot"]["lease"] for m in got[-3:])
    assert all(0.0 <= m.ttl_s <= LEASE_S for m in got) and [m.seq for m in got] == sorted(m.seq for m in got)

    async def status_frame():
        async with websockets.connect(system.url.replace("http", "ws") + "/ws/telemetry",
                                      additional_headers=adm.ws_headers(), max_size=None) as ws:
            while True:
                import json

                f = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
                if "status" in f:
                    return f["status"]

    fs = asyncio.run(status_frame())
    assert fs["pilot"]["user"] == "admin" and fs["pilot"]["client"] == adm.client_id and fs["lease_request"] is None
    assert adm.get("/api/lease").json()["pilot"]["lease"] == st["pilot"]["lease"]


def test_a_silent_pilot_loses_the_lease_and_the_robot_goes_safe(system):
    adm = system.admin()
    op = system.login("op")
    hand_over(system, op)
    lease_id = system.status()["pilot"]["lease"]
    st = system.status()
    assert st["controller_state"] == "armed" and st["pilot"]["user"] == "op"
    mark = last_id(system)
    op.stop_heartbeats()  # the browser goes silent
    st = system.wait(lambda s: s["controller_state"] == "disarmed", LEASE_S + 10.0, "disarmed after the expiry")
    assert st["pilot"] is None and not st["armed"]
    time.sleep(0.5)

    async def last_samples():
        async with websockets.connect(system.url.replace("http", "ws") + "/ws/telemetry",
                                      additional_headers=adm.ws_headers(), max_size=None) as ws:
            got = []
            while len(got) < 20:
                import json

                got += json.loads(await asyncio.wait_for(ws.recv(), 5.0))["samples"]
            return got

    samples = asyncio.run(last_samples())
    assert all(s["controller_state"] == "disarmed" and not any(s["tau"]) for s in samples[-10:])  # zero effort
    r = op.command("POST", "/api/ops", {"op": "arm"})
    assert r.status_code == 403 and r.json()["detail"]["code"] == "lease"  # no silent resurrection
    exp = audit_after(system, mark, what="lease expiry")
    assert len(exp) == 1 and exp[0]["who"] == "server" and exp[0]["before"]["user"] == "op"
    assert exp[0]["before"]["lease"] == lease_id and exp[0]["after"] is None
    dis = audit_after(system, mark, who="server", what="op disarm")
    assert dis and dis[0]["why"].startswith("server: lease of op expired")
    evs = adm.get("/api/events?limit=500").json()
    assert any(e["source"] == "controller" and e["kind"] == "audit" and
               e["text"].startswith("disarm by server: lease of op expired") for e in evs)


def test_the_rate_limit_refuses_a_flood_but_never_the_estop(system):
    op = system.login("op")
    stop = threading.Event()
    codes: list[tuple[float, int]] = []
    lock = threading.Lock()

    def flood() -> None:
        cid = uuid.uuid4().hex[:12]  # a client id per thread: each its own strictly increasing seq
        seq = 0
        while not stop.is_set():
            seq += 1
            r = op.command("POST", "/api/camera?preset=side", seq=seq, client_id=cid)
            with lock:
                codes.append((time.monotonic(), r.status_code))

    threads = [threading.Thread(target=flood, daemon=True) for _ in range(6)]
    mark = last_id(system)
    for t in threads:
        t.start()
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any(c == 429 for _, c in codes):
            time.sleep(0.05)
        assert any(c == 429 for _, c in codes), "no 429 from the flood"
        t0 = time.monotonic()
        r = op.command("POST", "/api/ops", {"op": "estop"})
        t1 = time.monotonic()
        while time.monotonic() < t1 + 10 and not any(c == 429 and t > t1 for t, c in codes):
            time.sleep(0.05)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=15)
    assert r.status_code == 200 and r.json()["accepted"] is True, r.text
    # the bucket was empty before and after the e-stop, the flood refused all along
    assert any(c == 429 and t < t0 for t, c in codes) and any(c == 429 and t > t1 for t, c in codes)
    system.wait(lambda s: s["controller_state"] == "estop", 5.0)
    assert audit_after(system, mark, who="op", what="op estop", outcome="accepted")
    rate = audit_after(system, mark, who="op", what="camera side", outcome="refused")
    assert rate and all(e["why"].startswith("rate: more than 20 commands/s") for e in rate)
    # the e-stop latched: reset it from another session (this one's bucket is empty); it runs
    # after the tests that need an armed controller (the tank loses its contact when stopped)
    adm = system.admin()
    system.ensure_lease(adm)
    assert adm.command("POST", "/api/ops", {"op": "reset"}).json()["accepted"] is True


def test_the_audit_log_is_readable_by_admins_only_and_pages(system):
    adm = system.admin()
    op = system.login("op")
    r = op.get("/api/audit")
    assert r.status_code == 403 and r.json()["detail"]["code"] == "role"
    entries = adm.get("/api/audit?limit=1000").json()["entries"]
    on_disk = system.audit()
    assert entries == on_disk[:1000]
    page = adm.get(f"/api/audit?after={on_disk[-3]['id']}").json()["entries"]
    assert [e["id"] for e in page] == [e["id"] for e in on_disk[-2:]]
    assert set(entries[0]) == {"id", "wall", "t_s", "who", "role", "client", "ip", "what", "before", "after",
                               "outcome", "why"}
    assert audit_after(system, 0, who="op", what="audit read", outcome="refused")


def test_admins_manage_users_and_every_change_is_audited(system):
    adm = system.admin()
    mark = last_id(system)
    r = adm.command("POST", "/api/users", {"name": "dana", "role": "viewer"})
    assert r.status_code == 200 and r.json()["must_change"] is True
    pw = r.json()["password"]
    assert len(pw) >= 10 and pw not in system.users_file.read_text()
    r = adm.command("POST", "/api/users", {"name": "Dana!", "role": "viewer"})
    assert r.status_code == 422 and "name 'Dana!'" in r.json()["detail"]["reasons"][0]
    r = adm.command("POST", "/api/users", {"name": "erin", "role": "operator", "password": "short"})
    assert r.status_code == 422 and "at least 10 characters" in r.json()["detail"]["reasons"][0]
    d = system.login("dana", pw)
    assert d.get("/api/status").json()["detail"]["code"] == "must-change-password"
    assert adm.command("POST", "/api/users/dana", {"role": "operator"}).json()["role"] == "operator"
    assert d.get("/api/session").status_code == 401  # a role change ends the user's sessions
    names = {u["name"]: u for u in adm.get("/api/users").json()["users"]}
    assert names["dana"]["role"] == "operator"
    reset = adm.command("POST", "/api/users/dana", {"reset_password": True}).json()
    assert reset["must_change"] and reset["password"] != pw
    assert adm.command("DELETE", "/api/users/dana").json() == {"removed": "dana"}
    assert adm.command("DELETE", "/api/users/dana").status_code == 422
    assert system.client().login("dana", reset["password"]).status_code == 401
    a = [(e["what"], e["outcome"]) for e in audit_after(system, mark, who="admin") if e["what"].startswith("user")]
    assert a == [("user add dana", "accepted"), ("user add Dana!", "refused"), ("user add erin", "refused"),
                 ("user role dana", "accepted"), ("user password reset dana", "accepted"),
                 ("user remove dana", "accepted"), ("user remove dana", "refused")]
    text = system.users_file.read_text() + system.audit_file.read_text()
    assert all(p not in text for _, p in system.users.values()) and reset["password"] not in text


def test_an_anonymous_flood_cannot_fill_the_audit_log(system):
    """Runs after the tests that look for anonymous refusals: it empties their allowance."""
    from concurrent.futures import ThreadPoolExecutor

    anon = system.client()
    mark = last_id(system)
    n = 200
    t0 = time.monotonic()
    with ThreadPoolExecutor(8) as pool:  # a flood, as fast as this machine sends it
        codes = list(pool.map(lambda _: anon.post("/api/ops", json={"op": "arm"}).status_code, range(n)))
    elapsed = time.monotonic() - t0
    assert codes == [401] * n
    time.sleep(0.5)  # the allowance refills (5 a second): the next refusal's line may be written
    anon.post("/api/ops", json={"op": "arm"})
    lines = audit_after(system, mark, who="", what="POST /api/ops")
    # the rule, whatever the machine's speed: a burst of 20, then 5 a second, while flooding
    allowed = 20 + 5.0 * (elapsed + 0.5) + 1
    assert 20 <= len(lines) <= min(allowed, n + 1), (len(lines), elapsed)
    # what was left out is counted on the next line written (on a slow machine the allowance refills
    # during the flood, so that line may be any one of them): nothing goes uncounted
    left_out = [int(m.group(1)) for ln in lines
                for m in [re.search(r"\((\d+) more anonymous refusals from 127\.0\.0\.1 not logged\)", ln["why"])] if m]
    assert len(lines) + sum(left_out) >= n + 1, (len(lines), left_out)
    if n + 1 > allowed:  # the flood outran the allowance
        assert left_out, [ln["why"] for ln in lines[-3:]]


def test_the_first_start_creates_admin_with_a_one_time_password_that_must_be_changed(tmp_path):
    with ConsoleSystem(tmp_path, users={}, controller=False, viser=False, record=False) as s:
        line = [ln for ln in s.first_lines if "first start" in ln]
        assert len(line) == 1, s.first_lines
        m = re.search(r'created user "admin" with one-time password (\S+) \((.+)\); log in and choose a new one',
                      line[0])
        assert m and Path(m.group(2)) == s.users_file
        pw = m.group(1)
        assert pw not in s.users_file.read_text() and "$argon2id$" in s.users_file.read_text()
        c = s.client()
        body = c.login("admin", pw).json()
        assert body["must_change_password"] is True and body["role"] == "admin"
        for path in ("/api/status", "/api/users", "/api/audit"):
            r = c.get(path)
            assert r.status_code == 403 and r.json()["detail"]["code"] == "must-change-password", path
        r = c.command("POST", "/api/ops", {"op": "estop"})
        assert r.status_code == 403 and r.json()["detail"]["code"] == "must-change-password"
        r = c.command("POST", "/api/password", {"old": pw, "new": pw})
        assert r.status_code == 422 and "differ" in r.json()["detail"]["reasons"][0]
        r = c.command("POST", "/api/password", {"old": "wrong-old-password", "new": "a-new-admin-pass"})
        assert r.status_code == 403
        other = s.client()  # a second session of the same user, with the old password
        assert other.login("admin", pw).status_code == 200
        r = c.command("POST", "/api/password", {"old": pw, "new": "a-new-admin-pass"})
        assert r.status_code == 200 and r.json()["must_change_password"] is False
        assert other.get("/api/session").status_code == 401  # ended by the change
        assert c.get("/api/status").status_code == 200
        assert "a-new-admin-pass" not in s.users_file.read_text()
        assert s.client().login("admin", pw).status_code == 401  # the one-time password is gone
        a = [(e["what"], e["outcome"]) for e in s.audit() if e["what"] == "password change"]
        assert a == [("password change", "refused"), ("password change", "refused"), ("password change", "accepted")]


def test_secure_cookies_and_an_allowed_origin_behind_a_tls_proxy(tmp_path):
    """--secure-cookies marks the cookie Secure; --allowed-origin admits a reverse proxy's public
    origin; behind a local proxy saying X-Forwarded-Proto https the own origin is https."""
    proxy = "https://console.example.org"
    with ConsoleSystem(tmp_path, controller=False, viser=False, record=False,
                       extra_server_args=("--secure-cookies", "--allowed-origin", proxy)) as s:
        r = s.client().post("/api/login", json={"username": "op", "password": s.users["op"][1]})
        cookie = r.headers["set-cookie"]
        assert "secure" in {a.strip().lower() for a in cookie.split(";")}
        sid = cookie.split(";")[0].split("=", 1)[1]
        ws = s.url.replace("http", "ws") + "/ws/telemetry"
        assert ws_status(ws, {"Origin": proxy, "Cookie": f"uvms_session={sid}"}) == 101
        assert ws_status(ws, {"Origin": "https://evil.example.org", "Cookie": f"uvms_session={sid}"}) == 403
        fwd = {"Origin": f"https://127.0.0.1:{s.http_port}", "Cookie": f"uvms_session={sid}",
               "X-Forwarded-Proto": "https"}
        assert ws_status(ws, fwd) == 101
        assert ws_status(ws, {**fwd, "X-Forwarded-Proto": "http"}) == 403  # http page, https origin
        r = s.post("/api/logout", {}, headers={"Cookie": f"uvms_session={sid}", "X-CSRF-Token": r.json()["csrf"],
                                               "Origin": "https://evil.example.org"})
        assert r.status_code == 403 and r.json()["detail"]["code"] == "origin"


def test_a_console_that_dies_leaves_no_robot_armed(tmp_path):
    """The pilot stream is the console's: SIGKILL the console while its pilot holds the lease and
    the controller is armed under it, and the controller disarms by itself, effort zero."""
    import signal

    from uvms.bus.session import BusConfig, BusNode

    with ConsoleSystem(tmp_path, viser=False, record=False, lease_s=LEASE_S) as s:
        op = s.login("op")
        op.take_lease()
        op.keep_lease()
        s.armed_and_tracking(client=op)
        r = arm(op)  # (re)bound to this pilot's lease
        assert r["accepted"] is True and "bound to the pilot stream" in r["detail"], r
        got: dict[str, list] = {"telemetry": [], "command": [], "events": []}
        node = BusNode(BusConfig(connect=(f"tcp/127.0.0.1:{s.bus_port}",), listen=("tcp/127.0.0.1:0",)))
        try:
            for topic in got:
                node.subscribe(topic, got[topic].append)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not got["telemetry"]:
                time.sleep(0.05)
            assert got["telemetry"] and got["telemetry"][-1].controller_state == "armed"
            op.stop_heartbeats()
            s.procs["server"].send_signal(signal.SIGKILL)
            n_before = len(got["telemetry"])
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and not (
                    len(got["telemetry"]) > n_before and got["telemetry"][-1].controller_state == "disarmed"):
                time.sleep(0.05)
            assert got["telemetry"][-1].controller_state == "disarmed"
            # the commands that follow the disarm (a few may still be in flight on their own
            # topic): wait for 15 more, then every one of the last 10 is unarmed and zero
            n_cmd = len(got["command"])
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and len(got["command"]) < n_cmd + 15:
                time.sleep(0.05)
            assert len(got["command"]) >= n_cmd + 15, "the controller stopped publishing commands"
            assert all(not c.armed and not any(c.tau) for c in got["command"][-10:])
            assert any(e.kind == "pilot" and e.severity == "alarm" and "no pilot heartbeat" in e.text
                       for e in got["events"])
        finally:
            node.close()


# -- the known gaps of issue 15: Host allowlist, audit rotation, TLS --------------------------


def raw_ws_status(port: int, host: str, headers: dict) -> tuple[int, bytes]:
    """A websocket handshake to 127.0.0.1:``port`` naming ``host`` in its Host header, as a
    browser on a rebound DNS name sends it: the answer's status and body."""
    import base64
    import os
    import socket

    key = base64.b64encode(os.urandom(16)).decode()
    lines = ["GET /ws/telemetry HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13", *(f"{k}: {v}" for k, v in headers.items())]
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
        head, _, body = data.partition(b"\r\n\r\n")
        length = int(re.search(rb"(?i)content-length: *(\d+)", head).group(1)) if b"ontent-length" in head else 0
        while len(body) < length:
            chunk = s.recv(4096)
            if not chunk:
                break
            body += chunk
    return int(head.split()[1]), body


def test_a_foreign_host_header_is_refused_everywhere_dns_rebinding(system):
    """A hostile page whose DNS name is rebound to 127.0.0.1 talks to the console with its own
    name in Host: the page, the API (even the login) and the websockets refuse it with 421,
    saying what to do; the console's own names pass."""
    port = system.http_port
    evil = f"rebind.evil.example:{port}"
    mark = last_id(system)
    for path in ("/", "/console.css", "/api/session", "/api/status", "/viser/"):
        r = system.get(path, headers={"Host": evil})
        assert r.status_code == 421, (path, r.status_code)
        d = r.json()["detail"]
        assert d["code"] == "host" and "'rebind.evil.example:" in d["reasons"][0]
        assert "--allowed-host rebind.evil.example" in d["reasons"][0] and "127.0.0.1" in d["reasons"][0]
    r = system.post("/api/login", {"username": "op", "password": system.users["op"][1]},
                    headers={"Host": evil, "Origin": f"http://{evil}"})
    assert r.status_code == 421 and "set-cookie" not in r.headers  # no session for a rebound page
    op = system.login("op")  # a real session (its cookie belongs to 127.0.0.1) replayed by name
    r = system.get("/api/status", headers={"Host": evil, "Cookie": f"uvms_session={op.cookies['uvms_session']}"})
    assert r.status_code == 421
    r = op.command("POST", "/api/ops", {"op": "estop"}, headers={"Host": evil, "Origin": f"http://{evil}"})
    assert r.status_code == 421 and not audit_after(system, mark, what="op estop")
    ws_headers = {"Origin": f"http://{evil}", "Cookie": f"uvms_session={op.cookies['uvms_session']}"}
    status, body = raw_ws_status(port, evil, ws_headers)
    assert status == 421 and b'"code": "host"' in body
    # the console's own names, any port, upper case or not
    own = {"Origin": f"http://127.0.0.1:{port}", "Cookie": f"uvms_session={op.cookies['uvms_session']}"}
    assert raw_ws_status(port, f"127.0.0.1:{port}", own)[0] == 101
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}", f"[::1]:{port}", "127.0.0.1"):
        assert system.get("/", headers={"Host": host}).status_code == 200, host
    r = system.get("/", headers={"Host": ""})
    assert r.status_code == 421 and "no Host header" in r.json()["detail"]["reasons"][0]
    refused = audit_after(system, mark, outcome="refused")
    assert any(e["what"] == "GET /" and e["why"].startswith("host: Host 'rebind.evil.example") for e in refused)
    assert any(e["what"] == "websocket /ws/telemetry" and e["why"].startswith("host") for e in refused)


def test_plain_http_sends_no_hsts(system):
    r = system.get("/")
    assert r.status_code == 200 and "strict-transport-security" not in r.headers
    r = system.client().login("viewer", system.users["viewer"][1])
    assert "strict-transport-security" not in r.headers and "secure" not in r.headers["set-cookie"].lower()


def test_the_audit_log_rotates_by_size_keeps_n_files_and_pages_across_them(tmp_path):
    """--audit-max-bytes 4k --audit-keep 2: the file never grows past 4 KiB, FILE.1 and FILE.2
    are kept and nothing older; ids run on across the files and across a restart, and the
    admins' reader pages through the kept files and the current one."""
    with ConsoleSystem(tmp_path, controller=False, viser=False, record=False,
                       extra_server_args=("--audit-max-bytes", "4k", "--audit-keep", "2")) as s:
        v = s.login("viewer")
        for i in range(80):  # each refused command is one audit line of about 300 bytes
            assert v.command("POST", "/api/ops", {"op": "arm"}).status_code == 403
        files = [s.audit_file.with_name(f"audit.jsonl.{i}") for i in (2, 1)] + [s.audit_file]
        assert all(f.is_file() for f in files) and not s.audit_file.with_name("audit.jsonl.3").exists()
        assert all(f.stat().st_size <= 4096 and f.stat().st_mode & 0o777 == 0o600 for f in files)
        kept = [json.loads(ln) for f in files for ln in f.read_text().splitlines()]  # whole lines only
        ids = [e["id"] for e in kept]
        assert ids == list(range(ids[0], ids[0] + len(ids))) and ids[0] > 1  # the oldest were deleted
        assert s.admin().get(f"/api/audit?after={ids[0] - 1}&limit=1000").json()["entries"][:len(kept)] == kept
        s.stop_process("server")
        s._admin = None
        s.start()  # a restart: the reader now reads the files, the ids run on
        entries = s.admin().get("/api/audit?after=0&limit=1000").json()["entries"]
        on_disk = [json.loads(ln) for f in [s.audit_file.with_name(f"audit.jsonl.{i}") for i in (2, 1)]
                   + [s.audit_file] if f.is_file() for ln in f.read_text().splitlines()]
        assert entries == on_disk and on_disk[-1]["what"] == "login" and on_disk[-1]["id"] > ids[-1]
        assert [e["id"] for e in on_disk] == list(range(on_disk[0]["id"], on_disk[-1]["id"] + 1))


def self_signed(dirpath: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1, localhost and console.test, made by openssl."""
    import subprocess

    cert, key = dirpath / "cert.pem", dirpath / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                    "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "2", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost,DNS:console.test"],
                   check=True, capture_output=True)
    return cert, key


class TlsConsole(ConsoleSystem):
    """A console that speaks HTTPS itself (``--certfile/--keyfile``), without controller and plant."""

    def __init__(self, workdir: Path, cert: Path, key: Path, extra: tuple[str, ...] = ()):
        super().__init__(workdir, controller=False, viser=False, record=False,
                         extra_server_args=("--certfile", str(cert), "--keyfile", str(key), *extra))
        self.cert = cert
        self.url = f"https://127.0.0.1:{self.http_port}"

    def start(self) -> "TlsConsole":
        from console_helpers import _readline

        self.workdir.mkdir(parents=True, exist_ok=True)
        desc = self.workdir / "description.json"
        from uvms.nodes import console_description
        from uvms.scenario import load_scenario

        desc.write_text(json.dumps(console_description(load_scenario(self.scenario))))
        from uvms.server.auth import UserStore

        store = UserStore(self.users_file)
        for name, (role, password) in self.users.items():
            store.add(name, role, password)
        server = self._spawn("server", [sys.executable, "-m", "uvms.server", "--description", str(desc),
                                        "--port", str(self.http_port), "--no-3d", "--no-record", "--nice", "0",
                                        "--users", str(self.users_file), "--audit", str(self.audit_file),
                                        "--listen", f"tcp/127.0.0.1:{self.bus_port}", *self.extra])
        line = ""
        for _ in range(200):
            line = _readline(server, 120.0)
            if not line or "uvms console: " in line:
                break
        if "uvms console: https://" not in line:
            self.stop()
            raise RuntimeError(f"console did not start: {line!r} {self.logs['server'].read_text()}")
        return self

    def client(self):
        from console_helpers import Client

        import ssl

        c = Client(self.url, origin=self.url, verify=ssl.create_default_context(cafile=str(self.cert)))
        self._clients.append(c)
        return c

    def get(self, path: str, **kw):
        import ssl

        import httpx

        return httpx.get(self.url + path, verify=ssl.create_default_context(cafile=str(self.cert)), timeout=60.0,
                         **kw)


def test_the_console_speaks_tls_itself_with_hsts_and_secure_cookies(tmp_path):
    """--certfile/--keyfile: a real HTTPS request (the certificate verified) gets HSTS and a
    Secure session cookie; the https origin is the own one (websocket over wss); an
    --allowed-host name passes and a foreign one does not, over TLS too."""
    import ssl

    cert, key = self_signed(tmp_path)
    with TlsConsole(tmp_path, cert, key, extra=("--allowed-host", "console.test")) as s:
        r = s.get("/")
        assert r.status_code == 200 and r.headers["strict-transport-security"] == "max-age=31536000"
        c = s.client()
        r = c.login("op", s.users["op"][1])
        assert r.status_code == 200 and "strict-transport-security" in r.headers
        attrs = {a.strip().lower() for a in r.headers["set-cookie"].split(";")}
        assert {"secure", "httponly", "samesite=strict"} <= attrs
        assert c.get("/api/status").headers["strict-transport-security"] == "max-age=31536000"
        assert c.command("POST", "/api/lease/request").status_code == 200  # https Origin is the own one
        ctx = ssl.create_default_context(cafile=str(cert))

        async def wss(origin: str) -> int:
            try:
                async with websockets.connect(s.url.replace("https", "wss") + "/ws/telemetry", ssl=ctx,
                                              additional_headers={**c.ws_headers(), "Origin": origin},
                                              open_timeout=30):
                    return 101
            except websockets.exceptions.InvalidStatus as e:
                return e.response.status_code

        assert asyncio.run(wss(s.url)) == 101
        assert asyncio.run(wss(s.url.replace("https", "http"))) == 403  # the page is https, not http
        assert s.get("/", headers={"Host": f"console.test:{s.http_port}"}).status_code == 200
        r = s.get("/", headers={"Host": f"rebind.evil.example:{s.http_port}"})
        assert r.status_code == 421 and "strict-transport-security" in r.headers
        import httpx

        with pytest.raises(httpx.HTTPError):  # plain HTTP to the TLS port gets no page
            httpx.get(f"http://127.0.0.1:{s.http_port}/", timeout=30.0)
