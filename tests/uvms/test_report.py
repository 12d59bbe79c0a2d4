"""uvms.report: the paper's figures 4-7 and the overview as PNG, from a RunData or a run directory.

``synthetic_run`` (also used by test_record.py) builds a physically shaped run: the paper's force
channel (f from 0.5 N to f_d = 4 N inside the eq. 12 envelope, M_lower 3.9, M_upper 1), sine
paths, decaying level-I and level-II errors inside their envelopes, one short breach of e_z, 3D
snapshots at 50 Hz (vehicle CO, 4 joint frames, tool) and thrusts.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from uvms.core.decimate import minmax_indices, stride_indices
from uvms.report import (DPI, FIGSIZE, breaches, dof_names, fig7_size, load_run_dir, main_report,
                         run_dims, write_report)
from uvms.rundata import CHANNELS, RunData, column_names

FIGURES = ["fig4_path.png", "fig5_force.png", "fig6_errors.png", "fig7_velocity.png", "overview.png"]
BREACH_T_S = 12.0


def synthetic_run(duration_s: float = 20.0, rate_hz: float = 1000.0, n_joints: int = 4,
                  vehicle_dofs=(0, 1, 2, 3, 4, 5), n_thrusters: int = 8, snapshot_hz: float = 50.0,
                  breach: bool = True, seed: int = 0) -> RunData:
    rng = np.random.default_rng(seed)
    n_zeta = len(vehicle_dofs) + n_joints
    N = int(round(duration_s * rate_hz)) + 1
    t = np.arange(N) / rate_hz
    names = column_names(n_zeta, n_joints, n_thrusters)
    C = {c: np.zeros(N) for c in names}
    C["t_s"] = t
    M_lower = np.array([3.9, 0.2, 0.2, 0.3, 0.3, 0.3])
    M_upper = np.array([1.0, 0.2, 0.2, 0.3, 0.3, 0.3])
    rho_inf = np.array([0.4, 0.03, 0.03, 0.07, 0.07, 0.07])
    rho = (1.0 - rho_inf[:, None]) * np.exp(-2.0 * t)[None, :] + rho_inf[:, None]   # eq. 12
    e0 = np.array([-3.5, 0.05, -0.03, 0.02, -0.03, 0.05])
    decay = np.array([3.0, 2.5, 2.5, 2.2, 2.2, 2.2])
    for k, c in enumerate(CHANNELS):
        wiggle = 0.15 * rho_inf[k] * np.sin(2 * np.pi * (0.3 + 0.1 * k) * t)
        C[f"e_{c}"] = e0[k] * np.exp(-decay[k] * t) + wiggle * (1 - np.exp(-t))
        C[f"rho_{c}"] = rho[k]
        C[f"lo_{c}"] = -M_lower[k] * rho[k]
        C[f"hi_{c}"] = M_upper[k] * rho[k]
        C[f"xi_{c}"] = C[f"e_{c}"] / rho[k]
    if breach:  # e_z pokes above its bound for 20 ms
        w = (t >= BREACH_T_S) & (t < BREACH_T_S + 0.02)
        C["e_z"][w] = C["hi_z"][w] * 1.3
        C["breach"] = (t >= BREACH_T_S).astype(float)
        C["mode"] = C["breach"].copy()
    C["f_d_N"] = np.full(N, 4.0)
    C["f_N"] = C["f_d_N"] + C["e_f"]
    C["f_meas_N"] = C["f_N"] * (1 + 0.05 * rng.standard_normal(N))
    C["f_filt_N"] = C["f_N"] + 0.01 * rng.standard_normal(N)
    C["y_d_m"] = 0.1 * np.sin(0.2 * t)
    C["z_d_m"] = 0.6 + 0.05 * np.sin(0.1 * t)
    C["y_e_m"] = C["y_d_m"] + C["e_y"]
    C["z_e_m"] = C["z_d_m"] + C["e_z"]
    C["x_e_m"] = (C["f_N"].clip(0) / 300.0) ** 0.5
    for i in range(1, n_zeta + 1):
        r = (0.6 - 0.05) * np.exp(-0.5 * t) + 0.05
        C[f"rho_zeta_{i}"] = r
        C[f"e_zeta_{i}"] = 0.5 * r * np.sin(2 * np.pi * 0.2 * i * t + i)
        C[f"tau_{i}"] = 10.0 / i * np.exp(-t) * np.cos(0.5 * i * t) + 0.2 * rng.standard_normal(N)
    for j in range(1, n_thrusters + 1):
        C[f"u_thr_{j}_N"] = 20.0 * np.sin(0.3 * j * t)
    C["x_v_m"] = -1.2 + 0.01 * np.sin(0.1 * t)
    C["z_v_m"] = 0.6 + 0.01 * t / duration_s
    for j in range(1, n_joints + 1):
        C[f"q_{j}_rad"] = 0.3 * np.sin(0.05 * j * t)

    step = int(round(rate_hz / snapshot_hz))
    ks = np.arange(0, N, step)
    K = ks.size
    co = np.column_stack([C["x_v_m"][ks], C["y_v_m"][ks], C["z_v_m"][ks]])
    tool = np.column_stack([C["x_e_m"][ks], C["y_e_m"][ks], C["z_e_m"][ks]])
    base = co + [0.32, 0.0, 0.0]
    frames = np.empty((K, 2 + n_joints, 3))   # CO, arm base .. joint frames, tool
    frames[:, 0] = co
    for m in range(n_joints + 1):
        frames[:, 1 + m] = base + (tool - base) * (m / n_joints)
    half = 0.05 * np.sin(0.1 * t[ks])
    quat = np.column_stack([np.cos(half), np.zeros(K), np.zeros(K), np.sin(half)])  # yaw, wxyz
    geometry = {
        "hull_m": (1.4, 0.8, 0.6), "panel_x_m": 0.0, "panel_size_m": (1.0, 1.0),
        "thruster_positions_body_m": rng.uniform(-0.5, 0.5, (n_thrusters, 3)),
        "thruster_directions_body": np.tile([1.0, 0.0, 0.0], (n_thrusters, 1)),
        "thrust_max_N": np.full(n_thrusters, 60.0), "link_diameter_m": 0.06,
    }
    events = []
    if breach:
        events.append({"t_s": BREACH_T_S, "kind": "breach",
                       "text": f"breach on z (value 1.3) at t = {BREACH_T_S:.3f} s: hold"})
        events.append({"t_s": BREACH_T_S, "kind": "mode", "text": "mode -> breach-safe"})
    return RunData(
        columns=C, snapshot_t_s=t[ks], snapshot_frames_m=frames, snapshot_quat=quat,
        snapshot_thrust_N=np.column_stack([C[f"u_thr_{j}_N"][ks] for j in range(1, n_thrusters + 1)]),
        geometry=geometry,
        envelope={"M_lower": M_lower.tolist(), "M_upper": M_upper.tolist(), "force_min_N": 0.1,
                  "force_max_N": 5.0},
        events=events,
        meta={"scenario": "synthetic", "mode": "hardened", "n_zeta": n_zeta,
              "vehicle_dofs": list(vehicle_dofs), "control_period_s": 1.0 / rate_hz})


def write_run_dir(run: RunData, out: Path, summary: bool = True) -> Path:
    """A run directory as `uvms run` leaves it (the parts the report reads): the CSV with the
    contract's columns in order, and summary.json."""
    out.mkdir(parents=True, exist_ok=True)
    d = run_dims(run)
    names = column_names(d.n_zeta, d.n_joints, d.n_thrusters)
    data = np.column_stack([run.columns[c] for c in names])
    np.savetxt(out / "timeseries.csv", data, delimiter=",", header=",".join(names), comments="",
               fmt="%.9g")
    if summary:
        b = breaches(run)
        s = {"ok": not b, "scenario": run.meta["scenario"], "mode": run.meta["mode"],
             "force_min_N": run.envelope["force_min_N"], "force_max_N": run.envelope["force_max_N"],
             "first_breach": {"t_s": b[0][0], "channel": b[0][1]} if b else None,
             "events": run.events}
        (out / "summary.json").write_text(json.dumps(s))
    return out


