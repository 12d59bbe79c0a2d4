"""Composition of the bus processes: ``uvms sim``, ``uvms controller`` and ``uvms up``.

The nodes (``sim.node``, ``controller.node``) wrap the very step functions of the offline loop;
this module builds them from a scenario, exactly as ``uvms run`` does, so that a lockstep run
over the bus equals the offline run for the same scenario and seed.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uvms.bus.session import BusConfig, BusNode
from uvms.bus.signals import on_stop_signals
from uvms.compose import plant_from_scenario
from uvms.controller.kinematics import robot_description
from uvms.controller.references import compile_reference
from uvms.loop import controller_tau_max
from uvms.runner import law_from_settings
from uvms.sim.dynamics import build_model
from uvms.sim.presets import preset
from uvms.verdict import true_errors


class TrueErrors:
    """e(t) of eq. 8 from the plant's truth (for the Truth topic), as the offline loop logs it:
    ``e_true(plant_state)``, against the scenario's reference until ``use(reference)`` gives the
    one the controller accepted (its ``active_reference`` topic; called on a bus thread)."""

    def __init__(self, scenario):
        self.kin, _ = robot_description(scenario.robot.preset)
        self.ref_fn = compile_reference(scenario.reference)

    def use(self, msg) -> None:
        from uvms.controller.node import reference_from_message

        try:
            _, fn = reference_from_message(msg)
        except ValueError:  # the controller accepted it, so this cannot happen; keep the last
            return
        self.ref_fn = fn  # one reference swap: the plant's loop reads either the old or the new

    def __call__(self, st) -> np.ndarray:
        ref = self.ref_fn(st.t_s)
        e, _ = true_errors(st.x, st.contact, [ref.f_d_N], ref.p_d_m, ref.R_world_desired,
                           self.kin, self.kin.n_joints)
        return e[0]


def true_error_function(scenario) -> TrueErrors:
    """The plant's true errors for ``scenario`` (see :class:`TrueErrors`)."""
    return TrueErrors(scenario)


class ScenarioPlant:
    """The plant of ``scenario`` as the stand-in rig drives it (rig/standin.py ``StandinPlant``):
    the offline loop's ``true_signals`` / ``measure`` / ``plant_step``, one rng seeded by the
    scenario (the rig package never imports the plant: it is given this)."""

    def __init__(self, scenario):
        self.name = scenario.name
        self.rng = np.random.default_rng(scenario.seed)
        self.setup = plant_from_scenario(scenario, self.rng)
        self.n_joints = self.setup.model.n_joints
        self.period_s = self.setup.control_period_s
        self.n_samples = int(round(scenario.duration_s / self.period_s)) + 1
        self.true_errors = true_error_function(scenario)
        self.state, self._sensor_state = self.setup.state0, self.setup.sensor_state0

    def use_reference(self, msg) -> None:
        self.true_errors.use(msg)

    def sample(self):
        from uvms.sim.plant import true_signals
        from uvms.sim.sensors import measure

        s = self.setup
        true = true_signals(s.model, self.state)
        meas, self._sensor_state = measure(true, s.sensor_kind, s.noise, s.loadcells, self._sensor_state,
                                           self.period_s, self.rng)
        return meas, float(true.f_contact_N)

    def truth(self) -> dict:
        from uvms.sim.current import current_world

        s, st = self.setup, self.state
        vc, _ = current_world(st.t_s, s.current, st.current)
        return {"f_true_N": float(st.contact[0]), "p_world_tool_m": st.contact[4:7],
                "e_true": self.true_errors(st), "u_thrust_N": st.x[s.model.layout.thr],
                "current_world_mps": vc}

    def step(self, tau) -> None:
        from uvms.sim.plant import plant_step

        s = self.setup
        self.state = plant_step(s.model, self.state, tau, s.step, s.current, self.rng)

    def hold(self) -> None:
        import dataclasses

        self.state = dataclasses.replace(self.state, t_s=self.state.t_s + self.period_s)


class RawScenarioPlant(ScenarioPlant):
    """The scenario's plant with its sensor suite (``sensors.preset`` other than "ideal"), for the
    stand-in of a rig whose navigation is raw (docs/rig.md section 8): its ``sense()`` gives the
    suite's samples once per control period, as the offline loop's (uvms/runner.py
    ``sensing_for``)."""

    def __init__(self, scenario):
        super().__init__(scenario)
        from uvms.runner import sensing_for

        got = sensing_for(scenario, self.setup)
        if got is None:
            raise ValueError('sensors.preset: the raw navigation needs real sensors, got "ideal": '
                             'set sensors.preset = "tank-2017" (or another preset)')
        self.suite = got[0]

    def sense(self):
        from uvms.sim.plant import true_signals

        true = true_signals(self.setup.model, self.state)
        return self.suite.sample(self.state.t_s, true), true


