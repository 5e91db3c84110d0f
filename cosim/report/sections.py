"""The analysis behind each section of REPORT.md: one function per section, returning the fields of its
template (``templates/<section>.md``). Every number the text shows is computed here (or is a constant of
:data:`.templates.CONSTANTS`); the words are in the templates.
"""
from __future__ import annotations

import math
import os
from collections import defaultdict
from typing import Any, Mapping

import numpy as np

from plant.friction import IntecoPolynomial

from ..metrics import SETTLING_BAND
from .analysis import (ABS_PHASE_KEYS, COMPARISONS, DISTANCE_GROUPS, Claim, cell, claims, grid_array, mean_std,
                       stats, v_eps_evidence)
from .config import (DEFAULT_H, DEFAULT_N, FAITHFUL, GAUSS_SEIDEL, LABELS, MAIN_READING, NEAR_REFERENCE,
                     NOISE_READINGS, PROBE_ROADS, READINGS, REF_SLIP, REFERENCES, ROADS, columns, sigma)
from .context import Context
from .tables import claims_markdown, metrics_fields, robustness_markdown
from .templates import param

Fields = dict[str, Any]


def nan_default(values: Mapping[str, float]) -> defaultdict[str, float]:
    """``values`` where a missing number reads as NaN (shown as "nan", which the tests refuse)."""
    return defaultdict(lambda: math.nan, values)


def mean_pm_std(report: Context, name: str, key: str, reading: str = MAIN_READING) -> str:
    """"mean ± std" of ``key`` of system ``name`` in the metric's format ("never" if undefined)."""
    mean, std = mean_std(report.runs, name, key, reading)
    f = columns()[key][2].replace("+", "")
    if not math.isfinite(mean):
        return "never"
    return f"{f.format(mean)} ± {f.format(std)}"


def holds(claim: Claim | None) -> bool:
    """Whether ``claim`` was found and holds."""
    return bool(claim and claim.holds)


def header_fields(report: Context) -> Fields:
    timing = report.timing
    return {"runs": timing.get("runs", 0), "workers": timing.get("workers", 1),
            "simulation_time": timing.get("simulation", math.nan), "total_time": timing.get("total", math.nan),
            "folder": os.path.dirname(report.links.get("metrics_md", "report/x")),
            "failures": len(report.runs.failures)}


def setup_fields(report: Context) -> Fields:
    return {"seeds": report.seeds, "noise": NOISE_READINGS[MAIN_READING][1], "sigma": sigma(MAIN_READING)}


def summary_fields(report: Context) -> Fields:
    comparisons = [c for text, _, better, worse, _, _ in COMPARISONS for ref in REFERENCES
                   if (c := report.claim(text, ref, f"{better}/{worse}"))]
    distance_claims = [c for group, _ in DISTANCE_GROUPS for ref in REFERENCES
                       if (c := report.claim(f"stopping distances about the same ({group})", ref, group))]
    distances = report.distances.values()
    return {"comparisons": [{"claim": c, "measured": c.result.split("; difference")[0]} for c in comparisons],
            "distance_claims": [{"claim": c, "measured": c.result.split("; locked")[0]} for c in distance_claims],
            "tracking": report.tracking, "tracking_ok": report.tracking_ok,
            "tracking_holds": len(report.tracking_ok) == len(report.tracking),
            "locked_distance": report.locked_distance, "shortest_distance": min(distances),
            "longest_distance": max(distances), "verdicts": len(report.robustness),
            "steady_verdicts": sum(1 for row in report.robustness if not row.flips())}


def figures_fields(report: Context) -> Fields:
    speeds = [p.speed for p in report.peaks if p.speed is not None]
    return {"peaks": report.peaks, "lowest_speed": min(speeds), "highest_speed": max(speeds),
            "seeds": report.seeds}


def metrics_section_fields(report: Context) -> Fields:
    return metrics_fields(report.runs, report.settings, level=2)


def claims_fields(report: Context) -> Fields:
    return {"claims_table": claims_markdown(report.claims)}


def why_gpid_fields(report: Context) -> Fields:
    # the gray forecast near the reference acts as a derivative of gain Kp (H + (n - 1)/2) Ts
    gray_gain = param("gpid", "Kp") * (DEFAULT_H + (DEFAULT_N - 1) / 2) * param("gpid", "Ts")
    return {"evidence": nan_default(report.evidence),
            "converges_faster": holds(report.claim("GPID converges faster than PID", "constant", "gpid/pid")),
            "fluctuates_less": holds(report.claim("GPID fluctuates less than PID", "constant", "gpid/pid")),
            "reach_gpid": mean_pm_std(report, "gpid-constant", "reach_time"),
            "reach_pid": mean_pm_std(report, "pid-constant", "reach_time"),
            "gray_gain": gray_gain,
            "variation_pid": mean_std(report.runs, "pid-constant", "torque_variation_rate")[0],
            "variation_gpid": mean_std(report.runs, "gpid-constant", "torque_variation_rate")[0],
            "noiseless_pid": mean_std(report.runs, "pid-constant", "late_std", "none")[0],
            "noiseless_gpid": mean_std(report.runs, "gpid-constant", "late_std", "none")[0]}


