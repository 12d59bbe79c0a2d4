"""The 3D scene (viser 1.x, bound to 127.0.0.1) drawn from a State and a Truth: the robot from
its URDF (sim/urdf.py, through viser.extras.ViserUrdf) with its joints from State, thruster
arrows scaled by thrust and labelled, the force arrow labelled, the tool coloured by the envelope
margin, the target on the panel, and waypoints picked by a click ray on the panel."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import msgspec
import numpy as np
import pytest

from uvms.bus.messages import Reference, State, Truth, WaypointsPath
from uvms.core.rotations import quat_to_rot
from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.description import load_description
from uvms.recording.palette import DARK_RED, GREEN, RED
from uvms.server.kinematics import arm_frames_world
from uvms.server.scene import Scene, envelope_margin, margin_colour

sys.path.insert(0, str(Path(__file__).parent))
from console_helpers import VISER_CAMERA  # noqa: E402


def _console():
    """A console's latest data as the scene reads it: the tank at rest near the panel, a reference."""
    desc = load_description(console_description(load_scenario("tank")))
    st = State(robot="uvms", t_s=2.0, step=2000, p_world_vehicle_m=(-0.45, 0.0, 0.1),
               q_world_vehicle=(0.9998875, 0.0, 0.0, 0.0149994), nu_body=(0.0,) * 6,
               q_joints_rad=(0.1, -0.2, 0.3, 0.0), qd_joints_radps=(0.0,) * 4, f_meas_N=4.0)
    tr = Truth(robot="uvms", t_s=2.0, f_true_N=4.5, p_world_tool_m=(0.008, 0.01, -0.01), e_true=(0.0,) * 6,
               u_thrust_N=(10.0, -5.0, 0.0, 2.0), current_world_mps=(0.1, 0.05, 0.0))
    ref = Reference(robot="uvms", t_s=0.0, path=WaypointsPath(points_m=((0.0, 0.0), (0.04, 0.0)), speed_mps=0.02),
                    start_t_s=1.0)
    return types.SimpleNamespace(desc=desc, state=st, truth=tr, reference=ref, sim_time=lambda: 2.0, telemetry=None)


@pytest.fixture
def scene():
    s = Scene(_console(), rate_hz=1.0)
    yield s
    s.close()


def _nodes(scene) -> dict:
    return scene.server.scene._handle_from_node_name  # viser 1.x: node name -> handle


