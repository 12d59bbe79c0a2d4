"""``uvms campaign`` (issue 12 items 1-2): strict loading (one test per rule), the draws, the
Wilson interval, the orchestration (resume, exit status) and, on a real Dask LocalCluster of two
worker processes on loopback: rows equal to the same runs done one by one, a worker killed
mid-run retried, a killed campaign resumed without losing a row, a replay bit for bit.

The cluster tests share one short campaign (paper-sim, 0.2 s runs) and its one-by-one rows.
"""

from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from uvms.campaign import (
    FIGURE_COLUMNS,
    ResultsFile,
    error_row,
    load_campaign,
    loads_campaign,
    replay,
    run_campaign,
    run_row,
    summarise_rows,
    wilson_interval,
)
from uvms.scenario import ScenarioError, loads_scenario

BASE = 'base = "paper-sim"\n'


def _errors(text: str) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        loads_campaign(text, source="c.toml")
    return info.value.errors


# --------------------------------------------------------------------------------------------
# strict loading: one test per rule
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, expected", [
    # the file
    ('base = "paper-sim\n', "TOML syntax error"),
    (BASE + "runz = 3\n", "runz: unknown key; allowed: name, description, base, runs, seed, set, vary"),
    ("runs = 3\n", "base: missing required key"),
    (BASE + "runs = 0\n", "runs: must be an integer between 1 and 1000000, got 0"),
    (BASE + "runs = 2.5\n", "runs: expected an integer"),
    (BASE + "seed = -1\n", "seed: must be an integer >= 0, got -1"),
    ('base = "paper-simm"\n', "base: unknown scenario 'paper-simm'"),
    ('base = "nowhere/x.toml"\n', "base (nowhere/x.toml): no such file"),
    # [set]: validated by the scenario loader, named
    (BASE + '[set]\n"contact.stiffnes" = 1.0\n', "[set] contact.stiffnes: unknown key; allowed: stiffness"),
    (BASE + '[set]\n"contact.stiffness" = -1.0\n', "[set] contact.stiffness: must be > 0, got -1.0"),
    (BASE + '[set]\nname = "x"\n', "[set] name: not set by a campaign"),
    # [vary]: the key
    (BASE + '[vary]\n"contact.stiffnes" = { uniform = [1.0, 2.0] }\n',
     "[vary] contact.stiffnes: no such key in the base scenario paper-sim (with [set]); contact has stiffness"),
    (BASE + '[vary]\n"sensors.force.bias_N" = { uniform = [0.0, 0.1] }\n',
     '[vary] sensors.force.bias_N: no such key in the base scenario paper-sim (with [set]); sensors has preset '
     '(per-sensor keys need [set] "sensors.preset" = "tank-2017" or "field")'),
    (BASE + '[vary]\ncontact = { uniform = [1.0, 2.0] }\n', "[vary] contact: is a table in the base scenario"),
    (BASE + '[vary]\nname = { choice = ["a", "b"] }\n', "[vary] name: not varied by a campaign"),
    (BASE + '[set]\n"contact.stiffness" = 300.0\n[vary]\n"contact.stiffness" = { uniform = [100.0, 200.0] }\n',
     "[vary] contact.stiffness: also in [set]"),
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [100.0, 200.0] }\ncontact.stiffness = { uniform = [1.0, 2.0] }\n',
     "[vary] contact.stiffness: given twice"),
    # [vary]: the distribution
    (BASE + '[vary]\n"contact.stiffness" = 300.0\n', "[vary] contact.stiffness: expected a table with one of uniform"),
    (BASE + '[vary]\n"contact.stiffness" = { loguniform = [90.0, 900.0] }\n',
     "[vary] contact.stiffness.loguniform: unknown key; allowed: uniform, log_uniform, normal, choice, range, grid"),
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [90.0, 900.0], normal = [300.0, 10.0] }\n',
     "[vary] contact.stiffness: give exactly one of"),
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [900.0, 90.0] }\n',
     "[vary] contact.stiffness.uniform: [low, high] needs low < high"),
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [90.0, 900.0, 1.0] }\n',
     "[vary] contact.stiffness.uniform: expected an array of 2 finite numbers"),
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [90.0, inf] }\n',
     "[vary] contact.stiffness.uniform: expected an array of 2 finite numbers"),
    (BASE + '[vary]\n"contact.stiffness" = { log_uniform = [0.0, 900.0] }\n',
     "[vary] contact.stiffness.log_uniform: [low, high] needs 0 < low < high"),
    (BASE + '[vary]\n"contact.stiffness" = { normal = [300.0, 0.0] }\n',
     "[vary] contact.stiffness.normal: [mean, std] needs std > 0"),
    (BASE + '[vary]\nseed = { range = [1.0, 10.0] }\n', "[vary] seed.range: expected an array of 2 integers"),
    (BASE + '[vary]\nseed = { range = [10, 10] }\n', "[vary] seed.range: [low, high] needs low < high"),
    (BASE + '[vary]\n"current.model" = { choice = ["none", 1.0] }\n',
     "[vary] current.model.choice: expected an array of numbers, strings or booleans, all of one kind"),
    (BASE + '[vary]\n"current.model" = { choice = ["none"] }\n',
     "[vary] current.model.choice: expected at least 2 values (one value belongs in [set])"),
    (BASE + '[vary]\n"timing.control_period_s" = { grid = [0.001, 0.001] }\n',
     "[vary] timing.control_period_s.grid: each value once"),
    # [vary]: every value a distribution can give must be a value of its key (the loader's rule)
    (BASE + '[vary]\n"contact.stiffness" = { uniform = [-100.0, 900.0] }\n',
     "[vary] contact.stiffness: the lower end of uniform, -100.0, is refused: contact.stiffness: must be > 0"),
    (BASE + '[vary]\n"contact.friction" = { uniform = [0.0, 5.0] }\n',
     "[vary] contact.friction: the upper end of uniform, 5.0, is refused: contact.friction: must be between 0 and 2"),
    (BASE + '[vary]\n"current.model" = { choice = ["none", "tornado"] }\n',
     "[vary] current.model: the choice value, 'tornado', is refused: current.model: must be one of"),
    (BASE + '[vary]\nseed = { uniform = [1.0, 10.0] }\n',
     "[vary] seed: the lower end of uniform, 1.0, is refused: seed: expected an integer"),
    (BASE + '[vary]\n"noise.relative_std" = { normal = [0.9, 0.01] }\n',
     "[vary] noise.relative_std: the mean of normal, 0.9, is refused"),
])
def test_strict_loading_names_the_key_and_the_rule(text, expected):
    errors = _errors(text)
    assert any(expected in e for e in errors), errors


