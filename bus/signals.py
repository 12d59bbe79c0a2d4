"""Stopping a bus process on SIGINT or SIGTERM without a deadlock.

A Python signal handler runs in the main thread between two bytecodes, wherever that thread
is: inside ``Event.wait`` (which holds the event's lock for a moment) or inside an earlier
handler that a later signal interrupted. A handler that calls ``Event.set`` takes that same lock
and can wait for it forever: the process then hangs, and outlives the `uvms up` that started it
(tests/integration/test_bus_processes.py). Signals do come in bursts: a terminal's Ctrl-C, then
PR_SET_PDEATHSIG, which sends SIGTERM again for each thread of a parent that dies.

So the handler only writes a byte to a pipe (no lock), and a thread of its own reads it and
calls the stop.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable


def on_stop_signals(stop: Callable[[], None]) -> bool:
    """Call ``stop()`` (which must be idempotent) from a thread named "stop-on-signal" after each
    burst of SIGINT or SIGTERM. Returns False, and does nothing, outside the main thread (where
    Python allows no signal handler, e.g. a node run by a test)."""
    r, w = os.pipe()
    os.set_blocking(w, False)

    def handler(signum, frame):  # noqa: ARG001
        try:
            os.write(w, b"\0")
        except OSError:  # the pipe is full: a stop is pending already
            pass

    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, handler)
    except ValueError:  # not the main thread
        os.close(r)
        os.close(w)
        return False

    def watch() -> None:
        while os.read(r, 512):
            stop()

    threading.Thread(target=watch, name="stop-on-signal", daemon=True).start()
    return True
