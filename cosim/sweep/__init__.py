"""Scenario sweeps and Monte Carlo on Dask: ``abs-cosim sweep SPEC.toml -o results/``.

A spec (TOML, :mod:`.spec`) names the systems, the parameters to vary (grids, ranges, random or
Latin-hypercube samples, noise seeds), the algorithm, the stop condition and what to keep. The sweep

1. reads the systems and checks every value against the FMUs' model descriptions and parameter
   tables (:mod:`.plan`): a bad spec fails before anything runs;
2. skips every run already stored in the output folder (runs are keyed by a hash of their
   parameters and the FMUs' fingerprints: re-running a spec resumes it);
3. runs the rest on a Dask cluster (:mod:`.engine`; a LocalCluster of one-thread worker processes by
   default), each worker writing the FMUs once and reusing its FMU instances (:mod:`.worker`);
4. writes one row per run into a Parquet dataset as runs finish (:mod:`.store`).

A run that fails is stored once, as ``status = "failed"`` with the FMU's message; a worker that dies
costs a retry on another worker. Ctrl-C or SIGTERM stops at once, with every finished run written.
"""
from __future__ import annotations

import collections
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .plan import Plan, make_plan
from .spec import Run, Spec, SpecError, load, parse
from .store import read, stored_ids

#: A Dask task carries several runs when runs are short: about this much work [s], at most MAX_BATCH
#: runs (the scheduling cost of a task, a few ms, is then a small fraction of it).
BATCH_SECONDS = 0.5
MAX_BATCH = 32

__all__ = ["Spec", "SpecError", "Summary", "load", "parse", "make_plan", "run_sweep", "read", "stored_ids",
           "plain_loop"]


@dataclass
class Summary:
    """What a sweep did: runs planned, already stored (skipped), done now, failed now; seconds."""

    out: Path
    planned: int
    skipped: int
    done: int
    failed: int
    seconds: float
    interrupted: bool = False
    dashboard: str | None = None
    loop_seconds: float = 0.0      # from the first run submitted to the last one stored


def _task(run: Run) -> dict[str, Any]:
    return {"run_id": run.run_id, "case": run.case, "system": run.system, "columns": run.columns,
            "params": run.params}


def _lost_row(run: Run, error: BaseException, metrics) -> dict[str, Any]:
    import math

    from distributed import KilledWorker

    if isinstance(error, KilledWorker):
        text = f"worker process died while running it, on every retry ({error})"
    else:
        text = f"{type(error).__name__}: {error}"
    return {"run_id": run.run_id, "case": run.case, "system": run.system, **run.columns, "status": "failed",
            "error": " ".join(text.split()), "steps": 0, "end_time": math.nan, **dict.fromkeys(metrics, math.nan),
            "wall_time": math.nan}


def _write_meta(out: Path, spec: Spec, plan: Plan, summary: dict) -> None:
    import os

    (out / "spec.toml.tmp").write_text(spec.text, encoding="utf-8")
    os.replace(out / "spec.toml.tmp", out / "spec.toml")
    meta = {"name": spec.name, "source": spec.source, "planned": len(plan.runs),
            "systems": {k: {"name": s.name, "fingerprints": {c: fp for c, (_, fp) in s.components.items()}}
                        for k, s in plan.systems.items()}, **summary}
    (out / "sweep.json.tmp").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    os.replace(out / "sweep.json.tmp", out / "sweep.json")


