"""Running the report's jobs in worker processes, with a progress bar.

The engine is behind one small function, :func:`pool_map`: Dask (``distributed``), the engine of
``abs-cosim sweep`` (:mod:`cosim.sweep.engine`), on a LocalCluster of one-thread worker processes. :func:`run_jobs`
adds what the report needs on top: a dead worker is replaced and its unfinished runs are repeated
(at most :data:`MAX_RESTARTS` times), and the results come back in the order of the jobs, whatever
the order the workers finish in.
"""
from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

from distributed.diagnostics.plugin import WorkerPlugin

from .config import MAX_RESTARTS
from .experiment import Job, Outcome, init_worker, run_job

if TYPE_CHECKING:
    from ..sweep.progress import Progress


class WorkerDied(RuntimeError):
    """A worker process died: the results not yet yielded are lost."""


class _Initializer(WorkerPlugin):
    """A Dask worker plugin running ``initializer(*initargs)`` on every worker, also on a worker that
    replaces one that died."""

    name = "abs-cosim-report-init"

    def __init__(self, initializer: Callable[..., None], initargs: tuple):
        self.initializer, self.initargs = initializer, initargs

    def setup(self, worker) -> None:
        self.initializer(*self.initargs)


_SESSION: dict[str, Any] = {}


@contextlib.contextmanager
def session(workers: int) -> Iterator[None]:
    """Keep one Dask cluster of ``workers`` processes for every :func:`pool_map` inside the block
    (the report's two stages share it)."""
    from ..sweep.engine import cluster

    with cluster(workers, dashboard=False) as client:
        _SESSION["client"] = client
        try:
            yield
        finally:
            _SESSION.pop("client", None)


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
             initializer: Callable[..., None], initargs: tuple) -> Iterator[tuple[Any, Any]]:
    """Yield (item, fn(item)) for every item as the ``workers`` processes finish them, each process
    started with ``initializer(*initargs)``; raises :class:`WorkerDied` if a run killed its workers.

    The engine is Dask (:func:`cosim.sweep.engine.cluster`: a LocalCluster of one-thread worker
    processes, or the cluster of an enclosing :func:`session`); a worker that dies is replaced and
    its runs go to another worker before this gives up on them.
    """
    from distributed import KilledWorker

    from ..sweep.engine import cluster, run_all

    with contextlib.ExitStack() as stack:
        client = _SESSION.get("client") or stack.enter_context(cluster(workers, dashboard=False))
        client.register_plugin(_Initializer(initializer, initargs), name=_Initializer.name)
        for item, result, error in run_all(client, fn, items, window=len(items) or 1):
            if isinstance(error, KilledWorker):
                raise WorkerDied(str(error))
            if error is not None:
                raise error
            yield item, result


def run_jobs(jobs: Sequence[Job], descriptions: dict[str, Any], workers: int, progress: "Progress"
             ) -> dict[tuple, Outcome]:
    """Run ``jobs`` in ``workers`` processes; a dead worker is replaced and its runs repeated."""
    results: dict[tuple, Outcome] = {}
    pending = list(jobs)
    restarts = 0
    while pending:
        try:
            for job, outcome in pool_map(run_job, pending, workers, init_worker, (descriptions,)):
                results[job.key] = outcome
                progress.update(" ".join(map(str, job.key)))
        except WorkerDied:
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
    return {job.key: results[job.key] for job in jobs}
