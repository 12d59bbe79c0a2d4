"""The 3D scene (viser 1.x, bound to 127.0.0.1) drawn from a State and a Truth: arm links from
the DH chain, thruster arrows scaled by thrust, force arrow, target on the panel, and waypoints
picked by a click ray on the panel."""

from __future__ import annotations

import types

import numpy as np
import pytest

from uvms.bus.messages import Reference, State, Truth, WaypointsPath
from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.description import load_description
from uvms.server.kinematics import arm_frames_world
from uvms.server.scene import Scene


@pytest.fixture
def scene():
    desc = load_description(console_description(load_scenario("tank")))
    st = State(robot="uvms", t_s=2.0, step=2000, p_world_vehicle_m=(-0.45, 0.0, 0.1),
               q_world_vehicle=(0.9998875, 0.0, 0.0, 0.0149994), nu_body=(0.0,) * 6,
               q_joints_rad=(0.1, -0.2, 0.3, 0.0), qd_joints_radps=(0.0,) * 4, f_meas_N=4.0)
    tr = Truth(robot="uvms", t_s=2.0, f_true_N=4.5, p_world_tool_m=(0.008, 0.01, -0.01), e_true=(0.0,) * 6,
               u_thrust_N=(10.0, -5.0, 0.0, 2.0), current_world_mps=(0.1, 0.05, 0.0))
    ref = Reference(robot="uvms", t_s=0.0, path=WaypointsPath(points_m=((0.0, 0.0), (0.04, 0.0)), speed_mps=0.02),
                    start_t_s=1.0)
    console = types.SimpleNamespace(desc=desc, state=st, truth=tr, reference=ref, sim_time=lambda: 2.0)
    s = Scene(console, rate_hz=1.0)
    yield s
    s.close()


def test_the_scene_draws_the_state(scene):
    scene.update()
    c = scene.console
    frames = arm_frames_world(c.desc.arm, c.state.p_world_vehicle_m, c.state.q_world_vehicle, c.state.q_joints_rad)
    np.testing.assert_allclose(scene.arm.points[:, 0], frames[:-1], atol=1e-6)
    np.testing.assert_allclose(scene.arm.points[:, 1], frames[1:], atol=1e-6)
    assert scene.vehicle.position == pytest.approx(c.state.p_world_vehicle_m)
    # thruster arrows along their directions, as long as their thrust (half a hull at the rating)
    th = scene.thrusters.points
    lengths = np.linalg.norm(th[:, 1] - th[:, 0], axis=1)
    np.testing.assert_allclose(lengths, np.abs(c.truth.u_thrust_N) * scene._thr_scale, rtol=1e-5)
    # the force arrow pushes the tool back along -x, 0.4 m at f_max
    f = scene.force.points[0]
    assert f[1][0] - f[0][0] == pytest.approx(-4.5 * 0.4 / c.desc.force_max_N, rel=1e-5)
    # the target moved along the path: t = 2 s, 1 s after the reference started (0.02 m/s, min-jerk)
    assert 0.0 < scene.target.position[1] < 0.04 and scene.target.position[0] < c.desc.panel.x_m
    assert len(scene.path.points) == 239


def test_a_click_on_the_panel_picks_a_waypoint_for_the_clicking_session_only(scene):
    whose = {1: "alice", 2: "bob"}  # viser client id -> login session (the proxy's table, in the app)
    scene.session_of_client = whose.get
    ev = types.SimpleNamespace(ray_origin=(-1.0, 0.0, 0.0), ray_direction=(1.0, 0.02, -0.01), client_id=1)
    scene._on_panel_click(ev)
    assert scene.picks_for("alice") == (1, [pytest.approx((0.02, -0.01))])
    assert scene.picks_for("bob") == (0, [])
    scene._on_panel_click(types.SimpleNamespace(ray_origin=(-1.0, 0.0, 0.0), ray_direction=(1.0, 0.0, 0.03),
                                                client_id=2))
    assert scene.picks_for("bob") == (1, [pytest.approx((0.0, 0.03))]) and scene.picks_for("alice")[0] == 1
    # a connection no session opened (viser's port reached directly on 127.0.0.1) picks nothing
    scene._on_panel_click(types.SimpleNamespace(ray_origin=(-1.0, 0.0, 0.0), ray_direction=(1.0, 0.0, 0.0),
                                                client_id=7))
    assert scene.picks_for("alice")[0] == 1 and scene.picks_for("bob")[0] == 1
    scene.clear_picked("alice")
    assert scene.picks_for("alice") == (2, []) and len(scene.picks_for("bob")[1]) == 1


def test_a_camera_preset_moves_only_its_sessions_views(scene):
    class Cam:
        position = look_at = None

    class Client:
        def __init__(self, cid):
            self.client_id, self.camera = cid, Cam()

        def atomic(self):
            import contextlib

            return contextlib.nullcontext()

    clients = {1: Client(1), 2: Client(2), 3: Client(3)}
    scene.server.get_clients = lambda: clients
    scene.session_of_client = {1: "alice", 2: "bob", 3: "alice"}.get
    assert scene.set_camera("panel", "alice") == 2
    pos, look = scene._preset("panel")
    assert clients[1].camera.position == pos and clients[3].camera.look_at == look
    assert clients[2].camera.position is None  # bob's view did not move


def test_viser_listens_on_loopback_only(scene):
    assert scene.server.get_host() == "127.0.0.1" and scene.port > 0


def test_camera_presets(scene):
    for name in scene.PRESETS:
        assert scene.set_camera(name, "nobody") == 0  # no client connected: nothing to move, no error
    with pytest.raises(ValueError, match="unknown camera preset"):
        scene.set_camera("selfie", "nobody")
