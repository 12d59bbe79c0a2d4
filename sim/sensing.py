"""Sensors as they are: one model per source, each at its own rate, late, noisy, biased and lossy.

Issue 11, item 1. ``sim/sensors.py``'s ``measure()`` hands the controller the whole state at the
control rate (the ``ideal`` preset: today's behaviour, bit for bit, and untouched here). This module
models what a real UVMS gets instead (the paper's tank, section 4.2.1: a 30 fps camera with ArUco
markers for the vehicle pose relative to the panel, a 100 Hz AHRS, joint encoders and 4 load cells;
a field vehicle: DVL, depth, USBL, AHRS, wrist F/T). Pure numpy: no I/O, no bus, no clock. The
samples are the contract types of ``bus/sensing.py``.

Sources (``SOURCES``, in this order) and what each sample carries:

==========  ==================  ===============================================================
source      sample              model
==========  ==================  ===============================================================
encoders    ``JointSample``     q + white noise, quantised to ``counts_per_rev``; qd + noise
force       ``ForceSample``     wrist: the tool's normal force on the panel; loadcells: the 4
                                corner cells (``sim.sensors.loadcell_forces``) each with its own
                                noise, bias/4 and drift, saturated at +-range/4, quantised; the
                                normal is their sum (as ``measure()``)
imu         ``ImuSample``       attitude (body-axes noise, heading random walk), gyro (bias +
                                random walk + noise, saturated), specific force
                                f = R^T (a_world - g_world), g_world = [0, 0, g] (NED): at rest
                                and level it reads [0, 0, -g]
camera      ``CameraFix``       vehicle pose in the panel (world) frame, only while a marker is
                                inside the field-of-view cone and the range band and no
                                occlusion is under way
dvl         ``DvlSample``       body velocity over ground, (1 + scale_error) v + noise
depth       ``DepthSample``     world z + bias + drift + noise, quantised
usbl        ``UsblFix``         position + noise growing with the slant range to the transceiver
==========  ==================  ===============================================================

Conventions (docs/scenario.md, section ``[sensors]``):

- White noise given as a *density* ``*_noise_density_*`` (unit/sqrt(Hz), one-sided) has the
  per-sample std ``white_std(density, rate_hz) = density * sqrt(rate_hz / 2)`` (the density
  integrated up to the Nyquist frequency): a faster sensor is noisier per sample and exactly as
  informative per second. Sources whose datasheets quote a per-fix figure (camera, DVL, depth,
  USBL, AHRS attitude) take ``*_std_*`` at their own rate instead.
- A random walk ``*_walk_*`` (unit/sqrt(s)) moves by ``walk * sqrt(dt) * n`` between two samples
  of its source, so its std after t seconds is ``walk * sqrt(t)``.
- Latency: ``t_avail_s = t_meas_s + latency_s + jitter_s * u``, u uniform in [0, 1), and never
  before the same source's previous sample (a serial link is first in, first out).
- Dropouts: each sample is lost with probability ``dropout_prob`` (drawn whether or not it is
  lost, so that a lost sample does not shift the random stream).
- Noise is plain Gaussian (``measure()``'s 3-sigma truncation is the paper's "bounded" noise of
  the ideal preset, not a sensor property).

API (for the loop and the bus nodes; nothing here is wired into them)::

    suite = suite_from_settings(scenario.sensors, force_sensor=scenario.robot.force_sensor,
                                n_joints=model.n_joints, seed=scenario.seed,
                                loadcells=setup.loadcells, panel_x_m=scenario.contact.panel_x_m,
                                gravity_mps2=model.scalars[1])
    if suite is None:             # preset "ideal": use sim.sensors.measure() as before
        ...
    for each physics step:        # call it at the physics rate (1 kHz); its cost when nothing is
        samples = suite.sample(t_s, true_signals(model, state))   # due is two comparisons
        # samples: the list of bus.sensing samples that BECAME AVAILABLE at t_s (t_avail_s <= t_s),
        # in order of t_avail_s; fuse each at its t_meas_s (the estimator re-propagates).

``sample(t_s, true, a_world_mps2=None)``: each source is measured at the first call whose ``t_s``
reaches its next due time (``t0 + k / rate_hz``, t0 = the first call's time: the long-run rate is
exact, each sample's ``t_meas_s`` is the time of the truth it was taken from); a source faster
than the calls gets one sample per call. The IMU's world acceleration is ``a_world_mps2`` when
given, else the backward difference of the world velocity R(q) v_body between this call and the
previous one (zero at the first call: the plant starts at rest). Do not mutate a ``TrueSignals``
after handing it over (the previous one is kept for that difference). Deterministic given the
seed: each source draws from its own stream (spawned from the seed in ``SOURCES`` order), so
turning one source off or changing its numbers never changes another's noise.

Cost (measured here, 2 busy cores): about 0.4 us a call when nothing is due or in flight, 16-25
us when the 1 kHz encoders and force are due (wrist / load cells). ``suite.sources`` lists the
enabled sources (``name``, ``cfg`` the resolved table), ``suite.source(name)`` one of them with
its state (``bias_N``, ``gyro_bias_radps``, ``accel_bias_mps2``, ``heading_err_rad``, ``bias_m``,
``occluded_until_s``), ``suite.pending`` the samples still in flight.

The settings (``SensorsConfig``: ``sensors.preset`` and the tables ``[sensors.<source>]``) are
declared here, next to the models that read them, with every number's source; ``uvms/scenario.py``
loads them strictly like every other section.
"""

from __future__ import annotations

import heapq
import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, Field, model_serializer, model_validator

from uvms.bus.sensing import (
    AnySample,
    CameraFix,
    DepthSample,
    DvlSample,
    ForceSample,
    ImuSample,
    JointSample,
    UsblFix,
)
from uvms.core.config import Finite, NonNegative, Positive, _array, _bounded, _num, _rule, _rules, _Section
from uvms.sim.sensors import SENSOR_KINDS, LoadCellLayout, TrueSignals, loadcell_forces, perturb_quat_kernel

