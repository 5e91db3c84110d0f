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
    """The scheduler could not be reached, was lost, or the local workers could not start."""


#: Attempts at starting a LocalCluster: a worker that dies while the cluster starts ("Nanny failed to
#: start") aborts the start; the next attempt usually succeeds.
START_ATTEMPTS = 3


#: Set by SIGTERM or Ctrl-C while a cluster is open; :func:`run_all` stops at its next look (0.05 s).
_STOP = threading.Event()
_SIGNAL: dict[str, int | None] = {"last": None}


def last_signal() -> int | None:
    """The signal that stopped the last sweep (None after Ctrl-C outside a cluster, or none at all)."""
    return _SIGNAL["last"]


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
        _SIGNAL["last"] = signum
        if _STOP.is_set():
            raise KeyboardInterrupt(f"signal {signum}")
        _STOP.set()

    _STOP.clear()
    _SIGNAL["last"] = None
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


#: Loggers that report the loss of workers (and of the scattered sweep context) as errors.
_LOSS_LOGGERS = ("distributed.scheduler", "distributed.nanny", "distributed.worker", "distributed.core")


def _kill_local_workers(local) -> None:
    """SIGKILL the worker processes of our own LocalCluster (their runs are lost, their rows not).
    The scheduler's complaints about it are silenced until the cluster is closed (intended here)."""
    for name in _LOSS_LOGGERS:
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
            quiet: bool = True, linger: bool = True) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (or $DASK_SCHEDULER_ADDRESS) if given, else on a
    LocalCluster of ``workers`` processes (default: the number of CPUs) with one thread each.
    ``linger`` False stops a local cluster's workers at once when the block ends (the caller has
    every result it needs): no second of waiting for them to shut down gracefully."""
    address = scheduler or os.environ.get(ENV_SCHEDULER) or None
    with stop_on_signals():
        if address:
            with _remote(address) as client:
                yield client
        else:
            with _local(workers, dashboard, logging.WARNING if quiet else logging.INFO, linger) as client:
                yield client


@contextlib.contextmanager
def _remote(address: str) -> Iterator[Any]:
    from distributed import Client

    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as error:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {error}") from None
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=5)


def _start_local(workers: int | None, dashboard: bool, level: int, tmp: str):
    """A LocalCluster, started again (up to START_ATTEMPTS times) when a worker dies while it starts."""
    from distributed import LocalCluster

    for attempt in range(1, START_ATTEMPTS + 1):
        try:
            return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                dashboard_address=":0" if dashboard else None, local_directory=tmp,
                                silence_logs=level)
        except KeyboardInterrupt:
            raise
        except Exception as error:
            check_stop()
            if attempt == START_ATTEMPTS:
                raise ClusterError(f"the local Dask workers did not start ({START_ATTEMPTS} attempts, in {tmp}): "
                                   f"{type(error).__name__}: {' '.join(str(error).split())}") from None
            time.sleep(0.5 * attempt)
    raise AssertionError("unreachable")


@contextlib.contextmanager
def _local(workers: int | None, dashboard: bool, level: int, linger: bool = True) -> Iterator[Any]:
    import dask
    from distributed import Client

    stack = contextlib.ExitStack()
    try:
        tmp = tempfile.mkdtemp(prefix="abs-cosim-dask-")
    except OSError as error:
        raise ClusterError(f"cannot make the local cluster's folder in {tempfile.gettempdir()}: {error}") from None
    local = client = None
    at_once = False
    levels = {name: logging.getLogger(name).level for name in _LOSS_LOGGERS}
    try:
        # the nannies hand this configuration to every worker they start
        stack.enter_context(dask.config.set(LOCAL_CONFIG))
        # without a dashboard the scheduler still serves /health on 8787, or any free port when
        # that is taken, with a warning: any port is fine here
        warnings.filterwarnings("ignore", message="Port 8787 is already in use", category=UserWarning)
        local = _start_local(workers, dashboard, level, tmp)
        client = Client(local)
        yield client
        at_once = not linger                   # done: stop the workers the quick way
    except BaseException:
        at_once = True                         # an interrupt or an error: stop them now
        raise
    finally:
        with _sigterm_ignored():           # a second SIGTERM must not cut the cleanup short
            if at_once and local is not None:
                _kill_local_workers(local)
            # once the workers are dead, do not wait seconds for the scheduler and the nannies to
            # agree on it (their threads end with this process)
            wait = 0.5 if at_once else 10
            with contextlib.suppress(Exception):
                if client is not None:
                    client.close(timeout=wait)
            with contextlib.suppress(Exception):
                if local is not None:
                    local.close(timeout=wait)
            if at_once and local is not None:
                local.shutdown_on_close = False     # nor at exit (distributed's atexit waits 10 s)
            stack.close()
            shutil.rmtree(tmp, ignore_errors=True)
            for name, level in levels.items():
                logging.getLogger(name).setLevel(level)


def worker_count(client) -> int:
    """Worker processes of the cluster now (the client's view, refreshed by Dask every 2 s). Threads
    do not count: a process runs its FMU work one run at a time (cosim.sweep.worker)."""
    info = client.scheduler_info()
    return max(1, len(info.get("workers", {})))


def window_for(client, per_worker: int = 3, least: int = 4) -> int:
    """Tasks to keep in flight: ``per_worker`` per worker process (one running, the next ones
    waiting, so that no worker idles between tasks), at least ``least``; it follows the cluster as
    workers join and leave."""
    return max(least, per_worker * worker_count(client))


#: How long a client that lost its scheduler may take to reconnect before the sweep gives up [s]
#: (distributed's client itself gives up after about 10 s).
RECONNECT_SECONDS = 30.0


def lost(client) -> bool:
    """True when the client has lost its scheduler for good. A client that is reconnecting gets up
    to RECONNECT_SECONDS: if it is back, its cancelled tasks are submitted again."""
    deadline = time.monotonic() + RECONNECT_SECONDS
    while getattr(client, "status", "running") == "connecting" and time.monotonic() < deadline:
        check_stop()
        time.sleep(0.2)
    return getattr(client, "status", "running") != "running"


_END = object()


def _address(client) -> str:
    with contextlib.suppress(Exception):
        return str(client.scheduler.address)
    return "?"


class _Flight:
    """The tasks in flight of :func:`run_all`: submission, retries after a lost worker, cancellation."""

    def __init__(self, client, fn: Callable, args: tuple, key: Callable[[Any], str] | None,
                 rescatter: Callable[[], tuple] | None):
        import uuid

        from distributed import as_completed

        self.client, self.fn, self.key, self.rescatter = client, fn, key, rescatter
        self.token = uuid.uuid4().hex[:8]
        self.pending: dict[Any, Any] = {}
        self.done = as_completed()
        self.args, self.generation = args, 0
        self.tries: dict[int, int] = {}
        self.most = 0

    def send(self, item, attempt: int = 0) -> None:
        name = f"abs-cosim-{self.key(item) if self.key else id(item)}-{self.token}" + (f"-{attempt}" if attempt else "")
        future = self.client.submit(self.fn, *self.args, item, key=name, pure=False)
        future.generation = self.generation
        self.pending[future] = item
        self.done.add(future)
        self.most = max(self.most, len(self.pending))

    def resend(self, future, item) -> bool:
        """Submit ``item`` again when its scattered arguments went with a dead worker (3 times at most)."""
        attempt = self.tries.get(id(item), 0) + 1
        if self.rescatter is None or attempt > 3:
            return False
        self.tries[id(item)] = attempt
        if future.generation == self.generation:
            self.args = self.rescatter()
            self.generation += 1
        future.release()
        self.send(item, attempt)
        return True

    def cancel(self) -> None:
        if self.pending:
            with contextlib.suppress(Exception):
                self.client.cancel(list(self.pending), force=True)


def run_all(client, fn: Callable, items: Iterable[Any], args: tuple = (), window: int | Callable[[], int] | None = None,
            key: Callable[[Any], str] | None = None, rescatter: Callable[[], tuple] | None = None,
            stats: dict | None = None) -> Iterator[tuple[Any, Any, BaseException | None]]:
    """Yield (item, fn(*args, item), None) as the runs finish, or (item, None, error) when the task
    raised (``distributed.KilledWorker`` when it killed its workers). ``items`` may yield None for
    "nothing now": it is asked again after the next result, and the loop ends when nothing is
    running. At most ``window`` tasks are in flight (an int, or a callable asked as the loop goes;
    default :func:`window_for`: it grows as workers join), so a sweep of a million runs does not put a
    million tasks on the scheduler. Pending tasks are cancelled if the consumer stops. ``stats`` gets
    ``most_in_flight`` and ``windows`` (the window's values as it changed). ClusterError if the
    scheduler is lost for good.

    ``args`` may hold scattered data (the sweep's FMUs and settings). If the only worker holding it
    dies, the runs that needed it are cancelled: then ``rescatter()`` gives new ``args`` and those
    runs are submitted again (at most 3 times each)."""
    from concurrent.futures import CancelledError

    limit = window if callable(window) else (lambda: window) if window else (lambda: window_for(client))
    source = iter(items)
    flight = _Flight(client, fn, args, key, rescatter)
    exhausted = False
    target, next_look = limit(), time.monotonic() + 1.0
    windows = [target]
    try:
        while True:
            if time.monotonic() >= next_look:          # workers joined or left
                target, next_look = limit(), time.monotonic() + 1.0
                if target != windows[-1]:
                    windows.append(target)
            while not exhausted and len(flight.pending) < target:
                item = next(source, _END)
                if item is _END:
                    exhausted = True
                elif item is None:                     # nothing to submit now (a source may yield more later)
                    break
                else:
                    flight.send(item)
            if flight.done.is_empty():
                break
            check_stop()
            if not flight.done.has_ready():
                if client.status != "running" and lost(client):
                    raise ClusterError(f"lost the Dask scheduler at {_address(client)}")
                time.sleep(0.05)
                continue
            future = next(flight.done)
            item = flight.pending.pop(future)
            error: BaseException | None = None
            try:
                result = future.result()
            except CancelledError as gone:   # its scattered arguments went with a dead worker, or the scheduler
                if client.status != "running" and lost(client):
                    raise ClusterError(f"lost the Dask scheduler at {_address(client)}") from None
                if flight.resend(future, item):
                    continue
                result, error = None, gone
            except Exception as failure:     # KilledWorker, or an exception inside fn
                result, error = None, failure
            future.release()
            yield item, result, error
    finally:
        if stats is not None:
            stats.update(most_in_flight=flight.most, windows=windows)
        flight.cancel()


def check_workers(client, expected: dict[str, str]) -> int:
    """Before the first task: WorkerMismatch (saying what to install) if a connected worker cannot
    import abs-cosim or runs other code than ``expected``; returns the number of workers checked.
    Workers that join later check themselves on their first task (cosim.sweep.worker.check_identity)."""
    from .worker import WorkerMismatch, identity, mismatch

    answers = client.run(identity, on_error="return")
    for address, answer in sorted(answers.items()):
        if isinstance(answer, BaseException):
            raise WorkerMismatch(f"worker {address} cannot run abs-cosim ({_reason(answer)}): install "
                                 f"abs-cosim=={expected['version']} there, the same as this client")
        problem = mismatch(answer, expected, f"worker {address}")
        if problem:
            raise WorkerMismatch(problem)
    return len(answers)


def _reason(error: BaseException) -> str:
    """A worker's error in one line; a missing module named as Python names it (Dask wraps it)."""
    import re

    text = " ".join(str(error).split())
    missing = re.search(r"No module named '[^']+'", text)
    return f"ModuleNotFoundError: {missing.group(0)}" if missing else f"{type(error).__name__}: {text}"
