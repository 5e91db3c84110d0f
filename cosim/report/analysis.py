"""The report's judgement: statistics over seeds, the paper's claims with verdicts, the noise
question, the gray-predictor grid and the numbers from the seed-0 recordings behind the explanations."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from controllers.parameters import V_MIN

from .. import metrics as _metrics
from ..metrics import SETTLING_BAND, TRANSIENT
from .config import (CONSISTENT, CONTROLLERS, DISTANCE_TOLERANCE, LABELS, LOCKED, MAIN_READING,
                     NEAR_REFERENCE, NOISE_READINGS, READINGS, REFERENCES, ROADS, SYSTEM_NAMES, TRACK_FRACTION,
                     V_EPS, columns, sigma)
from .experiment import Runs, Settings, prefix, with_defaults

def stats(values: Iterable[float]) -> tuple[float, float, int, int]:
    """(mean, std, number of finite values, number of values); std with ddof 1 (0 for one value)."""
    v = np.asarray(list(values), dtype=float)
    finite = v[np.isfinite(v)]
    if len(finite) == 0:
        return math.nan, math.nan, 0, len(v)
    std = float(np.std(finite, ddof=1)) if len(finite) > 1 else 0.0
    return float(np.mean(finite)), std, len(finite), len(v)


def mean_std(runs: Runs, name: str, key: str, reading: str = MAIN_READING) -> tuple[float, float]:
    """Mean and std of ``key`` of system ``name`` over the seeds of ``reading``."""
    mean, std, _, _ = stats(runs.values(prefix(reading, name), key))
    return mean, std


def fmt_stats(key: str, values: Iterable[float], cols: Mapping[str, tuple[str, str, str]] | None = None) -> str:
    """"mean +- std" in the metric's format; "never" if no value is finite; "(k/N)" if some are not."""
    fmt = (cols or columns())[key][2]
    mean, std, k, n = stats(values)
    if k == 0:
        return "never" if key in ("settling_time", "reach_time") else "n/a"
    text = f"{fmt.format(mean)} ± {fmt.replace('+', '').format(std)}"
    return text if k == n else f"{text} ({k}/{n})"


@dataclass
class Claim:
    claim: str
    reference: str
    measure: str
    result: str
    consistency: str
    verdict: str
    numbers: dict[str, float] = field(default_factory=dict)
    subject: str = ""          # what the claim is about, e.g. "gpid/pid" or a controller: with claim
                               # and reference it identifies the claim across noise readings

    @property
    def holds(self) -> bool:
        return self.verdict == "holds"

    @property
    def label(self) -> str:
        """The claim's name; the tracking claim, one per controller, with the controller's label."""
        return claim_label(self.claim, self.subject)


def claim_label(claim: str, subject: str) -> str:
    return claim + (f" ({LABELS[subject]})" if claim.startswith("all controllers") else "")


def _paired(runs: Runs, key: str, better: str, worse: str, ref: str, reading: str = MAIN_READING,
            transform: Callable[[float], float] = lambda v: v, nan_as: float = math.inf) -> dict[str, float]:
    """Paired comparison over the seeds of transform(metric) of ``better`` and ``worse`` (claimed:
    better < worse); a NaN metric (never converged) counts as ``nan_as``."""
    va = runs.by_seed(prefix(reading, f"{better}-{ref}"), key)
    vb = runs.by_seed(prefix(reading, f"{worse}-{ref}"), key)
    seeds = sorted(set(va) & set(vb))
    xa = np.array([transform(va[k]) if math.isfinite(va[k]) else nan_as for k in seeds], dtype=float)
    xb = np.array([transform(vb[k]) if math.isfinite(vb[k]) else nan_as for k in seeds], dtype=float)
    with np.errstate(invalid="ignore"):
        d = xa - xb
    ma, sa, ka, _ = stats(xa)
    mb, sb, kb, _ = stats(xb)
    md, sd, _, _ = stats(d)
    return dict(mean_a=ma, std_a=sa, finite_a=ka, mean_b=mb, std_b=sb, finite_b=kb, mean_diff=md, std_diff=sd,
                rel_diff=md / mb if math.isfinite(md) and math.isfinite(mb) and mb != 0 else math.nan,
                frac_holds=float(np.mean(xa < xb)) if seeds else math.nan,
                frac_opposite=float(np.mean(xa > xb)) if seeds else math.nan, seeds=len(seeds))