__all__ = [
    "SOURCES",
    "PRESETS",
    "SensorPreset",
    "EncodersConfig",
    "ForceConfig",
    "ImuConfig",
    "CameraConfig",
    "DvlConfig",
    "DepthConfig",
    "UsblConfig",
    "SensorsConfig",
    "SensorSuite",
    "suite_from_settings",
    "white_std",
    "GRAVITY_MPS2",
]

SOURCES: tuple[str, ...] = ("encoders", "force", "imu", "camera", "dvl", "depth", "usbl")
"""Every sensor source, in the order of the suite's random streams and of a call's samples."""

GRAVITY_MPS2 = 9.81
"""g of the specific-force model (the plant's presets use 9.81, sim/params.py)."""

_EPS_S = 1e-9  # time tolerance: the loop's clock is a sum of float steps


def white_std(density: float, rate_hz: float) -> float:
    """Per-sample std of white noise of one-sided density ``density`` (unit/sqrt(Hz)) sampled at
    ``rate_hz``: the density integrated up to the Nyquist frequency, density * sqrt(rate / 2)."""
    return float(density) * math.sqrt(0.5 * float(rate_hz))


# --------------------------------------------------------------------------------------------
# Settings: [sensors] and [sensors.<source>]
# --------------------------------------------------------------------------------------------

SensorPreset = Literal["ideal", "tank-2017", "field"]


def _key(default: Any, what: str, source: str) -> Any:
    """A field whose description states its meaning, its default and where the number comes from."""
    shown = "true" if default is True else "false" if default is False else (
        _num(default) if isinstance(default, (int, float)) else repr(list(default)).replace("(", "[").replace(")", "]"))
    return Field(default, description=f"{what} Default {shown} ({source}).")


def _check_counts(v: int) -> int:
    if not 0 <= v <= 2**32:
        raise _rule(f"must be an integer between 0 (no quantisation) and 2^32, got {v}")
    return v


Probability = _bounded(ge=0.0, lt=1.0)
Seconds = _bounded(ge=0.0, le=10.0)

_TIMING_NOTE = "the physics rate 1 / timing.physics_step_s"


class EncodersConfig(_Section):
    """``[sensors.encoders]``: the arm's joint encoders (and the drives' joint rates)."""

    enabled: bool = _key(True, "Whether the encoders are sampled.", "tank-2017 and field: on")
    rate_hz: Positive = _key(1000.0, f"Samples per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "the arm's joint loop; the paper gives no rate, issue 11 asks 1 kHz")
    latency_s: Seconds = _key(0.001, "Delay from sampling to availability, s; 0 to 10.",  # type: ignore[valid-type]
                              "our choice: one 1 kHz bus cycle")
    jitter_s: Seconds = _key(0.0, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "our choice")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.0, "Probability that a sample is lost; 0 <= p < 1.", "our choice")  # type: ignore[valid-type]
    counts_per_rev: Annotated[int, AfterValidator(_check_counts)] = _key(
        4096, "Encoder resolution, counts per revolution (an integer; 0 = no quantisation): angles are "
        "rounded to multiples of 2 pi / counts_per_rev.",
        "12-bit absolute magnetic encoder class; the paper's custom arm gives none")
    noise_density_rad: NonNegative = _key(0.0, "White noise on each angle before quantisation, rad/sqrt(Hz); >= 0.",  # type: ignore[valid-type]
                                          "our choice: quantisation dominates an absolute encoder")
    report_rates: bool = _key(True, "Whether the samples carry joint rates (the drives' own estimate); "
                              "false leaves qd_joints_radps empty for the estimator to derive.",
                              "section 4.2.1: position and velocity of the joints from the encoders")
    rate_noise_density_radps: NonNegative = _key(0.002, "White noise on each reported joint rate, rad/s/sqrt(Hz); >= 0.",  # type: ignore[valid-type]
                                                 "our choice: 0.045 rad/s per sample at 1 kHz, a filtered "
                                                 "count difference")


class ForceConfig(_Section):
    """``[sensors.force]``: the contact-force sensor ``robot.force_sensor`` names: a wrist F/T
    (its normal channel) or the panel's 4 load cells (each cell; the normal is their sum)."""

    enabled: bool = _key(True, "Whether the force sensor is sampled.", "tank-2017 and field: on")
    rate_hz: Positive = _key(125.0, f"Samples per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "tank-2017: the PhidgetBridge 4-input class (24-bit) the paper names, whose fastest "
                             "data interval is 8 ms; each sample integrates its interval, so the density gives its "
                             "noise; field: a wrist F/T's 1 kHz")
    latency_s: Seconds = _key(0.002, "Delay from sampling to availability, s; 0 to 10.",  # type: ignore[valid-type]
                              "tank-2017: our choice, 2 ms through the USB bridge (section 4.2.1); "
                              "field: 0.001, an F/T on the arm's bus")
    jitter_s: Seconds = _key(0.0, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "our choice")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.0, "Probability that a sample is lost; 0 <= p < 1.", "our choice")  # type: ignore[valid-type]
    noise_density_N: NonNegative = _key(  # type: ignore[valid-type]
        0.005, "White noise of each channel (each load cell, or the wrist's normal), N/sqrt(Hz); >= 0.",
        "tank-2017: our choice, the density of 0.11 N per cell and 0.22 N on the sum per sample at 1 kHz (the "
        "paper's 5 % of 4-5 N, section 4.1), so 0.040 N per cell and 0.079 N on the sum per 125 Hz sample; "
        "field: 0.0022, 0.05 N per sample at 1 kHz, ATI Mini45 class")
    bias_N: Finite = _key(  # type: ignore[valid-type]
        0.05, "Bias of the measured normal force at start, N (bias/4 per load cell); any finite value.",
        "tank-2017: our choice, a tare residual; field: 0.2, an F/T tared in air then submerged")
    bias_walk_N: NonNegative = _key(  # type: ignore[valid-type]
        0.002, "Random walk of each channel's bias (drift), N/sqrt(s); >= 0.",
        "tank-2017: our choice, 0.015 N after 60 s; field: 0.01, thermal drift of a strain-gauge F/T in water")
    range_N: Positive = _key(  # type: ignore[valid-type]
        200.0, "Saturation, N: +-range_N on the wrist's normal, +-range_N / 4 on each load cell (as "
        "[noise] force_range_N); > 0.",
        "tank-2017: 5 kg load cells (49 N each); field: 145, ATI Mini45 SI-145-5 class")
    resolution_N: NonNegative = _key(  # type: ignore[valid-type]
        0.001, "Quantisation step of each channel, N; 0 = none.",
        "tank-2017: our choice, a 24-bit bridge on 5 kg cells; field: 0.0625, ATI Mini45 SI-145-5 class (1/16 N)")


