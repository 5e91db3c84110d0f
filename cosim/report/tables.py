"""The report's tables: CSV files (shortest exact decimals) and Markdown tables."""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

from .analysis import Claim, RobustRow, cell, claims, fmt_stats, robustness, stats
from .config import (CONTROLLERS, LABELS, LOCKED, MAIN_READING, NOISE_READINGS, READINGS, REFERENCES,
                     ROADS, SYSTEM_NAMES, columns, sigma)
from .experiment import Runs, Settings, prefix
from .templates import fill, md_cell


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([_csv_value(v) for v in row])


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return v


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], align: str | None = None) -> str:
    """A Markdown table; ``align`` has one letter per column, l(eft) or r(ight) (default r)."""
    align = (align or "").ljust(len(header), "r")
    lines = ["| " + " | ".join(md_cell(h) for h in header) + " |",
             "|" + "|".join(":---" if align[i] == "l" else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def metrics_markdown(runs: Runs, prefix: tuple, names: Sequence[str], keys: Sequence[str] | None = None) -> str:
    """Rows: metrics; columns: systems; cells: mean ± std."""
    cols = columns()
    header = ["metric [unit]"] + [f"{LABELS[n.split('-')[0]]} {n.split('-')[1]}" for n in names]
    rows = []
    for key in keys or cols:
        label, unit, _ = cols[key]
        rows.append([f"{label} [{unit}]"] + [fmt_stats(key, runs.values(prefix + (n,), key)) for n in names])
    return md_table(header, rows, "l")


def claims_markdown(cl: Sequence[Claim], claim_column: bool = True) -> str:
    rows = [([c.claim] if claim_column else []) + [c.reference, c.measure, c.result, c.consistency, f"**{c.verdict}**"]
            for c in cl]
    return md_table((["claim"] if claim_column else []) + ["reference", "measure", "result (mean ± std over seeds)",
                                                            "seeds", "verdict"], rows, "llllll")


NOISE_KEYS = ("noise_std", "slip_rms_error", "late_mean_error", "tracking_fraction", "stopping_distance",
              "max_slip_active")


def noise_markdown(runs: Runs) -> str:
    cols = columns()
    header = ["reading", "σ of the slip noise", "system"] + [f"{cols[k][0]} [{cols[k][1]}]" for k in NOISE_KEYS[1:]]
    rows = []
    for reading in NOISE_READINGS:
        for name in SYSTEM_NAMES:
            c, r = name.split("-")
            rows.append([reading, f"{sigma(reading):.4g}", f"{LABELS[c]} {r}"]
                        + [fmt_stats(k, runs.values(prefix(reading, name), k)) for k in NOISE_KEYS[1:]])
    lines = [md_table(header, rows, "lll"), ""]
    for reading, (p, desc) in NOISE_READINGS.items():
        lines.append(f"* **{reading}**: {desc} (noise_power = {p['noise_power']:g}, noise_sample_time = "
                     f"{p['noise_sample_time']:g} s, σ = {sigma(reading):.4g}).")
    return "\n".join(lines)


def _runs_csv(path: Path, runs: Runs, s: Settings) -> None:
    """Every run: set, case, system, seed (or H, n), error, stopped, all metrics."""
    keys = list(columns())
    rows = []
    for k, o in sorted(runs.outcomes.items(), key=lambda kv: tuple(map(str, kv[0]))):
        kind = k[0]
        if kind in ("road", "road-full"):       # cosim.report.roads writes them (roads_runs.csv)
            continue
        if kind in ("main", "control", LOCKED):
            case, system, a, b = "", k[1], k[2], ""
        elif kind in ("noise", "algo", "robust"):
            case, system, a, b = k[1], k[2], k[3], ""
        elif kind == "grid":
            case, system, a, b = k[1], ROADS[k[1]][1], k[2], k[3]

        else:
            case, system, a, b = k[1], ROADS[k[1]][1] if k[1] in ROADS else "gsmc-velocity", k[2], ""
        rows.append([kind, case, system, a, b, o.error or "", o.stopped]
                    + [o.metrics[x] if o.metrics else math.nan for x in keys])
    _write_csv(path, ["set", "case", "system", "seed_or_H", "n", "error", "stopped"] + keys, rows)


def _metrics_csv(path: Path, runs: Runs, s: Settings) -> None:
    rows = []
    for name in SYSTEM_NAMES:
        c, r = name.split("-")
        for key, (label, unit, _) in columns().items():
            mean, std, k, n = stats(runs.values(("main", name), key))
            rows.append([name, c, r, key, label, unit, mean, std, k, n])
    _write_csv(path, ["system", "controller", "reference", "metric", "label", "unit", "mean", "std",
                      "finite_runs", "runs"], rows)


def _metrics_md(path: Path, runs: Runs, s: Settings) -> None:
    path.write_text(fill("metrics_tables", metrics_fields(runs, s, level=1)))


def _claims_csv(path: Path, runs: Runs, s: Settings) -> None:
    _write_csv(path, ["claim", "reference", "measure", "result", "seeds", "verdict"],
               [[c.claim, c.reference, c.measure, c.result, c.consistency, c.verdict] for c in claims(runs, s)])


def _claims_numbers(path: Path, runs: Runs, s: Settings) -> None:
    _write_csv(path, ["claim", "reference", "number", "value"],
               [[c.claim, c.reference, k, float(v)] for c in claims(runs, s) for k, v in c.numbers.items()
                if math.isfinite(float(v))])     # undefined ones (e.g. a relative difference to 0) left out


def _claims_md(path: Path, runs: Runs, s: Settings) -> None:
    path.write_text(f"# The paper's claims, measured over {s.seeds} noise seeds\n\n"
                    + claims_markdown(claims(runs, s)) + "\n")


def _noise_csv(path: Path, runs: Runs, s: Settings) -> None:
    header = ["reading", "noise_power", "noise_sample_time", "sigma", "system"]
    for key in NOISE_KEYS:
        header += [f"{key}_mean", f"{key}_std"]
    rows = []
    for reading, (p, _) in NOISE_READINGS.items():
        for name in SYSTEM_NAMES:
            row = [reading, p["noise_power"], p["noise_sample_time"], sigma(reading), name]
            for key in NOISE_KEYS:
                row += list(stats(runs.values(prefix(reading, name), key))[:2])
            rows.append(row + [len(runs.values(prefix(reading, name), "stopping_distance"))])
    _write_csv(path, header + ["runs"], rows)


def _noise_md(path: Path, runs: Runs, s: Settings) -> None:
    path.write_text("# The noise question: every system under every reading\n\n" + noise_markdown(runs) + "\n")


def robustness_markdown(rows: Sequence[RobustRow]) -> str:
    """Rows: claims; columns: the readings; cells: verdict and seeds (bold where it differs from the default)."""
    header = ["claim", "reference"] + [READINGS[r].label for r in READINGS]
    body = []
    for row in rows:
        base = row.cells["default"].verdict
        body.append([row.label, row.reference] + [
            (row.cells[r].text if row.cells[r].verdict == base else f"**{row.cells[r].text}**")
            if r in row.cells else "—" for r in READINGS])
    return md_table(header, body, "ll")


def _robustness_csv(path: Path, runs: Runs, s: Settings) -> None:
    _write_csv(path, ["claim", "reference", "subject", "reading", "verdict", "seeds_ok", "seeds", "ties", "result"],
               [[row.claim, row.reference, row.subject, r, c.verdict, c.seeds_ok, c.seeds, c.ties, c.detail]
                for row in robustness(runs, s) for r, c in row.cells.items()])


def _robustness_md(path: Path, runs: Runs, s: Settings) -> None:
    lines = ["# How robust are the verdicts? Every claim under every reading", "",
             robustness_markdown(robustness(runs, s)), ""]
    lines += [f"* **{r.label}**: {r.description}." for r in READINGS.values()]
    path.write_text("\n".join(lines) + "\n")


def _grid_csv(road: str):
    def write(path: Path, runs: Runs, s: Settings) -> None:
        keys = list(columns())
        rows = [[road, h, n] + [(m[k] if m else math.nan) for k in keys]
                for h in s.grid_h for n in s.grid_n for m in [cell(runs, road, h, n)]]
        _write_csv(path, ["road", "H", "n"] + keys, rows)
    return write


#: Every table of the report: name -> (file in the output folder, writer(path, runs, settings)).
TABLES = {
    "runs": ("runs.csv", _runs_csv),
    "metrics_csv": ("metrics.csv", _metrics_csv),
    "metrics_md": ("metrics.md", _metrics_md),
    "claims_csv": ("claims.csv", _claims_csv),
    "claims_numbers": ("claims_numbers.csv", _claims_numbers),
    "claims_md": ("claims.md", _claims_md),
    "noise_csv": ("noise.csv", _noise_csv),
    "noise_md": ("noise.md", _noise_md),
    **{f"grid_{road}_csv": (f"grid_{road}.csv", _grid_csv(road)) for road in ROADS},
    "robustness_csv": ("robustness.csv", _robustness_csv),
    "robustness_md": ("robustness.md", _robustness_md),
}


def write_tables(out: Path, runs: Runs, s: Settings) -> dict[str, Path]:
    """Every CSV and Markdown table of :data:`TABLES`; returns name -> path."""
    files: dict[str, Path] = {}
    for name, (file, write) in TABLES.items():
        files[name] = out / file
        write(files[name], runs, s)
    return files


def metrics_fields(runs: Runs, s: Settings, level: int) -> dict[str, Any]:
    """The fields of the metrics tables (template ``metrics_tables``) at heading ``level``."""
    locked = runs.outcomes.get((LOCKED, "pid-constant", 0))
    baseline = None
    if locked and locked.metrics:
        d = runs.data((LOCKED, "pid-constant", 0))
        baseline = {"torque": float(d["controller.brake_torque"].max()) if d is not None else math.nan,
                    "stopping_distance": locked.metrics["stopping_distance"],
                    "stopping_time": locked.metrics["stopping_time"]}
    return {"level": level, "seeds": s.seeds, "noise": NOISE_READINGS[MAIN_READING][1], "locked": baseline,
            "tables": [{"reference": ref,
                        "markdown": metrics_markdown(runs, ("main",), [f"{c}-{ref}" for c in CONTROLLERS])}
                       for ref in REFERENCES]}
