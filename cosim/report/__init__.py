"""The paper's experiment reproduced through the FMUs and the master, its claims measured.

``main_report(out_dir)`` (the command ``abs-cosim report -o docs/report``) builds the FMUs and SSP
systems if needed, runs every braking simulation of the report through :func:`cosim.run.simulate`
(FMUs through the master, Jacobi, 1 ms) in worker processes, and writes into ``out_dir``:

* the simulated figures of the paper (docs/MODEL.md, "The paper's experiment") as PNGs: Fig. 3 (friction), Figs. 6-7
  (PID vs GPID, constant reference: slip, stopping distance), Fig. 8 (SMC vs GSMC, constant), Figs.
  9-10 (velocity-dependent reference), with the locked-wheel full brake (ABS off from t = 0) as the
  baseline of the stopping-distance figures; figures use noise seed 0;
* the metrics of :mod:`cosim.metrics` (:func:`config.columns`, the report's own included) per controller
  and reference over ``seeds`` noise seeds, mean +- standard deviation (CSV and Markdown), and every
  single run (``runs.csv``);
* the paper's claims with a verdict each (``claims.csv``, ``claims.md``);
* the noise question: the paper's "noise power 1e-5" under its readings (``noise.csv``, ``noise.md``,
  ``noise.png``);
* the paper's open question: GSMC against the gray predictor's step size H and window n on the dry
  rig curve and on snow (heat maps ``grid_<road>.png``, ``grid_<road>.csv``);
* how robust the verdicts are: every claim under each reading the paper leaves open
  (:data:`config.READINGS`, varied alone, and the most faithful combination), over ``robust_seeds``
  paired seeds (``robustness.csv``, ``robustness.md``);
* roads that change: the mu-jump systems over ``seeds`` seeds against the ideal stop and the full
  brake (:mod:`.roads`: ``roads.csv``, ``road_*.png``);

and ``REPORT.md`` beside ``out_dir`` (default), written from those numbers with the pictures embedded.

The main process never loads an FMU (pythonfmu FMUs run in the importing interpreter); a worker that
dies is replaced and its unfinished runs are repeated (at most :data:`MAX_RESTARTS` times).

Modules: :mod:`.config` (criteria, readings, roads), :mod:`.experiment` (the runs), :mod:`.pool`
(the worker processes, on Dask), :mod:`.analysis` (claims, verdicts, statistics), :mod:`.figures`,
:mod:`.tables`, and REPORT.md: :mod:`.markdown` (the list of sections), :mod:`.context` (the analysis
the sections share), :mod:`.sections` (each section's numbers) and :mod:`.templates` (its words, the
Markdown files of ``templates/``).

Adding a section to REPORT.md takes three things:

1. a function ``my_section_fields(report: Context) -> dict`` in :mod:`.sections` that computes every
   number and choice the text needs (from ``report.runs``, ``report.claims``, ... of
   :class:`.context.Context`); runs of its own are jobs in :func:`.experiment.make_jobs`;
2. a template ``templates/my_section.md``: Markdown with ``{{ field }}``, ``{{ x|fmt(".3f") }}``,
   ``{% if %}`` and ``{% for %}`` (the line rules are in :mod:`.templates`; the model constants of
   :data:`.templates.CONSTANTS` and ``links`` to the report's files are always there), ending with a
   blank line;
3. one line ``Section("my_section", S.my_section_fields)`` at its place in :data:`.markdown.SECTIONS`.

``tests/system/test_report.py`` then checks that the template types in no number.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable, Sequence

from .analysis import (Claim, cell, claims, control_experiment, evidence, fmt_stats, grid_array, noise_fit,
                       recommend, robustness, stats, v_eps_evidence)
from .config import (GRID_H, GRID_N, QUICK_GRID_H, QUICK_GRID_N, QUICK_ROBUST_SEEDS, ROADS, ROBUST_SEEDS, columns,
                     sigma)
from .experiment import Job, Outcome, Runs, Settings, best_cell_jobs, make_jobs, prefix, prepare_systems, run_metrics
from . import roads
from .figures import FIGURES, write_figures
from .markdown import SECTIONS, render, write_markdown
from ..sweep.progress import Progress, duration
from .pool import pool_map, run_jobs, session
from .tables import TABLES, claims_markdown, metrics_markdown, noise_markdown, write_tables

__all__ = ["main_report", "Claim", "Job", "Outcome", "Runs", "Settings", "Progress", "FIGURES", "TABLES",
           "SECTIONS", "best_cell_jobs", "cell", "claims", "claims_markdown", "columns", "control_experiment",
           "evidence", "fmt_stats", "grid_array", "make_jobs", "metrics_markdown",
           "noise_fit", "noise_markdown", "pool_map", "prefix", "prepare_systems",
           "recommend", "render", "robustness", "v_eps_evidence",
           "run_jobs", "run_metrics", "sigma", "stats", "write_figures",
           "write_markdown", "write_tables"]


def main_report(out_dir: str | Path = "docs/report", seeds: int = 20, quick: bool = False,
                progress: bool | Callable[[int, int, str], None] = True, jobs: int | None = None,
                markdown: str | Path | None = None, grid: tuple[Sequence[int], Sequence[int]] | None = None,
                noise_seeds: int | None = None, robust_seeds: int | None = None) -> Path:
    """Run the report's simulations and write its figures, tables and REPORT.md; returns REPORT.md.

    Parameters
    ----------
    out_dir : folder of the figures and tables (created).
    seeds : noise seeds 0 .. seeds-1 of every controller and reference (>= 2).
    quick : the reduced H x n grid (H in QUICK_GRID_H, n in QUICK_GRID_N), 2 seeds for the spreads of
        the grid and of the control experiment, no wet/ice probe runs, and the mu-jump systems from
        70 km/h only.
    progress : a progress bar on stderr (True), silent (False), or ``callable(done, total, label)``.
    jobs : worker processes (default: the number of CPUs).
    markdown : path of the Markdown report (default: ``out_dir/../REPORT.md``).
    grid : (H values, n values) instead of the full or quick grid.
    noise_seeds : seeds of each alternative noise reading (default: ``seeds``).
    robust_seeds : seeds of each reading of the robustness table (default ROBUST_SEEDS, quick
        QUICK_ROBUST_SEEDS; at most ``seeds``).
    """
    if not isinstance(seeds, int) or seeds < 2:
        raise ValueError(f"seeds = {seeds!r} is not allowed: a spread needs at least 2 noise seeds")
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs = {jobs!r} is not allowed: the number of worker processes must be >= 1")
    if noise_seeds is not None and (not isinstance(noise_seeds, int) or noise_seeds < 1):
        raise ValueError(f"noise_seeds = {noise_seeds!r} is not allowed: at least 1 seed per noise reading")
    if robust_seeds is not None and (not isinstance(robust_seeds, int) or robust_seeds < 1):
        raise ValueError(f"robust_seeds = {robust_seeds!r} is not allowed: at least 1 seed per reading")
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
                 algorithm_seeds=min(seeds, 2 if quick else ROBUST_SEEDS),
                 robust_seeds=min(seeds, robust_seeds or (QUICK_ROBUST_SEEDS if quick else ROBUST_SEEDS)),
                 road_speeds=roads.QUICK_SPEEDS if quick else ())
    workers = max(1, jobs or os.cpu_count() or 1)
    job_list = make_jobs(s) + roads.jobs(s)
    total_runs = len(job_list) + len(ROADS) * s.grid_seeds
    bar = Progress(total_runs, progress)
    bar.message(f"abs-cosim report: building/reading the FMUs and systems, then {total_runs} runs "
                f"on {workers} worker(s)")
    descriptions = {**prepare_systems(), **roads.prepare()}
    try:
        with session(workers):     # one Dask cluster for both stages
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
    tables.update(roads.write_files(out, runs, s))
    total = time.perf_counter() - started
    write_markdown(md_path, out, runs, s, figures, tables, {"simulation": sim_time, "total": total,
                                                            "workers": workers, "runs": len(outcomes)})
    bar.message(f"abs-cosim report: wrote {md_path} and {len(figures) + len(tables)} files in {out} "
                f"({duration(total)})")
    return md_path