def why_gsmc_fields(report: Context) -> Fields:
    text = "GSMC has less steady-state error than SMC"
    control = report.control.get("constant", {})
    constant_holds = holds(report.claim(text, "constant", "gsmc/smc"))
    return {"evidence": nan_default(report.evidence), "constant_holds": constant_holds,
            "velocity_holds": holds(report.claim(text, "velocity", "gsmc/smc")),
            "reach_smc": mean_pm_std(report, "smc-constant", "reach_time"),
            "control_seeds": report.settings.control_seeds, "constant": nan_default(control),
            "velocity": nan_default(report.control.get("velocity", {})),
            # the claim holds but the SMC with half its boundary layer (nearly) matches the GSMC
            "halving_does_as_much": constant_holds and control.get("smc_half_delta.late_mean_error", math.inf)
            <= 1.5 * control.get("gsmc.late_mean_error", 0.0) + 1e-4}


def why_distances_fields(report: Context) -> Fields:
    groups = {g: report.claim(f"stopping distances about the same ({g})", "constant", g)
              for g in ("all four", "PID, GPID", "SMC, GSMC")}
    found = all(groups.values())
    spread = {g: c.numbers["spread"] if c else None for g, c in groups.items()}
    return {"evidence": nan_default(report.evidence), "spread_all": spread["all four"] if found else None,
            "spread_pid": spread["PID, GPID"], "spread_smc": spread["SMC, GSMC"],
            "all_within": holds(groups["all four"])}


def why_tracking_fields(report: Context) -> Fields:
    bands = [(LABELS[c.subject], c.numbers["error_p90"]) for c in report.tracking]
    return {"tracking_ok": report.tracking_ok, "bands": bands, "widest_band": max(b for _, b in bands)}


def algorithm_fields(report: Context) -> Fields:
    seeds = report.settings.algorithm_seeds
    if not seeds:
        return {"seeds": 0}
    gauss_seidel = {(c.claim, c.reference, c.subject): c for c in claims(report.runs, report.settings, GAUSS_SEIDEL)}
    both = [(c, g) for c in report.claims if (g := gauss_seidel.get((c.claim, c.reference, c.subject))) is not None]
    return {"seeds": seeds, "same": sum(c.verdict == g.verdict for c, g in both),
            "rows": [{"jacobi": c, "gauss_seidel": g, "measured": g.result.split("; difference")[0]}
                     for c, g in both]}


def claim_names(claims_: list[Claim]) -> list[str]:
    """The distinct names of ``claims_``, sorted: "claim (reference)", per controller "claim (reference, PID)"."""
    return sorted({f"{c.claim} ({c.reference}" + (f", {LABELS.get(c.subject, c.subject)})"
                                                  if c.claim.startswith("all") else ")") for c in claims_})


def noise_fields(report: Context) -> Fields:
    fits = report.noise_fits
    readings = []
    for name, (_, description) in NOISE_READINGS.items():
        f = fits[name]
        controller, reference = f["worst_system"].split("-")
        readings.append({"name": name, "description": description, "sigma": f["sigma"], "held": f["held"],
                         "total": f["total"], "flipped": claim_names(f["flipped"]),
                         "worst_error": f["worst_late_error"], "worst_system": f"{LABELS[controller]} {reference}",
                         "distance_min": f["distance_min"], "distance_max": f["distance_max"], "fits": f["fits"]})
    smc_late = mean_std(report.runs, "smc-constant", "late_mean_error", "simulink")[0]
    noisy = [r for r in NOISE_READINGS if r != "none"]
    return {"evidence": nan_default(report.evidence), "readings": readings,
            "noise_seeds": report.settings.noise_seeds,
            "smc_collapses": math.isfinite(smc_late) and smc_late < -NEAR_REFERENCE,
            "simulink_sigma": sigma("simulink"), "main_sigma": sigma(MAIN_READING),
            "gsmc_simulink_slip": REF_SLIP + mean_std(report.runs, "gsmc-constant", "late_mean_error", "simulink")[0],
            "main_reading": MAIN_READING, "main_description": NOISE_READINGS[MAIN_READING][1],
            "fitting": [r for r in noisy if fits[r]["fits"]], "simulink_fits": fits["simulink"]["fits"],
            "simulink_step": NOISE_READINGS["simulink"][0]["noise_sample_time"],
            "least_changed": min(noisy, key=lambda r: len(fits[r]["flipped"]))}


