"""Issue 15, item 3 (the bus half): every bus subscriber of every process takes random and mutated
messages (valid types with hostile values too: NaN, inf, huge arrays, wrong lengths, old
versions) with zero crashes and zero non-finite efforts (benchmarks/fuzz.py). The suite runs a
few hundred payloads per subscriber; ``python -m uvms.benchmarks.fuzz`` runs 10,000 (docs/bus.md, Fuzzing)."""

from __future__ import annotations

import pytest

from uvms.benchmarks.fuzz import KINDS, Hostile, _templates, fuzz_in_process, fuzz_keys, fuzz_over_bus
from uvms.bus.codec import BadMessage, decode
from uvms.bus.keys import TOPIC_TYPES
from uvms.scenario import load_scenario

N_IN_PROCESS = 400
N_OVER_BUS = 300


def test_the_generator_makes_every_kind_and_valid_hostile_messages_reach_the_handlers():
    gen = Hostile(_templates(load_scenario("tank"), "uvms"), seed=3)
    seen = {k: [0, 0] for k in KINDS}
    for topic, t in TOPIC_TYPES.items():
        for kind, data in gen.payloads(topic, 200):
            try:
                decode(data, t)
                seen[kind][1] += 1
            except BadMessage:
                pass
            seen[kind][0] += 1
    assert all(n > 0 for n, _ in seen.values()), seen
    assert seen["random"][1] == 0  # random bytes never pass as a message
    assert seen["extreme"][1] > 0.5 * seen["extreme"][0]  # hostile but legal: mostly decoded, handed on
    assert seen["hostile"][1] < 0.5 * seen["hostile"][0]  # NaN, inf, wrong lengths: refused


def test_key_expressions_parse_or_raise_badkey_only():
    r = fuzz_keys(5000, seed=1)
    assert r["other_exceptions"] == 0 and r["refused"] > 0


def test_every_subscriber_of_every_process_in_process():
    r = fuzz_in_process(N_IN_PROCESS, seed=7)
    # plant: command, ops, active_reference, faults; controller: state, ops, pilot, reference, params;
    # console: telemetry, truth, state, command, events; rig: command and its 6 raw inputs;
    # uvms up's supervisor: telemetry, truth, events and the process_faults queryable
    assert r["subscribers"] == 4 + 5 + 5 + 7 + 4
    for p in ("plant", "controller", "console", "rig", "supervisor"):
        for s in r[p]["subscribers"]:
            assert s["messages"] == N_IN_PROCESS, s
            assert s["handler_errors"] == 0, s
            assert s["rejected"] > 0, s  # the garbage was refused, not handled
            if not s["topic"].startswith("/"):
                assert s["handled"] > 0, s  # and the hostile-but-legal reached the handler
    assert r["crashes"] == 0
    plant, ctrl = r["plant"], r["controller"]
    assert plant["nonfinite_states"] == 0 and plant["thrust_over_limit"] == 0
    assert plant["steps"] == 4 * N_IN_PROCESS  # the plant stepped after every payload
    assert plant["faults_accepted"] > 0  # hostile-but-legal faults were injected, and the loop ran on
    assert r["supervisor"]["restarts_accepted"] > 0  # and legal controller restarts asked for
    assert ctrl["step_failures"] == 0
    e = ctrl["efforts"]
    assert e["efforts"] == ctrl["commands_published"] >= 5 * N_IN_PROCESS  # one plausible State after each
    assert e["nonfinite"] == 0 and e["over_limit"] == 0
    assert r["nonfinite_efforts"] == 0
    assert r["console"]["sink_errors"] == 0 and r["console"]["nonfinite_samples"] == 0
    assert r["rig"]["rig_payloads"]["nonfinite"] == 0


def test_the_real_processes_over_zenoh_survive_hostile_messages_on_every_key(tmp_path):
    r = fuzz_over_bus(N_OVER_BUS, seed=11, queries=30, tmp_dir=str(tmp_path))
    assert r["started"], r
    assert r["alive"] == {"controller": True, "plant": True, "console": True}, r
    assert set(r["alive_roles"]) >= {"plant", "controller", "server"}
    assert not any(r["tracebacks"].values()), r["stderr_tail"]
    assert r["plant_steps_after"], "the plant stopped stepping"
    # each process counted the garbage of each of its keys (reported at the 1st, 10th, 100th, ...)
    for source, topics in (("controller", ("state", "ops", "pilot", "reference")),
                           ("plant", ("command", "ops", "active_reference"))):
        for t in topics:
            assert r["predicted_bad"][t] >= 100
            assert r["bad_reported"].get(source, {}).get(t, 0) >= 100, (source, t, r["bad_reported"])
    assert r["params_queries"]["replies"] == r["params_queries"]["sent"]  # each answered or refused
    e = r["efforts_phase1"]
    assert e["efforts"] > 0 and e["nonfinite"] == 0 and e["over_limit"] == 0
