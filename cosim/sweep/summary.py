"""Pictures of a sweep's results (``abs-cosim sweep -o DIR --summary``): maps, lines, distributions.

* two varied factors (e.g. road x speed): per metric, one heat map per system (``map_<metric>.png``,
  the mean over seeds), and the stopping distance as lines over the numeric factor, one panel per
  value of the other, every system in each panel - a system labelled ``locked...`` (the locked-wheel
  baseline) drawn dashed black (``lines_stopping_distance.png``);
* one varied factor: the metrics as lines over it (``lines_<metric>.png``);
* more than one seed per point: histograms of the metrics over the seeds, per system
  (``distribution_<metric>.png``);
* a random or Latin-hypercube sample: each metric against each sampled parameter (``sample_<metric>.png``).

Only finished runs (``status = "ok"``) are drawn; a cell without one stays blank.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .spec import parse
from .store import read

MAP_METRICS = ("stopping_distance", "slip_rms_error", "utilisation", "lock_time")   # the last two: mu-jump sweeps
KMH = 3.6


def _label(column: str) -> tuple[str, float]:
    """Axis label and scale of a column (plant.v0 is shown in km/h)."""
    if column == "plant.v0":
        return "initial speed v0 [km/h]", KMH
    return column, 1.0


def _rows(out: Path):
    table = read(out)
    rows = [r for r in table.to_pylist() if r["status"] == "ok"]
    if not rows:
        raise ValueError(f"{out}: no finished runs to draw")
    return rows


def _order(values):
    uniq = list(dict.fromkeys(values))
    try:
        return sorted(uniq)
    except TypeError:
        return uniq


def write_summary(out: str | Path) -> list[Path]:
    """Draw the pictures of the sweep in ``out`` into ``out/summary``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    spec_file = out / "spec.toml"
    if not spec_file.is_file():
        raise FileNotFoundError(f"{out} holds no sweep (no spec.toml); run abs-cosim sweep SPEC -o {out} first")
    spec = parse(spec_file.read_text(encoding="utf-8"), str(spec_file))
    rows = _rows(out)
    folder = out / "summary"
    folder.mkdir(exist_ok=True)
    cases = [c.label for c in spec.cases if any(r["case"] == c.label for r in rows)]
    metrics = [m for m in spec.metrics if any(r.get(m) is not None for r in rows)]
    factors = [f.name for f in spec.factors if len(set(f.values)) > 1]
    # the spec's order of each factor's values (numbers sorted), those with a finished run
    levels = {f.name: [v for v in (_order(f.values) if all(isinstance(v, (int, float)) for v in f.values)
                                   else dict.fromkeys(f.values)) if any(r[f.name] == v for r in rows)]
              for f in spec.factors}
    written: list[Path] = []

    def save(fig, name):
        path = folder / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    def mean(case, match, metric):
        vals = [r[metric] for r in rows if r["case"] == case and all(r[k] == v for k, v in match.items())]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        return float(np.mean(vals)) if vals else math.nan

    def style(case):
        return dict(color="black", linestyle="--", linewidth=2) if case.lower().startswith("locked") else {}

    if len(factors) == 2:
        numeric = [f for f in factors if all(isinstance(r[f], (int, float)) for r in rows)]
        x = numeric[-1] if numeric else factors[1]
        y = next(f for f in factors if f != x)
        xs, ys = levels[x], levels[y]
        xlabel, xscale = _label(x)
        for metric in [m for m in MAP_METRICS if m in metrics] or metrics[:1]:
            grids = {c: np.array([[mean(c, {x: xv, y: yv}, metric) for xv in xs] for yv in ys]) for c in cases}
            grids = {c: g for c, g in grids.items() if np.isfinite(g).any()}     # e.g. no slip error without ABS
            if not grids:
                continue
            fig, axes = plt.subplots(1, len(grids), figsize=(3.2 * len(grids) + 1, 3.4), squeeze=False)
            finite = np.concatenate([g[np.isfinite(g)] for g in grids.values()] + [np.array([])])
            lo, hi = (finite.min(), finite.max()) if finite.size else (0, 1)
            for ax, case in zip(axes[0], grids):
                im = ax.imshow(grids[case], aspect="auto", origin="lower", vmin=lo, vmax=hi, cmap="viridis")
                ax.set_xticks(range(len(xs)), [f"{v * xscale:g}" for v in xs], fontsize=7)
                ax.set_yticks(range(len(ys)), [str(v) for v in ys], fontsize=7)
                ax.set_title(case, fontsize=9)
                ax.set_xlabel(xlabel, fontsize=8)
            axes[0][0].set_ylabel(y)
            fig.colorbar(im, ax=axes[0].tolist(), label=metric)
            save(fig, f"map_{metric}.png")
        if "stopping_distance" in metrics:
            fig, axes = plt.subplots(1, len(ys), figsize=(3.2 * len(ys) + 0.5, 3.4), squeeze=False)
            for ax, yv in zip(axes[0], ys):
                for case in cases:
                    ax.plot([v * xscale for v in xs], [mean(case, {x: xv, y: yv}, "stopping_distance") for xv in xs],
                            marker="o", markersize=3, label=case, **style(case))
                ax.set_title(f"{y} = {yv}", fontsize=9)
                ax.set_xlabel(xlabel, fontsize=8)
                ax.grid(alpha=0.3)
            axes[0][0].set_ylabel("stopping distance [m]")
            axes[0][-1].legend(fontsize=7)
            fig.tight_layout()
            save(fig, "lines_stopping_distance.png")
    elif len(factors) == 1:
        x = factors[0]
        xs = levels[x]
        xlabel, xscale = _label(x)
        numeric = all(isinstance(v, (int, float)) for v in xs)
        for metric in metrics:
            fig, ax = plt.subplots(figsize=(5, 3.4))
            pos = [v * xscale for v in xs] if numeric else list(range(len(xs)))
            for case in cases:
                ax.plot(pos, [mean(case, {x: xv}, metric) for xv in xs], marker="o", markersize=3, label=case,
                        **style(case))
            if not numeric:
                ax.set_xticks(pos, [str(v) for v in xs])
            ax.set_xlabel(xlabel)
            ax.set_ylabel(metric)
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            save(fig, f"lines_{metric}.png")
    if len(spec.seeds) > 1:
        for metric in metrics:
            values = {case: [r[metric] for r in rows if r["case"] == case and r[metric] is not None
                             and math.isfinite(r[metric])] for case in cases}
            values = {c: v for c, v in values.items() if v}
            if not values:
                continue
            fig, axes = plt.subplots(len(values), 1, figsize=(5, 1.2 + 1.1 * len(values)), sharex=True,
                                     squeeze=False)
            every = np.concatenate([np.asarray(v) for v in values.values()])
            count = max(len(v) for v in values.values())
            edges = np.histogram_bin_edges(every, bins=min(60, max(10, count // 5)))
            for ax, (case, vals) in zip(axes[:, 0], values.items()):       # one panel per system, shared bins
                ax.hist(vals, bins=edges, color="black" if case.lower().startswith("locked") else None)
                ax.set_ylabel(f"{case}\n({len(vals)})", fontsize=7)
            ax = axes[-1, 0]
            ax.set_xlabel(metric)
            axes[0, 0].set_title(f"runs over {len(spec.seeds)} seeds", fontsize=9)
            fig.tight_layout()
            save(fig, f"distribution_{metric}.png")
    if spec.sample:
        names = list(spec.sample.bounds)
        for metric in metrics:
            fig, axes = plt.subplots(1, len(names), figsize=(3.4 * len(names) + 0.5, 3.2), squeeze=False)
            for ax, name in zip(axes[0], names):
                for case in cases:
                    pts = [(r[name], r[metric]) for r in rows if r["case"] == case and r[metric] is not None]
                    if pts:
                        ax.scatter(*zip(*pts), s=6, label=case)
                ax.set_xlabel(name, fontsize=8)
            axes[0][0].set_ylabel(metric)
            axes[0][-1].legend(fontsize=7)
            fig.tight_layout()
            save(fig, f"sample_{metric}.png")
    if not written:
        raise ValueError(f"{out}: nothing to draw (no varied factor, seeds or sample)")
    return written
