"""The paper's experiment reproduced through the FMUs and the master, its claims measured.

``main_report(out_dir)`` (the command ``abs-cosim report -o docs/report``) builds the FMUs and SSP
systems if needed, runs every braking simulation of the report through :func:`cosim.run.simulate`
(FMUs through the master, Jacobi, 1 ms) in worker processes, and writes into ``out_dir``:

* the simulated figures of the paper (MODEL.md section 4) as PNGs: Fig. 3 (friction), Figs. 6-7
  (PID vs GPID, constant reference: slip, stopping distance), Fig. 8 (SMC vs GSMC, constant), Figs.
  9-10 (velocity-dependent reference), with the locked-wheel full brake (ABS off from t = 0) as the
  baseline of the stopping-distance figures; figures use noise seed 0;
* the metrics of :mod:`cosim.metrics` plus the report's own (:data:`EXTRA_COLUMNS`) per controller
  and reference over ``seeds`` noise seeds, mean +- standard deviation (CSV and Markdown), and every
  single run (``runs.csv``);
* the paper's claims with a verdict each (``claims.csv``, ``claims.md``);
* the noise question: the paper's "noise power 1e-5" under its readings (``noise.csv``, ``noise.md``,
  ``noise.png``);
* the paper's open question: GSMC against the gray predictor's step size H and window n on the dry
  rig curve and on snow (heat maps ``grid_<road>.png``, ``grid_<road>.csv``);

and ``REPORT.md`` beside ``out_dir`` (default), written from those numbers with the pictures embedded.

The main process never loads an FMU (pythonfmu FMUs run in the importing interpreter); a worker that
dies is replaced and its unfinished runs are repeated (at most :data:`MAX_RESTARTS` times).
"""
from __future__ import annotations

import csv
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .. import metrics as _metrics
from .. import scenario as _scenario

ROOT = Path(__file__).resolve().parent.parent

CONTROLLERS = ("pid", "gpid", "smc", "gsmc")
REFERENCES = ("constant", "velocity")
LABELS = {"pid": "PID", "gpid": "GPID", "smc": "SMC", "gsmc": "GSMC", "locked": "locked wheel (no ABS)"}
COLORS = {"pid": "C0", "gpid": "C3", "smc": "C2", "gsmc": "C1", "locked": "black"}
#: Line style and width per controller, so that overlapping curves stay distinguishable.
STYLES = {"pid": ("-", 2.6), "gpid": ((0, (5, 2)), 1.5), "smc": ("-", 2.6), "gsmc": ((0, (5, 2)), 1.5),
          "locked": (":", 2.2)}
SYSTEM_NAMES = tuple(f"{c}-{r}" for r in REFERENCES for c in CONTROLLERS)

#: Upper bound of every run [s]; runs end when the car is at rest (plant.stopped).
STOP_TIME = 30.0
#: The initial transient excluded from the tracking criterion and the window of the transient
#: overshoot [s] (about 4x the PID's rise time to the settling band).
TRANSIENT = 0.3
#: Band of the tracking criterion and of the convergence ("reach") time: the settling band of
#: :mod:`cosim.metrics` (0.02, 10 % of the paper's reference slip 0.2).
BAND = _metrics.SETTLING_BAND
#: A controller tracks the reference if |slip - slip_ref| <= BAND for at least this fraction of the
#: ABS-active time after TRANSIENT.
TRACK_FRACTION = 0.9
#: "About the same" stopping distance: the controllers' mean distances within this relative spread.
DISTANCE_TOLERANCE = 0.05
#: A claim "holds" when its inequality holds in at least this fraction of the (paired) seeds.
CONSISTENT = 0.9
#: The locked-wheel baseline: the low-speed switch above any speed turns the ABS off from t = 0.
LOCKED_V_MIN = 100.0
#: Worker restarts allowed after a worker process died.
MAX_RESTARTS = 3

#: Readings of the paper's "noise power 1e-5" (section V; sample time not given). name -> (plant
#: parameters, description). "variance" is the project's choice (cosim.scenario.PAPER_NOISE).
NOISE_READINGS: dict[str, tuple[dict[str, float], str]] = {
    "variance": ({"noise_power": _scenario.PAPER_NOISE["noise_power"],
                  "noise_sample_time": _scenario.PAPER_NOISE["noise_sample_time"]},
                 "1e-5 is the variance of the 1 ms samples (Simulink power 1e-8 at Tn = 1 ms)"),
    "simulink": ({"noise_power": 1e-5, "noise_sample_time": 1e-3},
                 "Simulink band-limited white noise, power 1e-5 at the 1 ms step (variance = power / Tn)"),
    "simulink-tn0.1": ({"noise_power": 1e-5, "noise_sample_time": 0.1},
                       "Simulink power 1e-5 at the block's default sample time Tn = 0.1 s"),
    "none": ({"noise_power": 0.0, "noise_sample_time": 1e-3}, "no noise"),
}
MAIN_READING = "variance"
#: The other master algorithm, run on a few seeds to check that no verdict hangs on the one-step
#: delay of Jacobi.
GAUSS_SEIDEL = "gauss-seidel"

#: The gray predictor grid of the open question.
GRID_H = tuple(range(1, 21))
GRID_N = tuple(range(4, 11))
QUICK_GRID_H = (1, 5, 10, 20)
QUICK_GRID_N = (4, 5, 8)
DEFAULT_H, DEFAULT_N = 10, 5

#: Roads of the open question: name -> (label, base system, parameter overrides). On snow the plant,
#: the reference table and the controller's nominal friction model are the LuGre curves (8) of the
#: snow preset (there is no low-friction Inteco curve; dry LuGre makes the rig's lever
#: self-energising, see controllers.smc).
ROADS: dict[str, tuple[str, str, dict[str, dict[str, Any]]]] = {
    "dry": ("dry rig (Inteco curve (7)), constant reference 0.2", "gsmc-constant", {}),
    "snow": ("snow (LuGre (8), snow preset), velocity reference lambda*(V) of snow", "gsmc-velocity", {
        "plant": {"friction_model": "lugre", "road": "snow"},
        "reference": {"mode": "velocity", "road": "snow"},
        "controller": {"friction_model": "lugre", "road": "snow"},
    }),
}

#: Other low-friction presets, run once (GSMC, velocity reference of the same road) to show why the
#: open question uses snow.
PROBE_ROADS = ("wet", "ice")

#: The report's metrics beyond cosim.metrics: name -> (label, unit, format).
EXTRA_COLUMNS: dict[str, tuple[str, str, str]] = {
    "reach_time": (f"convergence time (first |e| < {BAND})", "s", "{:.3f}"),
    "transient_overshoot": (f"transient overshoot (first {TRANSIENT:g} s)", "-", "{:.4f}"),
    "late_mean_error": ("steady-state error (mean e, 2nd half of ABS on)", "-", "{:+.4f}"),
    "late_std": ("fluctuation (std e, 2nd half of ABS on)", "-", "{:.4f}"),
    "tracking_fraction": (f"time within ±{BAND} after {TRANSIENT:g} s", "-", "{:.3f}"),
    "error_p90": (f"90th percentile of |e| after {TRANSIENT:g} s", "-", "{:.4f}"),
    "max_slip_active": ("largest slip while ABS on", "-", "{:.3f}"),
    "noise_std": ("std of the slip measurement noise", "-", "{:.4f}"),
}


def columns() -> dict[str, tuple[str, str, str]]:
    """Every metric of the report: cosim.metrics.COLUMNS, then EXTRA_COLUMNS."""
    return {**_metrics.COLUMNS, **EXTRA_COLUMNS}


# -- metrics of one run -------------------------------------------------------------------------
def extra_metrics(data: np.ndarray, band: float = BAND) -> dict[str, float]:
    """The metrics of :data:`EXTRA_COLUMNS` of one run (true slip, while the ABS is active).

    * reach_time: from the start of braking to the first active sample with |e| < band (NaN: never);
    * transient_overshoot: max(e, 0) over the active samples of the first TRANSIENT seconds;
    * late_mean_error, late_std: mean and std of e over the second half (in time) of the ABS-active
      interval - the steady-state error and the fluctuation about it;
    * tracking_fraction: the fraction of active samples after TRANSIENT with |e| <= band;
    * error_p90: the 90th percentile of |e| over the same samples (the band the slip keeps 90 % of
      that time: the tracking criterion holds iff error_p90 <= band, up to ties);
    * max_slip_active: the largest slip while active (a locked wheel shows as ~1);
    * noise_std: std of slip_measured - slip over the run.
    """
    t = data["time"]
    stopped = np.flatnonzero(data["plant.stopped"])
    end = int(stopped[0]) if len(stopped) else len(t) - 1
    slip = data["plant.slip"]
    e = slip - data["reference.slip_ref"]
    active = data["controller.abs_active"].astype(bool).copy()
    active[end + 1:] = False
    out = dict.fromkeys(EXTRA_COLUMNS, math.nan)
    out["noise_std"] = float(np.std(data["plant.slip_measured"][: end + 1] - slip[: end + 1]))
    idx = np.flatnonzero(active)
    if len(idx) == 0:
        return out
    t0 = t[0]
    ta, ea = t[idx], e[idx]
    inside = np.flatnonzero(np.abs(ea) < band)
    out["reach_time"] = float(ta[inside[0]] - t0) if len(inside) else math.nan
    early = ta - t0 <= TRANSIENT
    out["transient_overshoot"] = float(max(ea[early].max(), 0.0)) if early.any() else 0.0
    late = ta >= ta[0] + 0.5 * (ta[-1] - ta[0])
    out["late_mean_error"] = float(ea[late].mean())
    out["late_std"] = float(ea[late].std())
    after = ta - t0 >= TRANSIENT
    if after.any():
        out["tracking_fraction"] = float(np.mean(np.abs(ea[after]) <= band))
        out["error_p90"] = float(np.percentile(np.abs(ea[after]), 90.0))
    out["max_slip_active"] = float(slip[idx].max())
    return out


def run_metrics(data: np.ndarray) -> dict[str, float]:
    """cosim.metrics.compute plus :func:`extra_metrics` of one run."""
    m = _metrics.compute(data).as_dict()
    m.update(extra_metrics(data))
    return m


# -- jobs and workers ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One braking run: ``system`` (a name of SYSTEM_NAMES) with parameter overrides."""

    key: tuple
    system: str
    params: dict[str, dict[str, Any]]
    keep: bool = False               # return the recorded data (for the figures)
    algorithm: str = "jacobi"        # master algorithm


@dataclass
class Outcome:
    key: tuple
    metrics: dict[str, float] | None
    data: np.ndarray | None = None
    error: str | None = None
    stopped: bool = True
    wall_time: float = 0.0


_WORKER_SYSTEMS: dict[str, Any] = {}


def _init_worker(descriptions: dict[str, Any]) -> None:
    _WORKER_SYSTEMS.clear()
    _WORKER_SYSTEMS.update(descriptions)


