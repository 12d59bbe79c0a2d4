"""The offline closed loop: ``run_closed_loop(plant, controller, scenario)``.

One loop, composing the same pure step functions the bus nodes will wrap: at every control
sample, sample the sensors, run the controller on the measurement and the reference, log the
true errors (eq. 8, from the plant's truth, not the noisy measurement), then integrate the plant
over the control period under that command. No bus, no I/O: the writers live in ``uvms.outputs``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from uvms.compose import PlantSetup
from uvms.controller.kinematics import robot_description
from uvms.controller.law import Law
from uvms.controller.ppc import ControllerInput, PPCParams, ppc_init, ppc_step
from uvms.controller.references import compile_reference
from uvms.rundata import RunData, column_names
from uvms.sim.faults import delayed, fault_marks as plan_marks, fault_samples, link_at, link_stream
from uvms.sim.plant import body_frames, plant_step, true_signals
from uvms.sim.sensors import measure
from uvms.verdict import level1_envelopes, true_errors


def ppc_controller(params: PPCParams) -> Law:
    return Law(mode=params.mode, params=params,
                           init=lambda inp, ref: ppc_init(params, inp, ref),
                           step=lambda st, inp, ref: ppc_step(params, st, inp, ref),
                           vehicle_dofs=tuple(params.vehicle_dofs), ppc_kernel=True)


def vehicle_wrench_limits(model) -> np.ndarray:
    """Per body DoF, the largest pure wrench the thrusters can produce on their own (the
    unweighted pseudo-inverse scaled to the first thruster limit): a conservative tau_max."""
    Bp = np.linalg.pinv(model.B_thr)
    lim = np.minimum(np.abs(model.thr_min_N), np.abs(model.thr_max_N))
    out = np.empty(6)
    for k in range(6):
        col = np.abs(Bp[:, k])
        out[k] = np.min(lim[col > 1e-12] / col[col > 1e-12]) if np.any(col > 1e-12) else 0.0
    return out


def controller_tau_max(model, vehicle_dofs) -> np.ndarray:
    return np.concatenate([vehicle_wrench_limits(model)[list(vehicle_dofs)], model.joint_tau_max])


#: With real sensors, how long the sensors and the estimator run before t = 0 on the plant held
#: at its initial state (at rest, as the scenario places it), s: the controller starts on a
#: converged estimate, as a pilot arms only once navigation is up. It covers the slowest preset
#: source (USBL: 1 Hz, up to 1 s late) twice over.
SENSING_WARMUP_S = 2.5

#: The longest gap between two logged rows of the true signals, s: a violation between two
#: control samples of a slow controller must be seen (README.md, Set up and run).
LOG_PERIOD_MAX_S = 0.010


def _ticks_per_period(substeps: int, physics_step_s: float, sensed: bool) -> int:
    """Physics steps per loop tick: the control period itself when it is short enough to log
    at (ideal sensing), else its largest divisor that keeps rows <= LOG_PERIOD_MAX_S apart; one
    physics step with real sensors (they sample at their own rates, up to the physics rate)."""
    if sensed:
        return 1
    return max(d for d in range(1, substeps + 1)
               if substeps % d == 0 and (d == 1 or d * physics_step_s <= LOG_PERIOD_MAX_S + 1e-12))


def run_closed_loop(plant: PlantSetup, controller: Law, scenario,
                    rng: np.random.Generator, progress: Callable | None = None,
                    snapshot_hz: float = 50.0, stop_on_breach: bool = False,
                    sensing=None, tick_costs: bool = False) -> RunData:
    """Run ``scenario.duration_s`` of closed loop; returns every logged sample.

    ``sensing``: None for the ideal sensing (``sim.sensors.measure()`` hands the controller the
    whole state at its own period, as it always did), or ``(suite, estimator)``: the plant's
    sensor suite (``sim.sensing``) sampled at every physics step and the controller's estimator
    (``controller.estimator``) fed with every sample as it arrives and asked for the controller's
    input at the control instants. Multi-rate: the controller runs every
    ``timing.control_period_s``, its command held in between; the true signals are logged at
    every loop tick (the control period, or at most ``LOG_PERIOD_MAX_S`` apart).
    ``progress(t_s, n_breaches, wall_s)`` is called about every 2,000 ticks. ``tick_costs``: with
    the compiled body, ``meta["tick_costs_s"]`` holds each tick's sensors, law, log and plant
    times (s, from the CPU's cycle counter; ``uvms bench controller``).

    Faults (the scenario's ``[[faults]]``, resolved in ``plant.step.faults``, sim/faults.py):
    thrusters and joints act inside ``plant_step``, the ideal sensors' inside ``measure``, the
    suite's on its samples here; the link faults act here on the controller's input: delayed, the
    controller gets the input of ``delay_s`` earlier; lost (drawn from a stream of the scenario's
    seed of its own), the controller does not step and the plant holds its last command. A
    ``controller-restart`` is a process fault (``uvms up``): offline it is only logged. Each
    fault's start and end is an event of kind "fault".
    """
    model = plant.model
    n_j = model.n_joints
    vd = controller.vehicle_dofs
    n_zeta = len(vd) + n_j
    period = plant.control_period_s
    per_tick = _ticks_per_period(plant.step.substeps, plant.step.physics_step_s, sensing is not None)
    ticks_per_control = plant.step.substeps // per_tick
    tick_s = period / ticks_per_control
    tick_cfg = dataclasses.replace(plant.step, substeps=per_tick)
    n_samples = int(round(scenario.duration_s / tick_s)) + 1
    names = column_names(n_zeta, n_j, model.n_thrusters)
    col = {c: i for i, c in enumerate(names)}
    ref_fn = compile_reference(scenario.reference)
    prm = controller.params
    kin, _ = robot_description(scenario.robot.preset)
    snap_every = max(1, int(round(1.0 / (snapshot_hz * tick_s))))
    snaps_t, snaps_frames, snaps_q, snaps_thr = [], [], [], []
    events = []
    suite, estimator = sensing if sensing is not None else (None, None)
    thr_slice = model.layout.thr
    plan = plant.step.faults
    wall0 = time.perf_counter()
    if suite is None and not plan and controller.ppc_kernel:
        logs = _run_compiled(plant, controller, rng, progress, stop_on_breach, n_samples, ticks_per_control,
                             tick_cfg, ref_fn, wall0, events, tick_costs)
    else:
        logs = _run_python(plant, controller, scenario, rng, progress, stop_on_breach, n_samples,
                           ticks_per_control, tick_cfg, ref_fn, wall0, events, suite, estimator)
    wall_ticks = time.perf_counter() - wall0
    X, Cn = logs["x"], logs["contact"]
    for k in range(0, len(X), snap_every):
        _, pw, _ = body_frames(model, X[k])
        snaps_t.append(logs["t"][k])
        snaps_frames.append(np.vstack([pw, Cn[k][None, 4:7]]))
        snaps_q.append(X[k, model.layout.q].copy())
        snaps_thr.append(X[k, thr_slice].copy())
    data = _assemble(col, logs, plant, scenario.performance, vd, n_j, kin)
    wall = time.perf_counter() - wall0
    thr = model.params.thrusters
    from uvms.sim.urdf import panel_urdf, robot_urdf

    geometry = {
        "hull_m": (model.params.vehicle.length_m, model.params.vehicle.width_m,
                   model.params.vehicle.height_m),
        "panel_x_m": float(model.params.contact.panel_x_m),
        "panel_size_m": (1.0, 1.0),
        "thruster_positions_body_m": np.asarray(thr.positions_body_m),
        "thruster_directions_body": np.asarray(thr.directions_body),
        "thrust_max_N": np.asarray(thr.thrust_max_N),
        "link_diameter_m": float(model.params.arm.links[0].diameter_m) if n_j else 0.0,
        "urdf": robot_urdf(model.params), "panel_urdf": panel_urdf(model.params),  # sim/urdf.py, for run.rrd
    }
    envelope = {"M_lower": np.asarray(prm.M_lower).tolist(), "M_upper": np.asarray(prm.M_upper).tolist(),
                "force_min_N": scenario.performance.force_min_N,
                "force_max_N": scenario.performance.force_max_N}
    meta = {"scenario": scenario.name, "mode": controller.mode, "control_period_s": period,
            "wall_time_s": wall, "wall_ticks_s": wall_ticks, "compiled": bool(logs["compiled"]),
            "tick_costs_s": logs.get("tick_costs_s"),
            "sim_time_s": float(data[-1, col["t_s"]]) if len(data) else 0.0,
            "vehicle_dofs": list(vd), "n_zeta": n_zeta}
    return RunData(columns={c: data[:, i].copy() for c, i in col.items()},
                   snapshot_t_s=np.asarray(snaps_t), snapshot_frames_m=np.asarray(snaps_frames),
                   snapshot_quat=np.asarray(snaps_q), snapshot_thrust_N=np.asarray(snaps_thr),
                   geometry=geometry, envelope=envelope, events=events, meta=meta)


def _breach_event(prm, t_b: float, channel, value) -> dict:
    """The event of a breach on ``channel`` latched at ``t_b`` (s), in the pilot's words."""
    return {"t_s": float(t_b), "kind": "breach",
            "text": f"breach on {channel} (value {_num(value)}) at t = {t_b:.3f} s: {prm.breach_action}"}


def _run_python(plant, controller, scenario, rng, progress, stop_on_breach, n_samples, ticks_per_control,
                tick_cfg, ref_fn, wall0, events, suite, estimator) -> dict:
    """The loop in Python, one tick at a time: every case (real sensors and their estimator,
    faults and links, any law). Returns the logs ``_assemble`` reads; appends to ``events``."""
    model = plant.model
    period = plant.control_period_s
    prm = controller.params
    st = plant.state0
    sst = plant.sensor_state0
    cst = None
    tau = tel = None
    n_breach = 0
    was_breached = False
    plan = plant.step.faults
    fhold = None  # the sensor faults' memory (sim/faults.py FaultHold)
    fault_marks = plan_marks(plan)
    link_rng = link_stream(scenario.seed)
    history: list = []  # (t, controller input) for a delayed link
    last_inp_t = -np.inf  # the time of the newest input the controller stepped on (link faults)
    if suite is not None:
        h = plant.step.physics_step_s
        for i in range(int(round(SENSING_WARMUP_S / h)), 0, -1):
            held = dataclasses.replace(st, t_s=st.t_s - i * h)
            samples, fhold = fault_samples(plan, suite.sample(held.t_s, true_signals(model, held)), fhold)
            for sample in samples:
                estimator.push(sample)
    # the hot path only keeps references (every array below is fresh per step); the columns
    # are assembled after the loop in vectorised passes
    xs, contacts, fmeas, tels, refs, taus, currents = [], [], [], [], [], [], []
    for k in range(n_samples):
        t = st.t_s
        control = k % ticks_per_control == 0
        while fault_marks and fault_marks[0][0] <= t + 1e-9:
            t_f, text = fault_marks.pop(0)
            events.append({"t_s": float(t_f), "kind": "fault", "text": text})
        if suite is not None:
            samples, fhold = fault_samples(plan, suite.sample(t, true_signals(model, st)), fhold)
            for sample in samples:
                estimator.push(sample)
        ref = ref_fn(t)
        lost = False
        if control:  # the plant side measures at every control instant, whatever the link does
            if suite is None:
                meas, sst = measure(true_signals(model, st), plant.sensor_kind, plant.noise,
                                    plant.loadcells, sst, period, rng)
                inp_now = ControllerInput(meas.t_s, meas.p_world_vehicle_m, meas.q_world_vehicle,
                                          meas.nu_body, meas.q_joints_rad, meas.qd_joints_radps,
                                          meas.f_meas_N)
            else:
                inp_now = estimator.estimate(t)
            if plan.links and cst is not None:
                # the link: lost, or delayed (the newest input sent delay_s ago; none newer than
                # the controller's last one yet when a delay starts): the controller does not
                # step, the plant holds its last command
                delay_s, loss = link_at(plan, t)
                history.append((t, inp_now))
                late = delayed(history, t, delay_s)
                lost = (loss > 0.0 and link_rng.random() < loss) or late.t_s <= last_inp_t
                if not lost:
                    inp_now = late
            if not lost:
                inp = inp_now
                last_inp_t = inp.t_s
        if control and not lost:
            if cst is None:
                cst = controller.init(inp, ref)
            tau, tel, cst = controller.step(cst, inp, ref)
            tau = np.array(tau, dtype=float)  # our own copy, whatever the controller reuses
            if tel.new_breach or (tel.breach and not was_breached):
                # a breach latched inside init() has no new_breach step of its own: report it too
                n_breach += 1
                events.append(_breach_event(prm, tel.breach_t_s if tel.breach_t_s is not None else t,
                                            tel.breach_channel, tel.breach_value))
            was_breached = bool(tel.breach)
        xs.append(st.x)
        contacts.append(st.contact)
        fmeas.append(inp.f_meas_N)
        tels.append(tel)
        refs.append(ref)
        taus.append(tau)
        currents.append(st.current.v_world_mps)
        if progress is not None and k % 2000 == 0:
            progress(t, n_breach, time.perf_counter() - wall0)
        if stop_on_breach and tel.breach:
            break
        if k < n_samples - 1:
            st = plant_step(model, st, tau, tick_cfg, plant.current, rng)
    return {"compiled": False, "t": np.array([r.t_s for r in refs]), "x": np.array(xs), "contact": np.array(contacts),
            "f_meas": np.array(fmeas, dtype=float), "f_filt": np.array([tl.f_filt_N for tl in tels]),
            "xi": np.array([tl.xi for tl in tels]), "e_zeta": np.array([tl.e_zeta for tl in tels]),
            "rho_zeta": np.array([tl.rho_zeta for tl in tels]),
            "breach": np.array([1.0 if tl.breach else 0.0 for tl in tels]),
            "mode": np.array([0.0 if tl.mode == "tracking" else 1.0 for tl in tels]),
            "f_d": np.array([r.f_d_N for r in refs]), "p_d": np.array([r.p_d_m for r in refs]),
            "R_d": np.array([r.R_world_desired for r in refs]), "tau": np.array(taus),
            "v_current": np.ascontiguousarray(currents, dtype=np.float64)}


#: ticks per call of the compiled body: progress is reported between calls, as the Python loop does
#: every 2,000 ticks
_BLOCK = 2000
#: breach events the compiled body records (the law latches the first; a reset is a new run)
_MAX_EVENTS = 64


def _run_compiled(plant, controller, rng, progress, stop_on_breach, n_samples, ticks_per_control, tick_cfg,
                  ref_fn, wall0, events, tick_costs: bool = False) -> dict:
    """The loop in blocks of ticks of uvms/loop_kernel.py, for ideal sensing, no fault and the PPC
    law: the Python loop's rows bit for bit. The first input is measured and the law initialised
    here (``ppc_init`` is Python); the references are tabulated at the ticks' times first."""
    from uvms.controller.ppc import PPCState, pack_input
    from uvms.loop_kernel import CA_EVENTS, CA_FIRST, CA_STOPPED, CA_T, N_CA, closed_loop_kernel, tel_size
    from uvms.sim.current import current_vector
    from uvms.sim.plant import _allocation_inputs
    from uvms.sim.sensors import _corners, noise_vector

    model = plant.model
    period = plant.control_period_s
    prm = controller.params
    kin = prm.kin
    n_j = model.n_joints
    n = len(controller.vehicle_dofs) + n_j
    st, sst = plant.state0, plant.sensor_state0
    # the ticks' times, summed as the plant sums them, and the references at each
    dt = tick_cfg.physics_step_s * tick_cfg.substeps
    ts = np.empty(n_samples)
    t = st.t_s
    for k in range(n_samples):
        ts[k] = t
        t = t + dt
    refs = ref_fn.table(ts)  # controller/references.py: the columns uvms/loop_kernel.py's RF_* name
    meas, sst = measure(true_signals(model, st), plant.sensor_kind, plant.noise, plant.loadcells, sst, period, rng)
    inp = ControllerInput(meas.t_s, meas.p_world_vehicle_m, meas.q_world_vehicle, meas.nu_body, meas.q_joints_rad,
                          meas.qd_joints_radps, meas.f_meas_N)
    ref0 = ref_fn(st.t_s)
    cst = controller.init(inp, ref0)
    u_first = pack_input(inp, ref0)
    carry = np.zeros(N_CA)
    carry[CA_T], carry[CA_FIRST] = st.t_s, 1.0
    x, contact = st.x.copy(), st.contact.copy()
    v_current = np.ascontiguousarray(st.current.v_world_mps, dtype=np.float64).copy()
    tau = np.zeros(6 + n_j)
    mem = np.array(cst.vec, dtype=np.float64)
    tel = np.zeros(tel_size(n))
    wrist = np.array(sst.wrist_filter_N, dtype=np.float64)
    cells = np.array(sst.cells_filter_N, dtype=np.float64)
    w_thr, actuated = _allocation_inputs(model, tick_cfg.thruster_weights)
    LX = np.empty((n_samples, x.shape[0]))
    LC = np.empty((n_samples, 7))
    LFM = np.empty(n_samples)
    LTEL = np.empty((n_samples, tel.shape[0]))
    LTAU = np.empty((n_samples, 6 + n_j))
    LV = np.empty((n_samples, 3))
    ev_k = np.zeros(_MAX_EVENTS, dtype=np.int64)
    ev_t = np.zeros(_MAX_EVENTS)
    ev_mem = np.zeros((_MAX_EVENTS, mem.shape[0]))
    cycles = np.zeros((n_samples if tick_costs else 0, 4), dtype=np.int64)
    k, n_rows = 0, n_samples
    t_ticks = time.perf_counter()
    while k < n_samples:
        k1 = min(n_samples, 1 if k == 0 else k + _BLOCK)  # blocks end on the ticks progress reports
        done = closed_loop_kernel(
            k, k1, n_samples, ticks_per_control, period, carry, x, contact, v_current, tau, mem, tel, wrist, cells,
            u_first, tick_cfg.physics_step_s, tick_cfg.substeps, model.B_thr, w_thr, model.thr_min_N,
            model.thr_max_N, actuated, model.kernel, current_vector(plant.current), plant.sensor_kind == "loadcells",
            noise_vector(plant.noise), _corners(plant.loadcells), prm._sc, prm._ch, prm._dv, prm._vidx, kin.dh,
            kin.r_body_arm0_m, kin.R_body_arm0, kin.R_link4_tool, prm._qlim, refs, LX, LC, LFM, LTEL, LTAU, LV,
            ev_k, ev_t, ev_mem, stop_on_breach, cycles, rng)
        if progress is not None and (done - 1) % 2000 == 0:
            progress(ts[done - 1], int(carry[CA_EVENTS]), time.perf_counter() - wall0)
        if carry[CA_STOPPED]:  # stopped on a breach
            n_rows = done
            break
        k = done
    wall_ticks = time.perf_counter() - t_ticks
    for i in range(min(int(carry[CA_EVENTS]), _MAX_EVENTS)):
        b = PPCState(ev_mem[i], n_j).breach
        t_b = b.t_s if b is not None else ev_t[i]
        events.append(_breach_event(prm, t_b, b.channel if b is not None else None, b.value if b is not None else None))
    T = LTEL[:n_rows]
    costs = None
    if tick_costs and n_rows:  # cycles to seconds: the ticks' cycles over their wall time
        cy = cycles[:n_rows].astype(float)
        per_s = cy.sum() / wall_ticks
        costs = {name: cy[:, i] / per_s for i, name in enumerate(("sensors", "law", "log", "plant"))}
    return {"compiled": True, "tick_costs_s": costs, "t": ts[:n_rows], "x": LX[:n_rows], "contact": LC[:n_rows], "f_meas": LFM[:n_rows], "f_filt": T[:, 0],
            "xi": T[:, 1:7], "e_zeta": T[:, 7:7 + n], "rho_zeta": T[:, 7 + n:7 + 2 * n], "breach": T[:, 7 + 2 * n],
            "mode": T[:, 8 + 2 * n], "f_d": refs[:n_rows, 1], "p_d": refs[:n_rows, 3:5],
            "R_d": refs[:n_rows, 7:16].reshape(-1, 3, 3), "tau": LTAU[:n_rows], "v_current": LV[:n_rows]}


def _num(v) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def _assemble(col, logs, plant, performance, vd, n_j, kin) -> np.ndarray:
    """The (n, n_columns) table of a run from its logs (``_run_python`` / ``_run_compiled``).

    The true errors and the envelopes that judge them come from the plant's truth and the
    scenario alone (uvms/verdict.py), never from the controller's telemetry.
    """
    from uvms.sim.current import current_vector, current_velocities

    X, Cn, t = logs["x"], logs["contact"], logs["t"]
    n = len(X)
    data = np.full((n, len(col)), np.nan, order="F")  # column-major: each column is copied out whole
    n_zeta = len(vd) + n_j
    C = lambda name: col[name]  # noqa: E731
    data[:, C("t_s")] = t
    data[:, C("f_N")] = Cn[:, 0]
    data[:, C("f_meas_N")] = logs["f_meas"]
    data[:, C("f_filt_N")] = logs["f_filt"]
    f_d, p_d = logs["f_d"], logs["p_d"]
    data[:, C("f_d_N")] = f_d
    data[:, C("x_e_m"):C("x_e_m") + 3] = Cn[:, 4:7]
    data[:, C("y_d_m")] = p_d[:, 0]
    data[:, C("z_d_m")] = p_d[:, 1]
    e, R_wb = true_errors(X, Cn, f_d, p_d, logs["R_d"], kin, n_j)
    data[:, C("e_f"):C("e_f") + 6] = e
    rho, lo, hi = level1_envelopes(performance, t)
    data[:, C("rho_f"):C("rho_f") + 6] = rho
    data[:, C("lo_f"):C("lo_f") + 6] = lo
    data[:, C("hi_f"):C("hi_f") + 6] = hi
    data[:, C("xi_f"):C("xi_f") + 6] = logs["xi"]
    data[:, C("e_zeta_1"):C("e_zeta_1") + n_zeta] = logs["e_zeta"]
    data[:, C("rho_zeta_1"):C("rho_zeta_1") + n_zeta] = logs["rho_zeta"]
    tau = logs["tau"]
    data[:, C("tau_1"):C("tau_1") + len(vd)] = tau[:, list(vd)]
    data[:, C("tau_1") + len(vd):C("tau_1") + n_zeta] = tau[:, 6:]
    n_thr = plant.model.n_thrusters
    L = plant.model.layout
    data[:, C("u_thr_1_N"):C("u_thr_1_N") + n_thr] = X[:, L.thr]
    data[:, C("x_v_m"):C("x_v_m") + 3] = X[:, L.p]
    data[:, C("q_1_rad"):C("q_1_rad") + n_j] = X[:, L.qj]
    data[:, C("v_cx_mps"):C("v_cx_mps") + 3] = current_velocities(current_vector(plant.current),
                                                                  np.ascontiguousarray(t, dtype=np.float64),
                                                                  np.ascontiguousarray(logs["v_current"]))
    data[:, C("breach")] = logs["breach"]
    data[:, C("mode")] = logs["mode"]
    data[:, C("roll_rad")] = np.arctan2(R_wb[:, 2, 1], R_wb[:, 2, 2])
    data[:, C("pitch_rad")] = -np.arcsin(np.clip(R_wb[:, 2, 0], -1.0, 1.0))
    data[:, C("yaw_rad")] = np.arctan2(R_wb[:, 1, 0], R_wb[:, 0, 0])
    return data
