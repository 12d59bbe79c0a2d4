"""The paper's figures 4-7 (and an overview for the README) as PNG, from a run.

``write_report(run, out_dir)`` draws from a :class:`~uvms.rundata.RunData`; ``main_report(run_dir)``
(what ``uvms report DIR`` calls) first rebuilds one from a run directory's ``timeseries.parquet`` and
``summary.json`` (:func:`load_run_dir`).

matplotlib is imported inside the drawing functions and used through its object API with the Agg
canvas (no pyplot: no display, no global figure state, safe in a server thread). Importing this
module is therefore cheap, and :mod:`uvms.record` shares its run helpers (:func:`run_dims`,
:func:`dof_names`, :func:`breaches`) without pulling matplotlib in.

Long series are decimated before plotting (min/max per bucket, at most :data:`MAX_POINTS` points per
line): a one-sample excursion out of an envelope survives the decimation, a 60 s run at 1 kHz draws
in about a second.
"""

from __future__ import annotations

import csv
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from uvms.core.channels import CHANNEL_TITLES, CHANNEL_UNITS, CHANNELS, dof_names, effort_unit, velocity_unit
from uvms.core.decimate import minmax_indices, stride_indices
from uvms.recording.blueprint import RunDims
from uvms.rundata import RunData

#: figure resolution (dots per inch); the PNG size in pixels is figsize * DPI exactly
DPI = 120
#: at most this many points per plotted line
MAX_POINTS = 5000
#: figure sizes in inches; fig. 7 grows with the number of DoFs (two columns)
FIGSIZE = {
    "fig4_path": (7.0, 7.0),
    "fig5_force": (10.0, 5.5),
    "fig6_errors": (12.0, 9.0),
    "overview": (14.0, 10.0),
}
FIG7_WIDTH_IN = 12.0
FIG7_ROW_IN = 1.8
FIG7_EXTRA_IN = 0.9

# the colour code shared by the figures and the recording: true red, desired green, envelope grey,
# limits dark red; errors blue against red bounds in figs. 6 and 7 (as the paper draws them)
RED = "#d62728"
GREEN = "#2ca02c"
BLUE = "#1f77b4"
GREY = "#9a9a9a"
BAND = "#d9d9d9"
DARK_RED = "#8b0000"


# --------------------------------------------------------------------------------------------
# run helpers (no matplotlib)
# --------------------------------------------------------------------------------------------


def _count(columns: dict, pattern: str) -> int:
    rx = re.compile(pattern)
    return sum(1 for c in columns if rx.fullmatch(c))


def run_dims(run: RunData) -> RunDims:
    """The sizes of a run, from its columns (and ``meta["vehicle_dofs"]`` when there)."""
    C = run.columns
    n_zeta = _count(C, r"e_zeta_\d+")
    n_joints = _count(C, r"q_\d+_rad")
    n_thr = _count(C, r"u_thr_\d+_N")
    dofs = dof_names(n_zeta, n_joints, run.meta.get("vehicle_dofs"))
    return RunDims(run.n_samples, n_zeta, n_joints, n_thr, tuple(dofs))


_BREACH_TEXT = re.compile(r"breach on (\S+)")


def breaches(run: RunData) -> list[tuple[float, str]]:
    """(t_s, channel) of every breach event, in time order.

    From ``run.events`` (kind ``"breach"``; the channel from a ``channel`` key or from the
    loop's text "breach on CHANNEL ..."); when there is no such event but the ``breach`` column
    rises, the first rise, with the first level-I channel found outside its band there.
    """
    out = []
    for ev in run.events:
        if ev.get("kind") != "breach":
            continue
        ch = ev.get("channel")
        if ch is None:
            m = _BREACH_TEXT.search(str(ev.get("text", "")))
            ch = m.group(1) if m else str(ev.get("text", "?"))
        out.append((float(ev["t_s"]), str(ch)))
    if not out and "breach" in run.columns and run.n_samples:
        b = np.asarray(run.columns["breach"], float)
        hit = np.flatnonzero(b > 0.5)
        if hit.size:
            i = int(hit[0])
            ch = next((c for c in CHANNELS if _outside(run, c)[i]), "?")
            out.append((float(run.columns["t_s"][i]), ch))
    return sorted(out)


