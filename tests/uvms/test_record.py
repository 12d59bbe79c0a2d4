"""uvms.record: a run as a Rerun .rrd, read back with rerun's own reader (rerun.chunk.RrdReader).

rerun 0.41 has no ``rr.dataframe`` any more (``load_recording``/``load_archive`` were deprecated in
0.32 and removed); ``rr.chunk.RrdReader(path)`` lists the stores and streams their chunks, each
convertible to a pyarrow RecordBatch. The DataFusion ``reader()`` would need ``datafusion``, which
is not installed, so these tests read chunks directly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from test_report import BREACH_T_S, synthetic_run, write_run_dir

from uvms.record import FORCE_ARROW_AT_MAX_M, write_recording
from uvms.recording.palette import TIMELINE
from uvms.recording.series import RANGE_TOL, REL_TOL, SECOND_LEVEL_BUCKET_S
from uvms.report import load_run_dir
from uvms.rundata import CHANNELS, RunData


class Rrd:
    """The chunks of an .rrd's (first) recording, by entity path."""

    def __init__(self, path: Path):
        self.reader = rr.chunk.RrdReader(path)
        self.temporal: dict[str, list[pa.RecordBatch]] = {}
        self.static: dict[str, list[pa.RecordBatch]] = {}
        for c in self.reader.stream():
            d = self.static if c.is_static else self.temporal
            d.setdefault(c.entity_path, []).append(c.to_record_batch())

    @property
    def entities(self) -> set[str]:
        return set(self.temporal) | set(self.static)

    def rows(self, entity: str) -> int:
        return sum(b.num_rows for b in self.temporal.get(entity, []))

    def column(self, entity: str, component: str) -> tuple[np.ndarray, list]:
        """(times in ns, per-row values) of a temporal component, in time order."""
        t, vals = [], []
        for b in self.temporal[entity]:
            t.append(b.column(TIMELINE).cast(pa.int64()).to_numpy())
            vals += b.column(component).to_pylist()
        t = np.concatenate(t)
        order = np.argsort(t, kind="stable")
        return t[order], [vals[i] for i in order]

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        t, vals = self.column(entity, "Scalars:scalars")
        assert all(len(v) == 1 for v in vals)
        return t, np.array([v[0] for v in vals])

    def static_value(self, entity: str, component: str):
        for b in self.static.get(entity, []):
            if component in b.schema.names:
                return b.column(component).to_pylist()[-1]
        raise KeyError(f"{entity}: no static {component}")


def rgba(rgb) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


@pytest.fixture(scope="module")
def run() -> RunData:
    return synthetic_run()


@pytest.fixture(scope="module")
def rrd_path(run, tmp_path_factory) -> Path:
    return write_recording(run, tmp_path_factory.mktemp("rec") / "run.rrd")


@pytest.fixture(scope="module")
def rrd(rrd_path) -> Rrd:
    return Rrd(rrd_path)


# --------------------------------------------------------------------------------------------


def test_the_file_exists_and_noise_is_kept_sample_for_sample(run, rrd, rrd_path):
    """The measured force's noise (5 %) is far above the drawing tolerance (0.1 %): every sample
    is kept, so the file holds at least those 20,001 float64 values."""
    assert rrd_path.is_file()
    assert rrd.rows("/force/f_meas_N") == run.n_samples
    assert rrd_path.stat().st_size > run.n_samples * 8


def _drawn(rrd: Rrd, entity: str, run: RunData, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the sample indices kept for ``entity``, the line through them at every sample time); the
    kept times are sample times and the kept values are the samples', exactly."""
    t_ns, v = rrd.scalars(entity)
    t_all = np.round(run.columns["t_s"] * 1e9).astype(np.int64)
    k = np.searchsorted(t_all, t_ns)
    assert np.array_equal(t_all[np.minimum(k, t_all.size - 1)], t_ns), entity
    np.testing.assert_array_equal(v, y[k], err_msg=entity)
    assert k[0] == 0 and k[-1] == t_all.size - 1, entity
    return k, np.interp(np.arange(t_all.size), k, v)