class ImuConfig(_Section):
    """``[sensors.imu]``: the AHRS (the paper's SBG IG-500A, section 4.2.1: orientation, angular
    rate and acceleration at 100 Hz). MEMS AHRS class figures."""

    enabled: bool = _key(True, "Whether the AHRS is sampled.", "tank-2017 and field: on")
    rate_hz: Positive = _key(100.0, f"Samples per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "section 4.2.1: the AHRS at 100 Hz")
    latency_s: Seconds = _key(0.005, "Delay from sampling to availability, s; 0 to 10.",  # type: ignore[valid-type]
                              "our choice: the AHRS's filter and a 115200 baud serial frame")
    jitter_s: Seconds = _key(0.001, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "our choice: USB-serial")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.0, "Probability that a sample is lost; 0 <= p < 1.", "our choice")  # type: ignore[valid-type]
    gyro_noise_density_radps: NonNegative = _key(  # type: ignore[valid-type]
        8.7e-4, "Gyro white noise (angle random walk) per axis, rad/s/sqrt(Hz); >= 0.",
        "MEMS AHRS class: 0.05 deg/s/sqrt(Hz), 6.2e-3 rad/s per sample at 100 Hz")
    gyro_bias_radps: _array(3, Finite) = _key(  # type: ignore[valid-type]
        (0.002, -0.0015, 0.001), "Gyro bias at start, body axes [p, q, r], rad/s.",
        "MEMS AHRS class: about 0.1 deg/s left after the turn-on bias estimate")
    gyro_bias_walk_radps: NonNegative = _key(  # type: ignore[valid-type]
        1e-4, "Random walk of each gyro bias, rad/s/sqrt(s); >= 0.",
        "MEMS AHRS class: 0.05 deg/s after 60 s")
    gyro_range_radps: Positive = _key(  # type: ignore[valid-type]
        5.236, "Gyro saturation per axis, rad/s; > 0.", "MEMS AHRS class: +-300 deg/s")
    accel_noise_density_mps2: NonNegative = _key(  # type: ignore[valid-type]
        2.5e-3, "Accelerometer white noise per axis, m/s^2/sqrt(Hz); >= 0.",
        "MEMS AHRS class: 0.25 mg/sqrt(Hz)")
    accel_bias_mps2: _array(3, Finite) = _key(  # type: ignore[valid-type]
        (0.02, -0.015, 0.01), "Accelerometer bias at start, body axes, m/s^2.",
        "MEMS AHRS class: about 2 mg")
    accel_bias_walk_mps2: NonNegative = _key(  # type: ignore[valid-type]
        5e-4, "Random walk of each accelerometer bias, m/s^2/sqrt(s); >= 0.", "MEMS AHRS class")
    accel_range_mps2: Positive = _key(  # type: ignore[valid-type]
        49.05, "Accelerometer saturation per axis, m/s^2; > 0.", "MEMS AHRS class: +-5 g")
    attitude_std_rad: NonNegative = _key(  # type: ignore[valid-type]
        1.7e-3, "Noise of the fused attitude at the AHRS's rate: std of each component of a small "
        "body-axes rotation, rad; >= 0.", "MEMS AHRS class: 0.1 deg per sample")
    heading_walk_rad: NonNegative = _key(  # type: ignore[valid-type]
        1e-3, "Random walk of the heading (yaw about world z) error, rad/sqrt(s); >= 0.",
        "our choice: a magnetometer-aided heading beside a steel tank, 0.44 deg after 60 s")


