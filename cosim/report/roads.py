"""The report's "Roads that change": the mu-jump systems over the noise seeds, their ABS-test metrics
against the ideal stop, verdicts, the paper's claims on changing roads, figures and the section.

Runs: every system of :data:`cosim.registry.ROAD_SYSTEMS` (four controllers x dry->snow and
snow->dry x both speeds x the reference that reads the road or keeps the initial one) with every
noise seed of the report (key ``("road", system, seed)``), and per transition and speed the full
brake, the ABS off from the start (``("road-full", system, seed)`` with the first seed). They run through the FMUs and the
master like the rest of the report (:func:`cosim.report.experiment.run_job`), which adds the mu-jump
metrics there, against the ideal stop of the run's plant and road
(:func:`cosim.engines.ideal.jump_metrics_for`, once per worker and road).

The section's words are ``templates/roads.md``; every number it quotes comes from :func:`fields`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .. import metrics as _metrics
from .. import registry
from .analysis import stats
from ..figures import new_figure
from .config import CONSISTENT, DISTANCE_TOLERANCE, LABELS, LOCKED_V_MIN, TRACK_FRACTION
from .experiment import Job, Runs, Settings
from .figures import COLORS

KIND, FULL = "road", "road-full"
CONTROLLERS = tuple(registry.CONTROLLERS)
VARIANTS = ("known", "initial")
#: (transition, speed) of every context, the order of the tables.
CONTEXTS: tuple[tuple[str, int], ...] = tuple((f"{a}-{b}", v) for a, b in registry.TRANSITIONS
                                              for v in registry.ROAD_SPEEDS)
#: The metrics of the section's table: cosim.metrics.JUMP_COLUMNS plus the tracking metrics it quotes.
KEYS = (*_metrics.JUMP_COLUMNS, "late_mean_error", "tracking_fraction", "ideal_distance")


def name(controller: str, transition: str, speed: int, variant: str) -> str:
    return f"{controller}-{transition}-{speed}kmh-{variant}"


# -- the runs ------------------------------------------------------------------------------------------
#: The initial speeds of a quick report's mu-jump runs [km/h].
QUICK_SPEEDS = (max(registry.ROAD_SPEEDS),)


def jobs(s: Settings) -> list[Job]:
    """Every mu-jump system over ``s.seeds`` seeds (seed 0 kept for the figures), and the full brakes;
    only the initial speeds ``s.road_speeds`` when given."""
    speeds = s.road_speeds or tuple(registry.ROAD_SPEEDS)
    out = [Job((KIND, n, seed), n, {"plant": {"seed": seed}}, keep=seed == 0)
           for n, r in registry.ROAD_SYSTEMS.items() if r.speed in speeds for seed in range(s.seeds)]
    out += [Job((FULL, name("pid", t, v, "known"), 0), name("pid", t, v, "known"),
                {"controller": {"v_min": LOCKED_V_MIN}}, keep=True) for t, v in CONTEXTS if v in speeds]
    return out


def contexts(runs: Runs) -> list[tuple[str, int]]:
    """The (transition, speed) contexts that were run."""
    return [(t, v) for t, v in CONTEXTS if (FULL, name("pid", t, v, "known"), 0) in runs.outcomes]


def prepare() -> dict[str, Any]:
    """Pack and read the mu-jump systems (FMUs built by :func:`cosim.report.experiment.prepare_systems`)."""
    from ..paths import FMU_DIR, SSP_DIR
    from ..ssp import pack, read_system

    return {n: read_system(pack(n, SSP_DIR, fmu_dir=FMU_DIR)[0], fmu_dir=FMU_DIR) for n in registry.ROAD_SYSTEMS}


# -- the analysis --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """mean, std and finite count of one metric of one system over the seeds."""

    mean: float
    std: float
    finite: int
    runs: int


def cell(runs: Runs, system: str, key: str) -> Cell:
    return Cell(*stats(runs.values((KIND, system), key)))


def seeds_of(runs: Runs, system: str, key: str) -> dict[int, float]:
    return {k[2]: (o.metrics or {}).get(key, math.nan) for k, o in runs.outcomes.items()
            if k[:2] == (KIND, system)}


def full_brake(runs: Runs, transition: str, speed: int, key: str) -> float:
    o = runs.outcomes.get((FULL, name("pid", transition, speed, "known"), 0))
    return (o.metrics or {}).get(key, math.nan) if o else math.nan


def verdicts(runs: Runs, transition: str, speed: int, variant: str) -> dict[str, list[str]]:
    """Which controllers never lock, which recovers fastest and which uses the most adhesion."""
    systems = {c: name(c, transition, speed, variant) for c in CONTROLLERS}
    no_lock = [c for c, n in systems.items()
               if all(v == 0.0 for v in seeds_of(runs, n, "lock_time").values())]
    recovery = {c: cell(runs, n, "recovery_time") for c, n in systems.items()}
    recovered = {c: r.mean for c, r in recovery.items() if r.finite == r.runs and r.runs}
    used = {c: cell(runs, n, "utilisation").mean for c, n in systems.items()}
    return {"no_lock": no_lock,
            "fastest": [min(recovered, key=lambda c: recovered[c])] if recovered else [],
            "most": [max(used, key=lambda c: used[c])] if any(math.isfinite(u) for u in used.values()) else []}


def _paired(runs: Runs, a: str, b: str, key: str, better) -> float:
    """Fraction of the seeds in which ``better(a's value, b's value)`` (NaN counts as not better)."""
    x, y = seeds_of(runs, a, key), seeds_of(runs, b, key)
    common = sorted(set(x) & set(y))
    return sum(1 for k in common if better(x[k], y[k])) / len(common) if common else math.nan


def _faster(a: float, b: float) -> bool:
    return math.isfinite(a) and (not math.isfinite(b) or a < b)


def claims(runs: Runs) -> list[tuple[str, int, int, list[str]]]:
    """The paper's claims on changing roads: (claim, contexts where it holds, contexts, where it fails)."""
    out = []
    cases = [(t, v, var) for t, v in contexts(runs) for var in VARIANTS]
    checks = {
        "gpid": lambda t, v, var: _paired(runs, name("gpid", t, v, var), name("pid", t, v, var), "recovery_time",
                                          _faster) >= CONSISTENT,
        "gsmc": lambda t, v, var: _paired(runs, name("gsmc", t, v, var), name("smc", t, v, var), "late_mean_error",
                                          lambda a, b: abs(a) < abs(b)) >= CONSISTENT,
        "distance": lambda t, v, var: _spread(runs, t, v, var) <= DISTANCE_TOLERANCE,
        "tracking": lambda t, v, var: all(cell(runs, name(c, t, v, var), "tracking_fraction").mean >= TRACK_FRACTION
                                          for c in CONTROLLERS),
    }
    for key, check in checks.items():
        failed = [f"{t} {v} km/h {var}" for t, v, var in cases if not check(t, v, var)]
        out.append((key, len(cases) - len(failed), len(cases), failed))
    return out