def _verdict(p: Mapping[str, float]) -> str:
    if p["frac_holds"] >= CONSISTENT:
        return "holds"
    if p["frac_opposite"] >= CONSISTENT:
        return "does not hold (the opposite holds)"
    return "does not hold (no consistent difference)"


def _val(mean: float, std: float, finite: int, n: int, fmt: str) -> str:
    if finite == 0:
        return "never"
    text = f"{fmt.format(mean)} ± {fmt.format(std)}"
    return text if finite == n else f"{text} (never in {n - finite}/{n})"


def _compare(runs: Runs, reading: str, text: str, key: str, better: str, worse: str, ref: str,
             transform: Callable[[float], float] = lambda v: v, measure: str | None = None) -> Claim:
    """The claim "``better`` has a smaller ``key`` than ``worse``", paired over the seeds."""
    cols = columns()
    p = _paired(runs, key, better, worse, ref, reading, transform)
    f = cols[key][2].replace("+", "")
    unit = cols[key][1] if cols[key][1] != "-" else ""
    n = int(p["seeds"])
    rel = f" ({100 * p['rel_diff']:+.0f} %)" if math.isfinite(p["rel_diff"]) else ""
    diff = (f"difference {f.format(p['mean_diff'])} ± {f.format(p['std_diff'])}{rel}"
            if math.isfinite(p["mean_diff"]) else "")
    result = (f"{LABELS[better]} {_val(p['mean_a'], p['std_a'], int(p['finite_a']), n, f)} vs "
              f"{LABELS[worse]} {_val(p['mean_b'], p['std_b'], int(p['finite_b']), n, f)}{' ' + unit if unit else ''}; "
              f"{diff}").rstrip("; ")
    holds = round(p["frac_holds"] * n) if math.isfinite(p["frac_holds"]) else 0    # NaN: no seed paired
    return Claim(text, ref, measure or f"{cols[key][0]} [{cols[key][1]}]", result,
                 f"{LABELS[better]} < {LABELS[worse]} in {holds}/{n} seeds",
                 _verdict(p), p, f"{better}/{worse}")


#: The paper's comparative claims: (claim, metric, better, worse, transform of the metric, measure).
COMPARISONS: tuple[tuple[str, str, str, str, Callable[[float], float], str | None], ...] = (
    ("GPID converges faster than PID", "reach_time", "gpid", "pid", float, None),
    ("GPID overshoots less than PID", "transient_overshoot", "gpid", "pid", float, None),
    ("GPID overshoots less than PID (whole ABS phase)", "overshoot", "gpid", "pid", float, None),
    ("GPID fluctuates less than PID", "late_std", "gpid", "pid", float, None),
    ("GSMC has less steady-state error than SMC", "late_mean_error", "gsmc", "smc", abs,
     "|steady-state error| = |mean e| over the 2nd half of ABS on [-]"),
)
#: The groups of the "stopping distances about the same" claim.
DISTANCE_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("PID, GPID", ("pid", "gpid")), ("SMC, GSMC", ("smc", "gsmc")), ("all four", CONTROLLERS))


