"""``uvms soak``: the whole system for N minutes in real time, watched for growth (issue 15 item 2).

One console (``python -m uvms.server``: uvicorn, viser, the live recorder, its shipped flags), one
controller (started disarmed, as ``uvms up`` does) and one real-time plant on a private loopback
bus, and for the whole run:

- ``clients`` websocket telemetry clients in their own process (``uvms.benchmarks.console``'s
  swarm, logged in as a viewer), each counting the frames it receives;
- two operators (``op1``, ``op2``) as a page is: an HTTP session (cookie, CSRF token, client id,
  sequence numbers, send times) and a telemetry websocket that carries the page's heartbeat every
  0.5 s. ``op1`` takes control and arms; then every ``action_every_s`` one operator action, in
  turn: a new trajectory from the tool inside the panel (waypoints, a circle, waypoints back; each
  previewed, then sent, and sent again up to twice a second later when the controller refuses it),
  a parameter change within the robot's bounds
  (``controller.velocity_filter_hz``, changed, and put back at the next turn), a takeover (``op2``
  asks, ``op1`` hands over, ``op2`` flies a few seconds and hands back).

With ``breach_every_s``, every so often the turn is instead a **provoked breach and its recovery**,
as an instructor and a pilot do it: ``op1`` injects a live fault the law cannot hold
(:data:`BREACH_FAULT`: a thruster stuck at its limit for 1 s, docs/faults.md's "retract" row), the
controller latches its breach and retracts; once the fault is over and the retract has had
:data:`RETRACT_WAIT_S` of plant time, ``op1`` resets and arms, and the controller approaches (if
the tool is not in contact) and tracks again. Each is one ``recovery`` action with its plant
times (breach after the fault, armed again after the breach); the breaches it provoked are
counted apart from the others.

Every ``sample_every_s``: the RSS (``VmRSS``) and the open file descriptors of every process
(console, controller, plant, clients, and this one, the operators'), the console's status (the
controller's state, a latched breach, the frames sent and dropped per client, the alarm
counters), its new events (breaches, alarms) and the recording's size. The result (a dict; the
CLI prints JSON): per process RSS start/end/max and a least-squares slope over the second half
(the first half is warm-up), fds start/end/max, the plant's samples, deadline misses and safe
samples (its summary line), the breaches, the operator actions done and refused, frames per
client and dropped, the recording's size and MB per hour, the alarms raised; and the samples
themselves (``series``).

Benchmarks measure; the test (tests/uvms/test_soak.py) asserts no breach and no growth beyond a
bound, never a rate. The plant and the controller take their default scheduling (SCHED_FIFO when
allowed, bus/sched.py).
"""

from __future__ import annotations

import asyncio
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

from uvms.nodes import supervised_child

from .console import _CONTROLLER, _background, _wait, parse_plant_summary, system_ports

__all__ = ["soak", "least_squares_slope", "process_sample"]

#: the operators' heartbeat period, s (the page's, web/js/lease.js)
HEARTBEAT_S = 0.5
#: the parameter the operators change and put back (within its range: server.description.PARAMS)
PARAM_KEY = "controller.velocity_filter_hz"
#: the bound on any single wait for the system (a process's start on a loaded machine)
START_CEILING_S = 300.0
#: the provoked breach's fault (``breach_every_s``): a thruster stuck at +20 N (its limit) for 1 s.
#: Offline in the tank scenario the law breaches 0.11-0.13 s after it starts, stuck lateral,
#: h_aft_stbd or vertical alike (sway, surge or heave rate). The thruster is "lateral" when the
#: robot has one, else its first (the plant's own fault form lists them).
BREACH_FAULT = {"kind": "thruster-stuck", "thruster": "lateral", "command_N": 20.0, "duration_s": 1.0}
#: plant time, s, from the provoked breach until the pilot resets and arms: the fault is over and
#: the retract (controller.breach_action) has backed the tool off to light contact
RETRACT_WAIT_S = 5.0
#: plant time, s, after a provoked fault's start in which a breach is the provoked one
PROVOKED_WINDOW_S = 3.0
#: how long the clients stay after the soak's last sample, s
CLIENTS_MARGIN_S = 15.0


# -- measuring processes ---------------------------------------------------------------------------


def process_sample(pid: int) -> dict | None:
    """``{"rss_MiB", "fds", "cpu_s"}`` of process ``pid`` from /proc (None when it is gone);
    ``cpu_s``: its user and system CPU time so far."""
    try:
        with open(f"/proc/{pid}/status") as f:
            rss_kB = next(int(ln.split()[1]) for ln in f if ln.startswith("VmRSS:"))
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        cpu_s = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    except (OSError, StopIteration, ValueError, IndexError):
        return None
    return {"rss_MiB": round(rss_kB / 1024.0, 2), "fds": fds, "cpu_s": round(cpu_s, 2)}


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def least_squares_slope(t_s: list[float], y: list[float]) -> float | None:
    """The least-squares slope dy/dt of the points (per second); None with fewer than 3."""
    n = len(t_s)
    if n < 3:
        return None
    mt, my = sum(t_s) / n, sum(y) / n
    stt = sum((t - mt) ** 2 for t in t_s)
    if stt <= 0:
        return None
    return sum((t - mt) * (v - my) for t, v in zip(t_s, y)) / stt


