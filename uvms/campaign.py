"""Campaigns: many runs of one scenario, each one varied, judged together (issue 12, items 1-2).

A campaign file names a base scenario, a number of runs, fixed overrides and how each varied key
is drawn (docs/method.md, "Campaigns")::

    base = "paper-sim"                 # a built-in scenario or a scenario file (relative to this file)
    runs = 200                         # draws; a grid multiplies with it
    seed = 1                           # seeds the draws, so a campaign is reproducible
    [set]                              # fixed overrides, as `uvms run --set`
    duration_s = 10.0
    [vary]                             # one entry per scenario key
    "contact.stiffness" = { log_uniform = [90.0, 900.0] }
    "current.model" = { choice = ["none", "sine"] }
    "seed" = { range = [1, 100000] }   # integers, both ends included
    "timing.control_period_s" = { grid = [0.001, 0.002] }

This module is the pure part: loading (:func:`load_campaign`, strict: every problem is one line
naming its key, :class:`~uvms.scenario.ScenarioError`), the draws (:meth:`Campaign.plan`), one
run as one row (:func:`run_row`, what a worker executes: ``uvms run`` without its recording),
the Wilson interval, the summary, the results file (``results.parquet``, rewritten atomically),
the orchestration (:func:`run_campaign`, given an engine) and :func:`replay`. The engine that
spreads the runs over processes and machines is Dask distributed, in ``uvms/campaign_dask.py``
(the only module here that imports Dask); the figures are ``uvms/campaign_figures.py``.

Draws: run ``r`` of the draws takes its own random stream ``numpy.random.default_rng([seed, r])``
and draws the non-grid keys in file order; the grid cells (the product of the grid keys, in file
order) are nested inside: run id = ``r * n_cells + cell``. So every grid cell sees the same draws
(a paired comparison), and raising ``runs`` keeps every earlier run as it was.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from pydantic_core import PydanticCustomError

from uvms.core.channels import CHANNELS
from uvms.core.config import _describe, validate_model
from uvms.core.stats import Z95, wilson_interval  # noqa: F401  (re-exported)
from uvms.scenario import (
    Scenario,
    ScenarioError,
    builtin_names,
    dump_scenario,
    load_scenario,
    loads_scenario,
    with_overrides,
)

__all__ = [
    "DISTRIBUTIONS",
    "Campaign",
    "Task",
    "load_campaign",
    "loads_campaign",
    "builtin_campaigns",
    "run_row",
    "error_row",
    "row_from_run",
    "wilson_interval",
    "summarise_rows",
    "ResultsFile",
    "run_campaign",
    "replay",
]

#: The distributions of a ``[vary]`` entry (exactly one per entry).
DISTRIBUTIONS = ("uniform", "log_uniform", "normal", "choice", "range", "grid")

#: Keys a campaign does not vary: each run's name is the campaign's, ``NAME-RUN``.
_NOT_VARIED = ("name", "description")

#: How many of the worst runs summary.json lists.
N_WORST = 10


# --------------------------------------------------------------------------------------------
# The file
# --------------------------------------------------------------------------------------------


def _rule(message: str) -> PydanticCustomError:
    return PydanticCustomError("uvms_rule", "{rule}", {"rule": message})


def _check_runs(v: int) -> int:
    if not 1 <= v <= 1_000_000:
        raise _rule(f"must be an integer between 1 and 1000000, got {v}")
    return v


def _check_seed(v: int) -> int:
    if v < 0:
        raise _rule(f"must be an integer >= 0, got {v}")
    return v


def _check_line(v: str) -> str:
    if not v.strip() or len(v) > 80 or "\n" in v:
        raise _rule(f"must be a non-empty single line of at most 80 characters, got {v!r}")
    return v


class _CampaignFile(BaseModel):
    """The top level of a campaign file; ``[set]`` and ``[vary]`` are checked by hand below
    (their keys are scenario keys, their values the scenario's or a distribution)."""

    model_config = ConfigDict(strict=True, frozen=True, extra="forbid", allow_inf_nan=False)

    name: Annotated[str, AfterValidator(_check_line)] | None = None
    """The campaign's name; default the file's stem. Each run's scenario is named NAME-RUN."""
    description: str = ""
    """One line saying what the campaign is for."""
    base: str
    """A built-in scenario name (``uvms scenarios``) or a scenario file, relative to the
    campaign file's folder. Required."""
    runs: Annotated[int, AfterValidator(_check_runs)] = 1
    """Number of draws, 1 to 1000000; a grid multiplies with it. Default 1."""
    seed: Annotated[int, AfterValidator(_check_seed)] = 1
    """Seeds the draws (not the runs: vary ``seed`` for that). Default 1."""
    set: dict[str, Any] = Field(default_factory=dict)
    """Fixed overrides, dotted scenario keys (quoted or as nested tables)."""
    vary: dict[str, Any] = Field(default_factory=dict)
    """One distribution per dotted scenario key."""


@dataclass(frozen=True)
class Vary:
    """One ``[vary]`` entry: the scenario key, the distribution and its parameters, and the kind
    of value it gives (``float``, ``int``, ``str`` or ``bool``: the results column's type)."""

    key: str
    dist: str
    args: tuple
    kind: str

    def draw(self, rng) -> Any:
        """One value (never called for a grid)."""
        a = self.args
        if self.dist == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.dist == "log_uniform":
            v = math.exp(float(rng.uniform(math.log(a[0]), math.log(a[1]))))
            return min(max(v, float(a[0])), float(a[1]))  # exp(log(x)) may round past an end
        if self.dist == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.dist == "range":
            return int(rng.integers(a[0], a[1], endpoint=True))
        if self.dist == "choice":
            return a[int(rng.integers(len(a)))]
        raise ValueError(f"a {self.dist} is not drawn")

    def extremes(self) -> list[tuple[str, Any]]:
        """Every value the distribution may give that the loader checks, named: both ends of
        uniform, log_uniform and range, the mean of a normal, each value of choice and grid."""
        if self.dist in ("uniform", "log_uniform", "range"):
            return [(f"lower end of {self.dist}", self.args[0]), (f"upper end of {self.dist}", self.args[1])]
        if self.dist == "normal":
            return [("mean of normal", self.args[0])]
        return [(f"{self.dist} value", v) for v in self.args]

    def as_data(self) -> dict[str, Any]:
        return {self.dist: list(self.args)}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _kind_of(values: Iterable[Any]) -> str | None:
    """The one kind of a list of scalars, or None when mixed or not scalars."""
    kinds = set()
    for v in values:
        if isinstance(v, bool):
            kinds.add("bool")
        elif isinstance(v, int):
            kinds.add("int")
        elif isinstance(v, float):
            kinds.add("float")
        elif isinstance(v, str):
            kinds.add("str")
        else:
            return None
    if kinds <= {"int", "float"} and "float" in kinds:
        return "float"
    return kinds.pop() if len(kinds) == 1 else None


def _parse_vary(key: str, spec: Any) -> tuple[Vary | None, list[str]]:
    """A ``[vary]`` entry, checked: (Vary, []) or (None, the problems)."""
    where = f"[vary] {key}"
    allowed = ", ".join(DISTRIBUTIONS)
    if not isinstance(spec, dict):
        return None, [f"{where}: expected a table with one of {allowed}, e.g. {{ uniform = [1.0, 2.0] }}, "
                      f"got {_describe(spec)}"]
    unknown = [k for k in spec if k not in DISTRIBUTIONS]
    if unknown:
        return None, [f"{where}.{k}: unknown key; allowed: {allowed}" for k in unknown]
    if len(spec) != 1:
        return None, [f"{where}: give exactly one of {allowed}, got {', '.join(spec) or 'none'}"]
    (dist, args), = spec.items()
    at = f"{where}.{dist}"
    if not isinstance(args, list):
        return None, [f"{at}: expected an array, got {_describe(args)}"]
    if dist in ("uniform", "log_uniform", "normal"):
        if len(args) != 2 or not all(_is_number(v) and math.isfinite(v) for v in args):
            return None, [f"{at}: expected an array of 2 finite numbers, got {_describe(args)}"]
        lo, hi = float(args[0]), float(args[1])
        if dist == "uniform" and not lo < hi:
            return None, [f"{at}: [low, high] needs low < high, got {_describe(args)}"]
        if dist == "log_uniform" and not 0.0 < lo < hi:
            return None, [f"{at}: [low, high] needs 0 < low < high, got {_describe(args)}"]
        if dist == "normal" and not hi > 0.0:
            return None, [f"{at}: [mean, std] needs std > 0, got {_describe(args)}"]
        return Vary(key, dist, (lo, hi), "float"), []
    if dist == "range":
        if len(args) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in args):
            return None, [f"{at}: expected an array of 2 integers [low, high] (both included), got {_describe(args)}"]
        if not args[0] < args[1]:
            return None, [f"{at}: [low, high] needs low < high, got {_describe(args)}"]
        return Vary(key, dist, (args[0], args[1]), "int"), []
    # choice, grid: scalars of one kind, each once
    kind = _kind_of(args)
    if kind is None:
        return None, [f"{at}: expected an array of numbers, strings or booleans, all of one kind, "
                      f"got {_describe(args)}"]
    if len(args) < 2:
        return None, [f"{at}: expected at least 2 values (one value belongs in [set]), got {len(args)}"]
    values = tuple(float(v) for v in args) if kind == "float" else tuple(args)
    if len(set(values)) != len(values):
        return None, [f"{at}: each value once, got {_describe(args)}"]
    return Vary(key, dist, values, kind), []


