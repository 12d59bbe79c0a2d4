"""How the bus processes share the machine's CPUs (docs/console.md, "Real-time scheduling").

A 1 kHz loop on a general-purpose Linux meets its deadlines only when nothing else can take its
CPU for a millisecond. The default time-sharing scheduler cannot promise that: on a 2-core
machine the plant, the controller, the console and its websocket sends all compete, and the
plant overran 1-3 % of its periods. So the loop processes ask for the real-time policy
``SCHED_FIFO`` (as ros2_control's controller manager does), the console yields (``--nice``) and
the processes keep to their own CPUs:

- the plant (``uvms sim`` in real time): ``SCHED_FIFO`` 50 on the first CPU;
- the controller (``uvms controller``): ``SCHED_FIFO`` 49 on any CPU;
- the console (``python -m uvms.server``) on the last CPU: nice -5 (relative to the nice it was
  started at) when the loops may be real time
  (they then run above it whatever its nice, and it ranks above the machine's ordinary work, so
  that a busy machine does not starve the pilot's telemetry), +10 when they may not (it then
  yields to the loops at normal priority). :func:`console_nice`.

``SCHED_FIFO`` needs ``CAP_SYS_NICE`` or an ``rtprio`` limit (``ulimit -r``). Without either the
process runs at normal priority and says once, on stderr, how to allow it; ``--rt-priority off``
asks for normal priority and silences that. Linux caps real-time tasks at 95 % of each CPU-second
(``/proc/sys/kernel/sched_rt_runtime_us``), so a runaway loop cannot lock the machine up.

Threads inherit their creator's policy, priority and timer slack: :func:`enter` must run before
the process opens its Zenoh session, so that Zenoh's runtime threads (which deliver the commands
and the states) run at the loop's priority too.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import threading
from dataclasses import dataclass

__all__ = ["Scheduling", "console_nice", "cpu_set", "enter", "freeze_heap", "parse_nice", "parse_rt_priority",
           "realtime_permitted", "spin_s", "PLANT_RT_PRIORITY", "CONTROLLER_RT_PRIORITY", "CONSOLE_NICE_REALTIME",
           "CONSOLE_NICE_SHARED"]

PLANT_RT_PRIORITY = 50
"""The plant's SCHED_FIFO priority: above the controller, whose work it must not wait behind."""
CONTROLLER_RT_PRIORITY = 49
CONSOLE_NICE_REALTIME = -5
"""The console's nice increment when the loops may run at SCHED_FIFO: above ordinary work (a test
suite, a build, a browser), never above the loops, which no nice reaches."""
CONSOLE_NICE_SHARED = 10
"""The console's nice increment when the loops run at normal priority: below them, so that it yields."""

_PR_SET_TIMERSLACK = 29


@dataclass(frozen=True)
class Scheduling:
    """What a process got: ``policy`` "fifo" or "normal", its ``priority`` (1-99, 0 for normal),
    the ``cpus`` it may run on, and ``note``: why real time was refused and how to allow it
    (None when it was granted or not asked for)."""

    policy: str
    priority: int
    cpus: tuple[int, ...]
    note: str | None = None

    @property
    def realtime(self) -> bool:
        return self.policy == "fifo"

    def describe(self) -> str:
        """e.g. "SCHED_FIFO 50 on CPU 0", "normal priority on CPUs 0-1"."""
        who = f"SCHED_FIFO {self.priority}" if self.realtime else "normal priority"
        return f"{who} on {_cpus_text(self.cpus)}"


def _cpus_text(cpus: tuple[int, ...]) -> str:
    if not cpus:
        return "any CPU"
    if len(cpus) == 1:
        return f"CPU {cpus[0]}"
    if list(cpus) == list(range(cpus[0], cpus[-1] + 1)):
        return f"CPUs {cpus[0]}-{cpus[-1]}"
    return "CPUs " + ",".join(map(str, cpus))


def parse_rt_priority(text: str) -> int | None:
    """``--rt-priority``: an integer 1-99, or "off" (None). ValueError names the rule."""
    if text.strip().lower() == "off":
        return None
    try:
        n = int(text)
    except ValueError:
        raise ValueError("expected a SCHED_FIFO priority 1-99, or off") from None
    if not 1 <= n <= 99:
        raise ValueError(f"{n} is outside 1-99 (SCHED_FIFO priorities), or give off")
    return n


def parse_nice(text: str) -> int | None:
    """``--nice``: "auto" (None: :func:`console_nice` decides) or an increment -20..19 to this
    process's nice. ValueError names the rule."""
    if text.strip().lower() == "auto":
        return None
    try:
        n = int(text)
    except ValueError:
        raise ValueError("expected a nice increment -20..19, or auto") from None
    if not -20 <= n <= 19:
        raise ValueError(f"{n} is outside -20..19 (nice increments), or give auto")
    return n


def realtime_permitted() -> bool:
    """Whether this process may use ``SCHED_FIFO`` (``CAP_SYS_NICE`` or an rtprio limit): asked of
    a throwaway thread, so that this process's own scheduling stays as it is."""
    if not hasattr(os, "SCHED_FIFO"):
        return False
    ok = [False]

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))  # 0: this thread (Linux)
            ok[0] = True
        except OSError:
            pass

    t = threading.Thread(target=probe, name="rt-probe")
    t.start()
    t.join()
    return ok[0]


