"""The sweep itself: plan, resume, run on the cluster, store, merge, say what happened.

:func:`run_sweep` checks the spec (:mod:`.plan`), takes the folder (:mod:`.lock`), finds what is
stored (:mod:`.index`), and runs the rest on Dask (:mod:`.engine`, :mod:`.worker`), storing rows as
they come (:mod:`.store`). What can go wrong, and what the sweep does:

* a run that the model fails is stored once, ``failed`` with ``failure = "model"``: final (a re-run
  would fail the same way), redone only with ``retry_failed``;
* a run lost to the infrastructure (its worker died on every try, a full disk, no memory) is retried
  :data:`INFRA_RETRIES` times, then stored ``failed`` with ``failure = "infrastructure"``: the next
  sweep into the folder redoes it;
* a lost scheduler, local workers that do not start, a full output disk, or a worker that runs
  other abs-cosim code stop the sweep with :class:`SweepStopped`: every finished run is stored, and
  the message says how to resume (the CLI exits 3);
* Ctrl-C or SIGTERM stops it at once with every finished run stored (:class:`SweepInterrupted`).
"""
from __future__ import annotations

import collections
import functools
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .index import FAILED, LOST, MAX_SMALL_PARTS, Index, compact
from .plan import Plan, make_plan
from .progress import Progress, run_label
from .spec import Spec, load
from .store import INFRASTRUCTURE, MODEL, STATUS_OK, Folder, Store, schema

#: A Dask task carries several runs when runs are short: about this much work [s], at most MAX_BATCH
#: runs (the scheduling cost of a task, a few ms, is then a small fraction of it). When the workers
#: store their rows themselves a task is one Parquet part: then about WORKER_BATCH_SECONDS of work.
BATCH_SECONDS = 0.5
WORKER_BATCH_SECONDS = 5.0
MAX_BATCH = 32
#: Tries of a run lost to the infrastructure within one sweep, after the first.
INFRA_RETRIES = 2
#: Planned runs made and looked up in the index per step of the resume pass.
CHUNK = 8192
#: With workers storing their rows, the client merges small parts this often [s].
MERGE_SECONDS = 30.0


@dataclass
class Summary:
    """What a sweep did: runs planned, already stored (skipped), done now, failed now (the model's),
    lost now (the infrastructure's, stored to be redone); what it found stored; seconds."""

    out: Path | str
    planned: int
    skipped: int
    done: int
    failed: int
    seconds: float
    interrupted: bool = False
    dashboard: str | None = None
    loop_seconds: float = 0.0      # from the first run submitted to the last one stored
    lost: int = 0
    found_failed: int = 0          # failed rows of the plan found in the folder (redone with retry_failed)
    found_lost: int = 0            # rows lost to the infrastructure found in the folder (redone)
    retried: int = 0               # tries repeated after an infrastructure failure
    most_in_flight: int = 0
    windows: list[int] | None = None   # tasks in flight allowed, as it followed the cluster's size
    error: str | None = None       # why the sweep stopped before its end


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the sweep; ``summary`` says what was written."""

    def __init__(self, summary: Summary, signum: int | None = None):
        super().__init__(f"interrupted: {summary.skipped + summary.done} of {summary.planned} runs stored")
        self.summary = summary
        self.exit_code = 128 + (signum or 2)        # the shell's convention: 130 Ctrl-C, 143 SIGTERM


class SweepStopped(RuntimeError):
    """The cluster or the storage failed: ``summary`` says what was stored; run again to resume."""

    def __init__(self, summary: Summary):
        super().__init__(f"{summary.error}; {summary.skipped + summary.done} of {summary.planned} runs stored in "
                         f"{summary.out}: run the same sweep again to resume")
        self.summary = summary


def first_run_id(batch: list[dict[str, Any]]) -> str:
    """The name a task gets in Dask: its first run's key."""
    return batch[0]["run_id"]


def task(run) -> dict[str, Any]:
    """What a worker needs of a run (plain data)."""
    return {"run_id": run.run_id, "case": run.case, "system": run.system, "columns": run.columns,
            "params": run.params}


