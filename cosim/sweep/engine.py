"""The Dask side: a cluster to run on, interrupts that stop it cleanly, and the loop over the runs.

:func:`cluster` yields a ``distributed.Client``: on an existing scheduler (``scheduler`` or the
environment variable ``DASK_SCHEDULER_ADDRESS``), else on a ``LocalCluster`` of worker processes with
one thread each (pythonfmu FMUs share one interpreter per process: two threads of one process must
not step FMUs at once). The local cluster's folders live in one temporary folder, removed at the
end, also after a worker was killed. While it is open, SIGTERM and Ctrl-C stop the loop over the
runs (KeyboardInterrupt at its next look, within 0.05 s), and an interrupt kills the local worker
processes at once (a run inside an FMU
cannot be interrupted otherwise) before the cluster closes: nothing keeps running, nothing is left.

A worker that dies is replaced by its nanny and the scheduler gives its runs to another worker;
a run that took down ``distributed.scheduler.allowed-failures`` + 1 workers (default 3 + 1) comes
back as ``KilledWorker``.
"""
from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import tempfile
import threading
import time
import warnings
from typing import Any, Callable, Iterable, Iterator

from .. import interrupts

ENV_SCHEDULER = "DASK_SCHEDULER_ADDRESS"
#: Dask settings of the local cluster. The statistical profiler samples each worker's stack every
#: 10 ms and keeps a profile per second for the last 1000 s, and the transfer logs keep 1000 entries:
#: together they grew a worker by ~3 kB per run over 10,000 short runs (benchmarks/sweep.py), and the
#: sampling costs CPU in the thread that steps the FMUs. A sweep needs neither.
LOCAL_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.low-level-log-length": 50}


class ClusterError(RuntimeError):
    """The scheduler could not be reached."""


#: Set by SIGTERM or Ctrl-C while a cluster is open; :func:`run_all` stops at its next look (0.05 s).
_STOP = threading.Event()


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Within the block SIGTERM and SIGINT (Ctrl-C) ask the sweep to stop: :func:`run_all` raises
    KeyboardInterrupt at its next look, a point where no lock of Dask's is held (an exception raised
    by the signal handler itself could land inside the client and hang its cleanup). A second signal
    raises at once. Main thread only; elsewhere the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        interrupts.note(signum)          # the command line's exit code: 128 + signum
        if _STOP.is_set():
            raise KeyboardInterrupt(f"signal {signum}")
        _STOP.set()

    _STOP.clear()
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    stopped = _STOP.is_set()
    _STOP.clear()
    if stopped:                  # a signal that came after the last look
        raise KeyboardInterrupt("stopped by a signal")


def check_stop() -> None:
    """KeyboardInterrupt if a signal asked the sweep to stop."""
    if _STOP.is_set():
        raise KeyboardInterrupt("stopped by a signal")