def test_every_problem_is_reported_at_once():
    errors = _errors(BASE + '[vary]\n"contact.stiffnes" = { uniform = [1.0, 2.0] }\n'
                     '"contact.friction" = { uniform = [0.5, 0.1] }\n')
    assert len(errors) == 2 and "contact.stiffnes" in errors[0] and "contact.friction" in errors[1], errors


def test_a_bad_campaign_file_exits_2_naming_the_key(tmp_path, capsys):
    from uvms.cli import main

    f = tmp_path / "bad.toml"
    f.write_text(BASE + '[vary]\n"contact.stiffness" = { loguniform = [90.0, 900.0] }\n')
    assert main(["campaign", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "contact.stiffness.loguniform: unknown key" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing written but the error


def test_nested_tables_are_dotted_keys_and_a_base_file_is_relative_to_the_campaign(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text('name = "mine"\nduration_s = 1.0\n[contact]\nstiffness = 250.0\n')
    f = tmp_path / "sub" / "c.toml"
    f.write_text('base = "base.toml"\nruns = 2\n[set.contact]\nfriction = 0.2\n'
                 '[vary.contact]\nstiffness = { uniform = [100.0, 200.0] }\n')
    c = load_campaign(f)
    assert c.name == "c" and c.keys == ["contact.stiffness"] and c.sets == {"contact.friction": 0.2}
    assert c.base.name == "mine" and c.base.contact.friction == 0.2


# --------------------------------------------------------------------------------------------
# draws
# --------------------------------------------------------------------------------------------

DRAWS = BASE + """runs = 50
seed = 7
[vary]
"contact.stiffness" = { log_uniform = [90.0, 900.0] }
"current.amplitude_mps" = { uniform = [0.0, 0.3] }
"noise.relative_std" = { normal = [0.05, 0.01] }
"current.model" = { choice = ["none", "sine"] }
"seed" = { range = [1, 5] }
"timing.control_period_s" = { grid = [0.001, 0.002] }
"""


def test_draws_are_reproducible_in_range_and_a_grid_multiplies_the_runs():
    c = loads_campaign(DRAWS)
    assert c.planned == 100 and c.n_cells == 2
    a, b = list(c.values()), list(loads_campaign(DRAWS).values())
    assert a == b and [run for run, _ in a] == list(range(100))
    for run, v in a:
        assert 90.0 <= v["contact.stiffness"] <= 900.0
        assert 0.0 <= v["current.amplitude_mps"] < 0.3
        assert v["current.model"] in ("none", "sine") and v["seed"] in range(1, 6)
        assert isinstance(v["seed"], int) and isinstance(v["contact.stiffness"], float)
        assert v["timing.control_period_s"] == (0.001, 0.002)[run % 2]
    # the two grid cells of a draw share its values (a paired comparison)
    for (_, v0), (_, v1) in zip(a[0::2], a[1::2]):
        assert {k: x for k, x in v0.items() if k != "timing.control_period_s"} == \
               {k: x for k, x in v1.items() if k != "timing.control_period_s"}
    assert {v["seed"] for _, v in a} == {1, 2, 3, 4, 5}  # range includes both ends
    # more runs keep every earlier one
    more = dict(loads_campaign(DRAWS.replace("runs = 50", "runs = 60")).values())
    assert all(more[run] == v for run, v in a)
    other = dict(loads_campaign(DRAWS.replace("seed = 7", "seed = 8")).values())
    assert other[0] != dict(a)[0]


def test_a_number_drawn_for_an_array_key_sets_every_item_and_the_scenario_travels_as_text():
    c = loads_campaign(BASE + 'runs = 3\n[vary]\n"current.amplitude_mps" = { uniform = [0.0, 0.3] }\n')
    for t in c.plan():
        v = t.values["current.amplitude_mps"]
        s = loads_scenario(t.scenario_toml)
        assert s.current.amplitude_mps == (v, v, v)
        assert s.name == f"campaign-{t.run}"


def test_a_draw_the_loader_refuses_is_an_error_row_not_a_crash():
    # a normal has no ends: its draws are checked one by one; those below 0 are refused
    c = loads_campaign(BASE + 'runs = 40\nseed = 2\n[vary]\n"contact.stiffness" = { normal = [20.0, 40.0] }\n')
    tasks = c.plan()
    bad = [t for t in tasks if t.error is not None]
    good = [t for t in tasks if t.error is None]
    assert bad and good
    for t in bad:
        assert t.values["contact.stiffness"] <= 0.0 and t.scenario_toml is None
        assert "contact.stiffness: must be > 0" in t.error
    assert all(t.values["contact.stiffness"] > 0.0 for t in good)


def test_a_run_that_raises_is_an_error_row_with_its_message():
    row = run_row('name = "x"\nduration_s = -1.0\n', 5, {"seed": 3})
    assert row["run"] == 5 and row["seed"] == 3 and row["ok"] is False
    assert "duration_s: must be > 0" in row["error"]
    assert set(FIGURE_COLUMNS) <= set(row)


# --------------------------------------------------------------------------------------------
# Wilson interval, summary
# --------------------------------------------------------------------------------------------


def test_wilson_interval_known_values():
    # 8 of 10: (0.4902, 0.9433), as tabulated (e.g. statsmodels proportion_confint(8, 10, method="wilson"))
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.490162, abs=1e-6) and hi == pytest.approx(0.943318, abs=1e-6)
    # all held: the lower end has the closed form n / (n + z^2); the upper is 1
    lo, hi = wilson_interval(20, 20)
    assert lo == pytest.approx(20 / (20 + 1.959963984540054 ** 2), rel=1e-12) and hi == 1.0
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(1 - 20 / (20 + 1.959963984540054 ** 2), rel=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    # symmetric: k of n and n - k of n mirror each other
    lo, hi = wilson_interval(3, 17)
    lo2, hi2 = wilson_interval(14, 17)
    assert lo == pytest.approx(1 - hi2, abs=1e-14) and hi == pytest.approx(1 - lo2, abs=1e-14)


def _fake_row(run, values, ok=True, channel=None, rel=0.2, error=None):
    if error is not None:
        return error_row(run, values, error, 0.0)
    row = error_row(run, values, "x", 0.0)
    row.update(ok=ok, error=None, margin_rel=rel, margin_rel_channel="f", first_breach_channel=channel,
               first_breach_t_s=None if ok else 1.0, force_inside_bounds=True)
    return row


class FakeEngine:
    """An engine that runs nothing: row i held unless listed (for the orchestration alone)."""

    def __init__(self, bad=(), errors=()):
        self.bad, self.errors, self.seen = set(bad), set(errors), []

    def __call__(self):
        @contextmanager
        def cm():
            yield self
        return cm()

    def run(self, tasks):
        for t in tasks:
            self.seen.append(t.run)
            yield _fake_row(t.run, t.values, ok=t.run not in self.bad, channel="f" if t.run in self.bad else None,
                            error="boom" if t.run in self.errors else None, rel=0.1 + 0.01 * t.run)


SMALL = BASE + """runs = 3
seed = 3
[set]
duration_s = 0.2
[vary]
"contact.stiffness" = { uniform = [200.0, 400.0] }
"seed" = { range = [1, 1000] }
"current.model" = { grid = ["none", "sine"] }
"""


def test_summary_exit_status_and_resume_with_a_fake_engine(tmp_path):
    c = loads_campaign(SMALL, default_name="small")
    out = tmp_path / "out"
    eng = FakeEngine(bad={1, 4}, errors={5})
    status, summary = run_campaign(c, out, eng, figures=False)
    assert status == 1 and sorted(eng.seen) == list(range(6))
    assert summary["runs"] == 6 and summary["held"] == 3 and summary["breached"] == 2 and summary["errors"] == 1
    assert summary["hold_rate"] == 0.5 and summary["hold_rate_wilson95"] == list(wilson_interval(3, 6))
    assert summary["breaches_by_channel"] == {"f": 2}
    assert summary["worst_runs"][0]["run"] == 5 and summary["worst_runs"][0]["error"] == "boom"
    assert json.loads((out / "summary.json").read_text())["held"] == 3
    # rerunning skips every finished row, errors included
    eng2 = FakeEngine()
    status, summary = run_campaign(c, out, eng2, figures=False)
    assert eng2.seen == [] and summary["already_done"] == 6 and status == 1
    # more runs: only the new ones run; a different campaign into the same directory is refused
    c2 = loads_campaign(SMALL.replace("runs = 3", "runs = 4"), default_name="small")
    eng3 = FakeEngine()
    run_campaign(c2, out, eng3, figures=False)
    assert eng3.seen == [6, 7]
    with pytest.raises(ScenarioError, match="holds another campaign's results"):
        run_campaign(loads_campaign(SMALL.replace("seed = 3", "seed = 4"), default_name="small"), out,
                     FakeEngine(), figures=False)


def test_a_base_stored_by_older_code_resumes_unless_its_scenario_differs(tmp_path):
    """Older code wrote fewer keys: the stored base, read today with the new keys' defaults, is the
    same scenario, so the campaign resumes; a stored base whose values differ is refused."""
    c = loads_campaign(SMALL, default_name="small")
    out = tmp_path / "out"
    run_campaign(c, out, FakeEngine(), figures=False)
    manifest = json.loads((out / "campaign.json").read_text())
    stored = (out / "scenario.toml").read_text()
    # as a version before `controller.ablate` existed wrote it
    older = "\n".join(line for line in stored.splitlines() if not line.startswith("ablate ="))
    assert older != stored
    (out / "scenario.toml").write_text(older)
    (out / "campaign.json").write_text(json.dumps({**manifest, "base_scenario_sha256": "0" * 64}))
    c2 = loads_campaign(SMALL.replace("runs = 3", "runs = 4"), default_name="small")
    eng = FakeEngine()
    run_campaign(c2, out, eng, figures=False)
    assert eng.seen == [6, 7]
    # a stored base with another value is another campaign
    changed = stored.replace('breach_action = "retract"', 'breach_action = "hold"')
    assert changed != stored
    (out / "scenario.toml").write_text(changed)
    (out / "campaign.json").write_text(json.dumps({**manifest, "base_scenario_sha256": "0" * 64}))
    with pytest.raises(ScenarioError, match=r"holds another campaign's results \(base_scenario_sha256"):
        run_campaign(c2, out, FakeEngine(), figures=False)


def test_every_run_held_exits_0_and_draws_the_figures(tmp_path):
    c = loads_campaign(SMALL, default_name="small")
    status, summary = run_campaign(c, tmp_path / "out", FakeEngine())
    assert status == 0 and summary["hold_rate"] == 1.0
    names = set(summary["figures"])
    assert {"hold_rate_contact.stiffness.png", "hold_rate_seed.png", "hold_rate_current.model.png",
            "margins.png", "map_contact.stiffness_current.model.png"} == names
    for n in names:
        assert (tmp_path / "out" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summarise_rows_counts_by_channel():
    c = loads_campaign(SMALL, default_name="small")
    rows = [_fake_row(0, {}, ok=False, channel="y"), _fake_row(1, {}, ok=False, channel="f"),
            _fake_row(2, {}, ok=False, channel="f"), _fake_row(3, {})]
    s = summarise_rows(c, rows)
    assert s["breaches_by_channel"] == {"f": 2, "y": 1} and s["held"] == 1 and not s["complete"]


# --------------------------------------------------------------------------------------------
# a real Dask cluster: one scheduler, two worker processes on loopback
# --------------------------------------------------------------------------------------------

CLUSTER = BASE + """runs = 2
seed = 11
[set]
duration_s = 0.2
[vary]
"contact.stiffness" = { log_uniform = [150.0, 600.0] }
"seed" = { range = [1, 1000] }
"current.model" = { grid = ["none", "sine"] }
"""


@pytest.fixture(scope="module")
def cluster():
    import logging

    from dask.distributed import Client, LocalCluster

    lc = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=logging.ERROR, host="127.0.0.1")
    client = Client(lc)
    try:
        yield lc, client
    finally:
        client.close()
        lc.close()


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("campaign") / "cluster.toml"
    f.write_text(CLUSTER)
    return f


@pytest.fixture(scope="module")
def one_by_one(campaign_file):
    """The campaign's runs done one by one in this process: the reference rows."""
    c = load_campaign(campaign_file)
    return {t.run: run_row(t.scenario_toml, t.run, t.values) for t in c.plan()}


def _comparable(row):
    return {k: v for k, v in row.items() if k != "wall_time_s"}


def _assert_rows_equal(rows, expected):
    assert sorted(rows) == sorted(expected)
    for run, row in rows.items():
        a, b = _comparable(row), _comparable(expected[run])
        assert a.keys() == b.keys()
        for k in a:
            same = a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
            assert same, (run, k, a[k], b[k])


def _engine(cluster, **kw):
    from uvms.campaign_dask import DaskEngine

    return lambda: DaskEngine(scheduler=cluster[0].scheduler_address, **kw)


def test_a_two_worker_cluster_gives_the_rows_of_the_runs_done_one_by_one(cluster, campaign_file, one_by_one,
                                                                         tmp_path):
    assert len(cluster[1].scheduler_info()["workers"]) == 2
    c = load_campaign(campaign_file)
    out = tmp_path / "out"
    from dask.distributed import get_task_stream

    with get_task_stream(cluster[1]) as stream:
        status, summary = run_campaign(c, out, _engine(cluster))
    assert all(r["ok"] and r["error"] is None for r in one_by_one.values()), one_by_one
    assert status == 0 and summary["runs"] == summary["held"] == 4 and summary["complete"]
    rows = ResultsFile(out / "results.parquet", c.kinds).read()
    _assert_rows_equal(rows, one_by_one)
    # the runs ran in both worker processes
    assert len({t["worker"] for t in stream.data if str(t["key"]).startswith("uvms-run-")}) == 2
    # replay: every output of `uvms run`, the same verdict and figures bit for bit
    status, row, diff, same_code = replay(out, 3)
    assert status == 0 and diff == [] and same_code
    assert _comparable(row) == _comparable(rows[3])
    target = out / "replay-3"
    for name in ("timeseries.parquet", "summary.json", "scenario.toml", "run.rrd", "fig5_force.png"):
        assert (target / name).is_file(), name
    s = json.loads((target / "summary.json").read_text())
    assert s["ok"] == rows[3]["ok"] and s["rms_error"]["f"] == rows[3]["rms_f"]


def kill_worker_once(marker: str, scenario_toml: str, run: int, values: dict) -> dict:
    """A run function whose first call anywhere (whoever claims ``marker``) kills its own worker
    process mid-run; every other call is ``run_row``."""
    try:
        os.rename(marker, marker + ".taken")  # atomic: exactly one caller claims it
    except FileNotFoundError:
        return run_row(scenario_toml, run, values)
    Path(marker + ".pid").write_text(str(os.getpid()))
    os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("unreachable")


def test_a_worker_killed_mid_run_loses_only_that_run_which_is_retried(cluster, campaign_file, one_by_one,
                                                                      tmp_path):
    c = load_campaign(campaign_file)
    marker = tmp_path / "kill-me"
    marker.write_text("")
    pids_before = set(cluster[1].run(os.getpid).values())
    out = tmp_path / "out"
    status, summary = run_campaign(c, out, _engine(cluster, run_fn=functools.partial(kill_worker_once, str(marker))),
                                   figures=False)
    assert not marker.exists() and (tmp_path / "kill-me.taken").exists()  # a worker did die...
    killed = int((tmp_path / "kill-me.pid").read_text())
    assert killed in pids_before
    assert status == 0 and summary["runs"] == 4 and summary["errors"] == 0  # ...and no run was lost
    _assert_rows_equal(ResultsFile(out / "results.parquet", c.kinds).read(), one_by_one)
    # the nanny restarted the killed worker: two workers again, the dead one gone
    deadline = time.monotonic() + 120
    while len(cluster[1].scheduler_info()["workers"]) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert killed not in set(cluster[1].run(os.getpid).values())


def _parquet_rows(path: Path) -> dict:
    import pyarrow.parquet as pq

    try:
        return {r["run"]: r for r in pq.read_table(path).to_pylist()}
    except (FileNotFoundError, OSError):
        return {}


def test_a_killed_campaign_resumes_without_losing_a_row(cluster, campaign_file, one_by_one, tmp_path):
    from uvms.cli import main

    out = tmp_path / "out"
    results = out / "results.parquet"
    exe = Path(sys.executable).with_name("uvms")
    # the campaign on its own embedded cluster (one worker), in its own process group
    proc = subprocess.Popen([str(exe), "campaign", str(campaign_file), "--out", str(out), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 300  # a bound on a broken run, not a wait: we poll the file
        while not _parquet_rows(results) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the campaign, its scheduler and its worker, at once
        proc.wait(timeout=30)
    before = _parquet_rows(results)
    assert 1 <= len(before) < 4, before.keys()
    _assert_rows_equal(before, {k: one_by_one[k] for k in before})  # what was written is whole and right
    # the same command again (on the shared cluster this time): only the missing runs run
    assert main(["campaign", str(campaign_file), "--out", str(out), "--scheduler",
                 cluster[0].scheduler_address]) == 0
    after = _parquet_rows(results)
    _assert_rows_equal(after, one_by_one)
    for run, row in before.items():  # the rows written before the kill are kept as they were
        assert after[run] == row
    summary = json.loads((out / "summary.json").read_text())
    assert summary["already_done"] == len(before) and summary["ran_now"] == 4 - len(before)
