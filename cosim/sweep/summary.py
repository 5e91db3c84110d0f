"""Pictures of a sweep's results (``abs-cosim sweep -o DIR --summary``): maps, lines, distributions.

* two varied factors (e.g. road x speed): per metric a heat map (``map_<metric>.png``, the mean over
  seeds) with one panel per value of the categorical factor (a road), the systems as rows and the
  numeric factor (the speed) as columns, each panel with its own colour scale and colour bar (its unit
  on it) and the value written in every cell: ice's long distances do not wash out dry, wet and snow;
  and the stopping distance as lines over the numeric factor, one panel per value of the other
  (``lines_stopping_distance.png``);
* one varied factor: the metrics as lines over it (``lines_<metric>.png``);
* more than one seed per point: histograms of the metrics over the seeds, per system
  (``distribution_<metric>.png``);
* a random or Latin-hypercube sample: each metric against each sampled parameter (``sample_<metric>.png``).

Only finished runs (``status = "ok"``) are drawn, and only finite metric values (:func:`finite`: a
null or NaN metric is left out); a cell without one stays blank. A system labelled ``locked...`` (the
locked-wheel baseline) is drawn in black (:func:`style`). Axes show each column in the unit the
results store it in (the Parquet schema's field metadata).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Spec, parse
from .index import read
from .store import Folder

MAP_METRICS = ("stopping_distance", "slip_rms_error", "utilisation", "lock_time")   # the last two: mu-jump sweeps
#: A case whose label starts with this is the locked-wheel baseline: drawn black (dashed in lines).
BASELINE_PREFIX = "locked"


def style(case: str, kind: str = "line") -> dict[str, Any]:
    """The one drawing rule for systems: the baseline black (dashed as a line), others by default."""
    if not case.lower().startswith(BASELINE_PREFIX):
        return {}
    return {"color": "black", "linestyle": "--", "linewidth": 2} if kind == "line" else {"color": "black"}


def finite(values) -> list[float]:
    """The values that can be drawn: not null, not NaN, not infinite (the one place that says so)."""
    return [float(v) for v in values if v is not None and isinstance(v, (int, float)) and math.isfinite(v)]


def _order(values) -> list:
    uniq = list(dict.fromkeys(values))
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in uniq):
        return sorted(uniq)
    return uniq


@dataclass
class Results:
    """The finished rows of a sweep folder and what the pictures need to know about them."""

    spec: Spec
    rows: list[dict]
    cases: list[str]
    metrics: list[str]
    factors: list[str]
    levels: dict[str, list]
    units: dict[str, str]

    @classmethod
    def load(cls, out: Path) -> "Results":
        folder = Folder(out)
        if not folder.exists("spec.toml"):
            raise FileNotFoundError(f"{out} holds no sweep (no spec.toml); run abs-cosim sweep SPEC -o {out} first")
        spec = parse(folder.read_text("spec.toml"), folder.path("spec.toml"))
        table = read(out)
        rows = [r for r in table.to_pylist() if r["status"] == "ok"]
        if not rows:
            raise ValueError(f"{out}: no finished runs to draw")
        units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
        cases = [c.label for c in spec.cases if any(r["case"] == c.label for r in rows)]
        metrics = [m for m in spec.metrics if m in table.column_names and finite(r[m] for r in rows)]
        factors = [f.name for f in spec.factors if len(set(f.values[:1000])) > 1]
        levels = {f.name: [v for v in _order(f.values[:]) if any(r[f.name] == v for r in rows)]
                  for f in spec.factors if f.name in factors}      # numbers sorted, others as the spec lists them
        return cls(spec, rows, cases, metrics, factors, levels, units)

    def label(self, column: str, short: bool = False) -> str:
        """An axis label: a metric's name and unit (``short``: without its parenthesis), or a column
        with the unit it is stored in."""
        from .. import metrics

        known = metrics.ALL_COLUMNS
        if column in known:
            label, unit, _ = known[column]
            return f"{label.split(' (')[0] if short else label} [{unit}]"
        unit = self.units.get(column, "")
        return f"{column} [{unit}]" if unit else column

    def mean(self, case: str, match: dict[str, Any], metric: str) -> float:
        vals = finite(r[metric] for r in self.rows if r["case"] == case and all(r[k] == v for k, v in match.items()))
        return float(np.mean(vals)) if vals else math.nan

    def numeric(self, column: str) -> bool:
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.levels[column])


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def _cell_text(ax, grid: np.ndarray, norm, cmap) -> None:
    """The value in every cell, dark or light to stay readable on its colour."""
    for (i, j), v in np.ndenumerate(grid):
        if math.isfinite(v):
            r, g, b, _ = cmap(norm(v))
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7,
                    color="black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white")


def heat_map(data: Results, metric: str, x: str, y: str, folder: Path) -> Path | None:
    """One panel per value of ``y``: systems x values of ``x``, its own colour scale, values in cells."""
    from matplotlib.colors import Normalize

    plt = _plt()
    xs, ys = data.levels[x], data.levels[y]
    grids = {yv: np.array([[data.mean(c, {x: xv, y: yv}, metric) for xv in xs] for c in data.cases]) for yv in ys}
    grids = {yv: g for yv, g in grids.items() if np.isfinite(g).any()}     # e.g. no slip error without ABS
    if not grids:
        return None
    width = max(4.0, 0.75 * len(xs) + 0.12 * max(len(c) for c in data.cases) + 1.6)
    fig, axes = plt.subplots(len(grids), 1, figsize=(width, 0.55 + (0.3 * len(data.cases) + 0.55) * len(grids)),
                             squeeze=False, sharex=True)
    cmap = plt.get_cmap("viridis")
    for ax, (yv, grid) in zip(axes[:, 0], grids.items()):
        values = grid[np.isfinite(grid)]
        norm = Normalize(values.min(), values.max() if values.max() > values.min() else values.min() + 1e-12)
        im = ax.imshow(np.ma.masked_invalid(grid), aspect="auto", cmap=cmap, norm=norm)
        _cell_text(ax, grid, norm, cmap)
        ax.set_yticks(range(len(data.cases)), data.cases, fontsize=7)
        ax.set_title(f"{y} = {yv}", fontsize=8, loc="left", pad=2)
        bar = fig.colorbar(im, ax=ax, pad=0.01, fraction=0.04)
        bar.set_label(data.label(metric, short=True), fontsize=7)
        bar.ax.tick_params(labelsize=6)
    axes[-1, 0].set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs], fontsize=7)
    axes[-1, 0].set_xlabel(data.label(x), fontsize=8)
    fig.suptitle(f"{data.label(metric)}, mean over seeds", fontsize=9)
    fig.tight_layout()
    return _save(fig, folder / f"map_{metric}.png")


def line_panels(data: Results, metric: str, x: str, y: str, folder: Path) -> Path:
    """``metric`` over ``x``, one panel per value of ``y``, every system in each panel."""
    plt = _plt()
    xs, ys = data.levels[x], data.levels[y]
    fig, axes = plt.subplots(1, len(ys), figsize=(2.9 * len(ys) + 0.5, 3.2), squeeze=False, sharey=False)
    for ax, yv in zip(axes[0], ys):
        for case in data.cases:
            ax.plot(xs, [data.mean(case, {x: xv, y: yv}, metric) for xv in xs], marker="o", markersize=3,
                    label=case, **style(case))
        ax.set_title(f"{y} = {yv}", fontsize=9)
        ax.set_xlabel(data.label(x), fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(data.label(metric), fontsize=8)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, folder / f"lines_{metric}.png")


def lines(data: Results, metric: str, x: str, folder: Path) -> Path:
    """``metric`` over the one varied factor ``x``, a line per system."""
    plt = _plt()
    xs = data.levels[x]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    pos = xs if data.numeric(x) else list(range(len(xs)))
    for case in data.cases:
        ax.plot(pos, [data.mean(case, {x: xv}, metric) for xv in xs], marker="o", markersize=3, label=case,
                **style(case))
    if not data.numeric(x):
        ax.set_xticks(pos, [str(v) for v in xs])
    ax.set_xlabel(data.label(x))
    ax.set_ylabel(data.label(metric))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, folder / f"lines_{metric}.png")


def distribution(data: Results, metric: str, folder: Path) -> Path | None:
    """Histograms of ``metric`` over the seeds, one panel per system, shared bins."""
    plt = _plt()
    values = {case: finite(r[metric] for r in data.rows if r["case"] == case) for case in data.cases}
    values = {c: v for c, v in values.items() if v}
    if not values:
        return None
    fig, axes = plt.subplots(len(values), 1, figsize=(5, 1.2 + 1.1 * len(values)), sharex=True, squeeze=False)
    every = np.concatenate([np.asarray(v) for v in values.values()])
    count = max(len(v) for v in values.values())
    edges = np.histogram_bin_edges(every, bins=min(60, max(10, count // 5)))
    for ax, (case, vals) in zip(axes[:, 0], values.items()):
        ax.hist(vals, bins=edges, **style(case, "fill"))
        ax.set_ylabel(f"{case}\n({len(vals)})", fontsize=7)
    axes[-1, 0].set_xlabel(data.label(metric))
    axes[0, 0].set_title(f"runs over {len(data.spec.seeds)} seeds", fontsize=9)
    fig.tight_layout()
    return _save(fig, folder / f"distribution_{metric}.png")


def samples(data: Results, metric: str, folder: Path) -> Path:
    """``metric`` against each sampled parameter, a colour per system."""
    plt = _plt()
    names = list(data.spec.sample.bounds) if data.spec.sample else []
    fig, axes = plt.subplots(1, len(names), figsize=(3.4 * len(names) + 0.5, 3.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        for case in data.cases:
            pts = [(r[name], r[metric]) for r in data.rows if r["case"] == case and finite([r[metric]])]
            if pts:
                ax.scatter(*zip(*pts), s=6, label=case, **style(case, "fill"))
        ax.set_xlabel(data.label(name), fontsize=8)
    axes[0][0].set_ylabel(data.label(metric), fontsize=8)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, folder / f"sample_{metric}.png")


def write_summary(out: str | Path) -> list[Path]:
    """Draw the pictures of the sweep in ``out`` into ``out/summary``; returns their paths."""
    out = Path(out)
    data = Results.load(out)
    folder = out / "summary"
    folder.mkdir(exist_ok=True)
    drawn: list[Path | None] = []
    if len(data.factors) == 2:
        numeric = [f for f in data.factors if data.numeric(f)]
        x = numeric[-1] if numeric else data.factors[1]
        y = next(f for f in data.factors if f != x)
        drawn += [heat_map(data, m, x, y, folder) for m in [m for m in MAP_METRICS if m in data.metrics]
                  or data.metrics[:1]]
        if "stopping_distance" in data.metrics:
            drawn.append(line_panels(data, "stopping_distance", x, y, folder))
    elif len(data.factors) == 1:
        drawn += [lines(data, m, data.factors[0], folder) for m in data.metrics]
    if len(data.spec.seeds) > 1:
        drawn += [distribution(data, m, folder) for m in data.metrics]
    if data.spec.sample:
        drawn += [samples(data, m, folder) for m in data.metrics]
    written = [p for p in drawn if p is not None]
    if not written:
        raise ValueError(f"{out}: nothing to draw (no varied factor, seeds or sample)")
    return written
