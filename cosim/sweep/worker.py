"""One run of a sweep, in a worker process: FMUs written and instantiated once, instances reused.

A worker keeps, per sweep context, the FMU files (written once into the worker's own folder, checked
against their fingerprints) and one :class:`cosim.slave.FmuSlave` per (component, FMU fingerprint).
Before every run but the first an instance is reset with fmi2Reset (:meth:`FmuSlave.reset`), which
pythonfmu implements by building the model object anew from its start values;
``tests/system/test_sweep.py`` checks that a run on reset instances equals, bit for bit, the same run
on fresh ones. An instance that failed with fmi2Fatal cannot be reset: it is dropped (left
allocated, as :meth:`FmuSlave.close` does: its reset fails) and the next run instantiates a fresh one.

**One FMU thread per process.** pythonfmu FMUs share the interpreter of the process that loads them,
and the instances here are shared by every task of the process. A Dask worker started with the
defaults (``dask worker ADDRESS``: one thread per core) runs several tasks at once; two threads
stepping FMUs at once crash the process or give wrong numbers. So every task hands its runs to the
process's single FMU thread (:func:`on_fmu_thread`) and waits: whatever the worker's thread count,
the FMUs of a process run one at a time, always on the same thread.

:func:`run_task` never raises for a run that fails: the row says ``status = "failed"`` with the
message, and ``failure`` says whose failure it is: ``model`` (the FMUs or the system; final) or
``infrastructure`` (the worker could not write or extract its FMUs, ran out of memory...: the sweep
retries it). A worker that runs other abs-cosim code than the client refuses every task
(:class:`WorkerMismatch`) before it runs one.
"""
from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

from ..arguments import one_line
from .store import INFRASTRUCTURE, MODEL, STATUS_FAILED, STATUS_OK

#: context id -> {"dir": folder of the FMU files, "paths": fingerprint -> path}
_CONTEXTS: dict[str, dict[str, Any]] = {}
#: (component, fingerprint) -> FmuSlave, and whether it ran since it was made or reset
_SLAVES: dict[tuple[str, str], Any] = {}
_USED: set[tuple[str, str]] = set()
#: runs done by this process (the benchmark reads it)
STATS = {"runs": 0, "instantiations": 0, "resets": 0}
FMU_THREAD_NAME = "abs-cosim-fmu"
_THREAD: dict[str, ThreadPoolExecutor] = {}
_THREAD_LOCK = threading.Lock()
#: the parts this process stored (with ``write_to``): its writer name and how many
_PARTS: dict[str, Any] = {"count": 0, "writer": ""}


class WorkerMismatch(RuntimeError):
    """The worker runs other abs-cosim code than the client: its results could differ."""


class InfrastructureError(RuntimeError):
    """The worker could not prepare a run (not the model's fault): the sweep retries it."""


def on_fmu_thread(fn: Callable, *args: Any) -> Any:
    """``fn(*args)`` on this process's one FMU thread (started on first use); waits for it."""
    if threading.current_thread().name.startswith(FMU_THREAD_NAME):
        return fn(*args)
    with _THREAD_LOCK:
        pool = _THREAD.get("pool")
        if pool is None:
            pool = _THREAD["pool"] = ThreadPoolExecutor(1, thread_name_prefix=FMU_THREAD_NAME)
    return pool.submit(fn, *args).result()


@lru_cache(maxsize=1)
def identity() -> dict[str, str]:
    """What the client and every worker must agree on: the abs-cosim version and a SHA-256 of its
    Python code (cosim/: the master, the FMU wrapper, the metrics that make a row)."""
    import hashlib

    from plant.version import __version__

    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return {"version": __version__, "code": digest.hexdigest()[:16], "python": ".".join(map(str, _version()))}


def _version() -> tuple[int, int]:
    import sys

    return sys.version_info[:2]