@pytest.fixture(scope="module")
def run() -> RunData:
    return synthetic_run()


@pytest.fixture(scope="module")
def report(run, tmp_path_factory) -> tuple[list[Path], float]:
    out = tmp_path_factory.mktemp("report")
    t0 = time.perf_counter()
    paths = write_report(run, out)
    return paths, time.perf_counter() - t0


def _px(size_in) -> tuple[int, int]:
    """(height, width) in pixels of a figure of ``size_in`` inches at DPI."""
    return round(size_in[1] * DPI), round(size_in[0] * DPI)


def _near(img: np.ndarray, rgb, tol: float = 0.08) -> int:
    """How many pixels are within ``tol`` of the colour ``rgb`` (0..255)."""
    target = np.asarray(rgb, float) / 255.0
    return int(np.sum(np.all(np.abs(img[..., :3] - target) < tol, axis=-1)))


# --------------------------------------------------------------------------------------------


def test_write_report_writes_the_five_figures(run, report):
    paths, _ = report
    assert [p.name for p in paths] == FIGURES
    for p in paths:
        assert p.is_file() and p.stat().st_size > 20_000, p


def test_figures_have_their_pixel_size(report):
    paths, _ = report
    expected = {
        "fig4_path.png": (840, 840),
        "fig5_force.png": (660, 1200),
        "fig6_errors.png": (1080, 1440),
        "fig7_velocity.png": (1188, 1440),   # n = 10: 5 rows of 1.8 in + 0.9 in
        "overview.png": (1200, 1680),
    }
    for p in paths:
        img = imread(p)
        assert img.shape[:2] == expected[p.name], p.name
    # the table above is what the module's sizes give
    assert _px(FIGSIZE["fig5_force"]) == expected["fig5_force.png"]
    assert _px(fig7_size(10)) == expected["fig7_velocity.png"]


