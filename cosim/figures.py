"""Figures of the friction models: the Inteco curve (7) and the LuGre family of the paper's Fig. 3.

matplotlib is imported inside :func:`plot_friction` only, and through its object-oriented API with the
Agg canvas: no display is needed and no global backend is switched.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple, Sequence

from plant.friction import FIG3_SPEEDS, ROAD_CONDITIONS, IntecoPolynomial, PseudoStaticLuGre, find_peak

KMH_PER_MS = 3.6


class PeakRow(NamedTuple):
    """One friction curve's first peak; ``speed`` is None for the speed-independent Inteco curve."""

    model: str
    speed: float | None
    slip: float
    mu: float


def friction_peaks(speeds: Sequence[float] = FIG3_SPEEDS, road: str = "dry") -> list[PeakRow]:
    """The peak of the Inteco curve (7), then the peak of the LuGre curve (8) at each speed."""
    if road not in ROAD_CONDITIONS:
        raise ValueError(f"road = {road!r} is not allowed: must be one of {', '.join(ROAD_CONDITIONS)}")
    inteco = find_peak(IntecoPolynomial(), 0.0)
    lugre = PseudoStaticLuGre(theta=ROAD_CONDITIONS[road])
    rows = [PeakRow("inteco", None, inteco.slip, inteco.mu)]
    for v in speeds:
        p = find_peak(lugre, float(v))
        rows.append(PeakRow(f"lugre-{road}", p.speed, p.slip, p.mu))
    return rows


def plot_friction(path: str | Path, speeds: Sequence[float] = FIG3_SPEEDS, road: str = "dry") -> list[PeakRow]:
    """Draw mu(lambda) of the Inteco curve (left) and the LuGre family at ``speeds`` (right) to ``path``
    (:func:`friction_figure`), in the format its suffix names; returns the peaks as :class:`PeakRow` rows
    (Inteco first), the same as :func:`friction_peaks`."""
    fmt = picture_format(path)
    fig, rows = friction_figure(speeds, road)
    fig.savefig(path, dpi=150, format=fmt)
    return rows