def _run_job(job: Job) -> Outcome:
    from ..run import simulate

    start = time.perf_counter()
    try:
        result = simulate(_WORKER_SYSTEMS[job.system], algorithm=job.algorithm, parameters=job.params,
                          stop_time=STOP_TIME)
    except Exception as error:  # a configuration or FMU error: report it, do not kill the worker
        return Outcome(job.key, None, error=f"{type(error).__name__}: {error}")
    wall = time.perf_counter() - start
    if result.error or len(result.data) < 2:
        return Outcome(job.key, None, error=result.error or "no results", wall_time=wall)
    return Outcome(job.key, run_metrics(result.data), result.data if job.keep else None,
                   stopped=result.stopped_by != "stop time", wall_time=wall)


class Progress:
    """A text progress bar on stderr: redrawn in place on a terminal, a line per 10 % otherwise.

    ``enabled`` False makes it silent; a callable is called as ``callable(done, total, label)``.
    """

    def __init__(self, total: int, enabled: bool | Callable[[int, int, str], None] = True, stream=None):
        self.total, self.done, self.start = max(total, 1), 0, time.perf_counter()
        self.callback = enabled if callable(enabled) else None
        self.enabled = bool(enabled) and self.callback is None
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self._last_decile = -1
        self.label = ""

    def update(self, label: str = "", n: int = 1) -> None:
        self.done += n
        if label:
            self.label = label
        if self.callback:
            self.callback(self.done, self.total, self.label)
        if not self.enabled:
            return
        frac = min(self.done / self.total, 1.0)
        elapsed = time.perf_counter() - self.start
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.nan
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        text = (f"report [{bar}] {self.done}/{self.total} runs {100 * frac:3.0f}%  "
                f"{_duration(elapsed)} elapsed, ~{_duration(eta)} left  {self.label}")
        if self.tty:
            self.stream.write("\r" + text[:150].ljust(150))
        elif int(10 * frac) != self._last_decile:
            self._last_decile = int(10 * frac)
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        if self.enabled:
            self.stream.write(("\r" + " " * 150 + "\r" if self.tty else "") + text + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def run_jobs(jobs: Sequence[Job], descriptions: dict[str, Any], workers: int, progress: Progress
             ) -> dict[tuple, Outcome]:
    """Run ``jobs`` in ``workers`` processes; a dead worker is replaced and its runs repeated."""
    import multiprocessing

    results: dict[tuple, Outcome] = {}
    pending = list(jobs)
    restarts = 0
    context = multiprocessing.get_context("spawn")
    while pending:
        try:
            with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                                     initargs=(descriptions,)) as pool:
                futures = {pool.submit(_run_job, job): job for job in pending}
                for future in as_completed(futures):
                    outcome = future.result()
                    job = futures[future]
                    results[job.key] = outcome
                    progress.update(" ".join(map(str, job.key)))
        except BrokenProcessPool:
            restarts += 1
            pending = [job for job in pending if job.key not in results]
            progress.message(f"a worker process died; restarting ({restarts}/{MAX_RESTARTS}), "
                             f"{len(pending)} runs to repeat")
            if restarts > MAX_RESTARTS:
                for job in pending:
                    results[job.key] = Outcome(job.key, None, error="worker process died")
                break
            continue
        pending = [job for job in pending if job.key not in results]
    return results


# -- statistics ---------------------------------------------------------------------------------
def stats(values: Iterable[float]) -> tuple[float, float, int, int]:
    """(mean, std, number of finite values, number of values); std with ddof 1 (0 for one value)."""
    v = np.asarray(list(values), dtype=float)
    finite = v[np.isfinite(v)]
    if len(finite) == 0:
        return math.nan, math.nan, 0, len(v)
    std = float(np.std(finite, ddof=1)) if len(finite) > 1 else 0.0
    return float(np.mean(finite)), std, len(finite), len(v)


def fmt_stats(key: str, values: Iterable[float], cols: Mapping[str, tuple[str, str, str]] | None = None) -> str:
    """"mean +- std" in the metric's format; "never" if no value is finite; "(k/N)" if some are not."""
    fmt = (cols or columns())[key][2]
    mean, std, k, n = stats(values)
    if k == 0:
        return "never" if key in ("settling_time", "reach_time") else "n/a"
    text = f"{fmt.format(mean)} ± {fmt.replace('+', '').format(std)}"
    return text if k == n else f"{text} ({k}/{n})"


# -- the report ---------------------------------------------------------------------------------
@dataclass
class Settings:
    seeds: int
    grid_h: tuple[int, ...]
    grid_n: tuple[int, ...]
    grid_seeds: int            # seeds of the default (H, n) cell on each road, for the spread
    control_seeds: int         # seeds of the SMC with delta / 2 (explains GSMC vs SMC)
    noise_seeds: int           # seeds of each alternative noise reading
    algorithm_seeds: int = 0   # seeds of the Gauss-Seidel check of the claims
    probes: bool = True        # run the wet and ice probes (PROBE_ROADS)


@dataclass
class Runs:
    """Outcomes by job key, with accessors."""

    outcomes: dict[tuple, Outcome]
    failures: list[Outcome] = field(default_factory=list)

    def values(self, prefix: tuple, key: str) -> list[float]:
        """``key`` of every run whose job key starts with ``prefix`` (failed runs give NaN)."""
        out = []
        for k, o in self.outcomes.items():
            if k[: len(prefix)] == prefix:
                out.append(o.metrics[key] if o.metrics else math.nan)
        return out

    def by_seed(self, prefix: tuple, key: str) -> dict[int, float]:
        return {k[-1]: (o.metrics[key] if o.metrics else math.nan)
                for k, o in self.outcomes.items() if k[: len(prefix)] == prefix and len(k) == len(prefix) + 1}

    def data(self, key: tuple) -> np.ndarray | None:
        o = self.outcomes.get(key)
        return None if o is None else o.data


def make_jobs(s: Settings) -> list[Job]:
    """Every run of the report."""
    jobs: list[Job] = []

    def noise(reading: str, seed: int) -> dict[str, Any]:
        return {**NOISE_READINGS[reading][0], "seed": seed}

    for name in SYSTEM_NAMES:
        for seed in range(s.seeds):
            jobs.append(Job(("main", name, seed), name, {"plant": noise(MAIN_READING, seed)}, keep=seed == 0))
    jobs.append(Job(("locked", "pid-constant", 0), "pid-constant",
                    {"plant": noise(MAIN_READING, 0), "controller": {"v_min": LOCKED_V_MIN}}, keep=True))
    for reading in NOISE_READINGS:
        if reading == MAIN_READING:
            continue
        count = 1 if reading == "none" else s.noise_seeds
        for name in SYSTEM_NAMES:
            for seed in range(count):
                keep = seed == 0 and name in ("pid-constant", "gsmc-constant")
                jobs.append(Job(("noise", reading, name, seed), name, {"plant": noise(reading, seed)}, keep=keep))
    for name in SYSTEM_NAMES:
        for seed in range(s.algorithm_seeds):
            jobs.append(Job(("algo", GAUSS_SEIDEL, name, seed), name, {"plant": noise(MAIN_READING, seed)},
                            algorithm=GAUSS_SEIDEL))
    for name in ("smc-constant", "smc-velocity"):
        for seed in range(s.control_seeds):
            jobs.append(Job(("control", name, seed), name,
                            {"plant": noise(MAIN_READING, seed), "controller": {"delta": 0.1}}))
    for road, (_, base, _) in ROADS.items():
        for h in s.grid_h:
            for n in s.grid_n:
                jobs.append(Job(("grid", road, h, n), base, _grid_params(road, h, n, 0)))
        for seed in range(s.grid_seeds):
            jobs.append(Job(("griddefault", road, seed), base, _grid_params(road, DEFAULT_H, DEFAULT_N, seed)))
    for road in PROBE_ROADS if s.probes else ():
        params = {k: dict(v) for k, v in ROADS["snow"][2].items()}
        for comp in params.values():
            comp["road"] = road
        params["plant"].update(noise(MAIN_READING, 0))
        jobs.append(Job(("probe", road, 0), "gsmc-velocity", params))
    return jobs


def _grid_params(road: str, h: int, n: int, seed: int) -> dict[str, dict[str, Any]]:
    params = {k: dict(v) for k, v in ROADS[road][2].items()}
    params.setdefault("plant", {}).update({**NOISE_READINGS[MAIN_READING][0], "seed": seed})
    params.setdefault("controller", {}).update(H=h, n=n)
    return params


def best_cell_jobs(s: Settings, best: tuple[int, int] | None) -> list[Job]:
    """The recommended (H, n) on each road over the seeds of the "griddefault" runs (none if it is the
    paper's cell, which those runs already cover)."""
    if not best or tuple(best) == (DEFAULT_H, DEFAULT_N):
        return []
    return [Job(("gridbest", road, seed), ROADS[road][1], _grid_params(road, best[0], best[1], seed))
            for road in ROADS for seed in range(s.grid_seeds)]


def prepare_systems() -> dict[str, Any]:
    """Build the FMUs and pack the SSP systems if needed; read every system (FMUs extracted)."""
    from ..build import build_all
    from ..ssp import pack, read_system

    fmu_dir = ROOT / "build" / "fmus"
    build_all(fmu_dir)
    out = {}
    for name in SYSTEM_NAMES:
        path, _ = pack(name, ROOT / "build" / "ssp", fmu_dir=fmu_dir)
        out[name] = read_system(path, fmu_dir=fmu_dir)
    return out


