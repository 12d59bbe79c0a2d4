"""The recovery approach (controller.approach) in closed loop with the team's plant (uvms.sim, the
paper-sim scenario with its current and 5 % noise), and its guards.

The loop below is the offline loop's (sample the sensors, run the controller, step the plant),
with the node's hand-over: approach_step until its phase is "contact", then the law is
initialised at that very sample and runs from there. True signals (force, tool pose) come from
the plant, never from the measurement."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from uvms.compose import plant_from_scenario
from uvms.controller.approach import (
    ApproachParams,
    approach_init,
    approach_step,
    contact_problem,
    contact_window,
)
from uvms.controller.kinematics import quat_to_rot, robot_description, tool_pose, tool_pose_body
from uvms.controller.ppc import ControllerInput
from uvms.controller.references import compile_reference
from uvms.controller.supervisor import Supervisor, apply_op, effort_allowed, on_approach_outcome
from uvms.controller.transforms import orientation_error
from uvms.verdict import envelope_violations
from uvms.runner import build_controller
from uvms.scenario import load_scenario
from uvms.sim.plant import initial_state, plant_step, true_signals
from uvms.sim.sensors import initial_sensor_state, measure

SCENARIO = load_scenario("paper-sim")
KIN, _ = robot_description(SCENARIO.robot.preset)
PERF = SCENARIO.performance


def _plant_off_the_panel(gap_m: float, seed: int = 3, dy_m: float = 0.0):
    """paper-sim's plant with the tool ``gap_m`` in front of the panel (at rest, no contact), ``dy_m``
    further along y than the scenario's start."""
    rng = np.random.default_rng(seed)
    plant = plant_from_scenario(SCENARIO, rng)
    p_tool = plant.state0.contact[4:7].copy()
    p_tool[0] = plant.model.params.contact.panel_x_m - gap_m
    p_tool[1] += dy_m
    st = initial_state(plant.model, p_tool, SCENARIO.initial.vehicle_rpy_rad, SCENARIO.initial.joints_rad,
                       plant.state0.current)
    assert st.contact[0] == 0.0  # no contact at the start
    sst = initial_sensor_state(true_signals(plant.model, st), plant.noise, plant.loadcells)
    return plant, st, sst, rng


def _sense(plant, st, sst, dt, rng):
    """The controller's input from the plant's sensors at ``st`` (ideal sensing), and the sensors' state."""
    meas, sst = measure(true_signals(plant.model, st), plant.sensor_kind, plant.noise, plant.loadcells, sst, dt, rng)
    return ControllerInput(meas.t_s, meas.p_world_vehicle_m, meas.q_world_vehicle, meas.nu_body,
                           meas.q_joints_rad, meas.qd_joints_radps, meas.f_meas_N), sst


def _true_errors(plant, st, ref) -> np.ndarray:
    """The true e of eq. (8) (the plant's force and tool pose), as uvms.loop logs it."""
    L = plant.model.layout
    _, R_bt = tool_pose_body(KIN, st.x[L.qj])
    p = st.contact[4:7]
    e_o = orientation_error(quat_to_rot(st.x[L.q]) @ R_bt, ref.R_world_desired)
    return np.r_[st.contact[0] - ref.f_d_N, p[1] - ref.p_d_m[0], p[2] - ref.p_d_m[1], e_o]


