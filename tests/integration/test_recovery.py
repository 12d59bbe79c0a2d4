"""Recovery over a real Zenoh bus (loopback), the plant and the controller as processes in lockstep
(docs/method.md, "Recovery"; docs/faults.md, "re-approach"):

- tracking, an e-stop, the vehicle pushed off the panel by the contact's own spring (force 0, the
  tool off the panel), reset, arm -> approach -> tracking, and then the force inside the band with
  no breach for 3 s;
- tracking, a real breach (a thruster stuck at its limit for 0.5 s from t = 3 s, a fault the law cannot hold:
  docs/faults.md's "thruster-stuck" row), the law's retract, reset, arm -> tracking again (through
  an approach when the retract left the tool out of the contact window), and the same 3 s.
"""

from __future__ import annotations

import numpy as np

from uvms.bus.messages import Command, Ops
from uvms.bus.session import BusConfig, BusNode, free_port
from uvms.scenario import load_scenario

from test_bus_processes import Collector, rendezvous, spawn, stop
from test_rig_loop import ROBOT, thruster_adapter, wait_for

SCENARIO = load_scenario("paper-sim")
F_MIN, F_MAX = SCENARIO.performance.force_min_N, SCENARIO.performance.force_max_N
SPEED = 0.02  # the approach's default speed, m/s


def _truth_by_step(col):
    with col.lock:
        return sorted(col.got["truth"], key=lambda m: m.seq)


def _last_seq(col) -> int:
    with col.lock:
        return max((m.seq for m in col.got["truth"]), default=-1)


def _span(truth: dict, k0: int, k1: int) -> list[int]:
    """The steps k0 <= k < k1 whose Truth arrived (truth is published with congestion control DROP:
    a loaded machine may lose a few; most must be there)."""
    ks = [k for k in range(k0, k1) if k in truth]
    assert len(ks) >= 0.9 * (k1 - k0), f"only {len(ks)} of {k1 - k0} Truth samples arrived"
    return ks


def _reset_arm_and_track(col, ops, k_after: int) -> tuple[list, int]:
    """The pilot's recovery: reset, arm, and wait for tracking again, through an approach when the
    controller starts one; then 3 s of plant time after the hand-over. (The approach's commands
    sorted by step, the hand-over's step: the first tracking command after ``k_after``.)"""
    ops.put(Ops(robot="uvms", t_s=0.0, seq=ops.next_seq(), op="reset", by="test"))
    ops.put(Ops(robot="uvms", t_s=0.0, seq=ops.next_seq(), op="arm", by="test"))
    assert col.wait(lambda: any(c.mode == "tracking" and c.armed and c.step > k_after for c in col.got["command"]),
                    180.0), [e.text for e in col.events()]
    assert not [e.text for e in col.events() if e.kind == "recovery" and e.severity == "alarm"]
    with col.lock:
        approach = sorted((c for c in col.got["command"] if c.mode == "approach"), key=lambda c: c.step)
        k_hand = min(c.step for c in col.got["command"] if c.mode == "tracking" and c.step > k_after)
    assert col.wait(lambda: _last_seq(col) > k_hand + 3000, 180.0)
    assert col.wait(lambda: any(t.t_s > (k_hand + 3000) * 1e-3 for t in col.got["telemetry"]), 60.0)
    return approach, k_hand


def _tracks_inside_the_band(col, truth: dict, k_hand: int) -> np.ndarray:
    """After the hand-over: the force inside (f_min, f_max), armed tracking and no breach for 3 s.
    The force over those 3 s."""
    f_after = np.array([truth[k].f_true_N for k in _span(truth, k_hand, k_hand + 3000)])
    assert F_MIN < f_after.min() and f_after.max() < F_MAX
    tel = [t for t in col.got["telemetry"] if k_hand * 1e-3 <= t.t_s <= (k_hand + 3000) * 1e-3]
    assert len(tel) > 150 and all(t.controller_state == "armed" and not t.breach for t in tel)
    assert not [e for e in col.events() if e.kind == "breach" and e.t_s >= k_hand * 1e-3]
    cmds = [c for c in col.got["command"] if k_hand <= c.step < k_hand + 3000]
    assert cmds and all(c.mode == "tracking" and c.armed for c in cmds)
    return f_after