def robustness_fields(report: Context) -> Fields:
    rows, s = report.robustness, report.settings
    # the noise readings that miss the paper's description and are columns of the table (the main one is
    # the default column)
    unfit = tuple(r for r in NOISE_READINGS if r != "none" and r in READINGS and not report.noise_fits[r]["fits"])
    return {"robust_seeds": s.robust_seeds, "algorithm_seeds": s.algorithm_seeds,
            "noise_seeds": s.noise_seeds, "readings": list(READINGS.values()), "faithful": READINGS[FAITHFUL].label,
            "table": robustness_markdown(rows), "rows": rows,
            "same": [row for row in rows if not row.flips()],
            "unfit": [READINGS[r].label for r in unfit],
            "same_but_noise": [row for row in rows if row.flips() and all(r in unfit for r in row.flips())],
            "flips": [row for row in rows if row.flips()],
            "reading_labels": {name: r.label for name, r in READINGS.items()}}


def standstill_fields(report: Context) -> Fields:
    evidence = nan_default(v_eps_evidence(report.runs, report.settings))
    fields: Fields = {"robust_seeds": report.settings.robust_seeds, "evidence": evidence,
                      "compared": math.isfinite(evidence["stopping_time.max_diff"])}
    if fields["compared"]:
        abs_keys = [k for k in ABS_PHASE_KEYS if not k.endswith("low_speed")]
        worst = max(abs_keys, key=lambda k: evidence[f"{k}.max_diff"] if math.isfinite(evidence[f"{k}.max_diff"])
                    else -1.0)
        fields.update(pairs=int(evidence["pairs"]), abs_labels=[columns()[k][0] for k in abs_keys],
                      worst_difference=evidence[f"{worst}.max_diff"], worst_label=columns()[worst][0],
                      changed=[row for row in report.robustness if "v_eps" in row.flips()])
    return fields


def grid_intro_fields(report: Context) -> Fields:
    s = report.settings
    snow_time = stats(report.runs.values(("griddefault", "snow"), "stopping_time"))[0]
    probes = []
    for road in PROBE_ROADS:
        o = report.runs.outcomes.get(("probe", road, 0))
        metrics = o.metrics if o and o.metrics else None
        probes.append({"road": road, "metrics": metrics,
                       "time_ratio": metrics["stopping_time"] / max(snow_time, 1e-9) if metrics else math.nan})
    return {"grid_h": s.grid_h, "grid_n": s.grid_n, "probes": probes, "probed": s.probes,
            "highest_mu": max(p.mu for p in report.peaks),
            "roads": [{"name": road, "label": label, "system": system} for road, (label, system, _) in ROADS.items()]}


def grid_table_fields(report: Context) -> Fields:
    runs, s = report.runs, report.settings
    rows = []
    for road in ROADS:
        rms = grid_array(runs, road, "slip_rms_error", s)
        if not np.isfinite(rms).any():
            continue
        distance = grid_array(runs, road, "stopping_distance", s)
        overshoot = grid_array(runs, road, "overshoot", s)
        variation = grid_array(runs, road, "torque_variation_rate", s)
        paper = cell(runs, road, DEFAULT_H, DEFAULT_N)
        best = report.best_cells.get(road)
        best_cell = cell(runs, road, *best) if best else None
        rows.append({
            "road": road, "best": best, "best_rms": best_cell["slip_rms_error"] if best_cell else None,
            "paper_rms": paper["slip_rms_error"] if paper else None,
            "rms_min": np.nanmin(rms), "rms_max": np.nanmax(rms),
            "seed_std_rms": stats(runs.values(("griddefault", road), "slip_rms_error"))[1],
            "rms_first_h": float(np.nanmean(rms[:, 0])), "rms_last_h": float(np.nanmean(rms[:, -1])),
            "distance_min": np.nanmin(distance), "distance_max": np.nanmax(distance),
            "seed_std_distance": stats(runs.values(("griddefault", road), "stopping_distance"))[1],
            "overshoot_min": np.nanmin(overshoot), "overshoot_max": np.nanmax(overshoot),
            "variation_min": np.nanmin(variation), "variation_max": np.nanmax(variation)})
    return {"roads": rows, "heat_maps": list(ROADS), "grid_seeds": s.grid_seeds,
            "grid_h": s.grid_h}


