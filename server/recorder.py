"""Recordings of live runs (docs/console.md, Recordings): :class:`LiveRecorder`, and their listing.

Every live run is recorded to ``<dir>/live-<UTC time>-<scenario>.rrd`` with the blueprint of the
offline runs (``uvms.recording.blueprint.build_blueprint``) and the same entities on the same ``sim_time``
timeline (the plant's source time): ``force/...``, ``errors/<c>/...``, ``velocity/<i>/...``,
``effort/tau_<i>`` (zeta order), ``thrusters/u_<j>``, ``world/...`` (vehicle, hull, thrusters, arm,
tool, target, contact force, panel, desired path; with a URDF in the description the robot and the
panel are Rerun's URDF loader's model, ``world/robot/...``, its joints moved at every snapshot:
uvms.recording.robot), ``events``: every bus event and every
operator command (who, what, the controller's verdict) as a text log, and ``audit``: every audit
entry (server.audit: who, what, accepted or refused and why) as a text log. A sidecar
``<name>.json`` says the scenario, the start, the duration, the sample count and whether the run
is still being written.

A run starts with the first controller sample and ends when the plant is lost and no sample has
come for ``lost_grace_s`` after (10 s: a plant whose liveliness flaps on a loaded machine, or a
link that stalls, comes back into the same run, its loss and return events in ``events``), when no
sample has come for ``idle_end_s`` (60 s: a pause does not split a run), when the source time goes
back (a new plant), or at close. A long run is written in parts of ``part_s`` of source time (600 s):
``<name>.rrd``, then ``<name>-part2.rrd``, ... with one Rerun recording id, so that the viewer
given them together (``rerun <name>*.rrd``) shows one recording. The Rerun SDK's recording stream
holds memory for every chunk it has sent until it is closed (measured: 88 MB over 600 s of the
console's series, given back at close; docs/faults.md "Soak"), and a part bounds it. Logging
is batched: the samples and 10 Hz 3D snapshots are buffered and sent with ``send_columns`` once a
second (one ``rr.log`` per value costs ~35 us); each line keeps the samples that draw it
faithfully (uvms/recording/series.py, shared with the offline runs), and a closed file is
compacted by Rerun's own ``rerun rrd optimize`` (uvms/recording/optimize.py: a second's chunks
merged). A minute of paper-sim pressing on the panel: 2.8 MB (it was 11.6 MB).
"""

from __future__ import annotations

import collections
import json
import logging
import re
import threading
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .kinematics import arm_frames_world
from .paths import sample_path, target_at

__all__ = ["LiveRecorder", "list_recordings", "recording_path"]

log = logging.getLogger("uvms.server")

_NAME = re.compile(r"^[A-Za-z0-9._-]+\.rrd$")


def recording_path(directory: Path, name: str) -> Path | None:
    """The file of recording ``name`` in ``directory`` (None when absent or not a plain name)."""
    if not _NAME.match(name):
        return None
    p = Path(directory) / name
    return p if p.is_file() else None


def list_recordings(directory: Path | None) -> list[dict]:
    """Recordings in ``directory``, newest first: name, size_bytes, duration_s, started, active,
    and the run and part they are (a long run's parts share their ``run``)."""
    if directory is None or not Path(directory).is_dir():
        return []
    out = []
    for p in Path(directory).glob("*.rrd"):
        meta: dict = {}
        side = p.with_suffix(".json")
        if side.is_file():
            try:
                meta = json.loads(side.read_text())
            except (OSError, ValueError):
                meta = {}
        st = p.stat()
        out.append({"name": p.name, "size_bytes": st.st_size, "modified": st.st_mtime,
                    "duration_s": meta.get("duration_s"), "started": meta.get("started"),
                    "scenario": meta.get("scenario"), "samples": meta.get("samples"),
                    "active": bool(meta.get("active", False)), "run": meta.get("run") or p.stem,
                    "part": int(meta.get("part") or 1)})
    out.sort(key=lambda r: r["modified"], reverse=True)
    return out