def _flatten(table: Mapping[str, Any], prefix: str, is_leaf: Callable[[Any], bool], out: dict,
             errors: list[str], section: str) -> None:
    """Dotted keys from a TOML table: ``"a.b" = v`` and ``a.b = v`` (nested tables) alike."""
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not is_leaf(v):
            _flatten(v, key, is_leaf, out, errors, section)
        elif key in out:
            errors.append(f"[{section}] {key}: given twice")
        else:
            out[key] = v


def _lookup(data: Mapping[str, Any], key: str) -> tuple[bool, Any, str]:
    """(found, value, where it stops) of a dotted key in a resolved scenario's data."""
    node: Any = data
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            parent = ".".join(parts[:i])
            keys = ", ".join(node) if isinstance(node, dict) else ""
            return False, None, f"{parent or '(top level)'} has {keys or 'no keys'}"
        node = node[part]
    return True, node, ""


def _broadcast(base_value: Any, value: Any) -> Any:
    """A number drawn for an array key sets every item of the array to it."""
    if isinstance(base_value, list) and not isinstance(value, list):
        return [value] * len(base_value)
    return value


@dataclass(frozen=True)
class Task:
    """One run to do: its id, its drawn values (scenario key -> value) and its scenario as
    TOML text (every default resolved: it travels to a worker as a value), or, when the draw was
    refused by the scenario loader, the error instead."""

    run: int
    values: dict
    scenario_toml: str | None = None
    error: str | None = None


