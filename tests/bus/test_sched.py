"""bus/sched.py: the processes' scheduling (SCHED_FIFO, CPUs, timer slack, the frozen heap).

What a process gets is checked from the kernel's side (/proc, sched_getscheduler, prctl), in a
fresh child process each time, since scheduling a test process would change the rest of the run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from uvms.bus.sched import CONSOLE_NICE_REALTIME, CONSOLE_NICE_SHARED, Scheduling, cpu_set, parse_nice, parse_rt_priority

LINUX = sys.platform.startswith("linux")


def _may_fifo() -> bool:
    """Whether this user may take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)."""
    import resource

    if os.geteuid() == 0:
        return True
    return resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 50


def _child(code: str, preexec=None) -> dict:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                         timeout=60, preexec_fn=preexec)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


_PROBE = """
    import json, os, threading, ctypes, ctypes.util
    from uvms.bus.sched import enter, cpu_set
    got = enter({prio}, cpu_set({cpus!r}), "probe")
    seen = {{}}
    def later():  # a thread made afterwards, as Zenoh's runtime threads are
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        seen["cpus"] = sorted(os.sched_getaffinity(0))
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        seen["slack_ns"] = libc.prctl(30, 0, 0, 0, 0)  # PR_GET_TIMERSLACK
    t = threading.Thread(target=later); t.start(); t.join()
    print(json.dumps({{"policy": got.policy, "priority": got.priority, "cpus": list(got.cpus),
                      "note": got.note, "describe": got.describe(), "thread": seen,
                      "fifo": os.SCHED_FIFO}}))
