"""A real console system for the server and browser tests: the console server (``python -m
uvms.server``, real uvicorn), the controller and the plant as processes on a private loopback
rendezvous (free ports), every process stopped and reaped at the end.

The server starts with a users file of known users (:attr:`ConsoleSystem.USERS`) and its own
audit file; ``sys_.login(name)`` gives an :class:`httpx.Client` holding that user's session whose
``.command(...)`` adds the CSRF token, the client id, the sequence number and the time that every
state-changing request needs (docs/security.md)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import httpx

from uvms.bus.session import free_port
from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.auth import UserStore

UVMS = Path(sys.executable).with_name("uvms")
ENV = dict(os.environ, PYTHONUNBUFFERED="1")
ROOT = Path(__file__).resolve().parents[2]
#: Bounds on waiting, never timing assertions: a machine loaded with other work (a load of 20 on
#: 2 cores) slows every process down, the simulated time with it; the tests wait on simulated
#: time or on the event itself, and these ceilings only end a hang.
CEILING_S = 120.0
#: the controller's state-staleness limit here, s (its default 0.1 s: on a machine loaded with other
#: work the lockstep loop stalls for longer, the state goes stale and an arm, hold or approach is
#: refused "no fresh state"; the console tests look at the console, not at that rule, which
#: tests/controller and tests/integration keep at its default)
STALE_AFTER_S = 2.0
#: ... and on a process's start (Python, numba's cache, Zenoh: at a load of 30 on 2 cores a plant
#: was not on the bus after 120 s)
START_CEILING_S = 300.0
#: an HTTP request's own bound (a command may wait for the controller's answer)
HTTP_TIMEOUT_S = 60.0


class Client(httpx.Client):
    """One logged-in browser stand-in: the session cookie, its CSRF token, a client id and a
    sequence counter (``sys_.login(name)``)."""

    def __init__(self, base_url: str, *, origin: str, **kw):
        super().__init__(base_url=base_url, timeout=kw.pop("timeout", HTTP_TIMEOUT_S), **kw)
        self.origin = origin
        self.client_id = uuid.uuid4().hex[:16]
        self.seq = 0
        self.csrf = ""
        self.user = ""
        self.role = ""
        self.offset_ms = 0.0  # server clock - ours, from the login answer
        self._beat: threading.Thread | None = None
        self._beat_stop = threading.Event()

    def login(self, name: str, password: str) -> httpx.Response:
        r = self.post("/api/login", json={"username": name, "password": password},
                      headers={"Origin": self.origin})
        if r.status_code == 200:
            self._session(r.json())
        return r

    def _session(self, body: dict) -> None:
        self.csrf = body["csrf"]
        self.user, self.role = body["user"], body["role"]
        self.offset_ms = body["server_ms"] - time.time() * 1e3

    def server_ms(self) -> float:
        return time.time() * 1e3 + self.offset_ms

    def headers_for(self, seq: int | None = None, sent_ms: float | None = None,
                    client_id: str | None = None) -> dict:
        """The hygiene headers of one command (the next sequence number unless ``seq``)."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        return {"X-CSRF-Token": self.csrf, "X-Client-Id": client_id or self.client_id, "X-Seq": str(seq),
                "X-Sent-Ms": str(int(self.server_ms() if sent_ms is None else sent_ms)),
                "Origin": self.origin}

    def command(self, method: str, path: str, json=None, seq: int | None = None, sent_ms: float | None = None,
                client_id: str | None = None, **kw) -> httpx.Response:
        """A state-changing request with the CSRF, client id, sequence and time headers."""
        headers = {**self.headers_for(seq, sent_ms, client_id), **kw.pop("headers", {})}
        return self.request(method, path, json=json, headers=headers, **kw)

    def take_lease(self) -> dict:
        """Request the pilot lease (granted when free or already ours); its pilot block."""
        r = self.command("POST", "/api/lease/request")
        if r.status_code != 200 or not r.json().get("granted"):
            raise RuntimeError(f"{self.user}: lease not granted: {r.status_code} {r.text}")
        return r.json()["pilot"]

    def heartbeat(self) -> httpx.Response:
        return self.command("POST", "/api/lease/heartbeat")

    def keep_lease(self, period_s: float = 0.5) -> None:
        """Renew the lease in the background as the page does: a heartbeat message every
        ``period_s`` on a telemetry websocket of its own (until ``stop_heartbeats``)."""
        if self._beat is not None and self._beat.is_alive():
            return
        self._beat_stop.clear()
        url = str(self.base_url).replace("http", "ws", 1).rstrip("/") + "/ws/telemetry?name=heartbeat"
        msg = json.dumps({"type": "heartbeat", "client": self.client_id})

        async def beat() -> None:
            import websockets

            while not self._beat_stop.is_set():  # a dropped connection is made again, as a page does
                try:
                    async with websockets.connect(url, additional_headers=self.ws_headers(), max_size=None) as ws:
                        async def drain() -> None:
                            async for _ in ws:
                                pass

                        reader = asyncio.ensure_future(drain())
                        try:
                            while not self._beat_stop.is_set():
                                await ws.send(msg)
                                await asyncio.sleep(period_s)
                        finally:
                            reader.cancel()
                except (OSError, websockets.exceptions.WebSocketException):
                    await asyncio.sleep(0.2)

        self._beat = threading.Thread(target=lambda: asyncio.run(beat()), daemon=True, name="heartbeat")
        self._beat.start()

    def stop_heartbeats(self) -> None:
        self._beat_stop.set()
        if self._beat is not None:
            self._beat.join(timeout=5.0)
            self._beat = None

    def close(self) -> None:
        self.stop_heartbeats()
        super().close()

    def ws_headers(self, origin: str | None = None) -> dict:
        """Handshake headers of a websocket of this session (its cookie, the server's Origin)."""
        return {"Origin": origin or self.origin, "Cookie": f"uvms_session={self.cookies.get('uvms_session', '')}"}