def _distance_claim(runs: Runs, reading: str, ref: str, group: str, members: Sequence[str],
                    locked: float) -> Claim:
    """The stopping distances of ``members`` within DISTANCE_TOLERANCE of each other."""
    means = {c: stats(runs.values(prefix(reading, f"{c}-{ref}"), "stopping_distance"))[0] for c in members}
    spread = (max(means.values()) - min(means.values())) / min(means.values())
    seeds = [runs.by_seed(prefix(reading, f"{c}-{ref}"), "stopping_distance") for c in members]
    common = sorted(set.intersection(*(set(x) for x in seeds)))
    per_seed = [(max(x[k] for x in seeds) - min(x[k] for x in seeds)) / min(x[k] for x in seeds) for k in common]
    ok = sum(1 for v in per_seed if v <= DISTANCE_TOLERANCE)
    ps_mean, ps_std, _, _ = stats(per_seed)
    lo, hi = min(means, key=lambda c: means[c]), max(means, key=lambda c: means[c])
    return Claim(
        f"stopping distances about the same ({group})", ref,
        f"spread (max - min) / min of the mean stopping distances (criterion <= {100 * DISTANCE_TOLERANCE:g} %)",
        f"{100 * spread:.2f} %: {LABELS[lo]} {means[lo]:.3f} m to {LABELS[hi]} {means[hi]:.3f} m "
        f"(per seed {100 * ps_mean:.2f} ± {100 * ps_std:.2f} %); locked wheel {locked:.3f} m",
        f"within {100 * DISTANCE_TOLERANCE:g} % in {ok}/{len(common)} seeds",
        "holds" if spread <= DISTANCE_TOLERANCE and ok >= CONSISTENT * len(common) else "does not hold",
        {"spread": spread, "per_seed_mean": ps_mean, "per_seed_std": ps_std, "locked": locked,
         "seeds_ok": ok, "seeds": len(common),
         **{f"mean_{c}": v for c, v in means.items()}}, group)


def _tracking_claim(runs: Runs, reading: str, c: str) -> Claim:
    """Controller ``c`` tracks the velocity-dependent reference (TRACK_FRACTION of the time in the band)."""
    pre = prefix(reading, f"{c}-velocity")
    vals = runs.values(pre, "tracking_fraction")
    mean, std, _, n = stats(vals)
    p90, p90s, _, _ = stats(runs.values(pre, "error_p90"))
    lock, _, _, _ = stats(runs.values(pre, "max_slip_active"))
    ok = sum(1 for v in vals if math.isfinite(v) and v >= TRACK_FRACTION)
    return Claim(
        "all controllers track the velocity-dependent reference", "velocity",
        f"fraction of the ABS-on time after {TRANSIENT:g} s with |e| <= {SETTLING_BAND:g} "
        f"(criterion >= {TRACK_FRACTION:g})",
        f"{LABELS[c]} {mean:.3f} ± {std:.3f}; 90 % of that time within ±{p90:.4f} ± {p90s:.4f}; "
        f"largest slip while ABS on {lock:.3f}",
        f"criterion met in {ok}/{n} seeds",
        "holds" if math.isfinite(mean) and mean >= TRACK_FRACTION and ok >= CONSISTENT * n else "does not hold",
        {"mean": mean, "std": std, "error_p90": p90, "error_p90_std": p90s, "seeds_ok": ok, "seeds": n,
         "max_slip": lock}, c)


def claims(runs: Runs, s: Settings, reading: str = MAIN_READING) -> list[Claim]:
    """The paper's claims measured under noise ``reading`` (criteria: the constants of config)."""
    out = [_compare(runs, reading, text, key, better, worse, ref, transform, measure)
           for ref in REFERENCES for text, key, better, worse, transform, measure in COMPARISONS]
    locked = stats(runs.values((LOCKED,), "stopping_distance"))[0]
    out += [_distance_claim(runs, reading, ref, group, members, locked)
            for ref in REFERENCES for group, members in DISTANCE_GROUPS]
    out += [_tracking_claim(runs, reading, c) for c in CONTROLLERS]
    return out


def find_claim(cl: Sequence[Claim], claim_text: str, ref: str, subject: str | None = None) -> Claim | None:
    """The claim ``claim_text`` for reference ``ref`` (and ``subject``) in ``cl``, or None."""
    for c in cl:
        if c.claim == claim_text and c.reference == ref and (subject is None or c.subject == subject):
            return c
    return None


def control_experiment(runs: Runs) -> dict[str, dict[str, float]]:
    """SMC with delta / 2 next to SMC and GSMC over the control seeds, per reference: mean of
    |steady-state error|, convergence time and slip RMS error."""
    res: dict[str, dict[str, float]] = {}
    for ref in REFERENCES:
        seeds = set(runs.by_seed(("control", f"smc-{ref}"), "late_mean_error"))
        row: dict[str, float] = {}
        for label, pre in (("smc", ("main", f"smc-{ref}")), ("smc_half_delta", ("control", f"smc-{ref}")),
                           ("gsmc", ("main", f"gsmc-{ref}"))):
            for key, tf in (("late_mean_error", abs), ("reach_time", float), ("slip_rms_error", float)):
                vals = [tf(v) for k, v in runs.by_seed(pre, key).items() if k in seeds]
                m, sd, _, _ = stats(vals)
                row[f"{label}.{key}"], row[f"{label}.{key}.std"] = m, sd
        res[ref] = row
    return res