def rig_estimator(params: dict, n_joints: int):
    """The rig adapter's state estimator (rig/navigation.py ``EstimatorFactory``): the
    controller's (controller/estimator.py) with the rig's figures (the rig package may not import
    the controller: the composition root hands it in)."""
    from uvms.controller.estimator import EstimatorParams, StateEstimator

    return StateEstimator(EstimatorParams(**params), n_joints)


def plant_node(scenario, bus: BusConfig, lockstep: bool, command_timeout_periods: float | None = None,
               max_speed: float | None = None):
    from uvms.sim.node import PlantNode

    rng = np.random.default_rng(scenario.seed)
    setup = plant_from_scenario(scenario, rng)
    return PlantNode(setup, rng, bus, lockstep=lockstep, max_speed=max_speed,
                     command_timeout_periods=command_timeout_periods,
                     true_errors=true_error_function(scenario), link_seed=scenario.seed)


def controller_node(scenario, bus: BusConfig, arm: bool, telemetry_every: int = 10,
                    pilot_timeout_s: float | None = None, stale_after_s: float = 0.1):
    from uvms.controller.node import ControllerNode

    _, vd = robot_description(scenario.robot.preset)
    # the actuator limits are the rig's (here: the preset's thrusters and joints), as offline
    tau_max = controller_tau_max(build_model(preset(scenario.robot.preset)), vd)
    return ControllerNode(scenario.controller_settings(), lambda s: law_from_settings(s, tau_max),
                          bus, arm=arm, telemetry_every=telemetry_every, pilot_timeout_s=pilot_timeout_s,
                          stale_after_s=stale_after_s)


def console_description(scenario, robot: str = "uvms") -> dict:
    """What the console (server/, which imports neither sim nor controller) needs to draw and
    label the robot: the arm's DH rows, hull, thrusters, panel, limits, dofs, the reference."""
    from uvms.loop import vehicle_wrench_limits
    from uvms.core.channels import dof_names
    from uvms.sim.urdf import panel_urdf, robot_urdf

    kin, vd = robot_description(scenario.robot.preset)
    model = build_model(preset(scenario.robot.preset))
    P, thr = model.params, model.params.thrusters
    return {
        "robot": robot, "scenario": scenario.name, "preset": scenario.robot.preset,
        "control_period_s": scenario.timing.control_period_s,
        "hull_m": [P.vehicle.length_m, P.vehicle.width_m, P.vehicle.height_m],
        "arm": {"dh": kin.dh.tolist(), "r_body_arm0_m": kin.r_body_arm0_m.tolist(),
                "R_body_arm0": kin.R_body_arm0.tolist(), "q_min_rad": kin.q_min_rad.tolist(),
                "q_max_rad": kin.q_max_rad.tolist(),
                "link_diameter_m": float(P.arm.links[0].diameter_m) if kin.n_joints else 0.06},
        "thrusters": {"positions_body_m": np.asarray(thr.positions_body_m).tolist(),
                      "directions_body": np.asarray(thr.directions_body).tolist(),
                      "thrust_max_N": np.asarray(thr.thrust_max_N).tolist()},
        "panel": {"x_m": float(P.contact.panel_x_m), "size_m": [1.0, 1.0], "center_yz_m": [0.0, 0.0]},
        "force_min_N": scenario.performance.force_min_N, "force_max_N": scenario.performance.force_max_N,
        "dofs": dof_names(len(vd) + kin.n_joints, kin.n_joints, vd), "vehicle_dofs": list(vd),
        "tau_max": np.r_[vehicle_wrench_limits(model), model.joint_tau_max].tolist(),
        "reference": scenario.reference.model_dump(mode="json"),
        "urdf": robot_urdf(P),
        "panel_urdf": panel_urdf(P, size_m=(1.0, 1.0), center_yz_m=(0.0, 0.0)),
    }


def n_samples_of(scenario) -> int:
    return int(round(scenario.duration_s / scenario.timing.control_period_s)) + 1