def _spread(runs: Runs, transition: str, speed: int, variant: str) -> float:
    d = [cell(runs, name(c, transition, speed, variant), "distance").mean for c in CONTROLLERS]
    return max(d) / min(d) - 1.0 if all(math.isfinite(x) and x > 0 for x in d) else math.inf


def table(runs: Runs) -> list[dict[str, Any]]:
    """One row per mu-jump system and one per context's full brake (controller "full"): the metrics'
    mean and std over the seeds, and what it gains over the full brake and leaves to the ideal
    (distances to the end speed of the metrics)."""
    rows = []
    for t, v in contexts(runs):
        full_name = name("pid", t, v, "known")
        full = _row(runs, (FULL, full_name), full_name, t, v, "-", "full")
        for var in VARIANTS:
            for c in CONTROLLERS:
                rows.append(_row(runs, (KIND, name(c, t, v, var)), name(c, t, v, var), t, v, var, c))
        rows.append(full)
        for row in rows[-len(VARIANTS) * len(CONTROLLERS) - 1:]:
            row["full_brake_distance"] = full["distance"]
            row["gain_over_full_brake"] = full["distance"] - row["distance"]
            row["left_to_ideal"] = row["distance"] - row["ideal_distance"]
    return rows


def _row(runs: Runs, prefix: tuple, system: str, transition: str, speed: int, variant: str, controller: str
         ) -> dict[str, Any]:
    values = {k[2]: o.metrics or {} for k, o in runs.outcomes.items() if k[:2] == prefix}
    row: dict[str, Any] = {"system": system, "transition": transition, "speed": speed, "variant": variant,
                           "controller": controller, "runs": len(values),
                           "locked_runs": sum(1 for m in values.values() if m.get("lock_time", 0.0) > 0)}
    for key in KEYS:
        mean, std, _, _ = stats([m.get(key, math.nan) for m in values.values()])
        row[key], row[key + "_std"] = mean, std
    return row


