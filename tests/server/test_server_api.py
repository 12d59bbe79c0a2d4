"""The console server against real processes: a real uvicorn server (``python -m uvms.server``),
the controller and the plant on a private loopback bus. REST API, validation by the controller,
the telemetry websocket's delivery and isolation of a stalled client, e-stop, the 3D proxy and the
recordings."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import sys
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import websockets

sys.path.insert(0, str(Path(__file__).parent))

from console_helpers import ROOT, VISER_CAMERA, started_system  # noqa: E402

from uvms.bus.frames import decode_frame  # noqa: E402


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    # a long pilot lease: a machine busy with other work delays the heartbeats by seconds, and
    # these tests watch the API, not the lease (tests/server/test_server_security.py does)
    with started_system(tmp_path_factory.mktemp("console"), scenario="tank", viser=True, record=True,
                        lease_s=60.0) as s:
        yield s


def answered(c, method: str, path: str, body: dict | None = None):
    """A command that the controller answers (``/api/params``): sent again while the console
    says "no controller answers" (503: its 3 s wait ran out on a busy machine), up to CEILING_S."""
    deadline = time.monotonic() + CEILING_S
    while True:
        r = c.get(path) if method == "GET" else c.command(method, path, body)
        if r.status_code != 503 or time.monotonic() > deadline:
            return r
        time.sleep(0.5)


#: the bound on any wait of these tests: it only ends a hang (a loaded machine slows the
#: simulated time down; the tests count simulated seconds, never wall-clock ones)
CEILING_S = 120.0


async def _frames(url: str, until, name: str = "", headers: dict | None = None,
                  ceiling_s: float = CEILING_S) -> list[dict]:
    """The frames of the telemetry websocket from now until ``until(frames)`` holds, each checked
    against its contract (bus.frames.Frame: decode_frame raises on any field out of it); a
    TimeoutError after ``ceiling_s`` of wall clock (a hang, not a slow machine)."""
    out: list[dict] = []
    async with websockets.connect(url + f"?name={name}", max_size=None, additional_headers=headers) as ws:
        async def take() -> None:
            while not out or not until(out):
                text = await ws.recv()
                decode_frame(text)
                out.append(json.loads(text))

        try:
            await asyncio.wait_for(take(), ceiling_s)
        except asyncio.TimeoutError:
            span = out[-1]["t_s"] - out[0]["t_s"] if out else 0.0
            raise TimeoutError(f"telemetry: {len(out)} frames over {span:.3f} s of simulated time in "
                               f"{ceiling_s:.0f} s, the condition not met") from None
    return out


def sim_span(seconds: float):
    """``until``: the frames cover ``seconds`` of simulated time (the frames' t_s)."""
    return lambda fs: fs[-1]["t_s"] - fs[0]["t_s"] >= seconds


def n_samples(n: int):
    """``until``: the frames carry at least ``n`` samples."""
    return lambda fs: sum(len(f["samples"]) for f in fs) >= n


def n_frames(n: int):
    """``until``: ``n`` frames received."""
    return lambda fs: len(fs) >= n


def frames(system, until) -> list[dict]:
    return asyncio.run(_frames(system.url.replace("http", "ws") + "/ws/telemetry", until,
                               headers=system.admin().ws_headers()))


def test_status_shows_every_link_the_controller_and_its_loop_rate(system):
    # lockstep on a shared machine: the loop runs as fast as the CPU lets it (its speed is
    # `uvms bench`'s to measure; here: the status reports a running loop)
    st = system.wait(lambda s: s["loop_rate_hz"] > 0 and s["real_time_factor"] > 0, CEILING_S, "loop rate")
    links = st["links"]
    assert links["server_bus"] == "up" and links["controller_alive"] and links["plant_alive"]
    assert links["browser_server"] == "up"
    assert st["controller_state"] in ("armed", "breach-safe")
    assert isinstance(st["alarms"], list)


def test_the_api_is_documented_in_openapi(system):
    spec = system.admin().get("/api/openapi.json").json()
    for path in ("/api/status", "/api/params", "/api/reference", "/api/reference/preview", "/api/ops",
                 "/api/recordings", "/api/recordings/{name}", "/api/description", "/api/events"):
        assert path in spec["paths"], path
    assert set(spec["paths"]["/api/params"]) == {"get", "post"}
    assert "422" in spec["paths"]["/api/params"]["post"]["responses"]


def test_a_refused_parameter_gives_the_controllers_reasons_and_changes_nothing(system):
    c = system.admin()
    before = answered(c, "GET", "/api/params").json()
    assert before["accepted"] and before["meta"]["performance.position.rho_inf"]["unit"] == "m"
    system.armed_and_tracking()
    r = answered(c, "POST", "/api/params", {"changes": {"performance.position.M_upper": 1e-6,
                                                      "performance.position.M_lower": 1e-6,
                                                      "performance.position.rho_inf": 1e-7}, "by": "test"})
    assert r.status_code == 422
    reasons = r.json()["detail"]["reasons"]
    assert any("envelope y" in x or "envelope z" in x for x in reasons), reasons
    r = answered(c, "POST", "/api/params", {"changes": {"performance.force.rho_infinity": 0.5}, "by": "test"})
    assert r.status_code == 422 and "unknown parameter" in r.json()["detail"]["reasons"][0]
    after = answered(c, "GET", "/api/params").json()
    assert after["params"] == before["params"]
    # an acceptable change is applied, and put back
    r = answered(c, "POST", "/api/params", {"changes": {"controller.velocity_filter_hz": 150.0}, "by": "test"})
    assert r.status_code == 200 and r.json()["params"]["controller.velocity_filter_hz"] == 150.0
    r = answered(c, "POST", "/api/params", {"changes": {"controller.velocity_filter_hz":
                                                        before["params"]["controller.velocity_filter_hz"]}})
    assert r.status_code == 200
    evs = c.get("/api/events").json()
    assert any(e["kind"] == "operator" and "params set" in e["text"] for e in evs)


def test_a_bad_reference_is_refused_naming_the_field(system):
    c = system.admin()
    system.ensure_lease(c)
    r = c.command("POST", "/api/reference", {"path": {"type": "waypoints", "points_m": [[0.0, 0.0]]}})
    assert r.status_code == 422 and "points_m" in r.json()["detail"]["reasons"][0]
    r = c.command("POST", "/api/reference", {"path": {"type": "spiral"}})
    assert r.status_code == 422
    r = c.command("POST", "/api/reference/preview", {"path": {"type": "line", "start_m": [0, 0],
                                                              "end_m": [2.0, 0], "period_s": 10}})
    assert r.status_code == 200 and not r.json()["feasible"]
    assert any("leaves the panel" in x for x in r.json()["reasons"])


def settled(system, timeout_s: float = CEILING_S) -> dict:
    """Armed, tracking, and the position errors well inside their bands: the latest frame."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        system.armed_and_tracking(CEILING_S)
        fr = [f for f in frames(system, n_samples(1)) if f["samples"]][-1]
        s = fr["samples"][-1]
        if s["controller_state"] == "armed" and not s["breach"] and abs(s["xi"][1]) < 0.3 and abs(s["xi"][2]) < 0.3:
            return fr
    raise TimeoutError("the controller did not settle")


def test_a_new_trajectory_moves_the_target_then_the_tool(system):
    fr = settled(system)
    tool = np.array(fr["p_world_tool_m"])
    start = [round(float(tool[1]), 4), round(float(tool[2]), 4)]
    goal = [start[0] + 0.03, start[1]]
    body = {"path": {"type": "waypoints", "points_m": [start, goal], "speed_mps": 0.03}, "by": "test"}
    c = system.admin()
    system.ensure_lease(c)
    pre = c.command("POST", "/api/reference/preview", body).json()
    assert pre["feasible"], pre["reasons"]
    assert pre["points_m"][0] == pytest.approx(start) and pre["points_m"][-1] == pytest.approx(goal)
    r = c.command("POST", "/api/reference", body)
    assert r.status_code == 200, r.text
    assert r.json()["accepted"] is True, r.json()
    # 1 s of motion (3 cm at 3 cm/s); watched for up to 4 s of simulated time, however long the
    # machine takes to simulate them
    def arrived(fs) -> bool:
        f = fs[-1]
        return (abs(f["target_yz_m"][0] - goal[0]) < 1e-3 and f.get("p_world_tool_m") is not None
                and f["p_world_tool_m"][1] - tool[1] > 0.015)

    got = frames(system, lambda fs: arrived(fs) or sim_span(4.0)(fs))
    targets = np.array([f["target_yz_m"] for f in got])
    tools = np.array([f["p_world_tool_m"] for f in got if f.get("p_world_tool_m") is not None])
    assert abs(targets[-1][0] - goal[0]) < 1e-3, targets[-1]  # the target reached the goal
    assert tools[-1][1] - tool[1] > 0.015, (tools[-1], tool)  # and the tool followed it


def test_a_circle_from_the_tool_starts_at_the_tool(system):
    c = system.admin()
    system.ensure_lease(c)
    # the simulator paused: the tool stands still between the frame and the request (on a loaded
    # machine that gap is long enough for the tool to move millimetres)
    assert c.command("POST", "/api/ops", {"op": "pause"}).status_code == 200
    try:
        # paused in effect: the simulated time stands still over several frames (a frame then
        # holds the last tool position there is)
        still = frames(system, lambda fs: len(fs) >= 4 and len({f["t_s"] for f in fs[-4:]}) == 1)
        tool = np.array(still[-1]["p_world_tool_m"])
        body = {"path": {"type": "circle", "radius_m": 0.02, "period_s": 20.0, "phase_rad": float(np.pi / 2),
                         "ramp_s": 2.0}, "from_tool": True}
        pre = c.command("POST", "/api/reference/preview", body)
        assert pre.status_code == 200, pre.text
        pts = np.array(pre.json()["points_m"])
        assert np.allclose(pts[0], tool[1:3], atol=1e-6), (pts[0], tool)  # the first point is the tool
        centre = pts[0] - 0.02 * np.array([0.0, 1.0])  # phase pi/2: the centre below the tool
        assert np.allclose(np.linalg.norm(pts - centre, axis=1), 0.02, atol=1e-6)
        bad = c.command("POST", "/api/reference/preview", {"path": {"type": "circle", "radius_m": "big"},
                                                           "from_tool": True})
        assert bad.status_code == 422 and "radius_m" in bad.json()["detail"]["reasons"][0]
    finally:
        assert c.command("POST", "/api/ops", {"op": "resume"}).status_code == 200


def test_every_client_keeps_receiving_fresh_frames_while_a_stalled_one_is_dropped(system):
    """A client that stops reading loses only its own frames (its queue full, the oldest
    dropped), while two others receive every frame and every sample, in order, over seconds of
    simulated time. Behaviour, counted against the frames' own indices and simulated time; the
    delivery rate is measured by `uvms bench console`, not asserted here."""
    # a client that completes the handshake and then never reads, with a tiny receive buffer
    stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(("127.0.0.1", system.http_port))
    key = base64.b64encode(os.urandom(16)).decode()
    h = system.admin().ws_headers()
    stalled.sendall((f"GET /ws/telemetry?name=stalled HTTP/1.1\r\nHost: 127.0.0.1:{system.http_port}\r\n"
                     f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                     f"Sec-WebSocket-Version: 13\r\nOrigin: {h['Origin']}\r\nCookie: {h['Cookie']}\r\n\r\n"
                     ).encode())
    try:
        def stalled_info():
            mine = [c for c in system.status()["clients"] if c["name"] == "stalled"]
            return mine[0] if mine else None

        # first the stalled client really is stuck: its queue full, its oldest frames dropped
        deadline = time.monotonic() + CEILING_S
        info = None
        while time.monotonic() < deadline:
            info = stalled_info()
            if info and info["dropped"] > 0:
                break
            time.sleep(0.25)
        assert info and info["dropped"] > 0 and info["queued"] <= 8, info
        system.armed_and_tracking(CEILING_S)  # the loop runs: the simulated time advances
        url = system.url.replace("http", "ws") + "/ws/telemetry"
        span_s = 2.0

        async def two():
            h = system.admin().ws_headers()
            return await asyncio.gather(_frames(url, sim_span(span_s), "a", h), _frames(url, sim_span(span_s), "b", h))

        got_a, got_b = asyncio.run(two())
        later = stalled_info()
        streams = []
        for got in (got_a, got_b):
            idx = [f["index"] for f in got]
            assert idx == list(range(idx[0], idx[0] + len(idx))), idx  # not one frame lost
            for f in got:
                assert {"t_s", "samples", "target_yz_m"} <= set(f)
            ts = [f["t_s"] for f in got]
            assert all(b >= a for a, b in zip(ts, ts[1:])) and ts[-1] - ts[0] >= span_s
            samples = [(s["sample"], s["t_s"]) for f in got for s in f["samples"]]
            ks = [k for k, _ in samples]
            assert all(b > a for a, b in zip(ks, ks[1:]))  # in order, none twice
            # fresh all along: samples over the whole span, none of the frames stale by more
            # than a few telemetry periods of simulated time
            t = np.array([t for _, t in samples])
            assert t.size and t[-1] - t[0] >= 0.9 * span_s, (t[0], t[-1])
            assert np.max(np.diff(t)) < 0.25, np.max(np.diff(t))
            streams.append(dict(samples))
        # both clients had the same frames: the samples they both saw are the same samples
        common = set(streams[0]) & set(streams[1])
        assert len(common) > 50 and all(streams[0][k] == streams[1][k] for k in common)
        # meanwhile the stalled one kept losing its oldest frames, its queue bounded
        assert later is not None and later["queued"] <= 8, later
        assert later["dropped"] >= info["dropped"] + len(got_a) // 2, (info, later, len(got_a))
    finally:
        stalled.close()


def _negotiated(url: str, headers: dict) -> tuple[list[str], str]:
    """A client offering permessage-deflate (websockets' default): the extensions the console
    accepted, and the first frame's text (checked against its contract)."""
    async def one():
        async with websockets.connect(url, max_size=None, additional_headers=headers, compression="deflate") as ws:
            text = await asyncio.wait_for(ws.recv(), CEILING_S)
            decode_frame(text)
            return [e.name for e in ws.protocol.extensions], text
    return asyncio.run(one())


def test_frames_go_uncompressed_unless_the_console_is_told_to_compress(system, tmp_path):
    """Compression costs the console's CPU once per client and frame (docs/console.md, "The
    figures"): off by default, a client's offer declined; ``--ws-compression`` accepts it (a thin
    link), and the frames are the same contract."""
    url = system.url.replace("http", "ws") + "/ws/telemetry?name=plain"
    names, _ = _negotiated(url, system.admin().ws_headers())
    assert names == []
    with started_system(tmp_path / "compressed", scenario="tank", viser=False, record=False, controller=False,
                        extra_server_args=("--ws-compression",)) as s:
        names, _ = _negotiated(s.url.replace("http", "ws") + "/ws/telemetry?name=deflate", s.admin().ws_headers())
    assert names == ["permessage-deflate"]


def test_each_sample_joins_the_telemetry_and_truth_of_the_same_plant_sample(system):
    """Telemetry.sample = Truth.sample = State.step: the console pairs them (test_server_join.py
    shows the rule; here the real plant and controller fill the indices)."""
    system.armed_and_tracking(CEILING_S)
    got = [s for f in frames(system, n_samples(40)) for s in f["samples"]]
    ks = [s["sample"] for s in got]
    assert len(got) > 20 and all(b > a for a, b in zip(ks, ks[1:]))
    assert all(k % 10 == 0 for k in ks)  # the controller's --telemetry-every 10
    paired = [s for s in got if s["truth_sample"] == s["sample"]]
    # lockstep: the plant publishes Truth k before the controller even has State k; a Truth that
    # the bus delivers after its Telemetry (rare) is stood in for by the latest, and says so
    assert len(paired) >= 0.9 * len(got), [(s["sample"], s["truth_sample"]) for s in got]


def test_estop_latches_and_stops_the_thrusters(system):
    # from any state in which the law drives the thrusters (armed, or its breach behaviour)
    st = system.status()
    if st["controller_state"] not in ("armed", "breach-safe"):
        system.armed_and_tracking(CEILING_S)
    c = system.admin()
    r = c.command("POST", "/api/ops", {"op": "estop", "by": "test"}).json()
    # the pilot's sentence (server/words.py) and the controller's own verdict as its detail
    assert r["accepted"] is True and r["text"] == "E-stop latched: zero effort; find out why, then press Reset."
    assert "e-stop latched" in r["detail"] and r["detail"].endswith("-> estop"), r
    st = system.wait(lambda s: s["controller_state"] == "estop", CEILING_S)
    assert not st["armed"] and any(a["kind"] == "estop" for a in st["alarms"])
    # the thrusters spin down: watched until 1.5 s of simulated time have passed
    got = frames(system, lambda fs: sim_span(1.5)(fs) and bool(fs[-1]["samples"]))
    last = got[-1]
    assert max(abs(u) for u in last["u_thrust_N"]) < 0.5, last["u_thrust_N"]  # thrusters spun down
    assert all(not any(s["tau"]) for s in last["samples"])
    system.ensure_lease(c)
    r = c.command("POST", "/api/ops", {"op": "arm", "by": "test"}).json()
    assert r["accepted"] is False and "reset" in r["detail"]  # latched until reset
    assert r["text"] == "Arm refused: the e-stop is latched: find out why, press Reset, then try again.", r
    assert system.status()["controller_state"] == "estop"
    r = c.command("POST", "/api/ops", {"op": "reset", "by": "test"}).json()
    assert r["accepted"] is True
    system.wait(lambda s: s["controller_state"] == "disarmed", CEILING_S)


def test_the_web_client_and_its_vendored_library_are_served(system):
    page = system.get("/").text  # the page and its scripts are public (the login page is one)
    assert "uvms console" in page and "vendor/uPlot.iife.min.js" in page
    assert '<script type="module" src="js/main.js">' in page  # ES modules, no build step
    assert '<script type="module" src="js/login.js">' in system.get("/login.html").text
    modules = sorted(p.name for p in (ROOT / "web" / "js").glob("*.js"))
    assert len(modules) >= 10 and "main.js" in modules and "session.js" in modules
    for m in modules:  # fetched at once, not import by import
        if m != "login.js":
            assert f'<link rel="modulepreload" href="js/{m}">' in page, m
    for path in ["/console.css", "/vendor/uPlot.iife.min.js", "/vendor/uPlot.min.css"] + [f"/js/{m}" for m in modules]:
        r = system.get(path)
        assert r.status_code == 200 and len(r.content) > 300, path
        if path.endswith(".js"):  # a module script needs a JavaScript MIME type
            assert r.headers["content-type"].split(";")[0] in ("text/javascript", "application/javascript"), path
    ref = system.admin().get("/api/reference").json()
    assert ref["reference"]["path"]["type"] in ("sine", "line", "waypoints") and len(ref["points_m"]) == 240


def test_the_3d_view_is_served_through_the_console_http_and_websocket(system):
    import viser

    c = system.admin()
    page = c.get("/viser/")
    assert page.status_code == 200 and "<html" in page.text.lower() and len(page.content) > 100_000
    assert c.get("/viser", follow_redirects=True).status_code == 200  # redirected to /viser/
    proto = f"viser-v{viser.__version__}"

    async def talk():
        url = system.url.replace("http", "ws") + "/viser"
        async with websockets.connect(url, subprotocols=[proto], max_size=None,
                                      additional_headers=c.ws_headers()) as ws:
            assert ws.subprotocol == proto
            # its camera first, as viser's page sends it: viser counts a client from then, and the
            # console's scene updates only while one looks (server/scene.py)
            await ws.send(msgspec.msgpack.encode(VISER_CAMERA))
            got = [await asyncio.wait_for(ws.recv(), CEILING_S) for _ in range(3)]
        return got

    got = asyncio.run(talk())
    assert all(isinstance(m, bytes) and m for m in got)  # viser's binary scene messages
    assert c.command("POST", "/api/camera?preset=tool", {}).status_code == 200
    assert c.command("POST", "/api/camera?preset=selfie", {}).status_code == 422


@pytest.fixture
def own_system(tmp_path):
    """A system of the test's own: the recording test stops its plant, which ends the live run."""
    with started_system(tmp_path / "console", scenario="tank", viser=False, record=True, lease_s=60.0) as s:
        yield s


def test_the_live_run_is_recorded_with_the_offline_blueprint_and_the_operator_commands(own_system):
    """Stopping the plant ends the live run; its .rrd is listed, downloadable and holds the
    offline entities, the offline blueprint and the operator's commands as text events (the
    test's own: a parameter set, an e-stop, an arm refused while latched, a reset)."""
    import rerun as rr

    from uvms.recording.blueprint import RunDims, build_blueprint

    system = own_system
    c = system.admin()
    system.armed_and_tracking(CEILING_S)
    params = answered(c, "GET", "/api/params").json()["params"]
    r = answered(c, "POST", "/api/params", {"changes": {"controller.velocity_filter_hz":
                                                        params["controller.velocity_filter_hz"]}, "by": "test"})
    assert r.status_code == 200, r.text
    assert c.command("POST", "/api/ops", {"op": "estop", "by": "test"}).json()["accepted"] is True
    system.wait(lambda s: s["controller_state"] == "estop", CEILING_S, "e-stop latched")
    refused = c.command("POST", "/api/ops", {"op": "arm", "by": "test"}).json()
    assert refused["accepted"] is False and "press Reset" in refused["text"] and "reset" in refused["detail"]
    assert c.command("POST", "/api/ops", {"op": "reset", "by": "test"}).json()["accepted"] is True
    system.wait(lambda s: s["controller_state"] == "disarmed", CEILING_S, "reset")
    # the live run holds more than a second of simulated time (however long that took)
    deadline = time.monotonic() + CEILING_S
    while time.monotonic() < deadline:
        listing = c.get("/api/recordings").json()
        live = [r for r in listing["recordings"] if r["active"]]
        if live and live[0]["duration_s"] > 1.0 and live[0]["size_bytes"] > 10_000:
            break
        time.sleep(0.3)
    assert any("rerun" in x for x in listing["open_with"])
    assert len(live) == 1 and live[0]["size_bytes"] > 10_000 and live[0]["duration_s"] > 1.0, live
    system.stop_process("plant")
    deadline = time.monotonic() + CEILING_S
    while time.monotonic() < deadline:
        rec = c.get("/api/recordings").json()["recordings"][0]
        if not rec["active"]:
            break
        time.sleep(0.3)
    assert not rec["active"] and rec["samples"] > 100
    body = c.get(rec["url"]).content
    path = system.workdir / "downloaded.rrd"
    path.write_bytes(body)
    assert len(body) == rec["size_bytes"]
    reader = rr.chunk.RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    entities, texts, audit = set(), [], []
    for ch in reader.stream():
        entities.add(ch.entity_path)
        if ch.entity_path == "/events":
            texts += [x[0] for x in ch.to_record_batch().column("TextLog:text").to_pylist()]
        if ch.entity_path == "/audit":
            audit += [x[0] for x in ch.to_record_batch().column("TextLog:text").to_pylist()]
    expected = {"/force/f_N", "/force/f_d_N", "/force/envelope_lo", "/force/envelope_hi", "/force/f_min",
                "/force/f_max", "/errors/y/e", "/errors/o3/hi", "/velocity/8/e", "/effort/tau_8",
                "/thrusters/u_4", "/world/vehicle", "/world/tool", "/world/tool_desired",
                "/world/contact_force", "/world/desired_path", "/events", "/audit",
                # the robot and the panel from their URDFs (recording/robot.py), the arm moved by its joints
                "/world/robot/mount", "/world/robot/uvms_tank/visual_geometries/tool/tip",
                "/world/robot/joints/arm_joint_1", "/world/robot/joints/arm_joint_4", "/world/panel_model/mount"}
    assert not expected - entities, sorted(expected - entities)
    # the operator's name is the session's (a body's "by" is ignored)
    assert any("[operator] admin: op estop" in t for t in texts), texts[:20]
    assert any("[operator] admin: params set" in t for t in texts)
    assert any("[audit] controller: estop by admin" in t and ": accepted" in t for t in texts)
    # the audit log is mirrored into the recording: the e-stop and the refused arm while latched
    assert any(t.startswith("[accepted] admin (admin, 127.0.0.1): op estop") for t in audit), audit[:20]
    assert any(t.startswith("[refused] admin (admin, 127.0.0.1): op arm") and "reset" in t for t in audit)

    def views(p):
        r = rr.chunk.RrdReader(p)
        out = set()
        for c in r.stream(store=r.blueprints()[0]):
            b = c.to_record_batch()
            if "ViewBlueprint:class_identifier" in b.schema.names:
                out.add((b.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                         b.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
        return out

    ref = system.workdir / "offline-blueprint.rrd"
    dims = RunDims(0, 8, 4, 4, ("u", "v", "w", "r", "q1", "q2", "q3", "q4"))
    stream = rr.RecordingStream("uvms", make_default=False)
    stream.save(ref, default_blueprint=build_blueprint(dims))
    stream.disconnect()
    assert views(path) == views(ref)
