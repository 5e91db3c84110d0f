"""Running the report's jobs in worker processes, with a progress bar.

The process pool is behind one small function, :func:`pool_map` (concurrent.futures, spawned
processes): another engine (e.g. Dask) replaces that function and nothing else. :func:`run_jobs`
adds what the report needs on top: a dead worker is replaced and its unfinished runs are repeated
(at most :data:`MAX_RESTARTS` times), and the results come back in the order of the jobs, whatever
the order the workers finish in.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable, Iterator, Sequence

from .config import MAX_RESTARTS
from .experiment import Job, Outcome, init_worker, run_job


class WorkerDied(RuntimeError):
    """A worker process died: the results not yet yielded are lost."""


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
             initializer: Callable[..., None], initargs: tuple) -> Iterator[tuple[Any, Any]]:
    """Yield (item, fn(item)) for every item as the ``workers`` processes finish them, each process
    started with ``initializer(*initargs)``; raises :class:`WorkerDied` if a process dies."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=initializer,
                                 initargs=initargs) as pool:
            futures = {pool.submit(fn, item): item for item in items}
            for future in as_completed(futures):
                yield futures[future], future.result()
    except BrokenProcessPool as error:
        raise WorkerDied(str(error)) from error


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
                f"{duration(elapsed)} elapsed, ~{duration(eta)} left  {self.label}")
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


def duration(seconds: float) -> str:
    """A duration as "42s" or "3m05s" ("?" if not finite)."""
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"
