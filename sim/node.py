"""The plant on the bus (``uvms sim``): the same pure step functions as the offline loop.

At each control sample k the node samples the sensors, publishes ``State`` (step k) and
``Truth``, takes the controller's ``Command`` and integrates the plant over one control period.

- **lockstep**: it waits for the command that answers step k before stepping (deterministic:
  the time series equals ``uvms run`` for the same scenario and seed). While it waits it sends
  the unanswered State again every ``RESEND_S`` (0.5 s): a State lost on its way (a plant frozen
  mid-send gives it to one peer, not to the controller) costs half a second, not the timeout;
  the controller answers a repeat with the Command it already sent (controller/node.py);
- **real time**: it is paced by the wall clock and applies the latest command.

Both wait up to ``FIRST_ANSWER_S`` (120 s) for the answer to the first state (a starting controller
compiles and warms up its law; nothing steps meanwhile). A lockstep wait counts only the time this
process ran: a plant stopped or starved and then resumed does not time out its answer at once.

Watchdog: when the command in hand is older than ``command_timeout_s`` (default
``COMMAND_TIMEOUT_S`` = 0.05 s, the rig adapter's setting: rig/node.py
``DEFAULT_COMMAND_TIMEOUT_S``, docs/rig.md) or comes from a disarmed or e-stopped controller (only
an armed "tracking", "breach-safe" or "approach" command drives it), the plant goes safe: zero
thrust and the joints braked (a damping torque ``-b qd`` up to the actuator limit, what a joint
brake does), and says so in an event. A command that is merely late (older than
``LATE_PERIODS`` control periods, younger than the timeout) is applied as a real rig's thruster
drivers hold their last set-point, and counted (``PlantNodeStats.late_commands``): one late
command is a status, not an alarm; only a sustained loss (the timeout) raises one (event severity
"alarm"). A disarmed or e-stopped controller is the pilot's choice: the safe state it causes is
an "info" event. A command with NaN never reaches an actuator (the codec drops it, bus/codec.py;
``plant_step`` zeroes one given directly). A command of the wrong length (another robot's: not
6 + n_joints efforts) is dropped as a bad message (bus/node.py ``ReportingNode.bad_message``:
counted, the 1st, 10th, 100th, ... said in a "warning" event naming the lengths and what to do):
the command in hand stays the last fitting one and ages, so the watchdog goes safe when only
wrong ones come.

Faults (docs/faults.md): the plant applies its scenario's thruster, joint and sensor faults as the
offline loop does, and says each one's start and end as an event of kind "fault". The link faults
(``link-delay``, ``link-loss``) act at this edge, on the State stream, with the offline loop's
rules and random stream (sim/faults.py ``link_at``, ``delayed``, ``link_stream``): a lost State is
not sent, a delayed one is the newest taken ``delay_s`` ago. In lockstep the plant then waits for
the answer to the State it sent, and holds the last command when it sent none (as offline: a
lockstep run with link faults equals ``uvms run``); in real time the commands simply stop coming
for a while, and the watchdog's rule above decides (late, then safe past the timeout).
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field, replace

import msgspec
import numpy as np

from uvms.bus.messages import EFFORT_MODES, Command, FaultsReply, FaultsRequest, Ops, State, Truth, tup
from uvms.bus.node import ReportingNode
from uvms.bus.session import BusConfig
from uvms.sim.current import current_world
from uvms.sim.faults import (LiveFaultError, delayed, end_plan, fault_form, fault_marks, fault_name, link_at,
                             link_stream, live_fault, merge_plans)
from uvms.sim.plant import PlantSetup, PlantState, plant_step, true_signals
from uvms.sim.sensors import measure

#: the faults a run may take live (the scenario's own list has the same bound, sim/faults.py)
MAX_LIVE_FAULTS = 64

#: s the plant waits for the answer to its first state (lockstep and real time) before it goes safe
FIRST_ANSWER_S = 120.0
#: s of one wait for a command: a wait that returns much later than asked means this process was
#: stopped or starved, and that time is added back to the controller's allowance
WAIT_CHUNK_S = 0.25
#: s (of this process's own waiting) before the State still unanswered is sent again, the same
#: message: a State can be lost on its way (a plant frozen mid-send gave it to one peer and not to
#: the controller, whose link then closed), and lockstep would otherwise wait out its timeout. The
#: controller answers a repeat with the Command it already sent (controller/node.py)
RESEND_S = 0.5
#: the Command modes whose (armed) effort the plant applies: the law, its safe behaviour, the
#: approach, the hold (bus/messages.py)
USABLE_MODES = EFFORT_MODES
#: round-trip times a plant keeps for its figures: the last 100 s at 1 kHz
RTT_KEEP = 100_000
#: joint brake damping of the safe state, N m s/rad (clipped at each joint's torque limit)
BRAKE_NMS = 2.0
#: the watchdog's default: no fresh command for this long makes the plant safe, s (the rig
#: adapter's own default, rig/node.py DEFAULT_COMMAND_TIMEOUT_S: the same rule on the rig and here)
COMMAND_TIMEOUT_S = 0.05
#: a command older than this many control periods (and younger than the timeout) is late: counted
LATE_PERIODS = 3.0


def wrong_length(n_values: int, n_joints: int) -> str:
    """What a command of ``n_values`` efforts to a plant of ``n_joints`` joints is, and what to do."""
    return (f"a command of {n_values} efforts, this plant takes {6 + n_joints} (6 body + {n_joints} joints): "
            "ignored (the watchdog makes the plant safe when no fitting command comes); start the "
            "controller with the plant's scenario (the same robot)")


def safe_command(setup: PlantSetup, x: np.ndarray, brake_Nms: float = BRAKE_NMS) -> np.ndarray:
    """The plant's own safe effort: no thrust, joints braked."""
    n = setup.model.n_joints
    qd = x[setup.model.layout.qjd]
    tau = np.zeros(6 + n)
    tau[6:] = np.clip(-brake_Nms * qd, -setup.model.joint_tau_max, setup.model.joint_tau_max)
    return tau