def main_report(out_dir: str | Path = "docs/report", seeds: int = 20, quick: bool = False,
                progress: bool | Callable[[int, int, str], None] = True, jobs: int | None = None,
                markdown: str | Path | None = None, grid: tuple[Sequence[int], Sequence[int]] | None = None,
                noise_seeds: int | None = None) -> Path:
    """Run the report's simulations and write its figures, tables and REPORT.md; returns REPORT.md.

    Parameters
    ----------
    out_dir : folder of the figures and tables (created).
    seeds : noise seeds 0 .. seeds-1 of every controller and reference (>= 2).
    quick : the reduced H x n grid (H in QUICK_GRID_H, n in QUICK_GRID_N), 2 seeds for the spreads of
        the grid and of the control experiment, and no wet/ice probe runs.
    progress : a progress bar on stderr (True), silent (False), or ``callable(done, total, label)``.
    jobs : worker processes (default: the number of CPUs).
    markdown : path of the Markdown report (default: ``out_dir/../REPORT.md``).
    grid : (H values, n values) instead of the full or quick grid.
    noise_seeds : seeds of each alternative noise reading (default: ``seeds``).
    """
    if not isinstance(seeds, int) or seeds < 2:
        raise ValueError(f"seeds = {seeds!r} is not allowed: a spread needs at least 2 noise seeds")
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs = {jobs!r} is not allowed: the number of worker processes must be >= 1")
    if noise_seeds is not None and (not isinstance(noise_seeds, int) or noise_seeds < 1):
        raise ValueError(f"noise_seeds = {noise_seeds!r} is not allowed: at least 1 seed per noise reading")
    if grid is not None:
        bad = [h for h in grid[0] if int(h) < 1] + [n for n in grid[1] if int(n) < 4]
        if bad or not grid[0] or not grid[1]:
            raise ValueError(f"grid = {grid!r} is not allowed: H values must be >= 1 and n values >= 4")
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md_path = Path(markdown) if markdown else out.parent / "REPORT.md"
    gh, gn = grid if grid else ((QUICK_GRID_H, QUICK_GRID_N) if quick else (GRID_H, GRID_N))
    s = Settings(seeds=seeds, grid_h=tuple(int(h) for h in gh), grid_n=tuple(int(n) for n in gn),
                 grid_seeds=min(seeds, 2 if quick else 10), control_seeds=min(seeds, 2 if quick else seeds),
                 noise_seeds=seeds if noise_seeds is None else noise_seeds, probes=not quick,
                 algorithm_seeds=min(seeds, 2 if quick else 5))
    workers = max(1, jobs or os.cpu_count() or 1)
    job_list = make_jobs(s)
    total_runs = len(job_list) + len(ROADS) * s.grid_seeds
    bar = Progress(total_runs, progress)
    bar.message(f"abs-cosim report: building/reading the FMUs and systems, then {total_runs} runs "
                f"on {workers} worker(s)")
    descriptions = prepare_systems()
    try:
        outcomes = run_jobs(job_list, descriptions, workers, bar)
        # stage 2: the recommended (H, n) over the seeds of the paper's cell, for a paired comparison
        second = best_cell_jobs(s, recommend(Runs(outcomes), s).get("both"))
        outcomes.update(run_jobs(second, descriptions, workers, bar))
        if len(second) < len(ROADS) * s.grid_seeds:
            bar.update("the recommended cell is the paper's", n=len(ROADS) * s.grid_seeds - len(second))
    finally:
        bar.close()
        for d in descriptions.values():
            d.cleanup()
    runs = Runs(outcomes, [o for o in outcomes.values() if o.error])
    sim_time = time.perf_counter() - started
    bar.message("abs-cosim report: figures and tables")
    figures = write_figures(out, runs, s)
    tables = write_tables(out, runs, s)
    total = time.perf_counter() - started
    write_markdown(md_path, out, runs, s, figures, tables, {"simulation": sim_time, "total": total,
                                                            "workers": workers, "runs": len(outcomes)})
    bar.message(f"abs-cosim report: wrote {md_path} and {len(figures) + len(tables)} files in {out} "
                f"({_duration(total)})")
    return md_path