def _world_pose(scene, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(p, R) of scene node ``name`` in the world: its ancestors' poses composed."""
    nodes, parts = _nodes(scene), name.strip("/").split("/")
    p, R = np.zeros(3), np.eye(3)
    for k in range(1, len(parts) + 1):
        h = nodes.get("/" + "/".join(parts[:k]))
        if h is None:
            continue
        p = p + R @ np.asarray(h.position, float)
        R = R @ quat_to_rot(np.asarray(h.wxyz, float))
    return p, R


def test_every_link_of_the_urdf_is_in_viser_scene(scene):
    import io

    import yourdfpy

    u = yourdfpy.URDF.load(io.StringIO(scene.desc.urdf))
    names = set(_nodes(scene))
    drawn = {n.rsplit("/", 1)[-1] for n in names if n.startswith("/vehicle/visual/")}
    assert set(u.link_map) - {"base_link"} <= drawn
    for want in ("hull", "duct", "link", "tip"):  # the visuals: hull, thruster ducts, arm links, tool
        assert any(n.rsplit("/", 1)[-1].startswith(want) for n in names if n.startswith("/vehicle/visual/")), want
    assert scene.robot.get_actuated_joint_names() == ("arm_joint_1", "arm_joint_2", "arm_joint_3", "arm_joint_4")


def test_the_scene_draws_the_state(scene):
    scene.update()
    c = scene.console
    st = c.state
    # the robot's root is the vehicle's pose, its joints are State's: the tool where the DH chain puts it
    assert scene.vehicle.position == pytest.approx(st.p_world_vehicle_m)
    tool = next(n for n in _nodes(scene) if n.endswith("/tool"))
    p_tool, _ = _world_pose(scene, tool)
    frames = arm_frames_world(c.desc.arm, st.p_world_vehicle_m, st.q_world_vehicle, st.q_joints_rad)
    np.testing.assert_allclose(p_tool, frames[-1], atol=1e-5)
    # new joint angles move the drawn arm
    c.state = msgspec.structs.replace(st, q_joints_rad=(0.5, 0.4, -0.3, 1.0))
    scene.update()
    frames2 = arm_frames_world(c.desc.arm, st.p_world_vehicle_m, st.q_world_vehicle, c.state.q_joints_rad)
    assert np.linalg.norm(frames2[-1] - frames[-1]) > 0.02
    np.testing.assert_allclose(_world_pose(scene, tool)[0], frames2[-1], atol=1e-5)
    # thruster arrows along their directions, as long as their thrust (half a hull at the rating), labelled
    th = scene.thrusters.points
    lengths = np.linalg.norm(th[:, 1] - th[:, 0], axis=1)
    np.testing.assert_allclose(lengths, np.abs(c.truth.u_thrust_N) * scene._thr_scale, rtol=1e-5)
    assert [lb.text for lb in scene.thrust_labels] == ["h_aft_stbd +10.0 N", "h_aft_port -5.0 N", "lateral +0.0 N",
                                                       "vertical +2.0 N"]
    # the force arrow pushes the tool back along -x, 0.4 m at f_max, and says its force
    f = scene.force.points[0]
    assert f[1][0] - f[0][0] == pytest.approx(-4.5 * 0.4 / c.desc.force_max_N, rel=1e-5)
    assert scene.force_label.text == "f 4.50 N"
    # the target moved along the path: t = 2 s, 1 s after the reference started (0.02 m/s, min-jerk)
    assert 0.0 < scene.target.position[1] < 0.04 and scene.target.position[0] < c.desc.panel.x_m
    assert len(scene.path.points) == 239


def test_the_envelope_margin_colours_the_tool(scene):
    lo, hi = (-1.0, -0.2, -0.2, -0.3, -0.3, -0.3), (1.0, 0.2, 0.2, 0.3, 0.3, 0.3)
    tel = types.SimpleNamespace(e=(0.0,) * 6, lo=lo, hi=hi, breach=False, breach_channel=None)
    scene.console.telemetry = tel
    scene.update()
    assert tuple(scene.tool.color) == GREEN and scene.margin_label.text == "margin 100 %"
    tel.e = (0.1, -0.19, 0.0, 0.0, 0.0, 0.0)  # y has 5 % of its lower half-band left
    scene.update()
    assert tuple(scene.tool.color) == RED and scene.margin_label.text == "margin 5 % (y)"
    tel.breach, tel.breach_channel = True, "y"
    scene.update()
    assert tuple(scene.tool.color) == DARK_RED and scene.margin_label.text == "breach (y)"


def test_envelope_margin_and_its_colours():
    assert envelope_margin((0.0,) * 6, (-1.0,) * 6, (1.0,) * 6) == (1.0, None)
    m, ch = envelope_margin((0.0, 0.0, 0.15, 0.0, 0.0, 0.0), (-1.0,) * 6, (0.2,) * 6)
    assert m == pytest.approx(0.25) and ch == "z"
    assert envelope_margin((0.0, 0.0, 0.3, 0.0, 0.0, 0.0), (-1.0,) * 6, (0.2,) * 6)[0] < 0  # outside
    assert envelope_margin((float("nan"),) * 6, (-1.0,) * 6, (1.0,) * 6) == (1.0, None)  # no data: no claim
    assert margin_colour(0.7) == GREEN and margin_colour(0.1) == RED and margin_colour(-0.1) == DARK_RED
    assert margin_colour(0.3) not in (GREEN, RED, DARK_RED)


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


def test_the_scene_updates_only_while_a_viser_client_looks():
    """Nobody connected: the loop does no work (viser would buffer every update); a real websocket
    client on viser's port that sends its camera, as viser's page does first (viser counts a client
    from its first camera message): the updates run; it leaves: they stop again."""
    import asyncio
    import time

    import websockets

    s = Scene(_console(), rate_hz=50.0)

    def wait_for(cond, ceiling_s=60.0):  # on the event, with a generous ceiling
        deadline = time.monotonic() + ceiling_s
        while not cond() and time.monotonic() < deadline:
            time.sleep(0.02)
        return cond()

    try:
        # ten of its periods pass with no update (its own stop event paces it, not this test)
        t_end = time.monotonic() + 10 / s.rate_hz
        while time.monotonic() < t_end:
            time.sleep(0.02)
        assert s.updates == 0

        async def look() -> int:
            async with websockets.connect(f"ws://127.0.0.1:{s.port}", subprotocols=["viser-v" + _viser_version()],
                                          max_size=None, open_timeout=60) as ws:
                await ws.send(msgspec.msgpack.encode(VISER_CAMERA))
                n0 = s.updates
                ok = await asyncio.to_thread(wait_for, lambda: s.updates >= n0 + 5)
                assert ok, "no update while a client looked"
            return s.updates

        asyncio.run(look())
        assert wait_for(lambda: not s.server.get_clients())
        n1 = s.updates
        t_end = time.monotonic() + 10 / s.rate_hz
        while time.monotonic() < t_end:
            time.sleep(0.02)
        assert s.updates <= n1 + 1  # at most the one in flight when it left
    finally:
        s.close()


def _viser_version() -> str:
    import viser

    return viser.__version__