def mismatch(theirs: dict[str, str], expected: dict[str, str], where: str) -> str | None:
    """Why ``theirs`` (a worker's :func:`identity`) cannot run the client's sweep, or None."""
    if theirs.get("version") != expected["version"]:
        return (f"{where} runs abs-cosim {theirs.get('version')}, the client {expected['version']}: install "
                f"abs-cosim=={expected['version']} on the workers (pip install abs-cosim=={expected['version']}, "
                f"or the client's checkout)")
    if theirs.get("code") != expected["code"]:
        return (f"{where} runs abs-cosim {theirs.get('version')} with other code than the client (code "
                f"{theirs.get('code')} vs {expected['code']}): install the client's abs-cosim on the workers")
    return None


def check_identity(expected: dict[str, str] | None) -> None:
    """WorkerMismatch naming what to install if this process runs other code than ``expected``."""
    if expected:
        problem = mismatch(identity(), expected, f"worker {socket.gethostname()}:{os.getpid()}")
        if problem:
            raise WorkerMismatch(problem)


def _work_dir() -> str:
    """The Dask worker's own folder (removed with the worker), else a temporary folder."""
    try:
        from distributed import get_worker

        folder = get_worker().local_directory
    except (ImportError, ValueError):
        folder = None
    if folder:
        # FmuSlave extracts each FMU with tempfile.mkdtemp: keep those inside the worker's folder too,
        # so that nothing is left in /tmp when a worker is killed
        tempfile.tempdir = folder
        return tempfile.mkdtemp(prefix="abs-cosim-fmus-", dir=folder)
    return tempfile.mkdtemp(prefix="abs-cosim-fmus-")


def _fmu_paths(context: dict[str, Any]) -> dict[str, Path]:
    from ..build import result_fingerprint

    entry = _CONTEXTS.get(context["id"])
    if entry is None:
        folder = Path(_work_dir())
        paths = {}
        for fp, (name, content) in context["fmus"].items():
            target = folder / fp[:16] / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
            if result_fingerprint(target) != fp:
                raise InfrastructureError(f"{name} arrived damaged at this worker (its fingerprint differs)")
            paths[fp] = target
        entry = _CONTEXTS[context["id"]] = {"dir": folder, "paths": paths}
    return entry["paths"]


def _slaves(system, paths: dict[str, Path]) -> dict[str, Any]:
    from ..slave import FmuSlave

    slaves = {}
    for comp, (_, fp) in system.components.items():
        key = (comp, fp)
        slave = _SLAVES.get(key)
        if slave is not None and key in _USED:
            try:
                slave.reset()
                STATS["resets"] += 1
                _USED.discard(key)
            except Exception:
                _drop(key)
                slave = None
        if slave is None:
            slave = _SLAVES[key] = FmuSlave(paths[fp], comp)
            STATS["instantiations"] += 1
        slaves[comp] = slave
    return slaves


def _drop(key) -> None:
    slave = _SLAVES.pop(key, None)
    _USED.discard(key)
    if slave is not None:
        slave.close()          # after fmi2Fatal it only removes the extracted files


def release() -> None:
    """Free every cached instance (the end of a plain in-process loop; workers just exit)."""
    import shutil

    for key in list(_SLAVES):
        _drop(key)
    for entry in _CONTEXTS.values():
        shutil.rmtree(entry["dir"], ignore_errors=True)
    _CONTEXTS.clear()


def measure(data, names, values: dict[str, dict[str, Any]] | None = None) -> dict[str, float]:
    """The metrics ``names`` of one run (cosim.metrics.compute, and its tracking and mu-jump metrics if
    asked); ``values``: the run's parameter values per component, for the ideal stop of a utilisation."""
    from .. import metrics as _metrics

    out = dict.fromkeys(names, math.nan)
    base = _metrics.compute(data).as_dict()
    out.update({k: v for k, v in base.items() if k in out})
    if set(names) & set(_metrics.TRACKING_COLUMNS):
        out.update({k: v for k, v in _metrics.tracking_metrics(data).items() if k in out})
    if set(names) & set(_metrics.JUMP_COLUMNS):
        if values is not None and any(n.startswith("utilisation") for n in names):
            from ..engines.ideal import jump_metrics_for

            jump = jump_metrics_for(data, values)
        else:
            jump = _metrics.jump_metrics(data)
        out.update({k: v for k, v in jump.items() if k in out})
    return out