def _outside(run: RunData, c: str) -> np.ndarray:
    """Samples where e_c is not strictly inside (lo_c, hi_c) (eq. 11); NaN counts as inside."""
    C = run.columns
    e, lo, hi = (np.asarray(C[f"{k}_{c}"], float) for k in ("e", "lo", "hi"))
    with np.errstate(invalid="ignore"):
        bad = (e <= lo) | (e >= hi)
    return bad & np.isfinite(e)


def _outside_zeta(run: RunData, n_zeta: int) -> np.ndarray:
    C = run.columns
    bad = np.zeros(run.n_samples, bool)
    with np.errstate(invalid="ignore"):
        for i in range(1, n_zeta + 1):
            e = np.asarray(C[f"e_zeta_{i}"], float)
            r = np.asarray(C[f"rho_zeta_{i}"], float)
            bad |= np.abs(e) >= r
    return bad


# --------------------------------------------------------------------------------------------
# reading a run directory
# --------------------------------------------------------------------------------------------


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        header = next(csv.reader(fh))
    names = [h.strip() for h in header]
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
        if data.size == 0:
            data = np.zeros((0, len(names)))
        return {c: data[:, i].copy() for i, c in enumerate(names)}
    except ValueError:
        pass
    # a non-numeric column (e.g. a mode written as text): column by column, strings kept
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))[1:]
    cols = {}
    for i, c in enumerate(names):
        vals = [r[i] if i < len(r) else "" for r in rows]
        try:
            cols[c] = np.array([float(v) if v != "" else math.nan for v in vals])
        except ValueError:
            cols[c] = np.array(vals)
    return cols


def read_timeseries(run_dir: Path) -> dict[str, np.ndarray]:
    """A run directory's time series: ``timeseries.parquet`` (what ``uvms run`` writes), else
    ``timeseries.csv`` (``uvms run --csv``, or a directory of older code): name -> column."""
    run_dir = Path(run_dir)
    pq_path = run_dir / "timeseries.parquet"
    if pq_path.is_file():
        import pyarrow.parquet as pq

        t = pq.read_table(pq_path)
        return {c: t.column(c).to_numpy() for c in t.column_names}
    return _read_csv(run_dir / "timeseries.csv")