class Backlog:
    """The runs to do: one pass over the plan (in chunks, checked against the index) marks them in a
    bitmap of the planned runs (a bit each); they are made again when their turn comes. Runs of a
    task that killed its workers, and runs lost to the infrastructure, come back first, one by one."""

    def __init__(self, plan: Plan, index: Index, retry_failed: bool):
        runs = plan.runs
        todo = np.zeros(len(runs), bool)
        self.found_failed = self.found_lost = 0
        for start in range(0, len(runs), CHUNK):
            ids = list(runs.keys(start, min(start + CHUNK, len(runs))))
            state = index.lookup(ids)
            self.found_failed += int(np.count_nonzero(state == FAILED))
            self.found_lost += int(np.count_nonzero(state == LOST))
            todo[start:start + len(ids)] = (state < 0) | (state == LOST) | ((state == FAILED) & retry_failed)
        self.runs, self.bits = runs, np.packbits(todo)
        self.total = int(np.count_nonzero(todo))
        self.skipped = len(runs) - self.total
        self.retry: collections.deque = collections.deque()
        self.cursor = 0

    def __bool__(self) -> bool:
        return bool(self.total)

    def _next(self):
        while self.cursor < len(self.runs):
            block = np.unpackbits(self.bits[self.cursor // 8:self.cursor // 8 + CHUNK // 8])
            hits = np.flatnonzero(block[:min(CHUNK, len(self.runs) - self.cursor)])
            base = self.cursor
            self.cursor += min(CHUNK, len(self.runs) - self.cursor)
            for k in hits:
                yield self.runs[base + int(k)]

    def batches(self, size: Callable[[], int]):
        """Tasks (lists of runs) as the loop asks for them; None when only retries may follow."""
        fresh = self._next()
        while True:
            if self.retry:
                yield [self.retry.popleft()]
                continue
            batch = [task(r) for _, r in zip(range(size()), fresh)]
            yield batch or None


class Sweep:
    """One sweep of ``plan`` into ``folder`` (see :func:`run_sweep` for the options)."""

    def __init__(self, plan: Plan, folder: Folder, options: dict[str, Any]):
        self.plan, self.folder, self.o = plan, folder, options
        self.spec = plan.spec
        self.bar = Progress(len(plan.runs), options["progress"], title="sweep")
        self.done = self.failed = self.lost = self.retried = 0
        self.tries: dict[str, int] = {}
        self.timing = {"runs": 0, "seconds": 0.0}
        self.stats: dict[str, Any] = {}
        self.context = plan.context()
        self.last_merge = time.monotonic()
        self.store = Store(folder, schema(self.spec, plan.columns), rows=options["rows_per_part"],
                           on_part=self.on_part)
        self.lock: Any = None

    # -- the parts -------------------------------------------------------------------------------
    def batch_size(self) -> int:
        """One run per task until 4 runs are timed, then about BATCH_SECONDS of work."""
        if self.o["batch"]:
            return self.o["batch"]
        if self.timing["runs"] < 4:
            return 1
        seconds = WORKER_BATCH_SECONDS if self.o["workers_write"] else BATCH_SECONDS
        mean = self.timing["seconds"] / self.timing["runs"]
        return max(1, min(MAX_BATCH, int(seconds / max(mean, 1e-3))))

    def merge(self, final: bool = False) -> None:
        index = Index.load(self.folder) if final else None
        compact(self.folder, "merged", final=final, index=index)
        self.last_merge = time.monotonic()

    def on_part(self) -> None:
        if self.store.count % MAX_SMALL_PARTS == 0:
            self.merge()

    def lost_row(self, item: dict[str, Any], text: str) -> dict[str, Any]:
        from .worker import failed, new_row

        row = new_row(self.context, item)
        row["worker"] = None
        return failed(row, INFRASTRUCTURE, text)

    # -- the loop --------------------------------------------------------------------------------
    def finished(self, item: dict[str, Any], result: dict[str, Any]) -> None:
        row = result["row"]
        if row["failure"] == INFRASTRUCTURE and self.tries.get(item["run_id"], 0) < INFRA_RETRIES:
            self.tries[item["run_id"]] = self.tries.get(item["run_id"], 0) + 1
            self.retried += 1
            self.backlog.retry.append(item)
            return
        if not result.get("stored"):
            self.store.add(row, result["series"])
        if row["status"] == STATUS_OK and math.isfinite(row["wall_time"]):
            self.timing["runs"] += 1
            self.timing["seconds"] += row["wall_time"]
        self.done += 1
        self.failed += row["failure"] == MODEL
        self.lost += row["failure"] == INFRASTRUCTURE
        self.bar.update(run_label(item, self.plan.columns), failed=row["status"] != STATUS_OK)

    def task_failed(self, batch: list[dict[str, Any]], error: BaseException) -> None:
        from distributed import KilledWorker

        from .worker import WorkerMismatch

        if isinstance(error, (WorkerMismatch, ImportError)):
            raise WorkerMismatch(f"a worker cannot run this sweep: {' '.join(str(error).split())}")
        if len(batch) > 1:
            self.backlog.retry.extend(batch)            # find the run that kills workers, if one does
            return
        if isinstance(error, KilledWorker):         # Dask tried it on allowed-failures + 1 workers already
            text = f"worker process died while running it, on every retry ({error})"
            self.tries[batch[0]["run_id"]] = INFRA_RETRIES
        else:
            text = f"{type(error).__name__}: {error}"
        self.finished(batch[0], {"row": self.lost_row(batch[0], text), "series": None})

    def scatter(self, client) -> tuple:
        """The sweep's FMUs and settings on every worker (again after the only holder died)."""
        return (client.scatter(self.context, broadcast=True, hash=False),)

    def loop(self, client) -> None:
        from .engine import check_workers, run_all
        from .worker import identity, run_batch

        if self.o["on_start"]:
            self.o["on_start"](client)
        expected = identity()
        check_workers(client, expected)
        self.context.update(client=expected)
        if self.o["workers_write"]:
            self.context.update(write_to=str(self.folder), schema=self.store.schema)

        scatter = functools.partial(self.scatter, client)
        args = scatter()
        self.bar.restart_clock()
        self.loop_start = time.perf_counter()
        for batch, results, error in run_all(client, run_batch, self.backlog.batches(self.batch_size), args,
                                             key=first_run_id, rescatter=scatter, stats=self.stats):
            if self.lock is not None:
                self.lock.renew()
            if error is not None:
                self.task_failed(batch, error)
            else:
                for item, result in zip(batch, results):
                    self.finished(item, result)
            if self.o["workers_write"] and time.monotonic() - self.last_merge > MERGE_SECONDS:
                self.merge()

    def run(self) -> Summary:
        """Take the folder, find what is stored, run the rest; the summary (or an exception)."""
        from .engine import ClusterError, cluster
        from .lock import FolderLock
        from .worker import WorkerMismatch

        started, interrupted, error, link = time.perf_counter(), False, None, None
        self.loop_start = 0.0
        with FolderLock(self.folder) as self.lock:
            self.folder.clean()
            index = Index.load(self.folder)
            self.backlog = Backlog(self.plan, index, self.o["retry_failed"])
            self.bar.done = self.backlog.skipped
            self.bar.message(self.opening(index))
            try:
                if self.backlog:
                    with cluster(self.o["workers"], self.o["scheduler"], dashboard=self.o["dashboard"],
                                 linger=False) as client:
                        link = client.dashboard_link if self.o["dashboard"] else None
                        if link:
                            self.bar.message(f"Dask dashboard: {link}")
                        self.loop(client)
            except KeyboardInterrupt:
                interrupted = True
            except (ClusterError, WorkerMismatch) as failure:
                error = " ".join(str(failure).split()) or type(failure).__name__
            except OSError as failure:              # the client's own writes (a full output disk)
                error = f"cannot write the results into {self.folder}: {' '.join(str(failure).split())}"
            finally:
                loop_end = time.perf_counter()
                error = self.close(error, bool(index.stale))
        summary = Summary(self.folder.location, len(self.plan.runs), self.backlog.skipped, self.done, self.failed,
                          time.perf_counter() - started, interrupted, link,
                          loop_end - self.loop_start if self.loop_start else 0.0, self.lost,
                          self.backlog.found_failed, self.backlog.found_lost, self.retried,
                          self.stats.get("most_in_flight", 0), self.stats.get("windows"), error)
        self.write_meta(summary)
        if interrupted:
            from .engine import last_signal

            raise SweepInterrupted(summary, last_signal())
        if error:
            raise SweepStopped(summary)
        return summary

    def opening(self, index: Index) -> str:
        b = self.backlog
        text = f"abs-cosim sweep {self.spec.name}: {len(self.plan.runs)} runs, {b.skipped} already in {self.folder}"
        if b.found_failed:
            text += (f" ({b.found_failed} of them failed: redone now)" if self.o["retry_failed"] else
                     f" ({b.found_failed} failed: kept; --retry-failed redoes them)")
        if b.found_lost:
            text += f", {b.found_lost} lost to the infrastructure before: redone now"
        return text + f", {b.total} to do"

    def close(self, error: str | None, stale: bool) -> str | None:
        """Store the buffered rows and merge small parts; a storage error becomes the sweep's error."""
        try:
            self.store.flush()
            if self.done or stale:
                self.merge(final=True)
        except OSError as failure:
            error = error or f"cannot write the results into {self.folder}: {' '.join(str(failure).split())}"
        finally:
            self.bar.close()
        return error

    def write_meta(self, summary: Summary) -> None:
        from plant.version import __version__

        meta = {"name": self.spec.name, "source": self.spec.source, "planned": len(self.plan.runs),
                "abs_cosim_version": __version__,
                "systems": {k: {"name": s.name, "fingerprints": {c: fp for c, (_, fp) in s.components.items()}}
                            for k, s in self.plan.systems.items()},
                **{k: v for k, v in asdict(summary).items() if k not in ("out", "planned", "dashboard")}}
        meta["seconds"] = round(meta["seconds"], 3)
        try:
            self.folder.write("spec.toml", self.spec.text.encode())
            self.folder.write("sweep.json", (json.dumps(meta, indent=2) + "\n").encode())
        except OSError as failure:
            if not summary.error:
                summary.error = f"cannot write the sweep's metadata into {self.folder}: {failure}"


def _positive(name: str, value: Any) -> None:
    if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
        raise ValueError(f"{name} = {value!r} is not allowed: must be an integer >= 1")


def run_sweep(spec: Spec | str | Path, out: str | Path, workers: int | None = None, scheduler: str | None = None,
              progress: bool | Callable[[int, int, str], None] = True, fmu_dir: str | Path | None = None,
              rows_per_part: int = 500, dashboard: bool = True, on_start: Callable[[Any], None] | None = None,
              batch: int | None = None, retry_failed: bool = False, workers_write: bool = False) -> Summary:
    """Run every run of ``spec`` not yet stored in ``out``; returns a :class:`Summary`.

    Parameters
    ----------
    spec : a :class:`Spec`, or the path of its TOML file.
    out : the output folder (created), a path or an fsspec URL: Parquet parts in ``out/runs`` (and
        ``out/series``).
    workers : worker processes of the LocalCluster (default: the number of CPUs); ignored with a scheduler.
    scheduler : ``tcp://HOST:PORT`` of a running Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else local).
    progress : a progress bar on stderr (True), silent (False) or ``callable(done, total, label)``.
    fmu_dir : where named systems' FMUs are built (default build/fmus).
    rows_per_part : rows the client buffers before it writes a part (also every 5 s).
    on_start : called with the Dask client once the cluster is up (tests use it to find the workers).
    batch : runs per Dask task (default: one until 4 runs are timed, then about BATCH_SECONDS of work).
    retry_failed : also redo the runs stored as failed by the model (infrastructure failures are
        always redone).
    workers_write : every worker stores its own rows and series in ``out`` (which every worker must
        reach: a shared file system or an object store), the client only merges small parts.

    Raises
    ------
    SpecError before anything runs; FolderBusy if another sweep writes into ``out``;
    SweepInterrupted (Ctrl-C, SIGTERM) and SweepStopped (cluster or storage failed) after storing
    every finished run.
    """
    _positive("workers", workers)
    _positive("batch", batch)
    _positive("rows_per_part", rows_per_part)
    if not isinstance(spec, Spec):
        spec = load(spec)
    plan = make_plan(spec, fmu_dir)
    folder = Folder(out)
    if folder.local and Path(folder.root).exists() and not Path(folder.root).is_dir():
        raise ValueError(f"-o {out}: not a folder")
    folder.make()
    options = {"workers": workers, "scheduler": scheduler, "progress": progress, "rows_per_part": rows_per_part,
               "dashboard": dashboard, "on_start": on_start, "batch": batch, "retry_failed": retry_failed,
               "workers_write": workers_write}
    return Sweep(plan, folder, options).run()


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
            rows.append(worker.run_task(context, task(run))["row"])
            if not reuse:
                worker.release()
    finally:
        worker.release()
    return rows