@contextlib.contextmanager
def _sigterm_ignored() -> Iterator[None]:
    """Within the block SIGTERM is ignored (main thread only); the block is bounded by timeouts."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _kill_local_workers(local) -> None:
    """SIGKILL the worker processes of our own LocalCluster (their runs are lost, their rows not)."""
    # the scheduler would log the loss of the scattered sweep context as an error: it is intended here
    for name in ("distributed.scheduler", "distributed.nanny", "distributed.worker", "distributed.core"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    from distributed.core import Status

    for nanny in list(getattr(local, "workers", {}).values()):
        # a running nanny starts a new worker in place of one that died; one closing does not
        with contextlib.suppress(Exception):
            nanny.status = Status.closing_gracefully
        pid = getattr(nanny, "pid", None)
        if pid:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None, dashboard: bool = True,
            quiet: bool = True) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (or $DASK_SCHEDULER_ADDRESS) if given, else on a
    LocalCluster of ``workers`` processes (default: the number of CPUs) with one thread each."""
    import dask
    from distributed import Client, LocalCluster

    stack = contextlib.ExitStack()
    address = scheduler or os.environ.get(ENV_SCHEDULER) or None
    level = logging.WARNING if quiet else logging.INFO
    with stop_on_signals():
        if address:
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as error:
                raise ClusterError(f"cannot reach the Dask scheduler at {address}: {error}") from None
            try:
                yield client
            finally:
                client.close()
            return
        tmp = tempfile.mkdtemp(prefix="abs-cosim-dask-")
        local = None
        client = None
        interrupted = False
        try:
            # the nannies hand this configuration to every worker they start
            stack.enter_context(dask.config.set(LOCAL_CONFIG))
            # without a dashboard the scheduler still serves /health on 8787, or any free port when
            # that is taken, with a warning: any port is fine here
            warnings.filterwarnings("ignore", message="Port 8787 is already in use", category=UserWarning)
            local = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                 dashboard_address=":0" if dashboard else None, local_directory=tmp,
                                 silence_logs=level)
            client = Client(local)
            yield client
        except BaseException:
            interrupted = True
            raise
        finally:
            with _sigterm_ignored():           # a second SIGTERM must not cut the cleanup short
                if interrupted and local is not None:
                    _kill_local_workers(local)
                # after an interrupt the workers are dead already: do not wait seconds for the
                # scheduler and the nannies to agree on it (their threads end with this process)
                wait = 0.5 if interrupted else 10
                with contextlib.suppress(Exception):
                    if client is not None:
                        client.close(timeout=wait)
                with contextlib.suppress(Exception):
                    if local is not None:
                        local.close(timeout=wait)
                if interrupted and local is not None:
                    local.shutdown_on_close = False     # nor at exit (distributed's atexit waits 10 s)
                stack.close()
                shutil.rmtree(tmp, ignore_errors=True)


def worker_count(client) -> int:
    """Threads of the cluster (one per worker process here)."""
    info = client.scheduler_info()
    return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))


def run_all(client, fn: Callable, items: Iterable[Any], args: tuple = (), window: int | None = None,
            key: Callable[[Any], str] | None = None, rescatter: Callable[[], tuple] | None = None,
            ) -> Iterator[tuple[Any, Any, BaseException | None]]:
    """Yield (item, fn(*args, item), None) as the runs finish, or (item, None, error) when the task
    raised (``distributed.KilledWorker`` when it killed its workers). ``items`` may yield None for
    "nothing now": it is asked again after the next result, and the loop ends when nothing is
    running. At most ``window`` runs are
    submitted at a time (default: 4 per worker thread, at least 16), so a sweep of a million runs
    does not put a million tasks on the scheduler. Pending runs are cancelled if the consumer stops.

    ``args`` may hold scattered data (the sweep's FMUs and settings). If the only worker holding it
    dies, the runs that needed it are cancelled: then ``rescatter()`` gives new ``args`` and those
    runs are submitted again (at most 3 times each)."""
    import uuid
    from concurrent.futures import CancelledError

    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    window = window or max(16, 4 * worker_count(client))
    source = iter(items)
    pending: dict[Any, Any] = {}
    done = as_completed()
    state = {"args": args, "generation": 0}
    tries: dict[int, int] = {}

    def send(item, attempt: int = 0) -> None:
        name = f"abs-cosim-{key(item) if key else id(item)}-{token}" + (f"-{attempt}" if attempt else "")
        future = client.submit(fn, *state["args"], item, key=name, pure=False)
        future.generation = state["generation"]
        pending[future] = item
        done.add(future)

    def submit() -> bool:
        for item in source:
            if item is None:          # nothing to submit now (a source may yield more later)
                return False
            send(item)
            return True
        return False

    try:
        for _ in range(window):
            if not submit():
                break
        while not done.is_empty():
            check_stop()
            if not done.has_ready():
                time.sleep(0.05)
                continue
            future = next(done)
            item = pending.pop(future)
            try:
                result, error = future.result(), None
            except CancelledError as lost:   # its scattered arguments went with a dead worker
                result, error = None, lost
                attempt = tries.get(id(item), 0) + 1
                if rescatter is not None and attempt <= 3:
                    tries[id(item)] = attempt
                    if future.generation == state["generation"]:
                        state["args"] = rescatter()
                        state["generation"] += 1
                    future.release()
                    send(item, attempt)
                    continue
            except Exception as failure:     # KilledWorker, or an exception inside fn
                result, error = None, failure
            future.release()
            yield item, result, error
            submit()
    finally:
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(list(pending), force=True)