def _schedule(who: str, rt_priority: int | None, cpus: set[int] | None):
    """Enter the process's scheduling (bus/sched.py) before its session opens, so that Zenoh's
    threads inherit it; a refusal is said once on stderr, with what to do."""
    from uvms.bus.sched import enter

    got = enter(rt_priority, cpus, who)
    if got.note:
        print(got.note, file=sys.stderr, flush=True)
    return got


def run_plant(scenario, bus: BusConfig, lockstep: bool, timeout_periods: float | None,
              rt_priority: int | None = None, cpus: set[int] | None = None,
              max_speed: float | None = None) -> int:
    """``uvms sim``: the plant process. ``rt_priority``/``cpus``: its scheduling (bus/sched.py);
    in real time the loop spins the end of each period (bus.sched.spin_s). ``max_speed``
    (lockstep): at most that many simulated seconds per second."""
    from uvms.bus.sched import freeze_heap, spin_s

    sched = _schedule("plant", rt_priority, cpus)
    node = plant_node(scenario, bus, lockstep, timeout_periods, max_speed)
    on_stop_signals(node.stop)
    try:
        if not node.wait_for_controller(timeout_s=10.0):
            print("plant: no controller after 10 s; starting anyway (the watchdog keeps the plant safe)",
                  file=sys.stderr, flush=True)
        freeze_heap()
        node.run(n_samples_of(scenario), spin_s=spin_s())
        # an orderly end, said on the bus: the console does not take it for a lost plant
        node.node.event("lifecycle", "info", f"plant stopped at t = {node._t:.3f} s "
                        f"({'asked to stop' if node._stop.is_set() else 'end of the scenario'})")
        s = node.stats
        worst = f", worst {s.worst_late_s * 1e3:.3f} ms late" if s.deadline_misses else ""
        print(f"plant: {s.steps} samples, {s.safe_steps} safe, {s.commands} commands, "
              f"{s.deadline_misses} deadline misses{worst}, {s.late_commands} late commands (applied), "
              f"{s.stale_commands} samples without a command (safe) ({sched.describe()})",
              flush=True)
    finally:
        node.close()
    return 0


def run_controller(scenario, bus: BusConfig, arm: bool, telemetry_every: int,
                   pilot_timeout_s: float | None = None, rt_priority: int | None = None,
                   cpus: set[int] | None = None, stale_after_s: float = 0.1) -> int:
    """``uvms controller``: the controller process; ``rt_priority``/``cpus`` as for the plant."""
    from uvms.bus.sched import freeze_heap

    sched = _schedule("controller", rt_priority, cpus)
    node = controller_node(scenario, bus, arm, telemetry_every, pilot_timeout_s, stale_after_s)
    done = threading.Event()
    on_stop_signals(done.set)
    node.start()  # warms the law up first
    freeze_heap()
    try:
        while not done.wait(0.2):
            pass
    finally:
        # an orderly stop, said on the bus: the console does not take it for a lost controller
        node.node.event("lifecycle", "info", "controller stopped (asked to stop)")
        node.close()
        s = node.stats
        print(f"controller: {s.states} states answered, {s.telemetry} telemetry ({sched.describe()})", flush=True)
    return 0


def _forward_console(out, stream, started: threading.Event, seen: dict | None = None) -> None:
    """Forward the console server's stdout: its first-start line (the one-time admin password)
    as it is, its "uvms console: http://..." line as the console's address once it listens
    (kept in ``seen["url"]``), and every later line."""
    for line in out:
        line = line.rstrip("\n")
        if line.startswith(("uvms console: http://", "uvms console: https://")):  # https: --certfile
            url = line.split(": ", 1)[1]
            if seen is not None:
                seen["url"] = url
            print(f"uvms up: console at {url}", file=stream, flush=True)
            started.set()
        elif line:
            print(line, file=stream, flush=True)
    started.set()  # the server ended before listening: do not wait for it


def print_event(e, stream) -> None:
    """One bus event on the terminal of ``uvms up``: the console's alarms (kind "alarm", source
    "server") as ``ALARM`` lines, everything else as an event line (a process's own severity is
    its word, not an alarm: the console decides what is one, server/alarms.py)."""
    if e.source == "server" and e.kind == "alarm":
        tag = "ALARM" if e.severity == "alarm" else "alarm"
        print(f"  [{tag}] {e.text}", file=stream, flush=True)
    else:
        print(f"  [event] {e.source}: {e.text}", file=stream, flush=True)