def _assert_within(entity: str, line: np.ndarray, y: np.ndarray, scale: float) -> None:
    tol = REL_TOL * np.abs(y) + RANGE_TOL * scale
    fin = np.isfinite(y)
    worst = np.max(np.abs(line - y)[fin] / tol[fin])
    assert worst <= 1.0 + 1e-9, f"{entity}: {worst:.3f} x its tolerance"


def _ptp(*ys) -> float:
    v = np.concatenate(ys)
    return float(np.ptp(v[np.isfinite(v)]))


def test_one_recording_and_one_blueprint_for_the_application(rrd):
    recs, bps = rrd.reader.recordings(), rrd.reader.blueprints()
    assert len(recs) == 1 and len(bps) == 1
    assert recs[0].application_id == "uvms" and bps[0].application_id == "uvms"


def test_the_file_is_complete_when_write_recording_returns(rrd_path):
    """The sink is closed (footer and manifest written): the indexed reader opens it without a
    whole-file scan, and sees the same entities as the streaming one."""
    store = rr.chunk.RrdReader(rrd_path).store()
    assert len(store) > 75
    assert "/force/f_N:Scalars:scalars" in str(store.schema())


def test_application_id_is_passed_through(run, tmp_path):
    p = write_recording(synthetic_run(duration_s=0.5), tmp_path / "x.rrd", application_id="uvms-test")
    assert rr.chunk.RrdReader(p).recordings()[0].application_id == "uvms-test"


def test_every_expected_entity_is_there(rrd):
    expected = {"/force/f_N", "/force/f_meas_N", "/force/f_filt_N", "/force/f_d_N",
                "/force/envelope_lo", "/force/envelope_hi", "/force/f_min", "/force/f_max",
                "/events", "/world", "/world/panel", "/world/desired_path", "/world/vehicle",
                "/world/vehicle/hull", "/world/vehicle/thrusters", "/world/arm", "/world/tool",
                "/world/tool_desired", "/world/contact_force"}
    expected |= {f"/errors/{c}/{k}" for c in CHANNELS for k in ("e", "lo", "hi")}
    expected |= {f"/velocity/{i}/{k}" for i in range(1, 11) for k in ("e", "lo", "hi")}
    expected |= {f"/effort/tau_{i}" for i in range(1, 11)}
    expected |= {f"/thrusters/u_{j}" for j in range(1, 9)}
    missing = expected - rrd.entities
    assert not missing, sorted(missing)
    assert "/velocity/11/e" not in rrd.entities and "/thrusters/u_9" not in rrd.entities


def test_every_time_series_is_drawn_from_its_own_samples(run, rrd):
    series = [e for e in rrd.temporal if e.split("/")[1] in ("force", "errors", "velocity", "effort",
                                                            "thrusters")]
    assert len(series) == 6 + 18 + 30 + 10 + 8 + 2
    for e in series:
        assert 2 <= rrd.rows(e) <= run.n_samples, e
        assert rrd.temporal[e][0].schema.field(TIMELINE).type == pa.duration("ns"), e


def test_force_and_errors_are_within_their_tolerance_at_every_control_sample(run, rrd):
    """The first level (eq. 11): the line drawn through the kept samples is within 0.1 % of the
    value plus 0.01 % of its plot's range of *every* 1 kHz sample; the smooth envelopes need a
    small fraction of the samples to be that exact."""
    C = run.columns
    fd = C["f_d_N"]
    force = {"/force/f_N": C["f_N"], "/force/f_d_N": fd, "/force/envelope_lo": fd + C["lo_f"],
             "/force/envelope_hi": fd + C["hi_f"], "/force/f_meas_N": C["f_meas_N"],
             "/force/f_filt_N": C["f_filt_N"]}
    R = _ptp(*force.values())
    for entity, y in force.items():
        _assert_within(entity, _drawn(rrd, entity, run, y)[1], y, R)
    for c in CHANNELS:
        e, lo, hi = C[f"e_{c}"], C[f"lo_{c}"], C[f"hi_{c}"]
        R = _ptp(e, lo, hi)
        for k, y in (("e", e), ("lo", lo), ("hi", hi)):
            _assert_within(f"/errors/{c}/{k}", _drawn(rrd, f"/errors/{c}/{k}", run, y)[1], y, R)
        assert rrd.rows(f"/errors/{c}/hi") < run.n_samples / 20, c


