"""``uvms bench console``: the console's speed figures (issue 5), as a dict (the CLI prints JSON).

One console (``python -m uvms.server``: uvicorn, viser, the live recorder) on a private loopback
bus; then twice, with a fresh controller and a fresh real-time plant (its shipped watchdog):

- ``without_clients``: no websocket client;
- ``with_clients``: ``clients`` websocket clients on ``/ws/telemetry`` for the whole run, in their
  own process (so that counting them does not load this one), each counting the frames and the
  controller samples it receives.

Figures: per client, frames/s and samples/s delivered (goal: 30 or more each), frames the
server dropped for them (drop-oldest queues); for both runs, the real-time loop's deadline misses
(a control sample that overran its period, as ``uvms bench bus`` counts them) and the samples the
plant's watchdog had to make safe (goal: no more with the clients than without), and the
machine's floor (``uvms.benchmarks.bus.machine_floor``: the misses of a loop that does no work, which
no scheduling removes). The plant and the controller take their default scheduling (SCHED_FIFO
when allowed, bus/sched.py); each phase reports what they got. Benchmarks measure; tests never
assert times. The machine is shared: run it on a quiet one.

The console runs behind its login (docs/security.md): the bench writes a throwaway users file
with one viewer into its temporary directory, logs in with httpx and gives the clients that
session's cookie (``UVMS_BENCH_COOKIE`` in their environment, not on a command line) and the
server's own Origin.
"""

from __future__ import annotations

import asyncio
import json
import os
import platform
import re
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["bench_console", "parse_plant_summary", "swarm", "system_ports"]

_PLANT = re.compile(r"plant: (\d+) samples, (\d+) safe, (\d+) commands, (\d+) deadline misses"
                    r"(?:, worst (?P<worst>[0-9.]+) ms late)?(?:, (?P<late>\d+) late commands \(applied\))?"
                    r"(?:, (?P<stale>\d+) (?:stale|samples without a command \(safe\)))?(?: \((?P<sched>[^()]+)\))?$",
                    re.MULTILINE)
_CONTROLLER = re.compile(r"controller: .* \((.+)\)")


def parse_plant_summary(out: str | None) -> dict:
    """The figures of the last line ``uvms sim`` prints (uvms.nodes.run_plant); RuntimeError
    when there is none (the plant did not finish)."""
    m = _PLANT.search(out or "")
    if not m:
        raise RuntimeError(f"no plant summary in {out!r}")
    steps, safe, cmds, misses = (int(x) for x in m.groups()[:4])
    res = {"samples": steps, "deadline_misses": misses, "miss_fraction": round(misses / max(1, steps), 5),
           "safe_samples": safe, "commands": cmds}
    if m.group("worst"):
        res["worst_late_ms"] = float(m.group("worst"))
    if m.group("late"):
        res["late_commands"] = int(m.group("late"))
    if m.group("stale"):
        res["stale_commands"] = int(m.group("stale"))
    res["plant_scheduling"] = m.group("sched")
    return res