@dataclass(frozen=True)
class Campaign:
    """A loaded, checked campaign. ``base`` is the base scenario with ``[set]`` applied."""

    name: str
    description: str
    source: str
    text: str
    base_name: str
    base: Scenario
    runs: int
    seed: int
    sets: dict
    vary: tuple[Vary, ...]
    base_data: dict = field(repr=False, default_factory=dict)

    @property
    def keys(self) -> list[str]:
        """The varied keys, in file order (the results' columns after ``run``)."""
        return [v.key for v in self.vary]

    @property
    def kinds(self) -> dict[str, str]:
        return {v.key: v.kind for v in self.vary}

    @property
    def grid(self) -> list[Vary]:
        return [v for v in self.vary if v.dist == "grid"]

    @property
    def n_cells(self) -> int:
        return math.prod(len(v.args) for v in self.grid)

    @property
    def planned(self) -> int:
        """Runs in all: ``runs`` times the grid's cells."""
        return self.runs * self.n_cells

    def values(self) -> Iterator[tuple[int, dict]]:
        """(run id, drawn values) of every run, in run order."""
        import numpy as np

        grid = self.grid
        cells = list(itertools.product(*(v.args for v in grid)))
        for r in range(self.runs):
            rng = np.random.default_rng([self.seed, r])
            drawn = {v.key: v.draw(rng) for v in self.vary if v.dist != "grid"}
            for c, cell in enumerate(cells):
                at_cell = dict(zip((v.key for v in grid), cell))
                yield r * len(cells) + c, {k: (drawn[k] if k in drawn else at_cell[k]) for k in self.keys}

    def scenario(self, run: int, values: Mapping[str, Any]) -> Scenario:
        """The scenario of one run (ScenarioError when the loader refuses a drawn value)."""
        return run_scenario(self.base, self.base_data, self.name, run, values)

    def plan(self, skip: Iterable[int] = ()) -> list[Task]:
        """Every run not in ``skip``, as a Task (the scenario built and checked here, so that a
        draw the loader refuses is an error row at once and never reaches a worker)."""
        done = set(skip)
        tasks = []
        for run, values in self.values():
            if run in done:
                continue
            try:
                s = self.scenario(run, values)
            except ScenarioError as exc:
                tasks.append(Task(run, values, error="the drawn values are refused: " + "; ".join(exc.errors)))
                continue
            tasks.append(Task(run, values, scenario_toml=dump_scenario(s)))
        return tasks

    def manifest(self) -> dict[str, Any]:
        """What ``DIR/campaign.json`` holds: enough to resume (it must match) and replay, and
        which code wrote the rows (``code_sha256``: a replay by other code may differ)."""
        from uvms import __version__

        return {
            "format": "uvms-campaign/1",
            "uvms_version": __version__,
            "code_sha256": code_fingerprint(),
            "name": self.name,
            "description": self.description,
            "base": self.base_name,
            "base_scenario_sha256": hashlib.sha256(dump_scenario(self.base).encode()).hexdigest(),
            "runs": self.runs,
            "seed": self.seed,
            "set": self.sets,
            "vary": {v.key: v.as_data() for v in self.vary},
            "kinds": self.kinds,
            "grid_cells": self.n_cells,
            "planned": self.planned,
        }