def test_the_breach_is_drawn_sample_for_sample(run, rrd):
    """e_z above hi_z for 20 ms at 12 s (the synthetic breach): the drawn e_z is above the drawn
    hi_z at each of those 20 samples, and below it just before and after."""
    C = run.columns
    _, e = _drawn(rrd, "/errors/z/e", run, C["e_z"])
    _, hi = _drawn(rrd, "/errors/z/hi", run, C["hi_z"])
    t = run.columns["t_s"]
    w = (t >= BREACH_T_S) & (t < BREACH_T_S + 0.02)
    assert w.sum() == 20 and np.all(e[w] > hi[w])
    i0, i1 = np.flatnonzero(w)[[0, -1]]
    assert e[i0 - 1] < hi[i0 - 1] and e[i1 + 1] < hi[i1 + 1]


def test_second_level_lines_keep_every_excursion_with_at_most_two_samples_per_bucket(tmp_path):
    """Velocity errors, efforts and thrust (eq. 20 and what it commands): a noisy line keeps
    each 100 ms bucket's min and max, so a one-sample spike survives; a smooth one is drawn within
    the tolerance from fewer samples."""
    run = synthetic_run(duration_s=4.0, breach=False)
    C = run.columns
    C["tau_3"][2345] = 50.0
    C["e_zeta_7"][1234] = -2.0
    C["u_thr_8_N"] = 20.0 * np.sin(0.3 * C["t_s"])   # a slow sine
    rrd = Rrd(write_recording(run, tmp_path / "spikes.rrd"))
    n = run.n_samples
    k, line = _drawn(rrd, "/effort/tau_3", run, C["tau_3"])
    assert 2345 in k and line[2345] == 50.0
    b = round(SECOND_LEVEL_BUCKET_S * 1000)  # samples per bucket at 1 kHz
    assert b == 100 and rrd.rows("/effort/tau_3") <= 2 * -(-n // b) + 2
    k, _ = _drawn(rrd, "/velocity/7/e", run, C["e_zeta_7"])
    assert 1234 in k
    _, line = _drawn(rrd, "/thrusters/u_8", run, C["u_thr_8_N"])
    _assert_within("/thrusters/u_8", line, C["u_thr_8_N"], _ptp(C["u_thr_8_N"]))
    assert rrd.rows("/thrusters/u_8") < n / 5
    rho = C["rho_zeta_7"]
    R = _ptp(C["e_zeta_7"], rho, -rho)
    _assert_within("/velocity/7/hi", _drawn(rrd, "/velocity/7/hi", run, rho)[1], rho, R)
    _assert_within("/velocity/7/lo", _drawn(rrd, "/velocity/7/lo", run, -rho)[1], -rho, R)


def test_the_force_limits_are_constant_lines(rrd):
    t_ns, fmin = rrd.scalars("/force/f_min")
    assert list(fmin) == [0.1, 0.1] and list(t_ns) == [0, 20_000_000_000]
    assert list(rrd.scalars("/force/f_max")[1]) == [5.0, 5.0]


def test_series_are_named_and_coloured(rrd):
    from uvms.recording.palette import DARK_RED, GREEN, GREY, RED

    def style(e):
        return rrd.static_value(e, "SeriesLines:names"), rrd.static_value(e, "SeriesLines:colors")

    assert style("/force/f_N") == (["f (true)"], [rgba(RED)])
    assert style("/force/f_d_N") == (["f_d (desired)"], [rgba(GREEN)])
    assert style("/force/envelope_lo")[1] == [rgba(GREY)]
    assert style("/force/f_max") == (["f_max"], [rgba(DARK_RED)])
    assert style("/velocity/4/e")[0] == ["e_zeta_4 p (rad/s)"]
    assert style("/effort/tau_7")[0] == ["tau_7 q1 (N m)"]


def test_vehicle_pose_is_a_transform_with_xyzw_quaternions(run, rrd):
    K = run.snapshot_t_s.shape[0]
    assert K == 1001 and rrd.rows("/world/vehicle") == K
    t_ns, tr = rrd.column("/world/vehicle", "Transform3D:translation")
    np.testing.assert_array_equal(t_ns, np.round(run.snapshot_t_s * 1e9).astype(np.int64))
    np.testing.assert_allclose(np.array([r[0] for r in tr]), run.snapshot_frames_m[:, 0], atol=1e-6)
    _, q = rrd.column("/world/vehicle", "Transform3D:quaternion")
    q = np.array([r[0] for r in q])
    np.testing.assert_allclose(q[:, 3], run.snapshot_quat[:, 0], atol=1e-6)   # w last in rerun
    np.testing.assert_allclose(q[:, :3], run.snapshot_quat[:, 1:], atol=1e-6)
    assert np.abs(q[:, 2]).max() > 0.01   # the synthetic yaw is really there


def test_arm_tool_and_contact_force(run, rrd):
    K = run.snapshot_t_s.shape[0]
    _, strips = rrd.column("/world/arm", "LineStrips3D:strips")
    assert len(strips) == K and all(len(s) == 1 for s in strips)
    np.testing.assert_allclose(np.array(strips[500][0]), run.snapshot_frames_m[500, 1:], atol=1e-6)
    assert rrd.static_value("/world/arm", "LineStrips3D:radii") == [pytest.approx(0.03)]
    _, tool = rrd.column("/world/tool", "Points3D:positions")
    np.testing.assert_allclose(np.array([p[0] for p in tool]), run.snapshot_frames_m[:, -1], atol=1e-6)
    _, vec = rrd.column("/world/contact_force", "Arrows3D:vectors")
    _, org = rrd.column("/world/contact_force", "Arrows3D:origins")
    vec = np.array([v[0] for v in vec])
    f_snap = np.interp(run.snapshot_t_s, run.columns["t_s"], run.columns["f_N"])
    np.testing.assert_allclose(vec[:, 0], -f_snap * FORCE_ARROW_AT_MAX_M / 5.0, rtol=1e-5, atol=1e-6)
    assert np.all(vec[:, 1:] == 0)
    np.testing.assert_allclose(np.array([o[0] for o in org]), run.snapshot_frames_m[:, -1], atol=1e-6)


def test_thruster_arrows_live_in_the_hull_frame_scaled_by_thrust(run, rrd):
    K, n_thr = run.snapshot_thrust_N.shape
    _, vec = rrd.column("/world/vehicle/thrusters", "Arrows3D:vectors")
    assert len(vec) == K and all(len(v) == n_thr for v in vec)
    v = np.array(vec[123])                       # (n_thr, 3): thrust along +x (the directions)
    scale = 0.5 * 1.4 / 60.0
    np.testing.assert_allclose(v[:, 0], run.snapshot_thrust_N[123] * scale, rtol=1e-5, atol=1e-6)
    origins = rrd.static_value("/world/vehicle/thrusters", "Arrows3D:origins")
    np.testing.assert_allclose(np.array(origins), run.geometry["thruster_positions_body_m"], atol=1e-6)
    half = rrd.static_value("/world/vehicle/hull", "Boxes3D:half_sizes")
    np.testing.assert_allclose(half, [[0.7, 0.4, 0.3]], atol=1e-6)


def test_panel_is_a_thin_box_at_panel_x(rrd):
    c = np.array(rrd.static_value("/world/panel", "Boxes3D:centers"))[0]
    h = np.array(rrd.static_value("/world/panel", "Boxes3D:half_sizes"))[0]
    assert c[0] - h[0] == pytest.approx(0.0, abs=1e-7)   # its face is the plane x = panel_x_m
    assert h[0] < 0.05 and h[1] == pytest.approx(0.5) and h[2] == pytest.approx(0.5)


def test_events_are_text_logs_at_their_times(rrd):
    t_ns, text = rrd.column("/events", "TextLog:text")
    _, level = rrd.column("/events", "TextLog:level")
    assert list(t_ns) == [int(BREACH_T_S * 1e9)] * 2
    assert sorted(zip([x[0] for x in level], [x[0] for x in text])) == [
        ("ERROR", "[breach] breach on z (value 1.3) at t = 12.000 s: hold"),
        ("INFO", "[mode] mode -> breach-safe")]


def _blueprint_views(path: Path) -> set[tuple[str, str, str]]:
    reader = rr.chunk.RrdReader(path)
    views = set()
    for c in reader.stream(store=reader.blueprints()[0]):
        b = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in b.schema.names:
            views.add((b.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                       b.column("ViewBlueprint:space_origin").to_pylist()[0][0],
                       b.column("ViewBlueprint:display_name").to_pylist()[0][0]))
    return views


def test_blueprint_has_3d_force_errors_velocity_efforts_and_events(rrd_path):
    views = {(k, o) for k, o, _ in _blueprint_views(rrd_path)}
    expected = {("3D", "/world"), ("TimeSeries", "/force"), ("TimeSeries", "/effort"),
                ("TimeSeries", "/thrusters"), ("TextLog", "/events")}
    expected |= {("TimeSeries", f"/errors/{c}") for c in CHANNELS}
    expected |= {("TimeSeries", f"/velocity/{i}") for i in range(1, 11)}
    assert views == expected


def test_tank_run_records_eight_velocity_channels_named_by_dof(tmp_path):
    tank = synthetic_run(duration_s=1.0, vehicle_dofs=(0, 1, 2, 5), breach=False)
    p = write_recording(tank, tmp_path / "tank.rrd")
    rrd = Rrd(p)
    assert {e for e in rrd.temporal if e.startswith("/velocity/") and e.endswith("/e")} == {
        f"/velocity/{i}/e" for i in range(1, 9)}
    names = {o: n for _, o, n in _blueprint_views(p)}
    assert names["/velocity/4"] == "e_zeta_4 r (rad/s)"
    assert names["/velocity/5"] == "e_zeta_5 q1 (rad/s)"
    assert "/events" not in rrd.entities   # no events, no TextLog


def test_each_run_gets_its_own_stream_and_file(tmp_path):
    assert rr.get_global_data_recording() is None
    a = write_recording(synthetic_run(duration_s=1.0), tmp_path / "a.rrd")
    b = write_recording(synthetic_run(duration_s=2.0), tmp_path / "b.rrd")
    assert rr.get_global_data_recording() is None and rr.get_thread_local_data_recording() is None
    ra, rb = Rrd(a), Rrd(b)
    assert ra.rows("/force/f_meas_N") == 1001 and rb.rows("/force/f_meas_N") == 2001
    assert ra.reader.recordings()[0].recording_id != rb.reader.recordings()[0].recording_id


def test_a_run_without_snapshots_records_its_series(run, tmp_path):
    """A RunData rebuilt from a run directory (no 3D, no geometry) still records."""
    back = load_run_dir(write_run_dir(synthetic_run(duration_s=2.0), tmp_path / "d"))
    rrd = Rrd(write_recording(back, tmp_path / "d" / "run.rrd"))
    assert rrd.rows("/force/f_meas_N") == 2001
    assert not any(e.startswith("/world/") for e in rrd.temporal)


def test_a_60s_run_at_1_kHz_fits_in_10_MB(tmp_path):
    """The goal of a 60 s offline run's recording (docs/console.md, Recordings): at most 10 MB,
    with its noisy measured force kept sample for sample (the synthetic run's 3D at 50 Hz)."""
    long = synthetic_run(duration_s=60.0)
    p = write_recording(long, tmp_path / "long.rrd")
    assert Rrd(p).rows("/force/f_meas_N") == 60_001
    assert p.stat().st_size <= 10e6, p.stat().st_size