def new_figure(*args, **kwargs):
    """A matplotlib Figure (``Figure``'s arguments) on the Agg canvas: no pyplot, no global state."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def friction_figure(speeds: Sequence[float] = FIG3_SPEEDS, road: str = "dry"):
    """The figure of :func:`plot_friction` and the peaks. Each curve's first peak is marked; the right
    panel also joins the LuGre peaks, the locus that the velocity-dependent reference slip follows."""
    from matplotlib import colormaps

    rows = friction_peaks(speeds, road)
    slips = [i / 2000.0 for i in range(2001)]
    inteco = IntecoPolynomial()
    lugre = PseudoStaticLuGre(theta=ROAD_CONDITIONS[road])

    fig = new_figure(figsize=(12.0, 5.0), layout="constrained")
    left, right = fig.subplots(1, 2)

    peak = rows[0]
    left.plot(slips, [inteco.mu(s) for s in slips], color="black", lw=2.0, label="Inteco fit (7)")
    left.plot(peak.slip, peak.mu, "o", ms=8, mfc="white", mec="black", mew=2.0,
              label=f"peak: $\\lambda^*$ = {peak.slip:.4f}, $\\mu^*$ = {peak.mu:.4f}")
    left.set_title("Rig friction, Inteco fit (7): independent of speed")

    cmap = colormaps["viridis"]
    lugre_rows = rows[1:]
    top = 0.0
    for i, row in enumerate(lugre_rows):
        color = cmap(0.9 * i / max(len(lugre_rows) - 1, 1))
        speed = float(row.speed) if row.speed is not None else math.nan      # a LuGre row has its speed
        curve = [lugre.mu(s, speed) for s in slips]
        top = max(top, max(curve))
        right.plot(slips, curve, color=color, lw=1.6, label=f"{speed:g} m/s ({speed * KMH_PER_MS:.1f} km/h)")
        right.plot(row.slip, row.mu, "o", ms=6, color=color, mec="black", mew=0.8)
    # the legend shows the peaks as drawn: open circles around each curve's marker, joined by a dashed line
    right.plot([r.slip for r in lugre_rows], [r.mu for r in lugre_rows], "k--", lw=1.0, marker="o", ms=6,
               mfc="none", mec="black", mew=0.8, label="peaks $(\\lambda^*, \\mu^*)$, joined")
    right.set_title(f"Pseudo-static LuGre (8), {road} road (paper's Fig. 3)")

    for ax in (left, right):
        ax.set_xlabel("wheel slip $\\lambda$ [-]", fontsize=12)
        ax.set_ylabel("friction coefficient $\\mu$ [-]", fontsize=12)
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=11)
        ax.title.set_fontsize(13)
    left.set_ylim(0.0, 0.45)
    left.legend(loc="lower right", fontsize=11)
    right.set_ylim(0.0, 1.25 * top)                  # room for the legend below the curves
    right.legend(loc="lower right", fontsize=9.5, ncol=2, title="car speed V", title_fontsize=10)
    fig.suptitle("Tyre/road friction coefficient vs wheel slip (Oniz, Kayacan, Kaynak 2009)", fontsize=14)
    return fig, rows


def format_peak_table(rows: Sequence[PeakRow]) -> str:
    """The peaks as a plain aligned text table: model, speed in m/s and km/h, slip* and mu*."""
    header = f"{'model':<12} {'V [m/s]':>8} {'V [km/h]':>9} {'slip* [-]':>10} {'mu* [-]':>8}"
    lines = [header, "-" * len(header)]
    for r in rows:
        if r.speed is None or not math.isfinite(r.speed):
            speed, kmh = "any", "any"
        else:
            speed, kmh = f"{r.speed:.1f}", f"{r.speed * KMH_PER_MS:.1f}"
        lines.append(f"{r.model:<12} {speed:>8} {kmh:>9} {r.slip:>10.4f} {r.mu:>8.4f}")
    return "\n".join(lines)


#: Picture formats the figures can be written in (matplotlib's, chosen by the file's suffix).
PICTURE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")
#: The window of the torque's moving mean and min-max band in :func:`plot_run` [s], and the span of
#: its 1 ms zoom: a torque that switches between 0 and full every few steps is a solid block at full scale.
TORQUE_WINDOW = 0.02
ZOOM_SPAN = 0.1


def picture_format(path: str | Path) -> str:
    """The picture format named by the suffix of ``path`` (ValueError naming the allowed ones)."""
    suffix = Path(path).suffix
    if suffix.lower().lstrip(".") not in PICTURE_FORMATS:
        raise ValueError(f"cannot write the picture {path}: its suffix {suffix or '(none)'} names no picture "
                         f"format; use one of {', '.join('.' + f for f in PICTURE_FORMATS)}")
    return suffix.lower().lstrip(".")


def has_prediction(data) -> bool:
    """Whether ``controller.slip_predicted`` is a forecast: a controller without the gray predictor reports
    the measured slip it used, in the same row (Gauss-Seidel) or one row late (Jacobi)."""
    import numpy as np

    names = data.dtype.names
    if "controller.slip_predicted" not in names or "plant.slip_measured" not in names:
        return False
    predicted, measured = data["controller.slip_predicted"], data["plant.slip_measured"]
    return not (np.array_equal(predicted, measured) or np.array_equal(predicted[1:], measured[:-1]))


def moving_window(values, samples: int):
    """(mean, min, max) of ``values`` over a centred window of ``samples`` rows (shorter at the ends)."""
    import numpy as np

    half = max(samples, 1) // 2
    padded = np.pad(np.asarray(values, dtype=float), (half, half), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return windows.mean(axis=1), windows.min(axis=1), windows.max(axis=1)


def plot_run(data, path: str | Path, title: str = ""):
    """Slip and reference, speeds, brake torque and a zoom of the torque over time for one run's results.

    ``data`` is the master's structured result (fields ``time``, ``plant.*``, ``reference.*``,
    ``controller.*``); the picture's format follows the suffix of ``path`` (:data:`PICTURE_FORMATS`).
    The shaded span is where the ABS is active. The torque is drawn as its moving mean with the min-max
    band over :data:`TORQUE_WINDOW`, and its 1 ms samples over :data:`ZOOM_SPAN` in the middle of the ABS
    phase in a panel of their own. Returns the matplotlib Figure.
    """
    fmt = picture_format(path)
    names = data.dtype.names
    torque = "controller.brake_torque" in names
    fig = new_figure(figsize=(9, 11 if torque else 8.5), layout="constrained")
    grid = fig.add_gridspec(4 if torque else 2, 1, height_ratios=[3, 2.4, 2.4, 2][: 4 if torque else 2])
    slip_ax = fig.add_subplot(grid[0])
    speed_ax = fig.add_subplot(grid[1], sharex=slip_ax)
    axes = [slip_ax, speed_ax]
    _draw_slip(slip_ax, data)
    distance_ax = _draw_speeds(speed_ax, data)
    zoom = None
    if torque:
        axes.append(fig.add_subplot(grid[2], sharex=slip_ax))
        zoom = _draw_torque(axes[2], fig.add_subplot(grid[3]), data)
    axes[-1].set_xlabel("time [s]")
    span = _abs_span(data)
    for ax in axes:       # the legends of the slip and torque panels name the shading
        if span:
            ax.axvspan(*span, color="C2", alpha=0.08, lw=0, label="_" if ax is speed_ax else "ABS active")
        ax.grid(alpha=0.3)
    slip_ax.legend(loc="upper right", fontsize=8)
    speed_ax.legend(loc="lower left", fontsize=8)
    distance_ax.legend(loc="upper right", fontsize=8)
    if torque:
        axes[2].legend(loc="upper right", fontsize=8)
        if zoom is not None:
            axes[2].axvspan(*zoom, fill=False, ec="0.3", ls="--", lw=0.8)
    fig.suptitle(title or "ABS braking run")
    fig.savefig(path, dpi=110, format=fmt)
    return fig


def _abs_span(data) -> tuple[float, float] | None:
    """The first and last time the ABS is active (None if never)."""
    if "controller.abs_active" not in data.dtype.names:
        return None
    active = data["controller.abs_active"].astype(bool)
    return (float(data["time"][active][0]), float(data["time"][active][-1])) if active.any() else None


def _draw_slip(ax, data) -> None:
    """Measured slip, gray prediction (under the slip), slip and reference; the axis holds every line."""
    import numpy as np

    t, names = data["time"], data.dtype.names
    shown = [data["plant.slip"]]
    if "plant.slip_measured" in names and np.any(data["plant.slip_measured"] != data["plant.slip"]):
        ax.plot(t, data["plant.slip_measured"], color="0.7", lw=0.5, zorder=1, label="measured slip (noise)")
        shown.append(data["plant.slip_measured"])
    if has_prediction(data):
        ax.plot(t, data["controller.slip_predicted"], color="C2", lw=0.6, alpha=0.6, zorder=2,
                label="gray prediction $\\lambda_p$")
        shown.append(data["controller.slip_predicted"])
    ax.plot(t, data["plant.slip"], color="C0", lw=1.4, zorder=4, label="slip $\\lambda$")
    if "reference.slip_ref" in names:
        ax.plot(t, data["reference.slip_ref"], color="C3", lw=1.2, ls="--", zorder=5, label="reference $\\lambda_R$")
    finite = np.concatenate([v[np.isfinite(v)] for v in shown])
    low = min(-0.05, float(finite.min()) - 0.02) if finite.size else -0.05
    high = max(1.05, float(finite.max()) + 0.02) if finite.size else 1.05
    ax.set_ylim(low, high)
    ax.set_ylabel("slip [-]")


def _draw_speeds(ax, data):
    """Car and wheel speed [km/h], and the distance on a second axis (returned)."""
    t = data["time"]
    ax.plot(t, data["plant.vehicle_speed"] * KMH_PER_MS, color="C0", label="car speed $r_2\\omega_2$")
    ax.plot(t, data["plant.wheel_speed"] * KMH_PER_MS, color="C1", label="wheel speed $r_1\\omega_1$")
    ax.set_ylabel("speed [km/h]")
    distance_ax = ax.twinx()
    distance_ax.plot(t, data["plant.distance"], color="0.4", lw=1, ls=":", label="distance")
    distance_ax.set_ylabel("distance [m]")
    return distance_ax


def _draw_torque(ax, zoom_ax, data) -> tuple[float, float] | None:
    """The torque as moving mean and min-max band (``ax``) and its samples over ZOOM_SPAN (``zoom_ax``);
    returns the zoomed time span (None if the run is too short to show one)."""
    t, torque = data["time"], data["controller.brake_torque"]
    step = float(t[1] - t[0])
    mean, low, high = moving_window(torque, round(TORQUE_WINDOW / step))
    window = f"{1e3 * TORQUE_WINDOW:g} ms"
    ax.fill_between(t, low, high, color="C4", alpha=0.25, lw=0, label=f"brake torque command: min-max over {window}")
    ax.plot(t, mean, color="C4", lw=1.2, label=f"brake torque command: mean over {window}")
    ax.set_ylabel("brake torque [N·m]")
    ax.set_ylim(bottom=min(0.0, float(low.min())))
    span = _abs_span(data) or (float(t[0]), float(t[-1]))
    middle = 0.5 * (span[0] + span[1])
    start, end = max(float(t[0]), middle - ZOOM_SPAN / 2), min(float(t[-1]), middle + ZOOM_SPAN / 2)
    inside = (t >= start) & (t <= end)
    if inside.sum() < 2:
        zoom_ax.set_visible(False)
        return None
    zoom_ax.step(t[inside], torque[inside], where="post", color="C4", lw=0.9, marker=".", ms=3,
                 label=f"brake torque command, every {1e3 * step:g} ms sample")
    zoom_ax.set_xlim(start, end)
    zoom_ax.set_ylim(*ax.get_ylim())
    zoom_ax.set_ylabel("brake torque [N·m]")
    zoom_ax.set_xlabel("time [s]")
    zoom_ax.set_title(f"zoom: t = {start:.3f}-{end:.3f} s (dashed box above)", fontsize=9)
    zoom_ax.grid(alpha=0.3)
    zoom_ax.legend(loc="upper right", fontsize=8)
    return start, end