#: The packages whose code decides a run's row (the console, the rig and the bus edges do not).
_RUN_PACKAGES = ("uvms", "uvms.core", "uvms.sim", "uvms.controller", "uvms.bus")


def code_fingerprint() -> str:
    """sha256 over the source of the packages a run executes (:data:`_RUN_PACKAGES`): two
    campaigns, or a campaign and its replay, ran the same code when it is equal."""
    import importlib

    h = hashlib.sha256()
    for name in _RUN_PACKAGES:
        for folder in importlib.import_module(name).__path__:
            root = Path(folder)
            for f in sorted(root.rglob("*.py")):
                if "__pycache__" not in f.parts:
                    h.update(f"{name}/{f.relative_to(root).as_posix()}\0".encode())
                    h.update(f.read_bytes())
    return h.hexdigest()


def run_scenario(base: Scenario, base_data: Mapping[str, Any], name: str, run: int,
                 values: Mapping[str, Any]) -> Scenario:
    """``base`` with one run's values (numbers broadcast onto array keys), named NAME-RUN."""
    overrides = {"name": f"{name}-{run}"}
    for key, value in values.items():
        overrides[key] = _broadcast(_lookup(base_data, key)[1], value)
    return with_overrides(base, overrides)


def _campaign_dir() -> Any:
    return resources.files("uvms").joinpath("campaigns")


def builtin_campaigns() -> list[str]:
    """The shipped campaigns (``uvms/campaigns/*.toml``), sorted."""
    return sorted(e.name[:-5] for e in _campaign_dir().iterdir() if e.name.endswith(".toml") and e.is_file())


