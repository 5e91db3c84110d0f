"""The report's runs: what each one is (:class:`Job`), the metrics of one run, and running them all.

The main process never loads an FMU (pythonfmu FMUs run in the importing interpreter): the runs go
to worker processes through :func:`cosim.report.pool.run_jobs`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .. import metrics as _metrics
from .config import (CONTROL_DELTA, DEFAULT_H, DEFAULT_N, GAUSS_SEIDEL, LOCKED, LOCKED_V_MIN, MAIN_READING,
                     NOISE_READINGS, PROBE_ROADS, READINGS, ROADS, STOP_TIME, SYSTEM_NAMES, reading_params)


# -- metrics of one run -------------------------------------------------------------------------
def run_metrics(data: np.ndarray) -> dict[str, float]:
    """cosim.metrics.compute plus :func:`cosim.metrics.tracking_metrics` of one run (the report's own
    metrics live in cosim.metrics, so that the sweeps keep them too)."""
    m = _metrics.compute(data).as_dict()
    m.update(_metrics.tracking_metrics(data))
    return m


# -- the runs -----------------------------------------------------------------------------------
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


@dataclass
class Settings:
    seeds: int
    grid_h: tuple[int, ...]
    grid_n: tuple[int, ...]
    grid_seeds: int            # seeds of the default (H, n) cell on each road, for the spread
    control_seeds: int         # seeds of the SMC with CONTROL_DELTA (explains GSMC vs SMC)
    noise_seeds: int           # seeds of each alternative noise reading
    algorithm_seeds: int = 0   # seeds of the Gauss-Seidel check of the claims
    probes: bool = True        # run the wet and ice probes (PROBE_ROADS)
    robust_seeds: int = 0      # seeds of each reading of the robustness table (config.READINGS)
    road_speeds: tuple[int, ...] = ()   # initial speeds [km/h] of the mu-jump runs (cosim.report.roads; () all)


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


def prefix(reading: str, name: str) -> tuple:
    """Job-key prefix of system ``name`` under noise ``reading`` (or GAUSS_SEIDEL: the main noise
    reading with the Gauss-Seidel master)."""
    if reading == MAIN_READING:
        return ("main", name)
    if reading == GAUSS_SEIDEL:
        return ("algo", GAUSS_SEIDEL, name)
    if reading in READINGS and READINGS[reading].source in ("main", "robust"):
        return ("main", name) if READINGS[reading].source == "main" else ("robust", reading, name)
    return ("noise", reading, name)


def robust_jobs(s: Settings) -> list[Job]:
    """The runs of the readings with runs of their own: every system whose controller the reading changes,
    over ``s.robust_seeds`` seeds (the main noise reading)."""
    jobs = []
    for reading, r in READINGS.items():
        if r.source != "robust":
            continue
        for name in SYSTEM_NAMES:
            controller = name.split("-")[0]
            if controller not in r.controllers:
                continue
            for seed in range(s.robust_seeds):
                params = {k: dict(v) for k, v in reading_params(reading, controller).items()}
                params["plant"] = {**params.get("plant", {}), **_noise(MAIN_READING, seed)}
                jobs.append(Job(("robust", reading, name, seed), name, params, algorithm=r.algorithm))
    return jobs


def with_defaults(runs: "Runs", s: Settings) -> "Runs":
    """``runs`` plus, for each reading of its own runs, the default runs (seed by seed) of the systems it
    does not change, under the reading's key: the same outcome objects, not new runs."""
    extra: dict[tuple, Outcome] = {}
    for reading, r in READINGS.items():
        if r.source != "robust":
            continue
        for name in SYSTEM_NAMES:
            if name.split("-")[0] in r.controllers:
                continue
            for seed in range(s.robust_seeds):
                o = runs.outcomes.get(("main", name, seed))
                if o is not None:
                    extra[("robust", reading, name, seed)] = o
    return Runs({**runs.outcomes, **extra}, runs.failures)


def _noise(reading: str, seed: int) -> dict[str, Any]:
    return {**NOISE_READINGS[reading][0], "seed": seed}