# -- the files -----------------------------------------------------------------------------------------
def write_files(out: Path, runs: Runs, s: Settings) -> dict[str, Path]:
    """roads.csv (the table), roads_runs.csv (every run), the figures of both transitions from the
    higher speed and the utilisation bars."""
    import csv

    files: dict[str, Path] = {}
    rows = table(runs)
    each = [{"set": k[0], "system": k[1], "seed": k[2], "error": o.error or "",
             **{m: (o.metrics or {}).get(m, math.nan) for m in KEYS}}
            for k, o in sorted(runs.outcomes.items(), key=lambda kv: tuple(map(str, kv[0]))) if k[0] in (KIND, FULL)]
    for file, table_rows in (("roads.csv", rows), ("roads_runs.csv", each)):
        if table_rows:
            path = out / file
            with open(path, "w", newline="") as f:
                w = csv.DictWriter(f, list(table_rows[0]))
                w.writeheader()
                w.writerows({k: (f"{x:.6g}" if isinstance(x, float) else x) for k, x in r.items()} for r in table_rows)
            files[file[:-4]] = path
    for t in dict.fromkeys(t for t, _ in CONTEXTS):
        path = out / f"road_{t.replace('-', '_')}.png"
        if plot_jump(path, runs, t, max(registry.ROAD_SPEEDS)):
            files[f"road_{t}"] = path
    path = out / "road_utilisation.png"
    if rows and plot_utilisation(path, rows):
        files["road_utilisation"] = path
    return files


def _kept(runs: Runs, key: tuple) -> np.ndarray | None:
    o = runs.outcomes.get(key)
    return o.data if o is not None and o.data is not None and len(o.data) else None


def plot_jump(path: Path, runs: Runs, transition: str, speed: int) -> bool:
    """Slip and reference (both variants), mu, and the car's and the wheel's speed against the
    distance travelled, seed 0, the change marked; the ideal stop and the full brake for scale."""
    kept = {(c, var): _kept(runs, (KIND, name(c, transition, speed, var), 0)) for c in CONTROLLERS for var in VARIANTS}
    full = _kept(runs, (FULL, name("pid", transition, speed, "known"), 0))
    data = {key: d for key, d in kept.items() if d is not None}
    if len(data) < len(kept) or full is None:
        return False
    road = registry.ROAD_SYSTEMS[name("pid", transition, speed, "known")]
    fig = new_figure(figsize=(11, 8.5))
    axes = fig.subplots(2, 2, sharex=True)
    for ax, var in zip(axes[0], VARIANTS):
        for c in CONTROLLERS:
            d = data[(c, var)]
            ax.plot(d["plant.distance"], d["plant.slip"], color=COLORS[c], lw=1.0, label=LABELS[c])
            ax.plot(d["plant.distance"], d["reference.slip_ref"], color=COLORS[c], lw=0.8, ls="--")
        ax.set_ylim(0, 1.02)
        ax.set_ylabel("slip λ (solid), reference λR (dashed)")
        ax.set_title(f"reference {'reads the road' if var == 'known' else 'keeps the initial road'}")
    ax = axes[1][0]
    for c in CONTROLLERS:
        d = data[(c, "known")]
        ax.plot(d["plant.distance"], d["plant.friction_coefficient"], color=COLORS[c], lw=1.0, label=LABELS[c])
    ax.plot(full["plant.distance"], full["plant.friction_coefficient"], color="grey", lw=1.0, label="full brake")
    ax.set_ylabel("friction coefficient μ (reference reads the road)")
    ax = axes[1][1]
    for c in CONTROLLERS:
        d = data[(c, "known")]
        ax.plot(d["plant.distance"], d["plant.vehicle_speed"], color=COLORS[c], lw=1.2, label=f"{LABELS[c]} car")
        ax.plot(d["plant.distance"], d["plant.wheel_speed"], color=COLORS[c], lw=0.7, ls=":")
    ax.plot(full["plant.distance"], full["plant.vehicle_speed"], color="grey", lw=1.2, label="full brake")
    _ideal_line(ax, road)
    ax.set_ylabel("car speed (solid), wheel speed (dotted) [m/s]")
    for ax in axes.flat:
        ax.axvline(road.jump, color="k", lw=0.8, ls="-.")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("distance travelled [m]")
    axes[0][0].legend(loc="upper right", fontsize=8)
    axes[1][1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{road.before} to {road.after} at {road.jump:g} m (dash-dotted), from {speed} km/h, "
                 f"noise seed 0")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def _ideal_line(ax, road) -> None:
    from ..engines.ideal import stop_for
    from ..scenario import road_scenario

    values = road_scenario(road)
    best = stop_for(values["plant"], values["road"])
    ax.plot(best.distance, best.speed, color="k", lw=1.2, ls="--", label=f"ideal stop (to {best.end_speed:g} m/s)")