def _run(gap_m: float, A: ApproachParams, track_s: float, max_s: float = 20.0, dy_m: float = 0.0):
    """Approach from ``gap_m`` off the panel, then (at contact) the law for ``track_s``."""
    plant, st, sst, rng = _plant_off_the_panel(gap_m, dy_m=dy_m)
    law = build_controller(SCENARIO, plant)
    P = law.params
    ref_fn = compile_reference(SCENARIO.reference)
    dt = plant.control_period_s
    out = SimpleNamespace(phases=[], f_true=[], v_true=[], t=[], x=[], taus=[], handover=None, cst0=None,
                          rows=[], reason="", tau_after_end=[])
    ast, cst, t_end = None, None, None
    x_prev = st.contact[4]
    for k in range(int(round(max_s / dt))):
        inp, sst = _sense(plant, st, sst, dt, rng)
        ref = ref_fn(st.t_s)
        if cst is None:
            if ast is None:
                ast = approach_init(P, A, inp)
            tau, at, ast = approach_step(P, A, ast, inp, ref)
            out.phases.append(at.phase)
            out.f_true.append(st.contact[0])
            out.v_true.append((st.contact[4] - x_prev) / dt)
            out.t.append(st.t_s)
            out.x.append(st.contact[4])
            if at.phase == "contact":  # the node's hand-over: the law starts at this sample
                out.handover, out.reason, out.e_handover = st.t_s, at.reason, _true_errors(plant, st, ref)
                cst = law.init(inp, ref)
                out.cst0 = cst
                tau, tel, cst = law.step(cst, inp, ref)
                t_end = st.t_s + track_s
            elif at.phase == "failed":
                out.reason = at.reason
                out.tau_after_end.append(np.array(tau))
                if t_end is None:
                    t_end = st.t_s + 0.5  # keep stepping a little: the effort must stay zero
        else:
            tau, tel, cst = law.step(cst, inp, ref)
            e = _true_errors(plant, st, ref)
            rho = np.asarray(tel.rho)
            out.rows.append((st.t_s, e, -P.M_lower * rho, P.M_upper * rho, tel.breach))
        out.taus.append(np.array(tau))
        if t_end is not None and st.t_s >= t_end:
            break
        x_prev = st.contact[4]
        st = plant_step(plant.model, st, np.asarray(tau, dtype=float), plant.step, plant.current, rng)
    out.P = P
    return out


def _envelope_run(rows) -> SimpleNamespace:
    """The tracking part as the columns uvms.loop.envelope_violations reads."""
    cols = {"t_s": np.array([r[0] for r in rows])}
    for i, c in enumerate(("f", "y", "z", "o1", "o2", "o3")):
        cols[f"e_{c}"] = np.array([r[1][i] for r in rows])
        cols[f"lo_{c}"] = np.array([r[2][i] for r in rows])
        cols[f"hi_{c}"] = np.array([r[3][i] for r in rows])
    return SimpleNamespace(columns=cols)


def _params(**kw) -> ApproachParams:
    return ApproachParams(force_min_N=PERF.force_min_N, force_max_N=PERF.force_max_N, **kw)


def test_contact_window_of_table_4():
    """Table 4: the law's start window (f_d - 3.9, f_d + 1) = (0.1, 5) N and (f_min, f_max) = (0.1, 5) N
    agree; 10 % of it on each side is 0.49 N."""
    law = build_controller(SCENARIO, plant_from_scenario(SCENARIO, np.random.default_rng(0)))
    lo, hi = contact_window(law.params, _params(), 4.0)
    assert lo == pytest.approx(0.59) and hi == pytest.approx(4.51)
    assert contact_problem(law.params, _params(), 0.0, 4.0).startswith("force 0 N not inside the contact window")
    assert contact_problem(law.params, _params(), 4.0, 4.0) is None
    assert contact_problem(law.params, _params(), float("nan"), 4.0) is not None
    # f_d = 1 N: the law's own window (1 - 3.9, 1 + 1) caps the top at 2 N
    lo, hi = contact_window(law.params, _params(margin_N=0.0), 1.0)
    assert (lo, hi) == (pytest.approx(0.1), pytest.approx(2.0))
    assert "is empty" in contact_problem(law.params, _params(margin_N=3.0), 1.0, 1.0)


def test_approach_params_are_checked():
    for bad in ({"speed_mps": 0.0}, {"speed_mps": float("nan")}, {"max_distance_m": -1.0}, {"dwell_s": 0.0},
                {"speed_limit_mps": 0.01}, {"force_min_N": 5.0, "force_max_N": 5.0}, {"hold_window_fraction": 1.0}):
        with pytest.raises(ValueError, match="ApproachParams"):
            ApproachParams(**bad)
    A = ApproachParams(speed_mps=0.03, max_distance_m=0.1)
    assert A.max_time_s == pytest.approx(2 * 0.1 / 0.03 + 5.0) and A.speed_limit_mps == pytest.approx(0.06)
    with pytest.raises(Exception):
        A.speed_mps = 1.0  # frozen


