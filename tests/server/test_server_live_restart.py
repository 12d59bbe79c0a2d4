"""A live controller restart from the console (issue 15 item 1, docs/faults.md "Live faults"):
``uvms up`` as a user starts it (its controller, plant and console processes on a private
loopback bus), an operator's ``POST /api/faults/inject`` of ``kind = "controller-restart"``.

- the console's form offers it only because a supervisor answers (``uvms up``'s
  ``process_faults`` queryable, uvms/nodes.py ``RestartDesk``); a viewer is refused (403), a bad
  table is refused with the scenario's rule naming the key, a second restart while the first is
  under way is refused;
- the supervisor kills the controller (SIGKILL: a crash), the plant's watchdog makes the robot
  safe and raises its alarm, the controller starts again after ``duration_s``, comes back on the
  bus and drives the plant again (the plant says "commands resumed"); each step is an event the
  console lists.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from console_helpers import CEILING_S, ENV, UVMS, Client  # noqa: E402
from test_server_api import answered  # noqa: E402

from uvms.server.auth import UserStore  # noqa: E402

USERS = {"op": ("operator", "op-pass-12345"), "viewer": ("viewer", "viewer-pass-123")}


class Lines:
    """``uvms up``'s stdout, read on a thread: wait for a line, keep them all."""

    def __init__(self, stream) -> None:
        self.all: list[str] = []
        self._q: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._q.put(line)

    def wait(self, pred, what: str) -> str:
        """The first line from now on for which ``pred`` holds (lines before it are kept)."""
        deadline = time.monotonic() + CEILING_S
        while time.monotonic() < deadline:
            try:
                line = self._q.get(timeout=0.5)
            except queue.Empty:
                continue
            self.all.append(line)
            if pred(line):
                return line
        raise AssertionError(f"uvms up never said {what}:\n" + "".join(self.all[-60:]))


def test_an_operator_restarts_the_controller_of_uvms_up_live_and_it_comes_back(tmp_path):
    users = tmp_path / "users.toml"
    store = UserStore(users)
    for name, (role, password) in USERS.items():
        store.add(name, role, password)
    proc = subprocess.Popen([str(UVMS), "up", "--scenario", "tank", "--duration", "900", "--users", str(users)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, cwd=tmp_path)
    out = Lines(proc.stdout)
    try:
        url = out.wait(lambda ln: ln.startswith("uvms up: console at "), "its console's address")
        url = url.split("console at ")[1].strip().rstrip("/")
        out.wait(lambda ln: ln.strip().startswith("t ="), "a status line (the plant runs)")
        op, viewer = Client(url, origin=url), Client(url, origin=url)
        assert op.login("op", USERS["op"][1]).status_code == 200
        assert viewer.login("viewer", USERS["viewer"][1]).status_code == 200

        r = answered(op, "GET", "/api/faults")
        assert r.status_code == 200, r.text
        form = r.json()["form"]
        assert "controller-restart" in form, sorted(form)  # the supervisor answers: uvms up's
        assert [f["name"] for f in form["controller-restart"]["fields"]] == ["duration_s"]
        assert "thruster-lost" in form  # the plant's beside it

        restart = {"kind": "controller-restart", "duration_s": 2.0}
        assert viewer.command("POST", "/api/faults/inject", {"fault": restart}).status_code == 403
        for table, says in (({"kind": "controller-restart", "duration_s": 0.0},
                             "fault.duration_s: must be > 0 for a controller restart"),
                            ({"kind": "controller-restart", "duration_s": 1.0, "start_s": 5.0},
                             "fault.start_s: a live fault starts now")):
            r = op.command("POST", "/api/faults/inject", {"fault": table})
            assert r.status_code == 422, r.text
            assert any(says in x for x in r.json()["detail"]["reasons"]), r.json()
        out.wait(lambda ln: ln.strip().startswith("t ="), "a status line (nothing was restarted)")
        assert not any("controller killed" in ln for ln in out.all)

        r = op.command("POST", "/api/faults/inject", {"fault": restart})
        assert r.status_code == 200, r.text
        assert any("controller-restart asked by op" in x for x in r.json()["live"]), r.json()
        again = op.command("POST", "/api/faults/inject", {"fault": restart})  # the first is under way
        assert again.status_code == 422, again.text
        assert any("being restarted already" in x for x in again.json()["detail"]["reasons"]), again.json()

        killed = out.wait(lambda ln: "controller killed at t =" in ln, "that it killed the controller")
        assert "(op)" in killed and "starts again in 2 s" in killed, killed
        out.wait(lambda ln: "plant safe" in ln and "check that the controller runs" in ln,
                 "the plant's watchdog alarm")
        out.wait(lambda ln: "the controller is back on the bus" in ln, "that the controller is back")
        out.wait(lambda ln: "commands resumed" in ln, "that the plant takes the new controller's commands")

        deadline = time.monotonic() + CEILING_S  # the console lists the supervisor's events
        texts: list[str] = []
        while time.monotonic() < deadline:
            texts = [e.get("text", "") for e in op.get("/api/events", params={"limit": 500}).json()]
            if any("controller is back on the bus" in t for t in texts):
                break
            time.sleep(0.5)
        assert any("controller killed at t =" in t for t in texts), texts[-20:]
        assert any("controller is back on the bus" in t for t in texts), texts[-20:]
        assert any("fault inject" in t and "controller-restart" in t and "accepted" in t for t in texts), texts[-20:]
        # once it is back, another restart is taken again
        r = op.command("POST", "/api/faults/inject", {"fault": {"kind": "controller-restart", "duration_s": 1.0}})
        assert r.status_code == 200, r.text
        assert len([x for x in r.json()["live"] if "controller-restart asked by op" in x]) == 2
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=CEILING_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