def plot_utilisation(path: Path, rows: Sequence[Mapping[str, Any]]) -> bool:
    """The adhesion utilisation of every controller in every context, mean +- std over the seeds, and
    the full brake's (distance of the ideal over the full brake's)."""
    fig = new_figure(figsize=(11, 4.8))
    ax = fig.subplots()
    groups = [(t, v, var) for t, v in dict.fromkeys((r["transition"], r["speed"]) for r in rows) for var in VARIANTS]
    width = 0.8 / (len(CONTROLLERS) + 1)
    for i, c in enumerate(CONTROLLERS):
        vals = [next(r for r in rows if (r["transition"], r["speed"], r["variant"], r["controller"]) == (*g, c))
                for g in groups]
        ax.bar(np.arange(len(groups)) + i * width, [r["utilisation"] for r in vals], width,
               yerr=[r["utilisation_std"] for r in vals], color=COLORS[c], label=LABELS[c])
    full = [next(r for r in rows if (r["transition"], r["speed"]) == g[:2]) for g in groups]
    ax.bar(np.arange(len(groups)) + len(CONTROLLERS) * width,
           [r["ideal_distance"] / r["full_brake_distance"] for r in full], width, color="silver", label="full brake")
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{t}\n{v} km/h {var}" for t, v, var in groups], fontsize=8)
    ax.set_ylabel("adhesion utilisation (ideal distance / distance)")
    ax.set_ylim(0, 1.3)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.legend(ncol=5, fontsize=8, loc="upper center")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


# -- the section ---------------------------------------------------------------------------------------
COLUMNS = (("locked_runs", "locked runs", "{:d}"), ("peak_slip_after", "peak slip after", "{:.3f}"),
           ("recovery_time", "recovery [s]", "{:.3f}"), ("decel_before", "decel. before [m/s²]", "{:.2f}"),
           ("decel_after", "decel. after [m/s²]", "{:.2f}"), ("utilisation_before", "utilisation before", "{:.3f}"),
           ("utilisation_after", "utilisation after", "{:.3f}"), ("distance", "distance [m]", "{:.2f}"),
           ("gain_over_full_brake", "gain over full brake [m]", "{:+.2f}"),
           ("left_to_ideal", "left to ideal [m]", "{:+.2f}"), ("utilisation", "utilisation", "{:.3f}"))


def _fmt(row: Mapping[str, Any], key: str, form: str) -> str:
    x = row[key]
    if isinstance(x, float) and not math.isfinite(x):
        return "never" if key == "recovery_time" else "–"
    text = form.format(x)
    std = row.get(key + "_std")
    return f"{text} ± {form.format(std).lstrip('+')}" if key in ("distance", "utilisation") and std else text


def _labels(names: Sequence[str]) -> str:
    return ", ".join(LABELS[c] for c in names) or "none"


def fields(runs: Runs, s: Settings) -> dict[str, Any]:
    """What ``templates/roads.md`` needs: every number of the "Roads that change" section (``present``
    False when no mu-jump run is there, or none finished)."""
    rows = table(runs)
    if not rows or all(not math.isfinite(r["distance"]) for r in rows):
        return {"present": False}
    contexts_ = []
    for t, v in contexts(runs):
        road = registry.ROAD_SYSTEMS[name("pid", t, v, "known")]
        here = [r for r in rows if (r["transition"], r["speed"]) == (t, v)]
        found = {var: verdicts(runs, t, v, var) for var in VARIANTS}
        contexts_.append({
            "before": road.before, "after": road.after, "jump": road.jump, "speed": v,
            "rows": [[LABELS.get(r["controller"], "full brake"), r["variant"], *(_fmt(r, k, f) for k, _, f in COLUMNS)]
                     for r in here],
            "ideal": here[0]["ideal_distance"], "full": here[0]["full_brake_distance"],
            "above": [f"{LABELS.get(r['controller'], 'full brake')} {r['variant']}".replace(" -", "")
                      for r in here if r["utilisation"] > 1.0],
            "verdicts": [{"variant": var, "no_lock": _labels(found[var]["no_lock"]),
                          "fastest": _labels(found[var]["fastest"]) if found[var]["fastest"] else None,
                          "most": _labels(found[var]["most"])} for var in VARIANTS]})
    found_claims = claims(runs)
    return {
        "present": True, "systems": len(registry.ROAD_SYSTEMS), "seeds": s.seeds, "end": _metrics.JUMP_END_SPEED,
        "transitions": [f"{a} to {b}" for a, b in registry.TRANSITIONS], "speeds": list(registry.ROAD_SPEEDS),
        "header": ["controller", "reference"] + [label for _, label, _ in COLUMNS], "contexts": contexts_,
        "figures": [(f"road_{t}", f"{t.replace('-', ' to ')}, from {max(registry.ROAD_SPEEDS)} km/h")
                    for t in dict.fromkeys(t for t, _ in CONTEXTS)],
        "claims_n": found_claims[0][2],
        "claims": [{"key": key, "k": k, "n": n, "failed": failed} for key, k, n, failed in found_claims],
        "unity": 1.0,
    }
