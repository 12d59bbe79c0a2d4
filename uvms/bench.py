"""``uvms bench``: speed figures, printed as JSON. Benchmarks measure; tests never assert times.

bench_sim: the plant of a scenario at its physics step, single-threaded, two ways:
- ``kernel``: one compiled RK4 call over the whole span with the input held (the physics alone);
- ``per_sample``: ``plant_step`` once per control period, as the closed loop calls it (thruster
  allocation, current, Python dispatch included).
The plant is held pressing on the panel by the command that balances its initial bias forces,
so the contact law is exercised throughout.
"""

from __future__ import annotations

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
    x0[13 + 2 * model.n_joints:] = u_cmd  # thrusters already spun up
    zero3 = np.zeros(3)
    c = np.zeros(7)
    rk4_steps(0.0, x0, dt, 10, u_cmd, tau_j, zero3, zero3, *model.arrays(), c)  # compile / load
    plant_step(model, st0, tau_hold, setup.step, setup.current, rng)
    compile_s = time.perf_counter() - t0

    n_steps = int(round(seconds / dt))
    best = np.inf
    for _ in range(3):
        t1 = time.perf_counter()
        rk4_steps(0.0, x0, dt, n_steps, u_cmd, tau_j, zero3, zero3, *model.arrays(), c)
        best = min(best, time.perf_counter() - t1)
    kernel_rtf = seconds / best

    # one derivative evaluation, measured inside a compiled loop via RK4's 4 stages
    xd = np.zeros_like(x0)
    work = np.zeros(workspace_size(model.n_joints))
    derivative(0.0, x0, u_cmd, tau_j, zero3, zero3, *model.arrays(), xd, c, work)
    reps = 20000
    t1 = time.perf_counter()
    for _ in range(reps):
        derivative(0.0, x0, u_cmd, tau_j, zero3, zero3, *model.arrays(), xd, c, work)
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
