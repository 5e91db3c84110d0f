"""The answers in words: the noise question and the trends of the gray-predictor grid, from the numbers."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from .analysis import Claim, grid_array, stats
from .config import (BAND, DEFAULT_H, DEFAULT_N, LABELS, MAIN_READING, NEAR_REFERENCE, NOISE_READINGS,
                     REF_SLIP, ROADS, columns, sigma)
from .experiment import Runs, Settings, prefix


def mean_std(runs: Runs, name: str, key: str, reading: str = MAIN_READING) -> tuple[float, float]:
    """Mean and std of ``key`` of system ``name`` over the seeds of ``reading``."""
    mean, std, _, _ = stats(runs.values(prefix(reading, name), key))
    return mean, std


def _claim_names(cs: Sequence[Claim]) -> str:
    return "; ".join(sorted({f"{c.claim} ({c.reference}" + (f", {LABELS.get(c.subject, c.subject)})"
                                                          if c.claim.startswith("all") else ")") for c in cs}))


def _noise_text(runs: Runs, fit: Mapping[str, Mapping[str, Any]], ev: Mapping[str, float],
                rel: Mapping[str, str]) -> str:
    """The answer to the noise question, from the numbers of :func:`noise_fit`."""
    parts = [f"*Fits the paper* = keeps every claim that holds without noise, and every system's steady-state "
             f"error within ±{NEAR_REFERENCE:g} (the paper: \"all controllers are capable of tracking the reference "
             "wheel slip satisfactorily\", stopping distances \"approximately the same\")."]
    for reading in NOISE_READINGS:
        if reading == "none":
            continue
        f = fit[reading]
        wc, wr = f["worst_system"].split("-")
        text = (f"**{reading}** (σ = {f['sigma']:.2g}, {100 * f['sigma'] / REF_SLIP:.1f} % of the reference {REF_SLIP:g}): "
                + ("fits" if f["fits"] else "does not fit") + "; ")
        text += (f"it breaks {_claim_names(f['flipped'])}" if f["flipped"] else "it changes no verdict")
        text += (f"; largest steady-state error {f['worst_late_error']:+.3f} ({LABELS[wc]} {wr}), mean stopping "
                 f"distances {f['distance_min']:.2f}-{f['distance_max']:.2f} m.")
        parts.append(text)
    smc_late = mean_std(runs, "smc-constant", "late_mean_error", "simulink")[0]
    if math.isfinite(smc_late) and smc_late < -NEAR_REFERENCE:
        parts.append(
            f"Why the sliding-mode controllers collapse under σ = {sigma('simulink'):.2g}: the nominal friction "
            "μ̂(λ) of their equivalent torque follows the sign of the noisy measured slip (the reasoning: "
            f"[FINDINGS.md]({rel.get('findings', 'FINDINGS.md')}#noise)), which is negative in "
            f"{100 * ev.get('simulink_gsmc_negative', math.nan):.0f} % of the GSMC's ABS samples (seed 0); the mean "
            f"torque falls to {ev.get('simulink_gsmc_torque', math.nan):.2f} N·m (vs "
            f"{ev.get('variance_gsmc_torque', math.nan):.2f} N·m with σ = {sigma(MAIN_READING):.4f}) and the slip "
            f"settles at {REF_SLIP + mean_std(runs, 'gsmc-constant', 'late_mean_error', 'simulink')[0]:.3f} instead of "
            f"{REF_SLIP:g}.")
    fits = [r for r in NOISE_READINGS if r != "none" and fit[r]["fits"]]
    if MAIN_READING in fits:
        step = NOISE_READINGS["simulink"][0]["noise_sample_time"]
        parts.append(f"**Answer**: the paper's description fits the reading {', '.join(fits)} — "
                     f"{NOISE_READINGS[MAIN_READING][1]} — and not the literal Simulink reading at the paper's "
                     f"{1e3 * step:g} ms step"
                     + (f", which contradicts the text (σ is {100 * sigma('simulink') / REF_SLIP:.0f} % of the "
                        "reference slip)." if not fit["simulink"]["fits"] else "."))
    elif fits:
        parts.append(f"**Answer**: readings that fit the paper's description: {', '.join(fits)}.")
    else:
        parts.append("**Answer**: no reading keeps every noise-free verdict; the one that changes least is "
                     + min((r for r in NOISE_READINGS if r != "none"), key=lambda r: len(fit[r]["flipped"])) + ".")
    parts.append(f"Full table: [`noise.md`]({rel.get('noise_md', '')}), [`noise.csv`]({rel.get('noise_csv', '')}).")
    return "\n\n".join(parts)


def _paired_cell_text(runs: Runs, both: tuple[int, int]) -> str:
    """The recommended cell against the paper's over the seeds of both (same noise per seed)."""
    if tuple(both) == (DEFAULT_H, DEFAULT_N):
        return "It is the paper's choice."
    parts = []
    for road in ROADS:
        pairs = []
        for key in ("slip_rms_error", "stopping_distance"):
            a = runs.by_seed(("gridbest", road), key)
            b = runs.by_seed(("griddefault", road), key)
            seeds = sorted(set(a) & set(b))
            d = [a[k] - b[k] for k in seeds]
            m, sd, k, _ = stats(d)
            if k == 0:
                break
            better = sum(1 for x in d if x < 0)
            pairs.append(f"{columns()[key][0]} {m:+.5f} ± {sd:.5f} {columns()[key][1].replace('-', '')}".rstrip()
                         + f" (smaller in {better}/{len(seeds)} seeds)")
        if pairs:
            parts.append(f"{road}: " + ", ".join(pairs))
    if not parts:
        return ""
    return ("Recommended minus paper's cell, paired over the same noise seeds: " + "; ".join(parts) + ". "
            "(The grid itself uses one noise realisation for every cell, so its cell-to-cell differences are "
            "paired too and much finer than the seed-to-seed spread of a single cell.)")