def status_line(tel, tr) -> str:
    """One status line of ``uvms up`` from the last Telemetry and Truth (``tr`` may be None)."""
    f = f"f = {tr.f_true_N:.3f} N" if tr is not None else ""
    return (f"  t = {tel.t_s:7.2f} s  {tel.controller_state:<11} {f}  "
            f"e_y = {tel.e[1] * 1e3:+.1f} mm  e_z = {tel.e[2] * 1e3:+.1f} mm  "
            f"loop {tel.loop_rate_hz:.0f} Hz")


def supervised_child() -> None:
    """What `uvms up` starts runs in its own process group, so that a terminal's Ctrl-C (sent to
    the whole foreground group, once per press) reaches `uvms up` alone, which stops each process
    once and in order. A second press then no longer kills processes that are already closing.
    Should `uvms up` itself die, Linux sends them SIGTERM (PR_SET_PDEATHSIG), so no orphan keeps
    running."""
    os.setpgid(0, 0)
    try:
        import ctypes
        import ctypes.util

        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").prctl(1, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the process group alone
        pass


def console_command(desc: dict, port: int, busargs: Sequence[str], users_file: str | Path | None = None,
                    console_args: Sequence[str] = (), realtime: bool = True) -> list[str]:
    """The console server's command line as ``up`` starts it: the robot description, the port,
    the bus flags, the users file and ``console_args`` (its security flags, from ``uvms up``).
    ``realtime`` False (the loops at normal priority): the console yields to them (nice 10,
    bus/sched.py), whatever this machine would allow."""
    from uvms.bus.sched import CONSOLE_NICE_SHARED

    nice = [] if realtime else ["--nice", str(CONSOLE_NICE_SHARED)]
    return [sys.executable, "-m", "uvms.server", "--description", json.dumps(desc), "--port", str(port),
            *busargs, *(["--users", str(users_file)] if users_file else []), *nice, *console_args]


def stop_processes(procs, timeout_s: float = 10.0) -> None:
    """Stop child processes cleanly: SIGINT to each one still running, in the order given (a
    process's own shutdown: the plant goes safe, the console closes its recording), then wait up
    to ``timeout_s`` for each and kill one that has not ended by then."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class RestartDesk:
    """The supervisor's live controller restarts (``uvms up``'s ``process_faults`` queryable, the
    console's Faults card): a request is checked by the scenario's rules (sim/faults.py
    ``live_restart``) and waits here for ``up``'s loop, which kills the controller and starts it
    again. One at a time; the answer's ``live`` lists what was asked, oldest first."""

    #: at most this many live restarts per run (as the plant's MAX_LIVE_FAULTS)
    MAX = 64

    def __init__(self, robot: str, clock) -> None:
        self.robot, self.clock = robot, clock
        self.lock = threading.Lock()
        self.pending: tuple[float, str] | None = None  # (down_s, by), for the loop to take
        self.down = False  # set by the loop while the controller is down
        self.lines: list[str] = []

    def take(self) -> tuple[float, str] | None:
        """(the loop) The restart asked for, if any: the desk counts the controller down from now."""
        with self.lock:
            asked, self.pending = self.pending, None
            self.down = self.down or asked is not None
            return asked

    def on_query(self, req):
        """(Zenoh's thread: no blocking) inject: ask for a restart; list: the form and the lines;
        clear: nothing to end (a restart is over when the controller is back)."""
        from uvms.bus.messages import FaultsReply
        from uvms.sim.faults import LiveFaultError, fault_form, live_restart

        t = self.clock()
        reasons: list[str] = []
        if req.op == "inject":
            try:
                f = live_restart(dict(req.fault))
            except LiveFaultError as e:
                reasons.extend(e.reasons)
            else:
                with self.lock:
                    if self.pending is not None or self.down:
                        reasons.append("fault: the controller is being restarted already; wait until it is back "
                                       "(its event says so)")
                    elif len(self.lines) >= self.MAX:
                        reasons.append(f"fault: {self.MAX} controller restarts asked for in this run already")
                    else:
                        by = req.by or "?"
                        self.pending = (f.duration_s, by)
                        self.lines.append(f"controller-restart asked by {by} at t = {t:.3f} s: "
                                          f"down {f.duration_s:g} s, then started again disarmed")
        with self.lock:
            lines = list(self.lines)
        form = json.dumps(fault_form((), kinds=("controller-restart",))) if req.op == "list" else ""
        return FaultsReply(robot=self.robot, t_s=t, accepted=not reasons, reasons=reasons, live=lines,
                           t_plant_s=t, form=form)