class ConsoleSystem:
    """``with ConsoleSystem(tmp) as sys_: sys_.url, sys_.login("op").command(...)``."""

    #: the known users written before the server starts: name -> (role, password)
    USERS = {"admin": ("admin", "admin-pass-123"), "op": ("operator", "op-pass-12345"),
             "op2": ("operator", "op2-pass-12345"), "viewer": ("viewer", "viewer-pass-123")}

    def __init__(self, workdir: Path, scenario: str = "tank", duration_s: float = 900.0,
                 viser: bool = True, record: bool = True, arm: bool = True, plant: bool = True,
                 extra_server_args: tuple[str, ...] = (), command_timeout_periods: float = 30.0,
                 lockstep: bool = True, users: dict[str, tuple[str, str]] | None = None,
                 lease_s: float = 3.0, controller: bool = True, takeover_s: float = 15.0,
                 max_speed: float | None = None):
        self.workdir = Path(workdir)
        self.users = dict(self.USERS if users is None else users)
        self.lease_s = lease_s
        self.takeover_s = takeover_s
        self.users_file = self.workdir / "users.toml"
        self.audit_file = self.workdir / "audit.jsonl"
        self._admin: Client | None = None
        self._clients: list[Client] = []
        self.scenario = scenario
        self.duration_s = duration_s
        self.viser = viser
        self.record = record
        self.arm = arm
        self.with_plant = plant and controller
        self.with_controller = controller
        self.extra = extra_server_args
        # the plant's watchdog, in control periods: the default 3 ms trips on a loaded 2-core
        # machine (a browser, the server, the plant and the controller share it), and every trip
        # zeroes the thrust; the tests watch the console, not the watchdog (tests/integration does)
        self.command_timeout = command_timeout_periods
        # lockstep by default: the plant steps when the command for its sample is in hand, so a
        # starved CPU slows the run down instead of degrading the control (the machine is shared)
        self.lockstep = lockstep
        # lockstep at most this many simulated s per s (uvms sim --max-speed): the browser tests'
        # pages and server get the CPU that a free-running loop would take (None: no cap)
        self.max_speed = max_speed
        self.bus_port = free_port()
        self.http_port = free_port()
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.recordings = self.workdir / "recordings"
        self.logs: dict[str, Path] = {}

    # -- processes -------------------------------------------------------------------------------

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = self.workdir / f"{name}.log"
        self.logs[name] = log
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(log, "w"), text=True, env=ENV,
                             cwd=self.workdir)
        self.procs[name] = p
        return p

    def _bus(self) -> list[str]:
        ep = f"tcp/127.0.0.1:{self.bus_port}"
        return ["--connect", ep, "--listen", "tcp/127.0.0.1:0"]

    def start(self) -> "ConsoleSystem":
        self.workdir.mkdir(parents=True, exist_ok=True)
        desc = self.workdir / "description.json"
        desc.write_text(json.dumps(console_description(load_scenario(self.scenario))))
        if self.users and not self.users_file.exists():
            store = UserStore(self.users_file)
            for name, (role, password) in self.users.items():
                store.add(name, role, password)
        self.start_server()
        if not self.with_controller:
            return self
        self.start_controller()
        if self.with_plant:
            self.start_plant()
        return self

    def restart_server(self, sig=signal.SIGKILL) -> None:
        """The console process killed (``sig``) and started again on the same port, bus, users,
        audit and recordings; the robot runs on. Sessions die with the process: log in again."""
        self.stop_process("server", sig)
        self.procs.pop("server", None)  # gone on purpose
        for c in self._clients:
            c.close()
        self._clients.clear()
        self._admin = None
        self.start_server()

    def start_server(self) -> None:
        desc = self.workdir / "description.json"
        ep = f"tcp/127.0.0.1:{self.bus_port}"
        cmd = [sys.executable, "-m", "uvms.server", "--description", str(desc), "--port", str(self.http_port),
               "--recordings", str(self.recordings), "--listen", ep, "--connect", ep,
               "--users", str(self.users_file), "--audit", str(self.audit_file), "--lease-s", repr(self.lease_s),
               "--takeover-s", repr(self.takeover_s),
               # the shipped --nice 10 yields the CPU to the control loop; on a test machine
               # saturated by the suite and a browser it starves the console for seconds, and the
               # tests watch the console's behaviour, not its priority
               "--nice", "0", *self.extra]
        if not self.viser:
            cmd.append("--no-3d")
        if not self.record:
            cmd.append("--no-record")
        server = self._spawn("server", cmd)
        deadline = time.monotonic() + START_CEILING_S
        line = ""
        self.first_lines: list[str] = []
        while time.monotonic() < deadline and "uvms console: http://" not in line:
            if line:
                self.first_lines.append(line)
            line = _readline(server, max(0.1, deadline - time.monotonic()))
            if not line and server.poll() is not None:
                break
        self.first_lines.append(line)
        if "uvms console: http://" not in line:
            self.stop()
            raise RuntimeError(f"console did not start: {line!r} {self.logs['server'].read_text()}")

    def start_controller(self) -> None:
        common = ["--scenario", self.scenario, "--duration", str(self.duration_s)]
        # normal priority: at SCHED_FIFO (its default) the lockstep loop would take the CPU from
        # the browser's software WebGL, and the tests here watch the page, not the loop's deadlines
        self._spawn("controller", [str(UVMS), "controller", *common, *(["--arm"] if self.arm else []),
                                   "--rt-priority", "off", "--stale-after", repr(STALE_AFTER_S), *self._bus()])
        self.wait(lambda s: s["links"]["controller_alive"], START_CEILING_S, "controller alive")

    def restart_robot(self) -> None:
        """A fresh run of the robot (the console stays up, its sessions and lease too): the plant
        and the controller stopped and started again from the scenario's initial state. For tests
        of the console that need a nominal robot after an earlier test left it breached and
        drifted (the disarmed vehicle has no station keeping: issue 14 item 7)."""
        for name in ("plant", "controller"):
            self.stop_process(name)
            self.procs.pop(name, None)  # gone on purpose: wait() must not take it for a crash
        self.wait(lambda s: not s["links"]["controller_alive"] and not s["links"]["plant_alive"],
                  START_CEILING_S, "the old robot gone")
        self.start_controller()
        if self.with_plant:
            self.start_plant()

    def start_plant(self) -> None:
        self._spawn("plant", [str(UVMS), "sim", "--scenario", self.scenario, "--duration",
                              str(self.duration_s), "--command-timeout", str(self.command_timeout),
                              *(["--lockstep"] if self.lockstep else []),
                              *(["--max-speed", repr(self.max_speed)] if self.lockstep and self.max_speed else []),
                              *self._bus()])
        self.wait(lambda s: s["links"]["plant_alive"] and s["links"]["telemetry_fresh"], START_CEILING_S,
                  "plant alive and telemetry flowing")

    def stop_process(self, name: str, sig=signal.SIGINT) -> None:
        p = self.procs.get(name)
        if p is None:
            return
        if p.poll() is None:
            p.send_signal(sig)
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        if p.stdout and p.pid not in _LINES:  # else its reader thread reads it to the end
            p.stdout.close()

    def stop(self) -> None:
        for c in self._clients:
            c.close()
        self._clients.clear()
        self._admin = None
        for name in ("plant", "controller", "server"):
            self.stop_process(name)

    def pids(self) -> list[int]:
        return [p.pid for p in self.procs.values()]

    def __enter__(self) -> "ConsoleSystem":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- HTTP ------------------------------------------------------------------------------------

    def get(self, path: str, **kw) -> httpx.Response:
        return httpx.get(self.url + path, timeout=kw.pop("timeout", HTTP_TIMEOUT_S), **kw)

    def post(self, path: str, body: dict, **kw) -> httpx.Response:
        return httpx.post(self.url + path, json=body, timeout=kw.pop("timeout", HTTP_TIMEOUT_S), **kw)

    def client(self) -> Client:
        """A client with no session yet (``.login(name, password)`` gives it one)."""
        c = Client(self.url, origin=self.url)
        self._clients.append(c)
        return c

    def login(self, name: str, password: str | None = None) -> Client:
        """A client logged in as ``name`` (password from the users table unless given)."""
        c = self.client()
        r = c.login(name, password if password is not None else self.users[name][1])
        if r.status_code != 200:
            raise RuntimeError(f"login of {name} failed: {r.status_code} {r.text}")
        return c

    def admin(self) -> Client:
        """The helper's own admin session (status polling, arming for the tests)."""
        if self._admin is None:
            name = next(n for n, (role, _) in self.users.items() if role == "admin")
            self._admin = self.login(name)
        return self._admin

    def audit(self) -> list[dict]:
        """The audit file's entries, oldest first."""
        if not self.audit_file.exists():
            return []
        return [json.loads(ln) for ln in self.audit_file.read_text().splitlines() if ln.strip()]

    def status(self) -> dict:
        return self.admin().get("/api/status").json()

    def wait(self, pred, timeout_s: float = CEILING_S, what: str = "condition") -> dict:
        deadline = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < deadline:
            try:
                last = self.status()
                if pred(last):
                    return last
            except (httpx.HTTPError, KeyError, TypeError):
                pass
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited ({p.returncode}) while waiting for {what}: "
                                       f"{self.logs[name].read_text()[-3000:]}")
            time.sleep(0.1)
        raise TimeoutError(f"{what} not reached in {timeout_s} s; last status {last}")

    def armed_and_tracking(self, timeout_s: float = CEILING_S, client: Client | None = None) -> dict:
        """Reset and arm until the controller tracks (a latched breach needs a reset first), as
        ``client`` (default: the helper's admin, taking the lease, by force when held)."""
        c = client or self.admin()
        self.ensure_lease(c)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.status()
            if st["controller_state"] == "armed" and not st["breach"]:
                return st
            if st["controller_state"] == "approach":  # an arm without contact approaches first:
                time.sleep(0.5)  # a reset now would start it over
                continue
            self.ensure_lease(c)
            c.command("POST", "/api/ops", {"op": "reset", "by": "test"})
            c.command("POST", "/api/ops", {"op": "arm", "by": "test"})
            time.sleep(0.5)
        raise TimeoutError(f"controller not armed: {self.status()}")


    def ensure_lease(self, c: Client) -> None:
        """``c`` holds the pilot lease and keeps it by heartbeats (an admin forces it when
        another holds it)."""
        r = c.command("POST", "/api/lease/request")
        if r.status_code == 202 and c.role == "admin":
            r = c.command("POST", "/api/lease/force")
        if r.status_code != 200:
            raise RuntimeError(f"{c.user}: no lease: {r.status_code} {r.text}")
        c.keep_lease()