def _system(port: int, *args: str):
    """The controller (armed) and a lockstep plant on paper-sim with ``args``, a collector and an
    operator's ops publisher."""
    hub = rendezvous(port)
    col = Collector(port, topics=("truth", "events", "telemetry", "command"))
    ctrl = spawn("controller", "--scenario", "paper-sim", *args, "--arm", "--telemetry-every", "10", port=port)
    plant = spawn("sim", "--scenario", "paper-sim", *args, "--duration", "40", "--lockstep", port=port)
    op = BusNode(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)))
    return hub, col, ctrl, plant, op


def test_estop_off_the_panel_then_reset_and_arm_approaches_and_tracks_again():
    hub, col, ctrl, plant, op = _system(free_port())
    try:
        ops = op.publisher("ops")
        assert ops.wait_matching(120.0)
        # 1. tracking for 1 s of simulated time
        assert col.wait(lambda: _last_seq(col) > 1000, 120.0), "no closed loop"
        with col.lock:
            assert all(c.mode == "tracking" and c.armed for c in col.got["command"][-100:])
        ops.put(Ops(robot="uvms", t_s=0.0, seq=ops.next_seq(), op="estop", by="test"))
        assert col.wait(lambda: any(c.mode == "estop" for c in col.got["command"][-50:]), 60.0)
        with col.lock:
            k_estop = min(c.step for c in col.got["command"] if c.mode == "estop")
        # 2. the vehicle drifts off: no force, the tool at least 2 cm in front of the panel
        def off_the_panel():
            tr = _truth_by_step(col)[-200:]
            return len(tr) == 200 and all(m.f_true_N == 0.0 and m.p_world_tool_m[0] < -0.02 for m in tr)
        assert col.wait(off_the_panel, 120.0), "the vehicle did not drift off the panel"
        with col.lock:
            assert all(not c.armed and not any(c.tau) for c in col.got["command"] if c.step >= k_estop)
        # 3. reset, arm: no contact, so the controller approaches instead of breaching at once;
        # 4. three seconds of tracking after the hand-over
        approach, k_hand = _reset_arm_and_track(col, ops, k_estop)
    finally:
        (p_out, p_err), _ = stop(plant, ctrl)
        op.close()
        col.close()
        hub.close()
    truth = {m.seq: m for m in col.got["truth"]}
    events = col.events()
    start = [e for e in events if e.kind == "recovery" and "approach started" in e.text]
    assert start and start[0].severity == "info" and "not inside the contact window" in start[0].text
    assert not [e for e in events if e.kind == "recovery" and e.severity == "alarm"]
    # the approach drove the plant: armed, non-zero effort, contiguous up to the hand-over
    assert approach and all(c.armed and any(c.tau) for c in approach)
    steps = [c.step for c in approach]
    assert steps == list(range(steps[0], steps[-1] + 1)) and steps[-1] + 1 == k_hand
    # it started off the panel, moved at about its speed (never faster than 1.25 times it) ...
    ks = _span(truth, steps[0], k_hand + 1)
    first = truth[ks[0]]
    assert first.f_true_N == 0.0 and first.p_world_tool_m[0] < -0.02
    settle = 500  # ApproachParams.settle_s: the vehicle is still drifting away when it starts
    v = np.array([(truth[k + 1].p_world_tool_m[0] - truth[k].p_world_tool_m[0]) / 1e-3
                  for k in ks if k >= steps[0] + settle and k + 1 in truth and k + 1 <= k_hand])
    assert v.max() < 1.25 * SPEED and np.median(v) > 0.5 * SPEED, (v.max(), np.median(v))
    # ... and made contact inside the band without exceeding f_max
    f_app = np.array([truth[k].f_true_N for k in ks])
    assert f_app.max() < F_MAX and F_MIN < f_app[-1]
    # after the hand-over: the force inside (f_min, f_max) and no breach for 3 s
    f_after = _tracks_inside_the_band(col, truth, k_hand)
    # the force is on its way to f_d = 4 N
    assert f_after[-500:].mean() > 3.0