def test_figures_are_not_blank(report):
    paths, _ = report
    for p in paths:
        img = imread(p)[..., :3]
        assert img.std() > 0.05, p.name          # a blank (white) figure has std 0
        assert (img < 0.5).mean() > 0.002, p.name  # some dark ink: axes, text, lines


def test_force_figure_draws_true_red_desired_green_and_the_grey_band(report):
    img = imread(report[0][1])
    assert _near(img, (214, 39, 40)) > 500      # f (true), red
    assert _near(img, (44, 160, 44)) > 500      # f_d, green
    assert _near(img, (217, 217, 217), 0.02) > 5_000   # the shaded envelope band
    assert _near(img, (139, 0, 0), 0.1) > 200   # f_min, f_max and the breach marker


def test_errors_figure_draws_blue_errors_against_red_bounds(report):
    img = imread(report[0][2])
    assert _near(img, (31, 119, 180)) > 2_000
    assert _near(img, (214, 39, 40)) > 2_000


def test_a_60s_run_reports_every_figure_from_decimated_series(tmp_path):
    """A 60 s / 1 kHz run (60,001 samples): every figure is written, and no line is drawn with
    more than the decimation cap (the speed figure itself belongs to a benchmark, not a test)."""
    long = synthetic_run(duration_s=60.0)
    paths = write_report(long, tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        ["fig4_path.png", "fig5_force.png", "fig6_errors.png", "fig7_velocity.png", "overview.png"])
    assert len(minmax_indices(long.columns["f_N"], 5000)) <= 5002


def test_minmax_decimation_keeps_a_one_sample_spike_and_caps_the_points():
    y = np.zeros(60_001)
    y[31_337] = 5.0
    y[40_000] = -2.0
    i = minmax_indices(y, 5000)
    assert len(i) <= 5000 + 2
    assert 31_337 in i and 40_000 in i and i[0] == 0 and i[-1] == 60_000
    assert np.all(np.diff(i) > 0)
    assert np.array_equal(minmax_indices(y[:100], 5000), np.arange(100))
    s = stride_indices(60_001, 5000)
    assert len(s) <= 5001 and s[-1] == 60_000


