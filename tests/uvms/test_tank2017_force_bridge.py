"""Issue 11: the tank's load cells go through a PhidgetBridge-class 24-bit bridge whose fastest
data interval is 8 ms (125 Hz), not 1 kHz. Sampled at 1 kHz with the same noise density, a single
first sample 0.27 N off (0.22 N per-sample noise, 0.05 N tare residual) seeded the law's force
filter and sized its velocity envelopes (rho_zeta0 from e_zeta(0)); when the filter settled on the
true force, zeta_8 left its envelope 2 ms into paper-sim on seed 9 (sim/sensing.py ForceConfig,
docs/scenario.md)."""

from __future__ import annotations

import json
import math

import pytest

from uvms.cli import main
from uvms.report import read_timeseries
from uvms.runner import sensing_summary
from uvms.scenario import load_scenario, with_overrides
from uvms.sim.sensing import SensorsConfig, white_std


def test_the_tank_bridge_samples_at_its_fastest_data_interval():
    t = SensorsConfig(preset="tank-2017")
    assert t.force.rate_hz == 125.0  # PhidgetBridge class: 8 ms data interval
    assert SensorsConfig(preset="field").force.rate_hz == 1000.0  # a wrist F/T's 1 kHz
    # the density is the sensor's: a sample of the 125 Hz bridge is sqrt(8) cleaner than a 1 kHz one
    assert white_std(t.force.noise_density_N, t.force.rate_hz) == pytest.approx(
        white_std(t.force.noise_density_N, 1000.0) / math.sqrt(8.0))


def test_the_design_counts_a_held_slow_sample_at_the_control_rate():
    """The estimator hands the latest 125 Hz sample on at every 1 ms period: to the law's
    filters that is white noise of the same density at the control rate, not 0.04 N white."""
    s = with_overrides(load_scenario("paper-sim"), {"sensors.preset": "tank-2017"})
    ss = sensing_summary(s)
    fo = s.sensors.force
    expected = math.hypot(white_std(fo.noise_density_N, 1.0 / s.timing.control_period_s),
                          fo.resolution_N / math.sqrt(12.0))
    assert ss.force_noise_std_N == pytest.approx(expected)


def test_paper_sim_on_the_tank_sensors_survives_its_first_samples(tmp_path):
    """Seed 9 used to breach zeta_8 at t = 0.002 s (f_meas(0) = 0.771 N against f = 0.5 N)."""
    out = tmp_path / "s9"
    code = main(["run", "--scenario", "paper-sim", "--set", "sensors.preset=tank-2017",
                 "--set", "seed=9", "--set", "duration_s=0.1", "--no-recording", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["ok"] is True and summary["first_breach"] is None
    cols = read_timeseries(out)
    # the first measurement that seeds the law is within 3 sigma of a 125 Hz sample (+ the bias)
    fo = SensorsConfig(preset="tank-2017").force
    err = abs(float(cols["f_meas_N"][0]) - float(cols["f_N"][0]))
    assert err <= abs(fo.bias_N) + 3.0 * white_std(fo.noise_density_N, fo.rate_hz)
    assert not cols["breach"].any()
