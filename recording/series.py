"""The recordings' time series, written once for the offline ``run.rrd`` (uvms/record.py) and the
live recordings (server/recorder.py): one line per entity on the ``sim_time`` timeline.

Entities: ``force/f_N``, ``force/f_meas_N``, ``force/f_filt_N``, ``force/f_d_N``,
``force/envelope_lo`` = f_d + lo_f and ``force/envelope_hi`` = f_d + hi_f (the eq. 11 band),
``force/f_min``, ``force/f_max``; ``errors/<c>/e|lo|hi`` for c in f, y, z, o1, o2, o3;
``velocity/<i>/e|lo|hi`` (lo = -rho_zeta_i, hi = rho_zeta_i, eq. 20); ``effort/tau_<i>`` (zeta
order) and ``thrusters/u_<j>``.

**Which samples** (docs/console.md, Recordings). A recording is for the eye; the verdict is
computed from every sample (``timeseries.parquet``, uvms/verdict.py). So a line keeps the samples
it needs to be drawn faithfully, at the control rate's resolution (core/decimate.py):

- the first level (force and the six errors with their envelopes, eq. 11): the line through the
  kept samples is within :data:`REL_TOL` of the value plus :data:`RANGE_TOL` of its plot's range
  at *every* control sample. A smooth envelope needs a few hundred samples a minute; a breach, a
  contact transient or sensor noise keeps every sample it touches;
- the second level (velocity errors, efforts, thrust): as exact where that takes no more than
  each :data:`SECOND_LEVEL_BUCKET_S` bucket's min and max, else those two (every excursion kept:
  a one-sample spike survives). Its envelope rho_zeta is first-level exact.

Every kept sample is a real sample, at its own time, with its float64 value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import rerun as rr

from uvms.core.channels import CHANNEL_UNITS, CHANNELS, effort_unit, velocity_unit
from uvms.core.decimate import bounded_indices, minmax_indices, tolerance

from .blueprint import RunDims
from .palette import DARK_RED, FILTERED, GREEN, GREY, MEASURED, RED, TAB10, TIMELINE

__all__ = ["RANGE_TOL", "REL_TOL", "SECOND_LEVEL_BUCKET_S", "exact", "extremes", "send_series",
           "style_series", "time_column"]

#: a first-level line is within this fraction of its value ...
REL_TOL = 1e-3
#: ... plus this fraction of its plot's range, at every control sample (:func:`exact`)
RANGE_TOL = 1e-4
#: a second-level line keeps at most each bucket's min and max, a bucket this long (s)
SECOND_LEVEL_BUCKET_S = 0.1


def time_column(t_s) -> rr.TimeColumn:
    """The ``sim_time`` column. Seconds are rounded to integer nanoseconds here: rerun truncates a
    float (1.001 s would become 1_000_999_999 ns), which would misalign equal sample times."""
    ns = np.round(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def exact(y: np.ndarray, scale: float | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """The samples of a first-level line: within :data:`REL_TOL` of the value plus
    :data:`RANGE_TOL` of ``scale`` (its plot's range; default its own) at every sample, the line
    drawn over the sample times ``t``."""
    return bounded_indices(y, tolerance(y, REL_TOL, RANGE_TOL, scale), t)


def extremes(y: np.ndarray, bucket: int, scale: float | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """The samples of a second-level line: :func:`exact`'s when they are no more than two per
    ``bucket`` samples, else each bucket's min and max."""
    cap = 2 * math.ceil(y.shape[0] / max(1, bucket))
    k = exact(y, scale, t)
    return k if k.size <= cap else minmax_indices(y, cap)


def _range(*ys) -> float:
    """The finite range of the lines of one plot."""
    v = np.concatenate([np.asarray(y, float).ravel() for y in ys])
    v = v[np.isfinite(v)]
    return float(np.ptp(v)) if v.size else 0.0


def _style(rec: rr.RecordingStream, entity: str, name: str, color, width: float = 1.5) -> None:
    rec.log(entity, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def style_series(rec: rr.RecordingStream, dims: RunDims, force_lines=("f_meas_N", "f_filt_N"),
                 limits: bool = True) -> None:
    """Every line's name, colour and width (static, once per recording); ``force_lines``: which
    of the measured and the filtered force the recording has; ``limits``: f_min and f_max."""
    _style(rec, "force/f_N", "f (true)", RED, 2.0)
    if "f_meas_N" in force_lines:
        _style(rec, "force/f_meas_N", "f measured", MEASURED, 1.0)
    if "f_filt_N" in force_lines:
        _style(rec, "force/f_filt_N", "f filtered (controller)", FILTERED, 1.0)
    _style(rec, "force/f_d_N", "f_d (desired)", GREEN, 2.0)
    _style(rec, "force/envelope_lo", "f_d + lo_f (eq. 11)", GREY)
    _style(rec, "force/envelope_hi", "f_d + hi_f (eq. 11)", GREY)
    if limits:
        _style(rec, "force/f_min", "f_min", DARK_RED, 2.0)
        _style(rec, "force/f_max", "f_max", DARK_RED, 2.0)
    for c in CHANNELS:
        _style(rec, f"errors/{c}/e", f"e_{c} ({CHANNEL_UNITS[c]})", RED)
        _style(rec, f"errors/{c}/lo", f"lo_{c} = -M_lower rho_{c}", GREY)
        _style(rec, f"errors/{c}/hi", f"hi_{c} = M_upper rho_{c}", GREY)
    for i, dof in enumerate(dims.dofs, start=1):
        _style(rec, f"velocity/{i}/e", f"e_zeta_{i} {dof} ({velocity_unit(dof)})", RED)
        _style(rec, f"velocity/{i}/lo", f"-rho_zeta_{i}", GREY)
        _style(rec, f"velocity/{i}/hi", f"rho_zeta_{i}", GREY)
        _style(rec, f"effort/tau_{i}", f"tau_{i} {dof} ({effort_unit(dof)})", TAB10[(i - 1) % 10])
    for j in range(1, dims.n_thrusters + 1):
        _style(rec, f"thrusters/u_{j}", f"u_{j} (N)", TAB10[(j - 1) % 10])


def send_series(rec: rr.RecordingStream, t_s: np.ndarray, C: Mapping[str, np.ndarray], dims: RunDims,
                force_limits_N: tuple[float, float] | None = None) -> int:
    """Send the lines of the samples at ``t_s`` (a run, or the live recorder's last second):
    ``C`` holds the run's columns (uvms/rundata.py names: ``f_N``, ``f_d_N``, ``e_<c>``, ``lo_<c>``,
    ``hi_<c>``, ``e_zeta_<i>``, ``rho_zeta_<i>``, ``tau_<i>`` in zeta order, ``u_thr_<j>_N``; the
    lines of ``f_meas_N`` and ``f_filt_N`` when present). ``force_limits_N``: f_min and f_max as
    constant lines over these samples (skipped when not finite). Returns the rows sent."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size == 0:
        return 0
    col = lambda k: np.asarray(C[k], dtype=np.float64)  # noqa: E731
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    bucket = max(1, round(SECOND_LEVEL_BUCKET_S / dt)) if dt > 0 else 1
    rows = 0

    def line(entity: str, y: np.ndarray, keep: np.ndarray | None = None) -> None:
        nonlocal rows
        if keep is not None:
            ts, y = t[keep], y[keep]
        else:
            ts = t
        rec.send_columns(entity, indexes=[time_column(ts)], columns=rr.Scalars.columns(scalars=y))
        rows += y.shape[0]

    fd = col("f_d_N")
    force = {"f_N": col("f_N"), "f_d_N": fd, "envelope_lo": fd + col("lo_f"), "envelope_hi": fd + col("hi_f")}
    for k in ("f_meas_N", "f_filt_N"):
        if k in C:
            force[k] = col(k)
    R = _range(*force.values())
    for name, y in force.items():
        line(f"force/{name}", y, exact(y, R, t))
    if force_limits_N is not None:
        ends = [0, t.size - 1] if t.size > 1 else [0]
        for name, v in zip(("f_min", "f_max"), force_limits_N):
            if v is not None and np.isfinite(v):
                line(f"force/{name}", np.full(t.size, float(v)), np.array(ends))

    for c in CHANNELS:
        e, lo, hi = col(f"e_{c}"), col(f"lo_{c}"), col(f"hi_{c}")
        R = _range(e, lo, hi)
        line(f"errors/{c}/e", e, exact(e, R, t))
        line(f"errors/{c}/lo", lo, exact(lo, R, t))
        line(f"errors/{c}/hi", hi, exact(hi, R, t))

    for i in range(1, len(dims.dofs) + 1):
        e, rho = col(f"e_zeta_{i}"), col(f"rho_zeta_{i}")
        R = _range(e, rho, -rho)
        line(f"velocity/{i}/e", e, extremes(e, bucket, R, t))
        k = exact(rho, R, t)
        line(f"velocity/{i}/lo", -rho, k)
        line(f"velocity/{i}/hi", rho, k)
        tau = col(f"tau_{i}")
        line(f"effort/tau_{i}", tau, extremes(tau, bucket, t=t))

    for j in range(1, dims.n_thrusters + 1):
        u = col(f"u_thr_{j}_N")
        line(f"thrusters/u_{j}", u, extremes(u, bucket, t=t))
    return rows