def paired_cells(report: Context, best: tuple[int, int]) -> list[Fields]:
    """Per road the recommended cell minus the paper's, paired over the seeds of both (same noise per seed)."""
    roads = []
    for road in ROADS:
        pairs = []
        for key in ("slip_rms_error", "stopping_distance"):
            a = report.runs.by_seed(("gridbest", road), key)
            b = report.runs.by_seed(("griddefault", road), key)
            seeds = sorted(set(a) & set(b))
            differences = [a[k] - b[k] for k in seeds]
            mean, std, finite, _ = stats(differences)
            if finite == 0:
                break
            label, unit, _ = columns()[key]
            pairs.append({"label": label, "unit": unit.replace("-", ""), "mean": mean, "std": std,
                          "smaller": sum(1 for x in differences if x < 0), "seeds": len(seeds)})
        if pairs:
            roads.append({"road": road, "pairs": pairs})
    return roads


def grid_trends(report: Context) -> list[Fields]:
    """Per road the trends of the H x n grid: along H, along n, overshoot, stopping distance, torque."""
    runs, s = report.runs, report.settings
    trends = []
    for road in ROADS:
        rms = grid_array(runs, road, "slip_rms_error", s)
        if not np.isfinite(rms).any() or rms.shape[0] < 2 or rms.shape[1] < 2:
            continue
        overshoot = grid_array(runs, road, "overshoot", s)
        distance = grid_array(runs, road, "stopping_distance", s)
        variation = grid_array(runs, road, "torque_variation_rate", s)
        trends.append({
            "road": road, "larger_at_long_h": float(np.nanmean(rms[:, -1] > rms[:, 0])),
            "smaller_at_long_n": 1 - float(np.nanmean(rms[-1, :] > rms[0, :])),
            "rms_first_h": np.nanmean(rms[:, 0]), "rms_last_h": np.nanmean(rms[:, -1]),
            "seed_std": stats(runs.values(("griddefault", road), "slip_rms_error"))[1],
            "overshoot_first_h": np.nanmean(overshoot[:, 0]), "overshoot_last_h": np.nanmean(overshoot[:, -1]),
            "distance_min": np.nanmin(distance), "distance_max": np.nanmax(distance),
            "variation_min": np.nanmin(variation), "variation_max": np.nanmax(variation)})
    return trends


def grid_recommendation_fields(report: Context) -> Fields:
    runs, s = report.runs, report.settings
    fields: Fields = {"best": report.best_cells.get("both"), "csv_roads": list(ROADS)}
    if not fields["best"]:
        return fields
    best = fields["best"]
    gains = []
    for road in ("dry", "snow"):
        paper, recommended = cell(runs, road, DEFAULT_H, DEFAULT_N), cell(runs, road, *best)
        if paper and recommended:
            gains.append({"road": road,
                          "rms_ratio": recommended["slip_rms_error"] / paper["slip_rms_error"] - 1,
                          "distance": recommended["stopping_distance"] - paper["stopping_distance"],
                          "variation": recommended["torque_variation_rate"] - paper["torque_variation_rate"]})
    overshoot = {road: grid_array(runs, road, "overshoot", s) for road in ROADS}
    overshoot_max = max(float(np.nanmax(a)) for a in overshoot.values())
    reach = {road: grid_array(runs, road, "reach_time", s) for road in ROADS}
    times = {road: (float(np.nanmean(a[:, 0])), float(np.nanmean(a[:, -1]))) for road, a in reach.items()}
    fields.update(
        gains=gains, paper_cell=(DEFAULT_H, DEFAULT_N), grid_h=s.grid_h, grid_n=s.grid_n,
        paired=[] if tuple(best) == (DEFAULT_H, DEFAULT_N) else paired_cells(report, best),
        trends=grid_trends(report), overshoot_max=overshoot_max,
        # under a tenth of the settling band, the overshoot the paper warns of does not matter
        overshoot_negligible=overshoot_max < 0.1 * SETTLING_BAND,
        overshoot_short=max(float(np.nanmean(a[:, 0])) for a in overshoot.values()),
        overshoot_long=max(float(np.nanmean(a[:, -1])) for a in overshoot.values()),
        convergence=[{"road": road, "short": short, "long": long} for road, (short, long) in times.items()],
        slower_everywhere=all(long > short for short, long in times.values()))
    return fields


def odd_things_fields(report: Context) -> Fields:
    mu = IntecoPolynomial().mu
    return {"evidence": nan_default(report.evidence), "inteco": report.peaks[0],
            "locked_distance": report.locked_distance, "shortest_distance": min(report.distances.values()),
            "mu_locked": mu(1.0), "mu_reference": mu(REF_SLIP)}


def files_fields(report: Context) -> Fields:
    return {}


def roads_fields(ctx: Context) -> dict[str, Any]:
    """"Roads that change": the mu-jump systems (:func:`cosim.report.roads.fields`)."""
    from .roads import fields

    return fields(ctx.runs, ctx.settings)
