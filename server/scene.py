"""The 3D view (viser 1.x): the robot drawn from its URDF, the panel, the contact, the desired
path, the moving target and the water current, updated from the bus at ``rate_hz``.

viser's server is bound to 127.0.0.1 on a free port and reached through the console's reverse
proxy (``/viser/``). Everything is drawn in the world frame of docs/conventions.md (NED, x into
the panel, z down: the viewer's up direction is ``-z``):

- ``/vehicle``: the root frame of the robot, its pose from State (position, quaternion
  [w, x, y, z], viser's own order). Under it ``viser.extras.ViserUrdf`` draws the description's
  URDF (sim/urdf.py: the hull, a duct per thruster, every arm link, the tool; the same file the
  Rerun recordings log), its joints set from State's ``q_joints_rad``. Without a URDF in the
  description the hull is a box and the arm a line through the DH frame origins
  (``server.kinematics``);
- ``/vehicle/thrusters``: an arrow per thruster in body axes, ``u_j * scale`` long along its
  direction (the largest rating draws half a hull length), each labelled with its thrust in N;
- ``/panel`` (a thin box at x = panel_x; click it to pick a waypoint), ``/path`` (the reference in
  force, on the panel), ``/preview`` (a previewed trajectory), ``/target`` (p_d(t)), ``/tool``
  (the true contact point, coloured by the envelope margin: ``margin_colour``), ``/force`` (the
  contact force arrow along -x, 0.4 m at f_max, labelled in N);
- ``/current``: the water velocity, 1 m per m/s, from a point above the vehicle;
- ``/scale``: a label that says the arrows' scales;
- camera presets (side, facing the panel, top, tool close-up), set from the page (/api/camera).

viser's own control panel has nothing in it (it is collapsed); the page (web/js/scene.js) hides it,
viser's notices and its "Connected" bar inside the frame.

The robot, the panel and the path are the same for everybody. What one person does in the view is
theirs alone: the waypoints they pick, the trajectory they preview and the camera preset they
choose reach only the viewers of their own login session. viser tells its clients apart by
connection, not by login, so the console's proxy (server.proxy) records the session behind each of
its upstream connections. A click that comes through no proxied connection (someone on
127.0.0.1 who reached viser's port directly) picks nothing.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time
from typing import Callable

import numpy as np

from uvms.recording.palette import (ARM, DARK_RED, FORCE_ARROW_AT_MAX_M, GREEN, HULL, PANEL, PANEL_THICKNESS_M,
                                    RED, THRUST, THRUST_ARROW_HULL_FRACTION)

from .kinematics import arm_frames_world
from .node import ConsoleBus
from .paths import sample_path, target_at

__all__ = ["Scene", "envelope_margin", "margin_colour"]

log = logging.getLogger("uvms.server")

BLUE = (61, 139, 253)
AMBER = (230, 167, 0)
CURRENT = (23, 190, 207)
CHANNEL_NAMES = ("f", "y", "z", "o1", "o2", "o3")


def envelope_margin(e, lo, hi) -> tuple[float, str | None]:
    """(margin, channel): how much of its half-band the error with the least room has left, on
    the side it is on: 1 at zero error, 0 at the envelope (eq. 11: lo < e < hi, lo < 0 < hi),
    below 0 outside it. (1.0, None) when no channel has a band."""
    worst, which = 1.0, None
    for c, (ei, l, h) in enumerate(zip(e, lo, hi)):
        if not (np.isfinite(ei) and np.isfinite(l) and np.isfinite(h)) or not (l < 0.0 < h):
            continue
        m = 1.0 - ei / h if ei >= 0.0 else 1.0 - ei / l
        if m < worst:
            worst, which = float(m), CHANNEL_NAMES[c] if c < len(CHANNEL_NAMES) else str(c)
    return worst, which


def margin_colour(margin: float) -> tuple[int, int, int]:
    """Green with more than half the band left, amber down to a fifth, red below, dark red out."""
    if margin >= 0.5:
        return GREEN
    if margin >= 0.2:
        return AMBER
    return RED if margin > 0.0 else DARK_RED


class Scene:
    """One viser server drawing one robot (``console``'s latest State and Truth)."""

    def __init__(self, console: ConsoleBus, rate_hz: float = 20.0, port: int = 0):
        import viser

        self.console = console
        self.desc = d = console.desc
        self.rate_hz = rate_hz
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; our stdout is the URL line
            self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        self.port = self.server.get_port()
        #: the login session behind a viser connection's peer port (set by the app from its proxy)
        self.session_of_port: Callable[[int], str | None] = lambda port: None
        self._picks: dict[str, list[tuple[float, float]]] = {}
        self._pick_seq: dict[str, int] = {}
        self._mine: dict[int, dict] = {}  # viser client id -> its own nodes: picks, preview
        self._lock = threading.Lock()
        self.updates = 0
        self._stop = threading.Event()
        self._ref_drawn = None
        self.server.gui.configure_theme(control_width="small", dark_mode=False, show_logo=False,
                                        show_share_button=False)
        sc = self.server.scene
        sc.set_up_direction("-z")
        px = d.panel.x_m
        (cy, cz), (sy, sz) = d.panel.center_yz_m, d.panel.size_m
        self.panel = sc.add_box("/panel", color=PANEL, dimensions=(PANEL_THICKNESS_M, sy, sz),
                                position=(px + PANEL_THICKNESS_M / 2, cy, cz))
        self.panel.on_click(self._on_panel_click)
        sc.add_grid("/panel_grid", width=sy, height=sz, plane="yz", cell_size=0.05, section_size=0.25,
                    position=(px - 0.001, cy, cz), cell_color=(120, 120, 120), section_color=(90, 90, 90))
        self.vehicle = sc.add_frame("/vehicle", show_axes=True, axes_length=0.15, axes_radius=0.006)
        L, W, H = d.hull_m
        self.robot = None  # viser.extras.ViserUrdf of the description's URDF
        self._q_drawn: np.ndarray | None = None
        if d.urdf:
            import yourdfpy
            from viser.extras import ViserUrdf

            self.robot = ViserUrdf(self.server, yourdfpy.URDF.load(io.StringIO(d.urdf)), root_node_name="/vehicle")
        else:
            sc.add_box("/vehicle/hull", color=HULL, dimensions=(L, W, H))
        thr = d.thrusters
        self._thr_pos = np.asarray(thr.positions_body_m, float).reshape(-1, 3)
        self._thr_dir = np.asarray(thr.directions_body, float).reshape(-1, 3)
        tmax = max([abs(x) for x in thr.thrust_max_N] + [1e-9])
        self._thr_scale = THRUST_ARROW_HULL_FRACTION * L / tmax
        self.thrusters = sc.add_arrows("/vehicle/thrusters", self._thr_points(np.zeros(len(self._thr_pos))),
                                       THRUST, shaft_radius=0.008, head_radius=0.018, head_length=0.03)
        self._thr_names = names = self._thruster_names(len(self._thr_pos))
        self.thrust_labels = [sc.add_label(f"/vehicle/thrust_labels/{nm}", f"{nm} 0.0 N", position=tuple(p),
                                           font_screen_scale=0.7) for nm, p in zip(names, self._thr_pos)]
        self._thrust_text: list[str] = [lb.text for lb in self.thrust_labels]
        n = d.n_joints
        self._link_d = d.arm.link_diameter_m or 0.06
        self.arm = self.joints = None
        if self.robot is None:
            frames = arm_frames_world(d.arm, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), [0.0] * n)
            self.arm = sc.add_line_segments("/arm", self._segments(frames), ARM, thickness=self._link_d)
            self.joints = sc.add_point_cloud("/arm_joints", frames, (40, 40, 50), point_size=self._link_d * 1.2,
                                             point_shape="circle")
        self.tool = sc.add_icosphere("/tool", radius=0.018, color=GREEN, opacity=0.6)
        self.margin_label = sc.add_label("/tool/margin", "margin -", position=(0.0, 0.0, 0.05),
                                         font_screen_scale=0.8)
        self._margin_text = [self.margin_label.text]
        self._f_scale = FORCE_ARROW_AT_MAX_M / d.force_max_N if d.force_max_N > 0 else 0.05
        self.force = sc.add_arrows("/force", np.zeros((1, 2, 3)), RED, shaft_radius=0.006, head_radius=0.014,
                                   head_length=0.03)
        self.force_label = sc.add_label("/force_label", "f 0.00 N", font_screen_scale=0.8)
        self._force_text = [self.force_label.text]
        sc.add_label("/scale", f"arrows: thrust {THRUST_ARROW_HULL_FRACTION * L:.2f} m = {tmax:.0f} N, "
                               f"force {FORCE_ARROW_AT_MAX_M:.1f} m = f_max {d.force_max_N:.1f} N, "
                               "current 1 m = 1 m/s", position=(d.panel.x_m, -0.5 * d.panel.size_m[0], -0.55),
                     font_screen_scale=0.7)
        self.target = sc.add_icosphere("/target", radius=0.012, color=GREEN)
        self.path = sc.add_line_segments("/path", np.zeros((1, 2, 3)), GREEN, thickness=0.004)
        self.current = sc.add_arrows("/current", np.zeros((1, 2, 3)), CURRENT, shaft_radius=0.006,
                                     head_radius=0.015, head_length=0.03)
        sc.add_label("/current/label", "current", position=(0.0, 0.0, 0.0))
        self.server.gui.main_panel.minimize()  # viser's own panel: a bar, not over the view
        self.server.on_client_disconnect(lambda client: self._mine.pop(client.client_id, None))
        cam = self.server.initial_camera
        cam.position, cam.look_at = self._preset("side")
        self._thread = threading.Thread(target=self._run, name="console-scene", daemon=True)
        self._thread.start()

    # -- geometry helpers --------------------------------------------------------------------------

    def _thr_points(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, float).reshape(-1)[: len(self._thr_pos)]
        if u.size < len(self._thr_pos):
            u = np.r_[u, np.zeros(len(self._thr_pos) - u.size)]
        ends = self._thr_pos + self._thr_dir * (u * self._thr_scale)[:, None]
        return np.stack([self._thr_pos, ends], axis=1)

    def _thruster_names(self, n: int) -> list[str]:
        if self.robot is not None:
            links = [ln[len("thruster_"):] for ln in self.robot._urdf.link_map if ln.startswith("thruster_")]
            if len(links) == n:
                return links
        return [f"u{j + 1}" for j in range(n)]

    @staticmethod
    def _set_text(handle, cache: list, i: int, text: str) -> None:
        """Set a label's text only when it changes (a label update is a message to every client)."""
        if cache[i] != text:
            cache[i] = text
            handle.text = text

    @staticmethod
    def _segments(frames: np.ndarray) -> np.ndarray:
        return np.stack([frames[:-1], frames[1:]], axis=1)

    def _panel_points(self, yz: np.ndarray) -> np.ndarray:
        px = self.desc.panel.x_m - 0.003
        pts = np.column_stack([np.full(len(yz), px), yz[:, 0], yz[:, 1]])
        return self._segments(pts) if len(pts) > 1 else np.zeros((1, 2, 3))

    # -- camera presets and GUI ------------------------------------------------------------------------

    def _focus(self) -> np.ndarray:
        tr = self.console.truth
        if tr is not None:
            return np.asarray(tr.p_world_tool_m, float)
        d = self.desc
        return np.array([d.panel.x_m - 0.3, *d.panel.center_yz_m])

    def _preset(self, name: str) -> tuple[tuple, tuple]:
        f = self._focus()
        st = self.console.state
        v = np.asarray(st.p_world_vehicle_m, float) if st is not None else f - np.array([0.6, 0.0, 0.0])
        if name == "panel":
            pos, look = f + np.array([-1.6, 0.0, 0.0]), f
        elif name == "top":
            mid = (f + v) / 2
            pos, look = mid + np.array([-0.05, 0.0, -1.8]), mid
        elif name == "tool":
            pos, look = f + np.array([-0.25, -0.3, -0.15]), f
        else:  # side
            mid = (f + v) / 2
            pos, look = mid + np.array([-0.3, -0.9, -0.35]), mid
        return tuple(float(x) for x in pos), tuple(float(x) for x in look)

    #: camera presets (the page's buttons call /api/camera; viser's own panel stays empty so that
    #: it does not cover a small 3D view)
    PRESETS = ("side", "panel", "top", "tool")

    # -- who is who ----------------------------------------------------------------------------------

    def session_of_client(self, client_id: int) -> str | None:
        """The login session behind viser client ``client_id``: its connection's peer port is the
        proxy's upstream socket (viser 1.x keeps its connections in a private table; if that moves,
        every client is nobody's, and the view still works without picks)."""
        try:
            conn = self.server._websock_server._live_connections.get(int(client_id))
            return self.session_of_port(int(conn.remote_address[1])) if conn is not None else None
        except Exception:
            return None

    def clients_of(self, session: str) -> list:
        """The viser clients (ClientHandle) of login session ``session``."""
        return [c for cid, c in self.server.get_clients().items() if self.session_of_client(cid) == session]

    def _own(self, client, what: str, make):
        """Client ``client``'s own scene node ``what`` (made by ``make(client.scene)`` once)."""
        mine = self._mine.setdefault(client.client_id, {})
        if what not in mine:
            mine[what] = make(client.scene)
        return mine[what]

    # -- camera presets -----------------------------------------------------------------------------

    def set_camera(self, name: str, session: str) -> int:
        """Move the cameras of ``session``'s viewers to preset ``name`` (one of PRESETS); how many."""
        if name not in self.PRESETS:
            raise ValueError(f"unknown camera preset {name!r} ({', '.join(self.PRESETS)})")
        pos, look = self._preset(name)
        clients = self.clients_of(session)
        for client in clients:
            with client.atomic():
                client.camera.position = pos
                client.camera.look_at = look
        return len(clients)

    # -- picked waypoints ---------------------------------------------------------------------------

    def _on_panel_click(self, ev) -> None:
        o, dvec = np.asarray(ev.ray_origin, float), np.asarray(ev.ray_direction, float)
        if abs(dvec[0]) < 1e-9:
            return
        who = self.session_of_client(ev.client_id)
        if who is None:
            log.info("a click on the panel from viser client %s, which no session opened: ignored", ev.client_id)
            return
        s = (self.desc.panel.x_m - o[0]) / dvec[0]
        p = o + s * dvec
        with self._lock:
            pts = self._picks.setdefault(who, [])
            pts.append((float(p[1]), float(p[2])))
            del pts[:-64]
            self._pick_seq[who] = self._pick_seq.get(who, 0) + 1
        self._draw_picks(who)

    def picks_for(self, session: str) -> tuple[int, list[tuple[float, float]]]:
        """(sequence number, points) of the waypoints ``session`` picked; (0, []) before any."""
        with self._lock:
            return self._pick_seq.get(session, 0), list(self._picks.get(session, ()))

    def clear_picked(self, session: str) -> None:
        with self._lock:
            self._picks.pop(session, None)
            self._pick_seq[session] = self._pick_seq.get(session, 0) + 1
        self._draw_picks(session)

    def _draw_picks(self, session: str) -> None:
        _, pts = self.picks_for(session)
        for client in self.clients_of(session):
            cloud = self._own(client, "picks", lambda sc: sc.add_point_cloud(
                "/picked", np.zeros((1, 3)), AMBER, point_size=0.012, point_shape="circle", visible=False))
            if pts:
                yz = np.asarray(pts, float)
                cloud.points = np.column_stack([np.full(len(yz), self.desc.panel.x_m - 0.004), yz])
            cloud.visible = bool(pts)

    # -- references --------------------------------------------------------------------------------

    def set_reference(self, ref) -> None:
        """Draw the path of a Reference (the one the controller accepted); previews end."""
        _, yz = sample_path(ref.path, 240)
        self.path.points = self._panel_points(yz)
        for mine in list(self._mine.values()):
            if "preview" in mine:
                mine["preview"].visible = False
        self._ref_drawn = ref

    def set_preview(self, points_m, session: str) -> None:
        """Draw a previewed trajectory for ``session``'s viewers only."""
        yz = np.asarray(points_m, float).reshape(-1, 2)
        if len(yz) < 2:
            return
        for client in self.clients_of(session):
            line = self._own(client, "preview", lambda sc: sc.add_line_segments(
                "/preview", np.zeros((1, 2, 3)), BLUE, thickness=0.004, visible=False))
            line.points = self._panel_points(yz)
            line.visible = True

    # -- the update loop -------------------------------------------------------------------------------

    def update(self) -> None:
        c, d = self.console, self.desc
        st, tr = c.state, c.truth
        if c.reference is not self._ref_drawn:
            self.set_reference(c.reference)
        yz, _ = target_at(c.reference, c.sim_time())
        with self.server.atomic():
            self.target.position = (d.panel.x_m - 0.006, float(yz[0]), float(yz[1]))
            if st is not None:
                q = st.q_world_vehicle
                self.vehicle.position = tuple(st.p_world_vehicle_m)
                self.vehicle.wxyz = tuple(q)
                qj = np.asarray(st.q_joints_rad, float)
                if self.robot is not None:
                    if self._q_drawn is None or np.max(np.abs(qj - self._q_drawn)) > 1e-4:
                        self.robot.update_cfg(qj)
                        self._q_drawn = qj.copy()
                else:
                    frames = arm_frames_world(d.arm, st.p_world_vehicle_m, q, qj)
                    self.arm.points = self._segments(frames)
                    self.joints.points = frames
            if tr is not None:
                p = np.asarray(tr.p_world_tool_m, float)
                self.tool.position = tuple(p)
                tip = p + np.array([-tr.f_true_N * self._f_scale, 0.0, 0.0])
                self.force.points = np.array([[p, tip]])
                self.force_label.position = tuple(tip + np.array([0.0, 0.0, -0.03]))
                self._set_text(self.force_label, self._force_text, 0,
                               f"f {tr.f_true_N:.2f} N")
                u = np.asarray(tr.u_thrust_N, float)
                self.thrusters.points = pts = self._thr_points(u)
                for j, lb in enumerate(self.thrust_labels):
                    uj = float(u[j]) if j < u.size else 0.0
                    self._set_text(lb, self._thrust_text, j, f"{self._thr_names[j]} {uj:+.1f} N")
                    lb.position = tuple(pts[j, 1])
            tel = getattr(c, "telemetry", None)
            if tel is not None:
                m, ch = envelope_margin(tel.e, tel.lo, tel.hi)
                colour = DARK_RED if getattr(tel, "breach", False) else margin_colour(m)
                if tuple(self.tool.color) != colour:
                    self.tool.color = colour
                text = (f"breach ({tel.breach_channel})" if getattr(tel, "breach", False) and tel.breach_channel
                        else f"margin {max(m, 0.0) * 100:.0f} %" + (f" ({ch})" if ch else ""))
                self._set_text(self.margin_label, self._margin_text, 0, text)
                base = (np.asarray(st.p_world_vehicle_m, float) if st is not None else p) + np.array([0.0, 0.0, -0.45])
                cur = np.asarray(tr.current_world_mps, float)
                self.current.points = np.array([[base, base + cur * 1.0]])
        self.updates += 1

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.wait(period):
            # nobody looks: viser would still buffer every update for its message history, on the
            # console's one CPU (a tenth of its samples in a 20-client bench); a client that
            # connects gets the next update within a period
            if not self.server.get_clients():
                continue
            try:
                self.update()
            except Exception:
                log.exception("scene update failed")
                time.sleep(1.0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
