"""The robot model in a Rerun recording, from its URDF (sim/urdf.py): logged once by Rerun's own
URDF loader, then moved by its joints, for the offline recordings (uvms/record.py) and the live
ones (server/recorder.py) alike, so that the review shows the robot the console's 3D view draws.

Rerun 0.41 places URDF geometry in *named* transform frames (one per link, e.g. ``base_link``,
``arm_link_2``); the loader logs the fixed joints to ``/tf_static``. What this module adds:

- ``world/robot/mount``: static, ``base_link`` is the frame of the entity ``world/vehicle`` (the
  implicit frame ``tf#/world/vehicle``, whose Transform3D is the vehicle's pose), so the vehicle
  pose is logged once, for the robot and for the thrust arrows drawn in the hull frame;
- ``world/panel_model/mount``: static, the panel URDF's ``world`` frame is the recording's
  ``world`` entity (docs/conventions.md {I});
- ``world/robot/joints/<joint>``: per revolute joint and snapshot (``send_columns``), its parent
  and child frames, its origin's translation and its rotation; all temporal, since the loader
  already holds the joint statically on ``/tf_static`` (a second static one for the same child
  frame is an error in the viewer).

Entities of the loader: ``world/robot/<robot name>/visual_geometries/<link>/<visual>`` and
``world/panel_model/uvms_panel/...``.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr

__all__ = ["RobotModel", "ROBOT_PREFIX", "PANEL_PREFIX"]

ROBOT_PREFIX = "world/robot"
PANEL_PREFIX = "world/panel_model"
VEHICLE_FRAME = "tf#/world/vehicle"
WORLD_FRAME = "tf#/world"


def _rpy_quat_xyzw(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis rpy (R = Rz Ry Rx) as a quaternion [x, y, z, w]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of [x, y, z, w] quaternions, row by row (a (4,), b (K, 4))."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.column_stack([aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw,
                            aw * bw - ax * bx - ay * by - az * bz])


class RobotModel:
    """The robot's (and optionally the panel's) URDF logged into ``rec``; :meth:`send_joints`
    moves the arm."""

    def __init__(self, rec: rr.RecordingStream, urdf: str, panel_urdf: str = ""):
        self.rec = rec
        with tempfile.TemporaryDirectory(prefix="uvms-urdf-") as tmp:
            path = Path(tmp) / "robot.urdf"
            path.write_text(urdf)
            rec.log_file_from_path(path, entity_path_prefix=ROBOT_PREFIX, static=True)
            tree = rr.urdf.UrdfTree.from_file_path(path, entity_path_prefix=ROBOT_PREFIX)
            if panel_urdf:
                ppath = Path(tmp) / "panel.urdf"
                ppath.write_text(panel_urdf)
                rec.log_file_from_path(ppath, entity_path_prefix=PANEL_PREFIX, static=True)
                panel_root = rr.urdf.UrdfTree.from_file_path(ppath).root_link().name
                rec.log(f"{PANEL_PREFIX}/mount", rr.Transform3D(parent_frame=WORLD_FRAME, child_frame=panel_root),
                        static=True)
            rec.flush()  # the loader runs in the background; the files go with the directory
        self.name = tree.name
        self.root = tree.root_link().name
        rec.log(f"{ROBOT_PREFIX}/mount", rr.Transform3D(parent_frame=VEHICLE_FRAME, child_frame=self.root),
                static=True)
        self.joints = [j for j in tree.joints() if j.joint_type in ("revolute", "continuous")]
        self._origin_q = []
        self._axis = []
        for j in self.joints:  # (logged at the snapshots only: the loader's /tf_static holds them statically)
            self._origin_q.append(_rpy_quat_xyzw(*j.origin_rpy))
            ax = np.asarray(j.axis, dtype=np.float64)
            self._axis.append(ax / np.linalg.norm(ax))

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def geometry_entities(self) -> str:
        """The entity under which the loader put the robot's links."""
        return f"{ROBOT_PREFIX}/{self.name}/visual_geometries"

    def send_joints(self, index: rr.TimeColumn, q_rad: np.ndarray) -> None:
        """The arm at the times of ``index``: ``q_rad`` (K, n_joints), joint 1 first."""
        q = np.asarray(q_rad, dtype=np.float64).reshape(-1, len(self.joints))
        for k, j in enumerate(self.joints):
            half = 0.5 * np.nan_to_num(q[:, k])
            s = np.sin(half)
            rot = np.column_stack([self._axis[k][0] * s, self._axis[k][1] * s, self._axis[k][2] * s, np.cos(half)])
            n = rot.shape[0]
            self.rec.send_columns(f"{ROBOT_PREFIX}/joints/{j.name}", indexes=[index],
                                  columns=rr.Transform3D.columns(
                                      translation=np.tile(np.asarray(j.origin_xyz, dtype=np.float64), (n, 1)),
                                      quaternion=_quat_mul_xyzw(self._origin_q[k], rot),
                                      parent_frame=[j.parent_link] * n, child_frame=[j.child_link] * n))
