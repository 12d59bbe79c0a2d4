"""A run's files (README.md, Set up and run): timeseries.parquet (timeseries.csv on request),
summary.json, scenario.toml, run.rrd.

``summarise`` turns a :class:`RunData` into the summary dict; ``write_run`` writes everything
into a directory. Writers only read the run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from uvms.rundata import CHANNELS, RunData
from uvms.verdict import judge


def summarise(run: RunData, completed: bool = True) -> dict:
    """The summary of a run: did it hold its envelopes, and the figures people ask first."""
    C = run.columns
    f = C["f_N"]
    fmin = run.envelope["force_min_N"]
    v = judge(C, run.events, fmin, run.envelope["force_max_N"], completed)
    n_zeta = run.meta["n_zeta"]
    wall = float(run.meta.get("wall_time_s", 0.0))
    sim = float(run.meta.get("sim_time_s", 0.0))
    return {
        "ok": v["ok"],
        "scenario": run.meta["scenario"],
        "mode": run.meta["mode"],
        "completed": bool(completed),
        "force_range_N": [float(np.min(f)), float(np.max(f))],
        "force_min_N": fmin,
        "force_max_N": run.envelope["force_max_N"],
        "force_inside_bounds": v["force_inside_bounds"],
        "first_breach": v["first_breach"],
        "envelope_violations": v["envelope_violations"],
        "contact_lost": v["contact_lost"],
        "rms_error": {c: float(np.sqrt(np.mean(C[f"e_{c}"] ** 2))) for c in CHANNELS},
        "max_abs_tau": [float(np.max(np.abs(C[f"tau_{i + 1}"]))) for i in range(n_zeta)],
        "n_samples": run.n_samples,
        "sim_time_s": sim,
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(sim / wall, 2) if wall > 0 else math.inf,
        "events": run.events,
    }


def write_csv(run: RunData, path: Path) -> None:
    names = list(run.columns)
    data = np.column_stack([run.columns[c] for c in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")


def write_parquet(run: RunData, path: Path) -> None:
    """The time series as Parquet (pyarrow, zstd): one float64 column per name of
    ``rundata.column_names``, in order, the same numbers as the CSV's to the last bit (the CSV
    rounds to 9 significant digits)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({c: np.asarray(run.columns[c], dtype=float) for c in run.columns})
    # byte-stream-split floats compress about 1.5x better than plain ones under zstd (measured
    # on paper-sim: 5.4 against 8.2 MB for 10 s), and stay exact
    pq.write_table(table, path, compression="zstd", use_dictionary=False, use_byte_stream_split=True)


def write_run(run: RunData, scenario_toml: str, out_dir: Path, completed: bool = True,
              recording: bool = True, csv: bool = False) -> dict:
    """Write every output of a run into ``out_dir`` (``csv``: timeseries.csv too); returns the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_parquet(run, out_dir / "timeseries.parquet")
    if csv:
        write_csv(run, out_dir / "timeseries.csv")
    summary = summarise(run, completed)
    (out_dir / "scenario.toml").write_text(scenario_toml)
    if recording:
        from uvms.record import write_recording

        write_recording(run, out_dir / "run.rrd")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