# -- figures ------------------------------------------------------------------------------------
def _figure(*args, **kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def _active_span(data: np.ndarray) -> tuple[float, float]:
    t = data["time"]
    a = data["controller.abs_active"].astype(bool)
    return (float(t[a][0]), float(t[a][-1])) if a.any() else (float(t[0]), float(t[-1]))


def _end(data: np.ndarray) -> int:
    stopped = np.flatnonzero(data["plant.stopped"])
    return int(stopped[0]) if len(stopped) else len(data) - 1


def plot_slip_pair(path: Path, runs: Sequence[tuple[str, np.ndarray]], title: str, noise_label: str) -> None:
    """Slip of two controllers vs time: the whole run (top) and the ABS-active phase zoomed (bottom)."""
    fig = _figure(figsize=(10.0, 7.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, height_ratios=(1.0, 1.25))
    first = runs[0][1]
    for ax in (top, bottom):
        ax.plot(first["time"], first["reference.slip_ref"], color="black", lw=1.6, ls="--",
                label="reference $\\lambda_R$", zorder=5)
    ref = first["reference.slip_ref"]
    bottom.fill_between(first["time"], ref - BAND, ref + BAND, color="0.85", lw=0,
                        label=f"$\\lambda_R \\pm$ {BAND:g} (settling band)")
    for ctrl, d in runs:
        end = _end(d)
        t = d["time"][: end + 1]
        lo, hi = _active_span(d)
        top.plot(t, d["plant.slip"][: end + 1], color=COLORS[ctrl], lw=1.3, label=f"{LABELS[ctrl]}: slip $\\lambda$")
        top.axvline(hi, color=COLORS[ctrl], lw=0.8, ls=":")
        m = d["controller.abs_active"].astype(bool)
        bottom.plot(d["time"][m], d["plant.slip"][m], color=COLORS[ctrl], lw=1.2, label=f"{LABELS[ctrl]}: slip $\\lambda$")
    ctrl, d = runs[0]
    m = d["controller.abs_active"].astype(bool)
    bottom.plot(d["time"][m], d["plant.slip_measured"][m], color="0.45", lw=0.4, alpha=0.6,
                label=f"{LABELS[ctrl]}: measured slip ({noise_label})")
    top.text(0.995, 0.6, f"dotted line: ABS off (V < {_v_min():g} m/s),\nfull brake: the wheel locks;\n"
             "below 1 m/s the plant fades\nslip and friction to 0 (standstill)",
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


def _v_min() -> float:
    from controllers.parameters import V_MIN

    return V_MIN


def plot_distance(path: Path, panels: Sequence[tuple[str, Sequence[tuple[str, np.ndarray]]]], title: str) -> None:
    """Travelled distance (top row) and car speed (bottom row) vs time, one column per panel."""
    fig = _figure(figsize=(6.5 * len(panels) + 1.0, 7.5), layout="constrained")
    axes = fig.subplots(2, len(panels), squeeze=False, sharex="col")
    for col, (subtitle, runs) in enumerate(panels):
        dist_ax, speed_ax = axes[0][col], axes[1][col]
        for ctrl, d in runs:
            end = _end(d)
            t = d["time"][: end + 1]
            ls, lw = STYLES[ctrl]
            dist = float(d["plant.distance"][end])
            dist_ax.plot(t, d["plant.distance"][: end + 1], color=COLORS[ctrl], ls=ls, lw=lw,
                         label=f"{LABELS[ctrl]}: {dist:.2f} m in {t[-1]:.2f} s")
            speed_ax.plot(t, d["plant.vehicle_speed"][: end + 1] * 3.6, color=COLORS[ctrl], ls=ls, lw=lw,
                          label=LABELS[ctrl])
        dist_ax.set_title(subtitle, fontsize=11)
        dist_ax.set_ylabel("distance travelled [m]", fontsize=11)
        speed_ax.set_ylabel("car speed $r_2\\omega_2$ [km/h]", fontsize=11)
        speed_ax.set_xlabel("time [s]", fontsize=11)
        speed_ax.axhline(_v_min() * 3.6, color="0.5", lw=0.8, ls=":")
        speed_ax.text(0.99, _v_min() * 3.6 + 1.0, f"ABS off below {_v_min():g} m/s", ha="right", va="bottom",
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
    end = _end(d)
    t = d["time"][: end + 1]
    fig = _figure(figsize=(10.0, 8.0), layout="constrained")
    a1, a2, a3 = fig.subplots(3, 1, sharex=True)
    a1.plot(t, d["plant.slip"][: end + 1], color="black", lw=1.5, label="wheel slip $\\lambda$")
    a1.plot(t, d["plant.friction_coefficient"][: end + 1], color="C1", lw=1.3, label="friction coefficient $\\mu$")
    a1.set_ylabel("slip, $\\mu$ [-]", fontsize=11)
    a1.set_ylim(-0.02, 1.05)
    a2.plot(t, d["plant.vehicle_speed"][: end + 1] * 3.6, color="C0", lw=1.5, label="car speed $r_2\\omega_2$")
    a2.plot(t, d["plant.wheel_speed"][: end + 1] * 3.6, color="C3", lw=1.5, label="wheel speed $r_1\\omega_1$")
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
    fig = _figure(figsize=(9.0, 4.8), layout="constrained")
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
                      color=["C0", "C3", "C2", "C1"], alpha=1.0 if i == 0 else 0.55, edgecolor="black",
                      label=f"{ref} reference" + (" (solid)" if i == 0 else " (light)"))
        for b, m in zip(bars, means):
            ax.text(b.get_x() + b.get_width() / 2, m + 0.3, f"{m:.2f}", ha="center", va="bottom", fontsize=8)
    locked = runs.values(("locked",), "stopping_distance")[0]
    ax.axhline(locked, color="black", ls="--", lw=1.2, label=f"locked wheel, no ABS: {locked:.2f} m")
    ax.set_xticks(x, [LABELS[c] for c in CONTROLLERS])
    ax.set_ylabel("stopping distance [m]", fontsize=11)
    top = max(locked, max(runs.values(("main",), "stopping_distance")))
    ax.set_ylim(0.0, top * 1.25)
    ax.legend(loc="upper left", fontsize=9, ncol=2)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(f"Stopping distance from 70 km/h, mean ± std over {seeds} noise seeds", fontsize=12)
    fig.savefig(path, dpi=130)


def plot_noise(path: Path, runs: Runs) -> None:
    """Measured and true slip of PID and GSMC (constant reference, seed 0) under each noise reading."""
    readings = [r for r in NOISE_READINGS if r != "none"]
    fig = _figure(figsize=(12.0, 3.2 * len(readings) + 0.6), layout="constrained")
    axes = fig.subplots(len(readings), 2, squeeze=False, sharey=True)
    for row, reading in enumerate(readings):
        for col, name in enumerate(("pid-constant", "gsmc-constant")):
            ax = axes[row][col]
            key = ("main", name, 0) if reading == MAIN_READING else ("noise", reading, name, 0)
            d = runs.data(key)
            if d is None:
                ax.text(0.5, 0.5, "run failed", transform=ax.transAxes, ha="center")
                continue
            end = _end(d)
            t = d["time"][: end + 1]
            ctrl = name.split("-")[0]
            ax.plot(t, d["plant.slip_measured"][: end + 1], color="0.6", lw=0.4, label="measured slip (controller input)")
            ax.plot(t, d["plant.slip"][: end + 1], color=COLORS[ctrl], lw=1.3, label="true slip $\\lambda$")
            ax.plot(t, d["reference.slip_ref"][: end + 1], color="black", ls="--", lw=1.2, label="reference $\\lambda_R$")
            sigma = math.sqrt(NOISE_READINGS[reading][0]["noise_power"] / NOISE_READINGS[reading][0]["noise_sample_time"])
            m = run_metrics(d)
            ax.set_title(f"{LABELS[ctrl]}, {reading}: σ = {sigma:.4g}, held {1e3 * NOISE_READINGS[reading][0]['noise_sample_time']:g} ms; "
                         f"stop {m['stopping_distance']:.1f} m", fontsize=10)
            ax.set_ylim(-0.4, 1.1)
            ax.grid(True, alpha=0.3)
            ax.set_ylabel("slip [-]", fontsize=10)
            if row == len(readings) - 1:
                ax.set_xlabel("time [s]", fontsize=10)
            if row == 0 and col == 0:
                ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("The paper's noise power 1e-5 under three readings (seed 0, constant reference 0.2)", fontsize=13)
    fig.savefig(path, dpi=120)


GRID_PANELS = (
    ("slip_rms_error", "slip RMS error while ABS on [-]", "viridis_r"),
    ("late_mean_error", "steady-state error: mean e, 2nd half of ABS on [-]", "coolwarm"),
    ("reach_time", f"convergence time (first |e| < {BAND:g}) [s]", "viridis_r"),
    ("overshoot", "slip overshoot while ABS on [-]", "viridis_r"),
    ("stopping_distance", "stopping distance [m]", "viridis_r"),
    ("torque_variation_rate", "brake-torque total variation per second [N·m/s]", "magma_r"),
)


def grid_array(runs: Runs, road: str, key: str, s: Settings) -> np.ndarray:
    """values[n index, H index] of ``key`` over the grid of ``road``."""
    a = np.full((len(s.grid_n), len(s.grid_h)), math.nan)
    for i, n in enumerate(s.grid_n):
        for j, h in enumerate(s.grid_h):
            o = runs.outcomes.get(("grid", road, h, n))
            if o and o.metrics:
                a[i, j] = o.metrics[key]
    return a


#: Heat-map cell text per metric: (scale, format); errors are printed in units of 1e-3.
_GRID_TEXT = {"slip_rms_error": (1e3, "{:.1f}"), "late_mean_error": (1e3, "{:.1f}"), "reach_time": (1.0, "{:.2f}"),
              "overshoot": (1e3, "{:.1f}"), "stopping_distance": (1.0, "{:.3f}"), "torque_variation_rate": (1.0, "{:.0f}")}


def plot_grid(path: Path, runs: Runs, road: str, s: Settings, best: tuple[int, int] | None) -> None:
    """Heat maps of GSMC metrics over H (x) and n (y) for one road, one panel per GRID_PANELS entry."""
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle

    nh, nn = len(s.grid_h), len(s.grid_n)
    fig = _figure(figsize=(max(11.0, 0.4 * nh * 2 + 3.0), 3 * (0.32 * nn + 1.3) + 1.0), layout="constrained")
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
        marks = [((DEFAULT_H, DEFAULT_N), dict(ec="white", lw=2.4, ls="-"))]
        if best:
            marks.append((best, dict(ec="red", lw=2.2, ls="--")))
        for (h, n), style in marks:
            if h in s.grid_h and n in s.grid_n:
                ax.add_patch(Rectangle((s.grid_h.index(h) - 0.5, s.grid_n.index(n) - 0.5), 1, 1, fill=False, **style))
    note = "white box: the paper's H = 10, n = 5" + (f"; red dashed box: least RMS error, H = {best[0]}, n = {best[1]}"
                                                     if best else "")
    fig.suptitle(f"GSMC vs the gray predictor's step size H and window n (noise seed 0)\n{road}: {ROADS[road][0]}\n{note}",
                 fontsize=12)
    fig.savefig(path, dpi=120)


def write_figures(out: Path, runs: Runs, s: Settings) -> dict[str, Path]:
    """Every PNG of the report; returns name -> path."""
    from ..figures import plot_friction

    figs: dict[str, Path] = {}

    def need(*keys):
        ds = [runs.data(k) for k in keys]
        return None if any(d is None for d in ds) else ds

    figs["fig03"] = out / "fig03_friction.png"
    plot_friction(figs["fig03"])
    noise_label = "noise σ = {:.2g}".format(math.sqrt(NOISE_READINGS[MAIN_READING][0]["noise_power"]
                                                      / NOISE_READINGS[MAIN_READING][0]["noise_sample_time"]))
    specs = (
        ("fig06", "fig06_slip_pid_gpid_constant.png", ("pid", "gpid"), "constant",
         "Fig. 6 — wheel slip of PID and GPID, constant reference 0.2"),
        ("fig08", "fig08_slip_smc_gsmc_constant.png", ("smc", "gsmc"), "constant",
         "Fig. 8 — wheel slip of SMC and GSMC, constant reference 0.2"),
        ("fig09", "fig09_slip_pid_gpid_velocity.png", ("pid", "gpid"), "velocity",
         "Fig. 9 — wheel slip of PID and GPID, velocity-dependent reference $\\lambda^*(V)$"),
        ("fig10", "fig10_slip_smc_gsmc_velocity.png", ("smc", "gsmc"), "velocity",
         "Fig. 10 — wheel slip of SMC and GSMC, velocity-dependent reference $\\lambda^*(V)$"),
    )
    for name, file, pair, ref, title in specs:
        ds = need(*[("main", f"{c}-{ref}", 0) for c in pair])
        if ds:
            figs[name] = out / file
            plot_slip_pair(figs[name], list(zip(pair, ds)), title + " (70 km/h, seed 0)", noise_label)
    locked = runs.data(("locked", "pid-constant", 0))
    ds = need(("main", "pid-constant", 0), ("main", "gpid-constant", 0))
    if ds and locked is not None:
        figs["fig07"] = out / "fig07_distance_pid_gpid_constant.png"
        plot_distance(figs["fig07"], [("PID and GPID, constant reference 0.2",
                                       [("pid", ds[0]), ("gpid", ds[1]), ("locked", locked)])],
                      "Fig. 7 — stopping distance of PID and GPID vs the locked wheel (70 km/h, seed 0)")
    panels = []
    for ref in REFERENCES:
        ds = need(*[("main", f"{c}-{ref}", 0) for c in CONTROLLERS])
        if ds and locked is not None:
            panels.append((f"{ref} reference", list(zip(CONTROLLERS, ds)) + [("locked", locked)]))
    if len(panels) == len(REFERENCES):
        figs["distance_all"] = out / "distance_all.png"
        plot_distance(figs["distance_all"], panels, "Stopping distance of all controllers and the locked wheel "
                                                     "(70 km/h, seed 0)")
    figs["distance_bars"] = out / "stopping_distance.png"
    plot_distance_bars(figs["distance_bars"], runs, s.seeds)
    if locked is not None:
        figs["locked"] = out / "baseline_locked_wheel.png"
        plot_baseline(figs["locked"], locked)
    figs["noise"] = out / "noise.png"
    plot_noise(figs["noise"], runs)
    for road in ROADS:
        figs[f"grid_{road}"] = out / f"grid_{road}.png"
        plot_grid(figs[f"grid_{road}"], runs, road, s, recommend(runs, s).get(road))
    return figs


# -- tables -------------------------------------------------------------------------------------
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


def _md_cell(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def _md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], align: str | None = None) -> str:
    """A Markdown table; ``align`` has one letter per column, l(eft) or r(ight) (default r)."""
    align = (align or "").ljust(len(header), "r")
    lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |",
             "|" + "|".join(":---" if align[i] == "l" else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def metrics_markdown(runs: Runs, prefix: tuple, names: Sequence[str], keys: Sequence[str] | None = None) -> str:
    """Rows: metrics; columns: systems; cells: mean ± std."""
    cols = columns()
    header = ["metric [unit]"] + [f"{LABELS[n.split('-')[0]]} {n.split('-')[1]}" for n in names]
    rows = []
    for key in keys or cols:
        label, unit, _ = cols[key]
        rows.append([f"{label} [{unit}]"] + [fmt_stats(key, runs.values(prefix + (n,), key)) for n in names])
    return _md_table(header, rows, "l")




# -- claims -------------------------------------------------------------------------------------
def prefix(reading: str, name: str) -> tuple:
    """Job-key prefix of system ``name`` under noise ``reading`` (or GAUSS_SEIDEL: the main noise
    reading with the Gauss-Seidel master)."""
    if reading == MAIN_READING:
        return ("main", name)
    if reading == GAUSS_SEIDEL:
        return ("algo", GAUSS_SEIDEL, name)
    return ("noise", reading, name)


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


def claims(runs: Runs, s: Settings, reading: str = MAIN_READING) -> list[Claim]:
    """The paper's claims measured under noise ``reading`` (criteria: the module constants)."""
    out: list[Claim] = []
    cols = columns()

    def compare(text: str, key: str, better: str, worse: str, ref: str, transform=lambda v: v, measure=None):
        p = _paired(runs, key, better, worse, ref, reading, transform)
        f = cols[key][2].replace("+", "")
        unit = cols[key][1] if cols[key][1] != "-" else ""
        n = p["seeds"]
        rel = f" ({100 * p['rel_diff']:+.0f} %)" if math.isfinite(p["rel_diff"]) else ""
        diff = f"difference {f.format(p['mean_diff'])} ± {f.format(p['std_diff'])}{rel}" if math.isfinite(p["mean_diff"]) else ""
        result = (f"{LABELS[better]} {_val(p['mean_a'], p['std_a'], p['finite_a'], n, f)} vs "
                  f"{LABELS[worse]} {_val(p['mean_b'], p['std_b'], p['finite_b'], n, f)}{' ' + unit if unit else ''}; "
                  f"{diff}").rstrip("; ")
        out.append(Claim(text, ref, measure or f"{cols[key][0]} [{cols[key][1]}]", result,
                         f"{LABELS[better]} < {LABELS[worse]} in {round(p['frac_holds'] * n)}/{n} seeds",
                         _verdict(p), p, f"{better}/{worse}"))

    for ref in REFERENCES:
        compare("GPID converges faster than PID", "reach_time", "gpid", "pid", ref)
        compare("GPID overshoots less than PID", "transient_overshoot", "gpid", "pid", ref)
        compare("GPID overshoots less than PID (whole ABS phase)", "overshoot", "gpid", "pid", ref)
        compare("GPID fluctuates less than PID", "late_std", "gpid", "pid", ref)
        compare("GSMC has less steady-state error than SMC", "late_mean_error", "gsmc", "smc", ref, transform=abs,
                measure="|steady-state error| = |mean e| over the 2nd half of ABS on [-]")
    locked = stats(runs.values(("locked",), "stopping_distance"))[0]
    for ref in REFERENCES:
        for group, members in (("PID, GPID", ("pid", "gpid")), ("SMC, GSMC", ("smc", "gsmc")),
                               ("all four", CONTROLLERS)):
            means = {c: stats(runs.values(prefix(reading, f"{c}-{ref}"), "stopping_distance"))[0] for c in members}
            spread = (max(means.values()) - min(means.values())) / min(means.values())
            seeds = [runs.by_seed(prefix(reading, f"{c}-{ref}"), "stopping_distance") for c in members]
            common = sorted(set.intersection(*(set(x) for x in seeds)))
            per_seed = [(max(x[k] for x in seeds) - min(x[k] for x in seeds)) / min(x[k] for x in seeds) for k in common]
            ok = sum(1 for v in per_seed if v <= DISTANCE_TOLERANCE)
            ps_mean, ps_std, _, _ = stats(per_seed)
            lo, hi = min(means, key=means.get), max(means, key=means.get)
            out.append(Claim(
                f"stopping distances about the same ({group})", ref,
                f"spread (max - min) / min of the mean stopping distances (criterion <= {100 * DISTANCE_TOLERANCE:g} %)",
                f"{100 * spread:.2f} %: {LABELS[lo]} {means[lo]:.3f} m to {LABELS[hi]} {means[hi]:.3f} m "
                f"(per seed {100 * ps_mean:.2f} ± {100 * ps_std:.2f} %); locked wheel {locked:.3f} m",
                f"within {100 * DISTANCE_TOLERANCE:g} % in {ok}/{len(common)} seeds",
                "holds" if spread <= DISTANCE_TOLERANCE and ok >= CONSISTENT * len(common) else "does not hold",
                {"spread": spread, "per_seed_mean": ps_mean, "per_seed_std": ps_std, "locked": locked,
                 **{f"mean_{c}": v for c, v in means.items()}}, group))
    for c in CONTROLLERS:
        pre = prefix(reading, f"{c}-velocity")
        vals = runs.values(pre, "tracking_fraction")
        mean, std, _, n = stats(vals)
        p90, p90s, _, _ = stats(runs.values(pre, "error_p90"))
        lock, _, _, _ = stats(runs.values(pre, "max_slip_active"))
        ok = sum(1 for v in vals if math.isfinite(v) and v >= TRACK_FRACTION)
        out.append(Claim(
            "all controllers track the velocity-dependent reference", "velocity",
            f"fraction of the ABS-on time after {TRANSIENT:g} s with |e| <= {BAND:g} (criterion >= {TRACK_FRACTION:g})",
            f"{LABELS[c]} {mean:.3f} ± {std:.3f}; 90 % of that time within ±{p90:.4f} ± {p90s:.4f}; "
            f"largest slip while ABS on {lock:.3f}",
            f"criterion met in {ok}/{n} seeds",
            "holds" if math.isfinite(mean) and mean >= TRACK_FRACTION and ok >= CONSISTENT * n else "does not hold",
            {"mean": mean, "std": std, "error_p90": p90, "error_p90_std": p90s, "seeds_ok": ok, "max_slip": lock}, c))
    return out


def claims_markdown(cl: Sequence[Claim], claim_column: bool = True) -> str:
    rows = [([c.claim] if claim_column else []) + [c.reference, c.measure, c.result, c.consistency, f"**{c.verdict}**"]
            for c in cl]
    return _md_table((["claim"] if claim_column else []) + ["reference", "measure", "result (mean ± std over seeds)",
                                                            "seeds", "verdict"], rows, "llllll")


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


# -- the noise question ------------------------------------------------------------------------
NOISE_KEYS = ("noise_std", "slip_rms_error", "late_mean_error", "tracking_fraction", "stopping_distance",
              "max_slip_active")
#: "Near the reference" for the noise question: |steady-state error| at most this for every system.
NEAR_REFERENCE = 0.05


def sigma(reading: str) -> float:
    p = NOISE_READINGS[reading][0]
    return math.sqrt(p["noise_power"] / p["noise_sample_time"])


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


def noise_markdown(runs: Runs) -> str:
    cols = columns()
    header = ["reading", "σ of the slip noise", "system"] + [f"{cols[k][0]} [{cols[k][1]}]" for k in NOISE_KEYS[1:]]
    rows = []
    for reading in NOISE_READINGS:
        for name in SYSTEM_NAMES:
            c, r = name.split("-")
            rows.append([reading, f"{sigma(reading):.4g}", f"{LABELS[c]} {r}"]
                        + [fmt_stats(k, runs.values(prefix(reading, name), k)) for k in NOISE_KEYS[1:]])
    lines = [_md_table(header, rows, "lll"), ""]
    for reading, (p, desc) in NOISE_READINGS.items():
        lines.append(f"* **{reading}**: {desc} (noise_power = {p['noise_power']:g}, noise_sample_time = "
                     f"{p['noise_sample_time']:g} s, σ = {sigma(reading):.4g}).")
    return "\n".join(lines)


# -- the open question --------------------------------------------------------------------------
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


def cell(runs: Runs, road: str, h: int, n: int) -> dict[str, float] | None:
    o = runs.outcomes.get(("grid", road, h, n))
    return o.metrics if o and o.metrics else None


# -- tables -------------------------------------------------------------------------------------
def write_tables(out: Path, runs: Runs, s: Settings) -> dict[str, Path]:
    """Every CSV and Markdown table of the report; returns name -> path."""
    cols = columns()
    keys = list(cols)
    files: dict[str, Path] = {}
    files["runs"] = out / "runs.csv"
    rows = []
    for k, o in sorted(runs.outcomes.items(), key=lambda kv: tuple(map(str, kv[0]))):
        kind = k[0]
        if kind in ("main", "control", "locked"):
            case, system, a, b = "", k[1], k[2], ""
        elif kind in ("noise", "algo"):
            case, system, a, b = k[1], k[2], k[3], ""
        elif kind == "grid":
            case, system, a, b = k[1], ROADS[k[1]][1], k[2], k[3]
        else:
            case, system, a, b = k[1], ROADS[k[1]][1] if k[1] in ROADS else "gsmc-velocity", k[2], ""
        rows.append([kind, case, system, a, b, o.error or "", o.stopped]
                    + [o.metrics[x] if o.metrics else math.nan for x in keys])
    _write_csv(files["runs"], ["set", "case", "system", "seed_or_H", "n", "error", "stopped"] + keys, rows)

    files["metrics_csv"] = out / "metrics.csv"
    rows = []
    for name in SYSTEM_NAMES:
        c, r = name.split("-")
        for key, (label, unit, _) in cols.items():
            mean, std, k, n = stats(runs.values(("main", name), key))
            rows.append([name, c, r, key, label, unit, mean, std, k, n])
    _write_csv(files["metrics_csv"], ["system", "controller", "reference", "metric", "label", "unit", "mean", "std",
                                      "finite_runs", "runs"], rows)
    files["metrics_md"] = out / "metrics.md"
    files["metrics_md"].write_text(metrics_section(runs, s, level=1) + "\n")

    cl = claims(runs, s)
    files["claims_csv"] = out / "claims.csv"
    _write_csv(files["claims_csv"], ["claim", "reference", "measure", "result", "seeds", "verdict"],
               [[c.claim, c.reference, c.measure, c.result, c.consistency, c.verdict] for c in cl])
    files["claims_numbers"] = out / "claims_numbers.csv"
    _write_csv(files["claims_numbers"], ["claim", "reference", "number", "value"],
               [[c.claim, c.reference, k, float(v)] for c in cl for k, v in c.numbers.items()
                if math.isfinite(float(v))])     # undefined ones (e.g. a relative difference to 0) left out
    files["claims_md"] = out / "claims.md"
    files["claims_md"].write_text(f"# The paper's claims, measured over {s.seeds} noise seeds\n\n"
                                  + claims_markdown(cl) + "\n")

    files["noise_csv"] = out / "noise.csv"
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
    _write_csv(files["noise_csv"], header + ["runs"], rows)
    files["noise_md"] = out / "noise.md"
    files["noise_md"].write_text("# The noise question: every system under every reading\n\n" + noise_markdown(runs) + "\n")

    for road in ROADS:
        files[f"grid_{road}_csv"] = out / f"grid_{road}.csv"
        rows = [[road, h, n] + [(m[k] if m else math.nan) for k in keys]
                for h in s.grid_h for n in s.grid_n for m in [cell(runs, road, h, n)]]
        _write_csv(files[f"grid_{road}_csv"], ["road", "H", "n"] + keys, rows)
    return files


def metrics_section(runs: Runs, s: Settings, level: int = 2) -> str:
    h = "#" * level
    locked = runs.outcomes.get(("locked", "pid-constant", 0))
    text = [f"{h} Metrics per controller and reference, mean ± std over {s.seeds} noise seeds", "",
            f"Noise: {NOISE_READINGS[MAIN_READING][1]}, seeds 0-{s.seeds - 1}. \"(never in k/N)\": the metric is "
            "undefined (never converged, never settled) in k of the N runs; the mean and std are over the others. "
            "Slip metrics use the true slip `plant.slip` while the ABS is active.", ""]
    for ref in REFERENCES:
        text += [f"{h}# {ref.capitalize()} reference" + (" 0.2" if ref == "constant" else " λ*(V)"), "",
                 metrics_markdown(runs, ("main",), [f"{c}-{ref}" for c in CONTROLLERS]), ""]
    if locked and locked.metrics:
        m = locked.metrics
        d = runs.data(("locked", "pid-constant", 0))
        torque = float(d["controller.brake_torque"].max()) if d is not None else math.nan
        text += [f"Baseline, locked wheel (full brake torque {torque:g} N·m from t = 0, no ABS): "
                 f"stopping distance {m['stopping_distance']:.3f} m, stopping time {m['stopping_time']:.3f} s "
                 "(no noise dependence: the measurement is not used).", ""]
    return "\n".join(text)


# -- REPORT.md ----------------------------------------------------------------------------------
def write_markdown(path: Path, out: Path, runs: Runs, s: Settings, figures: Mapping[str, Path],
                   tables: Mapping[str, Path], timing: Mapping[str, float]) -> None:
    """REPORT.md at ``path``, linking the files of ``out`` relative to it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rel = {k: os.path.relpath(v, path.parent).replace(os.sep, "/") for k, v in {**figures, **tables}.items()}
    path.write_text(render(runs, s, rel, timing))


def _ms(runs: Runs, name: str, key: str, reading: str = MAIN_READING) -> tuple[float, float]:
    mean, std, _, _ = stats(runs.values(prefix(reading, name), key))
    return mean, std


def _pm(runs: Runs, name: str, key: str, reading: str = MAIN_READING, scale: float = 1.0, fmt: str | None = None,
        unit: str = "") -> str:
    mean, std = _ms(runs, name, key, reading)
    f = fmt or columns()[key][2].replace("+", "")
    if not math.isfinite(mean):
        return "never"
    return f"{f.format(scale * mean)} ± {f.format(scale * std)}" + (f" {unit}" if unit else "")


def _window(d: np.ndarray, mask: np.ndarray, name: str, fn=np.mean) -> float:
    return float(fn(d[name][mask])) if mask.any() else math.nan


def _evidence(runs: Runs) -> dict[str, float]:
    """Numbers from the seed-0 recordings that back the explanations of REPORT.md."""
    ev: dict[str, float] = {}
    vmin = _v_min()
    gp = runs.data(("main", "gpid-constant", 0))
    pid = runs.data(("main", "pid-constant", 0))
    smc = runs.data(("main", "smc-constant", 0))
    smcv = runs.data(("main", "smc-velocity", 0))
    locked = runs.data(("locked", "pid-constant", 0))
    if gp is not None:
        t = gp["time"]
        early = t <= 0.05
        ev["gpid_lead"] = _window(gp, early, "controller.slip_predicted") - _window(gp, early, "plant.slip_measured")
    for name, d in (("pid", pid), ("gpid", gp)):
        if d is None:
            continue
        a = d["controller.abs_active"].astype(bool)
        e = d["plant.slip"] - d["reference.slip_ref"]
        v = d["plant.vehicle_speed"]
        fast, slow = a & (v > 12.0) & (d["time"] > TRANSIENT), a & (v < 6.0)
        ev[f"{name}_std_fast"] = float(np.std(e[fast])) if fast.any() else math.nan
        ev[f"{name}_std_slow"] = float(np.std(e[slow])) if slow.any() else math.nan
        tb = d["controller.brake_torque"][a]
        ev[f"{name}_torque_extreme"] = float(np.mean((tb <= 1e-9) | (tb >= tb.max() - 1e-9))) if len(tb) else math.nan
    if smc is not None:
        t, lam = smc["time"], smc["plant.slip"]
        above = np.flatnonzero(lam >= 0.15)
        ev["smc_time_to_015"] = float(t[above[0]]) if len(above) else math.nan
    if smcv is not None:
        a = smcv["controller.abs_active"].astype(bool)
        ta, ra = smcv["time"][a], smcv["reference.slip_ref"][a]
        ev["ref_rate"] = float((ra[-1] - ra[0]) / (ta[-1] - ta[0])) if len(ta) > 1 else math.nan
        ev["ref_start"], ev["ref_end"] = float(ra[0]), float(ra[-1])
    if locked is not None and pid is not None:
        for name, d in (("locked", locked), ("pid", pid)):
            m = (d["plant.vehicle_speed"] >= vmin) & (d["time"] > 0.0)
            ev[f"{name}_fn"] = _window(d, m, "plant.normal_force")
            ev[f"{name}_mu"] = _window(d, m, "plant.friction_coefficient")
            ev[f"{name}_ft"] = _window(d, m, "plant.friction_force")
    if pid is not None:
        v, t, x = pid["plant.vehicle_speed"], pid["time"], pid["plant.distance"]
        end = _end(pid)
        slow = np.flatnonzero(v < 1.0)
        if len(slow):
            ev["crawl_time"] = float(t[end] - t[slow[0]])
            ev["crawl_distance"] = float(x[end] - x[slow[0]])
    g = runs.data(("noise", "simulink", "gsmc-constant", 0))
    if g is not None:
        a = g["controller.abs_active"].astype(bool)
        ev["simulink_gsmc_negative"] = float(np.mean(g["plant.slip_measured"][a] < 0.0)) if a.any() else math.nan
        ev["simulink_gsmc_torque"] = _window(g, a, "controller.brake_torque")
    g = runs.data(("main", "gsmc-constant", 0))
    if g is not None:
        a = g["controller.abs_active"].astype(bool)
        ev["variance_gsmc_torque"] = _window(g, a, "controller.brake_torque")
    return ev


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
        text = (f"**{reading}** (σ = {f['sigma']:.2g}, {100 * f['sigma'] / 0.2:.1f} % of the reference 0.2): "
                + ("fits" if f["fits"] else "does not fit") + "; ")
        text += (f"it breaks {_claim_names(f['flipped'])}" if f["flipped"] else "it changes no verdict")
        text += (f"; largest steady-state error {f['worst_late_error']:+.3f} ({LABELS[wc]} {wr}), mean stopping "
                 f"distances {f['distance_min']:.2f}-{f['distance_max']:.2f} m.")
        parts.append(text)
    smc_late = _ms(runs, "smc-constant", "late_mean_error", "simulink")[0]
    if math.isfinite(smc_late) and smc_late < -NEAR_REFERENCE:
        parts.append(
            "Why the sliding-mode controllers collapse under σ = 0.1: the nominal friction μ̂(λ) of their "
            "equivalent torque is odd in λ and nearly saturated above |λ| ≈ 0.05, so with σ = 0.1 it follows the "
            "sign of the noisy measured slip, which is negative in "
            f"{100 * ev.get('simulink_gsmc_negative', math.nan):.0f} % of the GSMC's ABS samples (seed 0); the mean "
            f"torque falls to {ev.get('simulink_gsmc_torque', math.nan):.2f} N·m (vs "
            f"{ev.get('variance_gsmc_torque', math.nan):.2f} N·m with σ = {sigma(MAIN_READING):.4f}) and the slip "
            f"settles at {0.2 + _ms(runs, 'gsmc-constant', 'late_mean_error', 'simulink')[0]:.3f} instead of 0.2.")
    fits = [r for r in NOISE_READINGS if r != "none" and fit[r]["fits"]]
    if MAIN_READING in fits:
        parts.append(f"**Answer**: the paper's description fits the reading {', '.join(fits)} — noise power 1e-5 "
                     "taken as the variance of the 1 ms samples (Simulink power 1e-8 at Tn = 1 ms) — and not the "
                     "literal Simulink reading at the paper's 1 ms step"
                     + (", which contradicts the text (σ is half the reference slip)." if not fit["simulink"]["fits"]
                        else "."))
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


def _img(rel: Mapping[str, str], key: str, alt: str) -> str:
    return f"![{alt}]({rel[key]})" if key in rel else f"*({alt}: not produced, a run failed)*"


def render(runs: Runs, s: Settings, rel: Mapping[str, str], timing: Mapping[str, float]) -> str:
    """The text of REPORT.md, from the measured numbers."""
    from ..figures import friction_peaks

    cl = claims(runs, s)
    ev = _evidence(runs)
    ctl = control_experiment(runs)
    fit = noise_fit(runs, s)
    best = recommend(runs, s)
    vmin = _v_min()
    n = s.seeds
    L: list[str] = []
    add = L.append

    def by(claim_text: str, ref: str, subject: str | None = None) -> Claim | None:
        for c in cl:
            if c.claim == claim_text and c.reference == ref and (subject is None or c.subject == subject):
                return c
        return None

    add("# Reproducing Oniz, Kayacan, Kaynak (2009): the experiment and its claims, measured")
    add("")
    add(f"*Generated by `abs-cosim report` from {timing.get('runs', 0)} co-simulations of the FMUs through the "
        f"master ({timing.get('workers', 1)} worker processes, {_duration(timing.get('simulation', math.nan))} of "
        f"simulation, {_duration(timing.get('total', math.nan))} in all). Every number and picture below comes "
        "from that run: regenerating the report rewrites this file and the folder "
        f"[`{os.path.dirname(rel.get('metrics_md', 'report/x'))}/`]({os.path.dirname(rel.get('metrics_md', 'report/x'))}/); "
        "do not edit by hand.*")
    if runs.failures:
        add("")
        add(f"**{len(runs.failures)} runs failed** (listed with their error in `runs.csv`); the statistics below "
            "leave them out.")
    add("")
    add("## Set-up")
    add("")
    add("* **Systems**: the eight SSP systems `build/ssp/<controller>-<reference>.ssp` (plant `AbsRig`, "
        "reference `SlipReference`, controller `PidController` | `GrayPidController` | `SmcController` | "
        "`GraySmcController`), run by `cosim.run.simulate` — FMUs through the master, Jacobi, 1 ms "
        "communication step — from 70 km/h until the car stops (`plant.stopped`, V < 0.01 m/s).")
    add("* **Scenario** (`cosim.scenario.scenario`, the paper's section V): the rig's friction curve (7); PID "
        "Kp = 500, Ki = 15, Kd = 2 with the derivative filter Tf = 0.01 s; SMC η = 1.2, δ = 0.2; gray predictor "
        f"n = 5, H = 10; reference λR = 0.2 or λ*(V) of the dry LuGre curves of Fig. 3; ABS off below "
        f"v_min = {vmin:g} m/s (then full brake torque).")
    add(f"* **Noise**: {NOISE_READINGS[MAIN_READING][1]}, i.e. σ = {sigma(MAIN_READING):.4f} on the measured "
        f"slip; seeds 0-{n - 1} for the statistics, seed 0 for the figures. The other readings: "
        "[the noise question](#the-noise-question).")
    add(f"* **Baseline**: the PID system with `controller.v_min` = {LOCKED_V_MIN:g} m/s: the low-speed switch is "
        "off from t = 0, so the controller outputs the full brake torque and the wheel locks (no ABS).")
    add("* **Metrics** (true slip `plant.slip`, e = λ − λR, while the ABS is active): those of `cosim.metrics` "
        f"and the report's own: *convergence time* — the first time |e| < {BAND:g}; *transient overshoot* — "
        f"max(e, 0) in the first {TRANSIENT:g} s; *steady-state error* — the mean of e over the second half "
        "(in time) of the ABS phase; *fluctuation* — the std of e over the same half; *tracking fraction* — "
        f"the share of the ABS time after {TRANSIENT:g} s with |e| ≤ {BAND:g}, and the 90th percentile of |e| "
        "over that time.")
    add("")

    # -- summary
    add("## Summary")
    add("")
    rows = []
    for text, subj in (("GPID converges faster than PID", "gpid/pid"), ("GPID overshoots less than PID", "gpid/pid"),
                       ("GPID overshoots less than PID (whole ABS phase)", "gpid/pid"),
                       ("GPID fluctuates less than PID", "gpid/pid"),
                       ("GSMC has less steady-state error than SMC", "gsmc/smc")):
        for ref in REFERENCES:
            c = by(text, ref, subj)
            if c:
                rows.append([text, ref, f"**{c.verdict}**", c.result.split("; difference")[0] + f" ({c.consistency})"])
    for group in ("PID, GPID", "SMC, GSMC", "all four"):
        for ref in REFERENCES:
            c = by(f"stopping distances about the same ({group})", ref, group)
            if c:
                rows.append([c.claim + f" (≤ {100 * DISTANCE_TOLERANCE:g} %)", ref, f"**{c.verdict}**",
                             c.result.split("; locked")[0]])
    tracking = [c for c in cl if c.claim.startswith("all controllers track")]
    ok = [LABELS[c.subject] for c in tracking if c.holds]
    rows.append(["all controllers track the velocity-dependent reference", "velocity",
                 "**holds**" if len(ok) == len(tracking) else "**does not hold**",
                 "; ".join(f"{LABELS[c.subject]} {c.numbers['mean']:.2f}" for c in tracking)
                 + f" of the time within ±{BAND:g} (criterion ≥ {TRACK_FRACTION:g}); holds for "
                 + (", ".join(ok) if ok else "none")])
    add(_md_table(["claim of the paper", "reference", "verdict", "measured (mean ± std over seeds)"], rows, "llll"))
    add("")
    locked_d = stats(runs.values(("locked",), "stopping_distance"))[0]
    dists = {name: _ms(runs, name, "stopping_distance")[0] for name in SYSTEM_NAMES}
    add(f"A claim *holds* when its inequality holds in at least {100 * CONSISTENT:g} % of the paired noise seeds. "
        f"On this rig the ABS does not shorten the stop: the locked wheel stops in {locked_d:.2f} m, every "
        f"controller in {min(dists.values()):.2f}-{max(dists.values()):.2f} m "
        f"([why](#odd-things-found-in-the-models)). Detailed criteria, numbers and the reasons are in "
        "[the claims, measured](#the-claims-measured).")
    add("")

    # -- figures
    add("## Figures")
    add("")
    add("### Fig. 3 — friction coefficient vs wheel slip")
    add("")
    add(_img(rel, "fig03", "Fig. 3: Inteco curve and LuGre family"))
    add("")
    peaks = friction_peaks()
    add("Peaks (λ*, μ*): the Inteco curve (7) used by the rig at any speed, and the dry LuGre curves (8) whose "
        "peaks make the velocity-dependent reference λ*(V) (linear in V between the points, clamped outside "
        "6-30 m/s):")
    add("")
    add(_md_table(["curve", "V [m/s]", "λ* [-]", "μ* [-]"],
                  [[r.model, "any" if r.speed is None else f"{r.speed:g}", f"{r.slip:.4f}", f"{r.mu:.4f}"] for r in peaks],
                  "llrr"))
    add("")
    for key, title, caption in (
            ("fig06", "Fig. 6 — PID and GPID, constant reference", "the whole run (top) and the ABS phase (bottom, "
             f"with the ±{BAND:g} band and the noisy measurement the controller sees)"),
            ("fig07", "Fig. 7 — stopping distance of PID and GPID, with the locked-wheel baseline", ""),
            ("fig08", "Fig. 8 — SMC and GSMC, constant reference", ""),
            ("fig09", "Fig. 9 — PID and GPID, velocity-dependent reference", ""),
            ("fig10", "Fig. 10 — SMC and GSMC, velocity-dependent reference", ""),
            ("distance_all", "Stopping distance of every controller (the paper shows only PID/GPID)", ""),
            ("distance_bars", f"Stopping distance over the {n} seeds", ""),
            ("locked", "The locked-wheel baseline run", "")):
        add(f"### {title}")
        add("")
        if caption:
            add(f"Seed 0: {caption}.")
            add("")
        add(_img(rel, key, title))
        add("")

    # -- metrics
    add(metrics_section(runs, s, level=2))
    add(f"CSV: [`metrics.csv`]({rel.get('metrics_csv', '')}) (mean, std per system and metric), "
        f"[`runs.csv`]({rel.get('runs', '')}) (every run of the report).")
    add("")

    # -- claims
    add("## The claims, measured")
    add("")
    add("Criteria, taken from the paper's wording (it quantifies none); neither they nor the models or gains "
        "were adjusted to change a verdict:")
    add("")
    add(f"* *faster convergence*: smaller convergence time (first |e| < {BAND:g}); *less overshoot*: smaller "
        f"transient overshoot (first {TRANSIENT:g} s) and, as a second reading, smaller overshoot over the whole "
        "ABS phase; *less fluctuation*: smaller std of e in the second half of the ABS phase; *less steady-state "
        "error*: smaller |mean e| in the second half of the ABS phase. Compared seed by seed (same noise); "
        f"**holds** if in ≥ {100 * CONSISTENT:g} % of the seeds.")
    add(f"* *stopping distances about the same*: the spread (max − min) / min of the controllers' mean stopping "
        f"distances ≤ {100 * DISTANCE_TOLERANCE:g} % (and per seed in ≥ {100 * CONSISTENT:g} % of the seeds).")
    add(f"* *tracks the velocity-dependent reference*: |e| ≤ {BAND:g} (10 % of the reference 0.2) for ≥ "
        f"{100 * TRACK_FRACTION:g} % of the ABS time after the first {TRANSIENT:g} s, in ≥ {100 * CONSISTENT:g} % "
        "of the seeds; the 90th percentile of |e| says which band would be met.")
    add("")
    add(claims_markdown(cl))
    add("")
    add("### Why")
    add("")
    c1, c2 = by("GPID converges faster than PID", "constant", "gpid/pid"), by("GPID fluctuates less than PID", "constant", "gpid/pid")
    tv_p, tv_g = _ms(runs, "pid-constant", "torque_variation_rate")[0], _ms(runs, "gpid-constant", "torque_variation_rate")[0]
    none_p = _ms(runs, "pid-constant", "late_std", "none")[0]
    none_g = _ms(runs, "gpid-constant", "late_std", "none")[0]
    add(f"**GPID vs PID** ({'holds' if c1 and c1.holds else 'does not hold'} for convergence, "
        f"{'holds' if c2 and c2.holds else 'does not hold'} for fluctuation). The GPID feeds the PID the GM(1,1) "
        "forecast λp = λ̂(k + 10). While the slip rises at the start of braking, the forecast runs ahead of it "
        f"(mean λp − λ over the first 50 ms: {ev.get('gpid_lead', math.nan):+.3f}), so the PID sees a smaller "
        "error, brakes less and reaches the reference later "
        f"({_pm(runs, 'gpid-constant', 'reach_time')} s vs {_pm(runs, 'pid-constant', 'reach_time')} s). Near the "
        "reference, the 10-step extrapolation acts like an unfiltered derivative of gain ≈ Kp (H + (n − 1)/2) Ts "
        "= 6 N·m·s (3 × the PID's Kd, see `controllers/switch.py`): the sampled loop limit-cycles, the torque "
        f"jumps between 0 and full ({100 * ev.get('gpid_torque_extreme', math.nan):.0f} % of the ABS samples at a "
        f"limit vs {100 * ev.get('pid_torque_extreme', math.nan):.0f} % for the PID; total variation "
        f"{tv_g:.0f} vs {tv_p:.0f} N·m/s). This is not the noise: without noise the GPID's fluctuation is "
        f"{none_g:.4f} vs the PID's {none_p:.4f}. The loop gain grows like 1/V, so both oscillate more at low "
        f"speed (std of e above 12 m/s / below 6 m/s: PID {ev.get('pid_std_fast', math.nan):.4f} / "
        f"{ev.get('pid_std_slow', math.nan):.4f}, GPID {ev.get('gpid_std_fast', math.nan):.4f} / "
        f"{ev.get('gpid_std_slow', math.nan):.4f}) — which also makes `cosim.metrics`' settling time of the PID "
        "the end of the ABS phase rather than a convergence time."
        + (" The paper's PID may have had a different discretisation or derivative filter (it gives none); with "
           "the paper's gains as given and this implementation, the GPID claims fail." if not (c1 and c1.holds) else ""))
    add("")
    c = by("GSMC has less steady-state error than SMC", "constant", "gsmc/smc")
    cv = by("GSMC has less steady-state error than SMC", "velocity", "gsmc/smc")
    row_c, row_v = ctl.get("constant", {}), ctl.get("velocity", {})
    add(f"**GSMC vs SMC** ({'holds' if c and c.holds else 'does not hold'} with the constant, "
        f"{'holds' if cv and cv.holds else 'does not hold'} with the velocity reference). The SMC's error is a slow "
        "approach, not a bias: inside the boundary layer the law gives dλ/dt ≈ −(1 − A c)(η/δ)·s, a time constant "
        f"δ / (0.82 η) ≈ 0.2 s, so the slip creeps up to 0.2 (convergence {_pm(runs, 'smc-constant', 'reach_time')} s) "
        "and lags a moving reference by about that time constant × dλR/dt (the reference λ*(V) rises from "
        f"{ev.get('ref_start', math.nan):.3f} to {ev.get('ref_end', math.nan):.3f}, "
        f"{ev.get('ref_rate', math.nan):.3f} /s). Near the reference λp ≈ λ, so the gray sliding variable "
        "s = e + ep ≈ 2e: the GSMC is essentially the SMC with twice the gain, i.e. half the boundary layer. A "
        f"control run of the plain SMC with δ = 0.1 ({s.control_seeds} seeds) confirms it: |steady-state error| "
        f"{row_c.get('smc_half_delta.late_mean_error', math.nan):.4f} (constant) / "
        f"{row_v.get('smc_half_delta.late_mean_error', math.nan):.4f} (velocity), convergence "
        f"{row_c.get('smc_half_delta.reach_time', math.nan):.3f} s / {row_v.get('smc_half_delta.reach_time', math.nan):.3f} s, "
        f"against the GSMC's {row_c.get('gsmc.late_mean_error', math.nan):.4f} / "
        f"{row_v.get('gsmc.late_mean_error', math.nan):.4f} and {row_c.get('gsmc.reach_time', math.nan):.3f} s / "
        f"{row_v.get('gsmc.reach_time', math.nan):.3f} s and the SMC's "
        f"{row_c.get('smc.late_mean_error', math.nan):.4f} / {row_v.get('smc.late_mean_error', math.nan):.4f}."
        + (" The claim holds, but the forecast is not what buys it: halving δ does as much."
           if c and c.holds and row_c.get("smc_half_delta.late_mean_error", math.inf)
           <= 1.5 * row_c.get("gsmc.late_mean_error", 0.0) + 1e-4 else ""))
    add("")
    cd = by("stopping distances about the same (all four)", "constant", "all four")
    cp = by("stopping distances about the same (PID, GPID)", "constant", "PID, GPID")
    cs = by("stopping distances about the same (SMC, GSMC)", "constant", "SMC, GSMC")
    add(f"**Stopping distances.** PID and GPID stop within {100 * cp.numbers['spread']:.2f} % of each other and SMC "
        f"and GSMC within {100 * cs.numbers['spread']:.1f} % (constant reference) — the paper's \"similar\" holds "
        f"pairwise. Across the two families the spread is {100 * cd.numbers['spread']:.1f} %: the SMCs brake "
        f"later, because of their slow approach (the SMC's slip reaches 0.15 only at "
        f"{ev.get('smc_time_to_015', math.nan):.2f} s, while the car is fastest). Whether "
        f"{100 * cd.numbers['spread']:.0f} % counts as \"approximately the same\" is the reader's call; by the "
        f"{100 * DISTANCE_TOLERANCE:g} % criterion it {'does' if cd.holds else 'does not'}." if cd and cp and cs else "")
    add("")
    p90 = {cc.subject: cc.numbers["error_p90"] for cc in tracking}
    add(f"**Tracking λ*(V).** Only {', '.join(ok) if ok else 'no controller'} keeps the slip within ±{BAND:g} of "
        f"the moving reference for {100 * TRACK_FRACTION:g} % of the time; the band that each controller keeps "
        "for 90 % of the time after the transient is " + ", ".join(f"{LABELS[k]} ±{v:.3f}" for k, v in p90.items())
        + ". The SMC's slow approach leaves it behind the rising reference for most of the stop (Fig. 10); GPID "
        f"oscillates about it (Fig. 9). All four would pass with a band of ±{max(p90.values()):.3f} "
        f"({100 * max(p90.values()) / 0.2:.0f} % of 0.2); the paper's \"satisfactorily\" is not quantified.")
    add("")

    if s.algorithm_seeds:
        add("### Does a verdict hang on the master algorithm?")
        add("")
        gs = {(c.claim, c.reference, c.subject): c for c in claims(runs, s, GAUSS_SEIDEL)}
        rows, same = [], 0
        for c in cl:
            g = gs.get((c.claim, c.reference, c.subject))
            if g is None:
                continue
            same += g.verdict == c.verdict
            who = f" ({LABELS[c.subject]})" if c.claim.startswith("all") else ""
            rows.append([c.claim + who, c.reference, c.verdict, g.verdict, g.result.split("; difference")[0]])
        add(f"Jacobi (the master's default, used above) delays the torque by one 1 ms step; Gauss-Seidel feeds the "
            f"controller's torque to the plant in the same step, as a discrete controller in Simulink would. The "
            f"claims re-measured with Gauss-Seidel on seeds 0-{s.algorithm_seeds - 1}: {same} of {len(rows)} "
            "verdicts are the same.")
        add("")
        add(_md_table(["claim", "reference", "Jacobi", "Gauss-Seidel", "Gauss-Seidel, measured"], rows, "lllll"))
        add("")

    # -- noise
    add("## The noise question")
    add("")
    add("The paper gives a noise power of 1e-5 on the slip measurement and no sample time. Simulink's "
        "Band-Limited White Noise block draws a Gaussian of variance power / Tn, held for Tn. Readings run "
        f"({s.noise_seeds} seeds each, \"none\" once):")
    add("")
    rows = []
    for reading, (p, desc) in NOISE_READINGS.items():
        f = fit[reading]
        flipped = "; ".join(sorted({f"{c.claim} ({c.reference}" + (f", {LABELS.get(c.subject, c.subject)})"
                                                                     if c.claim.startswith("all") else ")")
                                    for c in f["flipped"]})) or "none"
        wc, wr = f["worst_system"].split("-")
        rows.append([f"**{reading}**", desc, f"{f['sigma']:.4g}", f"{f['held']}/{f['total']}", flipped,
                     f"{f['worst_late_error']:+.3f} ({LABELS[wc]} {wr})",
                     f"{f['distance_min']:.2f}-{f['distance_max']:.2f}", "**yes**" if f["fits"] else "no"])
    add(_md_table(["reading", "meaning", "σ on the slip", "claims that hold", "claims that hold without noise "
                   "but not here", "largest steady-state error", "mean stopping distances [m]", "fits the paper"],
                  rows, "llllllll"))
    add("")
    add(_img(rel, "noise", "the noise readings"))
    add("")
    add(_noise_text(runs, fit, ev, rel))
    add("")

    # -- grid
    add("## The open question: the gray predictor's step size H and window n")
    add("")
    add(f"GSMC for H ∈ {{{', '.join(map(str, s.grid_h))}}} × n ∈ {{{', '.join(map(str, s.grid_n))}}} "
        f"({len(s.grid_h) * len(s.grid_n)} runs per road, noise seed 0), on two roads:")
    add("")
    for road, (label, base, _) in ROADS.items():
        add(f"* **{road}**: {label} (system `{base}`" + (", with the plant, the reference table and the "
            "controller's nominal friction model all on the snow preset of the LuGre curves" if road != "dry" else "")
            + ").")
    add("")
    add("Why snow as the low-μ road: there is no low-μ Inteco curve; dry LuGre (μ ≈ 1.2) makes the rig's lever "
        "self-energising (no equivalent torque exists, `controllers/smc.py`); ")
    for road in PROBE_ROADS:
        o = runs.outcomes.get(("probe", road, 0))
        if o and o.metrics:
            m = o.metrics
            L[-1] += (f"on **{road}** the GSMC's slip stays {m['late_mean_error']:+.3f} from λ*(V) (largest slip "
                      f"{m['max_slip_active']:.3f}: the 9.03 N·m brake cannot pull the slip up to the wet peak), "
                      if road == "wet" else
                      f"on **{road}** a stop takes {m['stopping_time']:.1f} s and {m['stopping_distance']:.0f} m "
                      f"(longer than the systems' default 10 s stop time; usable, but "
                      f"{m['stopping_time'] / max(stats(runs.values(('griddefault', 'snow'), 'stopping_time'))[0], 1e-9):.1f}"
                      " × the simulated time of snow per run), ")
        elif s.probes:
            L[-1] += f"the {road} probe run failed, "
        else:
            L[-1] += f"{road} was not probed (quick mode), "
    L[-1] = L[-1].rstrip(", ") + "."
    add("")
    summary_rows = []
    for road in ROADS:
        a = grid_array(runs, road, "slip_rms_error", s)
        dist = grid_array(runs, road, "stopping_distance", s)
        ovs = grid_array(runs, road, "overshoot", s)
        tvr = grid_array(runs, road, "torque_variation_rate", s)
        d0 = cell(runs, road, DEFAULT_H, DEFAULT_N)
        b = best.get(road)
        mb = cell(runs, road, *b) if b else None
        sd_rms = stats(runs.values(("griddefault", road), "slip_rms_error"))[1]
        sd_dist = stats(runs.values(("griddefault", road), "stopping_distance"))[1]
        if not np.isfinite(a).any():
            continue
        h_lo = float(np.nanmean(a[:, 0]))
        h_hi = float(np.nanmean(a[:, -1]))
        summary_rows.append([
            road, f"H = {b[0]}, n = {b[1]}" if b else "—",
            f"{mb['slip_rms_error']:.4f}" if mb else "—",
            f"{d0['slip_rms_error']:.4f}" if d0 else "(not in grid)",
            f"{np.nanmin(a):.4f}-{np.nanmax(a):.4f}",
            f"{sd_rms:.5f}",
            f"{h_lo:.4f} → {h_hi:.4f}",
            f"{np.nanmin(dist):.2f}-{np.nanmax(dist):.2f} (seed std {sd_dist:.3f})",
            f"{np.nanmin(ovs):.4f}-{np.nanmax(ovs):.4f}",
            f"{np.nanmin(tvr):.0f}-{np.nanmax(tvr):.0f}"])
    add(_md_table(["road", "least RMS error at", "its RMS error", "RMS error at H = 10, n = 5", "RMS error over the grid",
                   f"seed std at H = 10, n = 5 ({s.grid_seeds} seeds)", f"RMS error, mean over n: H = {s.grid_h[0]} → H = {s.grid_h[-1]}",
                   "stopping distance over the grid [m]", "overshoot over the grid", "torque variation over the grid [N·m/s]"],
                  summary_rows, "llllllllll"))
    add("")
    for road in ROADS:
        add(_img(rel, f"grid_{road}", f"GSMC over H and n, {road}"))
        add("")
    both = best.get("both")
    d_dry, d_snow = cell(runs, "dry", DEFAULT_H, DEFAULT_N), cell(runs, "snow", DEFAULT_H, DEFAULT_N)
    if both:
        bd, bs = cell(runs, "dry", *both), cell(runs, "snow", *both)
        gain = []
        for label, m0, m1 in (("dry", d_dry, bd), ("snow", d_snow, bs)):
            if m0 and m1:
                gain.append(f"{label} {100 * (m1['slip_rms_error'] / m0['slip_rms_error'] - 1):+.1f} % RMS error, "
                            f"{m1['stopping_distance'] - m0['stopping_distance']:+.3f} m stopping distance, "
                            f"{m1['torque_variation_rate'] - m0['torque_variation_rate']:+.0f} N·m/s torque variation")
        add(f"**Recommendation: H = {both[0]}, n = {both[1]}** — the cell whose RMS error is nearest the best on both "
            "roads at once" + (f" (against the paper's H = 10, n = 5 with noise seed 0: {'; '.join(gain)})" if gain else "")
            + ". " + _paired_cell_text(runs, both))
        add("")
        add(_grid_text(runs, s, both))
    add("")
    add("CSV: " + ", ".join(f"[`grid_{r}.csv`]({rel.get(f'grid_{r}_csv', '')})" for r in ROADS) + ".")
    add("")

    # -- odd things
    add("## Odd things found in the models")
    add("")
    add(f"* **The locked wheel stops shortest** ({locked_d:.2f} m vs ≥ {min(dists.values()):.2f} m with ABS). "
        "The rig's curve (7) is flat above λ ≈ 0.1 and slightly higher at lock (μ(1) = 0.399 vs μ(0.2) = 0.395), "
        "and the normal force (5) grows with the brake torque through the lever: while V ≥ v_min the locked run "
        f"has mean μ {ev.get('locked_mu', math.nan):.3f}, Fn {ev.get('locked_fn', math.nan):.1f} N, Ft "
        f"{ev.get('locked_ft', math.nan):.1f} N against the PID's {ev.get('pid_mu', math.nan):.3f}, "
        f"{ev.get('pid_fn', math.nan):.1f} N, {ev.get('pid_ft', math.nan):.1f} N. On this rig an ABS buys a "
        "rolling (steerable) wheel, not distance; the paper does not report a locked-wheel baseline.")
    add(f"* **Slow standstill crawl.** Below v_ε = 1 m/s the plant fades slip and friction to zero (Inteco's "
        f"regularisation), so the car creeps: {ev.get('crawl_time', math.nan):.2f} s and "
        f"{100 * ev.get('crawl_distance', math.nan):.0f} cm of the PID run lie below 1 m/s. It inflates every "
        "stopping time by the same amount and barely touches the distances.")
    add(f"* **After the ABS switches off** (V < {vmin:g} m/s) the full torque locks the wheel within a few ms "
        "(slip ≈ 1 in the top panels) — as the paper says the real brakes would.")
    add("* **Settling time of `cosim.metrics`** is fragile here: the PID's fluctuation grows as the car slows "
        f"(loop gain ∝ 1/V), leaves the ±{BAND:g} band just before the switch-off, and the PID's settling time "
        "becomes the end of the ABS phase; the report uses the convergence time (first entry into the band) "
        "for the paper's \"faster convergence\".")
    add("* **pythonfmu at interpreter exit**: a Python process that ran several FMU co-simulations and drew "
        "matplotlib figures aborted once in 7 trials at exit with `corrupted double-linked list` (heap corruption "
        "after all results were written). The report therefore runs every simulation in worker processes (a "
        "dead worker is replaced and its runs repeated) and loads no FMU in the main process.")
    add("")
    add("## Files")
    add("")
    add(_md_table(["file", "what"], [
        [f"[`{Path(rel[k]).name}`]({rel[k]})", what] for k, what in (
            ("metrics_csv", "metrics per system: mean, std, finite runs (long format)"),
            ("metrics_md", "the metrics tables"), ("claims_csv", "claims with verdicts"),
            ("claims_numbers", "the numbers behind every verdict"), ("claims_md", "the claims table"),
            ("noise_csv", "every system under every noise reading"), ("noise_md", "the same as Markdown"),
            ("grid_dry_csv", "GSMC H × n grid, dry"), ("grid_snow_csv", "GSMC H × n grid, snow"),
            ("runs", "every run: set, case, system, seed (or H, n), error, all metrics")) if k in rel], "ll"))
    add("")
    return "\n".join(L)
