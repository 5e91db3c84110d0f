"""The report's figures: the paper's simulated figures (docs/MODEL.md, "The paper's experiment"), the
stopping distances, the noise readings and the gray-predictor heat maps.

:data:`FIGURES` is the one table of the figures: name -> file, and the function that draws it from the
runs (None when a run it needs failed). matplotlib is used through its object-oriented API with the
Agg canvas: no display is needed and no global backend is switched.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from controllers.parameters import V_MIN

from .. import metrics as _metrics
from ..figures import new_figure, plot_friction
from ..metrics import SETTLING_BAND
from .analysis import grid_array, recommend, stats
from .config import (CONTROLLERS, DEFAULT_H, DEFAULT_N, KMH_PER_MS, LABELS, LOCKED, MAIN_READING,
                     NOISE_READINGS, PAPER_NOISE_POWER, REF_SLIP, REFERENCES, ROADS, V0_KMH, V_EPS,
                     sci, sigma)
from .experiment import Runs, Settings, run_metrics

COLORS = {"pid": "C0", "gpid": "C3", "smc": "C2", "gsmc": "C1", LOCKED: "black"}


#: Line style and width per controller, so that overlapping curves stay distinguishable.
STYLES = {"pid": ("-", 2.6), "gpid": ((0, (5, 2)), 1.5), "smc": ("-", 2.6), "gsmc": ((0, (5, 2)), 1.5),
          LOCKED: (":", 2.2)}


def _active_span(data: np.ndarray) -> tuple[float, float]:
    t = data["time"]
    a = data["controller.abs_active"].astype(bool)
    return (float(t[a][0]), float(t[a][-1])) if a.any() else (float(t[0]), float(t[-1]))


def plot_slip_pair(path: Path, runs: Sequence[tuple[str, np.ndarray]], title: str, noise_label: str) -> None:
    """Slip of two controllers vs time: the whole run (top) and the ABS-active phase zoomed (bottom)."""
    fig = new_figure(figsize=(10.0, 7.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, height_ratios=(1.0, 1.25))
    first = runs[0][1]
    for ax in (top, bottom):
        ax.plot(first["time"], first["reference.slip_ref"], color="black", lw=1.6, ls="--",
                label="reference $\\lambda_R$", zorder=5)
    ref = first["reference.slip_ref"]
    bottom.fill_between(first["time"], ref - SETTLING_BAND, ref + SETTLING_BAND, color="0.85", lw=0,
                        label=f"$\\lambda_R \\pm$ {SETTLING_BAND:g} (settling band)")
    for ctrl, d in runs:
        end = _metrics.stop_row(d)
        t = d["time"][: end + 1]
        lo, hi = _active_span(d)
        top.plot(t, d["plant.slip"][: end + 1], color=COLORS[ctrl], lw=1.3, label=f"{LABELS[ctrl]}: slip $\\lambda$")
        top.axvline(hi, color=COLORS[ctrl], lw=0.8, ls=":")
        m = d["controller.abs_active"].astype(bool)
        bottom.plot(d["time"][m], d["plant.slip"][m], color=COLORS[ctrl], lw=1.2,
                    label=f"{LABELS[ctrl]}: slip $\\lambda$")
    ctrl, d = runs[0]
    m = d["controller.abs_active"].astype(bool)
    bottom.plot(d["time"][m], d["plant.slip_measured"][m], color="0.45", lw=0.4, alpha=0.6,
                label=f"{LABELS[ctrl]}: measured slip ({noise_label})")
    top.text(0.995, 0.6, f"dotted line: ABS off (V < {V_MIN:g} m/s),\nfull brake: the wheel locks;\n"
             f"below {V_EPS:g} m/s the plant fades\nslip and friction to 0 (standstill)",
             transform=top.transAxes, ha="right", va="center", fontsize=8.5, color="0.3")
    top.set_ylim(-0.02, 1.05)
    top.set_title("whole braking run (until the car stops)", fontsize=11)
    lo = min(_active_span(d)[0] for _, d in runs)
    hi = max(_active_span(d)[1] for _, d in runs)
    bottom.set_xlim(lo, hi + 0.02)
    vals = np.concatenate([d["plant.slip"][d["controller.abs_active"].astype(bool)] for _, d in runs])
    rmax = float(np.max(first["reference.slip_ref"][first["controller.abs_active"].astype(bool)]))
    bottom.set_ylim(max(-0.01, min(0.0, float(vals.min()))), max(rmax + 0.08, min(float(vals.max()) + 0.02, 0.5)))
    bottom.set_title("while the ABS is active (zoom)", fontsize=11)
    for ax in (top, bottom):
        ax.set_xlabel("time [s]", fontsize=11)
        ax.set_ylabel("wheel slip $\\lambda$ [-]", fontsize=11)
        ax.grid(True, alpha=0.3)
    top.legend(loc="upper left", fontsize=9)
    bottom.legend(loc="lower right", fontsize=9, ncol=2)
    fig.suptitle(title, fontsize=13)
    fig.savefig(path, dpi=130)


def plot_distance(path: Path, panels: Sequence[tuple[str, Sequence[tuple[str, np.ndarray]]]], title: str) -> None:
    """Travelled distance (top row) and car speed (bottom row) vs time, one column per panel."""
    fig = new_figure(figsize=(6.5 * len(panels) + 1.0, 7.5), layout="constrained")
    axes = fig.subplots(2, len(panels), squeeze=False, sharex="col")
    for col, (subtitle, runs) in enumerate(panels):
        dist_ax, speed_ax = axes[0][col], axes[1][col]
        for ctrl, d in runs:
            end = _metrics.stop_row(d)
            t = d["time"][: end + 1]
            ls, lw = STYLES[ctrl]
            dist = float(d["plant.distance"][end])
            dist_ax.plot(t, d["plant.distance"][: end + 1], color=COLORS[ctrl], ls=ls, lw=lw,
                         label=f"{LABELS[ctrl]}: {dist:.2f} m in {t[-1]:.2f} s")
            speed_ax.plot(t, d["plant.vehicle_speed"][: end + 1] * KMH_PER_MS, color=COLORS[ctrl], ls=ls, lw=lw,
                          label=LABELS[ctrl])
        dist_ax.set_title(subtitle, fontsize=11)
        dist_ax.set_ylabel("distance travelled [m]", fontsize=11)
        speed_ax.set_ylabel("car speed $r_2\\omega_2$ [km/h]", fontsize=11)
        speed_ax.set_xlabel("time [s]", fontsize=11)
        speed_ax.axhline(V_MIN * KMH_PER_MS, color="0.5", lw=0.8, ls=":")
        speed_ax.text(0.99, V_MIN * KMH_PER_MS + 1.0, f"ABS off below {V_MIN:g} m/s", ha="right", va="bottom",
                      transform=speed_ax.get_yaxis_transform(), fontsize=8, color="0.4")
        dist_ax.legend(loc="lower right", fontsize=9, title="stopping distance", title_fontsize=9)
        speed_ax.legend(loc="upper right", fontsize=9)
        for ax in (dist_ax, speed_ax):
            ax.grid(True, alpha=0.3)
            ax.set_ylim(bottom=0.0)
    fig.suptitle(title, fontsize=13)
    fig.savefig(path, dpi=130)


def plot_baseline(path: Path, d: np.ndarray) -> None:
    """The locked-wheel run: slip and friction coefficient, speeds and distance, brake torque."""
    end = _metrics.stop_row(d)
    t = d["time"][: end + 1]
    fig = new_figure(figsize=(10.0, 8.0), layout="constrained")
    a1, a2, a3 = fig.subplots(3, 1, sharex=True)
    a1.plot(t, d["plant.slip"][: end + 1], color="black", lw=1.5, label="wheel slip $\\lambda$")
    a1.plot(t, d["plant.friction_coefficient"][: end + 1], color="C1", lw=1.3, label="friction coefficient $\\mu$")
    a1.set_ylabel("slip, $\\mu$ [-]", fontsize=11)
    a1.set_ylim(-0.02, 1.05)
    a2.plot(t, d["plant.vehicle_speed"][: end + 1] * KMH_PER_MS, color="C0", lw=1.5, label="car speed $r_2\\omega_2$")
    a2.plot(t, d["plant.wheel_speed"][: end + 1] * KMH_PER_MS, color="C3", lw=1.5, label="wheel speed $r_1\\omega_1$")
    a2.set_ylabel("speed [km/h]", fontsize=11)
    twin = a2.twinx()
    twin.plot(t, d["plant.distance"][: end + 1], color="0.35", ls=":", lw=1.5, label="distance travelled")
    twin.set_ylabel("distance [m]", fontsize=11)
    twin.set_ylim(bottom=0.0)
    a3.plot(t, d["plant.brake_torque_applied"][: end + 1], color="C4", lw=1.5, label="brake torque applied")
    a3.set_ylabel("brake torque [N·m]", fontsize=11)
    a3.set_ylim(0.0, 10.0)
    a3.set_xlabel("time [s]", fontsize=11)
    for ax in (a1, a2, a3):
        ax.grid(True, alpha=0.3)
    a1.legend(loc="center right", fontsize=9)
    lines = a2.get_lines() + twin.get_lines()
    a2.legend(lines, [ln.get_label() for ln in lines], loc="center right", fontsize=9)
    a3.legend(loc="lower right", fontsize=9)
    fig.suptitle(f"Baseline without ABS: full brake torque from t = 0, the wheel locks "
                 f"(stops in {float(d['plant.distance'][end]):.2f} m, {float(t[-1]):.2f} s)", fontsize=12)
    fig.savefig(path, dpi=120)


def plot_distance_bars(path: Path, runs: Runs, seeds: int) -> None:
    """Stopping distance, mean +- std over the seeds, per controller and reference, and the baseline."""
    fig = new_figure(figsize=(9.0, 4.8), layout="constrained")
    ax = fig.subplots()
    width = 0.38
    x = np.arange(len(CONTROLLERS))
    for i, ref in enumerate(REFERENCES):
        means, stds = [], []
        for c in CONTROLLERS:
            m, sd, _, _ = stats(runs.values(("main", f"{c}-{ref}"), "stopping_distance"))
            means.append(m)
            stds.append(sd)
        bars = ax.bar(x + (i - 0.5) * width, means, width, yerr=stds, capsize=4,
                      color=[COLORS[c] for c in CONTROLLERS], alpha=1.0 if i == 0 else 0.55, edgecolor="black",
                      label=f"{ref} reference" + (" (solid)" if i == 0 else " (light)"))
        for b, m in zip(bars, means):
            ax.text(b.get_x() + b.get_width() / 2, m + 0.3, f"{m:.2f}", ha="center", va="bottom", fontsize=8)
    locked = runs.values((LOCKED,), "stopping_distance")[0]
    ax.axhline(locked, color="black", ls="--", lw=1.2, label=f"locked wheel, no ABS: {locked:.2f} m")
    ax.set_xticks(x, [LABELS[c] for c in CONTROLLERS])
    ax.set_ylabel("stopping distance [m]", fontsize=11)
    top = max(locked, max(runs.values(("main",), "stopping_distance")))
    ax.set_ylim(0.0, top * 1.25)
    ax.legend(loc="upper left", fontsize=9, ncol=2)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(f"Stopping distance from {V0_KMH:g} km/h, mean ± std over {seeds} noise seeds", fontsize=12)
    fig.savefig(path, dpi=130)


def plot_noise(path: Path, runs: Runs) -> None:
    """Measured and true slip of PID and GSMC (constant reference, seed 0) under each noise reading."""
    readings = [r for r in NOISE_READINGS if r != "none"]
    fig = new_figure(figsize=(12.0, 3.2 * len(readings) + 0.6), layout="constrained")
    axes = fig.subplots(len(readings), 2, squeeze=False, sharey=True)
    for row, reading in enumerate(readings):
        for col, name in enumerate(("pid-constant", "gsmc-constant")):
            ax = axes[row][col]
            key = ("main", name, 0) if reading == MAIN_READING else ("noise", reading, name, 0)
            d = runs.data(key)
            if d is None:
                ax.text(0.5, 0.5, "run failed", transform=ax.transAxes, ha="center")
                continue
            end = _metrics.stop_row(d)
            t = d["time"][: end + 1]
            ctrl = name.split("-")[0]
            ax.plot(t, d["plant.slip_measured"][: end + 1], color="0.6", lw=0.4,
                    label="measured slip (controller input)")
            ax.plot(t, d["plant.slip"][: end + 1], color=COLORS[ctrl], lw=1.3, label="true slip $\\lambda$")
            ax.plot(t, d["reference.slip_ref"][: end + 1], color="black", ls="--", lw=1.2,
                    label="reference $\\lambda_R$")
            m = run_metrics(d)
            held = NOISE_READINGS[reading][0]["noise_sample_time"]
            ax.set_title(f"{LABELS[ctrl]}, {reading}: σ = {sigma(reading):.4g}, held {1e3 * held:g} ms; "
                         f"stop {m['stopping_distance']:.1f} m", fontsize=10)
            ax.set_ylim(-0.4, 1.1)
            ax.grid(True, alpha=0.3)
            ax.set_ylabel("slip [-]", fontsize=10)
            if row == len(readings) - 1:
                ax.set_xlabel("time [s]", fontsize=10)
            if row == 0 and col == 0:
                ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"The paper's noise power {sci(PAPER_NOISE_POWER)} under three readings (seed 0, constant reference "
                 f"{REF_SLIP:g})", fontsize=13)
    fig.savefig(path, dpi=120)


GRID_PANELS = (
    ("slip_rms_error", "slip RMS error while ABS on [-]", "viridis_r"),
    ("late_mean_error", "steady-state error: mean e, 2nd half of ABS on [-]", "coolwarm"),
    ("reach_time", f"convergence time (first |e| < {SETTLING_BAND:g}) [s]", "viridis_r"),
    ("overshoot", "slip overshoot while ABS on [-]", "viridis_r"),
    ("stopping_distance", "stopping distance [m]", "viridis_r"),
    ("torque_variation_rate", "brake-torque total variation per second [N·m/s]", "magma_r"),
)


#: Heat-map cell text per metric: (scale, format); errors are printed in units of 1e-3.
_GRID_TEXT = {"slip_rms_error": (1e3, "{:.1f}"), "late_mean_error": (1e3, "{:.1f}"), "reach_time": (1.0, "{:.2f}"),
              "overshoot": (1e3, "{:.1f}"), "stopping_distance": (1.0, "{:.3f}"),
              "torque_variation_rate": (1.0, "{:.0f}")}


def plot_grid(path: Path, runs: Runs, road: str, s: Settings, best: tuple[int, int] | None) -> None:
    """Heat maps of GSMC metrics over H (x) and n (y) for one road, one panel per GRID_PANELS entry."""
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle

    nh, nn = len(s.grid_h), len(s.grid_n)
    fig = new_figure(figsize=(max(11.0, 0.4 * nh * 2 + 3.0), 3 * (0.32 * nn + 1.3) + 1.0), layout="constrained")
    axes = fig.subplots(3, 2).ravel()
    size = 6.5 if nh > 10 else 9
    for ax, (key, label, cmap) in zip(axes, GRID_PANELS):
        a = grid_array(runs, road, key, s)
        finite = a[np.isfinite(a)]
        norm = None
        if key == "late_mean_error" and len(finite):
            lim = max(float(np.max(np.abs(finite))), 1e-9)
            norm = TwoSlopeNorm(0.0, -lim, lim)
        im = ax.imshow(a, origin="lower", aspect="auto", cmap=cmap, norm=norm)
        fig.colorbar(im, ax=ax, shrink=0.95, pad=0.01)
        ax.set_xticks(range(nh), [str(h) for h in s.grid_h], fontsize=8)
        ax.set_yticks(range(nn), [str(n) for n in s.grid_n], fontsize=8)
        ax.set_xlabel("prediction step size H [1 ms samples]", fontsize=9)
        ax.set_ylabel("window n [samples]", fontsize=9)
        scale, fmt = _GRID_TEXT[key]
        ax.set_title(label + (" — cells ×1000" if scale != 1.0 else ""), fontsize=10)
        for i in range(nn):
            for j in range(nh):
                if math.isfinite(a[i, j]):
                    r, g, b, _ = im.cmap(im.norm(a[i, j]))
                    light = 0.299 * r + 0.587 * g + 0.114 * b > 0.5       # dark text on a light cell
                    ax.text(j, i, fmt.format(scale * a[i, j]), ha="center", va="center", fontsize=size,
                            color="black" if light else "white")
        marks: list[tuple[tuple[int, int], str, float, str]] = [((DEFAULT_H, DEFAULT_N), "white", 2.4, "-")]
        if best:
            marks.append((best, "red", 2.2, "--"))
        for (h, n), color, width, style in marks:
            if h in s.grid_h and n in s.grid_n:
                ax.add_patch(Rectangle((s.grid_h.index(h) - 0.5, s.grid_n.index(n) - 0.5), 1, 1, fill=False,
                                       ec=color, lw=width, ls=style))
    note = f"white box: the paper's H = {DEFAULT_H}, n = {DEFAULT_N}" + (
        f"; red dashed box: least RMS error, H = {best[0]}, n = {best[1]}" if best else "")
    fig.suptitle(f"GSMC vs the gray predictor's step size H and window n (noise seed 0)\n{road}: "
                 f"{ROADS[road][0]}\n{note}", fontsize=12)
    fig.savefig(path, dpi=120)


# -- the table of the figures -------------------------------------------------------------------
#: A figure's drawing: (path, runs, settings) -> False if a run it needs failed (nothing written).
Draw = Callable[[Path, Runs, Settings], bool]


def _seed0(runs: Runs, names: Sequence[str], ref: str) -> list[tuple[str, np.ndarray]] | None:
    """(name, seed-0 recording) of the controllers ``names`` (LOCKED: the baseline), or None if one is missing."""
    keys = [(LOCKED, "pid-constant", 0) if c == LOCKED else ("main", f"{c}-{ref}", 0) for c in names]
    ds = [runs.data(k) for k in keys]
    found = [d for d in ds if d is not None]
    return None if len(found) < len(ds) else list(zip(names, found))


def _noise_label() -> str:
    return "noise σ = {:.2g}".format(sigma(MAIN_READING))


def _slip_pair(pair: tuple[str, str], ref: str, title: str) -> Draw:
    def draw(path: Path, runs: Runs, s: Settings) -> bool:
        pairs = _seed0(runs, pair, ref)
        if pairs:
            plot_slip_pair(path, pairs, f"{title} ({V0_KMH:g} km/h, seed 0)", _noise_label())
        return bool(pairs)
    return draw


def _reference_name(ref: str) -> str:
    return f"constant reference {REF_SLIP:g}" if ref == "constant" else "velocity-dependent reference $\\lambda^*(V)$"


def _distances(panels: Sequence[tuple[str, tuple[str, ...], str]], title: str) -> Draw:
    """Distance and speed, one panel per (subtitle, controllers, reference), with the locked wheel."""
    def draw(path: Path, runs: Runs, s: Settings) -> bool:
        data = [(sub, _seed0(runs, names + (LOCKED,), ref)) for sub, names, ref in panels]
        found = [(sub, d) for sub, d in data if d]
        if len(found) == len(data):
            plot_distance(path, found, f"{title} ({V0_KMH:g} km/h, seed 0)")
        return len(found) == len(data)
    return draw


def _friction(path: Path, runs: Runs, s: Settings) -> bool:
    plot_friction(path)
    return True


def _bars(path: Path, runs: Runs, s: Settings) -> bool:
    plot_distance_bars(path, runs, s.seeds)
    return True


def _baseline(path: Path, runs: Runs, s: Settings) -> bool:
    locked = runs.data((LOCKED, "pid-constant", 0))
    if locked is not None:
        plot_baseline(path, locked)
    return locked is not None


def _noise(path: Path, runs: Runs, s: Settings) -> bool:
    plot_noise(path, runs)
    return True


def _grid(road: str) -> Draw:
    def draw(path: Path, runs: Runs, s: Settings) -> bool:
        plot_grid(path, runs, road, s, recommend(runs, s).get(road))
        return True
    return draw


#: Every figure of the report: name -> (file in the output folder, drawing).
FIGURES: dict[str, tuple[str, Draw]] = {
    "fig03": ("fig03_friction.png", _friction),
    "fig06": ("fig06_slip_pid_gpid_constant.png", _slip_pair(("pid", "gpid"), "constant",
              f"Fig. 6 — wheel slip of PID and GPID, {_reference_name('constant')}")),
    "fig08": ("fig08_slip_smc_gsmc_constant.png", _slip_pair(("smc", "gsmc"), "constant",
              f"Fig. 8 — wheel slip of SMC and GSMC, {_reference_name('constant')}")),
    "fig09": ("fig09_slip_pid_gpid_velocity.png", _slip_pair(("pid", "gpid"), "velocity",
              f"Fig. 9 — wheel slip of PID and GPID, {_reference_name('velocity')}")),
    "fig10": ("fig10_slip_smc_gsmc_velocity.png", _slip_pair(("smc", "gsmc"), "velocity",
              f"Fig. 10 — wheel slip of SMC and GSMC, {_reference_name('velocity')}")),
    "fig07": ("fig07_distance_pid_gpid_constant.png", _distances(
        [(f"PID and GPID, {_reference_name('constant')}", ("pid", "gpid"), "constant")],
        "Fig. 7 — stopping distance of PID and GPID vs the locked wheel")),
    "distance_all": ("distance_all.png", _distances(
        [(f"{ref} reference", CONTROLLERS, ref) for ref in REFERENCES],
        "Stopping distance of all controllers and the locked wheel")),
    "distance_bars": ("stopping_distance.png", _bars),
    "locked": ("baseline_locked_wheel.png", _baseline),
    "noise": ("noise.png", _noise),
    **{f"grid_{road}": (f"grid_{road}.png", _grid(road)) for road in ROADS},
}


def write_figures(out: Path, runs: Runs, s: Settings) -> dict[str, Path]:
    """Every PNG of :data:`FIGURES` that its runs allow; returns name -> path."""
    figs: dict[str, Path] = {}
    for name, (file, draw) in FIGURES.items():
        if draw(out / file, runs, s):
            figs[name] = out / file
    return figs