def _series_figures(t_s: list[float], values: list[float | None], per_h: bool = True) -> dict:
    """start, end, max of a series and its slope per hour over the second half."""
    pts = [(t, v) for t, v in zip(t_s, values) if v is not None]
    if not pts:
        return {}
    half = pts[-1][0] / 2.0
    late = [(t, v) for t, v in pts if t >= half]
    slope = least_squares_slope([t for t, _ in late], [v for _, v in late])
    return {"start": pts[0][1], "end": pts[-1][1], "max": max(v for _, v in pts),
            "slope_per_h" if per_h else "slope": None if slope is None else round(slope * 3600.0, 3)}


# -- an operator, as a page is --------------------------------------------------------------------


class _Operator:
    """One logged-in operator: an HTTP session whose ``command`` carries the hygiene headers
    (docs/security.md), and (``page``) a telemetry websocket carrying the heartbeat."""

    def __init__(self, base_url: str, name: str, password: str, timeout_s: float = 60.0):
        import httpx

        self.name = name
        self.base = base_url
        self.http = httpx.Client(base_url=base_url, timeout=timeout_s)
        self.client_id = f"{name}-{uuid.uuid4().hex[:12]}"
        self.seq = 0
        r = self.http.post("/api/login", json={"username": name, "password": password},
                           headers={"Origin": base_url})
        if r.status_code != 200:
            raise RuntimeError(f"soak: login of {name} refused: {r.status_code} {r.text}")
        body = r.json()
        self.csrf = body["csrf"]
        self.offset_ms = body["server_ms"] - time.time() * 1e3
        self._lock = threading.Lock()  # one command at a time: the sequence numbers stay in order

    def command(self, method: str, path: str, body: dict | None = None):
        with self._lock:
            self.seq += 1
            headers = {"X-CSRF-Token": self.csrf, "X-Client-Id": self.client_id, "X-Seq": str(self.seq),
                       "X-Sent-Ms": str(int(time.time() * 1e3 + self.offset_ms)), "Origin": self.base}
            return self.http.request(method, path, json=body, headers=headers)

    def ws_headers(self) -> dict:
        return {"Origin": self.base, "Cookie": f"uvms_session={self.http.cookies.get('uvms_session', '')}"}

    def close(self) -> None:
        self.http.close()


class _Pages(threading.Thread):
    """The operators' pages: per operator a telemetry websocket that sends the heartbeat every
    HEARTBEAT_S (the server ignores one from a client that does not hold the lease) and counts
    the frames it receives, those with a sample of the armed law's breach (state breach-safe),
    and reconnections."""

    def __init__(self, ws_url: str, operators: list[_Operator]):
        super().__init__(name="soak-pages", daemon=True)
        self.url = ws_url
        self.ops = operators
        self.stats = {op.name: {"frames": 0, "frames_breach_safe": 0, "reconnects": 0} for op in operators}
        self.last_frame: str | None = None  # op1's latest frame (its tool position)
        self._stop_ev = threading.Event()

    def stop(self) -> None:
        self._stop_ev.set()
        self.join(timeout=10.0)

    def run(self) -> None:
        asyncio.run(self._all())

    async def _all(self) -> None:
        await asyncio.gather(*(self._page(op, i == 0) for i, op in enumerate(self.ops)))

    async def _page(self, op: _Operator, keep_last: bool) -> None:
        import websockets

        st = self.stats[op.name]
        beat = json.dumps({"type": "heartbeat", "client": op.client_id})
        first = True
        while not self._stop_ev.is_set():
            if not first:
                st["reconnects"] += 1
            first = False
            try:
                async with websockets.connect(f"{self.url}?name=page-{op.name}", max_size=None,
                                              additional_headers=op.ws_headers()) as ws:
                    async def beats() -> None:
                        while not self._stop_ev.is_set():
                            await ws.send(beat)
                            await asyncio.sleep(HEARTBEAT_S)

                    sender = asyncio.ensure_future(beats())
                    try:
                        while not self._stop_ev.is_set():
                            try:
                                msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
                            except asyncio.TimeoutError:
                                continue
                            st["frames"] += 1
                            if '"controller_state":"breach-safe"' in msg:  # the armed law's breach
                                st["frames_breach_safe"] += 1
                            if keep_last and '"p_world_tool_m":[' in msg:
                                self.last_frame = msg
                    finally:
                        sender.cancel()
            except (OSError, websockets.exceptions.WebSocketException):
                await asyncio.sleep(0.5)


