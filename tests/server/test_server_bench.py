"""bench_console runs end to end and reports its figures (a short run; benchmarks measure, the
tests never assert times)."""

from __future__ import annotations

from uvms.nodes import console_description
from uvms.scenario import load_scenario
from uvms.server.bench import bench_console


def test_bench_console_reports_per_client_delivery_and_deadline_misses_with_and_without():
    r = bench_console(console_description(load_scenario("tank")), "tank", clients=3, seconds=3.0, rounds=1)
    for run in ("without_clients", "with_clients"):
        assert r[run]["samples"] > 1000 and r[run]["deadline_misses"] >= 0
    per = r["with_clients"]["per_client"]
    assert per["frames_hz"]["min"] > 0 and per["samples_hz"]["min"] > 0
    assert "per_client" not in r["without_clients"]
    assert set(r["met"]) == set(r["goals"])
    # one round: one phase of each kind, pooled as they are
    assert [p["clients"] for p in r["phases"]] == [0, 3]
    assert r["without_clients"]["deadline_misses"] == r["phases"][0]["deadline_misses"]
    assert r["with_clients"]["samples"] == r["phases"][1]["samples"]