def test_approach_reaches_contact_below_its_speed_and_the_law_then_holds_its_envelopes():
    """3 cm off the panel at 3 cm/s (a non-default speed): contact without exceeding f_max, the
    tool's true normal speed below the bound, then the law re-initialised at contact holds every
    true error strictly inside its envelope for 5 s."""
    A = _params(speed_mps=0.03)
    r = _run(0.03, A, track_s=5.0)
    assert r.handover is not None, r.reason
    assert r.cst0.breach is None  # the law's initialisation at contact is feasible
    assert r.cst0.t0_s == pytest.approx(r.handover)  # new envelopes from the contact sample on
    f = np.array(r.f_true)
    assert f.max() < PERF.force_max_N
    lo, hi = contact_window(r.P, A, 4.0)
    assert lo < f[-1] < hi  # the true force at hand-over is inside the window too
    v = np.array(r.v_true)
    assert v.max() < 1.2 * A.speed_mps, v.max()  # the bound (3 cm/s) plus the loop's ripple
    assert v.max() > 0.8 * A.speed_mps  # and it did move at about that speed
    # the law, from contact on
    assert len(r.rows) * r.P.dt_s >= 5.0 - 1e-9
    assert not any(row[4] for row in r.rows), "a breach after the hand-over"
    assert envelope_violations(_envelope_run(r.rows)) == []
    f_track = np.array([row[1][0] for row in r.rows]) + 4.0
    assert PERF.force_min_N < f_track.min() and f_track.max() < PERF.force_max_N
    assert abs(f_track[-1] - 4.0) < 0.1


def test_a_start_far_along_the_path_is_brought_back_inside_the_laws_start_window():
    """The tool 17 cm off the path in y (the law's start window is 0.2 m, the approach holds y within
    half of it): the approach moves y back while it approaches, hands over with |e_y| below 3/4 of
    the window, and the law then holds every envelope for 3 s."""
    r = _run(0.03, _params(speed_mps=0.03), track_s=3.0, dy_m=0.12)
    assert r.handover is not None, r.reason
    assert abs(r.e_handover[1]) < 0.75 * 0.2 and r.cst0.breach is None
    assert not any(row[4] for row in r.rows) and envelope_violations(_envelope_run(r.rows)) == []


@pytest.mark.parametrize("guard, kw, text", [
    ("distance", {"max_distance_m": 0.03}, "no contact within 0.03 m of travel"),
    ("time", {"max_time_s": 0.8}, "no contact within 0.8 s"),
])
def test_no_panel_within_the_guard_stops_holds_and_disarms_with_zero_effort(guard, kw, text):
    """10 cm off the panel with a 3 cm (or 0.8 s) guard: it stops, holds, fails; the supervisor
    disarms; the effort is zero from then on; no contact was ever made."""
    A = _params(**kw)
    r = _run(0.10, A, track_s=0.0, max_s=6.0)
    assert r.handover is None and text in r.reason
    assert "stopping" in r.phases and r.phases[-1] == "failed"
    i_stop = r.phases.index("stopping")
    assert all(p == "moving" for p in r.phases[:i_stop])
    assert max(r.f_true) == 0.0
    assert r.tau_after_end and all(not np.any(t) for t in r.tau_after_end)
    sup = on_approach_outcome(Supervisor("approach", "approach by operator"), "failed", r.reason)
    assert sup.state == "disarmed" and not effort_allowed(sup) and text in sup.reason and sup.needs_reinit
    if guard == "distance":  # it stopped about where the guard is (plus the stopping distance)
        travel = max(r.x) - r.x[0]
        assert 0.03 <= travel < 0.03 + 0.01, travel


def _resting_input(t_s: float, f_N: float, surge_mps: float = 0.0, q0=(0.0, 1.3, -1.3, 0.0)) -> ControllerInput:
    q0 = np.array(q0)
    p_tool, _ = tool_pose(KIN, np.zeros(3), np.eye(3), q0)
    nu = np.zeros(6)
    nu[0] = surge_mps
    return ControllerInput(t_s, -p_tool + np.array([-0.05, 0.0, 0.0]), np.array([1.0, 0, 0, 0]), nu, q0, np.zeros(4), f_N)