def noise_fit(runs: Runs, s: Settings) -> dict[str, dict[str, Any]]:
    """Per reading: claims that hold without noise but not under the reading, the largest
    |steady-state error| and the range of mean stopping distances over the eight systems."""
    base = {(c.claim, c.reference, c.subject): c for c in claims(runs, s, "none")}
    out: dict[str, dict[str, Any]] = {}
    for reading in NOISE_READINGS:
        cl = claims(runs, s, reading)
        flipped = [c for c in cl if base[(c.claim, c.reference, c.subject)].holds and not c.holds]
        gained = [c for c in cl if not base[(c.claim, c.reference, c.subject)].holds and c.holds]
        late = {n: stats(runs.values(prefix(reading, n), "late_mean_error"))[0] for n in SYSTEM_NAMES}
        dist = {n: stats(runs.values(prefix(reading, n), "stopping_distance"))[0] for n in SYSTEM_NAMES}
        worst = max(late, key=lambda n: abs(late[n]))
        out[reading] = {
            "sigma": sigma(reading), "claims": cl, "flipped": flipped, "gained": gained,
            "held": sum(c.holds for c in cl), "total": len(cl),
            "worst_system": worst, "worst_late_error": late[worst],
            "near_reference": all(abs(v) <= NEAR_REFERENCE for v in late.values()),
            "distance_min": min(dist.values()), "distance_max": max(dist.values()),
            "fits": not flipped and all(abs(v) <= NEAR_REFERENCE for v in late.values()),
        }
    return out


def recommend(runs: Runs, s: Settings) -> dict[str, tuple[int, int]]:
    """Per road the (H, n) of least slip RMS error; under "both" the cell whose larger ratio to the
    two roads' best RMS errors is least."""
    out: dict[str, tuple[int, int]] = {}
    rel = []
    for road in ROADS:
        a = grid_array(runs, road, "slip_rms_error", s)
        if not np.isfinite(a).any():
            continue
        i, j = np.unravel_index(np.nanargmin(a), a.shape)
        out[road] = (s.grid_h[j], s.grid_n[i])
        rel.append(a / np.nanmin(a))
    if len(rel) == len(ROADS):
        worst = np.max(np.stack(rel), axis=0)
        if np.isfinite(worst).any():
            i, j = np.unravel_index(np.nanargmin(worst), worst.shape)
            out["both"] = (s.grid_h[j], s.grid_n[i])
    return out


def grid_array(runs: Runs, road: str, key: str, s: Settings) -> np.ndarray:
    """values[n index, H index] of ``key`` over the grid of ``road``."""
    a = np.full((len(s.grid_n), len(s.grid_h)), math.nan)
    for i, n in enumerate(s.grid_n):
        for j, h in enumerate(s.grid_h):
            o = runs.outcomes.get(("grid", road, h, n))
            if o and o.metrics:
                a[i, j] = o.metrics[key]
    return a


def cell(runs: Runs, road: str, h: int, n: int) -> dict[str, float] | None:
    o = runs.outcomes.get(("grid", road, h, n))
    return o.metrics if o and o.metrics else None


#: Windows of the seed-0 evidence: the gray forecast's lead over the start of braking [s], the speeds
#: above and below which the fluctuation is compared [m/s], the slip the SMC's approach is timed to
#: and the slip that counts as a locked wheel after the switch-off [-].
LEAD_WINDOW = 0.05
FAST_SPEED, SLOW_SPEED = 12.0, 6.0
APPROACH_SLIP = 0.15
LOCK_SLIP = _metrics.LOCK_SLIP          # the slip of a locked wheel, one value for the report and the metrics


def _window(d: np.ndarray, mask: np.ndarray, name: str, fn=np.mean) -> float:
    return float(fn(d[name][mask])) if mask.any() else math.nan