class _Flight(threading.Thread):
    """op1 takes control and arms, then one action every ``every_s`` (module docstring), each
    recorded with its outcome in :attr:`actions`; a robot found not armed (a breach, a lost
    lease) is recorded in :attr:`incidents` and armed again."""

    KINDS = ("trajectory", "params", "takeover")

    def __init__(self, op1: _Operator, op2: _Operator, pages: _Pages, every_s: float, hold_s: float = 3.0,
                 ceiling_s: float = 120.0, breach_every_s: float | None = None):
        super().__init__(name="soak-flight", daemon=True)
        self.op1, self.op2, self.pages = op1, op2, pages
        self.every_s, self.hold_s, self.ceiling_s = every_s, hold_s, ceiling_s
        self.breach_every_s = breach_every_s
        self._next_breach_s = breach_every_s  # soak time of the next provoked breach
        #: plant-time windows [fault start, fault start + PROVOKED_WINDOW_S] of the provoked faults
        self.provoked: list[tuple[float, float]] = []
        self.actions: list[dict] = []
        self.incidents: list[dict] = []
        self.armed_at_s: float | None = None  # soak time of the first arm
        self.armed_at_plant_s: float | None = None  # ... and the plant's time then
        self.error: str | None = None
        self.retries_503 = 0
        self._stop_ev = threading.Event()
        self._t0 = time.monotonic()
        self._param0: float | None = None
        self._turn = {k: 0 for k in self.KINDS}

    def start_at(self, t0: float) -> None:
        self._t0 = t0
        self.start()

    def stop(self) -> None:
        self._stop_ev.set()
        self.join(timeout=self.ceiling_s)

    def _now(self) -> float:
        return round(time.monotonic() - self._t0, 3)

    def _status(self) -> dict:
        return self.op1.http.get("/api/status").json()

    def _answered(self, op: _Operator, method: str, path: str, body: dict | None = None):
        """A command the controller answers: sent again while the console says 503 (no controller
        answer within its own wait, a busy machine), up to ``ceiling_s``; the retries counted."""
        deadline = time.monotonic() + self.ceiling_s
        while True:
            r = op.command(method, path, body) if method != "GET" else op.http.get(path)
            if r.status_code != 503 or time.monotonic() > deadline or self._stop_ev.is_set():
                return r
            self.retries_503 += 1
            time.sleep(0.5)

    def _record(self, kind: str, what: str, accepted: bool, text: str, **extra) -> None:
        try:
            t_plant_s = self._status().get("t_s")
        except Exception:  # the outcome is recorded all the same
            t_plant_s = None
        self.actions.append({"t_s": self._now(), "t_plant_s": t_plant_s, "kind": kind, "what": what,
                             "accepted": bool(accepted), "text": text[:300], **extra})

    # -- arming ---------------------------------------------------------------------------------

    def _hold_lease(self) -> bool:
        r = self.op1.command("POST", "/api/lease/request")
        return r.status_code == 200 and bool(r.json().get("granted"))

    def _arm(self) -> None:
        """op1 holds the lease and the controller is armed and tracking, as a pilot does it: reset
        (a breach the disarmed law latched), arm, and wait while an arm without contact
        approaches the panel (a reset then would start it over)."""
        deadline = time.monotonic() + self.ceiling_s
        while time.monotonic() < deadline and not self._stop_ev.is_set():
            st = self._status()
            if (st.get("pilot") or {}).get("client") != self.op1.client_id and not self._hold_lease():
                self._stop_ev.wait(0.5)
                continue
            state = st.get("controller_state")
            if state == "armed" and not st.get("breach"):
                return
            if state == "approach" or not st.get("links", {}).get("state_fresh"):
                self._stop_ev.wait(0.2)
                continue
            self.op1.command("POST", "/api/ops", {"op": "reset", "by": "soak"})
            self.op1.command("POST", "/api/ops", {"op": "arm", "by": "soak"})
            self._stop_ev.wait(0.5)
        if not self._stop_ev.is_set():
            raise TimeoutError(f"soak: the controller was not armed within {self.ceiling_s:g} s "
                               f"(last status: {self._status().get('controller_state')})")

    # -- the actions ----------------------------------------------------------------------------

    def _trajectory(self) -> None:
        n = self._turn["trajectory"]
        d = self.op1.http.get("/api/description").json()
        (cy, cz), (sy, sz) = d["panel"]["center_yz_m"], d["panel"]["size_m"]
        frame = json.loads(self.pages.last_frame) if self.pages.last_frame else None
        z = float(frame["p_world_tool_m"][2]) if frame else cz
        z = min(max(z, cz - sz / 2 + 0.05), cz + sz / 2 - 0.05)  # inside the panel
        if n % 3 == 1:
            what, path = "circle r 0.02 m from the tool", {"type": "circle", "radius_m": 0.02, "period_s": 20.0,
                                                          "phase_rad": 0.0, "ramp_s": 2.0}
        else:
            y = cy + (0.03 if n % 3 == 0 else -0.03)
            what, path = (f"waypoints from the tool to y = {y:+.3f} m",
                          {"type": "waypoints", "points_m": [[y, round(z, 4)]], "speed_mps": 0.02})
        body = {"path": path, "from_tool": True, "by": "soak"}
        pre = self.op1.command("POST", "/api/reference/preview", body)
        if pre.status_code != 200 or not pre.json().get("feasible"):
            self._record("trajectory", what, False, f"preview {pre.status_code}: {pre.text}")
            return
        for attempt in range(1, 4):
            # the controller refuses a reference whose envelope the current error would leave (a
            # force error at its bound for a moment): a pilot tries again a second later
            r = self.op1.command("POST", "/api/reference", body)
            ok = r.status_code == 200 and r.json().get("accepted") is True
            if ok or r.status_code != 422 or self._stop_ev.wait(1.0):
                break
        self._record("trajectory", what, ok, r.json().get("text", "") if ok else f"{r.status_code}: {r.text}",
                     attempts=attempt)

    def _params(self) -> None:
        n = self._turn["params"]
        if self._param0 is None:
            r = self._answered(self.op1, "GET", "/api/params")
            if r.status_code != 200:
                self._record("params", f"read {PARAM_KEY}", False, f"{r.status_code}: {r.text}")
                return
            self._param0 = float(r.json()["params"][PARAM_KEY])
        value = self._param0 * 0.75 if n % 2 == 0 else self._param0
        what = f"{PARAM_KEY} = {value:g}" + (" (put back)" if n % 2 else "")
        r = self._answered(self.op1, "POST", "/api/params", {"changes": {PARAM_KEY: value}, "by": "soak"})
        ok = r.status_code == 200 and r.json().get("accepted") is True and r.json()["params"][PARAM_KEY] == value
        self._record("params", what, ok, "accepted" if ok else f"{r.status_code}: {r.text}")

    def _handover(self, holder: _Operator, asker: _Operator) -> tuple[bool, str]:
        r = asker.command("POST", "/api/lease/request")
        if r.status_code != 202:
            return False, f"{asker.name} asked: {r.status_code} {r.text}"
        a = holder.command("POST", "/api/lease/answer", {"accept": True})
        if a.status_code != 200 or not a.json().get("accepted"):
            return False, f"{holder.name} answered: {a.status_code} {a.text}"
        pilot = (a.json().get("pilot") or {}).get("client")
        if pilot != asker.client_id:
            return False, f"the lease went to {pilot!r}, not {asker.name}"
        return True, a.json().get("text", "")

    def _takeover(self) -> None:
        ok, text = self._handover(self.op1, self.op2)
        if not ok:
            self._record("takeover", "op1 -> op2", False, text)
            return
        self._stop_ev.wait(self.hold_s)  # op2 flies; its page's heartbeats keep the lease
        st = self._status()
        state = st.get("controller_state")
        ok2, text2 = self._handover(self.op2, self.op1)
        self._record("takeover", "op1 -> op2 -> op1", ok2 and state == "armed",
                     f"{text}; while op2 held it the controller was {state}; {text2}")

    def _wait_status(self, ok, ceiling_s: float) -> dict | None:
        """The first status for which ``ok(status)`` holds, polled every 0.1 s, or None after
        ``ceiling_s`` (or at the soak's stop)."""
        deadline = time.monotonic() + ceiling_s
        while time.monotonic() < deadline and not self._stop_ev.is_set():
            st = self._status()
            if ok(st):
                return st
            self._stop_ev.wait(0.1)
        return None

    def _recovery(self) -> None:
        """A provoked breach and its recovery (module docstring): inject :data:`BREACH_FAULT`, wait
        for the breach, wait :data:`RETRACT_WAIT_S` of plant time, reset and arm (``_arm``), and
        record the plant times."""
        form = self.op1.http.get("/api/faults").json().get("form", {})
        names = next((f.get("choices", []) for f in form.get("thruster-stuck", {}).get("fields", [])
                      if f["name"] == "thruster"), [])
        fault = dict(BREACH_FAULT)
        if names and fault["thruster"] not in names:
            fault["thruster"] = names[0]
        what = f"{fault['thruster']} stuck at {fault['command_N']:g} N for {fault['duration_s']:g} s, then reset and arm"
        r = self._answered(self.op1, "POST", "/api/faults/inject", {"fault": fault})
        if r.status_code != 200 or not r.json().get("accepted"):
            self._record("recovery", what, False, f"inject {r.status_code}: {r.text}")
            return
        t_fault = float(r.json()["t_plant_s"])
        self.provoked.append((t_fault, t_fault + PROVOKED_WINDOW_S))
        st = self._wait_status(lambda s: s.get("breach") or s.get("controller_state") == "breach-safe",
                               self.ceiling_s)
        if st is None and self._stop_ev.is_set():  # the soak ended first: not an outcome
            return
        if st is None:
            self._record("recovery", what, False, "no breach came: the law held the fault (or the status "
                         f"did not say it within {self.ceiling_s:g} s)", t_fault_s=t_fault)
            return
        t_breach, state = float(st.get("t_s") or t_fault), st.get("controller_state")
        # the pilot waits for the fault to end and the retract to back the tool off
        self._wait_status(lambda s: (s.get("t_s") or 0.0) >= t_breach + RETRACT_WAIT_S, self.ceiling_s)
        try:
            self._arm()
            if self._stop_ev.is_set():
                return
        except TimeoutError as e:
            self._record("recovery", what, False, str(e), t_fault_s=t_fault, t_breach_s=t_breach)
            return
        st = self._status()
        t_armed = float(st.get("t_s") or 0.0)
        self._record("recovery", what, True,
                     f"breach seen {t_breach - t_fault:.2f} s after the fault (the controller {state}); "
                     f"armed and tracking again {t_armed - t_breach:.1f} s after the breach",
                     t_fault_s=t_fault, t_breach_s=t_breach, t_armed_s=t_armed)

    # -- the flight -----------------------------------------------------------------------------

    def run(self) -> None:
        try:
            self._fly()
        except Exception as e:  # reported in the result: the soak goes on measuring
            self.error = f"{type(e).__name__}: {e}"

    def _fly(self) -> None:
        self._arm()
        self.armed_at_s = self._now()
        self.armed_at_plant_s = self._status().get("t_s")
        k = 0
        while not self._stop_ev.wait(self.every_s):
            st = self._status()
            if st.get("controller_state") != "armed" or (st.get("pilot") or {}).get("client") != self.op1.client_id:
                self.incidents.append({"t_s": self._now(), "controller_state": st.get("controller_state"),
                                       "breach": st.get("breach"), "pilot": (st.get("pilot") or {}).get("user")})
                try:
                    self._arm()
                except TimeoutError as e:  # recorded; tried again at the next turn, the soak goes on
                    self.incidents.append({"t_s": self._now(), "error": str(e)})
                    continue
            if self._next_breach_s is not None and self._now() >= self._next_breach_s:
                self._recovery()
                self._next_breach_s = self._now() + self.breach_every_s
                continue
            kind = self.KINDS[k % len(self.KINDS)]
            getattr(self, f"_{kind}")()
            self._turn[kind] += 1
            k += 1