# ----------------------------------------------------------------------------------------------
# the live recorder


class _Run:
    """One open recording."""

    def __init__(self, recorder: "LiveRecorder", t0: float, after: "_Run | None" = None):
        import rerun as rr

        from uvms.recording.blueprint import RunDims, build_blueprint

        d = recorder.console.desc
        self.recorder = recorder
        stamp = datetime.now(timezone.utc)
        if after is None:  # a new run
            self.base = f"live-{stamp:%Y%m%dT%H%M%S}-{re.sub(r'[^A-Za-z0-9_-]', '_', d.scenario or 'run')}"
            self.part, self.recording_id, self.run_started = 1, str(uuid.uuid4()), stamp.isoformat()
            name = self.base
        else:  # the next part of the same run (the same recording id: one recording in the viewer)
            self.base, self.part = after.base, after.part + 1
            self.recording_id, self.run_started = after.recording_id, after.run_started
            name = f"{self.base}-part{self.part}"
        self.path = recorder.directory / f"{name}.rrd"
        self.side = self.path.with_suffix(".json")
        self.started = stamp.isoformat()
        self.t0 = t0
        self.t_last = t0
        self.samples = 0
        self.dims = RunDims(0, len(d.dofs), d.n_joints, d.n_thrusters, tuple(d.dofs))
        # the side file first: a .rrd without one is listed as finished (a file brought in by
        # hand), and this one is still being written
        self.write_side(active=True)
        self.rec = rr.RecordingStream("uvms", recording_id=self.recording_id, make_default=False,
                                      make_thread_default=False)
        self.rec.save(self.path, default_blueprint=build_blueprint(self.dims))
        self.rec.send_recording_name(f"{d.scenario} (live)")
        self._static()

    def _static(self) -> None:
        import rerun as rr

        from uvms.recording.palette import ARM, GREEN, HULL, PANEL, PANEL_THICKNESS_M, RED, THRUST
        from uvms.recording.series import style_series

        d, rec = self.recorder.console.desc, self.rec
        style_series(rec, self.dims)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
        px = d.panel.x_m
        (cy, cz), (sy, sz) = d.panel.center_yz_m, d.panel.size_m
        if not d.panel_urdf:
            rec.log("world/panel", rr.Boxes3D(centers=[[px + PANEL_THICKNESS_M / 2, cy, cz]],
                                              half_sizes=[[PANEL_THICKNESS_M / 2, sy / 2, sz / 2]],
                                              colors=[PANEL], fill_mode="solid"), static=True)
        self.robot = None
        if d.urdf:
            from uvms.recording.robot import RobotModel

            self.robot = RobotModel(rec, d.urdf, d.panel_urdf)
        else:
            L, W, H = d.hull_m
            rec.log("world/vehicle/hull", rr.Boxes3D(half_sizes=[[L / 2, W / 2, H / 2]], colors=[HULL],
                                                     fill_mode="solid"), static=True)
        rec.log("world/vehicle", rr.TransformAxes3D(0.3), static=True)
        rec.log("world/vehicle/thrusters", rr.Arrows3D.from_fields(
            origins=np.asarray(d.thrusters.positions_body_m, float).reshape(-1, 3), colors=[THRUST],
            radii=[0.012]), static=True)
        if self.robot is None:
            rec.log("world/arm", rr.LineStrips3D.from_fields(radii=[(d.arm.link_diameter_m or 0.06) / 2],
                                                             colors=[ARM]), static=True)
        rec.log("world/tool", rr.Points3D.from_fields(radii=[0.025], colors=[RED]), static=True)
        rec.log("world/tool_desired", rr.Points3D.from_fields(radii=[0.02], colors=[GREEN]), static=True)
        rec.log("world/contact_force", rr.Arrows3D.from_fields(colors=[RED], radii=[0.01]), static=True)
        self.path_drawn = None
        self.draw_path()

    def draw_path(self) -> None:
        import rerun as rr

        from uvms.recording.palette import GREEN

        ref = self.recorder.console.reference
        if ref is self.path_drawn:
            return
        self.path_drawn = ref
        _, yz = sample_path(ref.path, 240)
        px = self.recorder.console.desc.panel.x_m - 0.002
        pts = np.column_stack([np.full(len(yz), px), yz])
        self.rec.log("world/desired_path", rr.LineStrips3D([pts], radii=[0.003], colors=[GREEN]), static=True)

    def write_side(self, active: bool) -> None:
        d = self.recorder.console.desc
        info = {"scenario": d.scenario, "robot": d.robot, "started": self.started, "t0_s": self.t0,
                "duration_s": round(self.t_last - self.t0, 3), "samples": self.samples, "active": active,
                "run": self.base, "part": self.part, "recording_id": self.recording_id,
                "run_started": self.run_started,
                "open_with": f"rerun {self.path.name}" if self.part == 1 and not self.recorder.parted(self)
                else f"rerun {self.base}.rrd {self.base}-part*.rrd (the parts of one recording)"}
        tmp = self.side.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(info, indent=1))
        tmp.replace(self.side)

    def send(self, samples: list, snaps: list[tuple], texts: list[tuple]) -> None:
        import rerun as rr

        from uvms.core.channels import CHANNELS
        from uvms.recording.series import send_series
        from uvms.recording.series import time_column as _time

        rec, d = self.rec, self.recorder.console.desc
        if samples:
            t = np.array([s.t_s for s in samples])
            # the samples are bus.frames.Sample (the console's join of Telemetry, Truth, State, Command)
            col = lambda k: np.array([getattr(s, k) for s in samples], dtype=np.float64)  # noqa: E731
            mat = lambda k, n: np.array([list(getattr(s, k)) + [np.nan] * (n - len(getattr(s, k)))  # noqa: E731
                                         for s in samples], dtype=np.float64).reshape(len(samples), n)
            e, lo, hi = mat("e", 6), mat("lo", 6), mat("hi", 6)
            nz = len(self.dims.dofs)
            ez, rz = mat("e_zeta", nz), mat("rho_zeta", nz)
            tau = mat("tau", 6 + d.n_joints)
            u = mat("u_thrust_N", d.n_thrusters)
            C = {k: col(k) for k in ("f_N", "f_meas_N", "f_filt_N", "f_d_N")}
            for k, c in enumerate(CHANNELS):
                C[f"e_{c}"], C[f"lo_{c}"], C[f"hi_{c}"] = e[:, k], lo[:, k], hi[:, k]
            zeta_cols = list(d.vehicle_dofs) + [6 + j for j in range(d.n_joints)]
            for i in range(nz):
                C[f"e_zeta_{i + 1}"], C[f"rho_zeta_{i + 1}"] = ez[:, i], rz[:, i]
                C[f"tau_{i + 1}"] = tau[:, zeta_cols[i]]
            for j in range(d.n_thrusters):
                C[f"u_thr_{j + 1}_N"] = u[:, j]
            send_series(rec, t, C, self.dims, force_limits_N=(d.force_min_N, d.force_max_N))
            self.samples += len(samples)
            self.t_last = max(self.t_last, float(t[-1]))
        if snaps:
            ts = np.array([s[0] for s in snaps])
            idx = _time(ts)
            pv = np.array([s[1] for s in snaps])
            qv = np.array([s[2] for s in snaps])
            frames = np.array([s[3] for s in snaps])
            tool = np.array([s[4] for s in snaps])
            f = np.array([s[5] for s in snaps])
            thr = np.array([s[6] for s in snaps])
            target = np.array([s[7] for s in snaps])
            K = len(snaps)
            rec.send_columns("world/vehicle", indexes=[idx],
                             columns=rr.Transform3D.columns(translation=pv, quaternion=qv[:, [1, 2, 3, 0]]))
            if self.robot is not None:
                self.robot.send_joints(idx, np.array([s[8] for s in snaps], dtype=np.float64))
            else:
                rec.send_columns("world/arm", indexes=[idx], columns=rr.LineStrips3D.columns(strips=frames))
            rec.send_columns("world/tool", indexes=[idx], columns=rr.Points3D.columns(positions=tool))
            rec.send_columns("world/tool_desired", indexes=[idx], columns=rr.Points3D.columns(positions=target))
            vec = np.zeros((K, 3))
            vec[:, 0] = -f * (0.4 / d.force_max_N if d.force_max_N > 0 else 0.05)
            rec.send_columns("world/contact_force", indexes=[idx],
                             columns=rr.Arrows3D.columns(origins=tool, vectors=vec))
            D = np.asarray(d.thrusters.directions_body, float).reshape(-1, 3)
            if D.size and thr.shape[1] == len(D):
                tmax = max([abs(x) for x in d.thrusters.thrust_max_N] + [1e-9])
                v = thr[:, :, None] * D[None] * (0.5 * d.hull_m[0] / tmax)
                rec.send_columns("world/vehicle/thrusters", indexes=[idx],
                                 columns=rr.Arrows3D.columns(vectors=v.reshape(-1, 3)).partition(np.full(K, len(D))))
        for entity in ("events", "audit"):
            mine = [x for x in texts if x[3] == entity]
            if mine:
                rec.send_columns(entity, indexes=[_time([x[0] for x in mine])],
                                 columns=rr.TextLog.columns(text=[x[1] for x in mine], level=[x[2] for x in mine]))
        self.draw_path()
        self.write_side(active=True)

    def close(self) -> None:
        from uvms.recording.optimize import optimize_rrd

        try:
            self.rec.flush()
        finally:
            self.rec.disconnect()
            try:  # a second's chunks merged: about a fifth of the bytes (recording/optimize.py)
                optimize_rrd(self.path)
            finally:
                self.write_side(active=False)


