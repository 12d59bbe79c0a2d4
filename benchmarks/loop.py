"""``uvms bench``: speed figures, printed as JSON. Benchmarks measure; tests never assert times.

bench_sim: the plant of a scenario at its physics step, single-threaded, two ways:
- ``kernel``: one compiled RK4 call over the whole span with the input held (the physics alone);
- ``per_sample``: ``plant_step`` once per control period, as the closed loop calls it (thruster
  allocation, current, Python dispatch included).
The plant is held pressing on the panel by the command that balances its initial bias forces,
so the contact law is exercised throughout.
"""

from __future__ import annotations

import dataclasses
import platform
import time

import numpy as np


def _percentiles_us(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e6
    return {"p50_us": round(float(np.percentile(a, 50)), 2),
            "p99_us": round(float(np.percentile(a, 99)), 2),
            "max_us": round(float(a.max()), 2)}


def bench_sim(scenario, seconds: float = 20.0) -> dict:
    import numba

    from uvms.compose import plant_from_scenario
    from uvms.sim.dynamics import derivative, workspace_size
    from uvms.sim.integrator import rk4_steps
    from uvms.sim.plant import allocate_thrusters, mass_and_bias, plant_step

    t0 = time.perf_counter()
    rng = np.random.default_rng(scenario.seed)
    setup = plant_from_scenario(scenario, rng)
    model, st0 = setup.model, setup.state0
    _, h0, _ = mass_and_bias(model, st0.x)
    tau_hold = h0.copy()  # balances weight, buoyancy and the initial contact force
    dt = setup.step.physics_step_s
    u_cmd = allocate_thrusters(model, tau_hold[:6])
    tau_j = np.ascontiguousarray(tau_hold[6:])
    x0 = st0.x.copy()
    x0[model.layout.thr] = u_cmd  # thrusters already spun up
    zero3 = np.zeros(3)
    c = np.zeros(7)
    rk4_steps(0.0, x0, dt, 10, u_cmd, tau_j, zero3, zero3, model.kernel, c)  # compile / load
    plant_step(model, st0, tau_hold, setup.step, setup.current, rng)
    compile_s = time.perf_counter() - t0

    n_steps = int(round(seconds / dt))
    best = np.inf
    for _ in range(3):
        t1 = time.perf_counter()
        rk4_steps(0.0, x0, dt, n_steps, u_cmd, tau_j, zero3, zero3, model.kernel, c)
        best = min(best, time.perf_counter() - t1)
    kernel_rtf = seconds / best

    # one derivative evaluation, measured inside a compiled loop via RK4's 4 stages
    xd = np.zeros_like(x0)
    work = np.zeros(workspace_size(model.n_joints))
    derivative(0.0, x0, u_cmd, tau_j, zero3, zero3, model.kernel, xd, c, work)
    reps = 20000
    t1 = time.perf_counter()
    for _ in range(reps):
        derivative(0.0, x0, u_cmd, tau_j, zero3, zero3, model.kernel, xd, c, work)
    deriv_py_us = (time.perf_counter() - t1) / reps * 1e6

    period = setup.control_period_s
    n_samples = int(round(min(seconds, 10.0) / period))
    st = st0
    lat = np.empty(n_samples)
    t_wall = time.perf_counter()
    for k in range(n_samples):
        t1 = time.perf_counter()
        st = plant_step(model, st, tau_hold, setup.step, setup.current, rng)
        lat[k] = time.perf_counter() - t1
    wall = time.perf_counter() - t_wall
    return {
        "bench": "sim",
        "scenario": scenario.name,
        "robot": scenario.robot.preset,
        "n_dof": model.n_dof,
        "n_state": model.n_state,
        "physics_step_s": dt,
        "control_period_s": period,
        "integrator": "RK4 (4 derivative evaluations per step)",
        "threads": 1,
        "kernel": {
            "simulated_s": seconds,
            "wall_s": round(best, 4),
            "real_time_factor": round(kernel_rtf, 1),
            "derivative_us": round(best / n_steps / 4 * 1e6, 3),
            "step_us": round(best / n_steps * 1e6, 3),
        },
        "derivative_from_python_us": round(deriv_py_us, 3),
        "per_sample": {
            "simulated_s": round(n_samples * period, 3),
            "real_time_factor": round(n_samples * period / wall, 1),
            **_percentiles_us(lat),
        },
        "compile_or_cache_load_s": round(compile_s, 2),
        "numba": numba.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def bench_controller(scenario, steps: int = 10000) -> dict:
    """p50/p99 of one full controller step (kinematics, Jacobian, both levels) over ``steps``
    steps, on inputs recorded from the scenario's own closed loop (so the law sees realistic,
    varying measurements), plus the wall time of an 80 s closed-loop run of the scenario
    (``closed_loop_80s``: its ticks and its tables apart) and the p50/p99 of a tick's parts
    inside the compiled body (``tick_split``: sensors, law, log, plant; None when the scenario
    takes the Python loop: real sensors or faults)."""
    import numba

    from uvms.rundata import column_names  # noqa: F401  (import cost outside the timing)
    from uvms.runner import prepare
    from uvms.scenario import with_overrides
    from uvms.sim.plant import plant_step, true_signals
    from uvms.sim.sensors import measure
    from uvms.controller.ppc import ControllerInput
    from uvms.controller.references import compile_reference

    prep = prepare(scenario)
    plant, ctrl = prep.plant, prep.controller
    rng = prep.rng
    ref_fn = compile_reference(scenario.reference)
    st, sst = plant.state0, plant.sensor_state0
    inputs, refs = [], []
    cst = None
    # record `steps` samples of the real loop, then time the controller alone on them
    for _ in range(steps):
        true = true_signals(plant.model, st)
        meas, sst = measure(true, plant.sensor_kind, plant.noise, plant.loadcells, sst,
                            plant.control_period_s, rng)
        inp = ControllerInput(meas.t_s, meas.p_world_vehicle_m, meas.q_world_vehicle,
                              meas.nu_body, meas.q_joints_rad, meas.qd_joints_radps,
                              meas.f_meas_N)
        ref = ref_fn(st.t_s)
        if cst is None:
            cst = ctrl.init(inp, ref)
        tau, _, cst = ctrl.step(cst, inp, ref)
        inputs.append(inp)
        refs.append(ref)
        st = plant_step(plant.model, st, tau, plant.step, plant.current, rng)
    cst = ctrl.init(inputs[0], refs[0])
    lat = np.empty(steps)
    for k in range(steps):
        t1 = time.perf_counter()
        _, _, cst = ctrl.step(cst, inputs[k], refs[k])
        lat[k] = time.perf_counter() - t1
    est = _bench_estimator(scenario, steps)
    # the 80 s closed loop of the goal (no recording: the loop alone)
    from uvms.loop import run_closed_loop

    s80 = with_overrides(scenario, {"duration_s": 80.0})
    warm = with_overrides(scenario, {"duration_s": 0.05})  # loads the compiled body (cached or not)
    pw = prepare(warm)
    run_closed_loop(pw.plant, pw.controller, warm, pw.rng)
    p80 = prepare(s80)
    t1 = time.perf_counter()
    run = run_closed_loop(p80.plant, p80.controller, s80, p80.rng)
    wall80 = time.perf_counter() - t1
    # the split of a tick, measured inside the compiled body by the CPU's cycle counter (a second
    # run: the counters cost a few cycles a tick)
    p80 = prepare(s80)
    costs = run_closed_loop(p80.plant, p80.controller, s80, p80.rng, tick_costs=True).meta["tick_costs_s"]
    split = {name: _percentiles_us(v) for name, v in costs.items()} if costs else None
    return {
        "bench": "controller",
        "scenario": scenario.name,
        "mode": ctrl.mode,
        "n_zeta": len(ctrl.vehicle_dofs) + plant.model.n_joints,
        "steps": steps,
        "step": _percentiles_us(lat),
        "estimator": est,
        "closed_loop_80s": {"wall_s": round(wall80, 2), "real_time_factor": round(80.0 / wall80, 1),
                            "samples": run.n_samples, "breaches": len(run.events),
                            "compiled": run.meta["compiled"], "ticks_s": round(run.meta["wall_ticks_s"], 3),
                            "tables_and_figures_s": round(wall80 - run.meta["wall_ticks_s"], 3),
                            "per_sample_us": round(run.meta["wall_ticks_s"] / run.n_samples * 1e6, 2)},
        "tick_split": split,
        "numba": numba.__version__,
        "python": platform.python_version(),
    }


def _bench_estimator(scenario, steps: int) -> dict:
    """The estimator's cost per control step (controller/estimator.py: every sensor sample of the
    period pushed, then the estimate at the control instant) and the controller step behind it,
    in the scenario's closed loop with the paper's tank sensors (tank-2017) unless it has its own.
    ``added_p99_us``: the p99 of estimator + step less the p99 of the step alone on the same loop
    (issue 11's goal: at most 20 us)."""
    from uvms.runner import prepare
    from uvms.scenario import with_overrides
    from uvms.sim.plant import plant_step, true_signals
    from uvms.controller.references import compile_reference

    from uvms.runner import DesignRefused

    s = scenario if scenario.sensors.preset != "ideal" else with_overrides(scenario, {"sensors.preset": "tank-2017"})
    # as long as the steps (at least 1 s), and the tightest envelopes the assistant offers where
    # these sensors refuse the scenario's (paper-sim's table 4 under tank-2017: docs/sensing.md)
    s = with_overrides(s, {"duration_s": max(1.0, steps * s.timing.control_period_s)})
    try:
        prep = prepare(s)
    except DesignRefused as exc:
        offers = exc.report.offers
        upd = {}
        for key, chans in (("performance.force.rho_inf", ("f",)), ("performance.position.rho_inf", ("y", "z")),
                           ("performance.orientation.rho_inf", ("o1", "o2", "o3"))):
            rhos = [offers[c][0] for c in chans if c in offers and offers[c][0] is not None]
            cur = {"f": s.performance.force, "y": s.performance.position, "o1": s.performance.orientation}[chans[0]].rho_inf
            if rhos and max(rhos) > cur:
                upd[key] = round(1.01 * max(rhos), 4)
        if not upd:
            raise
        s = with_overrides(s, upd)
        prep = prepare(s)  # refused again: the caller reports it
    plant, ctrl = prep.plant, prep.controller
    suite, estimator = prep.sensing
    ref_fn = compile_reference(s.reference)
    model, st, rng = plant.model, plant.state0, prep.rng
    h = plant.step.physics_step_s
    for i in range(200, 0, -1):  # the sensors and the estimator run before t = 0, as in uvms/loop.py
        t_i = st.t_s - i * h
        for sample in suite.sample(t_i, true_signals(model, st)):
            estimator.push(sample)
    cst = None
    tick = dataclasses.replace(plant.step, substeps=1)  # real sensors sample at every physics step
    t_est, t_step = np.zeros(steps), np.empty(steps)
    tau = None
    for k in range(steps * plant.step.substeps):
        t = st.t_s
        samples = suite.sample(t, true_signals(model, st))
        t0 = time.perf_counter()
        for sample in samples:
            estimator.push(sample)
        t_est[k // plant.step.substeps] += time.perf_counter() - t0
        if k % plant.step.substeps == 0:
            t0 = time.perf_counter()
            inp = estimator.estimate(t)
            t1 = time.perf_counter()
            ref = ref_fn(t)
            if cst is None:
                cst = ctrl.init(inp, ref)
            t2 = time.perf_counter()
            tau, _, cst = ctrl.step(cst, inp, ref)
            t3 = time.perf_counter()
            t_est[k // plant.step.substeps] += t1 - t0
            t_step[k // plant.step.substeps] = t3 - t2
        st = plant_step(plant.model, st, tau, tick, plant.current, rng)
    both = t_est + t_step
    return {"sensors": s.sensors.preset, "steps": steps, "force_rho_inf": s.performance.force.rho_inf, "estimator": _percentiles_us(t_est[1:]),
            "step": _percentiles_us(t_step[1:]), "estimator_and_step": _percentiles_us(both[1:]),
            "added_p99_us": round(float(np.percentile(both[1:], 99) - np.percentile(t_step[1:], 99)) * 1e6, 1)}


def bench_bus(scenario, lockstep_steps: int = 5000, realtime_s: float = 60.0, realtime: bool = True) -> dict:
    """The bus figures of the issue, in one run on this machine:

    - ``pingpong``: raw Zenoh vs our BusNode + codec round trip, and their ratio (benchmarks/bus.py);
    - ``lockstep``: closed-loop round trip through the bus (plant here, controller in its own
      process): State published -> its Command in hand, p50/p99;
    - ``realtime``: deadline misses of the 1 kHz loop over ``realtime_s``, with ``uvms sim`` and
      ``uvms controller`` as the user runs them (a miss: a sample that overran its period), at
      their default scheduling, SCHED_FIFO when allowed (``realtime`` False: normal priority);
    - ``machine_floor``: the same loop doing no work at all (benchmarks/bus.py machine_floor): the misses
      this machine imposes on any 1 kHz loop.
    """
    import subprocess
    import sys
    from pathlib import Path

    from uvms.benchmarks.bus import bench_pingpong, machine_floor
    from uvms.bus.session import BusConfig, free_port
    from uvms.nodes import plant_node
    from uvms.scenario import with_overrides
    from uvms.benchmarks.console import parse_plant_summary

    result = {"bench": "bus", "scenario": scenario.name}
    result["pingpong"] = bench_pingpong(5000)
    exe = Path(sys.executable).with_name("uvms")
    rt = [] if realtime else ["--rt-priority", "off"]

    def controller(port: int, seconds: float) -> subprocess.Popen:
        return subprocess.Popen([str(exe), "controller", "--scenario", scenario.name, "--arm", *rt,
                                 "--duration", repr(seconds), "--connect", f"tcp/127.0.0.1:{port}",
                                 "--listen", "tcp/127.0.0.1:0"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def lockstep(seconds: float) -> dict:
        s = with_overrides(scenario, {"duration_s": seconds})
        port = free_port()
        node = plant_node(s, BusConfig.local(port), lockstep=True)
        ctrl = controller(port, seconds)
        try:
            node.wait_for_controller(20.0)
            n = int(round(seconds / s.timing.control_period_s)) + 1
            t0 = time.perf_counter()
            node.run(n)
            wall = time.perf_counter() - t0
        finally:
            ctrl.terminate()
            ctrl.wait(timeout=10)
            node.close()
        st = node.stats
        return {"samples": st.steps, "wall_s": round(wall, 3), "safe_samples": st.safe_steps,
                "round_trip": _percentiles_us(list(st.rtt_s)[1:]),  # the first includes the warm-up
                "real_time_factor": round(seconds / wall, 2)}

    def real_time(seconds: float) -> dict:
        port = free_port()
        # the plant listens on the port, the controller connects to it
        plant = subprocess.Popen([str(exe), "sim", "--scenario", scenario.name, "--duration", repr(seconds), *rt,
                                  "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{port}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        ctrl = controller(port, seconds + 30)
        try:
            out, _ = plant.communicate(timeout=seconds + 120)
        finally:
            for p in (plant, ctrl):
                if p.poll() is None:
                    p.terminate()
                    p.wait(timeout=10)
        return parse_plant_summary(out)

    period = scenario.timing.control_period_s
    result["lockstep"] = lockstep(lockstep_steps * period)
    result["realtime"] = real_time(realtime_s)
    result["machine_floor"] = machine_floor(min(realtime_s, 20.0), period, realtime)
    result["goals"] = {"lockstep_p99_us": 1000, "bus_over_raw": 1.5, "miss_fraction": 0.001}
    return result


def bench_campaign(scenario, runs: int = 200, duration_s: float = 10.0, workers=(1, 2)) -> dict:
    """Campaign throughput on the embedded Dask cluster (issue 12): ``runs`` runs of
    ``duration_s`` of ``scenario`` (seeds 1..runs) on a LocalCluster of each size in
    ``workers``, each cluster warmed first (one short run per worker: imports and compiled code
    loaded), timed from submission to the last row. Runs per minute, and the scaling efficiency
    rpm(n) / (n rpm(1)) against the one-worker cluster measured in the same bench."""
    from uvms.campaign import Task
    from uvms.campaign_dask import DaskEngine
    from uvms.scenario import dump_scenario, with_overrides

    def task(run: int, seed: int, seconds: float) -> Task:
        s = with_overrides(scenario, {"duration_s": seconds, "seed": seed, "name": f"bench-{run}"})
        return Task(run, {"seed": seed}, dump_scenario(s))

    batch = [task(i, i + 1, duration_s) for i in range(runs)]
    warm = task(-1, 1, min(duration_s, 0.1)).scenario_toml
    result: dict = {"bench": "campaign", "scenario": scenario.name, "runs": runs, "duration_s": duration_s,
                    "engine": "dask.distributed LocalCluster (processes, 1 thread per worker)", "clusters": {}}
    for n in workers:
        t0 = time.perf_counter()
        with DaskEngine(n_workers=n) as eng:
            eng.warm(warm)
            start_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            rows = list(eng.run(batch))
            wall = time.perf_counter() - t1
        per_run = np.array([r["wall_time_s"] for r in rows if r.get("wall_time_s") is not None])
        result["clusters"][str(n)] = {
            "workers": n, "wall_s": round(wall, 3), "runs_per_minute": round(60.0 * runs / wall, 2),
            "start_and_warm_s": round(start_s, 2),
            "run_wall_s": {"p50": round(float(np.percentile(per_run, 50)), 3),
                           "max": round(float(per_run.max()), 3)} if len(per_run) else None,
            "held": sum(1 for r in rows if r["ok"]), "errors": sum(1 for r in rows if r.get("error")),
        }
    one = result["clusters"].get("1")
    if one:
        result["scaling_efficiency"] = {
            k: round(c["runs_per_minute"] / (c["workers"] * one["runs_per_minute"]), 3)
            for k, c in result["clusters"].items() if c["workers"] != 1}
    result["goals"] = {"scaling_efficiency_2_workers": 0.85}
    import os

    result["cpus"] = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    result["python"] = platform.python_version()
    return result