def up(scenario_ref: str, sets: list[str], bus: BusConfig, lockstep: bool, duration: float | None,
       status_every_s: float = 1.0, stream=sys.stdout, users_file: str | None = None,
       realtime: bool = True, demo: bool = False, console_start_s: float = 120.0,
       console_args: Sequence[str] = ()) -> int:
    """The embedded default: plant and controller as processes on loopback, watched from here.

    This process listens on the rendezvous endpoint; the children connect to it. Ctrl-C (or the
    end of the scenario) stops everything; no process is left behind. ``realtime``: the plant and
    the controller ask for SCHED_FIFO (bus/sched.py; False: normal priority). The console's address is
    printed once its server listens (with, on a first start, the one-time admin password it made
    for ``users_file``).

    Nothing arms at start: arming is a pilot's act (the controller starts disarmed). The console
    starts before the plant, so that it sees the run from its first sample. ``demo``: a demo pilot
    (``uvms.demo``, the console user "demo") takes control through the console, arms once the
    plant runs and hands control to the first operator who asks. ``console_args``: more of the
    console's flags (its security flags, server/main.py ``security_argv``), handed on as they are.
    """
    from uvms.bus.session import DEFAULT_ENDPOINT, free_port

    if bus.listen == (DEFAULT_ENDPOINT,) and bus.connect == (DEFAULT_ENDPOINT,) and bus.config_file is None:
        # the embedded default: a private rendezvous on a free loopback port, so that two
        # `uvms up` (or a stray peer on 7447) never cross-talk
        bus = BusConfig.local(free_port(), robot=bus.robot)
    exe = Path(sys.executable).with_name("uvms")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "uvms.cli"]
    common = ["--scenario", scenario_ref]
    for s in sets or ():
        common += ["--set", s]
    if duration is not None:
        common += ["--duration", repr(duration)]
    if not realtime:
        common += ["--rt-priority", "off"]
    ep = bus.listen[0]
    busargs = ["--connect", ep, "--listen", ep.rsplit(":", 1)[0] + ":0", "--robot", bus.robot]
    watcher = BusNode(bus)
    last = {"tel": None, "truth": None}
    events: list = []
    tel_wall = [time.monotonic()]  # when the last Telemetry came (a silent controller is said)

    def on_telemetry(m) -> None:
        last["tel"] = m
        tel_wall[0] = time.monotonic()

    watcher.subscribe("telemetry", on_telemetry)
    watcher.subscribe("truth", lambda m: last.__setitem__("truth", m))
    watcher.subscribe("events", lambda m: events.append(m))
    desk = RestartDesk(bus.robot, lambda: last["truth"].t_s if last["truth"] is not None else 0.0)
    watcher.queryable("process_faults", desk.on_query)
    ctrl_back = threading.Event()  # a controller's token appeared (a restarted one is back)
    watcher.watch_alive("controller", lambda _r, alive: ctrl_back.set() if alive else None)
    watcher.declare_alive("server")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs = []
    stopping = threading.Event()
    on_stop_signals(stopping.set)
    pilot = None
    demo_made = False
    say = lambda text: print(f"uvms up: {text}", file=stream, flush=True)  # noqa: E731
    pub_events = watcher.publisher("events")

    def tell(text: str) -> None:
        """Said here and as a bus event (the console's Events, the recording)."""
        say(text)
        try:
            from uvms.bus.messages import Event

            t = last["truth"].t_s if last["truth"] is not None else 0.0
            pub_events.put(Event(robot=bus.robot, t_s=t, seq=pub_events.next_seq(), kind="fault",
                                 severity="warning", text=text, source="supervisor"))
        except Exception as e:  # an event must never stop the supervisor
            say(f"(the event was not sent: {e})")
    try:
        procs.append(subprocess.Popen(cmd + ["controller", *common, *busargs], env=env,
                                      preexec_fn=supervised_child))
        watcher.wait_for_peers(1, timeout_s=10.0)
        # the console (server/, its own process): port 8765, or any free one when taken
        from uvms.scenario import load_scenario, parse_sets, with_overrides

        resolved = with_overrides(load_scenario(scenario_ref), parse_sets(sets))
        desc = console_description(resolved, bus.robot)
        # [[faults]] kind = "controller-restart" (sim/faults.py, docs/faults.md): this process
        # kills the controller at start_s of plant time and starts it again duration_s later
        restarts = sorted((f.start_s, f.duration_s) for f in resolved.faults if f.kind == "controller-restart")
        with socket.socket() as probe:
            port = 8765 if probe.connect_ex(("127.0.0.1", 8765)) != 0 else free_port()
        console = subprocess.Popen(console_command(desc, port, busargs, users_file, console_args, realtime),
                                   env=env, stdout=subprocess.PIPE, text=True, preexec_fn=supervised_child)
        procs.append(console)
        listening = threading.Event()
        seen: dict = {}
        threading.Thread(target=_forward_console, args=(console.stdout, stream, listening, seen), daemon=True,
                         name="console-stdout").start()
        if not listening.wait(console_start_s) or stopping.is_set():
            say(f"the console did not listen within {console_start_s:g} s; the plant starts without it"
                + (" (the demo pilot starts once it listens)" if demo else ""))

        def start_demo():
            from uvms.demo import DemoPilot, demo_account

            password, made = demo_account(Path(users_file) if users_file else None)
            p = DemoPilot(seen["url"], password, say)
            p.start()
            return p, made

        if demo and "url" in seen and not stopping.is_set():
            pilot, demo_made = start_demo()
        elif not demo:
            say("nothing is armed: log in, Take control and hold ARM (or start with --demo for a demo pilot)")
        plant = subprocess.Popen(cmd + ["sim", *common, *busargs] + (["--lockstep"] if lockstep else []),
                                 env=env, preexec_fn=supervised_child)
        procs.append(plant)
        say(f"plant and controller on {ep} (robot {bus.robot}); Ctrl-C stops")
        t_last = 0.0
        ctrl_cmd = cmd + ["controller", *common, *busargs]
        down_until = None  # wall time at which a killed controller starts again
        starting = False  # started again, not yet on the bus
        while not stopping.is_set() and plant.poll() is None:
            time.sleep(0.05)
            if demo and pilot is None and "url" in seen:  # a console that listened late
                pilot, demo_made = start_demo()
            t_plant = last["truth"].t_s if last["truth"] is not None else 0.0
            asked = desk.take() if down_until is None else None  # a live restart (the console)
            if asked is None and restarts and down_until is None and t_plant >= restarts[0][0]:
                asked = (restarts.pop(0)[1], "the scenario")
            if asked is not None:
                down_s, by = asked
                with desk.lock:
                    desk.down = True
                procs[0].kill()  # a crash, not a clean stop: the plant's watchdog must take over
                procs[0].wait()
                down_until = time.monotonic() + down_s
                tell(f"fault controller-restart ({by}): controller killed at t = {t_plant:.3f} s; "
                     f"it starts again in {down_s:g} s")
            if down_until is not None and time.monotonic() >= down_until:
                ctrl_back.clear()
                procs[0] = subprocess.Popen(ctrl_cmd, env=env, preexec_fn=supervised_child)
                down_until, starting = None, True
                say("fault controller-restart: the controller process is started again")
            if starting and procs[0].poll() is not None:  # it died before it was back
                starting = False
                with desk.lock:
                    desk.down = False
                tell(f"fault controller-restart: the restarted controller exited (code {procs[0].returncode}) "
                     "before it was on the bus: see its messages above; restart it again or stop uvms up")
            if starting and ctrl_back.is_set():  # its token: a new controller on the bus
                starting = False
                with desk.lock:
                    desk.down = False
                tell("fault controller-restart: the controller is back on the bus, disarmed: "
                     "a pilot resets and arms it")
            while events:
                e = events.pop(0)
                if e.source != "supervisor":  # our own, said already
                    print_event(e, stream)
            if time.monotonic() - t_last >= status_every_s and last["tel"] is not None:
                t_last = time.monotonic()
                age = time.monotonic() - tel_wall[0]
                print(status_line(last["tel"], last["truth"]) + (
                    f"  (the controller's last telemetry, {age:.0f} s old: it is silent)" if age > 2.0 else ""),
                      file=stream, flush=True)
    finally:
        if pilot is not None:
            pilot.stop()
        stop_processes(reversed(procs), timeout_s=10.0)  # the plant first: it goes safe on its own
        watcher.close()
        if demo_made:
            from uvms.demo import remove_demo_account

            remove_demo_account(Path(users_file) if users_file else None)
    codes = [p.returncode for p in procs]
    print(f"uvms up: stopped (exit codes {codes})", file=stream, flush=True)
    return 0 if all(c == 0 for c in codes) or stopping.is_set() else 1
