"""``uvms export mcap RUN``: a run directory (``uvms run --out RUN``) as one MCAP file for
Foxglove and ROS users (issue 14 item 8; docs/console.md "Recordings").

MCAP with JSON messages and JSON-schema channels (chunks compressed with zstd), which Foxglove
opens as it is; the schemas are the file's own, so no ROS installation is needed to read it.
Timestamps are the run's simulated time (``log_time`` = ``t_s`` in ns from 0).

| topic | schema | what | rate |
|---|---|---|---|
| ``/uvms/sample`` | ``uvms.Sample`` | every column of ``timeseries.parquet`` (README.md, units in the names) | every logged row |
| ``/tf`` | ``foxglove.FrameTransform`` | ``world`` -> ``vehicle``: the vehicle's position and attitude (roll, pitch, yaw) | every logged row, at most every 20 ms |
| ``/uvms/events`` | ``foxglove.Log`` | the run's events (breaches, mode changes, faults), a breach as an error | each event |

The export only reads the run directory; ``uvms/report.py`` ``load_run_dir`` reads it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["export_mcap", "TOPICS"]

#: the topics written, in order
TOPICS = ("/uvms/sample", "/tf", "/uvms/events")

#: /tf at most this often (the 3D panel needs no more; the samples keep the full rate), s
TF_PERIOD_S = 0.02

_FRAME_TRANSFORM = {  # Foxglove's well-known schema (foxglove.FrameTransform, JSON)
    "title": "foxglove.FrameTransform", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
        "rotation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}},
    },
}
_LOG = {  # foxglove.Log: level 1 debug, 2 info, 3 warning, 4 error, 5 fatal
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "level": {"type": "integer"}, "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer"},
    },
}


def _ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def _stamp(t_s: float) -> dict:
    ns = _ns(t_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quat_xyzw(roll: float, pitch: float, yaw: float) -> dict:
    """The ZYX (yaw, pitch, roll) attitude as a unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def export_mcap(run_dir: Path, out: Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write ``run_dir`` as MCAP (default ``run_dir/run.mcap``); returns (path, messages per topic).
    Raises FileNotFoundError naming what is missing."""
    from mcap.writer import Writer

    from uvms.report import load_run_dir

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such directory")
    if not (run_dir / "timeseries.parquet").is_file() and not (run_dir / "timeseries.csv").is_file():
        raise FileNotFoundError(f"{run_dir}: no timeseries.parquet or timeseries.csv (a directory written by "
                                "`uvms run --out DIR`)")
    run = load_run_dir(run_dir)
    cols = {c: np.asarray(v) for c, v in run.columns.items() if np.asarray(v).dtype.kind in "fiub"}
    names = list(cols)
    t = cols["t_s"]
    out = Path(out) if out is not None else run_dir / "run.mcap"
    counts = dict.fromkeys(TOPICS, 0)
    sample_schema = {"title": "uvms.Sample", "type": "object",
                     "description": "One logged row of a uvms run (README.md, Set up and run): units in the names",
                     "properties": {c: {"type": "number"} for c in names}}
    tmp = out.with_name(out.name + ".part")
    with open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="uvms export mcap")
        ch = {}
        for topic, schema in (("/uvms/sample", sample_schema), ("/tf", _FRAME_TRANSFORM), ("/uvms/events", _LOG)):
            sid = w.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        data = np.column_stack([cols[c].astype(float) for c in names])
        have_pose = all(c in cols for c in ("x_v_m", "y_v_m", "z_v_m", "roll_rad", "pitch_rad", "yaw_rad"))
        next_tf = -math.inf
        for k in range(len(t)):
            ns = _ns(t[k])
            row = dict(zip(names, (None if not math.isfinite(v) else v for v in data[k].tolist())))
            w.add_message(ch["/uvms/sample"], log_time=ns, publish_time=ns, sequence=k,
                          data=json.dumps(row, separators=(",", ":")).encode())
            counts["/uvms/sample"] += 1
            if have_pose and t[k] >= next_tf:
                next_tf = t[k] + TF_PERIOD_S - 1e-9
                tf = {"timestamp": _stamp(t[k]), "parent_frame_id": "world", "child_frame_id": "vehicle",
                      "translation": {"x": row["x_v_m"], "y": row["y_v_m"], "z": row["z_v_m"]},
                      "rotation": _quat_xyzw(row["roll_rad"], row["pitch_rad"], row["yaw_rad"])}
                w.add_message(ch["/tf"], log_time=ns, publish_time=ns, data=json.dumps(tf).encode())
                counts["/tf"] += 1
        for e in sorted(run.events, key=lambda e: float(e.get("t_s", 0.0))):
            te = float(e.get("t_s", 0.0))
            kind = str(e.get("kind", ""))
            level = 4 if kind == "breach" else 3 if kind in ("fault", "watchdog", "alarm") else 2
            log = {"timestamp": _stamp(te), "level": level, "message": str(e.get("text", "")), "name": kind,
                   "file": "", "line": 0}
            w.add_message(ch["/uvms/events"], log_time=_ns(te), publish_time=_ns(te), data=json.dumps(log).encode())
            counts["/uvms/events"] += 1
        w.finish()
    tmp.replace(out)
    return out, counts
