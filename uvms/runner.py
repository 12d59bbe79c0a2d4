"""``uvms run``: a scenario end to end: design checks, closed loop, outputs, exit status.

Exit status (README.md, Set up and run): 0 the run completed and held its envelopes, 1 it completed (or
stopped) with a breach, 2 bad input (an infeasible design included): nothing written but the
error.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uvms.compose import PlantSetup, plant_from_scenario
from uvms.controller.design import (DesignReport, SensingSummary, assumed_sensing, check_feasibility,
                                    design_knowledge, ppc_params_from_settings, sensing_report)
from uvms.controller.kinematics import robot_description
from uvms.controller.references import compile_reference
from uvms.controller.law import Law
from uvms.loop import controller_tau_max, ppc_controller, run_closed_loop
from uvms.verdict import true_errors


class DesignRefused(Exception):
    """The design assistant found a violated condition of section 3: do not run."""

    def __init__(self, report):
        self.report = report
        lines = [f"{c.name} ({c.channel}): {c.detail}" for c in report.violations]
        offer = getattr(report, "offer_text", lambda chs: "")(sorted({c.channel for c in report.violations}))
        if offer:
            lines.append(f"tightest envelopes offered (same M): {offer}")
        super().__init__("the scenario is infeasible:\n  " + "\n  ".join(lines))


@dataclass(frozen=True)
class Prepared:
    scenario: object
    plant: PlantSetup
    controller: Law
    report: object
    rng: np.random.Generator
    #: None (ideal sensing) or (sensor suite, state estimator): see uvms.loop.run_closed_loop
    sensing: tuple | None = None


def sensing_for(scenario, plant: PlantSetup) -> tuple | None:
    """The plant's sensor suite and the controller's estimator for ``scenario``'s ``[sensors]``
    (None for preset "ideal"). The estimator assumes its own datasheet-class noise figures
    (``EstimatorParams``' defaults), expects the sources the suite has, and starts from the
    pose the vehicle was placed at, at rest (what an operator knows when launching)."""
    from uvms.sim.sensing import suite_from_settings

    suite = suite_from_settings(scenario.sensors, force_sensor=scenario.robot.force_sensor,
                                n_joints=plant.model.n_joints, seed=scenario.seed,
                                loadcells=plant.loadcells, panel_x_m=scenario.contact.panel_x_m)
    if suite is None:
        return None
    from uvms.controller.estimator import EstimatorParams, StateEstimator

    L, x0 = plant.model.layout, plant.state0.x
    params = EstimatorParams(expected_sources=tuple(src.name for src in suite.sources))
    est = StateEstimator(params, plant.model.n_joints, p0_world_vehicle_m=x0[L.p],
                         q0_world_vehicle=x0[L.q])
    return suite, est


def initial_errors(scenario, plant: PlantSetup) -> np.ndarray:
    """The true e(0) of eq. 8 at the scenario's initial state."""
    kin, _ = robot_description(scenario.robot.preset)
    ref = compile_reference(scenario.reference)(0.0)
    e, _ = true_errors(plant.state0.x, plant.state0.contact, [ref.f_d_N], ref.p_d_m,
                       ref.R_world_desired, kin, plant.model.n_joints)
    return e[0]


def sensing_summary(scenario) -> SensingSummary:
    """What the law gets, for the design assistant: the control period, each signal group's
    latency (plus half its jitter), the noise per control sample, the estimator's bandwidth; from
    [timing], [noise] (preset "ideal") or the [sensors] tables, then [controller.design]'s
    declared figures on top (``assumed_sensing``)."""
    import math

    T = scenario.timing.control_period_s
    ref_fn = compile_reference(scenario.reference)
    f_max = max(ref_fn(float(t)).f_d_N for t in np.linspace(0.0, scenario.duration_s, 2001))
    tables = scenario.sensors.tables()
    if not tables:  # ideal: sim.sensors.measure() with [noise], the whole state every period
        nz = scenario.noise
        sigma_f = nz.relative_std * f_max
        if nz.force_lowpass_hz > 0:  # the sensor's own anti-alias filter at the physics rate
            a = 1.0 - math.exp(-2.0 * math.pi * nz.force_lowpass_hz * scenario.timing.physics_step_s)
            sigma_f *= math.sqrt(a / (2.0 - a))
        out = SensingSummary(control_period_s=T, source="ideal", force_noise_std_N=sigma_f,
                             force_bias_N=abs(nz.force_bias_N), velocity_noise_relative=nz.relative_std,
                             position_noise_std_m=nz.position_std_m, attitude_noise_std_rad=nz.attitude_std_rad,
                             joint_noise_std_rad=nz.joint_std_rad)
        return assumed_sensing(out, scenario.controller.design)
    from uvms.sim.sensing import white_std

    def late(t):
        return t.latency_s + 0.5 * t.jitter_s if t is not None and t.enabled else 0.0

    fo, en, imu = tables.get("force"), tables.get("encoders"), tables.get("imu")
    cells = 2.0 if scenario.robot.force_sensor == "loadcells" else 1.0  # 4 cells summed: sqrt(4)
    # per control sample: a sensor slower than the control rate holds each sample over several
    # periods, which the law's filters see as white noise of the same density at the control rate
    sigma_f = cells * math.hypot(white_std(fo.noise_density_N, max(fo.rate_hz, 1.0 / T)),
                                 fo.resolution_N / math.sqrt(12.0))
    bias_f = abs(fo.bias_N) + 2.0 * cells * fo.bias_walk_N * math.sqrt(scenario.duration_s)  # 2-sigma drift
    sig_q = math.hypot(white_std(en.noise_density_rad, en.rate_hz),
                       (2.0 * math.pi / en.counts_per_rev) / math.sqrt(12.0) if en.counts_per_rev else 0.0)
    sig_qd = white_std(en.rate_noise_density_radps, en.rate_hz)
    # the vehicle's position from the estimator: the IMU's accelerations corrected by the best
    # position fix (std s at rate r): a double integrator's steady Kalman filter, q = accel
    # density^2, R = s^2 / r: bandwidth (q / R)^(1/4), position std (sqrt 2 q^(1/4) R^(3/4))^(1/2),
    # velocity std (sqrt 2 q^(3/4) R^(1/4))^(1/2)
    fixes = [(t.position_std_m, t.rate_hz) for n, t in tables.items() if n == "camera" and t.enabled]
    fixes += [(t.noise_std_m, t.rate_hz) for n, t in tables.items() if n == "usbl" and t.enabled]
    q = (imu.accel_noise_density_mps2 if imu is not None and imu.enabled else 0.0) ** 2
    bw, s_p, s_v = None, 0.0, 0.0
    if fixes and q > 0:
        R = min(s * s / r for s, r in fixes)
        if R > 0:
            bw = (q / R) ** 0.25 / (2.0 * math.pi)
            s_p = math.sqrt(math.sqrt(2.0) * q**0.25 * R**0.75)
            s_v = math.sqrt(math.sqrt(2.0) * q**0.75 * R**0.25)
    dvl = tables.get("dvl")
    if dvl is not None and dvl.enabled:
        s_v = min(s_v, dvl.noise_std_mps) if s_v > 0 else dvl.noise_std_mps
    nav = late(imu) if imu is not None and imu.enabled else max(
        (late(t) for n, t in tables.items() if n in ("camera", "usbl", "dvl") and t.enabled), default=0.0)
    out = SensingSummary(control_period_s=T, source=scenario.sensors.preset, force_latency_s=late(fo),
                         joint_latency_s=late(en), navigation_latency_s=nav, force_noise_std_N=sigma_f,
                         force_bias_N=bias_f, vehicle_velocity_noise_std=s_v, joint_rate_noise_std_radps=sig_qd,
                         position_noise_std_m=s_p,
                         attitude_noise_std_rad=imu.attitude_std_rad if imu is not None and imu.enabled else 0.0,
                         joint_noise_std_rad=sig_q, estimator_bandwidth_hz=bw)
    return assumed_sensing(out, scenario.controller.design)


def design_report(scenario, plant: PlantSetup, params, sensing: SensingSummary | None = None):
    """Every condition of section 3 (``check_feasibility``) and the sensing's inequalities per
    channel (``check_sensing``: sampling with delay, noise against the margins, tracking), with
    the tightest envelopes the sensing allows."""
    ref_fn = compile_reference(scenario.reference)
    perf = scenario.performance
    sensing = sensing_summary(scenario) if sensing is None else sensing
    e0 = initial_errors(scenario, plant)
    base = check_feasibility(
        M_lower=params.M_lower, M_upper=params.M_upper, rho_inf=params.rho_inf,
        decay=params.decay, e0=e0, force_min_N=perf.force_min_N,
        force_max_N=perf.force_max_N, f_d=lambda t: ref_fn(t).f_d_N,
        duration_s=scenario.duration_s, dt_s=scenario.timing.control_period_s,
        noise_relative_std=scenario.noise.relative_std,
        force_filter_hz=params.force_filter_hz, force_noise_check=False)
    _, vd = robot_description(scenario.robot.preset)
    checks, offers = sensing_report(scenario.controller_settings(), params, sensing, e0=e0,
                                    duration_s=scenario.duration_s, tau_max=controller_tau_max(plant.model, vd))
    return DesignReport(base.checks + tuple(checks), offers=offers, notes=(str(sensing),))


def law_from_settings(settings, tau_max, sensing: SensingSummary | None = None) -> Law:
    """The control law of a scenario's controller settings (any mode), with the actuator limits
    of the composition root. What the offline loop and the controller node both run. The design
    knows the robot and the panel only through [controller.design] (``design_knowledge``) and the
    measurements through ``sensing`` (None: only the latencies [controller.design] declares; the
    bus's controller node has no [sensors] to take "nominal" ones from)."""
    kin, vd = robot_description(settings.robot)
    c = settings.controller
    if sensing is None:  # the controller node: what [controller.design] declares, no [sensors]
        sensing = assumed_sensing(SensingSummary(control_period_s=settings.control_period_s), c.design)
    if c.mode in ("paper", "hardened"):
        params, _ = ppc_params_from_settings(settings, tau_max, kin=kin, vehicle_dofs=vd, sensing=sensing)
        return ppc_controller(params)
    # baselines: the hardened design's bandwidths, filters and inner loop, a classical outer law
    from uvms.controller.baselines import baseline_init, baseline_params_from_ppc, baseline_step

    hard = settings.model_copy(update={"controller": c.model_copy(update={"mode": "hardened"})})
    params, _ = ppc_params_from_settings(hard, tau_max, kin=kin, vehicle_dofs=vd, sensing=sensing)
    kind = "pi" if c.mode == "baseline-pi" else "impedance"
    bp = baseline_params_from_ppc(params, kind, design_knowledge(settings, vehicle_dofs=vd).stiffness_bound_Npm)
    return Law(mode=c.mode, params=params, init=lambda inp, ref: baseline_init(bp, inp, ref),
               step=lambda st, inp, ref: baseline_step(bp, st, inp, ref), vehicle_dofs=tuple(vd))


def build_controller(scenario, plant: PlantSetup, sensing: SensingSummary | None = None) -> Law:
    _, vd = robot_description(scenario.robot.preset)
    sensing = sensing_summary(scenario) if sensing is None else sensing
    return law_from_settings(scenario.controller_settings(), controller_tau_max(plant.model, vd), sensing)


def prepare(scenario) -> Prepared:
    rng = np.random.default_rng(scenario.seed)
    plant = plant_from_scenario(scenario, rng)
    sensing = sensing_summary(scenario)
    ctrl = build_controller(scenario, plant, sensing)
    report = design_report(scenario, plant, ctrl.params, sensing)
    if not report.ok:
        raise DesignRefused(report)
    return Prepared(scenario, plant, ctrl, report, rng, sensing_for(scenario, plant))


class Progress:
    """On a terminal: one refreshed line (simulated time, real-time factor, breaches)."""

    def __init__(self, duration_s: float, stream=sys.stderr):
        self.duration = duration_s
        self.stream = stream
        self.tty = stream.isatty()
        self.last = 0.0

    def __call__(self, t_s: float, n_breaches: int, wall_s: float) -> None:
        if not self.tty or time.perf_counter() - self.last < 0.5:
            return
        self.last = time.perf_counter()
        rtf = t_s / wall_s if wall_s > 0 else 0.0
        pct = 100.0 * t_s / self.duration if self.duration > 0 else 100.0
        self.stream.write(f"\r  t = {t_s:7.2f} / {self.duration:g} s ({pct:5.1f} %)  "
                          f"{rtf:5.1f}x real time  breaches: {n_breaches}   ")
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\r" + " " * 78 + "\r")
            self.stream.flush()


def execute_run(scenario, out_dir: Path, recording: bool = True, report_figures: bool = False,
                stop_on_breach: bool = False, csv: bool = False) -> tuple[int, dict]:
    """Run a scenario and write its outputs (``csv``: timeseries.csv beside the Parquet); returns
    (exit status, summary)."""
    from uvms.outputs import write_run
    from uvms.scenario import dump_scenario

    prep = prepare(scenario)
    progress = Progress(scenario.duration_s)
    run = run_closed_loop(prep.plant, prep.controller, scenario, prep.rng, progress=progress,
                          stop_on_breach=stop_on_breach, sensing=prep.sensing)
    progress.done()
    run.meta["design_warnings"] = [f"{c.name} ({c.channel}): {c.detail}"
                                   for c in prep.report.warnings]
    summary = write_run(run, dump_scenario(scenario), out_dir, recording=recording, csv=csv)
    if report_figures:
        from uvms.report import main_report

        main_report(out_dir)
    return (0 if summary["ok"] else 1), summary