def run_sweep(spec: Spec | str | Path, out: str | Path, workers: int | None = None, scheduler: str | None = None,
              progress: bool | Callable[[int, int, str], None] = True, fmu_dir: str | Path | None = None,
              rows_per_part: int = 500, dashboard: bool = True,
              on_start: Callable[[Any], None] | None = None, batch: int | None = None) -> Summary:
    """Run every run of ``spec`` not yet stored in ``out``; returns a :class:`Summary`.

    Parameters
    ----------
    spec : a :class:`Spec`, or the path of its TOML file.
    out : the output folder (created): Parquet parts in ``out/runs`` (and ``out/series``).
    workers : worker processes of the LocalCluster (default: the number of CPUs); ignored with a scheduler.
    scheduler : ``tcp://HOST:PORT`` of a running Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else local).
    progress : a progress bar on stderr (True), silent (False) or ``callable(done, total, label)``.
    fmu_dir : where named systems' FMUs are built (default build/fmus).
    on_start : called with the Dask client once the cluster is up (tests use it to find the workers).
    batch : runs per Dask task (default: one until 4 runs are timed, then about BATCH_SECONDS of work).
    """
    from .engine import cluster, run_all
    from .progress import Progress
    from .store import Store, schema
    from .worker import run_batch

    if not isinstance(spec, Spec):
        spec = load(spec)
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers = {workers!r} is not allowed: the number of worker processes must be >= 1")
    if batch is not None and (not isinstance(batch, int) or isinstance(batch, bool) or batch < 1):
        raise ValueError(f"batch = {batch!r} is not allowed: runs per task must be >= 1")
    started = time.perf_counter()
    plan = make_plan(spec, fmu_dir)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"-o {out}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    store = Store(out, schema(plan.runs, spec.metrics), rows=rows_per_part)
    todo = [r for r in plan.runs if r.run_id not in store.written]
    skipped = len(plan.runs) - len(todo)
    bar = Progress(len(plan.runs), progress, title="sweep")
    bar.done = skipped
    done = failed = 0
    interrupted = False
    link = None
    loop_start = loop_end = 0.0
    bar.message(f"abs-cosim sweep {spec.name}: {len(plan.runs)} runs, {skipped} already in {out}, "
                f"{len(todo)} to do")
    try:
        if todo:
            with cluster(workers, scheduler, dashboard=dashboard) as client:
                link = client.dashboard_link if dashboard else None
                if link:
                    bar.message(f"Dask dashboard: {link}")
                if on_start:
                    on_start(client)
                def scatter():
                    return (client.scatter(plan.context(), broadcast=True, hash=False),)

                context = scatter()
                bar.restart_clock()
                loop_start = time.perf_counter()
                by_id = {r.run_id: r for r in todo}
                timing = {"runs": 0, "seconds": 0.0}
                retry: collections.deque = collections.deque()

                def batches():
                    """Runs in batches of about BATCH_SECONDS of work (one run each until 4 runs
                    have been timed); the runs of a batch that killed its workers come back one by one."""
                    i = 0
                    while True:
                        if retry:
                            yield [retry.popleft()]
                        elif i < len(todo):
                            size = 1
                            if batch:
                                size = batch
                            elif timing["runs"] >= 4:
                                mean = timing["seconds"] / timing["runs"]
                                size = max(1, min(MAX_BATCH, int(BATCH_SECONDS / max(mean, 1e-3))))
                            yield [_task(r) for r in todo[i:i + size]]
                            i += size
                        else:
                            yield None

                for runs, results, error in run_all(client, run_batch, batches(), context,
                                                    key=lambda b: b[0]["run_id"], rescatter=scatter):
                    if error is not None and len(runs) > 1:
                        retry.extend(runs)            # find the run that kills workers, if one does
                        continue
                    for k, run in enumerate(runs):
                        item = by_id[run["run_id"]]
                        if error is not None:
                            row, series = _lost_row(item, error, spec.metrics), None
                        else:
                            row, series = results[k]["row"], results[k]["series"]
                            if row["wall_time"] == row["wall_time"]:
                                timing["runs"] += 1
                                timing["seconds"] += row["wall_time"]
                        store.add(row, series)
                        done += 1
                        failed += row["status"] != "ok"
                        bar.update(f"{item.case} {item.columns}"[:70], failed=row["status"] != "ok")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        store.flush()
        loop_end = time.perf_counter()
        bar.close()
        summary = {"done_now": done, "failed_now": failed, "skipped": skipped, "interrupted": interrupted,
                   "seconds": round(time.perf_counter() - started, 3)}
        _write_meta(out, spec, plan, summary)
    result = Summary(out, len(plan.runs), skipped, done, failed, time.perf_counter() - started, interrupted, link,
                     loop_end - loop_start if loop_start else 0.0)
    if interrupted:
        raise SweepInterrupted(result)
    return result


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the sweep; ``summary`` says what was written."""

    def __init__(self, summary: Summary):
        super().__init__(f"interrupted: {summary.skipped + summary.done} of {summary.planned} runs stored")
        self.summary = summary


def plain_loop(spec: Spec | str | Path, fmu_dir: str | Path | None = None, reuse: bool = True) -> list[dict]:
    """Every run of ``spec`` one after the other in this process (no Dask, nothing stored): the
    reference of the tests and the benchmark. ``reuse`` False makes fresh instances for every run."""
    from . import worker

    if not isinstance(spec, Spec):
        spec = load(spec)
    plan = make_plan(spec, fmu_dir)
    context = plan.context()
    rows = []
    try:
        for run in plan.runs:
            rows.append(worker.run_task(context, _task(run))["row"])
            if not reuse:
                worker.release()
    finally:
        worker.release()
    return rows
