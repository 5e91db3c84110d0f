"""A third engine: run a packed ``.ssp`` unchanged in ecos (NTNU's co-simulation engine, via ecospy 0.7.2),
recorded so that it compares signal by signal with our master.

ecos loads the ``.ssp`` itself (FMUs, connections, the SSV parameter sets); we only call
``EcosSimulation(step_size=h, ssp_path=...)``, ``init(parameter_set=cosim.ssp.PARAMETER_SET)`` and
``step()``, and read every output of every component after ``init`` (t_0) and after each step as
``component.variable`` columns (the names and types of :mod:`cosim.master`'s results). Parameters are
read back after ``init`` (``result.parameters``).

ecos's order of FMI calls (its source, ``src/ecos/simulation.cpp`` and
``src/ecos/algorithm/fixed_step_algorithm.cpp``, release 0.7.x):

* **init**: every instance enters Initialization Mode and gets the named parameter set; then, as many
  times as there are instances, every instance's inputs are set and outputs read and every connection
  is passed; then every instance leaves Initialization Mode, outputs are read, connections passed,
  inputs set and outputs read once more. So the parameters are set *in* Initialization Mode and the
  outputs read there must follow them (fmus/abs_cosim_fmi.py rebuilds its core for that).
* **step**: every instance (in parallel) has its inputs set, steps from t_k and is read; then every
  connection is passed, and every instance's inputs are set and outputs read again. A feedthrough block
  read after its own step returns what it computed from y_k; the connections then carry the plant's
  y_k+1 and the controller's u_k: the plant applies u_k over [t_k+1, t_k+2) - our **Jacobi**.
* **time**: t_k+1 = t_k + h accumulated in doubles (our master: t_0 + k h). The ``time`` column here
  is t_0 + k h; the FMUs see ecos's accumulated time (``docs/HOSTS.md`` has what that changes).
* ecos 0.7.2 applies a parameter set only when ``init`` is given its name (a plain ``init()`` applies
  none: the FMUs then run on their start values, e.g. without the scenario's measurement noise).

ecos runs in a child process (:func:`simulate`), as libcosim does in :mod:`cosim.engines.libcosim`: the
pythonfmu FMUs share the interpreter of the process that loads them, and an FMU failing inside ecos
must not take the caller with it.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenario
from ..ssp import PARAMETER_SET, read_system


@dataclass
class EcosResult:
    """One ecos run: ``data`` (structured array, ``time`` + ``component.variable``), ``parameters``
    (component -> {name: value} read back after ``init``), ``error`` (None if it ran), ``stopped_by``."""

    data: np.ndarray
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    error: str | None = None
    stopped_by: str = "stop time"
    wall_time: float = 0.0


#: The soname of oneTBB that ecospy's libecosc.so is linked against.
TBB = "libtbb.so.12"


def preload_tbb() -> None:
    """Make ``libtbb.so.12`` loadable for ecospy: the system's (Debian's libtbb12) if there is one,
    else the copy of the ``tbb`` wheel (the test extra), which pip puts in ``<venv>/lib``, a folder the
    dynamic linker does not search; loading it globally first lets libecosc.so find it by soname."""
    import ctypes

    try:
        ctypes.CDLL(TBB, mode=ctypes.RTLD_GLOBAL)
        return
    except OSError:
        pass
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        candidate = Path(prefix) / "lib" / TBB
        if candidate.exists():
            ctypes.CDLL(str(candidate), mode=ctypes.RTLD_GLOBAL)
            return


def available() -> str | None:
    """None if ecospy can run here, else why not (the module or its ``libtbb`` is missing)."""
    try:
        preload_tbb()
        import ecospy  # noqa: F401  (loads libecosc.so, which needs libtbb.so.12)
    except (ImportError, OSError) as error:
        return (f"ecospy cannot be loaded: {error} (the test extra installs ecospy and the tbb wheel "
                "that provides libtbb.so.12)")
    return None


def simulate(ssp_path: str | Path, stop_time: float | None = None,
             parameter_set: str | None = PARAMETER_SET,
             stop_when: tuple[str, str] | None = scenario.STOP_WHEN, timeout: float = 600.0) -> EcosResult:
    """Run the ``.ssp`` (or unpacked SSP folder) in ecos in a child process, to ``stop_time`` (default:
    the SSD's) or until ``stop_when`` becomes true; ``parameter_set`` None calls a plain ``init()``."""
    path = Path(ssp_path).resolve()
    with read_system(path) as system:
        stop = system.stop_time if stop_time is None else stop_time
        step = system.step
        outputs = {}
        from fmpy import read_model_description
        for comp, fmu in system.components.items():
            md = read_model_description(str(fmu))
            outputs[comp] = [(v.name, v.type) for v in md.modelVariables if v.causality == "output"]
            outputs[comp + "/parameters"] = [(v.name, v.type) for v in md.modelVariables
                                             if v.causality == "parameter"]
    with tempfile.TemporaryDirectory(prefix="abs-cosim-ecos-") as tmp:
        job = Path(tmp) / "job.json"
        out = Path(tmp) / "out.npz"
        job.write_text(json.dumps({"ssp": str(path), "stop": stop, "step": step, "parameter_set": parameter_set,
                                   "stop_when": list(stop_when) if stop_when else None,
                                   "outputs": outputs, "out": str(out)}))
        proc = subprocess.run([sys.executable, "-m", "cosim.engines.ecos", str(job)], capture_output=True,
                              text=True, timeout=timeout, env=os.environ.copy())
        if not out.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            return EcosResult(np.zeros(0), error=f"ecos child exited with {proc.returncode}: " + " | ".join(tail),
                              stopped_by="error")
        with np.load(out, allow_pickle=False) as npz:
            data = npz["data"]
            meta = json.loads(str(npz["meta"]))
    return EcosResult(data, meta["parameters"], meta["error"], meta["stopped_by"], meta["wall_time"])


def stepping_time(ssp_path: str | Path, steps: int, parameter_set: str | None = PARAMETER_SET,
                  timeout: float = 600.0) -> float:
    """Seconds ecos takes for ``steps`` steps of the ``.ssp`` in one ``step(steps)`` call after ``init``,
    nothing read in between (ecos's own floor, for benchmarks: :func:`simulate` reads every output
    through ecospy after every step, which costs more than the step)."""
    with read_system(ssp_path) as system:      # only its step (an archive's unpacked copy is removed)
        step = system.step
    with tempfile.TemporaryDirectory(prefix="abs-cosim-ecos-") as tmp:
        job = Path(tmp) / "job.json"
        out = Path(tmp) / "time.json"
        job.write_text(json.dumps({"mode": "time", "ssp": str(Path(ssp_path).resolve()), "steps": int(steps),
                                   "step": step, "parameter_set": parameter_set,
                                   "out": str(out)}))
        proc = subprocess.run([sys.executable, "-m", "cosim.engines.ecos", str(job)], capture_output=True,
                              text=True, timeout=timeout, env=os.environ.copy())
        if not out.exists():
            raise RuntimeError(f"ecos child exited with {proc.returncode}: {(proc.stderr or proc.stdout)[-500:]}")
        return json.loads(out.read_text())["seconds"]


def _time_child(job: dict) -> None:
    preload_tbb()
    from ecospy import EcosSimulation
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    sim = EcosSimulation(step_size=job["step"], ssp_path=job["ssp"])
    if not sim.init(parameter_set=job["parameter_set"]):
        raise SystemExit(f"init failed: {EcosLib.get_last_error()}")
    t0 = _time.perf_counter()
    sim.step(job["steps"])
    seconds = _time.perf_counter() - t0
    Path(job["out"]).write_text(json.dumps({"seconds": seconds}))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _child(job_path: str) -> None:
    job = json.loads(Path(job_path).read_text())
    if job.get("mode") == "time":
        _time_child(job)
    preload_tbb()
    from ecospy import EcosSimulation
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    outputs = {c: v for c, v in job["outputs"].items() if not c.endswith("/parameters")}
    params = {c[: -len("/parameters")]: v for c, v in job["outputs"].items() if c.endswith("/parameters")}
    columns = [(f"{c}.{n}", t) for c, vs in outputs.items() for n, t in vs if t in ("Real", "Integer", "Boolean")]
    sim = EcosSimulation(step_size=job["step"], ssp_path=job["ssp"])
    getters = {"Real": sim.get_real, "Integer": sim.get_integer, "Boolean": sim.get_bool, "String": sim.get_string}
    idents = [(name.replace(".", "::", 1), getters[t]) for name, t in columns]
    rows: list[list[Any]] = []
    error: str | None = None
    stopped_by: str | None = "stop time"
    stop_col = f"{job['stop_when'][0]}.{job['stop_when'][1]}" if job["stop_when"] else None
    stop_index = next((i for i, (n, _) in enumerate(columns) if n == stop_col), None)
    n_steps = int(round(job["stop"] / job["step"]))
    read_back: dict[str, dict[str, Any]] = {}
    wall = _time.perf_counter()
    try:
        if not sim.init(parameter_set=job["parameter_set"]):
            raise RuntimeError(f"init failed: {EcosLib.get_last_error()}")
        for comp, vs in params.items():
            read_back[comp] = {n: getters[t](f"{comp}::{n}") for n, t in vs}
        k = 0
        while True:
            row = [k * job["step"]] + [get(i) for i, get in idents]
            rows.append(row)
            if stop_index is not None and row[stop_index + 1]:
                stopped_by = stop_col
                break
            if k >= n_steps:
                break
            sim.step()
            k += 1
    except Exception as exc:    # keep the rows up to the failure
        error, stopped_by = str(exc), "error"
    wall = _time.perf_counter() - wall
    dtype = [("time", np.float64)] + [(n, {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_}[t])
                                      for n, t in columns]
    data = np.array([tuple(r) for r in rows], dtype=dtype)
    meta = {"parameters": read_back, "error": error, "stopped_by": stopped_by, "wall_time": wall}
    np.savez(job["out"], data=data, meta=np.array(json.dumps(meta)))
    # the result is written: leave without the exit-time destructors that can abort a process that
    # loaded pythonfmu FMUs (cosim.slave.exit_process)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    _child(sys.argv[1])