# -- the soak ------------------------------------------------------------------------------------


def _start_line(path: Path, proc: subprocess.Popen, marker: str, timeout_s: float) -> str:
    """The first line of the file ``path`` (a process's stdout) that holds ``marker``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for ln in path.read_text().splitlines():
            if marker in ln:
                return ln
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    raise RuntimeError(f"soak: the console did not start within {timeout_s:g} s: {path.read_text()[-2000:]!r}")


def _tail(path: Path, n: int = 2000) -> str:
    try:
        return path.read_text()[-n:]
    except OSError:
        return ""


def soak(description: dict | str, scenario: str = "tank", minutes: float = 60.0, clients: int = 3,
         action_every_s: float = 20.0, sample_every_s: float = 5.0, realtime: bool = True, lockstep: bool = False,
         idle_clients: bool = False, console_args: tuple[str, ...] = (), controller_args: tuple[str, ...] = (),
         keep_dir: Path | None = None, breach_every_s: float | None = None) -> dict:
    """Run the soak (module docstring) and return its figures. ``description``: the robot
    description (``uvms.nodes.console_description(scenario)``); ``scenario``: the name the
    controller and the plant load; ``minutes``: how long the plant runs (from its start);
    ``realtime``: SCHED_FIFO for the plant and the controller when allowed, else ``--rt-priority
    off``; ``lockstep``: the plant steps when its command is in hand, at most at real-time speed
    (``--lockstep --max-speed 1``: a loaded machine slows it down instead of degrading the
    control); ``idle_clients``: the clients' process runs only when the CPU is otherwise idle (as in
    ``uvms bench console``; on a loaded machine its websockets then miss their keepalive pings
    and close), else (the default) at normal priority, below the loop's SCHED_FIFO all the same; ``console_args``: more console flags (the
    test's ``--lease-s``, ``--nice``); ``controller_args``: more controller flags (the test's
    ``--pilot-timeout``); ``keep_dir``: copy the logs and the recording there;
    ``breach_every_s``: a provoked breach and its recovery every so many seconds (module
    docstring), none when None."""
    soak_s = float(minutes) * 60.0
    if not soak_s > 0:
        raise ValueError(f"soak: minutes must be > 0, got {minutes!r}")
    if breach_every_s is not None and not breach_every_s > 0:
        raise ValueError(f"soak: breach_every_s must be > 0 (or None: no provoked breach), got {breach_every_s!r}")
    uvms, env, bus_port, http_port, ep, peer = system_ports(realtime)
    # lockstep paced at real time: a starved CPU slows the run down instead of degrading the
    # control (the console tests' choice, with their 30-period watchdog)
    paced = ["--lockstep", "--max-speed", "1", "--command-timeout", "30"] if lockstep else []
    # the plant's scenario outlasts the soak: it is stopped (SIGINT) when the soak's time is up
    common = ["--scenario", scenario, "--duration", repr(soak_s + 600.0)]
    desc = description if isinstance(description, str) else json.dumps(description)
    desc_d = json.loads(desc)
    period_s = float(desc_d["control_period_s"])
    work = Path(tempfile.mkdtemp(prefix="uvms-soak-"))
    (work / "description.json").write_text(desc)
    url = f"http://127.0.0.1:{http_port}"
    ws_url = url.replace("http", "ws", 1) + "/ws/telemetry"
    from uvms.server.auth import UserStore
    from uvms.server.recorder import list_recordings

    store = UserStore(work / "users.toml")
    passwords = {name: store.add(name, role, secrets.token_urlsafe(16))
                 for name, role in (("watch", "viewer"), ("op1", "operator"), ("op2", "operator"))}
    recordings = work / "recordings"
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, tuple[Path, Path]] = {}

    def spawn(name: str, cmd: list[str], **kw) -> subprocess.Popen:
        out, err = work / f"{name}.out", work / f"{name}.err"
        logs[name] = (out, err)
        with open(out, "w") as fo, open(err, "w") as fe:
            # its own process group (a terminal's Ctrl-C reaches the soak, which stops them in order),
            # and SIGTERM when the soak dies however it dies: no orphan runs on
            also = kw.pop("preexec_fn", None)  # the clients' own (SCHED_IDLE), after ours

            def child() -> None:
                supervised_child()
                if also is not None:
                    also()

            p = subprocess.Popen(cmd, env=kw.pop("env", env), stdout=fo, stderr=fe, text=True, cwd=work,
                                 preexec_fn=child, **kw)
        procs[name] = p
        return p

    result: dict = {"bench": "soak", "scenario": scenario, "minutes": minutes, "clients": clients,
                    "action_every_s": action_every_s, "sample_every_s": sample_every_s, "realtime": realtime,
                    "lockstep": lockstep, "breach_every_s": breach_every_s,
                    "console_args": list(console_args), "controller_args": list(controller_args),
                    "control_period_s": period_s}
    ops: list[_Operator] = []
    pages = flight = watch = None
    try:
        server = spawn("console", [sys.executable, "-m", "uvms.server", "--description", str(work / "description.json"),
                                   "--port", str(http_port), "--recordings", str(recordings),
                                   "--users", str(work / "users.toml"), "--audit", str(work / "audit.jsonl"),
                                   "--listen", ep, "--connect", ep, *console_args])
        _start_line(logs["console"][0], server, "uvms console:", START_CEILING_S)
        import httpx

        watch = httpx.Client(base_url=url, timeout=60)
        _wait(lambda: watch.post("/api/login", json={"username": "watch", "password": passwords["watch"]},
                                 headers={"Origin": url}).status_code == 200, START_CEILING_S)
        spawn("controller", uvms + ["controller", *common, *peer, *controller_args])
        _wait(lambda: watch.get("/api/status").json()["links"]["controller_alive"], START_CEILING_S)
        ops = [_Operator(url, "op1", passwords["op1"]), _Operator(url, "op2", passwords["op2"])]
        pages = _Pages(ws_url, ops)
        pages.start()
        plant = spawn("plant", uvms + ["sim", *common, *peer, *paced])
        # the soak's clock starts when the plant's state flows (its process start is not the run)
        _wait(lambda: watch.get("/api/status").json()["links"]["state_fresh"] or plant.poll() is not None,
              START_CEILING_S)
        if plant.poll() is not None:
            raise RuntimeError(f"soak: the plant exited ({plant.returncode}) at its start: {_tail(logs['plant'][1])!r}")
        t0 = time.monotonic()
        # the clients outlast the soak by a margin: the last sample sees them connected
        spawn("clients", [sys.executable, "-m", "uvms.benchmarks.console", "swarm", ws_url, str(clients),
                          repr(soak_s + CLIENTS_MARGIN_S)],
              env=dict(env, UVMS_BENCH_COOKIE=watch.cookies.get("uvms_session") or ""),
              preexec_fn=_background if idle_clients else None)
        flight = _Flight(ops[0], ops[1], pages, action_every_s, breach_every_s=breach_every_s)
        flight.start_at(t0)
        # the first sample once every client is connected (a process's start is no growth)
        _wait(lambda: sum(c["name"].startswith("bench") for c in watch.get("/api/status").json()["clients"]) >= clients
              or procs["clients"].poll() is not None, START_CEILING_S)
        samples, events = _watch_run(procs, watch, recordings, t0, soak_s, sample_every_s, list_recordings)
        flight.stop()
        t_plant_stop = time.monotonic() - t0
        plant.send_signal(signal.SIGINT)
        try:
            plant.wait(timeout=60)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait()
        try:
            plant_fig = parse_plant_summary(logs["plant"][0].read_text())
        except RuntimeError:
            raise RuntimeError(f"soak: the plant ended without its summary (exit {plant.returncode}): "
                               f"{_tail(logs['plant'][1])!r}") from None
        sw = procs["clients"]
        try:
            sw.wait(timeout=CLIENTS_MARGIN_S + START_CEILING_S)
            per = json.loads(logs["clients"][0].read_text() or "[]")
        except (subprocess.TimeoutExpired, ValueError):
            per = []
        if not per:  # said, not hidden: the clients' own counts are lost, the server's remain
            result["clients_process_failed"] = {"exit": sw.returncode, "stderr": _tail(logs["clients"][1], 400)}
        pages.stop()
        result.update(_figures(samples, events, flight, pages, plant_fig, per, t_plant_stop, period_s))
    finally:
        if flight is not None and flight.is_alive():
            flight.stop()
        if pages is not None and pages.is_alive():
            pages.stop()
        for op in ops:
            op.close()
        if watch is not None:
            watch.close()
        from uvms.nodes import stop_processes

        stop_processes([procs[n] for n in ("plant", "clients", "controller", "console") if n in procs], timeout_s=30.0)
        if "controller" in logs:
            mc = _CONTROLLER.search(logs["controller"][0].read_text())
            result["controller_scheduling"] = mc.group(1) if mc else None
        recs = list_recordings(recordings)
        result["recording_bytes_closed"] = sum(r["size_bytes"] for r in recs)
        result["recordings"] = [{k: r[k] for k in ("name", "size_bytes", "duration_s", "samples")} for r in recs]
        result["exit_codes"] = {n: p.returncode for n, p in procs.items()}
        if keep_dir is not None:
            shutil.copytree(work, keep_dir, dirs_exist_ok=True)
        shutil.rmtree(work, ignore_errors=True)
    result["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    result["cpus"] = os.cpu_count()
    return result


def _watch_run(procs, watch, recordings: Path, t0: float, soak_s: float, every_s: float, list_recordings):
    """Sample until ``soak_s`` after ``t0``: the processes (and any child of theirs), the
    console's status and new events, the recording's size. (samples, events)."""
    pids = {n: p.pid for n, p in procs.items()}
    pids["soak"] = os.getpid()
    samples: list[dict] = []
    events: list[dict] = []
    last_event = 0
    next_t = time.monotonic()
    while True:
        now = time.monotonic()
        s: dict = {"t_s": round(now - t0, 3), "procs": {}}
        for name, pid in pids.items():
            s["procs"][name] = process_sample(pid)
            kids = [k for k in _children(pid) if name != "soak"]
            if kids:
                s["procs"][name + "_children"] = {"count": len(kids), "rss_MiB": round(sum(
                    (process_sample(k) or {"rss_MiB": 0.0})["rss_MiB"] for k in kids), 2)}
        try:
            st = watch.get("/api/status").json()
            s["status"] = {"t_plant_s": st.get("t_s"), "controller_state": st.get("controller_state"),
                           "breach": st.get("breach"), "pilot": (st.get("pilot") or {}).get("user"),
                           "alarm_counts": st.get("alarm_counts"),
                           "recording": st.get("recording"),
                           "clients": {c["name"]: {"sent": c["sent"], "dropped": c["dropped"]}
                                       for c in st.get("clients", [])}}
            new = watch.get("/api/events", params={"after": last_event, "limit": 500}).json()
            if new:
                if new[0]["id"] > last_event + 1 and last_event:
                    s["events_missed"] = new[0]["id"] - last_event - 1
                last_event = new[-1]["id"]
                events.extend({k: e.get(k) for k in ("id", "t_s", "source", "kind", "severity", "text")}
                              for e in new)
        except Exception as e:  # a console that does not answer is a finding, not a crash
            s["status_error"] = f"{type(e).__name__}: {e}"[:200]
        s["recording_bytes"] = sum(r["size_bytes"] for r in list_recordings(recordings))
        samples.append(s)
        if now - t0 >= soak_s:
            return samples, events
        next_t += every_s
        time.sleep(max(0.0, min(next_t, t0 + soak_s) - time.monotonic()))


def _figures(samples, events, flight, pages, plant, per_client, t_plant_s: float, period_s: float) -> dict:
    t = [s["t_s"] for s in samples]
    names = sorted({n for s in samples for n, v in s["procs"].items() if not n.endswith("_children")})
    procs = {}
    for n in names:
        vals = [s["procs"].get(n) for s in samples]
        rss = _series_figures(t, [v["rss_MiB"] if v else None for v in vals])
        fds = _series_figures(t, [v["fds"] if v else None for v in vals])
        cpu = [(s["t_s"], v["cpu_s"]) for s, v in zip(samples, vals) if v]
        procs[n] = {"rss_MiB": {k.replace("slope_per_h", "slope_MiB_per_h"): v for k, v in rss.items()},
                    "fds": {k: v for k, v in fds.items() if k != "slope_per_h"},
                    # the share of one CPU it used over the soak
                    "cpu_percent": round(100.0 * (cpu[-1][1] - cpu[0][1]) / (cpu[-1][0] - cpu[0][0]), 1)
                    if len(cpu) > 1 and cpu[-1][0] > cpu[0][0] else None}
        kids = [s["procs"].get(n + "_children") for s in samples]
        if any(kids):
            procs[n]["children"] = {"max_count": max(k["count"] for k in kids if k),
                                    "max_rss_MiB": max(k["rss_MiB"] for k in kids if k)}
    st = [s.get("status") for s in samples]
    last = next((x for x in reversed(st) if x), {})
    first = next((x for x in st if x), {})
    breach_events = [e for e in events if e["kind"] == "breach"]
    t_arm = flight.armed_at_plant_s
    armed_breaches = [e for e in breach_events if t_arm is None or (e["t_s"] or 0.0) >= t_arm]
    provoked = [e for e in armed_breaches if any(a <= (e["t_s"] or 0.0) <= b for a, b in flight.provoked)]
    unprovoked = [e for e in armed_breaches if e not in provoked]
    alarm_raised = [e for e in events if e["source"] == "server" and e["kind"] == "alarm"
                    and e["severity"] == "alarm"]
    acts = flight.actions
    by_kind = {k: {"done": sum(1 for a in acts if a["kind"] == k and a["accepted"]),
                   "refused": sum(1 for a in acts if a["kind"] == k and not a["accepted"])}
               for k in _Flight.KINDS + (("recovery",) if flight.breach_every_s else ())}
    recoveries = [a for a in acts if a["kind"] == "recovery" and a["accepted"]]
    rec_t = [s["t_s"] for s in samples]
    rec = _series_figures(rec_t, [s["recording_bytes"] / 1e6 for s in samples])
    rec_bytes = samples[-1]["recording_bytes"]
    server_clients = {n: c for n, c in last.get("clients", {}).items() if n.startswith("bench")}
    return {
        "duration_s": round(t_plant_s, 1),
        "samples_taken": len(samples),
        "processes": procs,
        "plant": {**plant, "expected_samples": int(round(t_plant_s / period_s))},
        # the armed law's breaches: a disarmed law latches one too (the robot at rest at the start),
        # which arming resets; those before the arm are counted apart
        # the provoked ones (breach_every_s) apart: "no breach" is about the others
        "breaches": {"while_armed": len(armed_breaches), "texts": [e["text"] for e in armed_breaches][:20],
                     "unprovoked": len(unprovoked), "unprovoked_texts": [e["text"] for e in unprovoked][:20],
                     "provoked": len(provoked), "faults_injected": len(flight.provoked),
                     "recovered": len(recoveries),
                     "breach_seen_after_fault_s": [round(a["t_breach_s"] - a["t_fault_s"], 3) for a in recoveries],
                     "armed_again_after_breach_s": [round(a["t_armed_s"] - a["t_breach_s"], 2) for a in recoveries],
                     "before_the_arm": len(breach_events) - len(armed_breaches),
                     "alarms": sum(1 for e in alarm_raised if "breach" in e["text"]),
                     "status_samples_breach_safe": sum(1 for x in st if x and x.get("controller_state") == "breach-safe"),
                     "page_frames_breach_safe": sum(p["frames_breach_safe"] for p in pages.stats.values())},
        "operator": {"armed_at_s": flight.armed_at_s, "armed_at_plant_s": flight.armed_at_plant_s, "error": flight.error, "actions": by_kind,
                     "done": sum(1 for a in acts if a["accepted"]), "refused": sum(1 for a in acts if not a["accepted"]),
                     "retries_503": flight.retries_503, "incidents": flight.incidents, "log": acts,
                     "pages": pages.stats},
        "clients": {"per_client": per_client,
                    "frames_min": min((c["frames"] for c in per_client), default=0),
                    "server_sent": {n: c["sent"] for n, c in server_clients.items()},
                    "server_dropped": {n: c["dropped"] for n, c in server_clients.items()},
                    "server_dropped_total": sum(c["dropped"] for c in server_clients.values())},
        "recording": {"bytes": rec_bytes, "MB_per_h": round(rec_bytes / 1e6 / (t_plant_s / 3600.0), 2)
                      if t_plant_s > 0 else None, "slope_MB_per_h_second_half": rec.get("slope_per_h")},
        "alarms": {"counts_at_start": first.get("alarm_counts"), "counts_at_end": last.get("alarm_counts"),
                   "raised_during_soak": len(alarm_raised), "texts": [e["text"] for e in alarm_raised][:20]},
        "events": {"total": len(events), "missed": sum(s.get("events_missed", 0) for s in samples),
                   "status_errors": sum(1 for s in samples if "status_error" in s)},
        "series": {"t_s": t, "rss_MiB": {n: [(s["procs"].get(n) or {}).get("rss_MiB") for s in samples] for n in names},
                   "fds": {n: [(s["procs"].get(n) or {}).get("fds") for s in samples] for n in names},
                   "recording_bytes": [s["recording_bytes"] for s in samples],
                   "t_plant_s": [(s.get("status") or {}).get("t_plant_s") for s in samples],
                   "controller_state": [(s.get("status") or {}).get("controller_state") for s in samples]},
    }
