"""The offline loop's compiled body (uvms/loop_kernel.py) against the loop in Python (uvms/loop.py
``_run_python``): the same rows bit for bit, the same events, snapshots and progress reports, in
every case the compiled body takes (issue 12, item 3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uvms.loop import run_closed_loop
from uvms.runner import prepare
from uvms.scenario import load_scenario, with_overrides

CASES = {
    # the wrist sensor, the paper's sine current, table 4's law
    "paper-sim": ("paper-sim", {"duration_s": 1.5}),
    # the tank's load cells and 4-DoF vehicle
    "tank": ("tank", {"duration_s": 1.5}),
    # a current that draws from the random stream after every plant step
    "gauss-markov": ("paper-sim", {"duration_s": 1.0, "current.model": "gauss-markov",
                                   "current.std_mps": [0.02, 0.02, 0.01]}),
    # a control period longer than the log period: three ticks per control sample
    "15 ms period": ("paper-sim", {"duration_s": 1.0, "timing.control_period_s": 0.015,
                                   "noise.relative_std": 0.0}),
    # the breach latched at initialisation (paper mode, hold)
    "latched at init": ("paper-sim", {"duration_s": 0.3, "controller.mode": "paper",
                                      "performance.velocity.rho0": 0.01, "controller.breach_action": "hold"}),
}


def _both(name: str, over: dict, **kw):
    s = with_overrides(load_scenario(name), over)
    runs, reports = [], []
    for compiled in (True, False):
        p = prepare(s)
        law = p.controller if compiled else dataclasses.replace(p.controller, ppc_kernel=False)
        seen: list = []
        runs.append(run_closed_loop(p.plant, law, s, p.rng, progress=lambda *a: seen.append(a[:2]), **kw))
        reports.append(seen)
    return runs, reports


def _assert_same(a, b):
    assert a.n_samples == b.n_samples
    assert set(a.columns) == set(b.columns)
    for c in a.columns:
        assert np.array_equal(a.columns[c], b.columns[c], equal_nan=True), c
    assert a.events == b.events
    for f in ("snapshot_t_s", "snapshot_frames_m", "snapshot_quat", "snapshot_thrust_N"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_loop_gives_the_python_loops_rows_bit_for_bit(case):
    name, over = CASES[case]
    (a, b), (pa, pb) = _both(name, over)
    assert a.meta["compiled"] and not b.meta["compiled"]  # each loop ran the body it was asked for
    _assert_same(a, b)
    assert pa == pb and len(pa) >= 1  # progress at the same ticks, with the same breach counts
    if case == "latched at init":
        assert a.columns["breach"].all() and len(a.events) == 1 and "breach on" in a.events[0]["text"]
    else:
        assert not a.columns["breach"].any()
        assert np.ptp(a.columns["f_N"]) > 0.1  # the tool pressed: a run that did something


def test_stopping_on_a_breach_stops_both_loops_at_the_same_row():
    (a, b), _ = _both("paper-sim", {"duration_s": 2.0, "controller.mode": "paper",
                                    "performance.velocity.rho0": 0.01, "controller.breach_action": "hold"},
                      stop_on_breach=True)
    assert a.meta["compiled"] and not b.meta["compiled"]
    _assert_same(a, b)
    assert a.n_samples == 1  # latched at the first sample


def test_a_run_with_faults_takes_the_python_loop_and_gives_what_it_gave():
    """A scenario with a fault is not the compiled body's: the two laws (marked compiled or not)
    give the same rows, both through the Python loop, the fault's events included."""
    over = {"duration_s": 1.0, "faults": [{"kind": "sensor-bias", "source": "force", "offset": [0.05],
                                           "start_s": 0.3, "duration_s": 0.2}]}
    (a, b), _ = _both("paper-sim", over)
    assert not a.meta["compiled"] and not b.meta["compiled"]
    _assert_same(a, b)
    assert any(e["kind"] == "fault" for e in a.events)
