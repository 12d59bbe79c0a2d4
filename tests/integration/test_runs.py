"""`uvms run` end to end, as a user runs it: real processes, real files, the paper's inequalities
checked on logged data."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms.compose import plant_from_scenario
from uvms.loop import run_closed_loop
from uvms.verdict import envelope_violations
from uvms.runner import build_controller
from uvms.report import load_run_dir, read_timeseries
from uvms.scenario import load_scenario, loads_scenario

UVMS = Path(sys.executable).with_name("uvms")


def uvms(*args, timeout=600):
    return subprocess.run([str(UVMS), *args], capture_output=True, text=True, timeout=timeout)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def tank_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tank")
    proc = uvms("run", "--scenario", "tank", "--out", str(out), "--duration", "3", "--csv")
    return out, proc


def test_run_writes_every_output_with_exact_counts(tank_run):
    out, proc = tank_run
    assert proc.returncode in (0, 1), proc.stderr
    assert "Traceback" not in proc.stderr
    for name in ("timeseries.parquet", "timeseries.csv", "summary.json", "scenario.toml", "run.rrd"):
        assert (out / name).is_file(), name
    cols = read_timeseries(out)  # the Parquet
    # --csv: the same columns, in order, the same numbers to the CSV's 9 significant digits
    text = read_csv(out / "timeseries.csv")
    assert list(text) == list(cols)
    for c in cols:
        np.testing.assert_allclose(text[c], cols[c], rtol=1e-8, atol=1e-300, err_msg=c)
    # one row per control period, t = 0 included: 3 s at 1 ms
    assert len(cols["t_s"]) == 3001
    np.testing.assert_allclose(np.diff(cols["t_s"]), 1e-3, atol=1e-9)
    for c in ("f_N", "f_meas_N", "f_d_N", "y_e_m", "z_e_m", "y_d_m", "z_d_m", "e_f", "e_y",
              "e_z", "e_o1", "e_o2", "e_o3", "rho_f", "rho_o3", "e_zeta_1", "rho_zeta_8",
              "tau_1", "tau_8", "breach"):
        assert c in cols, c
        assert np.all(np.isfinite(cols[c])), c
    # the tank controls 8 DoF (surge, sway, heave, yaw + 4 joints): no tau_9
    assert "tau_9" not in cols
    # the logged true force error is the logged force minus the reference
    np.testing.assert_allclose(cols["e_f"], cols["f_N"] - cols["f_d_N"], atol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("ok", "force_range_N", "first_breach", "contact_lost", "rms_error", "max_abs_tau",
                "sim_time_s", "wall_time_s", "real_time_factor"):
        assert key in summary, key
    assert summary["force_range_N"] == [pytest.approx(cols["f_N"].min(), rel=1e-6),
                                        pytest.approx(cols["f_N"].max(), rel=1e-6)]
    assert summary["sim_time_s"] == pytest.approx(3.0)
    assert (proc.returncode == 0) == summary["ok"]
    # the summary line names the scenario and the verdict
    assert proc.stdout.startswith("tank [hardened]: ")


def test_resolved_scenario_reloads_to_the_same_scenario(tank_run):
    out, _ = tank_run
    again = loads_scenario((out / "scenario.toml").read_text(), "scenario.toml")
    assert again.robot == load_scenario("tank").robot
    assert again.duration_s == 3.0
    assert again.model_copy(update={"duration_s": 60.0}) == load_scenario("tank")


def test_summary_ok_agrees_with_the_envelope_checker_on_the_logged_data(tank_run):
    out, _ = tank_run
    run = load_run_dir(out)
    summary = json.loads((out / "summary.json").read_text())
    viol = envelope_violations(run)
    assert [v["channel"] for v in viol] == [v["channel"] for v in summary["envelope_violations"]]
    held = not viol and summary["first_breach"] is None and not summary["contact_lost"]
    assert held == summary["ok"]


def test_envelope_checker_finds_a_planted_violation(tank_run):
    out, _ = tank_run
    run = load_run_dir(out)
    k = len(run.columns["t_s"]) // 2
    run.columns["e_y"] = run.columns["e_y"].copy()
    run.columns["e_y"][k] = run.columns["hi_y"][k]  # exactly on the bound: not strictly inside
    viol = envelope_violations(run)
    assert any(v["channel"] == "y" and v["t_s"] <= run.columns["t_s"][k] for v in viol)


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[contact]\nstifness = 300.0\n')
    out = tmp_path / "out"
    proc = uvms("run", "--scenario", str(bad), "--out", str(out))
    assert proc.returncode == 2
    assert "contact.stifness: unknown key" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_infeasible_design_is_refused_before_running(tmp_path):
    """f_min above f_d - M_lower rho_f: the contact-floor inequality of section 3 fails."""
    out = tmp_path / "out"
    proc = uvms("run", "--scenario", "paper-sim", "--out", str(out), "--set",
                "performance.force_min_N=1.0")
    assert proc.returncode == 2
    assert "contact-floor" in proc.stderr and "f_min" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    design = uvms("design", "paper-sim", "--set", "performance.force_min_N=1.0")
    assert design.returncode == 2 and "[FAIL] contact-floor" in design.stdout


def test_literal_paper_mode_at_the_papers_sample_time_reports_its_breach(tmp_path):
    """Eqs. 8-25 as printed at 0.1 s: stops or completes without NaN, first breach reported,
    exit 1 (docs/method.md section 5: every variant left its envelope within 0.3 s)."""
    out = tmp_path / "paper01"
    proc = uvms("run", "--scenario", "paper-sim", "--out", str(out), "--duration", "5",
                "--set", 'controller.mode="paper"', "--set", "timing.control_period_s=0.1",
                "--no-recording")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["first_breach"] is not None and summary["first_breach"]["t_s"] < 1.0
    assert not summary["ok"]
    assert not (out / "timeseries.csv").exists()  # CSV only on request
    cols = read_timeseries(out)
    assert len(cols["t_s"]) == 501  # the truth is logged every 10 ms whatever the control period
    assert np.max(np.diff(cols["t_s"])) <= 0.010 + 1e-9
    for name, v in cols.items():
        assert np.all(np.isfinite(v)), name
    assert "BREACH" in proc.stdout


@pytest.mark.parametrize("name", ["paper-sim", "tank"])
def test_hardened_built_ins_hold_the_papers_envelopes_for_their_whole_run(name):
    """The acceptance of the method: 60 s with the paper's current and 5 % noise (paper-sim,
    tables 1-4) or the tank's 5 N: the *true* force inside (f_min, f_max) and every true level-I
    error strictly inside its envelope (eq. 11) at every control sample, contact never lost, no
    breach. Checked on the logged data by the envelope checker."""
    s = load_scenario(name)
    rng = np.random.default_rng(s.seed)
    plant = plant_from_scenario(s, rng)
    run = run_closed_loop(plant, build_controller(s, plant), s, rng)
    assert run.n_samples == int(round(s.duration_s / s.timing.control_period_s)) + 1
    assert envelope_violations(run) == []
    f = run.columns["f_N"]
    assert np.all(f > s.performance.force_min_N) and np.all(f < s.performance.force_max_N)
    assert not run.events, run.events
    assert np.all(run.columns["breach"] == 0)