def load_campaign(name_or_path: str | Path) -> Campaign:
    """A campaign file by path, or a shipped one by name (``paper-robustness``)."""
    s = str(name_or_path)
    if not (s.endswith(".toml") or "/" in s or "\\" in s) and s in builtin_campaigns():
        text = _campaign_dir().joinpath(f"{s}.toml").read_text(encoding="utf-8")
        return loads_campaign(text, source=f"built-in campaign {s}", default_name=s, folder=None)
    path = Path(name_or_path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        extra = f"; built-in campaigns: {', '.join(builtin_campaigns())}" if "/" not in s else ""
        raise ScenarioError([f"no such file{extra}"], s) from None
    except IsADirectoryError:
        raise ScenarioError(["is a directory, not a campaign file"], s) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError([f"not UTF-8 text (byte {exc.start})"], s) from None
    except OSError as exc:
        raise ScenarioError([f"cannot read: {exc.strerror or exc}"], s) from None
    return loads_campaign(text, source=s, default_name=path.stem, folder=path.resolve().parent)


def _load_base(base: str, folder: Path | None) -> tuple[Scenario, str]:
    """The base scenario: a built-in name, or a file relative to the campaign's folder."""
    path_like = base.endswith(".toml") or "/" in base or "\\" in base
    if not path_like and base in builtin_names():
        return load_scenario(base), base
    path = Path(base)
    if folder is not None and not path.is_absolute():
        path = folder / path
    if not path_like and not path.is_file():
        raise ScenarioError([f"base: unknown scenario {base!r}; built-ins: {', '.join(builtin_names())} "
                             "(or give the path of a .toml file, relative to the campaign file)"])
    return load_scenario(path), str(path)


def loads_campaign(text: str, source: str = "<string>", *, default_name: str = "campaign",
                   folder: Path | None = None) -> Campaign:
    """Parse and check a campaign's TOML ``text``: every problem is one line of a
    ScenarioError naming the key, all of them at once (exit 2 at the command line)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"TOML syntax error: {exc}"], source) from None
    top = validate_model(_CampaignFile, data, lambda errors: ScenarioError(errors, source))
    try:
        base, base_name = _load_base(top.base, folder)
    except ScenarioError as exc:
        raise ScenarioError([e if e.startswith("base:") else f"base ({exc.source}): {e}" for e in exc.errors],
                            source) from None
    errors: list[str] = []
    sets: dict[str, Any] = {}
    _flatten(top.set, "", lambda v: False, sets, errors, "set")
    raw_vary: dict[str, Any] = {}
    # a table is a distribution when it names one or holds a value that is not a table
    _flatten(top.vary, "", lambda v: any(k in DISTRIBUTIONS or not isinstance(x, dict) for k, x in v.items()),
             raw_vary, errors, "vary")
    for key in sets:
        if key in _NOT_VARIED:
            errors.append(f"[set] {key}: not set by a campaign (each run is named NAME-RUN)")
    if errors:
        raise ScenarioError(errors, source)
    try:
        base_set = with_overrides(base, sets) if sets else base
    except ScenarioError as exc:
        raise ScenarioError([f"[set] {e}" for e in exc.errors], source) from None
    base_data = tomllib.loads(dump_scenario(base_set))
    varies: list[Vary] = []
    for key, spec in raw_vary.items():
        v, problems = _parse_vary(key, spec)
        if v is None:
            errors += problems
            continue
        if key in _NOT_VARIED:
            errors.append(f"[vary] {key}: not varied by a campaign (each run is named NAME-RUN)")
            continue
        if key in sets:
            errors.append(f"[vary] {key}: also in [set]; a key is either set or varied")
            continue
        found, value, stop = _lookup(base_data, key)
        if not found:
            hint = ""
            if key.startswith("sensors.") and base_data.get("sensors", {}).get("preset") == "ideal":
                hint = ' (per-sensor keys need [set] "sensors.preset" = "tank-2017" or "field")'
            errors.append(f"[vary] {key}: no such key in the base scenario {base_set.name} (with [set]); {stop}{hint}")
            continue
        if isinstance(value, dict):
            errors.append(f"[vary] {key}: is a table in the base scenario; vary one of its keys: {', '.join(value)}")
            continue
        for what, x in v.extremes():
            try:
                with_overrides(base_set, {key: _broadcast(value, x)})
            except ScenarioError as exc:
                errors += [f"[vary] {key}: the {what}, {x!r}, is refused: {e}" for e in exc.errors]
        varies.append(v)
    if errors:
        raise ScenarioError(errors, source)
    name = top.name or default_name
    return Campaign(name=name[:80], description=top.description, source=source, text=text,
                    base_name=base_name, base=base_set, runs=top.runs, seed=top.seed, sets=sets,
                    vary=tuple(varies), base_data=base_data)


# --------------------------------------------------------------------------------------------
# One run, one row
# --------------------------------------------------------------------------------------------

#: The columns after ``run`` and the varied keys, with their types (``results.parquet``).
#: Margins are the smallest true margin over the run's samples, min(e - lo, hi - e) of eq. 11
#: (negative: outside), in the channel's unit; ``margin_rel`` is the smallest over the channels
#: of that margin over the envelope's width hi - lo (0.5 dead centre, <= 0 outside).
FIGURE_COLUMNS: dict[str, str] = {
    "ok": "bool",
    "error": "str",
    "first_breach_t_s": "float",
    "first_breach_channel": "str",
    "violated_channels": "str",
    "contact_lost": "bool",
    "force_inside_bounds": "bool",
    "margin_rel": "float",
    "margin_rel_channel": "str",
    **{f"margin_{c}": "float" for c in CHANNELS},
    "margin_force_N": "float",
    **{f"rms_{c}": "float" for c in CHANNELS},
    "f_min_N": "float",
    "f_max_N": "float",
    "max_abs_tau": "list",
    "sim_time_s": "float",
    "wall_time_s": "float",
}


def error_row(run: int, values: Mapping[str, Any], message: str, wall_time_s: float | None = None) -> dict:
    """The row of a run that could not give a verdict: ``ok`` false and its error message."""
    row: dict[str, Any] = {"run": int(run), **values}
    row.update({k: None for k in FIGURE_COLUMNS})
    row.update(ok=False, error=str(message), wall_time_s=wall_time_s)
    return row


def row_from_run(run: int, values: Mapping[str, Any], data, wall_time_s: float) -> dict:
    """One row from a finished run's :class:`~uvms.rundata.RunData` (``uvms.outputs.summarise``
    gives the verdict; the margins come from the columns e_*, lo_*, hi_*)."""
    import numpy as np

    from uvms.outputs import summarise

    s = summarise(data)
    C = data.columns
    row: dict[str, Any] = {"run": int(run), **values, "ok": bool(s["ok"]), "error": None}
    fb = s["first_breach"]
    viol = s["envelope_violations"]
    if fb is not None:
        row["first_breach_t_s"], row["first_breach_channel"] = float(fb["t_s"]), str(fb["channel"])
    elif viol:
        row["first_breach_t_s"], row["first_breach_channel"] = float(viol[0]["t_s"]), str(viol[0]["channel"])
    else:
        row["first_breach_t_s"], row["first_breach_channel"] = None, None
    row["violated_channels"] = ",".join(v["channel"] for v in viol)
    row["contact_lost"] = bool(s["contact_lost"])
    row["force_inside_bounds"] = bool(s["force_inside_bounds"])
    rel, rel_ch, margins = math.inf, None, {}
    for c in CHANNELS:
        e, lo, hi = C[f"e_{c}"], C[f"lo_{c}"], C[f"hi_{c}"]
        m = np.minimum(e - lo, hi - e)
        margins[f"margin_{c}"] = float(np.min(m))
        r = float(np.min(m / (hi - lo)))
        if r < rel or rel_ch is None:
            rel, rel_ch = r, c
    row["margin_rel"], row["margin_rel_channel"] = rel, rel_ch
    row.update(margins)
    f = C["f_N"]
    row["margin_force_N"] = float(np.min(np.minimum(f - s["force_min_N"], s["force_max_N"] - f)))
    row.update({f"rms_{c}": float(v) for c, v in s["rms_error"].items()})
    row["f_min_N"], row["f_max_N"] = (float(x) for x in s["force_range_N"])
    row["max_abs_tau"] = [float(x) for x in s["max_abs_tau"]]
    row["sim_time_s"] = float(s["sim_time_s"])
    row["wall_time_s"] = float(wall_time_s)
    return row


def run_row(scenario_toml: str, run: int, values: Mapping[str, Any]) -> dict:
    """One run of a campaign, as a worker does it: ``uvms run`` of the scenario without its
    recording or files (``runner.prepare``, ``loop.run_closed_loop``), returned as one row. A
    run that raises (an infeasible design included) is an error row with its message."""
    values = dict(values)
    t0 = time.perf_counter()
    try:
        from uvms.loop import run_closed_loop
        from uvms.runner import prepare

        t0 = time.perf_counter()  # a worker's first run imports these: not the run's time
        s = loads_scenario(scenario_toml, source=f"run {run}")
        prep = prepare(s)
        data = run_closed_loop(prep.plant, prep.controller, s, prep.rng, sensing=prep.sensing)
        return row_from_run(run, values, data, time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001: any failure of one run is that run's row, never a crash
        text = str(exc).strip() or type(exc).__name__
        if type(exc).__name__ not in ("DesignRefused", "ScenarioError"):
            text = f"{type(exc).__name__}: {text}"
        return error_row(run, values, text, time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------
# Wilson interval, summary
# --------------------------------------------------------------------------------------------


def _worst_key(row: Mapping[str, Any]) -> tuple:
    if row.get("error") is not None:
        return (0, 0.0, row["run"])
    return (1, row["margin_rel"] if row.get("margin_rel") is not None else -math.inf, row["run"])


def summarise_rows(camp: Campaign, rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """``summary.json``: runs, held, the hold rate and its Wilson 95 % interval, breaches by
    channel, errors, the worst runs (errors first, then the smallest relative margin)."""
    rows = sorted(rows, key=lambda r: r["run"])
    n = len(rows)
    held = sum(1 for r in rows if r["ok"])
    errors = [r for r in rows if r.get("error") is not None]
    breached = [r for r in rows if not r["ok"] and r.get("error") is None]
    by_channel: dict[str, int] = {}
    for r in breached:
        ch = r.get("first_breach_channel") or ("force_bounds" if not r.get("force_inside_bounds") else "other")
        by_channel[ch] = by_channel.get(ch, 0) + 1
    lo, hi = wilson_interval(held, n)
    worst = []
    for r in sorted(rows, key=_worst_key)[:N_WORST]:
        worst.append({"run": r["run"], **{k: r.get(k) for k in camp.keys}, "ok": r["ok"],
                      "first_breach_t_s": r.get("first_breach_t_s"),
                      "first_breach_channel": r.get("first_breach_channel"),
                      "margin_rel": r.get("margin_rel"), "margin_rel_channel": r.get("margin_rel_channel"),
                      "error": r.get("error")})
    return {
        "campaign": camp.name,
        "description": camp.description,
        "base": camp.base_name,
        "seed": camp.seed,
        "vary": {v.key: v.as_data() for v in camp.vary},
        "set": camp.sets,
        "planned": camp.planned,
        "runs": n,
        "complete": n == camp.planned,
        "held": held,
        "breached": len(breached),
        "errors": len(errors),
        "hold_rate": held / n if n else None,
        "hold_rate_wilson95": [lo, hi],
        "breaches_by_channel": dict(sorted(by_channel.items(), key=lambda kv: (-kv[1], kv[0]))),
        "worst_runs": worst,
        "error_messages": sorted({r["error"] for r in errors})[:N_WORST],
        "wall_time_s_total": round(sum(r.get("wall_time_s") or 0.0 for r in rows), 3),
    }


def summary_line(summary: Mapping[str, Any], out_dir: Path) -> str:
    lo, hi = summary["hold_rate_wilson95"]
    rate = summary["hold_rate"]
    rate_s = "n/a" if rate is None else f"{100 * rate:.1f} %"
    todo = "" if summary["complete"] else f" ({summary['planned'] - summary['runs']} of {summary['planned']} not run)"
    return (f"campaign {summary['campaign']}: {summary['held']}/{summary['runs']} runs held ({rate_s}, "
            f"Wilson 95 % [{100 * lo:.1f}, {100 * hi:.1f}] %), {summary['breached']} breached, "
            f"{summary['errors']} errors{todo}; results in {out_dir}/")


# --------------------------------------------------------------------------------------------
# results.parquet
# --------------------------------------------------------------------------------------------


def _arrow_type(kind: str):
    import pyarrow as pa

    return {"float": pa.float64(), "int": pa.int64(), "str": pa.string(), "bool": pa.bool_(),
            "list": pa.list_(pa.float64())}[kind]


class ResultsFile:
    """``DIR/results.parquet``: one row per finished run, sorted by ``run``. Every write is a new
    file under a temporary name, then renamed over the old one: the file on disk is always a
    complete table (a killed campaign loses at most the rows not yet written)."""

    def __init__(self, path: Path, kinds: Mapping[str, str]):
        import pyarrow as pa

        self.path = Path(path)
        cols = {"run": "int", **kinds, **FIGURE_COLUMNS}
        self.schema = pa.schema([(k, _arrow_type(v)) for k, v in cols.items()])
        self.rows: dict[int, dict] = {}

    def read(self) -> dict[int, dict]:
        """The rows on disk (none when there is no file yet), by run."""
        import pyarrow.parquet as pq

        if not self.path.is_file():
            return {}
        table = pq.read_table(self.path)
        if table.schema.names != self.schema.names:
            raise ScenarioError([f"{self.path}: its columns are not this campaign's; use another --out"], str(self.path))
        self.rows = {int(r["run"]): r for r in table.to_pylist()}
        return dict(self.rows)

    def add(self, rows: Iterable[Mapping[str, Any]]) -> None:
        for r in rows:
            self.rows[int(r["run"])] = dict(r)

    def write(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = [self.rows[k] for k in sorted(self.rows)]
        table = pa.Table.from_pylist([{k: r.get(k) for k in self.schema.names} for r in rows], schema=self.schema)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        pq.write_table(table, tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)


# --------------------------------------------------------------------------------------------
# The campaign, given an engine
# --------------------------------------------------------------------------------------------

#: An engine: a callable returning a context manager whose value has ``run(tasks) -> rows``
#: (rows in the order they finish). uvms/campaign_dask.py's ``DaskEngine`` is one.
Engine = Callable[[], Any]


#: What may change between two invocations on one directory (the code: with a warning).
_MAY_CHANGE = ("runs", "planned", "description", "uvms_version", "code_sha256")


def _same_base(stored: Path, camp: Campaign) -> bool:
    """Whether the base scenario stored in DIR/ is, read by today's code, the campaign's base:
    a key added since with its default value changes the dump, not the scenario."""
    try:
        then = loads_scenario(stored.read_text(), str(stored))
    except (OSError, ScenarioError):
        return False
    return dump_scenario(then) == dump_scenario(camp.base)


def _prepare_dir(camp: Campaign, out_dir: Path, stream) -> None:
    """Create DIR, or check that it holds this campaign (only ``runs`` may change)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = camp.manifest()
    path = out_dir / "campaign.json"
    if path.is_file():
        old = json.loads(path.read_text())
        diff = [k for k in sorted(set(old) | set(manifest)) if k not in _MAY_CHANGE
                and old.get(k) != manifest.get(k)]
        if diff == ["base_scenario_sha256"] and _same_base(out_dir / "scenario.toml", camp):
            # Newer code wrote more keys (their defaults): the same scenario, read by today's loader.
            diff = []
        if diff:
            raise ScenarioError([f"{out_dir}/ holds another campaign's results ({', '.join(diff)} differ); "
                                 "use another --out, or remove it"], camp.source)
        if old.get("code_sha256") != manifest["code_sha256"]:
            stream.write(f"uvms campaign: warning: the code changed since {out_dir}/ was begun (code_sha256): "
                         "its earlier rows and the new ones come from different code\n")
    elif (out_dir / "results.parquet").exists():
        raise ScenarioError([f"{out_dir}/results.parquet exists without campaign.json: not a campaign "
                             "directory; use another --out"], camp.source)
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    (out_dir / "scenario.toml").write_text(dump_scenario(camp.base))
    (out_dir / "campaign.toml").write_text(camp.text)