_LINES: dict[int, "queue.Queue[str]"] = {}


def _readline(p: subprocess.Popen, timeout_s: float) -> str:
    """The next stdout line of ``p`` within ``timeout_s`` ("" at the end or on timeout). A thread
    reads the pipe into a queue: selecting on a buffered pipe misses lines already buffered
    (two lines written at once), and a drained pipe never blocks the process."""
    q = _LINES.get(p.pid)
    if q is None:
        q = _LINES[p.pid] = queue.Queue()

        def pump() -> None:
            for line in p.stdout:
                q.put(line)
            q.put("")

        threading.Thread(target=pump, daemon=True, name=f"stdout-{p.pid}").start()
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        return ""


def pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@contextlib.contextmanager
def started_system(workdir: Path, **kw):
    """A started :class:`ConsoleSystem` (``kw`` as its constructor's); on exit it is stopped and
    none of its processes may be left alive (a test module's fixture yields it). A start that
    fails half-way stops what it had started."""
    s = ConsoleSystem(workdir, **kw)
    try:
        s.start()
        yield s
    finally:
        pids = s.pids()
        s.stop()
        time.sleep(0.2)
        assert not [p for p in pids if pid_alive(p)], "a process survived the system"


#: the viewer's camera, as viser's page sends it first (viser/_messages.py ViewerCameraMessage):
#: viser counts a client from then, and the console's scene updates only while one looks
VISER_CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [-1.0, 0.0, 0.0],
                "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
                "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, -1.0]}