def system_ports(realtime: bool) -> tuple[list[str], dict, int, int, str, list[str]]:
    """What a bench needs to start the system on a private loopback bus: the ``uvms`` command, the
    environment, the bus and HTTP ports, the rendezvous endpoint, and the plant's and controller's
    bus flags (normal priority unless ``realtime``)."""
    exe = Path(sys.executable).with_name("uvms")
    uvms = [str(exe)] if exe.exists() else [sys.executable, "-m", "uvms.cli"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    bus_port, http_port = _free_port(), _free_port()
    ep = f"tcp/127.0.0.1:{bus_port}"
    peer = ["--connect", ep, "--listen", "tcp/127.0.0.1:0"] + ([] if realtime else ["--rt-priority", "off"])
    return uvms, env, bus_port, http_port, ep, peer


async def _client(url: str, seconds: float, out: dict, headers: dict | None = None) -> None:
    import websockets

    frames = samples = nbytes = 0
    t_first = None
    async with websockets.connect(url, max_size=None, additional_headers=headers) as ws:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.05, t_end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if t_first is None:
                t_first = time.monotonic()
            frames += 1
            nbytes += len(msg)
            samples += msg.count('{"sample":')  # every sample (bus.frames.Sample) starts with its index
        span = time.monotonic() - (t_first or time.monotonic())
    out.update(frames=frames, samples=samples, bytes=nbytes, span_s=span)


async def _swarm(url: str, n: int, seconds: float, headers: dict | None) -> list[dict]:
    outs = [dict() for _ in range(n)]
    await asyncio.gather(*[_client(f"{url}?name=bench{i}", seconds, outs[i], headers) for i in range(n)])
    return outs


def swarm(url: str, n: int, seconds: float, cookie: str | None = None) -> list[dict]:
    """Run ``n`` telemetry clients for ``seconds`` (logged in with session ``cookie``, with the
    server's own Origin); their counts."""
    headers = None
    if cookie:
        origin = url.replace("ws://", "http://", 1).replace("wss://", "https://", 1).split("/ws/")[0]
        headers = {"Origin": origin, "Cookie": f"uvms_session={cookie}"}
    return asyncio.run(_swarm(url, n, seconds, headers))


def _background() -> None:
    """Run this (child) process only when the CPU is otherwise idle, and on the console's CPU: the
    bench's clients stand in for browsers on other machines and must not take the control loop's
    CPU here."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)
    from uvms.bus.sched import cpu_set

    cpus = cpu_set("last")  # the console's CPU (its default --cpu): never the loop's
    if cpus is not None:
        os.sched_setaffinity(0, cpus)


def _stats(xs: list[float]) -> dict:
    xs = sorted(xs)
    if not xs:
        return {}
    return {"min": round(xs[0], 1), "p50": round(xs[len(xs) // 2], 1), "max": round(xs[-1], 1)}


def _free_port() -> int:
    from uvms.bus.session import free_port

    return free_port()


def bench_console(description: dict | str, scenario: str = "paper-sim", clients: int = 20,
                  seconds: float = 20.0, frame_hz: float = 50.0, rounds: int = 2, realtime: bool = True,
                  idle_clients: bool = True, load: int = 0) -> dict:
    """The console's figures (see the module docstring). ``description``: the composition root's
    robot description (``uvms.nodes.console_description(scenario)``, a dict or its JSON);
    ``scenario``: the name the controller and plant processes load; ``rounds``: pairs of phases,
    run in the order without, with, with, without, ... so that a drift of the machine's other
    load weighs on both sides alike (each phase lasts ``seconds``); ``realtime``: the plant and the
    controller take their default scheduling (SCHED_FIFO when allowed, bus/sched.py), else
    ``--rt-priority off``; ``idle_clients``: the clients' process runs only when the CPU is
    otherwise idle (SCHED_IDLE, the measurement's default), else at normal priority (a test on a
    machine busy with other work, where an idle-class process may get no CPU at all); ``load``: a
    busy day made on purpose, that many processes spinning at normal priority on any CPU for the
    whole bench, phases and floor alike (the clients then run at normal priority, for the reason
    just given)."""
    import httpx

    uvms, env, bus_port, http_port, ep, peer = system_ports(realtime)
    desc = description if isinstance(description, str) else json.dumps(description)
    work = Path(tempfile.mkdtemp(prefix="uvms-bench-console-"))
    url = f"http://127.0.0.1:{http_port}"
    from uvms.server.auth import UserStore

    password = UserStore(work / "users.toml").add("bench", "viewer", secrets.token_urlsafe(16))
    server = subprocess.Popen([sys.executable, "-m", "uvms.server", "--description", desc, "--port", str(http_port),
                               "--recordings", str(work / "recordings"), "--frame-hz", str(frame_hz),
                               "--users", str(work / "users.toml"), "--audit", str(work / "audit.jsonl"),
                               "--listen", ep, "--connect", ep], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True, cwd=work)
    http = httpx.Client(base_url=url, timeout=30)  # (a machine busy with other work answers late)
    result: dict = {"bench": "console", "scenario": scenario, "clients": clients, "seconds": seconds,
                    "frame_hz": frame_hz, "realtime": realtime, "load": load}
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(max(0, load))]
    idle_clients = idle_clients and not burners
    try:
        line = server.stdout.readline()
        if "uvms console:" not in line:
            raise RuntimeError(f"the console did not start: {line!r}")
        _wait(lambda: http.post("/api/login", json={"username": "bench", "password": password}).status_code == 200,
              120)
        env_swarm = dict(env, UVMS_BENCH_COOKIE=http.cookies.get("uvms_session") or "")

        def run(n_clients: int) -> dict:
            ctrl = subprocess.Popen(uvms + ["controller", "--scenario", scenario, "--arm", *peer], env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            try:
                _wait(lambda: http.get("/api/status").json()["links"]["controller_alive"], 120)
                plant = subprocess.Popen(uvms + ["sim", "--scenario", scenario, "--duration", repr(seconds), *peer],
                                         env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
                sw = None
                if n_clients:
                    sw = subprocess.Popen([sys.executable, "-m", "uvms.benchmarks.console", "swarm",
                                           url.replace("http", "ws") + "/ws/telemetry", str(n_clients),
                                           repr(seconds)], env=env_swarm, stdout=subprocess.PIPE, text=True,
                                          # the clients stand in for browsers on other machines: on
                                          # this one they must not take the loop's CPU
                                          preexec_fn=_background if idle_clients else None)
                try:
                    out, _ = plant.communicate(timeout=seconds + 120)
                    status = http.get("/api/status").json()
                    per = json.loads(sw.communicate(timeout=60)[0]) if sw is not None else []
                finally:
                    for p in (plant, sw):
                        if p is not None and p.poll() is None:
                            p.kill()
                            p.wait()
                res = parse_plant_summary(out)
                if per:
                    res["per_client"] = {
                        "frames_hz": _stats([c["frames"] / c["span_s"] for c in per if c.get("span_s")]),
                        "samples_hz": _stats([c["samples"] / c["span_s"] for c in per if c.get("span_s")]),
                        "kbytes_per_s": _stats([c["bytes"] / c["span_s"] / 1e3 for c in per if c.get("span_s")]),
                    }
                    bench_clients = [c for c in status.get("clients", []) if c["name"].startswith("bench")]
                    res["server_dropped_frames"] = sum(c["dropped"] for c in bench_clients)
            finally:
                ctrl.send_signal(signal.SIGINT)
                try:
                    ctrl_out = ctrl.communicate(timeout=15)[0]
                except subprocess.TimeoutExpired:
                    ctrl.kill()
                    ctrl_out = ctrl.communicate()[0]
            mc = _CONTROLLER.search(ctrl_out or "")
            res["controller_scheduling"] = mc.group(1) if mc else None
            return res

        from uvms.benchmarks.bus import machine_floor

        result["machine_floor"] = machine_floor(min(seconds, 10.0), 0.001, realtime)
        phases = []
        for i in range(max(1, rounds)):
            for n in ((0, clients) if i % 2 == 0 else (clients, 0)):
                phases.append({"clients": n, **run(n)})
        result["phases"] = phases
        result["without_clients"] = _pooled([p for p in phases if not p["clients"]])
        result["with_clients"] = _pooled([p for p in phases if p["clients"]])
    finally:
        from uvms.nodes import stop_processes

        stop_processes([server], timeout_s=20.0)
        for b in burners:
            b.kill()
            b.wait()
        http.close()
        shutil.rmtree(work, ignore_errors=True)
    w, wo = result["with_clients"], result["without_clients"]
    result["goals"] = {"per_client_frames_hz": 30.0, "misses_with_clients_at_most_without": True}
    result["met"] = {"per_client_frames_hz": w.get("per_client", {}).get("frames_hz", {}).get("min", 0) >= 30.0,
                     "misses_with_clients_at_most_without": w["deadline_misses"] <= wo["deadline_misses"]}
    result["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    result["cpus"] = os.cpu_count()
    result["python"] = platform.python_version()
    return result


def _pooled(phases: list[dict]) -> dict:
    """The phases of one kind added up (miss fraction over all their samples); the per-client
    figures are the worst and median over every client of every phase."""
    out = {k: sum(p[k] for p in phases) for k in ("samples", "deadline_misses", "safe_samples", "commands")}
    out["miss_fraction"] = round(out["deadline_misses"] / max(1, out["samples"]), 5)
    out["phases"] = len(phases)
    per = [p["per_client"] for p in phases if "per_client" in p]
    if per:
        out["per_client"] = {k: {"min": min(q[k]["min"] for q in per), "p50": sorted(q[k]["p50"] for q in per)[len(per) // 2],
                                 "max": max(q[k]["max"] for q in per)} for k in per[0]}
        out["server_dropped_frames"] = sum(p.get("server_dropped_frames", 0) for p in phases)
    return out


def _wait(pred, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    last: Exception | None = None
    while time.monotonic() < deadline:
        try:
            if pred():
                return
        except Exception as e:  # not up yet
            last = e
        time.sleep(0.2)
    raise TimeoutError(f"not ready within {timeout_s} s ({last})")


if __name__ == "__main__":  # the client swarm, in its own process
    if len(sys.argv) == 5 and sys.argv[1] == "swarm":
        print(json.dumps(swarm(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]),
                               os.environ.get("UVMS_BENCH_COOKIE") or None)))
    else:
        print("usage: python -m uvms.benchmarks.console swarm WS_URL N SECONDS", file=sys.stderr)
        sys.exit(2)