def run_campaign(camp: Campaign, out_dir: Path, engine: Engine, stream=None,
                 flush_s: float = 1.0, figures: bool = True) -> tuple[int, dict]:
    """Run every run of ``camp`` not yet in ``DIR/results.parquet`` on ``engine``, then write
    summary.json and the figures. Returns (exit status, summary): 0 when every planned run
    held, 1 otherwise. Rows are written as they finish (at most ``flush_s`` apart, and at the
    end, Ctrl-C included)."""
    stream = sys.stderr if stream is None else stream
    out_dir = Path(out_dir)
    _prepare_dir(camp, out_dir, stream)
    store = ResultsFile(out_dir / "results.parquet", camp.kinds)
    done = store.read()
    tasks = camp.plan(skip=done)
    refused = [t for t in tasks if t.error is not None]
    todo = [t for t in tasks if t.error is None]
    store.add(error_row(t.run, t.values, t.error) for t in refused)
    if refused:
        store.write()
    tty = bool(getattr(stream, "isatty", lambda: False)())
    bar = None
    if todo:
        from tqdm import tqdm

        bar = tqdm(total=camp.planned, initial=camp.planned - len(todo), unit="run", file=stream,
                   disable=not tty, dynamic_ncols=True, desc=camp.name, smoothing=0.1)
    pending = 0
    last = time.monotonic()
    failed = sum(1 for r in store.rows.values() if not r["ok"])
    try:
        if todo:
            with engine() as eng:
                for row in eng.run(todo):
                    store.add([row])
                    pending += 1
                    failed += 0 if row["ok"] else 1
                    bar.update(1)
                    bar.set_postfix_str(f"not held: {failed}", refresh=False)
                    if time.monotonic() - last >= flush_s:
                        store.write()
                        pending, last = 0, time.monotonic()
    finally:
        if pending:
            store.write()
        if bar is not None:
            bar.close()
    rows = [r for k, r in store.rows.items() if k < camp.planned]  # run ids are 0 .. planned - 1
    summary = summarise_rows(camp, rows)
    summary["ran_now"] = len(todo) + len(refused)
    summary["already_done"] = len(done)
    if figures:
        from uvms.campaign_figures import write_figures

        summary["figures"] = [p.name for p in write_figures(camp, rows, out_dir)]
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    status = 0 if summary["complete"] and summary["held"] == summary["runs"] else 1
    return status, summary


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------