def _pid_evidence(name: str, d: np.ndarray) -> dict[str, float]:
    """Fluctuation at high and low speed, share of the torque at a limit (PID or GPID, seed 0)."""
    a = d["controller.abs_active"].astype(bool)
    e = d["plant.slip"] - d["reference.slip_ref"]
    v = d["plant.vehicle_speed"]
    fast, slow = a & (v > FAST_SPEED) & (d["time"] > TRANSIENT), a & (v < SLOW_SPEED)
    tb = d["controller.brake_torque"][a]
    return {f"{name}_std_fast": float(np.std(e[fast])) if fast.any() else math.nan,
            f"{name}_std_slow": float(np.std(e[slow])) if slow.any() else math.nan,
            f"{name}_torque_extreme": float(np.mean((tb <= 1e-9) | (tb >= tb.max() - 1e-9))) if len(tb) else math.nan}


def _stop_evidence(pid: np.ndarray) -> dict[str, float]:
    """The PID run's crawl below V_EPS and how fast the wheel locks after the ABS switches off."""
    ev: dict[str, float] = {}
    v, t, x = pid["plant.vehicle_speed"], pid["time"], pid["plant.distance"]
    end = _metrics.stop_row(pid)
    slow = np.flatnonzero(v < V_EPS)
    if len(slow):
        ev["crawl_time"] = float(t[end] - t[slow[0]])
        ev["crawl_distance"] = float(x[end] - x[slow[0]])
    a = pid["controller.abs_active"].astype(bool)
    if a.any():
        off = np.flatnonzero(a)[-1] + 1
        locked = off + np.flatnonzero(pid["plant.slip"][off:] >= LOCK_SLIP)
        ev["lock_delay"] = float(t[locked[0]] - t[off]) if len(locked) and off < len(t) else math.nan
    return ev


def _force_evidence(locked: np.ndarray, pid: np.ndarray) -> dict[str, float]:
    """Mean normal force, friction coefficient and friction force while V >= v_min (locked wheel, PID)."""
    ev: dict[str, float] = {}
    for name, d in ((LOCKED, locked), ("pid", pid)):
        m = (d["plant.vehicle_speed"] >= V_MIN) & (d["time"] > 0.0)
        ev[f"{name}_fn"] = _window(d, m, "plant.normal_force")
        ev[f"{name}_mu"] = _window(d, m, "plant.friction_coefficient")
        ev[f"{name}_ft"] = _window(d, m, "plant.friction_force")
    return ev


def evidence(runs: Runs) -> dict[str, float]:
    """Numbers from the seed-0 recordings that back the explanations of REPORT.md."""
    ev: dict[str, float] = {}
    gp = runs.data(("main", "gpid-constant", 0))
    pid = runs.data(("main", "pid-constant", 0))
    smc = runs.data(("main", "smc-constant", 0))
    smcv = runs.data(("main", "smc-velocity", 0))
    locked = runs.data((LOCKED, "pid-constant", 0))
    if gp is not None:
        early = gp["time"] <= LEAD_WINDOW
        ev["gpid_lead"] = _window(gp, early, "controller.slip_predicted") - _window(gp, early, "plant.slip_measured")
    for name, d in (("pid", pid), ("gpid", gp)):
        if d is not None:
            ev.update(_pid_evidence(name, d))
    if smc is not None:
        above = np.flatnonzero(smc["plant.slip"] >= APPROACH_SLIP)
        ev["smc_time_to_approach"] = float(smc["time"][above[0]]) if len(above) else math.nan
    if smcv is not None:
        a = smcv["controller.abs_active"].astype(bool)
        ta, ra = smcv["time"][a], smcv["reference.slip_ref"][a]
        ev["ref_rate"] = float((ra[-1] - ra[0]) / (ta[-1] - ta[0])) if len(ta) > 1 else math.nan
        ev["ref_start"], ev["ref_end"] = float(ra[0]), float(ra[-1])
    if locked is not None and pid is not None:
        ev.update(_force_evidence(locked, pid))
    if pid is not None:
        ev.update(_stop_evidence(pid))
    for key, d in (("simulink_gsmc", runs.data(("noise", "simulink", "gsmc-constant", 0))),
                   ("variance_gsmc", runs.data(("main", "gsmc-constant", 0)))):
        if d is not None:
            a = d["controller.abs_active"].astype(bool)
            ev[f"{key}_negative"] = float(np.mean(d["plant.slip_measured"][a] < 0.0)) if a.any() else math.nan
            ev[f"{key}_torque"] = _window(d, a, "controller.brake_torque")
    return ev