def _ref():
    return compile_reference(SCENARIO.reference)(0.0)


@pytest.fixture(scope="module")
def P():
    return build_controller(SCENARIO, plant_from_scenario(SCENARIO, np.random.default_rng(0))).params


def test_a_too_fast_tool_stops_the_approach_after_the_settling_time(P):
    A = _params()
    st = approach_init(P, A, _resting_input(0.0, 0.0))
    phases = []
    for k in range(1, 900):  # the vehicle rushes toward the panel at 0.1 m/s
        _, at, st = approach_step(P, A, st, _resting_input(k * 1e-3, 0.0, surge_mps=0.1), _ref())
        phases.append(at.phase)
    assert phases[:int(A.settle_s / 1e-3) - 1] == ["moving"] * (int(A.settle_s / 1e-3) - 1)  # not before
    assert "stopping" in phases and "above the limit 0.04 m/s" in st.reason


def test_the_force_ceiling_and_a_bad_input_stop_it_at_once(P):
    A = _params()
    st = approach_init(P, A, _resting_input(0.0, 0.0))
    st = replace(st, f_filt_N=6.0)
    _, at, st2 = approach_step(P, A, st, _resting_input(1e-3, 6.0), _ref())
    assert at.new_phase == "stopping" and "ceiling" in st2.reason
    bad = _resting_input(1e-3, float("nan"))
    tau, at, st3 = approach_step(P, A, st, bad, _ref())
    assert at.phase == "failed" and not np.any(tau) and np.all(np.isfinite(tau))
    assert approach_init(P, A, bad).phase == "failed"


def test_the_supervisor_goes_to_approach_without_contact_and_back():
    why = "force 0 N not inside the contact window (0.59, 4.51) N"
    # an arm without contact approaches, even with the law latched at its re-initialisation off the panel
    d = apply_op(Supervisor("disarmed", "reset", needs_reinit=False), "arm", state_fresh=True, law_breached=True,
                 no_contact=why)
    assert d.accepted and d.supervisor.state == "approach" and why in d.reason and effort_allowed(d.supervisor)
    # a latched breach-safe still needs a reset; a stale state still refuses
    assert not apply_op(Supervisor("breach-safe"), "arm", state_fresh=True, law_breached=True, no_contact=why).accepted
    assert not apply_op(Supervisor(), "arm", state_fresh=False, law_breached=False, no_contact=why).accepted
    sup = d.supervisor
    assert apply_op(sup, "arm", state_fresh=True, law_breached=True, no_contact=why).reason == "already approaching the panel"
    for name, state in (("disarm", "disarmed"), ("estop", "estop"), ("reset", "disarmed")):
        out = apply_op(sup, name, state_fresh=True, law_breached=False).supervisor
        assert out.state == state and not effort_allowed(out) and out.needs_reinit == (name != "estop")
    # contact hands over to armed (the lease kept); a failure disarms
    leased = Supervisor("approach", "approach by pilot alice", lease="L-1", holder="alice")
    armed = on_approach_outcome(leased, "contact", "contact: force 0.6 N")
    assert armed.state == "armed" and armed.lease == "L-1" and armed.holder == "alice"
    assert on_approach_outcome(Supervisor(), "contact", "x") == Supervisor()  # not approaching: unchanged


def _tank():
    """The tank scenario's plant, law, approach parameters and reference (seeded as the scenario)."""
    s = load_scenario("tank")
    kin, _ = robot_description(s.robot.preset)
    rng = np.random.default_rng(s.seed)
    plant = plant_from_scenario(s, rng)
    law = build_controller(s, plant)
    # as the controller node gives it (controller/node.py _approach): the law's nominal posture
    A = ApproachParams(force_min_N=s.performance.force_min_N, force_max_N=s.performance.force_max_N,
                       posture_rad=tuple(s.initial.joints_rad))
    return s, kin, rng, plant, plant.model.layout, law, law.params, A, compile_reference(s.reference)