#: The columns a replay does not reproduce: the time it took.
_NOT_REPLAYED = ("wall_time_s",)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def replay(out_dir: Path, run: int, stream=None) -> tuple[int, dict, list[str], bool]:
    """Re-run row ``run`` of the campaign in ``out_dir`` with every output of ``uvms run``
    (timeseries.parquet, summary.json, scenario.toml, run.rrd, the figures) into
    ``DIR/replay-RUN/``. Returns (exit status of the run: 0 held, 1 not, the replay's row, the
    columns whose value differs from the stored row: none, bit for bit, or the status is 1,
    whether the code is the one that wrote the row: a row may differ when it is not)."""
    from uvms.loop import run_closed_loop
    from uvms.outputs import write_run
    from uvms.report import main_report
    from uvms.runner import Progress, prepare

    out_dir = Path(out_dir)
    mpath = out_dir / "campaign.json"
    if not mpath.is_file():
        raise ScenarioError([f"{out_dir}/campaign.json not found: give a directory written by `uvms campaign`"],
                            str(out_dir))
    manifest = json.loads(mpath.read_text())
    kinds = manifest["kinds"]
    base = load_scenario(out_dir / "scenario.toml")
    base_data = tomllib.loads(dump_scenario(base))
    store = ResultsFile(out_dir / "results.parquet", kinds)
    rows = store.read()
    if run not in rows:
        raise ScenarioError([f"run {run}: not in {out_dir}/results.parquet ({len(rows)} rows)"], str(out_dir))
    stored = rows[run]
    values = {k: stored[k] for k in kinds}
    s = run_scenario(base, base_data, manifest["name"], run, values)
    target = out_dir / f"replay-{run}"
    t0 = time.perf_counter()
    prep = prepare(s)
    progress = Progress(s.duration_s, stream=sys.stderr if stream is None else stream)
    data = run_closed_loop(prep.plant, prep.controller, s, prep.rng, progress=progress, sensing=prep.sensing)
    progress.done()
    wall = time.perf_counter() - t0
    data.meta["design_warnings"] = [f"{c.name} ({c.channel}): {c.detail}" for c in prep.report.warnings]
    write_run(data, dump_scenario(s), target, recording=True)
    main_report(target)
    row = row_from_run(run, values, data, wall)
    diff = [k for k in row if k not in _NOT_REPLAYED and not _same(row[k], stored.get(k))]
    status = 0 if row["ok"] and not diff else 1
    return status, row, diff, manifest.get("code_sha256") == code_fingerprint()
