"""How far the co-simulation is from the continuous truth, and how that shrinks with the step.

For each of the eight systems and each communication step h (0.5, 1, 2, 5 ms; the controller's Ts
set to h), the paper's scenario without measurement noise (plant.noise_power = 0) is run

* through the FMUs with the abs-cosim master (``cosim.run.simulate``), Gauss-Seidel and Jacobi, and
* as the monolithic truth (``cosim.engines.truth.integrate_closed_loop``: the plant core integrated by solve_ivp, DOP853,
  rtol 1e-10, atol 1e-12, the reference and controller sampled every h with zero-order hold),

and compared on the samples both runs have until the first standstill: RMS and largest difference of
the true slip (also the RMS while the car is faster than 10 m/s), and the stopping-distance
difference (co-simulation minus truth). The last table
put that in scale: the truth at h against the truth at 0.5 ms (how much the sampled controller itself
changes with its sample time; not a co-simulation error).

    python benchmarks/step_convergence.py [--steps 0.5 1 2 5] [--systems pid-constant ...] [--out build]

Prints the tables and the observed convergence orders (least-squares slope of log(slip RMS) over
log(h)), and writes ``<out>/step_convergence.csv`` and ``<out>/step_convergence.md``.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim import scenario  # noqa: E402
from cosim import registry

from cosim.engines import truth  # noqa: E402
from cosim.run import simulate  # noqa: E402
from cosim.ssp import read_system  # noqa: E402

ALGORITHMS = ("gauss-seidel", "jacobi")
COLUMNS = ("system", "step_ms", "algorithm", "slip_rms", "slip_max", "slip_rms_fast", "distance_mm", "stop_time_ms",
           "truth_distance_m", "sampling_slip_rms", "sampling_distance_mm")


def subsample(fine: np.ndarray, ratio: int) -> np.ndarray:
    """Every ``ratio``-th row (the fine run on a coarse grid); a stop inside the coarse step counts at
    the next coarse sample (the fine run ends at its stop, so that is its last row)."""
    rows = fine[::ratio]
    if (len(fine) - 1) % ratio:
        rows = np.concatenate([rows, fine[-1:]])
        rows["time"][-1] = rows["time"][-2] + ratio * (fine["time"][1] - fine["time"][0])
    return rows


def run(names, steps_ms, fmu_dir=None, progress=print):
    out = []
    finest = min(steps_ms)
    for name in names:
        controller, reference = registry.SYSTEMS[name]
        values = scenario.scenario(controller, reference)
        plant = {**values["plant"], "noise_power": 0.0}
        ctrl = {k: v for k, v in values["controller"].items() if k != "Ts"}
        system = read_system(ROOT / "ssp" / name, fmu_dir=fmu_dir)
        truths = {}
        for h_ms in sorted(steps_ms):
            h = h_ms * 1e-3
            t0 = time.perf_counter()
            truths[h_ms] = truth.integrate_closed_loop(controller, reference, h, plant, ctrl, values["reference"])
            t_truth = time.perf_counter() - t0
            ratio = round(h_ms / finest)
            sampling = truth.compare(subsample(truths[finest], ratio), truths[h_ms]) if h_ms != finest else None
            for algorithm in ALGORITHMS:
                t0 = time.perf_counter()
                result = simulate(system, algorithm, {"plant": {"noise_power": 0.0}, "controller": {"Ts": h}}, step=h)
                if result.error:
                    raise RuntimeError(f"{name} {algorithm} h = {h_ms} ms: {result.error}")
                t_cosim = time.perf_counter() - t0
                d = truth.compare(result.data, truths[h_ms])
                out.append({"system": name, "step_ms": h_ms, "algorithm": algorithm, "slip_rms": d.slip_rms,
                            "slip_max": d.slip_max, "slip_rms_fast": d.slip_rms_fast,
                            "distance_mm": 1e3 * d.distance, "stop_time_ms": 1e3 * d.stop_time,
                            "truth_distance_m": d.truth_distance,
                            "sampling_slip_rms": sampling.slip_rms if sampling else 0.0,
                            "sampling_distance_mm": 1e3 * sampling.distance if sampling else 0.0})
                if progress:
                    progress(f"{name:14s} h = {h_ms:3g} ms {algorithm:12s} slip RMS {d.slip_rms:9.2e}  "
                             f"distance {1e3 * d.distance:+9.4f} mm   (truth {t_truth:4.1f} s, FMUs {t_cosim:4.1f} s)")
        system.cleanup()
    return out


def orders(rows, metric="slip_rms"):
    """(system, algorithm) -> slope of log(metric) over log(h), by least squares over all steps."""
    slopes = {}
    for key in sorted({(r["system"], r["algorithm"]) for r in rows}):
        pts = [(r["step_ms"], r[metric]) for r in rows if (r["system"], r["algorithm"]) == key and r[metric] > 0]
        if len(pts) >= 2:
            slopes[key] = float(np.polyfit(np.log([p[0] for p in pts]), np.log([p[1] for p in pts]), 1)[0])
    return slopes


def _table(rows, steps, names, cell, slopes=None):
    get = {(r["system"], r["algorithm"], r["step_ms"]): r for r in rows}
    head = "| system | alg | " + " | ".join(f"h = {s:g} ms" for s in steps) + (" | order |" if slopes else " |")
    lines = [head, "|" + "---|" * (len(steps) + 2 + bool(slopes))]
    for name in names:
        for alg, label in (("gauss-seidel", "GS"), ("jacobi", "J")):
            cells = [cell(get[(name, alg, s)]) if (name, alg, s) in get else "" for s in steps]
            if slopes:
                order = slopes.get((name, alg))
                cells.append(f"{order:.2f}" if order is not None else "")
            lines.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
    return lines


def markdown(rows, wall) -> str:
    steps = sorted({r["step_ms"] for r in rows})
    names = list(dict.fromkeys(r["system"] for r in rows))
    get = {(r["system"], r["algorithm"], r["step_ms"]): r for r in rows}
    lines = ["# Co-simulation against the monolithic truth", "",
             "The paper's scenario without measurement noise, every system through its FMUs (abs-cosim master, "
             "GS = Gauss-Seidel, J = Jacobi) at the communication step h with the controller's Ts = h, against "
             "the truth at the same h (`cosim.engines.truth`: the plant core by solve_ivp, DOP853, rtol 1e-10, atol "
             "1e-12, the reference and the controller sampled every h with zero-order hold). Differences over "
             "the samples both runs have until standstill. Produced by `python benchmarks/step_convergence.py` "
             f"in {wall:.0f} s.", "",
             "## Slip RMS difference over the braking [-] / stopping distance, co-simulation minus truth [mm]", ""]
    lines += _table(rows, steps, names, lambda r: f"{r['slip_rms']:.2e} / {r['distance_mm']:+.3g}",
                    orders(rows, "slip_rms"))
    lines += ["", "## Slip RMS difference while the car is faster than 10 m/s [-]", "",
              "The first half of the braking, away from the switch-off at 3 m/s, the wheel lock after it and the "
              "low-speed limit cycles of the sampled PID loops.", ""]
    lines += _table(rows, steps, names, lambda r: f"{r['slip_rms_fast']:.2e}", orders(rows, "slip_rms_fast"))
    lines += ["", "Order: least-squares slope of log(difference) over log(h), all steps.", "",
              "## Scale: the truth at h against the truth at the finest step", "",
              "How much the sampled controller itself changes with Ts (not a co-simulation error): slip RMS / "
              "stopping distance [mm].", "",
              "| system | " + " | ".join(f"h = {s:g} ms" for s in steps) + " |", "|" + "---|" * (len(steps) + 1)]
    for name in names:
        cells = [f"{get[(name, 'jacobi', s)]['sampling_slip_rms']:.2e} / "
                 f"{get[(name, 'jacobi', s)]['sampling_distance_mm']:+.3g}" for s in steps]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    one = [(n, get[(n, "jacobi", 1.0)]["truth_distance_m"]) for n in names if (n, "jacobi", 1.0) in get]
    if one:
        lines += ["", "Truth stopping distance at h = 1 ms [m]: " + ", ".join(f"{n} {d:.4f}" for n, d in one) + "."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.5, 1.0, 2.0, 5.0], help="steps [ms]")
    ap.add_argument("--systems", nargs="+", default=list(registry.SYSTEMS), choices=list(registry.SYSTEMS))
    ap.add_argument("--fmus", default=None, help="folder of the built FMUs (default build/fmus)")
    ap.add_argument("--out", default=str(ROOT / "build"), help="folder for the CSV and markdown (default build/)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = run(args.systems, args.steps, Path(args.fmus) if args.fmus else None)
    wall = time.perf_counter() - t0
    md = markdown(rows, wall)
    print()
    print(md)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "step_convergence.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    (out / "step_convergence.md").write_text(md)
    print(f"\nwrote {out / 'step_convergence.csv'} and {out / 'step_convergence.md'} ({wall:.0f} s)")


if __name__ == "__main__":
    main()