def load_run_dir(run_dir: Path) -> RunData:
    """A :class:`RunData` view of a run directory written by ``uvms run --out DIR``.

    Columns from ``timeseries.parquet`` (or ``timeseries.csv``); ``force_min_N``/``force_max_N``, the events (or the first
    breach), scenario and mode from ``summary.json``, the force limits falling back to
    ``scenario.toml``'s ``[performance]``. No 3D snapshots, no geometry: enough for the figures.
    """
    run_dir = Path(run_dir)
    columns = read_timeseries(run_dir)
    summary = {}
    if (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
    envelope = {"force_min_N": summary.get("force_min_N"), "force_max_N": summary.get("force_max_N")}
    scen = run_dir / "scenario.toml"
    if None in envelope.values() and scen.is_file():
        perf = tomllib.loads(scen.read_text()).get("performance", {})
        for k in envelope:
            if envelope[k] is None:
                envelope[k] = perf.get(k)
    envelope = {k: (math.nan if v is None else float(v)) for k, v in envelope.items()}
    events = list(summary.get("events") or [])
    fb = summary.get("first_breach")
    if fb and not any(e.get("kind") == "breach" for e in events):
        events.append({"t_s": fb["t_s"], "kind": "breach", "channel": fb.get("channel", "?"),
                       "text": fb.get("text", f"breach on {fb.get('channel', '?')}")})
    meta = {k: summary[k] for k in ("scenario", "mode") if k in summary}
    return RunData(columns=columns, snapshot_t_s=np.zeros(0), snapshot_frames_m=np.zeros((0, 0, 3)),
                   snapshot_quat=np.zeros((0, 4)), snapshot_thrust_N=np.zeros((0, 0)), geometry={},
                   envelope=envelope, events=events, meta=meta)


def main_report(run_dir: Path) -> list[Path]:
    """``uvms report DIR``: the figures of a run directory, written into it."""
    run_dir = Path(run_dir)
    return write_report(load_run_dir(run_dir), run_dir)


# --------------------------------------------------------------------------------------------
# drawing
# --------------------------------------------------------------------------------------------

_RC = {
    "font.size": 11, "axes.titlesize": 12, "axes.labelsize": 11, "legend.fontsize": 9,
    "xtick.labelsize": 10, "ytick.labelsize": 10, "axes.grid": True, "grid.alpha": 0.3,
    "lines.linewidth": 1.3, "legend.framealpha": 0.85, "figure.dpi": DPI, "savefig.dpi": DPI,
}


def _figure(size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _line(ax, t, y, **kw):
    i = minmax_indices(y, MAX_POINTS)
    return ax.plot(t[i], np.asarray(y, float)[i], **kw)


def _band(ax, t, lo, hi, **kw):
    i = stride_indices(len(t), MAX_POINTS // 2)
    return ax.fill_between(t[i], np.asarray(lo, float)[i], np.asarray(hi, float)[i], **kw)


def _finite_range(*arrays) -> tuple[float, float] | None:
    lo, hi = math.inf, -math.inf
    for a in arrays:
        a = np.asarray(a, float)
        a = a[np.isfinite(a)]
        if a.size:
            lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
    return (lo, hi) if lo <= hi else None


def _focus(ax, ref: tuple[float, float] | None, data: tuple[float, float] | None, unit: str) -> None:
    """y limits: the reference range (bands, limits) with a margin, widened to the data unless the
    data runs far outside it (a blown-up breach), in which case say so on the axes."""
    if ref is None:
        return
    span = max(ref[1] - ref[0], 1e-12)
    lo, hi = ref[0] - 0.08 * span, ref[1] + 0.08 * span
    if data is not None:
        far_lo, far_hi = ref[0] - 2.0 * span, ref[1] + 2.0 * span
        clipped = data[0] < far_lo or data[1] > far_hi
        lo = max(min(lo, data[0] - 0.03 * span), far_lo)
        hi = min(max(hi, data[1] + 0.03 * span), far_hi)
        if clipped:
            u = "" if unit == "-" else f" {unit}"
            ax.text(0.01, 0.02, f"off scale: data spans [{data[0]:.3g}, {data[1]:.3g}]{u}",
                    transform=ax.transAxes, fontsize=8, color=DARK_RED, va="bottom")
    ax.set_ylim(lo, hi)


def _mark_breaches(ax, marks, label_channel: str | None = "all", max_marks: int = 5) -> None:
    for k, (tb, ch) in enumerate(marks[:max_marks]):
        ax.axvline(tb, color=DARK_RED, ls=":", lw=1.5, zorder=5)
        if label_channel == "all" or label_channel == ch:
            ax.annotate(f"breach: {ch}", xy=(tb, 0.97), xycoords=("data", "axes fraction"),
                        xytext=(4, 0), textcoords="offset points", rotation=90, va="top",
                        ha="left", fontsize=9, color=DARK_RED)
    if len(marks) > max_marks:
        ax.text(0.99, 0.97, f"{len(marks)} breaches (first {max_marks} marked)",
                transform=ax.transAxes, ha="right", va="top", fontsize=8, color=DARK_RED)


def _title(run: RunData, what: str) -> str:
    name, mode = run.meta.get("scenario"), run.meta.get("mode")
    tag = f" ({name}{', ' + mode if mode else ''})" if name else ""
    return what + tag


def draw_path(ax, run: RunData) -> None:
    """The tool's path (y_e, z_e, red) against the desired (y_d, z_d, green); z down, equal scale."""
    C = run.columns
    ye, ze, yd, zd = (np.asarray(C[k], float) for k in ("y_e_m", "z_e_m", "y_d_m", "z_d_m"))
    i = stride_indices(len(ye), 2 * MAX_POINTS)
    ax.plot(yd[i], zd[i], color=GREEN, lw=2.2, label="desired (y_d, z_d)", zorder=2)
    ax.plot(ye[i], ze[i], color=RED, lw=1.2, label="tool (y_e, z_e)", zorder=3)
    if len(ye):
        ax.plot(ye[0], ze[0], "o", color=RED, ms=6, mfc="white", label="tool at t = 0", zorder=4)
        ax.plot(ye[-1], ze[-1], "s", color=RED, ms=5, label="tool at the end", zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_yaxis()  # the world z axis points down (NED): down is down on the page
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m, positive down)")
    ax.legend(loc="best")


def draw_force(ax, run: RunData, marks, legend_cols: int = 5) -> None:
    """f (red) and f_d (green), the eq. 11 band f_d + [lo_f, hi_f] (grey), f_min and f_max
    (dashed dark red), a dotted marker at each breach of ``marks`` [(t_s, channel)]."""
    C = run.columns
    t = np.asarray(C["t_s"], float)
    f, fd = np.asarray(C["f_N"], float), np.asarray(C["f_d_N"], float)
    lo, hi = fd + np.asarray(C["lo_f"], float), fd + np.asarray(C["hi_f"], float)
    fmin, fmax = run.envelope.get("force_min_N"), run.envelope.get("force_max_N")
    _band(ax, t, lo, hi, color=BAND, lw=0, label="envelope f_d + [lo_f, hi_f] (eq. 11)", zorder=1)
    _line(ax, t, fd, color=GREEN, lw=2.0, label="f_d (desired)", zorder=3)
    _line(ax, t, f, color=RED, lw=1.2, label="f (true)", zorder=4)
    limits = [v for v in (fmin, fmax) if v is not None and np.isfinite(v)]
    label = "f_min, f_max (limits)"
    for v, name in ((fmin, "f_min"), (fmax, "f_max")):
        if v is not None and np.isfinite(v):
            ax.axhline(v, color=DARK_RED, ls="--", lw=1.4, label=label, gid=name, zorder=2)
            label = "_nolegend_"  # one legend entry for both
    _mark_breaches(ax, marks)
    _focus(ax, _finite_range(lo, hi, fd, limits), _finite_range(f), "N")
    if len(t):
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("contact force (N)")
    # below the axes: inside, any corner would cover the band, a limit or the transient
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=legend_cols, frameon=False)


def draw_bounded(ax, t, e, lo, hi, unit: str) -> None:
    """An error (blue) in its band: shaded, bounds as red lines (the paper's figs. 6-7)."""
    _band(ax, t, lo, hi, color=RED, alpha=0.08, lw=0, zorder=1)
    i = stride_indices(len(t), MAX_POINTS // 2)  # the bounds are smooth
    ax.plot(t[i], np.asarray(lo, float)[i], color=RED, lw=1.0, zorder=2)
    ax.plot(t[i], np.asarray(hi, float)[i], color=RED, lw=1.0, zorder=2)
    ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
    _line(ax, t, e, color=BLUE, lw=1.1, zorder=3)
    _focus(ax, _finite_range(lo, hi), _finite_range(e), unit)
    if len(t):
        ax.set_xlim(t[0], t[-1])


def draw_efforts(ax, run: RunData, dims: RunDims) -> None:
    """Every tau_i against time, labelled with its DoF and unit."""
    import matplotlib as mpl

    C = run.columns
    t = np.asarray(C["t_s"], float)
    cmap = mpl.colormaps["tab10"]
    for i, dof in enumerate(dims.dofs):
        _line(ax, t, C[f"tau_{i + 1}"], color=cmap(i % 10), lw=1.0,
              label=f"tau_{i + 1} {dof} ({effort_unit(dof)})")
    if len(t):
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("generalised force tau (N | N m)")
    ax.legend(loc="upper right", ncol=2, fontsize=8)


def _spans(t: np.ndarray, mask: np.ndarray, max_buckets: int = 4000) -> list[tuple[float, float]]:
    """(start, width) of the runs where ``mask`` holds, max-pooled to at most max_buckets."""
    n = len(mask)
    if n == 0 or not mask.any():
        return []
    if n > max_buckets:
        b = math.ceil(n / max_buckets)
        m = math.ceil(n / b) * b
        padded = np.zeros(m, bool)
        padded[:n] = mask
        mask = padded.reshape(-1, b).any(axis=1)
        starts_t = t[np.minimum(np.arange(mask.size) * b, n - 1)]
        ends_t = t[np.minimum(np.arange(mask.size) * b + b - 1, n - 1)]
    else:
        starts_t, ends_t = t, t
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    on, off = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    # at least 0.4 % of the time axis wide, so that a one-sample breach stays visible
    min_w = max(0.004 * float(t[-1] - t[0]), float(np.median(np.diff(t))) if n > 1 else 0.0)
    return [(float(starts_t[a]), max(float(ends_t[z] - starts_t[a]), min_w)) for a, z in zip(on, off)]


def draw_timeline(ax, run: RunData, dims: RunDims, marks) -> None:
    """One row per level-I channel (and level II, the breach flag, the mode): red where the
    logged error is not strictly inside its band."""
    C = run.columns
    t = np.asarray(C["t_s"], float)
    rows = [(f"e_{c}", _outside(run, c)) for c in CHANNELS]
    if dims.n_zeta:
        rows.append(("e_zeta (any)", _outside_zeta(run, dims.n_zeta)))
    if "breach" in C:
        rows.append(("breach flag", np.asarray(C["breach"], float) > 0.5))
    if "mode" in C:
        mode = np.asarray(C["mode"])
        rows.append(("not tracking", mode != "tracking" if mode.dtype.kind in "US" else mode > 0.5))
    any_hit = False
    for k, (name, mask) in enumerate(rows):
        spans = _spans(t, mask)
        any_hit |= bool(spans)
        if spans:
            ax.broken_barh(spans, (k - 0.35, 0.7), facecolors=RED if k < len(CHANNELS) + 1 else DARK_RED,
                           zorder=3)
    for tb, ch in marks[:5]:
        ax.axvline(tb, color=DARK_RED, ls=":", lw=1.0, zorder=2)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.set_ylim(len(rows) - 0.5, -0.5)
    if len(t):
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t (s)")
    ax.grid(axis="y", visible=False)
    if not any_hit:
        ax.text(0.5, 0.5, "every error stayed inside its envelope", transform=ax.transAxes,
                ha="center", va="center", color=GREEN, fontsize=12,
                bbox={"facecolor": "white", "edgecolor": GREEN, "alpha": 0.9})
    elif marks:
        tb, ch = marks[0]
        ax.set_title(f"outside the envelope (red); first breach: {ch} at t = {tb:.3f} s",
                     fontsize=11)


def fig4_path(run: RunData, path: Path) -> Path:
    fig = _figure(FIGSIZE["fig4_path"])
    ax = fig.add_subplot()
    draw_path(ax, run)
    ax.set_title(_title(run, "Fig. 4: the tool's path on the panel"))
    return _save(fig, path)


def fig5_force(run: RunData, path: Path) -> Path:
    fig = _figure(FIGSIZE["fig5_force"])
    ax = fig.add_subplot()
    draw_force(ax, run, breaches(run))
    ax.set_title(_title(run, "Fig. 5: contact force and its prescribed envelope"))
    return _save(fig, path)


def fig6_errors(run: RunData, path: Path) -> Path:
    C = run.columns
    t = np.asarray(C["t_s"], float)
    marks = breaches(run)
    fig = _figure(FIGSIZE["fig6_errors"])
    axes = fig.subplots(3, 2, sharex=True)
    for ax, c in zip(axes.ravel(), CHANNELS):
        unit = CHANNEL_UNITS[c]
        draw_bounded(ax, t, C[f"e_{c}"], C[f"lo_{c}"], C[f"hi_{c}"], unit)
        _mark_breaches(ax, marks, label_channel=c)
        ax.set_title(f"e_{c} ({CHANNEL_TITLES[c]})")
        ax.set_ylabel(f"e_{c} ({unit})")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(_title(run, "Fig. 6: level-I errors and their envelopes"))
    fig.legend(handles=[_proxy(BLUE, "error e_i (true, eq. 8)"),
                        _proxy(RED, "bounds -M_lower,i rho_i and M_upper,i rho_i (eq. 11)")],
               loc="outside lower center", ncol=2, frameon=False)
    return _save(fig, path)


def _proxy(color, label):
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, label=label)


def fig7_size(n_zeta: int) -> tuple[float, float]:
    rows = max(1, math.ceil(n_zeta / 2))
    return (FIG7_WIDTH_IN, FIG7_ROW_IN * rows + FIG7_EXTRA_IN)


def fig7_velocity(run: RunData, path: Path) -> Path:
    C = run.columns
    t = np.asarray(C["t_s"], float)
    dims = run_dims(run)
    marks = breaches(run)
    n = dims.n_zeta
    rows = max(1, math.ceil(n / 2))
    fig = _figure(fig7_size(n))
    axes = np.atleast_2d(fig.subplots(rows, 2, sharex=True, squeeze=False))
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.set_visible(False)
            continue
        dof = dims.dofs[i]
        unit = velocity_unit(dof)
        r = np.asarray(C[f"rho_zeta_{i + 1}"], float)
        draw_bounded(ax, t, C[f"e_zeta_{i + 1}"], -r, r, unit)
        _mark_breaches(ax, marks, label_channel=f"zeta_{i + 1}")
        ax.set_title(f"{dof}: e_zeta_{i + 1}", fontsize=11, loc="left")
        ax.set_ylabel(unit)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    if n % 2 and rows > 1:
        axes[-2, 1].tick_params(labelbottom=True)
        axes[-2, 1].set_xlabel("t (s)")
    fig.suptitle(_title(run, "Fig. 7: level-II velocity errors e_zeta and ±rho_zeta"))
    fig.legend(handles=[_proxy(BLUE, "e_zeta_i (eq. 19)"), _proxy(RED, "±rho_zeta_i (eq. 20)")],
               loc="outside lower center", ncol=2, frameon=False)
    return _save(fig, path)


def overview(run: RunData, path: Path) -> Path:
    dims = run_dims(run)
    marks = breaches(run)
    fig = _figure(FIGSIZE["overview"])
    (a, b), (c, d) = fig.subplots(2, 2, gridspec_kw={"width_ratios": [1, 1.6]})
    draw_path(a, run)
    a.set_title("tool path on the panel")
    draw_force(b, run, marks, legend_cols=3)
    b.set_title("contact force in its envelope")
    draw_efforts(c, run, dims)
    c.set_title("generalised forces tau")
    draw_timeline(d, run, dims, marks)
    if not d.get_title():
        d.set_title("envelope timeline")
    fig.suptitle(_title(run, "Run overview"), fontsize=14)
    return _save(fig, path)


def write_report(run: RunData, out_dir: Path) -> list[Path]:
    """Draw figs. 4-7 and the overview into ``out_dir``; returns the PNG paths."""
    import matplotlib as mpl

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with mpl.rc_context(_RC):
        return [
            fig4_path(run, out_dir / "fig4_path.png"),
            fig5_force(run, out_dir / "fig5_force.png"),
            fig6_errors(run, out_dir / "fig6_errors.png"),
            fig7_velocity(run, out_dir / "fig7_velocity.png"),
            overview(run, out_dir / "overview.png"),
        ]