def new_row(context: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    """The row of ``run`` before it ran: its columns, status ok, no metric yet."""
    plan = context["systems"][run["case"]]
    return {"run_id": run["run_id"], "case": run["case"], "system": run["system"], **run["columns"],
            "status": STATUS_OK, "failure": None, "error": None, "stopped_by": None, "steps": 0, "end_time": math.nan,
            **dict.fromkeys(context["metrics"], math.nan),
            "fingerprint": json.dumps({c: fp for c, (_, fp) in sorted(plan.components.items())}),
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def failed(row: dict[str, Any], failure: str, text: str) -> dict[str, Any]:
    row.update(status=STATUS_FAILED, failure=failure, error=one_line(text))
    return row


def _simulate(context: dict[str, Any], run: dict[str, Any], row: dict[str, Any]):
    """Run ``run`` on the cached instances; fills ``row``, returns the series (or None)."""
    from ..master import Connection
    from ..run import run_slaves
    from ..ssp import SystemDescription

    plan = context["systems"][run["case"]]
    paths = _fmu_paths(context)
    slaves = _slaves(plan, paths)
    system = SystemDescription(plan.name, {c: paths[fp] for c, (_, fp) in plan.components.items()},
                               [Connection(*c) for c in plan.connections], plan.parameters, plan.step,
                               plan.start_time, plan.stop_time)
    _USED.update((c, fp) for c, (_, fp) in plan.components.items())
    result = run_slaves(slaves, system, context["algorithm"], run["params"], stop_time=context["stop_time"],
                        step=context["step"], stop_when=context["stop_when"])
    row["steps"], row["stopped_by"] = result.steps, result.stopped_by
    if len(result.data):
        row["end_time"] = float(result.data["time"][-1])
    if result.error:
        failed(row, MODEL, result.error)
    elif len(result.data) < 2:
        failed(row, MODEL, "no results")
    else:
        values = {c: {**plan.parameters.get(c, {}), **run["params"].get(c, {})} for c in plan.parameters}
        row.update(measure(result.data, context["metrics"], values))
        if context["signals"]:
            return {"time": result.data["time"].copy(), **{s: result.data[s].copy() for s in context["signals"]}}
    return None


def run_task(context: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run (``run``: run_id, case, system, columns, params); returns its row and series."""
    start = time.perf_counter()
    row = new_row(context, run)
    series = None
    try:
        series = _simulate(context, run, row)
    except (OSError, MemoryError, InfrastructureError) as error:    # a full disk, no memory: not the model
        failed(row, INFRASTRUCTURE, f"{type(error).__name__}: {error}")
    except Exception as error:      # a configuration or FMU error: the row says so
        failed(row, MODEL, f"{type(error).__name__}: {error}")
    STATS["runs"] += 1
    row["wall_time"] = time.perf_counter() - start
    return {"row": row, "series": series}


def _batch(context: dict[str, Any], runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    check_identity(context.get("client"))
    results = [run_task(context, run) for run in runs]
    target = context.get("write_to")
    if target:                       # this worker stores its rows (and series) itself
        from .store import Folder, write_rows

        if not _PARTS["writer"]:
            _PARTS["writer"] = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:4]}".replace("_", "-")
        series = [(r["row"]["run_id"], r["series"]) for r in results if r["series"] is not None]
        write_rows(Folder(target), _PARTS["writer"], _PARTS["count"], [r["row"] for r in results],
                   context["schema"], series)
        _PARTS["count"] += 1
        results = [{"row": r["row"], "series": None, "stored": True} for r in results]
    return results


def run_batch(context: dict[str, Any], runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`run_task` for each of ``runs`` (one Dask task for several short runs), on the process's
    FMU thread; with ``context["write_to"]`` the rows are stored here and returned marked stored."""
    return on_fmu_thread(_batch, context, runs)