def _tank_turned_off_the_panel(d_yaw_rad: float, d_wrist_rad: float = 0.0):
    """The tank 2 cm off the panel, its vehicle yawed and its wrist (the 4th joint) turned from the
    scenario's start: ``_tank()``'s tuple, then the plant state, the sensor state and the period."""
    s, kin, rng, plant, L, law, P, A, ref_fn = _tank()
    p_tool = plant.state0.contact[4:7].copy()
    p_tool[0] = plant.model.params.contact.panel_x_m - 0.02  # 2 cm off the panel
    rpy = np.asarray(s.initial.vehicle_rpy_rad, dtype=float) + [0.0, 0.0, d_yaw_rad]
    q0 = np.asarray(s.initial.joints_rad, dtype=float) + [0.0, 0.0, 0.0, d_wrist_rad]
    st = initial_state(plant.model, p_tool, tuple(rpy), tuple(q0), plant.state0.current)
    sst = initial_sensor_state(true_signals(plant.model, st), plant.noise, plant.loadcells)
    return s, kin, rng, plant, L, law, P, A, ref_fn, st, sst, plant.control_period_s


def _tool_rotation(kin, L, st) -> np.ndarray:
    """R_world_tool of the plant's true state."""
    return quat_to_rot(st.x[L.q]) @ tool_pose_body(kin, st.x[L.qj])[1]


def test_the_tank_recovers_after_an_estop_that_left_it_off_the_panel_and_off_the_path():
    """The tank (4-DoF vehicle, passive roll and pitch): tracking, an e-stop at 1 s (the plant's own
    safe effort: no thrust, joints braked), the tool pushed off the panel and, with no thrust holding
    its depth, more than its 0.1 m position window off the path in z; the approach brings z back
    within the hold window while it approaches, and the law re-initialised at contact holds every
    true error inside its envelope for 4 s."""
    from uvms.sim.node import safe_command

    s, kin, rng, plant, L, law, P, A, ref_fn = _tank()
    st, sst, dt = plant.state0, plant.sensor_state0, plant.control_period_s
    mode, cst, ast, e_start, rows = "track", None, None, None, []
    for k in range(int(round(14.0 / dt))):
        inp, sst = _sense(plant, st, sst, dt, rng)
        ref = ref_fn(st.t_s)
        if mode == "track":
            if cst is None:
                cst = law.init(inp, ref)
            tau, tel, cst = law.step(cst, inp, ref)
            assert not tel.breach
            if st.t_s >= 1.0:
                mode = "estop"
        elif mode == "estop":
            tau = safe_command(plant, st.x)
            if st.contact[0] == 0.0 and st.contact[4] < -0.02:  # 2 cm in front of the panel
                mode = "approach"
                e_start = np.r_[0.0, st.contact[5:7] - ref.p_d_m]
                assert abs(e_start[2]) > P.M_upper[2]  # the law could not start here (|e_z| > 0.1 m)
        elif mode == "approach":
            if ast is None:
                ast = approach_init(P, A, inp)
            tau, at, ast = approach_step(P, A, ast, inp, ref)
            assert at.phase in ("moving", "contact"), at.reason
            assert st.contact[0] < s.performance.force_max_N
            if at.phase == "contact":
                cst = law.init(inp, ref)
                assert cst.breach is None
                tau, tel, cst = law.step(cst, inp, ref)
                mode, t_hand = "tracking", st.t_s
        else:
            tau, tel, cst = law.step(cst, inp, ref)
            rho = np.asarray(tel.rho)
            e = np.r_[st.contact[0] - ref.f_d_N, st.contact[5:7] - ref.p_d_m,
                      orientation_error(quat_to_rot(st.x[L.q]) @ tool_pose_body(kin, st.x[L.qj])[1],
                                        ref.R_world_desired)]
            rows.append((st.t_s, e, -P.M_lower * rho, P.M_upper * rho, tel.breach))
            if st.t_s >= t_hand + 4.0:
                break
        st = plant_step(plant.model, st, np.asarray(tau, dtype=float), plant.step, plant.current, rng)
    assert mode == "tracking" and e_start is not None
    assert rows and rows[-1][0] >= t_hand + 4.0 - 1e-9
    assert not any(r[4] for r in rows) and envelope_violations(_envelope_run(rows)) == []