def console_nice(increment: int | None, loops_realtime: bool | None = None) -> tuple[int, str | None]:
    """Change the calling process's nice by ``increment`` for the console (None: auto,
    :data:`CONSOLE_NICE_REALTIME` when ``loops_realtime`` (default: :func:`realtime_permitted`), else
    :data:`CONSOLE_NICE_SHARED`), relative to the nice it was started at, so that ``nice -n 19 uvms
    up`` is still obeyed. Returns ``(nice, note)``: ``note`` says why a raise was refused (a
    negative increment needs ``CAP_SYS_NICE`` or a nice limit); the process then stays where it is."""
    if increment is None:
        if loops_realtime is None:
            loops_realtime = realtime_permitted()
        increment = CONSOLE_NICE_REALTIME if loops_realtime else CONSOLE_NICE_SHARED
    now = os.getpriority(os.PRIO_PROCESS, 0)
    if increment == 0:
        return now, None
    new = min(19, max(-20, now + increment))
    # a nice is per thread on Linux: every thread there is (numpy's, say) and, inherited, every
    # later one (the server's, Zenoh's)
    try:
        for tid in _threads():
            os.setpriority(os.PRIO_PROCESS, tid, new)
    except OSError:
        for tid in _threads():  # all or none
            try:
                os.setpriority(os.PRIO_PROCESS, tid, now)
            except OSError:
                pass
        return now, (f"console: nice {increment:+d} refused (a raise needs CAP_SYS_NICE or a nice limit); "
                     f"staying at nice {now} (--nice 0 silences this)")
    return new, None


def cpu_set(spec: str, available: set[int] | None = None) -> set[int] | None:
    """The CPUs a ``--cpu`` flag names: "any" -> None (no pinning); "last" / "first" -> the highest
    / lowest CPU this process may use, None when it may use only one; an integer -> that CPU
    (ValueError if unavailable). The console takes "last" and the plant "first", so that on two
    or more CPUs they never share one."""
    if available is None:
        available = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if spec == "any" or not available:
        return None
    if spec in ("last", "first"):
        if len(available) < 2:
            return None
        return {max(available)} if spec == "last" else {min(available)}
    try:
        n = int(spec)
    except ValueError:
        raise ValueError("expected a CPU number, first, last or any") from None
    if n not in available:
        raise ValueError(f"CPU {n} is not available (this process may use {sorted(available)})")
    return {n}


def _set_timer_slack_ns(ns: int) -> None:
    """Wake up on time: the default 50 µs slack of normal threads lets every sleep overshoot."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: sleeps are what they are
        pass


def _threads() -> list[int]:
    """This process's threads, the calling one first (0). Some exist before :func:`enter` runs,
    such as numpy's OpenBLAS workers; they are scheduled alike."""
    try:
        me = threading.get_native_id()
        return [0] + [int(t) for t in os.listdir("/proc/self/task") if int(t) != me]
    except (OSError, ValueError):
        return [0]


def enter(rt_priority: int | None, cpus: set[int] | None, who: str = "this process") -> Scheduling:
    """Schedule this process's threads (and every thread they create afterwards): ``SCHED_FIFO`` at
    ``rt_priority`` (None: normal priority), on ``cpus`` (None: any), with a 1 µs timer slack.
    Never raises for a refusal: the returned :class:`Scheduling` says what was granted and, in
    ``note``, what to do to get the rest. ``who`` names the process in that note."""
    notes = []
    threads = _threads()
    if cpus is not None and hasattr(os, "sched_setaffinity"):
        try:
            for tid in threads:
                os.sched_setaffinity(tid, cpus)
        except OSError as e:
            notes.append(f"{who}: could not keep to {_cpus_text(tuple(sorted(cpus)))} ({e.strerror})")
    _set_timer_slack_ns(1000)
    policy, prio = "normal", 0
    if rt_priority is not None:
        if not hasattr(os, "SCHED_FIFO"):
            notes.append(f"{who}: this system has no SCHED_FIFO; running at normal priority")
        else:
            try:
                for tid in threads:
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt_priority))
                policy, prio = "fifo", rt_priority
            except OSError:
                notes.append(
                    f"{who}: real-time priority refused (SCHED_FIFO {rt_priority} needs CAP_SYS_NICE or an "
                    f"rtprio limit); running at normal priority, so deadlines may be missed. To allow it: "
                    f"`sudo setcap cap_sys_nice+ep $(readlink -f $(which python3))`, or `@realtime - rtprio "
                    f"99` in /etc/security/limits.conf; --rt-priority off silences this")
    got = tuple(sorted(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else ()
    return Scheduling(policy, prio, got, "; ".join(notes) or None)


def spin_s() -> float:
    """How long before each period a loop should stop sleeping and spin, for the calling thread's
    policy: a sleep wakes up late by ~0.1 ms (p50; 0.23 ms p99) at normal priority, whose timer
    slack is 50 µs, and by ~0.04 ms (0.16 ms p99) at SCHED_FIFO, measured here."""
    fifo = hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) == getattr(os, "SCHED_FIFO", -1)
    return 1e-4 if fifo else 3e-4


def freeze_heap() -> None:
    """Collect once, then move every object alive into the collector's permanent generation, just
    before a loop starts: the collections that still run during the loop then scan only what the
    loop allocates (a full collection of the imported modules took 30-120 ms here, the length of
    30-120 control periods)."""
    gc.collect()
    gc.freeze()
