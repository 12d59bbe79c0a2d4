import os
import re
import sys
import threading
import time
from pathlib import Path

import pytest

# the helpers module lives next to the tests (tests/ has no packages)
sys.path.insert(0, str(Path(__file__).parent))

from bus_helpers import child_pids  # noqa: E402

from uvms.bus.session import free_port  # noqa: E402

# scipy's bundled OpenBLAS starts its worker thread when scipy.linalg is first imported (by the
# controller's code, which some bus tests call) and keeps it for the life of the process: started
# here, before any test, it is not counted against the first test that imports it
import scipy.linalg  # noqa: E402, F401


# Zenoh's process-wide runtime: worker pools that start with the first session and grow on
# demand up to a fixed size, then live as long as the process (by design, not per session).
_ZENOH_POOL = re.compile(r"^(acc|app|net|rx|tx)-\d+$")


def _os_threads() -> int:
    """OS threads of this process that are not Zenoh's runtime pools."""
    n = 0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        n += not _ZENOH_POOL.match(name)
    return n


@pytest.fixture
def port() -> int:
    """A TCP port free on loopback right now: one rendezvous per test, no cross-talk."""
    return free_port()


@pytest.fixture(autouse=True)
def no_leaks():
    """Every bus test must leave no thread (Python, or OS other than Zenoh's runtime pools) and no
    child process behind."""
    threads_before = {t.ident for t in threading.enumerate()}
    os_before = _os_threads()
    children_before = set(child_pids())
    yield
    deadline = time.monotonic() + 3.0
    while True:
        # a _DummyThread is Python's record of a foreign thread (Zenoh's runtime) that ran a
        # callback, not a thread of ours; the OS count below covers real threads of any kind
        extra_threads = [t for t in threading.enumerate() if t.ident not in threads_before and t.is_alive()
                         and not isinstance(t, threading._DummyThread)]
        extra_os = _os_threads() - os_before
        extra_children = sorted(set(child_pids()) - children_before)
        if not extra_threads and extra_os <= 0 and not extra_children or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    for pid in extra_children:  # clean up before failing, so one leak does not cascade
        try:
            os.kill(pid, 9)
        except OSError:
            pass
    assert not extra_threads, f"threads left behind: {[t.name for t in extra_threads]}"
    assert extra_os <= 0, f"{extra_os} OS threads left behind"
    assert not extra_children, f"child processes left behind: {extra_children}"