class CameraConfig(_Section):
    """``[sensors.camera]``: the vehicle pose relative to the panel from a camera looking along the
    body x axis at fiducial markers on the panel (the tank's ArUco system, section 4.2.1)."""

    enabled: bool = _key(True, "Whether the camera is sampled.", "tank-2017: on; field: off")
    rate_hz: Positive = _key(30.0, f"Frames per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "section 4.2.1: the PlayStation Eye at 30 fps (the forward camera: 25 fps)")
    latency_s: Seconds = _key(0.08, "Delay from exposure to a pose, s; 0 to 10.",  # type: ignore[valid-type]
                              "our choice: exposure, USB transfer and marker detection at 640 x 480, "
                              "the 50-100 ms class")
    jitter_s: Seconds = _key(0.01, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.",  # type: ignore[valid-type]
                             "our choice: detection time varies with the image")
    dropout_prob: Probability = _key(0.02, "Probability that a frame yields no pose although a marker is "  # type: ignore[valid-type]
                                     "in view; 0 <= p < 1.", "our choice: missed detections (blur, glare)")
    position_std_m: NonNegative = _key(0.003, "Noise of each position component per fix, m; >= 0.",  # type: ignore[valid-type]
                                       "our choice: a 10 cm marker at 0.5 m at 640 x 480")
    attitude_std_rad: NonNegative = _key(0.01, "Noise of each component of a small body-axes rotation "  # type: ignore[valid-type]
                                         "per fix, rad; >= 0.", "our choice: about 0.6 deg")
    fov_deg: _bounded(gt=0.0, lt=180.0) = _key(  # type: ignore[valid-type]
        60.0, "Full apex angle of the viewing cone around the body x axis, deg; strictly between 0 and 180.",
        "the PS Eye's 75 deg diagonal narrowed by a flat port in water")
    range_min_m: NonNegative = _key(0.2, "Closest marker distance giving a pose, m; >= 0 and < range_max_m.",  # type: ignore[valid-type]
                                    "our choice: closer, the marker fills the image")
    range_max_m: Positive = _key(3.0, "Farthest marker distance giving a pose, m; > range_min_m.",  # type: ignore[valid-type]
                                 "our choice: a 10 cm marker at 640 x 480")
    markers_yz_m: _array(None, _array(2, Finite), min_items=1, what="[y, z] points") = _key(  # type: ignore[valid-type]
        ((-0.15, 0.0), (0.15, 0.0)), "Marker positions on the panel surface (x = contact.panel_x_m), "
        "world [y, z], m; at least one. A fix needs one inside the cone and the range band.",
        "our choice: either side of the work point, where the arm does not hide them")
    occlusion_rate_hz: NonNegative = _key(0.0, "Rate of occlusion events (Poisson), 1/s; >= 0; each hides "  # type: ignore[valid-type]
                                          "every marker for occlusion_s.", "our choice: the paper reports none")
    occlusion_s: NonNegative = _key(0.5, "Duration of one occlusion, s; >= 0.", "our choice")  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _range_band(self) -> CameraConfig:
        if not self.range_min_m < self.range_max_m:
            raise _rules([("range_max_m", f"must be > range_min_m ({_num(self.range_min_m)}), got {self.range_max_m!r}")])
        return self


class DvlConfig(_Section):
    """``[sensors.dvl]``: a Doppler velocity log (velocity over ground, body axes)."""

    enabled: bool = _key(False, "Whether the DVL is sampled.", "tank-2017: off, the tank has none; field: on")
    rate_hz: Positive = _key(5.0, f"Pings per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "DVL class: 5-10 Hz at short range")
    latency_s: Seconds = _key(0.1, "Delay from the ping to the velocity, s; 0 to 10.",  # type: ignore[valid-type]
                              "DVL class: about half a ping period of processing")
    jitter_s: Seconds = _key(0.02, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "our choice")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.02, "Probability that a ping gives no velocity; 0 <= p < 1.",  # type: ignore[valid-type]
                                     "our choice: lost bottom lock")
    noise_std_mps: NonNegative = _key(0.005, "Noise of each velocity component per ping, m/s; >= 0.",  # type: ignore[valid-type]
                                      "DVL class: single-ping std of a few mm/s at low speed")
    scale_error: _bounded(abs_le=0.1) = _key(0.002, "Scale-factor error: the DVL reads (1 + scale_error) v; "  # type: ignore[valid-type]
                                             "|value| <= 0.1.", "DVL class: +-0.2 % long-term accuracy")


class DepthConfig(_Section):
    """``[sensors.depth]``: a pressure depth sensor (world z of CO)."""

    enabled: bool = _key(False, "Whether the depth sensor is sampled.", "tank-2017: off; field: on")
    rate_hz: Positive = _key(10.0, f"Samples per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "pressure sensor class: about 10 Hz")
    latency_s: Seconds = _key(0.02, "Delay from sampling to availability, s; 0 to 10.",  # type: ignore[valid-type]
                              "our choice: the converter's integration time")
    jitter_s: Seconds = _key(0.0, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "our choice")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.0, "Probability that a sample is lost; 0 <= p < 1.", "our choice")  # type: ignore[valid-type]
    noise_std_m: NonNegative = _key(0.01, "Noise per sample, m; >= 0.",  # type: ignore[valid-type]
                                    "our choice: 1 mbar, a few times the 0.2 mbar resolution of the pressure sensor class, for surge and waves")
    bias_m: Finite = _key(0.05, "Bias at start, m; any finite value.",  # type: ignore[valid-type]
                          "our choice: atmospheric pressure and water density off by 0.5 kPa")
    bias_walk_m: NonNegative = _key(0.001, "Random walk of the bias, m/sqrt(s); >= 0.", "our choice: thermal drift")  # type: ignore[valid-type]
    resolution_m: NonNegative = _key(0.002, "Quantisation step, m; 0 = none.",  # type: ignore[valid-type]
                                     "pressure sensor class: 0.2 mbar")


class UsblConfig(_Section):
    """``[sensors.usbl]``: an acoustic (USBL) position fix of the vehicle."""

    enabled: bool = _key(False, "Whether the USBL is sampled.", "tank-2017: off; field: on")
    rate_hz: Positive = _key(1.0, f"Fixes per second, Hz; > 0 and <= {_TIMING_NOTE}.",  # type: ignore[valid-type]
                             "USBL class: about 1 Hz")
    latency_s: Seconds = _key(0.8, "Delay from the fix's instant to its availability, s; 0 to 10.",  # type: ignore[valid-type]
                              "USBL class: acoustic travel and the topside's processing, 0.5-1 s")
    jitter_s: Seconds = _key(0.2, "Extra delay, uniform in [0, jitter_s), s; 0 to 10.", "USBL class")  # type: ignore[valid-type]
    dropout_prob: Probability = _key(0.05, "Probability that a fix is lost; 0 <= p < 1.",  # type: ignore[valid-type]
                                     "our choice: multipath and lost replies")
    noise_std_m: NonNegative = _key(0.02, "Noise of each position component per fix, m; >= 0.", "USBL class")  # type: ignore[valid-type]
    range_fraction: _bounded(ge=0.0, le=0.1) = _key(  # type: ignore[valid-type]
        0.005, "Noise growing with the slant range to the transceiver: adds range_fraction x range in "
        "quadrature to noise_std_m; 0 to 0.1.", "USBL class: 0.5 % of the slant range")
    transceiver_world_m: _array(3, Finite) = _key(  # type: ignore[valid-type]
        (-10.0, 0.0, -5.0), "Position of the transceiver in world axes, m.",
        "our choice: on a support ship 11 m from the work site")


_CONFIGS: dict[str, type[_Section]] = {
    "encoders": EncodersConfig,
    "force": ForceConfig,
    "imu": ImuConfig,
    "camera": CameraConfig,
    "dvl": DvlConfig,
    "depth": DepthConfig,
    "usbl": UsblConfig,
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # the paper's tank (section 4.2.1): the tables' defaults above are its values
    "tank-2017": {name: {} for name in SOURCES},
    # a field vehicle: DVL, depth and USBL instead of the camera; a wrist F/T (ATI Mini45 class)
    "field": {
        "encoders": {},
        "force": {"rate_hz": 1000.0, "latency_s": 0.001, "noise_density_N": 0.0022, "bias_N": 0.2, "bias_walk_N": 0.01,
                  "range_N": 145.0, "resolution_N": 0.0625},
        "imu": {},
        "camera": {"enabled": False},
        "dvl": {"enabled": True},
        "depth": {"enabled": True},
        "usbl": {"enabled": True},
    },
}
"""Per preset, the keys that differ from the tables' defaults (which are tank-2017's). ``ideal``
has no tables: it is ``sim.sensors.measure()`` with ``[noise]``."""


class SensorsConfig(_Section):
    """``[sensors]``: which sensing the plant gives the controller. ``ideal`` (the default) is
    today's one full state per control period with ``[noise]``; ``tank-2017`` and ``field`` are
    sets of real sensors, each table ``[sensors.<source>]`` overriding the preset's keys."""

    # The tables are typed as the table itself, not ``X | None``, so that an error inside one names
    # its key (the loader's error paths follow model fields); None, the default, is never
    # validated and means "no table" (preset "ideal"), and TOML cannot write it.
    preset: SensorPreset = "ideal"
    """"ideal" (sim/sensors.py measure(): the whole state at the control rate with [noise], bit for
    bit as before), "tank-2017" (section 4.2.1: camera + markers 30 fps, AHRS 100 Hz, encoders at 1 kHz,
    load cells through a 125 Hz bridge) or "field" (DVL, depth, USBL, AHRS, wrist F/T, encoders). Default "ideal"."""

    encoders: EncodersConfig = None  # type: ignore[assignment]
    """``[sensors.encoders]``; only with a preset other than "ideal". Default: the preset's."""
    force: ForceConfig = None  # type: ignore[assignment]
    """``[sensors.force]``; only with a preset other than "ideal". Default: the preset's."""
    imu: ImuConfig = None  # type: ignore[assignment]
    """``[sensors.imu]``; only with a preset other than "ideal". Default: the preset's."""
    camera: CameraConfig = None  # type: ignore[assignment]
    """``[sensors.camera]``; only with a preset other than "ideal". Default: the preset's."""
    dvl: DvlConfig = None  # type: ignore[assignment]
    """``[sensors.dvl]``; only with a preset other than "ideal". Default: the preset's."""
    depth: DepthConfig = None  # type: ignore[assignment]
    """``[sensors.depth]``; only with a preset other than "ideal". Default: the preset's."""
    usbl: UsblConfig = None  # type: ignore[assignment]
    """``[sensors.usbl]``; only with a preset other than "ideal". Default: the preset's."""

    @model_validator(mode="before")
    @classmethod
    def _resolve_preset(cls, data: Any) -> Any:
        """Fill every table from the preset, the file's keys on top (the resolved form is what
        ``uvms scenario show`` writes)."""
        if not isinstance(data, dict):
            return data
        preset = data.get("preset", "ideal")
        if preset == "ideal":
            given = [name for name in SOURCES if data.get(name) is not None]
            if given:
                raise _rules([(name, 'a per-sensor table needs sensors.preset = "tank-2017" or "field" '
                               '(preset "ideal" is the full state with [noise])') for name in given])
            return data
        if not isinstance(preset, str) or preset not in PRESETS:
            return data  # the preset's own error names the choices
        out = dict(data)
        for name in SOURCES:
            user = data.get(name)
            if user is None:
                out[name] = dict(PRESETS[preset][name])
            elif isinstance(user, dict):
                out[name] = {**PRESETS[preset][name], **user}
        return out

    @model_serializer(mode="wrap")
    def _without_empty_tables(self, handler: Any) -> dict[str, Any]:
        # preset "ideal" has no tables: TOML has no null, and the resolved file must load again
        return {k: v for k, v in handler(self).items() if v is not None}

    def tables(self) -> dict[str, _Section]:
        """The resolved per-source tables (empty for "ideal")."""
        return {name: getattr(self, name) for name in SOURCES if getattr(self, name) is not None}


# --------------------------------------------------------------------------------------------
# The sources
# --------------------------------------------------------------------------------------------


def _q(x: float, step: float) -> float:
    """x rounded to a multiple of step (step 0: x itself)."""
    return x if step <= 0.0 else step * round(x / step)


def _clip(x: float, r: float) -> float:
    return -r if x < -r else r if x > r else x


_BLOCK = 256  # samples' worth of random draws taken at once (a draw per sample costs more than its use)


class _Source:
    """One sensor: its schedule, its latency and its random stream; ``take`` measures one sample.

    The hot sources (1 kHz) work on Python floats: for 1-4 values that is several times cheaper
    than numpy's per-call overhead."""

    name = ""
    n_draws = 0  # normal draws per sample (fixed: the stream never depends on the numbers)

    def __init__(self, cfg: Any, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.period_s = 1.0 / cfg.rate_hz
        self.latency_s = float(cfg.latency_s)
        self.jitter_s = float(cfg.jitter_s)
        self.dropout_prob = float(cfg.dropout_prob)
        self.t0_s = 0.0
        self.k = 0
        self.next_due_s = 0.0
        self.last_t_s: float | None = None  # the previous sample's t_meas (random walks)
        self.last_avail_s = -math.inf
        self._u: list = []
        self._d: list = []
        self._i = 0

    def start(self, t0_s: float) -> None:
        self.t0_s = self.next_due_s = t0_s
        self.k = 0

    def _draws(self) -> tuple[list[float], list[float]]:
        """This sample's uniforms [dropout, jitter, spare] and its n_draws standard normals."""
        i = self._i
        if i == len(self._u):
            self._u = self.rng.random((_BLOCK, 3)).tolist()
            self._d = self.rng.standard_normal((_BLOCK, self.n_draws)).tolist()
            i = 0
        self._i = i + 1
        return self._u[i], self._d[i]

    def fire(self, t_s: float, true: TrueSignals, suite: SensorSuite) -> tuple[float, AnySample] | None:
        """Measure at t_s; advance the schedule past t_s. (t_avail, sample), or None when lost."""
        self.k = max(self.k + 1, int((t_s + _EPS_S - self.t0_s) / self.period_s) + 1)
        self.next_due_s = self.t0_s + self.k * self.period_s
        dt = 0.0 if self.last_t_s is None else t_s - self.last_t_s
        self.last_t_s = t_s
        u, d = self._draws()
        t_avail = t_s + self.latency_s + self.jitter_s * u[1]
        if t_avail < self.last_avail_s:
            t_avail = self.last_avail_s
        sample = self.take(t_s, t_avail, dt, true, d, u, suite)
        if sample is None or u[0] < self.dropout_prob:
            return None
        self.last_avail_s = t_avail
        return t_avail, sample

    def take(self, t_s, t_avail, dt, true, d, u, suite):  # pragma: no cover - abstract
        raise NotImplementedError


class _Encoders(_Source):
    name = "encoders"

    def __init__(self, cfg: EncodersConfig, rng: np.random.Generator, n_joints: int) -> None:
        super().__init__(cfg, rng)
        self.n_draws = 2 * n_joints
        self.n_joints = n_joints
        self.step_rad = 0.0 if cfg.counts_per_rev == 0 else 2.0 * math.pi / cfg.counts_per_rev
        self.std_rad = white_std(cfg.noise_density_rad, cfg.rate_hz)
        self.rate_std_radps = white_std(cfg.rate_noise_density_radps, cfg.rate_hz)

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        n, std, step = self.n_joints, self.std_rad, self.step_rad
        q = [x + std * e for x, e in zip(np.asarray(true.q_joints_rad, dtype=float).tolist(), d)]
        if step > 0.0:
            q = [step * round(x / step) for x in q]
        qd = None
        if self.cfg.report_rates:
            s = self.rate_std_radps
            qd = tuple([x + s * e for x, e in zip(np.asarray(true.qd_joints_radps, dtype=float).tolist(), d[n:])])
        q = tuple(q)
        return JointSample(t_meas_s=t_s, t_avail_s=t_avail, q_joints_rad=q, qd_joints_radps=qd)


class _Force(_Source):
    name = "force"
    n_draws = 8  # 4 noise + 4 bias-walk draws (the wrist uses the first of each)

    def __init__(self, cfg: ForceConfig, rng: np.random.Generator, kind: str, layout: LoadCellLayout) -> None:
        super().__init__(cfg, rng)
        if kind not in SENSOR_KINDS:
            raise ValueError(f"force_sensor must be one of {SENSOR_KINDS}, got {kind!r}")
        self.kind = kind
        self.layout = layout
        self.std_N = white_std(cfg.noise_density_N, cfg.rate_hz)
        n = 1 if kind == "wrist" else 4
        #: each channel's current bias, N (the wrist's normal, or the 4 cells)
        self.bias_N = [cfg.bias_N / n] * n
        self.range_N = cfg.range_N / n

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        cfg = self.cfg
        w = cfg.bias_walk_N * math.sqrt(dt)
        b = self.bias_N
        r, std, step = self.range_N, self.std_N, cfg.resolution_N
        if self.kind == "wrist":
            b[0] += w * d[4]
            # the tool's force on the panel along +x (Newton 3 of f_tool_N, as measure())
            f = _q(_clip(-float(true.f_tool_N[0]) + b[0] + std * d[0], r), step)
            return ForceSample(t_meas_s=t_s, t_avail_s=t_avail, f_normal_N=f)
        cells = loadcell_forces(float(true.f_contact_N), true.contact_yz_m, self.layout).tolist()
        for i in range(4):
            b[i] += w * d[4 + i]
            cells[i] = _q(_clip(cells[i] + b[i] + std * d[i], r), step)
        return ForceSample(t_meas_s=t_s, t_avail_s=t_avail, f_normal_N=math.fsum(cells), f_cells_N=tuple(cells))


class _Imu(_Source):
    name = "imu"
    n_draws = 16  # gyro 3, gyro walk 3, accel 3, accel walk 3, attitude 3, heading walk 1

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator, gravity_mps2: float) -> None:
        super().__init__(cfg, rng)
        self.gyro_std = white_std(cfg.gyro_noise_density_radps, cfg.rate_hz)
        self.accel_std = white_std(cfg.accel_noise_density_mps2, cfg.rate_hz)
        #: current biases (body axes) and heading error (rad)
        self.gyro_bias_radps = np.array(cfg.gyro_bias_radps, dtype=float)
        self.accel_bias_mps2 = np.array(cfg.accel_bias_mps2, dtype=float)
        self.heading_err_rad = 0.0
        self.g_world = np.array([0.0, 0.0, float(gravity_mps2)])

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        cfg = self.cfg
        d = np.array(d)
        s = math.sqrt(dt)
        self.gyro_bias_radps += cfg.gyro_bias_walk_radps * s * d[3:6]
        self.accel_bias_mps2 += cfg.accel_bias_walk_mps2 * s * d[9:12]
        self.heading_err_rad += cfg.heading_walk_rad * s * float(d[15])
        q = np.asarray(true.q_world_vehicle, dtype=float)
        R = suite._rot(q)
        gr, ar = cfg.gyro_range_radps, cfg.accel_range_mps2
        omega = np.asarray(true.nu_body[3:6], dtype=float) + self.gyro_bias_radps + self.gyro_std * d[0:3]
        f = R.T @ (suite._a_world_mps2 - self.g_world) + self.accel_bias_mps2 + self.accel_std * d[6:9]
        # heading error about world z: exp(psi e_z) q = q exp(psi R^T e_z), R^T e_z = R[2, :]
        q_m = perturb_quat_kernel(q, self.heading_err_rad * R[2, :])
        q_m = perturb_quat_kernel(q_m, cfg.attitude_std_rad * d[12:15])
        q_m = q_m / math.sqrt(float(q_m @ q_m))
        return ImuSample(t_meas_s=t_s, t_avail_s=t_avail, q_world_body=tuple(q_m.tolist()),
                         omega_body_radps=tuple(_clip(x, gr) for x in omega.tolist()),
                         f_specific_body_mps2=tuple(_clip(x, ar) for x in f.tolist()))


class _Camera(_Source):
    name = "camera"
    n_draws = 6  # position 3, attitude 3

    def __init__(self, cfg: CameraConfig, rng: np.random.Generator, panel_x_m: float) -> None:
        super().__init__(cfg, rng)
        yz = np.array(cfg.markers_yz_m, dtype=float).reshape(-1, 2)
        #: marker positions, world, m (rows)
        self.markers_world_m = np.column_stack([np.full(len(yz), float(panel_x_m)), yz])
        self.cos_half_fov = math.cos(math.radians(0.5 * cfg.fov_deg))
        #: probability that an occlusion starts between two frames (Poisson events)
        self.p_occlusion = -math.expm1(-cfg.occlusion_rate_hz * self.period_s)
        self.occluded_until_s = -math.inf

    def marker_visible(self, p_world_m: np.ndarray, R_world_body: np.ndarray) -> bool:
        """A marker inside the cone around the body x axis and inside the range band."""
        rel = self.markers_world_m - p_world_m
        dist = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        along = rel @ R_world_body[:, 0]
        cfg = self.cfg
        ok = (dist >= cfg.range_min_m) & (dist <= cfg.range_max_m) & (along >= self.cos_half_fov * dist)
        return bool(ok.any())

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        cfg = self.cfg
        if u[2] < self.p_occlusion and t_s >= self.occluded_until_s:
            self.occluded_until_s = t_s + cfg.occlusion_s
        p = np.asarray(true.p_world_vehicle_m, dtype=float)
        q = np.asarray(true.q_world_vehicle, dtype=float)
        if t_s < self.occluded_until_s or not self.marker_visible(p, suite._rot(q)):
            return None
        d = np.array(d)
        q_m = perturb_quat_kernel(q, cfg.attitude_std_rad * d[3:6])
        q_m = q_m / math.sqrt(float(q_m @ q_m))
        return CameraFix(t_meas_s=t_s, t_avail_s=t_avail,
                         p_world_vehicle_m=tuple((p + cfg.position_std_m * d[0:3]).tolist()),
                         q_world_vehicle=tuple(q_m.tolist()))


class _Dvl(_Source):
    name = "dvl"
    n_draws = 3

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        k, s = 1.0 + self.cfg.scale_error, self.cfg.noise_std_mps
        v = tuple(k * x + s * e for x, e in zip(np.asarray(true.nu_body, dtype=float)[0:3].tolist(), d))
        return DvlSample(t_meas_s=t_s, t_avail_s=t_avail, v_body_mps=v)


class _Depth(_Source):
    name = "depth"
    n_draws = 2  # noise, bias walk

    def __init__(self, cfg: DepthConfig, rng: np.random.Generator) -> None:
        super().__init__(cfg, rng)
        #: the current bias, m
        self.bias_m = float(cfg.bias_m)

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        cfg = self.cfg
        self.bias_m += cfg.bias_walk_m * math.sqrt(dt) * d[1]
        z = float(true.p_world_vehicle_m[2]) + self.bias_m + cfg.noise_std_m * d[0]
        return DepthSample(t_meas_s=t_s, t_avail_s=t_avail, z_world_m=_q(z, cfg.resolution_m))


class _Usbl(_Source):
    name = "usbl"
    n_draws = 3

    def __init__(self, cfg: UsblConfig, rng: np.random.Generator) -> None:
        super().__init__(cfg, rng)
        self.transceiver_world_m = np.array(cfg.transceiver_world_m, dtype=float)

    def std_m(self, p_world_m: np.ndarray) -> float:
        """Per-axis std of a fix at p: noise_std_m and range_fraction x slant range in quadrature."""
        slant = float(np.linalg.norm(np.asarray(p_world_m, dtype=float) - self.transceiver_world_m))
        return math.hypot(self.cfg.noise_std_m, self.cfg.range_fraction * slant)

    def take(self, t_s, t_avail, dt, true, d, u, suite):
        p = np.asarray(true.p_world_vehicle_m, dtype=float)
        s = self.std_m(p)
        return UsblFix(t_meas_s=t_s, t_avail_s=t_avail,
                       p_world_vehicle_m=tuple([x + s * e for x, e in zip(p.tolist(), d)]))


# --------------------------------------------------------------------------------------------
# The suite
# --------------------------------------------------------------------------------------------


class SensorSuite:
    """The enabled sources, their random streams and the samples still in flight.

    Build it with :func:`suite_from_settings`; call :meth:`sample` at the physics rate.
    ``sources`` lists the enabled source models (their ``cfg`` is the resolved table);
    ``pending`` counts the samples taken but not yet available.
    """

    def __init__(self, sensors: SensorsConfig, *, force_sensor: str = "wrist", n_joints: int = 4,
                 seed: int | np.random.SeedSequence = 1, loadcells: LoadCellLayout = LoadCellLayout(),
                 panel_x_m: float = 0.0, gravity_mps2: float = GRAVITY_MPS2) -> None:
        if sensors.preset == "ideal":
            raise ValueError('preset "ideal" has no sensor suite: use sim.sensors.measure()')
        # numba's rotation kernel, imported here so that loading a scenario never imports numba
        from uvms.core.rotations import quat_to_rot_into

        self._quat_to_rot_into = quat_to_rot_into
        self._R = np.empty((3, 3))
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed), spawn_key=(0x5E45,))
        streams = dict(zip(SOURCES, (np.random.default_rng(c) for c in ss.spawn(len(SOURCES)))))
        tables = sensors.tables()
        built: list[_Source] = []
        for name in SOURCES:
            cfg = tables[name]
            if not cfg.enabled:
                continue
            rng = streams[name]
            if name == "encoders":
                built.append(_Encoders(cfg, rng, n_joints))
            elif name == "force":
                built.append(_Force(cfg, rng, force_sensor, loadcells))
            elif name == "imu":
                built.append(_Imu(cfg, rng, gravity_mps2))
            elif name == "camera":
                built.append(_Camera(cfg, rng, panel_x_m))
            elif name == "dvl":
                built.append(_Dvl(cfg, rng))
            elif name == "depth":
                built.append(_Depth(cfg, rng))
            else:
                built.append(_Usbl(cfg, rng))
        self.sources: tuple[_Source, ...] = tuple(built)
        self._imu = next((src for src in built if src.name == "imu"), None)
        self.settings = sensors
        self._next_due_s = math.inf if not built else -math.inf  # -inf: not started
        self._pending: list[tuple[float, int, AnySample]] = []
        self._seq = 0
        self._prev: tuple[float, TrueSignals] | None = None
        self._a_world_mps2 = np.zeros(3)

    @property
    def pending(self) -> int:
        """Samples taken and not yet available."""
        return len(self._pending)

    def source(self, name: str) -> _Source:
        """The enabled source ``name`` (KeyError if it is off)."""
        for s in self.sources:
            if s.name == name:
                return s
        raise KeyError(f"sensor source {name!r} is not enabled")

    def _rot(self, q: np.ndarray) -> np.ndarray:
        self._quat_to_rot_into(q, self._R)
        return self._R

    def _acceleration(self, t_s: float, true: TrueSignals) -> None:
        """The world acceleration as the backward difference of R(q) v_body (zero at first)."""
        prev = self._prev
        if prev is None or not t_s > prev[0]:
            return
        t0, old = prev
        v_old = self._rot(np.asarray(old.q_world_vehicle, dtype=float)) @ np.asarray(old.nu_body[0:3], dtype=float)
        v_new = self._rot(np.asarray(true.q_world_vehicle, dtype=float)) @ np.asarray(true.nu_body[0:3], dtype=float)
        self._a_world_mps2 = (v_new - v_old) / (t_s - t0)

    def sample(self, t_s: float, true: TrueSignals, a_world_mps2: Any = None) -> list[AnySample]:
        """The samples that become available at ``t_s`` (``t_avail_s <= t_s``), oldest first.

        Measures every source due at ``t_s`` from ``true`` (the plant's true signals at ``t_s``)
        and keeps the samples until their availability time. ``a_world_mps2``: the vehicle's
        world acceleration for the IMU, when the caller knows it (else a finite difference)."""
        t_s = float(t_s)
        if t_s + _EPS_S >= self._next_due_s:
            if self._next_due_s == -math.inf:
                for src in self.sources:
                    src.start(t_s)
            t_due = t_s + _EPS_S
            imu = self._imu
            if imu is not None and t_due >= imu.next_due_s:
                if a_world_mps2 is not None:
                    self._a_world_mps2 = np.asarray(a_world_mps2, dtype=float).reshape(3)
                else:
                    self._acceleration(t_s, true)
            next_due = math.inf
            for src in self.sources:
                if t_due >= src.next_due_s:
                    got = src.fire(t_s, true, self)
                    if got is not None:
                        heapq.heappush(self._pending, (got[0], self._seq, got[1]))
                        self._seq += 1
                if src.next_due_s < next_due:
                    next_due = src.next_due_s
            self._next_due_s = next_due
        self._prev = (t_s, true)
        pending = self._pending
        if not pending or pending[0][0] > t_s + _EPS_S:
            return []
        out = []
        while pending and pending[0][0] <= t_s + _EPS_S:
            out.append(heapq.heappop(pending)[2])
        return out


def suite_from_settings(sensors: SensorsConfig, *, force_sensor: str = "wrist", n_joints: int = 4,
                        seed: int | np.random.SeedSequence = 1,
                        loadcells: LoadCellLayout = LoadCellLayout(), panel_x_m: float = 0.0,
                        gravity_mps2: float = GRAVITY_MPS2) -> SensorSuite | None:
    """The sensor suite of the resolved ``[sensors]`` settings, or None for preset "ideal" (the
    caller keeps using ``sim.sensors.measure()``, unchanged).

    ``force_sensor``: ``robot.force_sensor`` ("wrist" or "loadcells"); ``n_joints``: the arm's;
    ``seed``: the scenario's seed (the suite's streams are spawned from it apart from the plant's
    own); ``loadcells``: the panel's cell layout; ``panel_x_m``: ``contact.panel_x_m`` (where the
    camera's markers are); ``gravity_mps2``: g of the specific force."""
    if sensors.preset == "ideal":
        return None
    return SensorSuite(sensors, force_sensor=force_sensor, n_joints=n_joints, seed=seed, loadcells=loadcells,
                       panel_x_m=panel_x_m, gravity_mps2=gravity_mps2)