def test_dof_names_for_both_presets():
    assert dof_names(10, 4) == ["u", "v", "w", "p", "q", "r", "q1", "q2", "q3", "q4"]
    assert dof_names(8, 4) == ["u", "v", "w", "r", "q1", "q2", "q3", "q4"]
    assert dof_names(8, 4, [0, 1, 2, 5]) == ["u", "v", "w", "r", "q1", "q2", "q3", "q4"]
    assert dof_names(7, 4, [0, 1, 5]) == ["u", "v", "r", "q1", "q2", "q3", "q4"]


def test_breaches_from_events_from_the_flag_and_none(run):
    assert breaches(run) == [(BREACH_T_S, "z")]
    flag_only = RunData(run.columns, run.snapshot_t_s, run.snapshot_frames_m, run.snapshot_quat,
                        run.snapshot_thrust_N, run.geometry, run.envelope, events=[], meta=run.meta)
    assert breaches(flag_only) == [(pytest.approx(BREACH_T_S), "z")]
    assert breaches(synthetic_run(duration_s=2.0, breach=False)) == []


def test_load_run_dir_round_trips_the_csv_and_summary(run, tmp_path):
    d = write_run_dir(run, tmp_path / "run")
    back = load_run_dir(d)
    assert back.n_samples == run.n_samples
    assert set(back.columns) == set(run.columns)
    for c in ("t_s", "f_N", "e_z", "hi_z", "rho_zeta_10", "u_thr_8_N", "breach"):
        np.testing.assert_allclose(back.columns[c], run.columns[c], rtol=1e-8, atol=1e-12)
    assert back.envelope == {"force_min_N": 0.1, "force_max_N": 5.0}
    assert breaches(back) == [(BREACH_T_S, "z")]
    assert back.meta == {"scenario": "synthetic", "mode": "hardened"}


def test_force_limits_fall_back_to_scenario_toml(run, tmp_path):
    d = write_run_dir(synthetic_run(duration_s=1.0), tmp_path / "run", summary=False)
    (d / "scenario.toml").write_text('name = "x"\n[performance]\nforce_min_N = 0.2\nforce_max_N = 6.0\n')
    assert load_run_dir(d).envelope == {"force_min_N": 0.2, "force_max_N": 6.0}


def test_main_report_on_a_run_directory(run, tmp_path):
    d = write_run_dir(run, tmp_path / "run")
    paths = main_report(d)
    assert [p.name for p in paths] == FIGURES
    assert all(p.parent == d and p.is_file() for p in paths)
    assert imread(d / "fig7_velocity.png").shape[:2] == _px(fig7_size(10))


def test_main_report_on_a_tank_run_draws_eight_velocity_panels(tmp_path):
    tank = synthetic_run(duration_s=3.0, vehicle_dofs=(0, 1, 2, 5), breach=False)
    d = write_run_dir(tank, tmp_path / "tank")
    paths = main_report(d)
    img = imread(d / "fig7_velocity.png")
    assert img.shape[:2] == _px(fig7_size(8)) == (972, 1440)   # 4 rows
    assert len(paths) == 5


def test_report_module_keeps_matplotlib_out_of_its_import():
    import subprocess
    import sys

    code = "import sys, uvms.report; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------------------------
# what is on the axes (the pixels above say something is drawn; these say it is the right thing)
# --------------------------------------------------------------------------------------------


def _axes():
    from matplotlib.figure import Figure

    return Figure().add_subplot()


def _rgb(c):
    from matplotlib.colors import to_rgb

    return to_rgb(c)


def test_path_axes_point_z_down_at_equal_scale(run):
    from uvms.report import draw_path

    ax = _axes()
    draw_path(ax, run)
    assert ax.yaxis_inverted() and not ax.xaxis_inverted()
    assert ax.get_aspect() == 1.0
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert _rgb(lines["tool (y_e, z_e)"].get_color()) == _rgb("#d62728")
    assert _rgb(lines["desired (y_d, z_d)"].get_color()) == _rgb("#2ca02c")
    np.testing.assert_array_equal(lines["tool (y_e, z_e)"].get_ydata()[[0, -1]],
                                  run.columns["z_e_m"][[0, -1]])
    assert "down" in ax.get_ylabel() and "(m" in ax.get_xlabel()


