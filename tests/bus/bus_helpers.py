"""Helpers of the bus tests: message factories, hypothesis strategies, child processes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from hypothesis import strategies as st

from uvms.bus.messages import (
    PARAM_KEY_PATTERN,
    CirclePath,
    Command,
    Event,
    ForceReference,
    LinePath,
    Ops,
    OrientationReference,
    FaultsReply,
    FaultsRequest,
    ParamsReply,
    ParamsRequest,
    Pilot,
    Reference,
    SinePath,
    State,
    Telemetry,
    Truth,
    WaypointsPath,
)

PEER = Path(__file__).with_name("_peer.py")


def child_pids() -> list[int]:
    """Live child processes of this process (from /proc)."""
    me = os.getpid()
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == me and fields[0] != "Z":
            out.append(int(entry))
    return out


@contextmanager
def peer(*args: str, timeout_s: float = 20.0) -> Iterator[subprocess.Popen]:
    """Run ``tests/bus/_peer.py <args>`` in a real second process; yield it once it printed
    ``ready``; on exit close its stdin, then kill it if it is still there, and reap it."""
    p = subprocess.Popen([sys.executable, str(PEER), *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = _readline(p, timeout_s)
        if line.strip() != "ready":
            err = p.stderr.read() if p.poll() is not None else ""
            raise RuntimeError(f"peer {args} did not start: {line!r} {err}")
        yield p
    finally:
        try:
            if p.poll() is None and p.stdin:
                p.stdin.close()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
            p.wait()
            for s in (p.stdout, p.stderr):
                if s:
                    s.close()


def _readline(p: subprocess.Popen, timeout_s: float) -> str:
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(p.stdout, selectors.EVENT_READ)
    try:
        if not sel.select(timeout_s):
            raise TimeoutError(f"no output from peer within {timeout_s} s")
        return p.stdout.readline()
    finally:
        sel.close()


def wait_until(pred, timeout_s: float = 5.0, period_s: float = 0.002) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        if pred():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(period_s)


# ----------------------------------------------------------------------------------------------
# message factories (valid by construction)


def state(robot: str = "uvms", i: int = 0, n_joints: int = 4, **kw) -> State:
    fields = dict(robot=robot, t_s=i * 1e-3, seq=i, step=i, p_world_vehicle_m=(0.0, 0.1, 0.2),
                  q_world_vehicle=(1.0, 0.0, 0.0, 0.0), nu_body=(0.0,) * 6, q_joints_rad=(0.1,) * n_joints,
                  qd_joints_radps=(0.0,) * n_joints, f_meas_N=0.5)
    fields.update(kw)
    return State(**fields)


def command(robot: str = "uvms", i: int = 0, n_joints: int = 4, **kw) -> Command:
    fields = dict(robot=robot, t_s=i * 1e-3, seq=i, tau=(0.5,) * (6 + n_joints), state_seq=i, step=i,
                  mode="tracking", armed=True)
    fields.update(kw)
    return Command(**fields)


def telemetry(robot: str = "uvms", n: int = 10, **kw) -> Telemetry:
    fields = dict(robot=robot, t_s=0.0, e=(0.0,) * 6, rho=(1.0,) * 6, lo=(-1.0,) * 6, hi=(1.0,) * 6, xi=(0.0,) * 6,
                  e_zeta=(0.0,) * n, rho_zeta=(1.0,) * n, f_filt_N=0.5, breach=False, controller_state="armed",
                  loop_rate_hz=1000.0)
    fields.update(kw)
    return Telemetry(**fields)


# ----------------------------------------------------------------------------------------------
# hypothesis strategies: every message type, valid by construction

finite = st.floats(allow_nan=False, allow_infinity=False)
nonneg = st.floats(min_value=0.0, max_value=1e300, allow_nan=False, allow_infinity=False)
robots = st.from_regex(r"[a-z0-9_-]{1,64}", fullmatch=True)
times = st.floats(-1e12, 1e12)  # TIME_MAX_S (bus/messages.py)
header = st.fixed_dictionaries({"robot": robots, "t_s": times, "seq": st.integers(0, 2**63 - 1)})
text = st.text(max_size=40)


def vec(n: int):
    return st.tuples(*([finite] * n))


def arrays(n: int):
    return st.lists(finite, min_size=n, max_size=n).map(tuple)


@st.composite
def quaternions(draw):
    q = draw(st.tuples(*([st.floats(-1.0, 1.0)] * 4)))
    norm = math.sqrt(sum(x * x for x in q))
    if norm < 0.1:
        return (1.0, 0.0, 0.0, 0.0)
    return tuple(x / norm for x in q)


@st.composite
def states(draw):
    n = draw(st.integers(0, 12))
    return State(**draw(header), step=draw(st.integers(0, 2**63 - 1)), p_world_vehicle_m=draw(vec(3)),
                 q_world_vehicle=draw(quaternions()), nu_body=draw(vec(6)), q_joints_rad=draw(arrays(n)),
                 qd_joints_radps=draw(arrays(n)), f_meas_N=draw(finite), f_cells_N=draw(st.none() | vec(4)))


@st.composite
def commands(draw):
    n = draw(st.integers(0, 12))
    return Command(**draw(header), tau=draw(arrays(6 + n)), state_seq=draw(st.integers(0, 2**63 - 1)),
                   step=draw(st.integers(0, 2**63 - 1)), mode=draw(st.sampled_from(["tracking", "breach-safe", "disarmed", "estop"])),
                   armed=draw(st.booleans()))


@st.composite
def telemetries(draw):
    n = draw(st.integers(1, 16))
    breach = draw(st.booleans())
    return Telemetry(**draw(header), e=draw(vec(6)), rho=draw(vec(6)), lo=draw(vec(6)), hi=draw(vec(6)), xi=draw(vec(6)),
                     e_zeta=draw(arrays(n)), rho_zeta=draw(arrays(n)), f_filt_N=draw(finite), breach=breach,
                     breach_channel=draw(st.sampled_from(["f", "y", "zeta_3", "input:f_meas_N"])) if breach else draw(st.none() | st.just("f")),
                     breach_t_s=draw(times if breach else st.none() | times),
                     breach_value=draw(st.none() | finite),
                     controller_state=draw(st.sampled_from(["disarmed", "armed", "estop", "breach-safe"])),
                     loop_rate_hz=draw(nonneg), sample=draw(st.integers(0, 2**63 - 1)))


@st.composite
def truths(draw):
    return Truth(**draw(header), f_true_N=draw(finite), p_world_tool_m=draw(vec(3)), e_true=draw(vec(6)),
                 u_thrust_N=draw(arrays(draw(st.integers(0, 12)))), current_world_mps=draw(vec(3)),
                 sample=draw(st.integers(0, 2**63 - 1)))


@st.composite
def force_refs(draw):
    value = draw(st.floats(min_value=1e-3, max_value=1e3))
    kind = draw(st.sampled_from(["constant", "sine", "step"]))
    return ForceReference(type=kind, value_N=value, amplitude_N=draw(st.floats(-0.99, 0.99)) * value,
                          frequency_radps=draw(st.floats(0.0, 100.0)), step_N=draw(st.floats(-0.99, 10.0)) * value,
                          at_s=draw(st.floats(0.0, 1e4)))


angles = st.floats(-1.5, 1.5)
# inside the Reference's sanity limits (bus/messages.py: REF_MAX_M, REF_MAX_RADPS, ...)
metres = st.tuples(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0))
radps = st.floats(0.0, 1e3)
paths = st.one_of(
    st.builds(SinePath, amplitude_m=metres, frequency_radps=st.tuples(radps, radps)),
    st.builds(LinePath, start_m=metres, end_m=metres, period_s=st.floats(1e-3, 1e6)),
    st.builds(WaypointsPath, points_m=st.lists(metres, min_size=2, max_size=8).map(tuple), speed_mps=st.floats(1e-4, 10.0)),
    st.builds(CirclePath, center_m=metres, radius_m=st.floats(1e-6, 100.0), period_s=st.floats(1e-3, 1e6),
              phase_rad=st.floats(-1e3, 1e3), clockwise=st.booleans(), ramp_s=st.floats(0.0, 1e3)),
)


@st.composite
def references(draw):
    return Reference(**draw(header), force=draw(force_refs()), path=draw(paths),
                     orientation=OrientationReference(rpy_rad=draw(st.tuples(angles, angles, angles))),
                     start_t_s=draw(times))


param_keys = st.from_regex(PARAM_KEY_PATTERN, fullmatch=True).filter(lambda k: len(k) <= 128)
param_values = finite | st.lists(finite, max_size=10) | st.text(max_size=20)


@st.composite
def params_requests(draw):
    op = draw(st.sampled_from(["get", "set"]))
    changes = draw(st.dictionaries(param_keys, param_values, min_size=1, max_size=5)) if op == "set" else {}
    return ParamsRequest(**draw(header), op=op, changes=changes, by=draw(text))


@st.composite
def params_replies(draw):
    accepted = draw(st.booleans())
    reasons = draw(st.lists(text, min_size=0 if accepted else 1, max_size=3))
    return ParamsReply(**draw(header), accepted=accepted, reasons=reasons,
                       params=draw(st.dictionaries(param_keys, param_values, max_size=5)))


@st.composite
def faults_requests(draw):
    op = draw(st.sampled_from(["inject", "clear", "list"]))
    fault = {}
    if op == "inject":
        fault = {"kind": draw(st.text(max_size=20)),
                 **draw(st.dictionaries(param_keys, st.integers(-10**6, 10**6) | param_values, max_size=4))}
    return FaultsRequest(**draw(header), op=op, fault=fault, by=draw(text))


@st.composite
def faults_replies(draw):
    accepted = draw(st.booleans())
    return FaultsReply(**draw(header), accepted=accepted,
                       reasons=draw(st.lists(text, min_size=0 if accepted else 1, max_size=3)),
                       live=draw(st.lists(text, max_size=3)), t_plant_s=draw(nonneg), form=draw(text))


@st.composite
def opses(draw):
    return Ops(**draw(header), op=draw(st.sampled_from(["arm", "disarm", "estop", "reset", "pause", "resume"])), by=draw(text),
               lease=draw(text))


@st.composite
def pilots(draw):
    holder = draw(text)
    lease = draw(text.filter(bool)) if holder else ""
    return Pilot(**draw(header), holder=holder, lease=lease, ttl_s=draw(nonneg))


@st.composite
def events(draw):
    return Event(**draw(header), kind=draw(text), severity=draw(st.sampled_from(["info", "warning", "alarm"])),
                 text=draw(text), source=draw(text))


STRATEGIES = {
    State: states(), Command: commands(), Telemetry: telemetries(), Truth: truths(), Reference: references(),
    ParamsRequest: params_requests(), ParamsReply: params_replies(), FaultsRequest: faults_requests(),
    FaultsReply: faults_replies(), Ops: opses(), Pilot: pilots(),
    Event: events(),
}