def _system_jobs(s: Settings) -> list[Job]:
    """The eight systems over the seeds (main reading, other readings, Gauss-Seidel) and the baseline."""
    jobs = [Job(("main", name, seed), name, {"plant": _noise(MAIN_READING, seed)}, keep=seed == 0)
            for name in SYSTEM_NAMES for seed in range(s.seeds)]
    jobs.append(Job((LOCKED, "pid-constant", 0), "pid-constant",
                    {"plant": _noise(MAIN_READING, 0), "controller": {"v_min": LOCKED_V_MIN}}, keep=True))
    for reading in NOISE_READINGS:
        if reading == MAIN_READING:
            continue
        count = 1 if reading == "none" else s.noise_seeds
        jobs += [Job(("noise", reading, name, seed), name, {"plant": _noise(reading, seed)},
                     keep=seed == 0 and name in ("pid-constant", "gsmc-constant"))
                 for name in SYSTEM_NAMES for seed in range(count)]
    jobs += [Job(("algo", GAUSS_SEIDEL, name, seed), name, {"plant": _noise(MAIN_READING, seed)},
                 algorithm=GAUSS_SEIDEL) for name in SYSTEM_NAMES for seed in range(s.algorithm_seeds)]
    return jobs


def make_jobs(s: Settings) -> list[Job]:
    """Every run of the report (but the second stage, :func:`best_cell_jobs`)."""
    jobs = _system_jobs(s)
    jobs += [Job(("control", name, seed), name,
                 {"plant": _noise(MAIN_READING, seed), "controller": {"delta": CONTROL_DELTA}})
             for name in ("smc-constant", "smc-velocity") for seed in range(s.control_seeds)]
    for road, (_, base, _) in ROADS.items():
        jobs += [Job(("grid", road, h, n), base, _grid_params(road, h, n, 0)) for h in s.grid_h for n in s.grid_n]
        jobs += [Job(("griddefault", road, seed), base, _grid_params(road, DEFAULT_H, DEFAULT_N, seed))
                 for seed in range(s.grid_seeds)]
    for road in PROBE_ROADS if s.probes else ():
        params = {k: dict(v) for k, v in ROADS["snow"][2].items()}
        for comp in params.values():
            comp["road"] = road
        params["plant"].update(_noise(MAIN_READING, 0))
        jobs.append(Job(("probe", road, 0), "gsmc-velocity", params))
    return jobs + robust_jobs(s)


def _grid_params(road: str, h: int, n: int, seed: int) -> dict[str, dict[str, Any]]:
    params = {k: dict(v) for k, v in ROADS[road][2].items()}
    params.setdefault("plant", {}).update(_noise(MAIN_READING, seed))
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
    from ..paths import FMU_DIR, SSP_DIR
    from ..ssp import pack, read_system

    build_all(FMU_DIR)
    out = {}
    for name in SYSTEM_NAMES:
        path, _ = pack(name, SSP_DIR, fmu_dir=FMU_DIR)
        out[name] = read_system(path, fmu_dir=FMU_DIR)
    return out


# -- in a worker process ------------------------------------------------------------------------
_WORKER_SYSTEMS: dict[str, Any] = {}


def init_worker(descriptions: dict[str, Any]) -> None:
    """Worker start: keep the system descriptions that :func:`run_job` simulates."""
    _WORKER_SYSTEMS.clear()
    _WORKER_SYSTEMS.update(descriptions)


def road_metrics(system, params: Mapping[str, Mapping[str, Any]], data: np.ndarray) -> dict[str, float]:
    """The mu-jump metrics of a run of a system with a road (:func:`cosim.engines.ideal.jump_metrics_for`),
    {} for one without."""
    if "road" not in system.components:
        return {}
    from ..engines.ideal import jump_metrics_for

    return jump_metrics_for(data, {c: {**system.parameters.get(c, {}), **params.get(c, {})} for c in ("plant", "road")})


def run_job(job: Job) -> Outcome:
    """Simulate one job (in a worker) and measure it; an error is reported, not raised."""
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
    metrics = {**run_metrics(result.data), **road_metrics(_WORKER_SYSTEMS[job.system], job.params, result.data)}
    return Outcome(job.key, metrics, result.data if job.keep else None,
                   stopped=result.stopped_by != "stop time", wall_time=wall)