def test_the_scenarios_approach_section_reaches_the_params_strictly():
    """[controller.approach]: every key maps to ApproachParams ("auto" resolved there), a bad key
    or value names itself and its rule."""
    from uvms.controller.approach import approach_params
    from uvms.controller.config import ApproachConfig
    from uvms.scenario import ScenarioError, loads_scenario

    s = loads_scenario("[controller.approach]\nspeed_mps = 0.03\nmax_time_s = 12.0\ndwell_s = 0.2\n")
    A = approach_params(s.controller.approach)
    assert (A.speed_mps, A.max_time_s, A.dwell_s, A.speed_limit_mps) == (0.03, 12.0, 0.2, 0.06)
    assert approach_params(ApproachConfig()) == ApproachParams()  # the defaults agree
    # the speed override (UVMS_APPROACH_SPEED_MPS) keeps an "auto" limit at twice the new speed
    assert approach_params(ApproachConfig(), speed_mps=0.05).speed_limit_mps == pytest.approx(0.1)
    for text, why in (("speed = 1", "controller.approach.speed: unknown key"),
                      ("speed_mps = -0.01", "controller.approach.speed_mps: must be"),
                      ("hold_window_fraction = 1.0", "controller.approach.hold_window_fraction: must be strictly between 0 and 1"),
                      ("speed_mps = 0.05\nspeed_limit_mps = 0.04", "controller.approach.speed_limit_mps: must be > speed_mps (0.05)")):
        with pytest.raises(ScenarioError) as e:
            loads_scenario("[controller.approach]\n" + text + "\n")
        assert why in str(e.value), str(e.value)


def test_a_tank_turned_away_from_the_panel_turns_back_before_the_law_takes_over():
    """The soak's failure (docs/faults.md "Soak"): after a retract the disarmed tank drifted and
    turned, so its tool's orientation error was outside the law's window (|e_o| < 0.3); the approach
    held that orientation, made contact, and the law could not start ("approach failed: the law
    cannot start at contact"). Now the approach turns the tool back to the reference's orientation
    while it approaches, hands over with the orientation inside the window, and the law then holds
    every true error inside its envelope for 3 s."""
    s, kin, rng, plant, L, law, P, A, ref_fn, st, sst, dt = _tank_turned_off_the_panel(0.45)  # 0.45 rad away

    def e_true(st, ref):
        return np.r_[st.contact[0] - ref.f_d_N, st.contact[5:7] - ref.p_d_m,
                     orientation_error(_tool_rotation(kin, L, st), ref.R_world_desired)]

    e0 = e_true(st, ref_fn(0.0))
    assert np.max(np.abs(e0[3:])) > P.M_upper[3]  # the law could not start with this orientation
    ast, cst, t_hand, rows = None, None, None, []
    for _ in range(int(round(40.0 / dt))):
        inp, sst = _sense(plant, st, sst, dt, rng)
        ref = ref_fn(st.t_s)
        if cst is None:
            if ast is None:
                ast = approach_init(P, A, inp)
            tau, at, ast = approach_step(P, A, ast, inp, ref)
            assert at.phase in ("moving", "contact"), at.reason
            if at.phase == "contact":
                assert np.all(np.abs(e_true(st, ref)[3:]) < P.M_upper[3:])  # turned back inside the window
                cst = law.init(inp, ref)
                assert cst.breach is None
                tau, tel, cst = law.step(cst, inp, ref)
                t_hand = st.t_s
        else:
            tau, tel, cst = law.step(cst, inp, ref)
            rho = np.asarray(tel.rho)
            rows.append((st.t_s, e_true(st, ref), -P.M_lower * rho, P.M_upper * rho, tel.breach))
            if st.t_s >= t_hand + 3.0:
                break
        st = plant_step(plant.model, st, np.asarray(tau, dtype=float), plant.step, plant.current, rng)
    assert t_hand is not None, "no hand-over"
    assert rows and rows[-1][0] >= t_hand + 3.0 - 1e-9
    assert not any(r[4] for r in rows) and envelope_violations(_envelope_run(rows)) == []


