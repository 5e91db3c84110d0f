"""One run of a sweep, in a worker process: FMUs written and instantiated once, instances reused.

A worker keeps, per sweep context, the FMU files (written once into the worker's own folder) and one
:class:`cosim.slave.FmuSlave` per (component, FMU fingerprint). Before every run but the first an
instance is reset with fmi2Reset (:meth:`FmuSlave.reset`), which pythonfmu implements by building the
model object anew from its start values; ``tests/system/test_sweep.py`` checks that a run on reset
instances equals, bit for bit, the same run on fresh ones. An instance that failed with fmi2Fatal
cannot be reset: it is dropped (left allocated, as :meth:`FmuSlave.close` does) and the next run
instantiates a fresh one.

:func:`run_task` never raises for a run that fails: the row says ``status = "failed"`` with the
FMU's message. Only a dying process loses a run, and Dask gives it to another worker.
"""
from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

#: context id -> {"dir": folder of the FMU files, "paths": fingerprint -> path}
_CONTEXTS: dict[str, dict[str, Any]] = {}
#: (component, fingerprint) -> FmuSlave, and whether it ran since it was made or reset
_SLAVES: dict[tuple[str, str], Any] = {}
_USED: set[tuple[str, str]] = set()
#: runs done by this process (the benchmark reads it)
STATS = {"runs": 0, "instantiations": 0, "resets": 0}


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
    entry = _CONTEXTS.get(context["id"])
    if entry is None:
        folder = Path(_work_dir())
        paths = {}
        for fp, (name, content) in context["fmus"].items():
            target = folder / fp[:16] / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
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
    for key in list(_SLAVES):
        _drop(key)
    for entry in _CONTEXTS.values():
        import shutil

        shutil.rmtree(entry["dir"], ignore_errors=True)
    _CONTEXTS.clear()


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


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
        ideal = None
        if values is not None and any(n.startswith("utilisation") for n in names):
            from ..engines.ideal import stop_for

            ideal = stop_for(values.get("plant", {}), values.get("road"))
        out.update({k: v for k, v in _metrics.jump_metrics(data, ideal).items() if k in out})
    return out


def run_task(context: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run (``run``: run_id, case, system, columns, params); returns its row."""
    from ..master import Connection
    from ..run import run_slaves
    from ..ssp import SystemDescription

    start = time.perf_counter()
    plan = context["systems"][run["case"]]
    row: dict[str, Any] = {"run_id": run["run_id"], "case": run["case"], "system": run["system"],
                           **run["columns"], "status": "ok", "error": None, "stopped_by": None, "steps": 0,
                           "end_time": math.nan, **dict.fromkeys(context["metrics"], math.nan),
                           "fingerprint": json.dumps({c: fp for c, (_, fp) in sorted(plan.components.items())}),
                           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    series = None
    try:
        paths = _fmu_paths(context)
        slaves = _slaves(plan, paths)
        system = SystemDescription(plan.name, {c: paths[fp] for c, (_, fp) in plan.components.items()},
                                   [Connection(*c) for c in plan.connections], plan.parameters, plan.step,
                                   plan.start_time, plan.stop_time)
        _USED.update((c, fp) for c, (_, fp) in plan.components.items())
        result = run_slaves(slaves, system, context["algorithm"], run["params"], stop_time=context["stop_time"],
                            step=context["step"], stop_when=context["stop_when"])
        for comp, slave in slaves.items():
            if getattr(slave, "_fatal", False):
                _drop((comp, plan.components[comp][1]))
        row["steps"], row["stopped_by"] = result.steps, result.stopped_by
        if len(result.data):
            row["end_time"] = float(result.data["time"][-1])
        if result.error:
            row["status"], row["error"] = "failed", _one_line(result.error)
        elif len(result.data) < 2:
            row["status"], row["error"] = "failed", "no results"
        else:
            values = {c: {**plan.parameters.get(c, {}), **run["params"].get(c, {})} for c in plan.parameters}
            row.update(measure(result.data, context["metrics"], values))
            if context["signals"]:
                series = {"time": result.data["time"].copy(),
                          **{s: result.data[s].copy() for s in context["signals"]}}
    except Exception as error:      # a configuration or FMU error: the row says so
        row["status"], row["error"] = "failed", _one_line(f"{type(error).__name__}: {error}")
    STATS["runs"] += 1
    row["wall_time"] = time.perf_counter() - start
    return {"row": row, "series": series}


def run_batch(context: dict[str, Any], runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`run_task` for each of ``runs`` (one Dask task for several short runs)."""
    return [run_task(context, run) for run in runs]
