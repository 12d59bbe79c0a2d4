"""``uvms export mcap RUN`` (uvms/export.py): a run directory as MCAP for Foxglove and ROS users,
read back with the mcap library's own reader: every row of the time series as a message with the
same numbers, the vehicle's pose on /tf, the events as foxglove.Log, schemas in the file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from uvms.cli import main
from uvms.report import read_timeseries


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    # a breach on purpose (a 0.1 s control period: table 4's gains cannot hold it), so that the run has events
    code = main(["run", "--scenario", "tank", "--duration", "1.5", "--no-recording", "--out", str(out),
                 "--set", "timing.control_period_s=0.1", "--set", 'controller.mode="paper"'])
    assert code in (0, 1)
    return out


def read_back(path):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name) for c in summary.channels.values()}
        msgs: dict[str, list] = {}
        for _schema, channel, message in r.iter_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return schemas, channels, msgs


def test_every_row_goes_to_mcap_with_the_same_numbers_and_the_pose_and_events(run_dir, capsys):
    assert main(["export", "mcap", str(run_dir)]) == 0
    said = capsys.readouterr().out
    path = run_dir / "run.mcap"
    assert path.is_file() and str(path) in said and "Foxglove" in said
    schemas, channels, msgs = read_back(path)
    assert channels == {"/uvms/sample": ("json", "uvms.Sample"), "/tf": ("json", "foxglove.FrameTransform"),
                        "/uvms/events": ("json", "foxglove.Log")}
    cols = read_timeseries(run_dir)
    assert set(schemas["uvms.Sample"]["properties"]) == set(cols)
    rows = msgs["/uvms/sample"]
    assert len(rows) == len(cols["t_s"])  # every logged row
    for k in (0, len(rows) // 2, len(rows) - 1):
        t_ns, row = rows[k]
        assert t_ns == round(cols["t_s"][k] * 1e9)
        for c, v in cols.items():  # JSON keeps a float64 exactly (shortest repr)
            assert row[c] == float(v[k]) or (row[c] is None and not math.isfinite(v[k])), c
    # the pose at most every 20 ms, the quaternion a unit one matching the yaw
    tf = msgs["/tf"]
    dt = np.diff([t for t, _ in tf]) / 1e9
    assert len(tf) >= 1.5 / 0.02 * 0.9 and np.all(dt >= 0.02 - 1e-6)
    t0, m0 = tf[0]
    assert (m0["parent_frame_id"], m0["child_frame_id"]) == ("world", "vehicle")
    assert m0["translation"]["y"] == float(cols["y_v_m"][0])
    q = m0["rotation"]
    assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0, rel_tol=1e-12)
    yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
    assert math.isclose(yaw, float(cols["yaw_rad"][0]), abs_tol=1e-9)
    # the events: the breach an error-level log, at its time
    summary = json.loads((run_dir / "summary.json").read_text())
    events = msgs["/uvms/events"]
    assert len(events) == len(summary["events"]) > 0
    breach = [m for _, m in events if m["name"] == "breach"]
    assert breach and all(m["level"] == 4 for m in breach)
    assert summary["first_breach"] is not None


def test_a_directory_that_is_no_run_is_refused_naming_it(tmp_path, capsys):
    assert main(["export", "mcap", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "timeseries.parquet" in err and "uvms run --out" in err
    assert main(["export", "mcap", str(tmp_path / "nope")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.mcap*"))  # nothing half-written left behind
