"""bus/signals.py: a process stops on SIGINT/SIGTERM, however many come and whenever they come.

The bug it fixes: a handler calling ``Event.set`` deadlocked when a signal came while the main
thread (or an earlier handler) held the event's lock, and the controller outlived a killed
`uvms up` (1 run in about 20 of tests/integration/test_bus_processes.py)."""

import os
import signal
import subprocess
import sys

CEILING_S = 60.0

# the controller's own wait (uvms/nodes.py run_controller): the main thread in Event.wait
_CHILD = """
import threading
from uvms.bus.signals import on_stop_signals
done = threading.Event()
assert on_stop_signals(done.set)
print("ready", flush=True)
while not done.wait(0.2):
    pass
print("stopped", flush=True)
"""


def test_a_burst_of_signals_stops_every_process_and_none_hangs():
    """Twelve processes, each sent SIGTERM (and SIGINT) back to back until it ends: each says it
    stopped. A handler that took the event's lock hung in about 15 % of such bursts."""
    for i in range(12):
        p = subprocess.Popen([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE, text=True)
        try:
            assert p.stdout.readline().strip() == "ready"
            sig = signal.SIGTERM if i % 2 == 0 else signal.SIGINT
            sent = 0
            while p.poll() is None and sent < 20000:
                try:
                    os.kill(p.pid, sig)
                except ProcessLookupError:
                    break
                sent += 1
            out, _ = p.communicate(timeout=CEILING_S)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        # it made its orderly stop; a signal still coming while the interpreter ends may end it
        assert out.strip() == "stopped", (i, sent, p.returncode, out)
        assert p.returncode in (0, -signal.SIGTERM, -signal.SIGINT, 1), (i, sent, p.returncode, out)


_WHERE = """
import os, signal, threading
from uvms.bus.signals import on_stop_signals
called = threading.Event()
seen = []
def stop():
    seen.append(threading.current_thread().name)
    called.set()
before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
result = []
t = threading.Thread(target=lambda: result.append(on_stop_signals(stop)))
t.start()
t.join()
print("elsewhere", result, {s: signal.getsignal(s) for s in before} == before)
assert on_stop_signals(stop)
os.kill(os.getpid(), signal.SIGTERM)
assert called.wait(60)
print("called from", seen[0], flush=True)
"""


def test_the_stop_runs_outside_the_main_thread_and_nothing_is_installed_elsewhere():
    """The stop is called from the "stop-on-signal" thread, never inside the handler; outside the
    main thread nothing is installed (False) and the handlers stay as they were."""
    r = subprocess.run([sys.executable, "-c", _WHERE], capture_output=True, text=True, timeout=CEILING_S)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["elsewhere [False] True", "called from stop-on-signal"]