@pytest.mark.parametrize("d_wrist_rad,d_yaw_rad", [(2.5, 0.0), (0.0, 1.2)], ids=["wrist-spun-2.5", "yawed-1.2"])
def test_a_tool_turned_half_round_turns_back_along_the_geodesic_before_the_law_takes_over(d_wrist_rad, d_yaw_rad):
    """The next soak's failure (docs/method.md "Recovery", "Half round"): e_o (8c) vanishes at
    180 deg as at 0, so a tool turned far round looked inside the window; the L-based turn drove it
    on to 180 deg, contact came at once, and the law could not start ("breach on orientation, value
    -1"). Now, 2 cm off the panel with the wrist spun by 2.5 rad (143 deg off) or the vehicle yawed
    by 1.2 rad: the approach turns back along the geodesic, at most turn_rate_radps, before it moves
    toward the panel; it hands over with the angle below 90 deg and the errors inside the window, and
    the law then holds every true error inside its envelope for 5 s."""
    from uvms.controller.transforms import relative_cos

    s, kin, rng, plant, L, law, P, A, ref_fn, st, sst, dt = _tank_turned_off_the_panel(d_yaw_rad, d_wrist_rad)

    def R_tool(st):
        return _tool_rotation(kin, L, st)

    assert relative_cos(R_tool(st), ref_fn(0.0).R_world_desired) < 0.5  # more than 60 deg off
    ast, cst, t_hand, rows, w_max, R_prev = None, None, None, [], 0.0, None
    for _ in range(int(round(40.0 / dt))):
        inp, sst = _sense(plant, st, sst, dt, rng)
        ref = ref_fn(st.t_s)
        if cst is None:
            if ast is None:
                ast = approach_init(P, A, inp)
            tau, at, ast = approach_step(P, A, ast, inp, ref)
            assert at.phase in ("moving", "contact"), at.reason
            R = R_tool(st)
            if R_prev is not None:  # the true turn rate over one sample, rad/s
                w_max = max(w_max, float(np.arccos(relative_cos(R, R_prev))) / dt)
            R_prev = R
            if at.phase == "contact":
                R = R_tool(st)
                assert relative_cos(R, ref.R_world_desired) > 0.9  # turned back, not half round
                assert np.all(np.abs(orientation_error(R, ref.R_world_desired)) < P.M_upper[3:])
                cst = law.init(inp, ref)
                assert cst.breach is None
                tau, tel, cst = law.step(cst, inp, ref)
                t_hand = st.t_s
        else:
            tau, tel, cst = law.step(cst, inp, ref)
            rho = np.asarray(tel.rho)
            e = np.r_[st.contact[0] - ref.f_d_N, st.contact[5:7] - ref.p_d_m,
                      orientation_error(R_tool(st), ref.R_world_desired)]
            rows.append((st.t_s, e, -P.M_lower * rho, P.M_upper * rho, tel.breach))
            if st.t_s >= t_hand + 5.0:
                break
        st = plant_step(plant.model, st, np.asarray(tau, dtype=float), plant.step, plant.current, rng)
    assert t_hand is not None, "no hand-over"
    # the turn's rate bound, as the vehicle and the arm follow it (measured 0.36 and 0.40 rad/s)
    assert w_max < 1.5 * A.turn_rate_radps, w_max
    assert rows and rows[-1][0] >= t_hand + 5.0 - 1e-9
    assert not any(r[4] for r in rows) and envelope_violations(_envelope_run(rows)) == []


def test_the_approach_pulls_the_arm_to_the_laws_nominal_posture_when_given():
    """``posture_rad`` (the controller gives the law's first nominal posture) is the posture task's
    target from the start, whatever posture the arm starts in; without it, the start's posture; a
    non-finite one is refused naming the field."""
    s, kin, rng, plant, L, law, P, A, ref_fn, st, sst, dt = _tank_turned_off_the_panel(0.0, d_wrist_rad=1.0)
    inp, _ = _sense(plant, st, sst, dt, rng)
    assert np.allclose(approach_init(P, A, inp).q_nom, s.initial.joints_rad)
    q_start = approach_init(P, replace(A, posture_rad=None), inp).q_nom
    assert abs(q_start[3] - (s.initial.joints_rad[3] + 1.0)) < 0.05  # the spun wrist, as measured
    with pytest.raises(ValueError, match="posture_rad"):
        ApproachParams(posture_rad=(0.0, float("nan"), 0.0, 0.0))
