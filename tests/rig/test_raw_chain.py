"""The rig's raw navigation chain in one process (no bus, no clock): a tank-2017 plant's sensor
samples through the stand-in's ROS conversions (rig/frames.py, in the rig configuration's frames:
ROS convention, the panel turned 2.2 rad in odom) and the adapter's RawNavigation with the rig's
estimator, against the same samples straight into the offline loop's estimator. The two estimates
agree (the stamps are whole nanoseconds, so the times differ by < 1 ns): whatever the closed loop
over processes does (docs/rig.md section 8), the frames and the fusion are the offline ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uvms.bus.sensing import CameraFix, ForceSample, ImuSample, JointSample
from uvms.nodes import RawScenarioPlant, rig_estimator
from uvms.rig.config import load_rig_config
from uvms.rig.frames import arrays_to_joint_state, body_to_imu, vehicle_to_pose
from uvms.rig.navigation import RawNavigation
from uvms.runner import sensing_for
from uvms.scenario import load_scenario, with_overrides

ROOT = Path(__file__).resolve().parents[2]


def _stamp(msg, ns: int) -> None:
    sec, nsec = divmod(ns, 1_000_000_000)
    msg.header.stamp = type(msg.header.stamp)(sec=sec, nanosec=nsec)


def test_the_raw_chain_estimates_what_the_offline_estimator_does():
    sc = with_overrides(load_scenario("tank"), {"sensors.preset": "tank-2017", "duration_s": 3.0})
    plant = RawScenarioPlant(sc)
    cfg = load_rig_config(ROOT / "docs" / "rig.tank-raw.toml")
    nav = RawNavigation(cfg, rig_estimator(cfg.navigation.estimator_params(), cfg.n_joints))
    _, offline = sensing_for(sc, plant.setup)
    n = plant.setup.model.n_joints
    epoch0 = 1_700_000_000 * 1_000_000_000
    tau = np.zeros(6 + n)  # open loop: the comparison is of the estimates, not of a control
    worst_p = worst_v = worst_q = 0.0
    compared = 0
    for k in range(3000):
        samples, _ = plant.sense()
        joints = []
        for sm in samples:  # in the stand-in's order: IMU, camera, force, then the joints
            offline.push(sm)
            ns = epoch0 + int(round(sm.t_meas_s * 1e9))
            if isinstance(sm, JointSample):
                joints.append((sm, ns))
            elif isinstance(sm, ImuSample):
                m = body_to_imu(sm.q_world_body, sm.omega_body_radps, sm.f_specific_body_mps2, cfg)
                _stamp(m, ns)
                nav.on_imu(m)
            elif isinstance(sm, CameraFix):
                m = vehicle_to_pose(sm.p_world_vehicle_m, sm.q_world_vehicle, cfg)
                _stamp(m, ns)
                nav.on_pose(m)
            elif isinstance(sm, ForceSample):
                nav.on_force(sm.f_normal_N, ns)
        t_nav = None
        for sm, ns in joints:
            qd = sm.qd_joints_radps if sm.qd_joints_radps is not None else np.zeros(n)
            js = arrays_to_joint_state(sm.q_joints_rad, qd, cfg)
            _stamp(js, ns)
            t_nav, _ = nav.on_joints(js)
            nav.check(t_nav)  # as the adapter does every cycle (its health every HEALTH_PERIOD_S)
        # from 0.5 s on: the offline estimator starts at the pose the vehicle was placed at, the
        # rig's at none, until its first camera fixes (the adapter withholds States until then)
        if t_nav is not None and k >= 500 and k % 50 == 49:
            a, b = offline.estimate(t_nav), nav.estimate(t_nav)
            worst_p = max(worst_p, float(np.max(np.abs(a.p_world_vehicle_m - b.p_world_vehicle_m))))
            worst_v = max(worst_v, float(np.max(np.abs(a.nu_body - b.nu_body))))
            worst_q = max(worst_q, float(np.max(np.abs(a.q_joints_rad - b.q_joints_rad))))
            compared += 1
        plant.step(tau)
    assert compared >= 45
    assert nav.received["imu"] > 200 and nav.received["pose"] > 60 and nav.received["joint_states"] > 2000
    assert sum(nav.refused.values()) == 0, nav.refused
    assert nav.trusted and nav.trusted_at_s < 1.0, nav.trusted_at_s  # the adapter sends States from then on
    # the same estimate: to 0.5 mm and 0.5 mm/s (the rig's estimator carries the rig's noise
    # figures, here the preset's own; its stamps are whole nanoseconds)
    assert worst_p < 5e-4 and worst_v < 5e-4 and worst_q < 1e-9, (worst_p, worst_v, worst_q)
