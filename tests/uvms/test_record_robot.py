"""The robot in every recording: a run that carries its URDF (sim/urdf.py) is recorded with
Rerun's URDF loader (recording/robot.py): the links' geometry once, the base mounted on the
vehicle's pose, the arm's joints moved at the snapshot times with the run's joint angles."""

from __future__ import annotations

import io

import numpy as np
import pytest
import yourdfpy
from test_record import Rrd
from test_report import synthetic_run

from uvms.core.rotations import quat_to_rot
from uvms.record import write_recording
from uvms.sim.presets import preset
from uvms.sim.urdf import panel_urdf, robot_urdf

ROBOT = "/world/robot/uvms_paper_auv/visual_geometries"


@pytest.fixture(scope="module")
def run():
    r = synthetic_run(duration_s=4.0)
    P = preset("paper-auv")
    r.geometry["urdf"], r.geometry["panel_urdf"] = robot_urdf(P), panel_urdf(P)
    return r


@pytest.fixture(scope="module")
def paths(run, tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    bare = synthetic_run(duration_s=4.0)
    return write_recording(run, d / "robot.rrd"), write_recording(bare, d / "bare.rrd")


@pytest.fixture(scope="module")
def rrd(paths):
    return Rrd(paths[0])


def test_the_links_thrusters_tool_and_panel_are_entities(rrd):
    want = {f"{ROBOT}/base_link/hull", f"{ROBOT}/tool/tip", "/world/panel_model/uvms_panel/visual_geometries/panel/plate"}
    want |= {f"{ROBOT}/arm_link_{i}/link" for i in range(1, 5)}
    want |= {f"{ROBOT}/thruster_{n}/duct" for n in preset("paper-auv").thrusters.names}
    assert not want - rrd.entities, sorted(want - rrd.entities)
    # the URDF replaces the hull box, the arm's line and the panel box
    assert not {"/world/vehicle/hull", "/world/arm", "/world/panel"} & rrd.entities
    assert rrd.static_value(f"{ROBOT}/base_link/hull", "Boxes3D:half_sizes") == [pytest.approx([0.32, 0.12, 0.125])]


def test_the_base_is_mounted_on_the_vehicle_pose(rrd):
    assert rrd.static_value("/world/robot/mount", "Transform3D:parent_frame") == ["tf#/world/vehicle"]
    assert rrd.static_value("/world/robot/mount", "Transform3D:child_frame") == ["base_link"]
    assert rrd.static_value("/world/panel_model/mount", "Transform3D:child_frame") == ["world"]


def test_the_joints_move_with_the_runs_joint_angles(run, rrd):
    u = yourdfpy.URDF.load(io.StringIO(run.geometry["urdf"]))
    K = run.snapshot_t_s.shape[0]
    C = run.columns
    for i in range(1, 5):
        ent = f"/world/robot/joints/arm_joint_{i}"
        # all temporal (the loader holds the joint statically on /tf_static: a second static one for
        # the same child frame is an error in the viewer)
        assert ent not in rrd.static
        _, child = rrd.column(ent, "Transform3D:child_frame")
        assert {c[0] for c in child} == {f"arm_link_{i}"}
        t_ns, quats = rrd.column(ent, "Transform3D:quaternion")
        assert len(quats) == K
        np.testing.assert_array_equal(t_ns, np.round(run.snapshot_t_s * 1e9).astype(np.int64))
        for k in (0, K // 3, K - 1):
            q = np.interp(run.snapshot_t_s[k], C["t_s"], C[f"q_{i}_rad"])
            u.update_cfg({f"arm_joint_{i}": q})
            T = u.get_transform(f"arm_link_{i}", u.joint_map[f"arm_joint_{i}"].parent)
            x, y, z, w = quats[k][0]
            np.testing.assert_allclose(quat_to_rot([w, x, y, z]), T[:3, :3], atol=1e-6)
    # the angle between the first and the last drawn rotation of joint 4 is how far it turned
    _, quats = rrd.column("/world/robot/joints/arm_joint_4", "Transform3D:quaternion")
    (x0, y0, z0, w0), (x1, y1, z1, w1) = quats[0][0], quats[-1][0]
    R = quat_to_rot([w0, x0, y0, z0]).T @ quat_to_rot([w1, x1, y1, z1])
    turned = np.interp(run.snapshot_t_s[[0, -1]], C["t_s"], C["q_4_rad"])
    assert abs(turned[1] - turned[0]) > 0.1
    assert np.arccos((np.trace(R) - 1) / 2) == pytest.approx(abs(turned[1] - turned[0]), abs=1e-5)


def test_the_model_costs_little_in_the_file(paths, run):
    robot, bare = (p.stat().st_size for p in paths)
    # the geometry once (about 130 kB), and per joint and snapshot its frames, translation and
    # rotation (about 2 kB per second at 50 snapshots per second)
    assert robot - bare < 200e3, (robot, bare)