# -- how robust are the verdicts ----------------------------------------------------------------
@dataclass
class Cell:
    """One claim under one reading: its verdict class ("holds", "opposite", "no") and the seeds."""

    verdict: str
    seeds_ok: int       # seeds in which the claimed inequality (or criterion) holds
    seeds: int
    detail: str = ""    # the measured numbers, in words
    ties: int = 0       # seeds in which the two sides are equal (e.g. neither overshoots)

    @property
    def text(self) -> str:
        return f"{self.verdict} {self.seeds_ok}/{self.seeds}" + (f", {self.ties} ties" if self.ties else "")


@dataclass
class RobustRow:
    """A claim of the paper across the readings of :data:`config.READINGS`."""

    claim: str
    reference: str
    subject: str
    cells: dict[str, Cell]

    @property
    def label(self) -> str:
        return claim_label(self.claim, self.subject)

    def flips(self) -> list[str]:
        """The readings under which the verdict differs from the default's."""
        base = self.cells["default"].verdict
        return [r for r, c in self.cells.items() if c.verdict != base]


def _cell(c: Claim) -> Cell:
    if c.claim.startswith(("stopping distances", "all controllers")):
        return Cell("holds" if c.holds else "no", int(c.numbers["seeds_ok"]), int(c.numbers["seeds"]), c.result)
    n = int(c.numbers["seeds"])
    ok = int(round(c.numbers["frac_holds"] * n))
    opposite = int(round(c.numbers["frac_opposite"] * n))
    verdict = "holds" if c.holds else ("opposite" if c.verdict.endswith("(the opposite holds)") else "no")
    return Cell(verdict, ok, n, c.result, n - ok - opposite)


def robustness(runs: Runs, s: Settings) -> list[RobustRow]:
    """Every claim under every reading of :data:`config.READINGS` (the readings' own runs, plus the
    default runs of the systems a reading does not change, :func:`experiment.with_defaults`)."""
    view = with_defaults(runs, s)
    by_reading = {r: claims(view, s, r) for r in READINGS}
    rows = []
    for c in by_reading["default"]:
        cells = {}
        for r, cl in by_reading.items():
            other = find_claim(cl, c.claim, c.reference, c.subject)
            if other is not None:
                cells[r] = _cell(other)
        rows.append(RobustRow(c.claim, c.reference, c.subject, cells))
    return rows


#: The ABS-phase metrics that the standstill regularisation v_eps must not change, and the stop metrics.
ABS_PHASE_KEYS = ("slip_rms_error", "slip_mean_error", "overshoot", "reach_time", "late_mean_error", "late_std",
                  "tracking_fraction", "abs_active_time", "torque_variation", "time_to_low_speed",
                  "distance_to_low_speed")


def v_eps_evidence(runs: Runs, s: Settings, reading: str = "v_eps") -> dict[str, float]:
    """Default against the v_eps reading, paired over seeds and systems: the largest |difference| of each
    ABS-phase metric, and the mean stopping time and distance (to standstill and to LOW_SPEED) of each."""
    out: dict[str, float] = {}
    pairs = 0
    for key in ABS_PHASE_KEYS + ("stopping_time", "stopping_distance"):
        diffs, a_all, b_all = [], [], []
        for name in SYSTEM_NAMES:
            a = runs.by_seed(("main", name), key)
            b = runs.by_seed(prefix(reading, name), key)
            for k in sorted(set(a) & set(b)):
                if math.isfinite(a[k]) and math.isfinite(b[k]):
                    diffs.append(abs(b[k] - a[k]))
                    a_all.append(a[k])
                    b_all.append(b[k])
        pairs = max(pairs, len(diffs))
        out[f"{key}.max_diff"] = max(diffs) if diffs else math.nan
        out[f"{key}.default"] = float(np.mean(a_all)) if a_all else math.nan
        out[f"{key}.reading"] = float(np.mean(b_all)) if b_all else math.nan
    out["pairs"] = pairs
    return out