class LiveRecorder:
    """Records the console's live runs into ``directory`` (see the module docstring)."""

    def __init__(self, console, directory: Path, *, flush_s: float = 1.0, snapshot_hz: float = 10.0,
                 idle_end_s: float = 60.0, part_s: float = 600.0, lost_grace_s: float = 10.0):
        self.console = console
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.flush_s = flush_s
        self.snapshot_hz = snapshot_hz
        self.idle_end_s = idle_end_s
        self.part_s = part_s
        self.lost_grace_s = lost_grace_s
        self.run: _Run | None = None
        self.runs = 0
        self._lock = threading.Lock()
        self._samples: collections.deque = collections.deque(maxlen=20000)
        self._texts: collections.deque = collections.deque(maxlen=5000)
        self._snaps: list[tuple] = []
        self._last_sample_wall = 0.0
        self._plant_lost_wall: float | None = None  # when the plant's liveliness was lost (monotonic)
        self._stop = threading.Event()
        console.add_sample_sink(self._on_sample)
        console.add_listener(self._on_item)
        self._thread = threading.Thread(target=self._loop, name="console-recorder", daemon=True)
        self._thread.start()

    # -- inputs (Zenoh's threads: store only) --------------------------------------------------------

    def _on_sample(self, s) -> None:
        with self._lock:
            self._samples.append(s)
            self._last_sample_wall = time.monotonic()

    def _on_item(self, kind: str, item: dict) -> None:
        t = float(item.get("t_s") or self.console.sim_time())
        entity = "events"
        if kind == "audit":
            entity = "audit"
            who = item.get("who") or "anonymous"
            text = (f"[{item.get('outcome')}] {who} ({item.get('role') or '-'}, {item.get('ip') or '-'}): "
                    f"{item.get('what')}" + (f": {item['why']}" if item.get("why") else ""))
            level = "INFO" if item.get("outcome") == "accepted" else "WARN"
        elif kind == "command":
            text = f"[operator] {item.get('by', '?')}: {item.get('text', '')}"
            level = "INFO"
        else:
            text = f"[{item.get('kind', 'event')}] {item.get('source', '?')}: {item.get('text', '')}"
            level = {"alarm": "ERROR", "warning": "WARN"}.get(item.get("severity"), "INFO")
            if item.get("kind") == "breach":
                level = "ERROR"
        with self._lock:
            if kind != "audit" and kind != "command" and item.get("kind") == "liveliness" \
                    and "plant lost" in item.get("text", "") and self._plant_lost_wall is None:
                self._plant_lost_wall = time.monotonic()
            self._texts.append((t, text, level, entity))

    # -- the loop ------------------------------------------------------------------------------------

    def _snapshot(self) -> tuple | None:
        c = self.console
        st, tr = c.state, c.truth
        if st is None or tr is None:
            return None
        frames = arm_frames_world(c.desc.arm, st.p_world_vehicle_m, st.q_world_vehicle, st.q_joints_rad)
        yz, _ = target_at(c.reference, st.t_s)
        return (st.t_s, tuple(st.p_world_vehicle_m), tuple(st.q_world_vehicle), frames.tolist(),
                tuple(tr.p_world_tool_m), tr.f_true_N, tuple(tr.u_thrust_N),
                (c.desc.panel.x_m, float(yz[0]), float(yz[1])), tuple(st.q_joints_rad))

    def _loop(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        period = 1.0 / self.snapshot_hz
        while not self._stop.wait(period):
            try:
                if self.run is not None:
                    snap = self._snapshot()
                    if snap is not None and (not self._snaps or snap[0] > self._snaps[-1][0]):
                        self._snaps.append(snap)
                if time.monotonic() >= next_flush:
                    next_flush = time.monotonic() + self.flush_s
                    self.flush()
            except Exception:
                log.exception("live recorder failed")

    def flush(self) -> None:
        with self._lock:
            samples = list(self._samples)
            self._samples.clear()
            texts = list(self._texts)
            self._texts.clear()
            now = time.monotonic()
            idle = now - self._last_sample_wall if self._last_sample_wall else None
            lost = self._plant_lost_wall
            if lost is not None and self._last_sample_wall > lost:
                lost = self._plant_lost_wall = None  # samples again after the loss: the same run goes on
        snaps, self._snaps = self._snaps, []
        if self.run is not None and samples and samples[0].t_s < self.run.t_last - 1.0:
            self._end()  # the source time went back: a new plant, a new run
        if self.run is None and samples:
            self.run = _Run(self, samples[0].t_s)
            self.runs += 1
            with self._lock:
                self._plant_lost_wall = None
        if self.run is not None:
            self.run.send(samples, snaps, texts)
            if (lost is not None and now - lost >= self.lost_grace_s) or (idle is not None and idle > self.idle_end_s):
                with self._lock:
                    self._plant_lost_wall = None
                self._end()
            elif self.run.t_last - self.run.t0 >= self.part_s:
                self._next_part()

    def parted(self, run: _Run) -> bool:
        """Whether ``run``'s recording has more than one part (so far)."""
        return run.part > 1 or (self.run is not None and self.run is not run and self.run.base == run.base)

    def _next_part(self) -> None:
        """Close this part of the run and go on in the next (the same recording id)."""
        old = self.run
        self.run = _Run(self, old.t_last, after=old)
        old.close()

    def _end(self) -> None:
        run, self.run = self.run, None
        if run is not None:
            run.close()

    def current_info(self) -> dict | None:
        r = self.run
        if r is None:
            return None
        return {"name": r.path.name, "duration_s": round(r.t_last - r.t0, 3), "samples": r.samples}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)
        try:
            self.flush()
        finally:
            self._end()
