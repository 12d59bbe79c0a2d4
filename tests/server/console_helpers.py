"""A real console system for the server and browser tests: the console server (``python -m
uvms.server``, real uvicorn), the controller and the plant as processes on a private loopback
rendezvous (free ports), every process stopped and reaped at the end."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from uvms.bus.session import free_port
from uvms.nodes import console_description
from uvms.scenario import load_scenario

UVMS = Path(sys.executable).with_name("uvms")
ENV = dict(os.environ, PYTHONUNBUFFERED="1")
ROOT = Path(__file__).resolve().parents[2]


class ConsoleSystem:
    """``with ConsoleSystem(tmp) as sys_: sys_.url, sys_.get(...)``."""

    def __init__(self, workdir: Path, scenario: str = "tank", duration_s: float = 900.0,
                 viser: bool = True, record: bool = True, arm: bool = True, plant: bool = True,
                 extra_server_args: tuple[str, ...] = (), command_timeout_periods: float = 30.0,
                 lockstep: bool = True):
        self.workdir = Path(workdir)
        self.scenario = scenario
        self.duration_s = duration_s
        self.viser = viser
        self.record = record
        self.arm = arm
        self.with_plant = plant
        self.extra = extra_server_args
        # the plant's watchdog, in control periods: the default 3 ms trips on a loaded 2-core
        # machine (a browser, the server, the plant and the controller share it), and every trip
        # zeroes the thrust; the tests watch the console, not the watchdog (tests/integration does)
        self.command_timeout = command_timeout_periods
        # lockstep by default: the plant steps when the command for its sample is in hand, so a
        # starved CPU slows the run down instead of degrading the control (the machine is shared)
        self.lockstep = lockstep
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
        ep = f"tcp/127.0.0.1:{self.bus_port}"
        cmd = [sys.executable, "-m", "uvms.server", "--description", str(desc), "--port", str(self.http_port),
               "--recordings", str(self.recordings), "--listen", ep, "--connect", ep, *self.extra]
        if not self.viser:
            cmd.append("--no-3d")
        if not self.record:
            cmd.append("--no-record")
        server = self._spawn("server", cmd)
        deadline = time.monotonic() + 60.0
        line = ""
        while time.monotonic() < deadline and "uvms console: http://" not in line:
            line = _readline(server, max(0.1, deadline - time.monotonic()))
            if not line and server.poll() is not None:
                break
        if "uvms console: http://" not in line:
            self.stop()
            raise RuntimeError(f"console did not start: {line!r} {self.logs['server'].read_text()}")
        common = ["--scenario", self.scenario, "--duration", str(self.duration_s)]
        self._spawn("controller", [str(UVMS), "controller", *common, *(["--arm"] if self.arm else []),
                                   *self._bus()])
        self.wait(lambda s: s["links"]["controller_alive"], 60.0, "controller alive")
        if self.with_plant:
            self.start_plant()
        return self

    def start_plant(self) -> None:
        self._spawn("plant", [str(UVMS), "sim", "--scenario", self.scenario, "--duration",
                              str(self.duration_s), "--command-timeout", str(self.command_timeout),
                              *(["--lockstep"] if self.lockstep else []), *self._bus()])
        self.wait(lambda s: s["links"]["plant_alive"] and s["links"]["telemetry_fresh"], 60.0,
                  "plant alive and telemetry flowing")

    def stop_process(self, name: str, sig=signal.SIGINT) -> None:
        p = self.procs.get(name)
        if p is None:
            return
        if p.poll() is None:
            p.send_signal(sig)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        if p.stdout:
            p.stdout.close()

    def stop(self) -> None:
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
        return httpx.get(self.url + path, timeout=kw.pop("timeout", 10.0), **kw)

    def post(self, path: str, body: dict, **kw) -> httpx.Response:
        return httpx.post(self.url + path, json=body, timeout=kw.pop("timeout", 10.0), **kw)

    def status(self) -> dict:
        return self.get("/api/status").json()

    def wait(self, pred, timeout_s: float = 20.0, what: str = "condition") -> dict:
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

    def armed_and_tracking(self, timeout_s: float = 20.0) -> dict:
        """Reset and arm until the controller tracks (a latched breach needs a reset first)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.status()
            if st["controller_state"] == "armed" and not st["breach"]:
                return st
            self.post("/api/ops", {"op": "reset", "by": "test"})
            self.post("/api/ops", {"op": "arm", "by": "test"})
            time.sleep(0.5)
        raise TimeoutError(f"controller not armed: {self.status()}")


def _readline(p: subprocess.Popen, timeout_s: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(p.stdout, selectors.EVENT_READ)
    try:
        if not sel.select(timeout_s):
            return ""
        return p.stdout.readline()
    finally:
        sel.close()


def pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