#: the fault the law cannot hold once the envelopes have settled (docs/faults.md's table, from t = 3 s:
#: thruster-stuck breaches about 0.12 s after it)
STUCK = '[{kind = "thruster-stuck", thruster = "h_fs", command_N = 20.0, start_s = 3.0, duration_s = 0.5}]'


def test_a_real_breach_retracts_then_reset_and_arm_track_again_inside_the_band():
    hub, col, ctrl, plant, op = _system(free_port(), "--set", f"faults={STUCK}")
    try:
        ops = op.publisher("ops")
        assert ops.wait_matching(120.0)
        # 1. the stuck thruster drives an error out: the law latches its breach and retracts
        assert col.wait(lambda: any(e.kind == "breach" and e.source == "controller" for e in col.events()), 180.0), \
            "no breach: the fault was held"
        breach = next(e for e in col.events() if e.kind == "breach" and e.source == "controller")
        k_breach = int(round(breach.t_s / 1e-3))
        # 2. the fault ends at 3.5 s; the retract goes on (breach-safe) until the pilot resets
        assert col.wait(lambda: _last_seq(col) > k_breach + 2000, 180.0)
        with col.lock:
            safe = [c for c in col.got["command"] if k_breach + 5 <= c.step <= k_breach + 2000]
        assert safe and all(c.mode == "breach-safe" for c in safe)
        # 3. reset, arm -> tracking again; 4. three seconds of it
        approach, k_hand = _reset_arm_and_track(col, ops, k_breach + 2000)
    finally:
        stop(plant, ctrl)
        op.close()
        col.close()
        hub.close()
    truth = {m.seq: m for m in col.got["truth"]}
    assert 3.0 < breach.t_s < 3.5 and "retract" in breach.text, breach.text
    # the retract backed the tool off: the force fell after the breach (to the retract's floor or 0)
    f_retract = np.array([truth[k].f_true_N for k in _span(truth, k_breach + 1500, k_breach + 2000)])
    assert f_retract.max() < 1.0, f_retract.max()
    # an approach, if any, was contiguous up to the hand-over and drove the plant
    if approach:
        steps = [c.step for c in approach]
        assert steps == list(range(steps[0], steps[-1] + 1)) and steps[-1] + 1 == k_hand
        assert all(c.armed and any(c.tau) for c in approach)
    _tracks_inside_the_band(col, truth, k_hand)


def test_the_rig_adapter_applies_an_armed_approach_command():
    """The rig adapter passes an armed "approach" Command to the rig like a tracking one (the
    recovery must drive a real rig too), and zeroes the same effort from a disarmed controller."""
    with thruster_adapter() as (cfg, node, rig, cmd):
        tau = (6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4)
        cmd.put(Command(robot=ROBOT, t_s=0.0, tau=tau, state_seq=0, step=0, mode="approach", armed=True))
        assert wait_for(lambda: rig.commands(cfg.topics.joint_efforts))
        assert any(rig.commands(cfg.topics.thrusters)[-1][1].data)
        assert list(rig.commands(cfg.topics.joint_efforts)[-1][1].data) == [0.1, 0.2, 0.3, 0.4]
        assert node.stats.zero_commands == 0
        cmd.put(Command(robot=ROBOT, t_s=0.0, tau=tau, state_seq=0, step=1, mode="disarmed", armed=False))
        assert wait_for(lambda: len(rig.commands(cfg.topics.joint_efforts)) == 2)
        assert list(rig.commands(cfg.topics.thrusters)[-1][1].data) == [0.0] * 4
