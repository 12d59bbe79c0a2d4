"""A Ctrl-C reaches the console twice (the terminal signals the whole process group, and `uvms up`
forwards it): the server still shuts down cleanly, exit status 0 and no traceback. It keeps to its
own CPU (``--cpu``), chosen strictly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import httpx

from uvms.bus.session import free_port
from uvms.nodes import console_description
from uvms.scenario import load_scenario


def test_two_interrupts_stop_the_console_cleanly(tmp_path):
    desc = tmp_path / "description.json"
    desc.write_text(json.dumps(console_description(load_scenario("tank"))))
    port, bus = free_port(), free_port()
    ep = f"tcp/127.0.0.1:{bus}"
    env = dict(os.environ, PYTHONUNBUFFERED="1", XDG_CONFIG_HOME=str(tmp_path / "cfg"))
    p = subprocess.Popen([sys.executable, "-m", "uvms.server", "--description", str(desc), "--port", str(port),
                          "--recordings", str(tmp_path / "rec"), "--listen", ep, "--connect", ep, "--nice", "3"],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120  # a bound on a hang, not a timing assertion
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/session", timeout=30).status_code == 401:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        else:
            raise AssertionError("the console did not come up")
        mine = os.sched_getaffinity(0)
        # the console keeps to the last CPU by default (--cpu last): never the control loop's
        assert os.sched_getaffinity(p.pid) == ({max(mine)} if len(mine) >= 2 else mine)
        # --nice 3: three below the nice it was started at (this test's), every thread of it
        want = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 3)
        assert {os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir(f"/proc/{p.pid}/task")} == {want}
        p.send_signal(signal.SIGINT)
        time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    assert "Traceback" not in err and "CancelledError" not in err, err
    assert "uvms console: http://" in out


def test_a_bad_console_cpu_is_refused_with_the_rule():
    # the rules themselves: tests/bus/test_sched.py
    r = subprocess.run([sys.executable, "-m", "uvms.server", "--description", "{}", "--cpu", "fast"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--cpu 'fast': expected a CPU number, first, last or any" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "uvms.server", "--description", "{}", "--nice", "25"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--nice '25': 25 is outside -20..19 (nice increments), or give auto" in r.stderr, r.stderr