def _grid_text(runs: Runs, s: Settings, both: tuple[int, int]) -> str:
    """Trends of the H x n grid, measured: along H, along n, overshoot, stopping distance."""
    parts = []
    for road in ROADS:
        a = grid_array(runs, road, "slip_rms_error", s)
        if not np.isfinite(a).any() or a.shape[0] < 2 or a.shape[1] < 2:
            continue
        up_h = float(np.nanmean(a[:, -1] > a[:, 0]))
        up_n = float(np.nanmean(a[-1, :] > a[0, :]))
        ov = grid_array(runs, road, "overshoot", s)
        dist = grid_array(runs, road, "stopping_distance", s)
        tv = grid_array(runs, road, "torque_variation_rate", s)
        sd = stats(runs.values(("griddefault", road), "slip_rms_error"))[1]
        parts.append(
            f"*{road}*: the RMS error is larger at H = {s.grid_h[-1]} than at H = {s.grid_h[0]} for "
            f"{100 * up_h:.0f} % of the windows (mean over n {np.nanmean(a[:, 0]):.4f} → {np.nanmean(a[:, -1]):.4f}; "
            f"seed-to-seed std at the paper's cell {sd:.5f}) and smaller at n = {s.grid_n[-1]} than at n = "
            f"{s.grid_n[0]} for {100 * (1 - up_n):.0f} % of the step sizes; overshoot (mean over n) "
            f"{np.nanmean(ov[:, 0]):.4f} at H = {s.grid_h[0]} vs {np.nanmean(ov[:, -1]):.4f} at H = {s.grid_h[-1]}; "
            f"stopping distance {np.nanmin(dist):.3f}-{np.nanmax(dist):.3f} m over the whole grid "
            f"({100 * (np.nanmax(dist) - np.nanmin(dist)):.1f} cm); torque total variation "
            f"{np.nanmin(tv):.0f}-{np.nanmax(tv):.0f} N·m/s, largest at long horizons with short windows (the "
            "forecast extrapolates the noise).")
    if both[0] == min(s.grid_h):
        parts.append(
            f"The best step size is the shortest one in the grid (H = {both[0]}): the error grows with the forecast "
            "horizon. With H small λp ≈ λ and s = e + ep ≈ 2e, so the best GSMC is close to the SMC with half the "
            "boundary layer (see [why](#why)); in this simulation the gray forecast does not pay for itself.")
    ov_max = max(float(np.nanmax(grid_array(runs, r, "overshoot", s))) for r in ROADS)
    ov_small = max(float(np.nanmean(grid_array(runs, r, "overshoot", s)[:, 0])) for r in ROADS)
    ov_large = max(float(np.nanmean(grid_array(runs, r, "overshoot", s)[:, -1])) for r in ROADS)
    if ov_max < 0.1 * BAND:
        text = (f"The paper warns that a small H may cause overshoot: the overshoot stays below {ov_max:.4f} "
                f"everywhere (under a tenth of the ±{BAND:g} band), so it does not matter here. ")
    else:
        text = (f"The paper warns that a small H may cause overshoot: mean overshoot {ov_small:.4f} at H = "
                f"{s.grid_h[0]} vs {ov_large:.4f} at H = {s.grid_h[-1]}, largest {ov_max:.4f}. ")
    rt = [(float(np.nanmean(grid_array(runs, r, "reach_time", s)[:, 0])),
           float(np.nanmean(grid_array(runs, r, "reach_time", s)[:, -1]))) for r in ROADS]
    text += ("Its warning that a large H slows the response "
             + ("is borne out" if all(hi > lo for lo, hi in rt) else "is not borne out everywhere")
             + ": convergence time " + ", ".join(f"{r} {lo:.3f} s at H = {s.grid_h[0]} vs {hi:.3f} s at H = "
                                                 f"{s.grid_h[-1]}" for r, (lo, hi) in zip(ROADS, rt)) + ".")
    parts.append(text)
    parts.append("All differences are small against the physics: choose H and n for the chattering (torque "
                 "variation) and the noise rather than for the stopping distance.")
    return "\n\n".join(parts)