"""


def test_cpu_sets_are_chosen_strictly():
    assert cpu_set("last", {0, 1, 2, 3}) == {3}
    assert cpu_set("first", {0, 1, 2, 3}) == {0}
    assert cpu_set("first", {2, 5}) == {2}
    assert cpu_set("last", {0}) is None and cpu_set("first", {0}) is None  # one CPU: nothing to share
    assert cpu_set("any", {0, 1}) is None
    assert cpu_set("1", {0, 1}) == {1}
    for bad, why in (("7", "CPU 7 is not available (this process may use [0, 1])"),
                     ("fast", "expected a CPU number, first, last or any")):
        with pytest.raises(ValueError) as e:
            cpu_set(bad, {0, 1})
        assert str(e.value) == why


def test_rt_priorities_are_parsed_strictly():
    assert parse_rt_priority("off") is None and parse_rt_priority("OFF") is None
    assert parse_rt_priority("1") == 1 and parse_rt_priority("99") == 99
    for bad, why in (("0", "0 is outside 1-99"), ("100", "100 is outside 1-99"),
                     ("high", "expected a SCHED_FIFO priority 1-99, or off")):
        with pytest.raises(ValueError) as e:
            parse_rt_priority(bad)
        assert why in str(e.value)


def test_descriptions_name_policy_priority_and_cpus():
    assert Scheduling("fifo", 50, (0,)).describe() == "SCHED_FIFO 50 on CPU 0"
    assert Scheduling("normal", 0, (0, 1, 2)).describe() == "normal priority on CPUs 0-2"
    assert Scheduling("normal", 0, (0, 2)).describe() == "normal priority on CPUs 0,2"
    assert Scheduling("fifo", 49, (0, 1)).realtime and not Scheduling("normal", 0, (0,)).realtime


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO and prctl are Linux's")
# CI runs as root: there a refusal must fail the test, not skip it
@pytest.mark.skipif(not _may_fifo() and not os.environ.get("CI"),
                    reason="this user may not take SCHED_FIFO (no CAP_SYS_NICE, rtprio 0)")
def test_fifo_is_granted_and_inherited_by_later_threads():
    cpus = sorted(os.sched_getaffinity(0))
    got = _child(_PROBE.format(prio=50, cpus="first"))
    first = [cpus[0]] if len(cpus) >= 2 else cpus
    assert got["policy"] == "fifo" and got["priority"] == 50 and got["note"] is None
    assert got["cpus"] == first
    th = got["thread"]
    assert th["policy"] == got["fifo"] and th["priority"] == 50 and th["cpus"] == first
    assert th["slack_ns"] in (0, 1000)  # real-time tasks have no slack (Linux >= 6.7 says 0)
    if len(first) == 1:
        assert got["describe"] == f"SCHED_FIFO 50 on CPU {first[0]}"


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO and prctl are Linux's")
def test_off_means_normal_priority_and_says_nothing():
    got = _child(_PROBE.format(prio=None, cpus="any"))
    assert got["policy"] == "normal" and got["priority"] == 0 and got["note"] is None
    assert got["thread"]["policy"] == 0  # SCHED_OTHER
    assert got["thread"]["slack_ns"] == 1000  # the 1 µs slack, inherited (the default is 50 µs)
    assert got["cpus"] == sorted(os.sched_getaffinity(0))


def _unprivileged():
    """Without CAP_SYS_NICE (root keeps the rest) and with rtprio and nice limits of 0."""
    import ctypes
    import ctypes.util
    import resource

    if os.geteuid() == 0:  # PR_CAPBSET_DROP CAP_SYS_NICE: the exec'd python lacks it
        ctypes.CDLL(ctypes.util.find_library("c")).prctl(24, 23, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_NICE, (0, 0))


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO and prctl are Linux's")
def test_a_refusal_runs_on_at_normal_priority_and_says_how_to_allow_it():
    unprivileged = _unprivileged
    got = _child(_PROBE.format(prio=50, cpus="any"), preexec=unprivileged)
    assert got["policy"] == "normal" and got["thread"]["policy"] == 0
    note = got["note"]
    assert note.startswith("probe: real-time priority refused (SCHED_FIFO 50 needs CAP_SYS_NICE")
    assert "setcap cap_sys_nice+ep" in note and "limits.conf" in note and "--rt-priority off" in note


def test_nice_values_are_parsed_strictly():
    assert parse_nice("auto") is None and parse_nice("AUTO") is None
    assert parse_nice("-20") == -20 and parse_nice("0") == 0 and parse_nice("19") == 19
    for bad, why in (("-21", "-21 is outside -20..19"), ("20", "20 is outside -20..19"),
                     ("low", "expected a nice increment -20..19, or auto")):
        with pytest.raises(ValueError) as e:
            parse_nice(bad)
        assert why in str(e.value)


_NICE_PROBE = """
    import json, os, threading
    from uvms.bus.sched import console_nice, realtime_permitted
    before = threading.Event(); done = threading.Event(); seen = {{}}
    def earlier():  # a thread that exists before (numpy's OpenBLAS workers do)
        before.set(); done.wait()
        seen["before"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    t0 = threading.Thread(target=earlier); t0.start(); before.wait()
    permitted = realtime_permitted()
    got = console_nice({requested})
    def later():  # a thread made afterwards, as the console's server and Zenoh threads are
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    t = threading.Thread(target=later); t.start(); t.join()
    done.set(); t0.join()
    print(json.dumps({{"permitted": permitted, "nice": got[0], "note": got[1], "policy": os.sched_getscheduler(0),
                      "now": os.getpriority(os.PRIO_PROCESS, 0), "thread": seen["nice"], "before": seen["before"]}}))
"""


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO and nice limits are Linux's")
@pytest.mark.skipif(not _may_fifo() and not os.environ.get("CI"),
                    reason="this user may not take SCHED_FIFO (no CAP_SYS_NICE, rtprio 0)")
def test_the_console_ranks_above_ordinary_work_where_the_loops_may_be_real_time():
    start = os.getpriority(os.PRIO_PROCESS, 0)  # the child starts at this test's nice
    got = _child(_NICE_PROBE.format(requested=None))
    assert got["permitted"] is True
    want = max(-20, start + CONSOLE_NICE_REALTIME)
    assert got["nice"] == got["now"] == got["thread"] == got["before"] == want and got["note"] is None
    assert got["policy"] == 0  # the probe left the process itself at SCHED_OTHER


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO and nice limits are Linux's")
def test_the_console_yields_where_the_loops_may_not_be_real_time_and_a_refused_raise_is_said():
    start = os.getpriority(os.PRIO_PROCESS, 0)
    got = _child(_NICE_PROBE.format(requested=None), preexec=_unprivileged)
    assert got["permitted"] is False
    want = min(19, start + CONSOLE_NICE_SHARED)
    assert got["nice"] == got["now"] == got["thread"] == got["before"] == want and got["note"] is None
    got = _child(_NICE_PROBE.format(requested=-5), preexec=_unprivileged)
    assert got["nice"] == got["now"] == got["before"] == start
    assert got["note"] == ("console: nice -5 refused (a raise needs CAP_SYS_NICE or a nice limit); "
                           f"staying at nice {start} (--nice 0 silences this)")


def test_the_heap_is_frozen_before_a_loop():
    got = _child("""
        import gc, json
        from uvms.bus.sched import freeze_heap
        junk = [[i] for i in range(10000)]
        before = gc.get_freeze_count()
        freeze_heap()
        print(json.dumps({"before": before, "after": gc.get_freeze_count(), "gen2": gc.get_count()[2]}))
    """)
    # everything alive moved to the permanent generation: later collections do not scan it
    assert got["before"] == 0 and got["after"] >= 10000 and got["gen2"] == 0
