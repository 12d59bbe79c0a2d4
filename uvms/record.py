"""A run as a Rerun recording (docs/console.md, Recordings): ``write_recording(run, path)``.

One :class:`rerun.RecordingStream` per run (never the global stream), saved to an ``.rrd`` file with
its blueprint (``rec.save(path, default_blueprint=...)``). Open it with ``rerun run.rrd`` (native
viewer) or ``rerun --serve-web run.rrd``.

Batched logging: every time series and every per-snapshot 3D quantity goes through
``send_columns`` (one call per entity, on the ``sim_time`` duration timeline); ``rr.log`` is used
only for static data (series styles, the panel, the hull, the desired path, per-entity radii and
colours). In rerun 0.41 every temporal archetype used here (Scalars, Transform3D, LineStrips3D,
Points3D, Arrows3D, TextLog) has ``.columns(...)``; nothing is logged per sample.

Entities (timeline ``sim_time``):

- the time series ``force/...``, ``errors/<c>/...``, ``velocity/<i>/...``, ``effort/tau_<i>``,
  ``thrusters/u_<j>``, shared with the live recordings: uvms/recording/series.py, which also says
  which samples each line keeps (the first level within 0.1 % at every control sample; a 60 s
  paper-sim run at 1 kHz takes 4.5 MB instead of 90);
- ``world/...`` (3D, at the snapshot times): ``panel`` (static box at x = panel_x_m),
  ``desired_path`` (static), ``vehicle`` (Transform3D: translation and quaternion) with
  ``vehicle/hull`` (static box) and ``vehicle/thrusters`` (arrows in the hull frame, length
  proportional to thrust), ``arm`` (line strip through the joint frames to the tool), ``tool``,
  ``tool_desired``, ``contact_force`` (arrow from the tool along -x, length proportional to f);
- ``events``: TextLog of ``run.events`` at their times (breaches at level ERROR).

With the robot's URDF in ``run.geometry["urdf"]`` (sim/urdf.py, put there by uvms/loop.py) the
robot is Rerun's URDF loader's model instead of the hull box and the arm's line
(:class:`uvms.recording.robot.RobotModel`: ``world/robot/...`` mounted on ``world/vehicle``, its
joints ``world/robot/joints/arm_joint_<i>`` moved from the ``q_<i>_rad`` columns at the snapshot
times), and the panel its URDF (``world/panel_model/...``) instead of the box.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from uvms.recording.blueprint import RunDims, build_blueprint
from uvms.recording.palette import (ARM, FORCE_ARROW_AT_MAX_M, GREEN, HULL, PANEL, PANEL_THICKNESS_M, RED,
                                    THRUST, THRUST_ARROW_HULL_FRACTION)
from uvms.recording.robot import RobotModel
from uvms.recording.series import send_series, style_series
from uvms.recording.series import time_column as _time
from uvms.report import run_dims
from uvms.rundata import RunData


def write_recording(run: RunData, path: Path, application_id: str = "uvms") -> Path:
    """Write ``run`` as a Rerun recording (with its blueprint) to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dims = run_dims(run)
    rec = rr.RecordingStream(application_id, make_default=False, make_thread_default=False)
    rec.save(path, default_blueprint=build_blueprint(dims))
    try:
        name = run.meta.get("scenario")
        if name:
            mode = run.meta.get("mode")
            rec.send_recording_name(f"{name} ({mode})" if mode else str(name))
        if dims.n_samples:
            _send_series(rec, run, dims)
        _send_scene(rec, run)
        _send_events(rec, run)
        rec.flush()
    finally:
        rec.disconnect()  # closes the file sink (footer written) before we return
    return path


# --------------------------------------------------------------------------------------------
# time series
# --------------------------------------------------------------------------------------------


def _send_series(rec: rr.RecordingStream, run: RunData, dims: RunDims) -> None:
    C = run.columns
    lines = [k for k in ("f_meas_N", "f_filt_N") if k in C and np.isfinite(np.asarray(C[k], float)).any()]
    cols = {k: v for k, v in C.items() if k not in ("f_meas_N", "f_filt_N") or k in lines}
    limits = tuple(run.envelope.get(k) for k in ("force_min_N", "force_max_N"))
    style_series(rec, dims, force_lines=lines,
                 limits=any(v is not None and np.isfinite(v) for v in limits))
    send_series(rec, np.asarray(C["t_s"], dtype=np.float64), cols, dims, force_limits_N=limits)


# --------------------------------------------------------------------------------------------
# 3D
# --------------------------------------------------------------------------------------------


