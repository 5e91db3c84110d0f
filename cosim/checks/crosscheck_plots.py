"""Pictures of a failing signal (``abs-cosim check``): the reference, the result and the tolerance band
over time, and below it the difference against the tolerance, with the first row beyond it marked.

The band is what the check holds the signal to (:mod:`cosim.checks.crosscheck`): reference +- RelTol x
the reference's range for a Real signal; a Boolean must match at every row (drawn as steps, the rows
that differ marked).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np


def file_name(case: str, signal: str) -> str:
    """``<case>__<signal>.png`` with every character a file name may not hold replaced."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", f"{case}__{signal}") + ".png"


def _draw(ax, t, y, y_ref, band: float, boolean: bool, rel_tol: float) -> None:
    draw = ax.step if boolean else ax.plot
    if not boolean:
        ax.fill_between(t, y_ref - band, y_ref + band, color="0.8", label=f"tolerance band (RelTol {rel_tol:g})")
    draw(t, y_ref, color="k", lw=1.2, label="reference")
    draw(t, y, color="C1", lw=1.0, ls="--", label="result")
    ax.grid(alpha=0.3)


def plot_signal(path: str | Path, case: str, signal: str, time: np.ndarray, result: np.ndarray,
                reference: np.ndarray, rel_tol: float, scale: float, boolean: bool) -> None:
    """Three panels: the whole run with the span beyond the tolerance shaded; that span enlarged with
    the band; the difference on a log scale against the tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(time), len(result), len(reference))
    t, y, y_ref = (np.asarray(a[:n], float) for a in (time, result, reference))
    diff = np.abs(y - y_ref)
    band = 0.0 if boolean else rel_tol * scale
    beyond = np.flatnonzero(diff > band)
    first, last = (beyond[0], beyond[-1]) if len(beyond) else (0, n - 1)
    margin = max(5, (last - first) // 2)
    zoom = slice(max(first - margin, 0), min(last + margin, n - 1) + 1)
    fig, (whole, near, below) = plt.subplots(3, 1, figsize=(9, 8), height_ratios=(2, 2, 1.3))
    _draw(whole, t, y, y_ref, band, boolean, rel_tol)
    whole.axvspan(t[first], t[last], color="C3", alpha=0.12, label="beyond the tolerance")
    whole.set_title(f"{case}: {signal}")
    whole.legend(loc="best", fontsize=8)
    _draw(near, t[zoom], y[zoom], y_ref[zoom], band, boolean, rel_tol)
    near.plot([t[first]], [y[first]], "o", color="C3", label=f"first beyond, t = {t[first]:.6g} s")
    near.set_title(f"enlarged: t = {t[zoom][0]:.6g} .. {t[zoom][-1]:.6g} s", fontsize=9)
    near.legend(loc="best", fontsize=8)
    floor = band / 1e3 if band > 0 else 0.5
    below.semilogy(t, np.maximum(diff, floor), color="C3", lw=1.0, label="|result - reference|")
    if band > 0:
        below.axhline(band, color="k", lw=0.8, ls="--", label=f"tolerance {band:.3g}")
    below.set_ylim(bottom=floor)
    below.set_xlabel("time [s]")
    below.set_ylabel("difference")
    below.legend(loc="best", fontsize=8)
    below.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