@dataclass
class PlantNodeStats:
    """What the node counted (for tests, benchmarks and the final report)."""

    steps: int = 0
    safe_steps: int = 0
    commands: int = 0
    stale_commands: int = 0  #: samples with no fresh command (beyond the timeout): safe
    late_commands: int = 0  #: samples whose command was late (LATE_PERIODS) but within the timeout
    lockstep_timeouts: int = 0
    resent_states: int = 0  #: States sent again while their answer was awaited (RESEND_S)
    link_lost: int = 0  #: States the link faults kept from the controller (lost, or nothing newer yet)
    deadline_misses: int = 0
    worst_late_s: float = 0.0  #: s, the largest deadline miss
    #: s, State published -> its Command in hand (lockstep), the last RTT_KEEP samples: an hour-long
    #: run must not keep one per sample (the soak found 44 B a sample, docs/faults.md "Soak")
    rtt_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=RTT_KEEP))
    events: list = field(default_factory=list)


class PlantNode:
    """One plant process's bus membership and loop (``run``)."""

    def __init__(self, setup: PlantSetup, rng: np.random.Generator, bus: BusConfig, *,
                 lockstep: bool = False, command_timeout_periods: float | None = None,
                 lockstep_timeout_s: float = 5.0, true_errors=None, max_speed: float | None = None,
                 link_seed: int = 0):
        self.setup = setup
        self.rng = rng
        self.lockstep = lockstep
        # lockstep only: at most this many simulated seconds per wall-clock second (None: as fast
        # as the commands come; a console watched at 1x, or a shared machine spared)
        self.max_speed = max_speed
        self.period = setup.control_period_s
        # the watchdog's timeout: given in control periods, else the rig's COMMAND_TIMEOUT_S
        self.command_timeout_s = (COMMAND_TIMEOUT_S if command_timeout_periods is None
                                  else command_timeout_periods * self.period)
        self.late_s = LATE_PERIODS * self.period
        self.lockstep_timeout_s = lockstep_timeout_s
        # callable(state) -> e (6,), from the composition root; with a ``use(Reference)`` it
        # follows the reference the controller accepted (topic active_reference)
        self.true_errors = true_errors
        self.stats = PlantNodeStats()
        self._cmd: Command | None = None
        self._cmd_wall = 0.0
        self._cmd_cv = threading.Condition()
        self._paused = False
        self._stop = threading.Event()
        self._safe = False
        self._lost = False  # safe for lack of commands (not by the controller's choice)
        # the plan's faults: their start and end said as events; the link faults act at this edge
        # (the State stream), as the offline loop's link does (uvms/loop.py, sim/faults.py)
        plan = setup.step.faults
        self._marks = fault_marks(plan, process=True)
        self._link_plan = plan if plan.links else None
        self._link_rng = link_stream(link_seed)
        self._link_history: list = []  # (t, State) sent through a delayed link
        # live faults (the ``faults`` queryable, the console): [fault entry of the plan, by]; the
        # loop takes a new plan at the start of a sample (``_take_faults``)
        self._base_plan = plan
        self._live: list[tuple] = []  # (one-fault plan, by)
        self._faults_lock = threading.Lock()
        self._new_plan = None  # (plan, what to say now, the live faults' ends) for the loop to take
        self._live_marks: list = []  # (time, text) of the live faults' ends still to say
        self._link_last_t = -np.inf  # the newest state time the controller was sent
        self._last_sent: State | None = None  # the last State published (sent again while unanswered)
        # events, bad-message and liveliness reports: the node base's (bus/node.py)
        self.node = ReportingNode(bus, source="plant", clock=lambda: self._t, log=self.stats.events)
        n = self.node
        self.pub_state = n.publisher("state", express=True)
        self.pub_truth = n.publisher("truth")
        n.subscribe("command", self._on_command)
        n.subscribe("ops", self._on_ops)
        n.queryable("faults", self._on_faults)
        if hasattr(true_errors, "use"):  # the truth's errors follow the reference in force
            n.subscribe("active_reference", true_errors.use, inline=False)
        n.declare_alive("plant")
        n.report_alive("controller")

    # -- callbacks (Zenoh's thread: never block) ------------------------------------------------

    def _on_command(self, cmd: Command) -> None:
        n = 6 + self.setup.model.n_joints
        if len(cmd.tau) != n:  # another robot's command: never applied, zeroed or padded
            self.node.bad_message("command", wrong_length(len(cmd.tau), self.setup.model.n_joints))
            return
        with self._cmd_cv:
            self._cmd = cmd
            self._cmd_wall = time.monotonic()
            self.stats.commands += 1
            self._cmd_cv.notify_all()

    def _on_ops(self, ops: Ops) -> None:
        if ops.op == "pause":
            self._paused = True
        elif ops.op == "resume":
            self._paused = False

    def _on_faults(self, req: FaultsRequest) -> FaultsReply:
        """The ``faults`` queryable: inject a fault now, clear the live ones (each ends now), list
        them. The table is checked by the scenario's rules (sim/faults.py ``live_fault``); the
        loop takes the new plan at its next sample and says the fault's start as an event."""
        t = self._t
        model = self.setup.model
        names = tuple(model.params.thrusters.names)
        reasons: list[str] = []
        with self._faults_lock:
            if req.op == "inject":
                if len(self._live) >= MAX_LIVE_FAULTS:
                    reasons.append(f"fault: {MAX_LIVE_FAULTS} faults injected live already; clear them first")
                else:
                    try:
                        _, one = live_fault(dict(req.fault), t, names, model.n_joints)
                    except LiveFaultError as e:
                        reasons.extend(e.reasons)
                    else:
                        self._live.append((one, req.by or "?"))
                        self._replan(t, [(t, f"fault {fault_name(_entry(one))} injected live by "
                                             f"{req.by or '?'} at t = {t:.3f} s" + _until(_entry(one)))])
            elif req.op == "clear":
                on = [(i, p) for i, (p, _) in enumerate(self._live) if _entry(p).t1_s > t]
                for i, p in on:
                    self._live[i] = (end_plan(p, t), self._live[i][1])
                if on:
                    self._replan(t, [(t, f"fault {fault_name(_entry(p))} cleared by {req.by or '?'} at t = {t:.3f} s")
                                     for _, p in on])
            live = [_live_line(p, by, t) for p, by in self._live]
        form = ""
        if req.op == "list":
            import json

            form = json.dumps(fault_form(names, model.n_joints))
        return FaultsReply(robot=self.node.robot, t_s=t, accepted=not reasons, reasons=reasons, live=live,
                           t_plant_s=t, form=form)

    def _replan(self, t: float, said: list) -> None:
        """(under the lock) The plan of the scenario's faults and the live ones, for the loop."""
        plan = self._base_plan
        for p, _ in self._live:
            plan = merge_plans(plan, p)
        ends = [(_entry(p).t1_s, f"fault {fault_name(_entry(p))} ends at t = {_entry(p).t1_s:.3f} s")
                for p, _ in self._live if t < _entry(p).t1_s < np.inf]
        before = self._new_plan[1] if self._new_plan is not None else []  # not yet taken: still to say
        self._new_plan = (plan, before + said, ends)

    def _take_faults(self) -> None:
        """(the loop) Take the plan the ``faults`` queryable made, if any: every later step,
        measurement and State uses it."""
        with self._faults_lock:
            new, self._new_plan = self._new_plan, None
        if new is None:
            return
        plan, said, ends = new
        s = self.setup
        self.setup = replace(s, step=replace(s.step, faults=plan), noise=replace(s.noise, faults=plan))
        self._link_plan = plan if plan.links else None
        for _, text in said:
            self.event("fault", "warning", text)
        self._live_marks = sorted(ends, key=lambda m: m[0])  # a clear moves them: all made again

    def event(self, kind: str, severity: str, text: str) -> None:
        """An event from the plant, at its simulated time (never raises)."""
        self.node.event(kind, severity, text)

    # -- the loop -----------------------------------------------------------------------------------

    _t = 0.0

    def stop(self) -> None:
        self._stop.set()
        with self._cmd_cv:
            self._cmd_cv.notify_all()

    def close(self) -> None:
        self.node.close()

    def _publish(self, k: int, st: PlantState, meas, true) -> int | None:
        """Publish sample k's State (through the link's faults) and Truth; returns the step of the
        State sent, None when the link lost it (or has nothing newer than it last sent)."""
        msg = State(
            robot=self.node.robot, t_s=st.t_s, seq=0, step=k,
            p_world_vehicle_m=tup(meas.p_world_vehicle_m), q_world_vehicle=tup(meas.q_world_vehicle),
            nu_body=tup(meas.nu_body), q_joints_rad=tup(meas.q_joints_rad),
            qd_joints_radps=tup(meas.qd_joints_radps), f_meas_N=float(meas.f_meas_N),
            f_cells_N=None if meas.f_cells_N is None else tup(meas.f_cells_N))
        if self._link_plan is not None and k > 0:  # as offline: from the controller's second step on
            delay_s, loss = link_at(self._link_plan, st.t_s)
            self._link_history.append((st.t_s, msg))
            late = delayed(self._link_history, st.t_s, delay_s)
            if (loss > 0.0 and self._link_rng.random() < loss) or late.t_s <= self._link_last_t:
                late = None
                self.stats.link_lost += 1
            msg = late
        sent = None
        if msg is not None:
            self._link_last_t = msg.t_s
            self._last_sent = msgspec.structs.replace(msg, seq=self.pub_state.next_seq())
            self.pub_state.put(self._last_sent)
            sent = msg.step
        e = self.true_errors(st) if self.true_errors is not None else np.zeros(6)
        vc, _ = current_world(st.t_s, self.setup.current, st.current)
        thr = self.setup.model.layout.thr
        self.pub_truth.put(Truth(
            robot=self.node.robot, t_s=st.t_s, seq=self.pub_truth.next_seq(),
            f_true_N=float(st.contact[0]), p_world_tool_m=tup(st.contact[4:7]), e_true=tup(e),
            u_thrust_N=tup(st.x[thr]), current_world_mps=tup(vc), sample=k))
        return sent

    def _command_for(self, k: int, st: PlantState, want: int | None = -1) -> np.ndarray:
        """The effort to apply over sample k (waits in lockstep); the safe effort if none is fit.
        ``want``: the step of the State sent for it (-1: k's own; None: the link lost it, and in
        lockstep the plant holds the last command, as offline)."""
        want = k if want == -1 else want
        if self.lockstep and want is None and k > 0 and self._cmd is not None:
            cmd = self._cmd  # the link lost the state: hold the last command
            if cmd.armed and cmd.mode in USABLE_MODES:
                return np.asarray(cmd.tau, dtype=float)
            self.stats.safe_steps += 1
            return safe_command(self.setup, st.x)
        if want is None:
            want = k
        # the first answer may take a starting controller's compile and warm-up (tens of seconds on a
        # fresh clone of a busy machine); nothing steps meanwhile, so waiting is safe
        deadline = time.monotonic() + (FIRST_ANSWER_S if k == 0 else self.lockstep_timeout_s)
        resend = time.monotonic() + RESEND_S
        with self._cmd_cv:
            if self.lockstep or k == 0:  # real time too waits for the very first answer
                while not self._stop.is_set() and (self._cmd is None or self._cmd.step < want):
                    now = time.monotonic()
                    left = deadline - now
                    if left <= 0:
                        self.stats.lockstep_timeouts += 1
                        break
                    chunk = min(left, WAIT_CHUNK_S, max(resend - now, 1e-3))
                    self._cmd_cv.wait(chunk)
                    # time this process did not run (stopped, starved) is not the controller's:
                    # a plant resumed after a stall does not time out its answer at once
                    overslept = time.monotonic() - now - chunk
                    if overslept > WAIT_CHUNK_S:
                        deadline += overslept
                        resend += overslept
                    last = self._last_sent
                    if (time.monotonic() >= resend and last is not None and last.step == want
                            and (self._cmd is None or self._cmd.step < want)):
                        resend = time.monotonic() + RESEND_S
                        self.stats.resent_states += 1
                        self._cmd_cv.release()  # never publish holding the lock the command callback takes
                        try:
                            self.pub_state.put(last)
                        finally:
                            self._cmd_cv.acquire()
            cmd, age = self._cmd, time.monotonic() - self._cmd_wall
        fresh = cmd is not None and (cmd.step == want if self.lockstep or k == 0
                                     else age <= self.command_timeout_s)
        if cmd is not None and not fresh and not self.lockstep:
            self.stats.stale_commands += 1
        elif fresh and not self.lockstep and k > 0 and age > self.late_s:
            self.stats.late_commands += 1
        usable = fresh and cmd.armed and cmd.mode in USABLE_MODES
        said = False
        if fresh and self._lost:  # commands again (whether they drive it or not): the loss is over
            self._lost, said = False, True
            self.event("watchdog", "info", f"commands resumed at t = {st.t_s:.3f} s"
                       + ("" if usable else f" (controller {cmd.mode}: the plant stays safe)"))
        if usable:
            if self._safe:
                self._safe = False
                if not said:
                    self.event("watchdog", "info", f"commands resumed at t = {st.t_s:.3f} s")
            return np.asarray(cmd.tau, dtype=float)
        # lockstep waits for this sample's own command (its step), real time for a recent one
        wait_s = FIRST_ANSWER_S if k == 0 else self.lockstep_timeout_s
        why = ("no command" if cmd is None else
               f"controller {cmd.mode}" if fresh else
               f"no command for sample {k} within {wait_s:g} s (the last one answered sample {cmd.step})"
               if self.lockstep or k == 0 else
               f"no command for {age * 1e3:.1f} ms (limit {self.command_timeout_s * 1e3:.1f} ms)")
        if not fresh and not self._lost:
            self._lost = True
            if self._safe:  # safe by the controller's choice so far; now its commands stopped too
                self.event("watchdog", "alarm", f"plant safe at t = {st.t_s:.3f} s: {why}: zero thrust, "
                                                "joints braked: check that the controller runs")
        if not self._safe:
            self._safe = True
            # the controller's own choice (disarmed, e-stop) is a status; no command is an alarm
            chosen = cmd is not None and fresh
            self.event("watchdog", "info" if chosen else "alarm",
                       f"plant safe at t = {st.t_s:.3f} s: {why}: zero thrust, joints braked"
                       + ("" if chosen else ": check that the controller runs"))
        self.stats.safe_steps += 1
        return safe_command(self.setup, st.x)

    def wait_for_controller(self, timeout_s: float = 10.0) -> bool:
        """Wait until a controller is alive and subscribed to our state (a State published before
        that is lost, and in lockstep the plant would then wait for its command in vain)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if self.node.is_alive("controller") and self.pub_state.matching:
                return True
            time.sleep(0.005)
        return False

    def warm_up(self) -> None:
        """One throwaway sample (sensors, step) before the clock starts: the first call of the
        compiled kernels loads them (30 ms here), which would be the loop's first deadline miss."""
        s, rng = self.setup, np.random.default_rng(0)
        true = true_signals(s.model, s.state0)
        measure(true, s.sensor_kind, s.noise, s.loadcells, s.sensor_state0, self.period, rng)
        plant_step(s.model, s.state0, safe_command(s, s.state0.x), s.step, s.current, rng)

    def run(self, n_samples: int, spin_s: float = 3e-4) -> PlantState:
        """Run ``n_samples`` control samples (or until ``stop()``); returns the final state.
        ``spin_s``: in real time, how long before each period's start to stop sleeping and spin
        (a sleep overshoots by its wake-up latency: ~0.1 ms at normal priority, ~0.04 ms at
        SCHED_FIFO here, see bus/sched.py)."""
        s = self.setup
        st, sst = s.state0, s.sensor_state0
        self.warm_up()
        wall_next = time.monotonic()
        k = 0
        while k < n_samples and not self._stop.is_set():
            if self._paused:
                time.sleep(self.period)
                wall_next = time.monotonic()
                continue
            self._t = st.t_s
            true = true_signals(s.model, st)
            meas, sst = measure(true, s.sensor_kind, s.noise, s.loadcells, sst, self.period,
                                self.rng)
            if self._new_plan is not None:
                self._take_faults()
                s = self.setup
            while self._marks and self._marks[0][0] <= st.t_s + 1e-9:
                self.event("fault", "warning", self._marks.pop(0)[1])
            while self._live_marks and self._live_marks[0][0] <= st.t_s + 1e-9:
                self.event("fault", "warning", self._live_marks.pop(0)[1])
            t_pub = time.perf_counter()
            sent = self._publish(k, st, meas, true)
            tau = self._command_for(k, st, sent)
            if self.lockstep and sent is not None:
                self.stats.rtt_s.append(time.perf_counter() - t_pub)
            if k == 0:
                wall_next = time.monotonic()  # the clock starts with the first answered sample
            if k == n_samples - 1:
                k += 1
                break
            st = plant_step(s.model, st, tau, s.step, s.current, self.rng)
            k += 1
            self.stats.steps = k
            if self.lockstep and self.max_speed:
                wall_next += self.period / self.max_speed
                ahead = wall_next - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
                elif -ahead > self.period / self.max_speed:
                    wall_next = time.monotonic()  # slower than the cap: no catching up
            if not self.lockstep:
                wall_next += self.period
                late = time.monotonic() - wall_next
                if late > 0:  # this sample overran its period: a deadline miss
                    self.stats.deadline_misses += 1
                    self.stats.worst_late_s = max(self.stats.worst_late_s, late)
                    if late > self.period:
                        wall_next = time.monotonic()  # do not try to catch up a backlog
                else:
                    _sleep_until(wall_next, spin_s)
        self.stats.steps = k
        return st


def _entry(plan):
    """The one fault of a live fault's plan (sim/faults.py ``live_fault``)."""
    for fam in (plan.thrusters, plan.joints, plan.sensors, plan.links, plan.restarts):
        if fam:
            return fam[0]
    raise ValueError("an empty live fault plan")


def _until(f) -> str:
    return f", until t = {f.t1_s:.3f} s" if np.isfinite(f.t1_s) else ", until cleared"


def _live_line(plan, by: str, t_now: float) -> str:
    """One live fault as the console lists it."""
    f = _entry(plan)
    state = ("on" if f.t0_s <= t_now < f.t1_s else "ended")
    span = (f"from t = {f.t0_s:.3f} s" + (f" to t = {f.t1_s:.3f} s" if np.isfinite(f.t1_s) else ", until cleared"))
    return f"{fault_name(f)} {span} ({state}; injected by {by})"


def _sleep_until(t_wall: float, spin_s: float) -> None:
    """Sleep, then spin the last ``spin_s`` (time.sleep alone wakes up late by its latency)."""
    left = t_wall - time.monotonic()
    if left > spin_s:
        time.sleep(left - spin_s)
    while time.monotonic() < t_wall:
        pass
