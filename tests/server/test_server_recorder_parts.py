"""The live recorder writes a long run in parts (server/recorder.py): each part a closed .rrd of
``part_s`` of plant time, all with one Rerun recording id, together the whole run sample for
sample. (Why: the Rerun SDK's recording stream holds memory for what it sent until it is closed;
docs/faults.md "Soak" has the figures. Memory is measured by ``uvms soak``, not here.)"""

from __future__ import annotations

import json
import math
import types

import numpy as np

from uvms.bus.messages import ForceReference, LinePath, Reference
from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.description import load_description
from uvms.server.recorder import LiveRecorder, list_recordings


class _Console:
    """What the recorder reads of the console: the description, the reference, the listeners."""

    def __init__(self):
        self.desc = load_description(console_description(load_scenario("tank")))
        self.reference = Reference(robot="uvms", t_s=0.0, path=LinePath(start_m=(0.0, 0.0), end_m=(0.1, 0.0),
                                                                         period_s=10.0),
                                   force=ForceReference(value_N=3.0))
        self.state = self.truth = None  # no 3D snapshot: the series alone
        self.sinks, self.listeners = [], []

    def add_sample_sink(self, f):
        self.sinks.append(f)

    def add_listener(self, f):
        self.listeners.append(f)

    def sim_time(self):
        return 0.0


def _sample(d, t):
    nz = len(d.dofs)
    # a force that jumps at every sample (as noise does): the recording keeps each one
    jump = math.sin(round(t * 1e3) * 12.9898) * 43758.5453 % 1.0
    return types.SimpleNamespace(t_s=t, f_N=3.0 + jump, f_meas_N=3.0, f_filt_N=3.0, f_d_N=3.0, e=(0.01,) * 6,
                                 lo=(-1.0,) * 6, hi=(1.0,) * 6, e_zeta=(0.0,) * nz, rho_zeta=(1.0,) * nz,
                                 tau=(0.1,) * (6 + d.n_joints), u_thrust_N=(0.2,) * d.n_thrusters)


def test_a_long_run_is_written_in_closed_parts_of_one_recording(tmp_path):
    import rerun as rr

    console = _Console()
    rec = LiveRecorder(console, tmp_path, flush_s=1e9, part_s=2.0)  # flushed by the test alone
    try:
        k = 0
        for _ in range(10):  # 5 s of plant time at 1 kHz, flushed every 0.5 s
            for _ in range(500):
                console.sinks[0](_sample(console.desc, k * 1e-3))
                k += 1
            rec.flush()
    finally:
        rec.close()
    items = sorted(list_recordings(tmp_path), key=lambda r: r["part"])
    base = items[0]["name"][:-len(".rrd")]
    assert [r["name"] for r in items] == [f"{base}.rrd", f"{base}-part2.rrd", f"{base}-part3.rrd"]
    assert {r["run"] for r in items} == {base} and not any(r["active"] for r in items)
    sides = [json.loads((tmp_path / r["name"]).with_suffix(".json").read_text()) for r in items]
    assert len({s["recording_id"] for s in sides}) == 1
    assert all("part*.rrd" in s["open_with"] for s in sides)
    assert sum(s["samples"] for s in sides) == 5000
    # together the parts hold every sample once, on one recording id, each part a readable file
    # each closed part was compacted (recording/optimize.py): its flushes' chunks of a line merged
    t_all = []
    for r in items:
        reader = rr.chunk.RrdReader(tmp_path / r["name"])
        assert [x.recording_id for x in reader.recordings()] == [sides[0]["recording_id"]]
        chunks = 0
        for ch in reader.stream():
            batch = ch.to_record_batch()
            if ch.entity_path == "/force/f_N" and "sim_time" in batch.schema.names:  # (not the static style)
                t_all += batch.column("sim_time").to_pylist()
                chunks += 1
        assert chunks <= 1, (r["name"], chunks)  # not one per flush (0.5 s)
    t_ns = np.sort(np.array([np.timedelta64(t, "ns").astype(np.int64) if not isinstance(t, int) else t
                             for t in t_all], dtype=np.int64))
    assert len(t_ns) == 5000 and np.all(np.diff(t_ns) > 0)
    np.testing.assert_allclose(t_ns[[0, -1]] * 1e-9, [0.0, 4.999], atol=1e-9)


def _lost(console, text="plant lost", t=0.0):
    for f in console.listeners:
        f("event", {"t_s": t, "kind": "liveliness", "severity": "alarm" if "lost" in text else "info",
                    "source": "server", "text": text})


def test_a_plant_lost_and_back_within_the_grace_stays_one_run_with_its_events(tmp_path):
    """On a loaded machine the plant's liveliness flaps (the soak's recording split every few
    seconds): a loss the samples outlive is an event in the same run, not a new recording."""
    import rerun as rr

    console = _Console()
    rec = LiveRecorder(console, tmp_path, flush_s=1e9, lost_grace_s=3600.0)  # flushed by the test alone
    try:
        feed = lambda k0: [console.sinks[0](_sample(console.desc, k * 1e-3)) for k in range(k0, k0 + 1000)]  # noqa: E731
        feed(0)
        rec.flush()
        _lost(console, t=0.999)
        rec.flush()  # no sample since: within the grace the run goes on
        assert rec.run is not None and rec.runs == 1
        feed(1000)  # the plant is back, its time going on
        _lost(console, "plant appeared", t=1.0)
        rec.flush()
        assert rec.run is not None and rec.runs == 1
        rec.lost_grace_s = 0.0  # lost again, and no sample comes within the grace: the run ends
        _lost(console, t=1.999)
        rec.flush()
        assert rec.run is None
    finally:
        rec.close()
    items = list_recordings(tmp_path)
    assert len(items) == 1 and not items[0]["active"] and items[0]["samples"] == 2000, items
    texts = []
    for ch in rr.chunk.RrdReader(tmp_path / items[0]["name"]).stream():
        if ch.entity_path == "/events":
            texts += [x[0] for x in ch.to_record_batch().column("TextLog:text").to_pylist()]
    assert sum("plant lost" in t for t in texts) == 2 and sum("plant appeared" in t for t in texts) == 1, texts