def _send_scene(rec: rr.RecordingStream, run: RunData) -> None:
    g = run.geometry
    C = run.columns
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)  # NED: z down (conventions)

    robot = RobotModel(rec, g["urdf"], g.get("panel_urdf", "")) if g.get("urdf") else None
    if "panel_x_m" in g:
        px = float(g["panel_x_m"])
        sy, sz = (float(s) for s in g.get("panel_size_m", (1.0, 1.0)))
        yc = float(np.nanmean(C["y_d_m"])) if run.n_samples else 0.0
        zc = float(np.nanmean(C["z_d_m"])) if run.n_samples else 0.0
        if not g.get("panel_urdf"):
            rec.log("world/panel", rr.Boxes3D(centers=[[px + PANEL_THICKNESS_M / 2, yc, zc]],
                                              half_sizes=[[PANEL_THICKNESS_M / 2, sy / 2, sz / 2]],
                                              colors=[PANEL], fill_mode="solid"), static=True)
        if run.n_samples:
            k = np.unique(np.r_[np.arange(0, run.n_samples, max(1, run.n_samples // 2000)),
                                run.n_samples - 1])
            pts = np.column_stack([np.full(k.size, px - 0.002), C["y_d_m"][k], C["z_d_m"][k]])
            rec.log("world/desired_path", rr.LineStrips3D([pts], radii=[0.003], colors=[GREEN]),
                    static=True)

    ts = np.asarray(run.snapshot_t_s, dtype=np.float64)
    K = ts.shape[0]
    if "hull_m" in g and robot is None:
        L, W, H = (float(v) for v in g["hull_m"])
        rec.log("world/vehicle/hull", rr.Boxes3D(half_sizes=[[L / 2, W / 2, H / 2]], colors=[HULL],
                                                 fill_mode="solid"), static=True)
    rec.log("world/vehicle", rr.TransformAxes3D(0.3), static=True)
    if K == 0:
        return
    idx = _time(ts)
    frames = np.asarray(run.snapshot_frames_m, dtype=np.float64)
    quat_wxyz = np.asarray(run.snapshot_quat, dtype=np.float64)

    # the vehicle pose: rerun quaternions are [x, y, z, w], ours are [w, x, y, z]
    rec.send_columns("world/vehicle", indexes=[idx],
                     columns=rr.Transform3D.columns(translation=frames[:, 0],
                                                    quaternion=quat_wxyz[:, [1, 2, 3, 0]]))

    # thrusters, in the hull frame: static origins, per-snapshot vectors (N arrows per row)
    P = g.get("thruster_positions_body_m")
    D = g.get("thruster_directions_body")
    thrust = np.asarray(run.snapshot_thrust_N, dtype=np.float64)
    if P is not None and D is not None and thrust.ndim == 2 and thrust.shape[1] == len(P) and len(P):
        P, D = np.asarray(P, float), np.asarray(D, float)
        tmax = float(np.max(np.abs(g.get("thrust_max_N", [1.0])))) or 1.0
        L = float(g["hull_m"][0]) if "hull_m" in g else 1.0
        scale = THRUST_ARROW_HULL_FRACTION * L / tmax
        vec = thrust[:, :, None] * D[None, :, :] * scale  # (K, N, 3)
        rec.log("world/vehicle/thrusters", rr.Arrows3D.from_fields(origins=P, colors=[THRUST],
                                                                   radii=[0.012]), static=True)
        rec.send_columns("world/vehicle/thrusters", indexes=[idx],
                         columns=rr.Arrows3D.columns(vectors=vec.reshape(-1, 3)).partition(
                             np.full(K, len(P))))

    # the arm: the URDF's joints at the snapshot times, or a polyline through the joint frame origins
    if robot is not None:
        n_j = len(robot.joints)
        if run.n_samples and all(f"q_{i}_rad" in C for i in range(1, n_j + 1)):
            t = np.asarray(C["t_s"], dtype=np.float64)
            q = np.column_stack([np.interp(ts, t, np.asarray(C[f"q_{i}_rad"], float)) for i in range(1, n_j + 1)])
            robot.send_joints(idx, q)
    elif frames.shape[1] >= 3:
        d = float(g.get("link_diameter_m", 0.06)) or 0.06
        rec.log("world/arm", rr.LineStrips3D.from_fields(radii=[d / 2], colors=[ARM]), static=True)
        rec.send_columns("world/arm", indexes=[idx], columns=rr.LineStrips3D.columns(strips=frames[:, 1:]))

    tool = frames[:, -1]
    rec.log("world/tool", rr.Points3D.from_fields(radii=[0.025], colors=[RED]), static=True)
    rec.send_columns("world/tool", indexes=[idx], columns=rr.Points3D.columns(positions=tool))

    if run.n_samples:
        t = np.asarray(C["t_s"], dtype=np.float64)
        if "panel_x_m" in g:
            desired = np.column_stack([np.full(K, float(g["panel_x_m"])),
                                       np.interp(ts, t, C["y_d_m"]), np.interp(ts, t, C["z_d_m"])])
            rec.log("world/tool_desired", rr.Points3D.from_fields(radii=[0.02], colors=[GREEN]),
                    static=True)
            rec.send_columns("world/tool_desired", indexes=[idx],
                             columns=rr.Points3D.columns(positions=desired))
        f = np.interp(ts, t, np.nan_to_num(np.asarray(C["f_N"], float)))
        fmax = run.envelope.get("force_max_N")
        scale = FORCE_ARROW_AT_MAX_M / float(fmax) if fmax and np.isfinite(fmax) and fmax > 0 else 0.05
        vec = np.zeros((K, 3))
        vec[:, 0] = -f * scale  # the panel pushes the tool back along -x
        rec.log("world/contact_force", rr.Arrows3D.from_fields(colors=[RED], radii=[0.01]), static=True)
        rec.send_columns("world/contact_force", indexes=[idx],
                         columns=rr.Arrows3D.columns(origins=tool, vectors=vec))


# --------------------------------------------------------------------------------------------
# events
# --------------------------------------------------------------------------------------------


def _send_events(rec: rr.RecordingStream, run: RunData) -> None:
    if not run.events:
        return
    evs = sorted(run.events, key=lambda e: float(e["t_s"]))
    text = [f"[{e.get('kind', 'event')}] {e.get('text', '')}" for e in evs]
    level = ["ERROR" if e.get("kind") == "breach" else "INFO" for e in evs]
    rec.send_columns("events", indexes=[_time([float(e["t_s"]) for e in evs])],
                     columns=rr.TextLog.columns(text=text, level=level))