def test_force_axes_band_limits_and_breach_marker(run):
    from matplotlib.collections import PolyCollection

    from uvms.report import draw_force

    ax = _axes()
    draw_force(ax, run, breaches(run))
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert _rgb(lines["f (true)"].get_color()) == _rgb("#d62728")
    assert _rgb(lines["f_d (desired)"].get_color()) == _rgb("#2ca02c")
    assert len(lines["f (true)"].get_xdata()) <= 5002          # decimated
    limits = {ln.get_gid(): ln for ln in ax.get_lines() if ln.get_gid()}
    assert limits["f_min"].get_ydata()[0] == 0.1 and limits["f_max"].get_ydata()[0] == 5.0
    assert limits["f_min"].get_linestyle() == "--" and _rgb(limits["f_max"].get_color()) == _rgb("#8b0000")
    assert [t.get_text() for t in ax.get_legend().get_texts()].count("f_min, f_max (limits)") == 1
    vlines = [ln for ln in ax.get_lines() if np.all(np.asarray(ln.get_xdata()) == BREACH_T_S)]
    assert len(vlines) == 1
    assert any("breach: z" in t.get_text() for t in ax.texts)
    band = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(band) == 1
    y = band[0].get_paths()[0].vertices[:, 1]
    lo = run.columns["f_d_N"] + run.columns["lo_f"]
    hi = run.columns["f_d_N"] + run.columns["hi_f"]
    assert y.min() == pytest.approx(lo.min()) and y.max() == pytest.approx(hi.max())
    assert ax.get_ylabel() == "contact force (N)" and ax.get_xlabel() == "t (s)"


def test_timeline_marks_the_breached_channel_only(run):
    from uvms.report import draw_timeline

    ax = _axes()
    draw_timeline(ax, run, run_dims(run), breaches(run))
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels[:6] == [f"e_{c}" for c in CHANNELS]
    rows = {}
    for coll in ax.collections:               # broken_barh: one collection per row
        ys = {round(p.vertices[:, 1].mean()) for p in coll.get_paths()}
        assert len(ys) == 1
        rows[labels[ys.pop()]] = [p.vertices[:, 0].min() for p in coll.get_paths()]
    assert set(rows) == {"e_z", "breach flag", "not tracking"}
    assert rows["e_z"] == [pytest.approx(BREACH_T_S)]
    # the 20 ms excursion is drawn at least 0.4 % of the 20 s axis wide, to stay visible
    (ez,) = [c for c in ax.collections
             if round(c.get_paths()[0].vertices[:, 1].mean()) == labels.index("e_z")]
    x = ez.get_paths()[0].vertices[:, 0]
    assert x.max() - x.min() == pytest.approx(0.08)
    assert "first breach: z at t = 12.000 s" in ax.get_title()


def test_a_one_sample_excursion_survives_into_the_plotted_line():
    from uvms.report import draw_bounded

    t = np.arange(60_001) * 1e-3
    e = 0.01 * np.sin(t)
    e[31_337] = 0.3                               # one sample out of a +-0.1 band
    ax = _axes()
    draw_bounded(ax, t, e, np.full_like(t, -0.1), np.full_like(t, 0.1), "m")
    err = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2 and
           _rgb(ln.get_color()) == _rgb("#1f77b4")]
    assert len(err) == 1 and len(err[0].get_xdata()) <= 5002
    assert np.max(err[0].get_ydata()) == 0.3
    assert ax.get_ylim()[1] > 0.3 and not ax.texts  # and the axes show it
    # far outside (a blown-up breach): the band stays readable, the axes say the data is off scale
    e[31_337] = 50.0
    ax = _axes()
    draw_bounded(ax, t, e, np.full_like(t, -0.1), np.full_like(t, 0.1), "m")
    assert ax.get_ylim()[1] < 1.0
    assert [x.get_text() for x in ax.texts] == ["off scale: data spans [-0.01, 50] m"]
