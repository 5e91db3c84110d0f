"""A second, independent engine: run an SSP system in libcosim (Open Simulation Platform, via libcosimpy
0.0.6 = libcosim 0.11.2) and compare it signal by signal with our Jacobi master.

libcosim loads the ``.ssp`` (or the unpacked folder / its ``.ssd``) itself: it unpacks the FMUs, applies
the SSV parameter sets and makes the connections; we only step it and record. Recorded: every output of
every component as ``component.variable`` columns next to ``time``, with the names and types of
:mod:`cosim.master`'s results, so that the two compare column by column.

API: :func:`simulate` (one libcosim run), :func:`compare_engines` and :func:`format_comparison` (both
engines on one system), :func:`parameter_problems` (SSV values libcosim did not apply),
:func:`simulate_libcosim_order` (our FMUs through fmpy in libcosim's order of FMI calls: the
explanation of every difference).

How values are observed:

* Real and Integer outputs: a time-series observer; it samples after initialization (step 0, t_0) and
  after every step, in full double precision.
* Boolean outputs: the time-series observer refuses Booleans, and the last-value observer cannot be read
  before the first step (libcosim's C API initializes inside the first ``cosim_execution_step``), so
  t_0 comes from libcosim's file observer, restricted to the Boolean outputs (its file is complete when
  the execution is destroyed). After every step the Booleans are read from a last-value observer (the
  run stops on ``plant.stopped`` with it); the two must agree.
* Parameters: read back from the FMUs after the run through the last-value observer (libcosim reads all
  variables of every slave): ``result.parameters``; :func:`parameter_problems` compares them with the SSVs.
  Measured: every SSV value arrives exactly, Strings (``mode``, ``friction_model``) and Integers included,
  e.g. ``plant.v0 = 19.444444444444443`` (the modelDescription's start is 19.44444444444445),
  ``plant.noise_power = 1e-8`` (start 0), ``reference.mode = velocity`` (start constant).

What libcosim does differently from our master (its source: ``fixed_step_algorithm.cpp``,
``slave_simulator.cpp``, ``time.hpp``). :func:`simulate_libcosim_order` repeats these calls on our FMUs
through fmpy and reproduces libcosim bit for bit (max |difference| 0.0, same rows, all eight systems run
to standstill), so libcosim computes nothing else than our FMUs do and these are the only causes:

1. Initialization. libcosim sets the SSV values, enters initialization mode in every slave, runs N = 3
   (the number of slaves) rounds of "give each slave the values transferred after the last round, read
   its outputs", then gives the inputs again, exits initialization in every slave and reads. Our master
   exits the plant first and gives each component with feedthrough its sources' t_0 outputs. Both give
   the same t_0 values provided an FMU's outputs in initialization mode follow its parameters and inputs.
   Until commit 14e6cda they did not (the core was built from the parameters only when leaving
   initialization): the controller then left initialization with the plant's default outputs
   (noise_power 0) and, in the velocity systems, the reference's default-mode slip_ref 0.2; measured
   differences up to 4.9 N.m in the torque (smc-velocity, abs_active flipping at 1.27 s). Since 14e6cda
   (core built on entering initialization) the controller's and reference's t_0 outputs agree exactly.
2. The plant's t_0 row. libcosim sets plant.brake_torque during initialization to the controller's t_0
   torque u_0, and the plant builds its t_0 outputs with that input, so its t_0 brake_torque_applied
   (= u_0) and normal_force differ from our master's, which leaves the input at its start value 0 (the
   convention of cosim.master and cosim.engines.core_loop: the t_0 outputs are those of TB = 0). Only those two
   t_0 cells; the state is the same. Fixed in fmus/: ``RigSlave.make_core`` ignores the input (TB = 0 at t_0).
3. The clock. libcosim counts integer nanoseconds and gives each FMU t_k = k h_ns / 1e9 and the step
   t_(k+1) - t_k, computed in doubles, which differs from h = 1e-3 in the last bits. The plant integrates
   with that step; the loop amplifies the 1e-16 relative difference to at most 4.6e-9 (GPID), 1.7e-9
   (PID) and 4.1e-13 (SMC/GSMC) over full runs. Fixed in fmus/: the plant takes a step that is a whole
   number of nanoseconds up to double rounding (1e-3 ns) as that number: exactly h for cosim.master
   (which passes h), for libcosim and for fmpy.simulate_fmu (which also passes (n+1) h - n h), so the
   plant's trajectory no longer depends on how a host adds up time.

With fixes 2 and 3, libcosim and our master agree exactly (0.0) in every signal of all eight systems
run to standstill (tests/test_libcosim.py).

Stepping itself is the same Jacobi: in a step every slave (in parallel, on libcosim's thread pool) is
given the values transferred after the previous step, steps and is read; then every connection is
transferred. A feedthrough component (controller, reference) is read right after its own step and so
returns what it computed from the inputs it stepped with - what our master reads at the next point.

Time: the ``time`` column is t_0 + k h as in our master; the observer's integer-nanosecond stamps are
checked to be k h_ns.

Crashes: libcosim 0.11.2 calls std::terminate (the process aborts with SIGABRT) when an FMU fails during
initialization - measured with plant.v0 = -5 (pythonfmu reports the ValueError as fmi2Fatal from
fmi2ExitInitializationMode; libcosim's exception escapes its thread pool). :func:`simulate` therefore runs
libcosim in a child process by default (``isolate``) and turns an abort into ``error`` with libcosim's
message. A failed step (fmi2Discard, e.g. a step the controller refuses) is reported normally, with the
rows up to the failure. After any failure the execution is deliberately not destroyed (an instance that
reported fmi2Fatal must not be freed: pythonfmu releases its objects twice, see fmus/abs_cosim_fmi.py);
the Boolean values at t_0 are then unknown and reported as False, which ``error`` says. pythonfmu FMUs
run in the process's interpreter from libcosim's worker threads (ctypes releases the GIL while libcosim
steps); no crash was seen in normal runs.
"""
from __future__ import annotations

import csv
import ctypes
import math
import re
import shutil
import tempfile
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .. import scenario
from ..master import Result

#: Agreement required between libcosim and our Jacobi master: max |difference| per signal over every
#: time point. From the arithmetic: both engines run the same FMU code on the same doubles in the same
#: order (each FMU computes on one thread at a time), so the numbers must be identical; measured 0.0 on
#: all eight systems run to standstill once differences 2 and 3 of the module docstring are fixed.
#: Not TOOLCHAIN's 1e-12: that would let the clock difference (3) pass unnoticed on short runs (measured
#: 5e-14 to 3.4e-13 at 0.3 s on six of the eight systems, growing to 4.6e-9 by standstill).
TOLERANCE = 0.0

_LEAKED: list[Any] = []     # executions kept alive after a failure (never free after fmi2Fatal)
_TYPES = {0: "Real", 1: "Integer", 2: "String", 3: "Boolean"}
_DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_}
_CAUSALITY = {0: "input", 1: "parameter", 2: "output", 3: "calculatedParameter", 4: "local", 5: "independent"}


class LibcosimError(RuntimeError):
    """libcosim could not load or run the system."""


@dataclass
class LibcosimResult(Result):
    """:class:`cosim.master.Result` of a libcosim run, plus the parameters libcosim actually applied."""

    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)   # read back from the FMUs
    step_ns: int = 0


@dataclass(frozen=True)
class _Var:
    component: str
    slave: int
    name: str
    ref: int
    type: str
    causality: str


def _lib():
    from libcosimpy._internal import libcosimc

    return libcosimc()


def _c(name: str, restype, argtypes):
    fn = getattr(_lib(), name)
    fn.restype, fn.argtypes = restype, argtypes
    return fn


def _last_error() -> str:
    from libcosimpy._internal import get_last_error_message

    try:
        return get_last_error_message()
    except Exception:      # pragma: no cover - message not decodable
        return "libcosim error (no message)"


def _samples(observer, slave: int, ref: int, count: int, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every time-series sample of one variable from step 0: (values, step numbers, times in ns).

    Called directly: libcosimpy's wrapper trims by counting zero step numbers, which drops a sample
    when the series starts at step 0."""
    ctype, name = (ctypes.c_double, "cosim_observer_slave_get_real_samples") if kind == "Real" else \
        (ctypes.c_int, "cosim_observer_slave_get_integer_samples")
    values = (ctype * count)()
    steps = (ctypes.c_int64 * count)()
    times = (ctypes.c_int64 * count)()
    fn = _c(name, ctypes.c_int64, [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p])
    n = fn(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, ref, 0, count, values, steps, times)
    if n < 0:
        raise LibcosimError(f"cannot read the samples of slave {slave} variable {ref}: {_last_error()}")
    return (np.frombuffer(values, dtype=np.float64 if kind == "Real" else np.intc)[:n].copy(),
            np.frombuffer(steps, dtype=np.int64)[:n].copy(), np.frombuffer(times, dtype=np.int64)[:n].copy())


def _file_observer(log_dir: Path, config: Path):
    """libcosim's file observer restricted by ``config`` (libcosimpy 0.0.6 has no wrapper for it)."""
    from libcosimpy.CosimObserver import CosimObserver

    create = _c("cosim_file_observer_create_from_cfg", ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_char_p])
    ptr = create(str(log_dir).encode(), str(config).encode())
    if not ptr:
        raise LibcosimError(f"cannot create libcosim's file observer: {_last_error()}")
    return CosimObserver(CosimObserver._CosimObserver__create_key, ctypes.cast(ptr, ctypes.POINTER(CosimObserver)))


def _read_booleans(log_dir: Path, component: str, names: list[str]) -> dict[int, dict[str, bool]]:
    """step number -> {variable: value} from the file observer's CSV of ``component``."""
    # "<component>.csv", or with libcosim's time stamp "<component>_YYYYMMDD_HHMMSS_ffffff.csv" (0.11.2
    # ignores timeStampedFileNames="false")
    stamped = re.compile(re.escape(component) + r"(_\d{8}_\d{6}_\d+)?\.csv")
    found = sorted(p for p in log_dir.glob("*.csv") if stamped.fullmatch(p.name))
    if not found:
        return {}
    path = found[-1]
    out: dict[int, dict[str, bool]] = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return {}
        # columns: "Time", "StepCount", then "<name> [<ref> <type> <causality>]"
        cols = {h.split(" [", 1)[0]: i for i, h in enumerate(header)}
        for row in reader:
            if len(row) < len(header):
                continue         # a partly written last line
            out[int(row[cols["StepCount"]])] = {n: row[cols[n]].strip() in ("1", "true") for n in names}
    return out


def _variables(execution) -> tuple[dict[str, int], list[_Var]]:
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    variables = []
    for comp, index in slaves.items():
        for v in execution.slave_variables(index):
            variables.append(_Var(comp, index, v.name.decode(), v.reference, _TYPES.get(v.type, "?"),
                                  _CAUSALITY.get(v.causality, "?")))
    return slaves, variables


def _component_order(system, slaves: dict[str, int]) -> list[str]:
    """Components in our master's order: those without feedthrough first, then the others, each group
    in the order of the SSD (so the columns come out in the order of :func:`cosim.run.simulate`'s)."""
    from fmpy import read_model_description

    through = {}
    for name, fmu in system.components.items():
        outputs = read_model_description(str(fmu)).outputs
        through[name] = any(u.dependencies is None or u.dependencies for u in outputs)
    order = [n for n in system.components if not through[n]] + [n for n in system.components if through[n]]
    return order if set(order) == set(slaves) else sorted(slaves, key=slaves.get)


def _log_config(path: Path, booleans: list[_Var]) -> None:
    """A libcosim file-observer configuration that logs only ``booleans``."""
    from xml.sax.saxutils import quoteattr

    lines = ['<?xml version="1.0" encoding="utf-8"?>', '<simulators timeStampedFileNames="false">']
    for comp in sorted({v.component for v in booleans}):
        lines.append(f'  <simulator name={quoteattr(comp)} decimationFactor="1">')
        lines += [f'    <variable name={quoteattr(v.name)}/>' for v in booleans if v.component == comp]
        lines.append("  </simulator>")
    path.write_text("\n".join(lines + ["</simulators>", ""]))


def _stage(path: Path, system, into: Path) -> Path:
    """An unpacked system whose SSD references FMUs that are not next to it (the folders of ``ssp/``):
    a copy in ``into`` with the FMUs ``read_system`` found (build/fmus), so that libcosim runs the
    same FMUs as our master."""
    from xml.etree import ElementTree as ET

    from ..ssp import NS

    folder = path if path.is_dir() else path.parent
    ssd = path if path.suffix == ".ssd" else folder / "SystemStructure.ssd"
    target = into / "system"
    shutil.copytree(folder, target, ignore=shutil.ignore_patterns("*.fmu", "*.ssp"))
    if ssd.name != "SystemStructure.ssd":
        shutil.copyfile(ssd, target / "SystemStructure.ssd")
    for c in ET.parse(ssd).getroot().iter(f"{{{NS['ssd']}}}Component"):
        dest = target / c.get("source")
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(system.components[c.get("name")], dest)
    return target


def simulate(ssp_path: str | Path, stop_time: float | None = None,
             stop_when: tuple[str, str] | None = scenario.STOP_WHEN, step: float | None = None,
             isolate: bool = True) -> LibcosimResult:
    """Run the SSP system ``ssp_path`` (``.ssp``, unpacked folder or ``.ssd``) in libcosim.

    Parameters
    ----------
    ssp_path : the system. libcosim loads the FMUs the SSD references relative to itself: a packed
        ``build/ssp/<name>.ssp`` holds them; for a folder or ``.ssd`` whose FMUs are elsewhere (the
        folders of ``ssp/``) the system is staged with the FMUs :func:`cosim.ssp.read_system` finds
    stop_time : [s] last communication point; default the SSD's DefaultExperiment stopTime
    stop_when : (component, Boolean output) ending the run once true (default: the car at rest);
        ignored if the system has no such output
    step : [s] communication step, a whole number of nanoseconds; default the SSD's OSP
        FixedStepAlgorithm baseStepSize
    isolate : run libcosim in a child Python process (default). libcosim 0.11.2 calls
        std::terminate when an FMU fails during initialization (e.g. a parameter out of range: the
        exception escapes its thread pool), which would abort this process; isolated, that becomes
        ``error`` (with libcosim's message) and an empty ``data``. It also keeps libcosim's and the
        FMUs' libraries out of this process. Costs about 0.5 s per run.

    Returns a :class:`LibcosimResult`: ``data`` with ``time`` (t_0 + k h) and a ``component.variable``
    column for every output, one row per communication point from t_0 to the stop (or to the last
    completed step before a failure); ``stopped_by`` ("stop time", "plant.stopped" or "error");
    ``parameters`` as read back from the FMUs; ``error`` (libcosim's message) if it failed. Raises
    :class:`LibcosimError` if the system cannot be loaded.
    """
    path = Path(ssp_path)
    if not path.exists():
        raise LibcosimError(f"system not found: {path}")
    if isolate:
        return _Isolated(path, stop_time, stop_when, step).result()
    return _run(path, stop_time, stop_when, step)


def _run(path: Path, stop_time, stop_when, step) -> LibcosimResult:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from ..ssp import read_system

    system = read_system(path)          # the SSD's step and times; the SSP schema check
    tmp = tempfile.TemporaryDirectory(prefix="abs-cosim-libcosim-")
    log_dir = Path(tmp.name)
    try:
        run_path = _stage(path, system, log_dir) if path.is_dir() or path.suffix == ".ssd" else path
        h = float(step or system.step)
        t0 = system.start_time
        stop = float(stop_time if stop_time is not None else system.stop_time)
        h_ns = int(round(h * 1e9))
        if h_ns <= 0 or abs(h * 1e9 - h_ns) > 1e-6:
            raise LibcosimError(f"step {h!r} s is not a whole number of nanoseconds")
        if t0 != 0.0:
            raise LibcosimError(f"start time {t0!r}: libcosimpy runs SSP systems from t = 0 only")
        n_steps = int(round((stop - t0) / h))
        if n_steps < 1:
            raise LibcosimError(f"stop time {stop!r} s must be at least one step ({h} s) after the start")
        log_output_level(CosimLogLevel.ERROR)
        clock = _time.perf_counter()
        try:
            execution = CosimExecution.from_ssp_file(str(run_path), step_size=h_ns)
        except AssertionError:
            raise LibcosimError(f"libcosim cannot load {path}: {_last_error()}") from None
        slaves, variables = _variables(execution)
        order = _component_order(system, slaves)
    finally:
        system.cleanup()
    outputs = [v for c in order for kind in ("Real", "Integer", "Boolean")
               for v in variables if v.component == c and v.causality == "output" and v.type == kind]
    booleans = [v for v in outputs if v.type == "Boolean"]
    stop_key = f"{stop_when[0]}.{stop_when[1]}" if stop_when else None
    if stop_key not in {f"{v.component}.{v.name}" for v in booleans}:
        stop_key = None

    series = CosimObserver.create_time_series()
    last = CosimObserver.create_last_value()
    files = None
    if booleans:
        _log_config(log_dir / "LogConfig.xml", booleans)
        files = _file_observer(log_dir / "csv", log_dir / "LogConfig.xml")
    for observer in (series, last, files):
        if observer is not None and not execution.add_observer(observer):
            raise LibcosimError(f"cannot add an observer to libcosim's execution: {_last_error()}")
    observer = None      # only ``files`` may keep the file observer alive (see below)
    for v in outputs:
        if v.type != "Boolean":
            kind = CosimVariableType.REAL if v.type == "Real" else CosimVariableType.INTEGER
            if not series.start_time_series(v.slave, v.ref, kind):
                raise LibcosimError(f"cannot observe {v.component}.{v.name}: {_last_error()}")
    bool_groups = [(slaves[c], [v for v in booleans if v.component == c]) for c in dict.fromkeys(v.component for v in booleans)]

    bool_rows: list[dict[str, bool]] = []      # read after step k (k = 1, 2, ...)
    error = None
    stopped_by = "stop time"
    k = 0
    init_time = wall = 0.0
    started = clock
    try:
        while k < n_steps:
            ok = execution.step(1)
            if k == 0:       # the C API initializes inside the first step
                init_time = _time.perf_counter() - clock
                started = _time.perf_counter()
            if not ok:
                error = f"libcosim failed in the step from t = {t0 + k * h:.6g} s: {_last_error().strip()}"
                break
            k += 1
            row = {}
            for index, group in bool_groups:
                got = last.last_boolean_values(index, [v.ref for v in group])
                row.update((f"{v.component}.{v.name}", bool(x)) for v, x in zip(group, got))
            bool_rows.append(row)
            if stop_key and row[stop_key]:
                stopped_by = stop_key
                break
        wall = _time.perf_counter() - started
        columns, rows = _collect(series, outputs, k + 1, h_ns, allow_empty=error is not None)
        parameters = _read_parameters(last, slaves, variables) if k else {}
    except BaseException:
        _LEAKED.append((execution, series, last, files, tmp))
        raise
    file_values: dict[int, dict[str, bool]] = {}
    if error is not None:
        # never free the FMU instances after a failure: one may have reported fmi2Fatal (pythonfmu
        # releases its objects twice then); libcosim does not say which status it saw
        _LEAKED.append((execution, series, last, files, tmp))
        if booleans and rows:
            error += "; the Boolean outputs at t_0 are unknown after a failure and reported as False"
    else:
        del execution, files      # the file observer writes its CSV when the execution is destroyed
        for comp in {v.component for v in booleans}:
            names = [v.name for v in booleans if v.component == comp]
            for step_no, values in _read_booleans(log_dir / "csv", comp, names).items():
                file_values.setdefault(step_no, {}).update((f"{comp}.{n}", x) for n, x in values.items())
        tmp.cleanup()
    for v in booleans:
        name = f"{v.component}.{v.name}"
        later = [r[name] for r in bool_rows][: max(rows - 1, 0)]
        if error is None:
            if name not in file_values.get(0, {}):
                raise LibcosimError(f"{name}: libcosim's file observer recorded no value at t_0")
            for step_no in range(1, rows):
                if step_no in file_values and file_values[step_no][name] != later[step_no - 1]:
                    raise LibcosimError(f"{name}: libcosim's file and last-value observers disagree at step {step_no}")
        columns[name] = np.array(([file_values.get(0, {}).get(name, False)] if rows else []) + later, dtype=np.bool_)
    dtype = [("time", np.float64)] + [(f"{v.component}.{v.name}", _DTYPES[v.type]) for v in outputs]
    data = np.zeros(rows, dtype=dtype)
    data["time"] = t0 + np.arange(rows) * h
    for v in outputs:
        data[f"{v.component}.{v.name}"] = columns[f"{v.component}.{v.name}"]
    if stop_key and error is None and rows:      # already true at t_0: one row, as our master
        hits = np.flatnonzero(data[stop_key])
        if len(hits) and hits[0] < rows - 1:
            data, stopped_by = data[: hits[0] + 1], stop_key
    failed = None
    if error:
        match = re.search(r"Simulation error: ([^:\s]+):", error)
        failed = match.group(1) if match and match.group(1) in slaves else None
    return LibcosimResult(data, error, failed, "error" if error else stopped_by, wall, init_time, {},
                          parameters, h_ns)


class _Isolated:
    """:func:`_run` in a child process (``python -m cosim.engines.libcosim``), started at once; :meth:`result`
    waits for it. The result comes back as files in a temporary folder."""

    def __init__(self, path: Path, stop_time, stop_when, step):
        import json
        import os
        import subprocess
        import sys

        root = Path(__file__).resolve().parent.parent
        self._tmp = tempfile.TemporaryDirectory(prefix="abs-cosim-libcosim-run-")
        self.out = Path(self._tmp.name)
        request = {"path": str(path.resolve()), "stop_time": stop_time,
                   "stop_when": list(stop_when) if stop_when else None, "step": step}
        # TMPDIR: whatever the child and libcosim leave behind (after a failure or an abort) is in ``out``
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", TMPDIR=str(self.out),
                   PYTHONPATH=os.pathsep.join([str(root)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
        self._stderr = open(self.out / "stderr.txt", "w+")
        self.proc = subprocess.Popen([sys.executable, "-m", "cosim.engines.libcosim", json.dumps(request), str(self.out)],
                                     stdout=subprocess.DEVNULL, stderr=self._stderr, env=env, cwd=os.getcwd())

    def result(self) -> LibcosimResult:
        import json
        import signal

        try:
            returncode = self.proc.wait()
            self._stderr.seek(0)
            log = [line for line in self._stderr.read().splitlines() if line.strip()]
            self._stderr.close()
            meta_file, data_file = self.out / "result.json", self.out / "data.npy"
            if not meta_file.exists():
                if returncode < 0:
                    try:
                        how = f"signal {signal.Signals(-returncode).name}"
                    except ValueError:
                        how = f"signal {-returncode}"
                else:
                    how = f"exit code {returncode}"
                reason = log[-1] if log else "no message"
                for i, line in enumerate(log):      # C++'s "terminate called ... what(): <message lines>"
                    if "what():" in line:
                        rest = [x.strip() for x in log[i + 1:] if not x.startswith("[") and "Aborted" not in x]
                        reason = " ".join([line.split("what():", 1)[1].strip()] + rest)
                        break
                return LibcosimResult(np.zeros(0, dtype=[("time", np.float64)]),
                                      f"libcosim aborted its process ({how}): {reason}", None, "error",
                                      logs={"libcosim": log})
            meta = json.loads(meta_file.read_text())
            if "exception" in meta:
                raise LibcosimError(meta["exception"])
            data = np.load(data_file, allow_pickle=False)
            return LibcosimResult(data, meta["error"], meta["failed"], meta["stopped_by"], meta["wall_time"],
                                  meta["init_time"], {"libcosim": log}, meta["parameters"], meta["step_ns"])
        finally:
            if self.proc.poll() is None:       # interrupted while waiting: end our child
                self.proc.kill()
                self.proc.wait()
            self._stderr.close()
            self._tmp.cleanup()


def _child(argv: list[str]) -> None:
    """Entry of the child process of :class:`_Isolated`: run, write the result, leave at once."""
    import json
    import os

    request, out = json.loads(argv[0]), Path(argv[1])
    try:
        result = _run(Path(request["path"]), request["stop_time"],
                      tuple(request["stop_when"]) if request["stop_when"] else None, request["step"])
        np.save(out / "data.npy", result.data, allow_pickle=False)
        meta = {"error": result.error, "failed": result.failed, "stopped_by": result.stopped_by,
                "wall_time": result.wall_time,
                "init_time": result.init_time, "parameters": result.parameters, "step_ns": result.step_ns}
    except Exception as error:  # noqa: BLE001 - reported to the parent
        meta = {"exception": str(error) if isinstance(error, LibcosimError) else f"{type(error).__name__}: {error}"}
    (out / "result.json.partial").write_text(json.dumps(meta))
    os.replace(out / "result.json.partial", out / "result.json")
    # skip the interpreter's shutdown: executions kept after a failure must not be freed, and a process
    # that loaded numpy-using pythonfmu FMUs can abort at exit (TOOLCHAIN.md)
    os._exit(0)


def _collect(series, outputs: list[_Var], count: int, h_ns: int, allow_empty: bool) -> tuple[dict[str, np.ndarray], int]:
    """The Real and Integer samples of steps 0 .. count - 1 (fewer after a failure: those recorded)."""
    columns: dict[str, np.ndarray] = {}
    stamps = None
    rows = count
    for v in outputs:
        if v.type == "Boolean":
            continue
        try:
            values, steps, times = _samples(series, v.slave, v.ref, count + 1, v.type)
        except LibcosimError:
            if allow_empty:      # failed before initialization completed: nothing recorded
                values, steps, times = (np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64))
            else:
                raise
        if allow_empty:
            rows = min(rows, len(values))
        elif len(values) != count or not np.array_equal(steps, np.arange(count)):
            raise LibcosimError(f"{v.component}.{v.name}: libcosim recorded steps {steps[:3]}... "
                                f"({len(values)} samples), expected steps 0 .. {count - 1}")
        if stamps is not None and not np.array_equal(stamps[:rows], times[:rows]):
            raise LibcosimError(f"{v.component}.{v.name}: time stamps differ between variables")
        stamps = times if stamps is None else stamps
        columns[f"{v.component}.{v.name}"] = values
    for name in columns:
        columns[name] = columns[name][:rows]
    if stamps is not None and not np.array_equal(stamps[:rows], np.arange(rows, dtype=np.int64) * h_ns):
        raise LibcosimError("libcosim's time stamps are not k x step")
    return columns, rows


def _read_parameters(last, slaves: dict[str, int], variables: list[_Var]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for comp, index in slaves.items():
        params = [v for v in variables if v.component == comp and v.causality == "parameter"]
        values: dict[str, Any] = {}
        for kind, getter in (("Real", last.last_real_values), ("Integer", last.last_integer_values),
                             ("Boolean", last.last_boolean_values), ("String", last.last_string_values)):
            chosen = [v for v in params if v.type == kind]
            if not chosen:
                continue
            got = getter(index, [v.ref for v in chosen])
            for v, x in zip(chosen, got):
                values[v.name] = x.decode() if isinstance(x, bytes) else (bool(x) if kind == "Boolean" else x)
        out[comp] = values
    return out


def parameter_problems(result: LibcosimResult, expected: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Where the parameters libcosim applied (read back from the FMUs) differ from ``expected``
    (component -> {variable: value}, e.g. ``read_system(path).parameters``, the SSV values)."""
    problems = []
    for comp, values in expected.items():
        got = result.parameters.get(comp)
        if got is None:
            problems.append(f"{comp}: no parameters read back from libcosim")
            continue
        for name, value in values.items():
            if name not in got:
                problems.append(f"{comp}.{name}: not a parameter libcosim reports")
            elif isinstance(value, float) or isinstance(got[name], float):
                if not (float(got[name]) == float(value)):
                    problems.append(f"{comp}.{name} = {got[name]!r} in libcosim, {value!r} in the SSV")
            elif got[name] != value:
                problems.append(f"{comp}.{name} = {got[name]!r} in libcosim, {value!r} in the SSV")
    return problems


# -- libcosim's order of FMI calls, on our FMUs through fmpy ---------------------------------------
def simulate_libcosim_order(system, stop_time: float | None = None,
                            stop_when: tuple[str, str] | None = scenario.STOP_WHEN,
                            clock: str = "libcosim") -> Result:
    """Our FMUs, driven through fmpy (:class:`cosim.slave.FmuSlave`) in exactly libcosim 0.11.2's order of
    FMI calls (``fixed_step_algorithm::initialize``/``do_step``, ``slave_simulator``): the evidence that
    libcosim computes nothing else than our FMUs do, and that any difference to our master comes from
    this order (the initialization; the stepping is the same Jacobi).

    Every slave: parameters, setup, enter initialization, read outputs. Then N rounds (N = number of
    slaves): every slave is given the inputs transferred after the previous round (none in the first)
    and read, then every connection is transferred. Then every slave is given its inputs, leaves
    initialization and is read (the t_0 row); transfer. Each step: every slave is given its inputs,
    steps, is read; transfer. ``system`` is a :class:`cosim.ssp.SystemDescription`.

    ``clock``: "libcosim" gives each FMU the times libcosim gives (t_k = k h_ns / 1e9 and the step
    t_(k+1) - t_k, in doubles, which differs from h in the last bits); "master" gives t_0 + k h and h,
    as our master does.
    """
    if clock not in ("libcosim", "master"):
        raise ValueError(f"clock {clock!r}: choose 'libcosim' or 'master'")
    from ..master import _DTYPES as types
    from ..slave import FmuSlave

    h = system.step
    h_ns, t0_ns = int(round(h * 1e9)), int(round(system.start_time * 1e9))
    stop = float(stop_time if stop_time is not None else system.stop_time)
    n_steps = int(round((stop - system.start_time) / h))
    slaves: dict[str, FmuSlave] = {}
    rows: list[list[Any]] = []
    error = failed = None
    stopped_by = "stop time"
    try:
        for name, fmu in system.components.items():
            slaves[name] = FmuSlave(fmu, name)
        order = [n for n, s in slaves.items() if not s.feedthrough] + [n for n, s in slaves.items() if s.feedthrough]
        columns = [("time", "Real")]
        gets, sets = {}, {}
        for name in order:
            s = slaves[name]
            gets[name] = []
            for kind in ("Real", "Integer", "Boolean"):
                outs = [v for v in s.names("output") if s.variable(v).type == kind]
                if outs:
                    gets[name].append((s.getter(kind, outs), len(columns)))
                    columns += [(f"{name}.{v}", kind) for v in outs]
        where = {c: i for i, (c, _) in enumerate(columns)}
        for name in order:
            s = slaves[name]
            sets[name] = []
            for kind in ("Real", "Integer", "Boolean"):
                conns = [c for c in system.connections if c.target == name and s.variable(c.input).type == kind]
                if conns:
                    sets[name].append((s.setter(kind, [c.input for c in conns]),
                                       [where[f"{c.source}.{c.output}"] for c in conns]))
        if stop_when and f"{stop_when[0]}.{stop_when[1]}" not in where:
            stop_when = None
        stop_index = where[f"{stop_when[0]}.{stop_when[1]}"] if stop_when else None
        row: list[Any] = [0.0] * len(columns)
        pending: list[Any] | None = None     # the values transferred last (None: nothing transferred yet)

        def read(name):
            for get, first in gets[name]:
                values = get()
                row[first:first + len(values)] = values

        def give(name):
            if pending is not None:
                for set_, index in sets[name]:
                    set_([pending[i] for i in index])

        for name in order:
            s = slaves[name]
            s.set_values(system.parameters.get(name, {}))
            s.setup(system.start_time, stop)
            s.enter_initialization()
            read(name)
        for _ in range(len(slaves)):
            for name in order:
                give(name)
                read(name)
            pending = list(row)
        for name in order:
            give(name)
            slaves[name].exit_initialization()
            read(name)
        pending = list(row)
        steppers = {n: slaves[n].stepper() for n in order}
        k = 0
        while True:
            row[0] = system.start_time + k * h
            rows.append(list(row))
            if stop_index is not None and row[stop_index]:
                stopped_by = f"{stop_when[0]}.{stop_when[1]}"
                break
            if k >= n_steps:
                break
            # libcosim's clock counts integer nanoseconds; an FMU is given t_k = k h_ns / 1e9 and the step
            # t_(k+1) - t_k, both as doubles (libcosim's time.hpp: to_double_time_point, to_double_duration)
            if clock == "libcosim":
                t = (t0_ns + k * h_ns) / 1e9
                dt = (t0_ns + (k + 1) * h_ns) / 1e9 - t
            else:
                t, dt = system.start_time + k * h, h
            for name in order:
                give(name)
                steppers[name](t, dt)
                read(name)
            pending = list(row)
            k += 1
    except Exception as exc:
        failed, error = getattr(exc, "instance", None), str(exc)
    finally:
        for s in slaves.values():
            s.close()
    data = np.array([tuple(r) for r in rows], dtype=[(n, types[kind]) for n, kind in columns])
    return Result(data, error, failed, stopped_by if error is None else "error")


def _differences(a: np.ndarray, b: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per signal of ``b`` also in ``a``: max |a - b| over the common rows, first row and time where
    they differ, difference at t_0."""
    n = min(len(a), len(b))
    out: dict[str, dict[str, Any]] = {}
    for name in [c for c in b.dtype.names if c in a.dtype.names]:
        x = a[name][:n].astype(np.float64)
        y = b[name][:n].astype(np.float64)
        with np.errstate(invalid="ignore"):
            d = np.abs(x - y)
        d = np.where(np.isnan(x) & np.isnan(y), 0.0, d)
        d = np.where(np.isnan(d), math.inf, d)
        nz = np.flatnonzero(d > 0)
        out[name] = {"max_abs": float(d.max()) if n else 0.0,
                     "first_index": int(nz[0]) if len(nz) else None,
                     "first_time": float(b["time"][nz[0]]) if len(nz) else None,
                     "max_abs_t0": float(d[0]) if n else 0.0}
    return out


# -- comparison ---------------------------------------------------------------------------------
def compare_engines(ssp_path: str | Path, stop_time: float | None = None,
                    tolerance: float = TOLERANCE, explain: bool = True) -> dict[str, Any]:
    """Run ``ssp_path`` in libcosim and in our Jacobi master and compare every recorded signal.

    Rows are aligned on the step number k (both engines stamp t_k = t_0 + k h; libcosim's integer
    nanoseconds are checked to be k h). With ``explain``, the system is also run by
    :func:`simulate_libcosim_order` (our FMUs in libcosim's order of FMI calls), which must reproduce
    libcosim exactly; where libcosim and our master differ, that says the difference is the order of
    the calls (initialization) or libcosim's clock, not the arithmetic. libcosim runs in a child process
    (:func:`simulate`'s ``isolate``) while this process runs the other two.

    Returns a report (a dict; :func:`format_comparison` prints it): ``system``, ``rows`` (compared),
    ``rows_libcosim``, ``rows_master``, ``stopped_by`` {engine: reason}, ``signals`` {name: {"max_abs",
    "first_index", "first_time" (first row/time where they differ, None if never), "max_abs_t0"}},
    ``max_abs`` and ``worst`` (over all signals), ``initial_differences`` (signals differing at t_0),
    ``parameter_problems`` (SSV values libcosim did not apply), ``missing`` (columns of one engine only),
    ``errors`` {engine: message}, ``wall_time`` {engine: s}, ``tolerance``, ``ok`` (same rows, same stop,
    no missing column, parameters applied, no error, every signal within ``tolerance``) and, with
    ``explain``, ``order_max_abs`` (max |libcosim - libcosim order emulated on fmpy| over all signals)
    and ``explained`` (that is 0 and the emulation stopped at the same row).
    """
    from ..run import simulate as simulate_master
    from ..ssp import read_system

    path = Path(ssp_path)
    system = read_system(path)
    try:
        expected = system.parameters
        stop = stop_time if stop_time is not None else system.stop_time
        child = _Isolated(path, stop, scenario.STOP_WHEN, None)      # libcosim runs meanwhile
        try:
            ours = simulate_master(system, "jacobi", stop_time=stop)
            emulated = simulate_libcosim_order(system, stop_time=stop) if explain else None
        finally:
            lc = child.result()
    finally:
        system.cleanup()
    a, b = lc.data, ours.data
    missing = sorted(set(a.dtype.names) ^ set(b.dtype.names))
    signals = _differences(a, b)
    worst = max(signals, key=lambda s: signals[s]["max_abs"]) if signals else None
    errors = {e: r.error for e, r in (("libcosim", lc), ("master", ours), ("libcosim order", emulated))
              if r is not None and r.error}
    param = parameter_problems(lc, expected)
    max_abs = signals[worst]["max_abs"] if worst else 0.0
    report = {
        "system": system.name, "path": str(path), "rows": min(len(a), len(b)),
        "rows_libcosim": len(a), "rows_master": len(b),
        "stopped_by": {"libcosim": lc.stopped_by, "master": ours.stopped_by},
        "signals": signals, "max_abs": max_abs, "worst": worst,
        "initial_differences": sorted(s for s, v in signals.items() if v["max_abs_t0"] > 0),
        "parameter_problems": param, "tolerance": tolerance, "missing": missing, "errors": errors,
        "wall_time": {"libcosim": lc.wall_time + lc.init_time, "master": ours.wall_time + ours.init_time},
        "parameters_libcosim": lc.parameters,
    }
    report["ok"] = bool(len(a) == len(b) and lc.stopped_by == ours.stopped_by and not missing and not param
                        and not errors and max_abs <= tolerance)
    if emulated is not None:
        order = _differences(a, emulated.data)
        report["order_max_abs"] = max((v["max_abs"] for v in order.values()), default=0.0)
        report["order_signals"] = order
        report["explained"] = bool(len(emulated.data) == len(a) and report["order_max_abs"] == 0.0
                                   and set(emulated.data.dtype.names) == set(a.dtype.names))
    return report


def format_comparison(report: Mapping[str, Any], all_signals: bool = False) -> str:
    """A readable summary of :func:`compare_engines`'s report: verdict, rows, stop, the worst signals."""
    lines = [f"{report['system']}: libcosim vs our Jacobi master: "
             f"{'AGREE' if report['ok'] else 'DIFFER'} (tolerance {report['tolerance']:g}; "
             f"max |difference| {report['max_abs']:.3g}{' in ' + report['worst'] if report['worst'] else ''})",
             f"  rows: {report['rows_libcosim']} libcosim, {report['rows_master']} master; stopped by "
             f"{report['stopped_by']['libcosim']} / {report['stopped_by']['master']}; "
             f"wall {report['wall_time']['libcosim']:.2f} s / {report['wall_time']['master']:.2f} s"]
    for engine, message in report["errors"].items():
        lines.append(f"  {engine} failed: {message}")
    for p in report["parameter_problems"]:
        lines.append(f"  parameter not applied by libcosim: {p}")
    if report["missing"]:
        lines.append(f"  signals recorded by one engine only: {', '.join(report['missing'])}")
    if report["initial_differences"]:
        lines.append(f"  differ at t_0: {', '.join(report['initial_differences'])}")
    if "explained" in report:
        lines.append(f"  our FMUs in libcosim's order of FMI calls (fmpy) vs libcosim: max |difference| "
                     f"{report['order_max_abs']:.3g}" + (": libcosim computes exactly what our FMUs do; any "
                     "difference above comes from the order of the calls (initialization, clock)" if report["explained"]
                     else ": NOT explained by the order of the calls"))
    ranked = sorted(report["signals"].items(), key=lambda kv: -kv[1]["max_abs"])
    shown = ranked if all_signals else [kv for kv in ranked if kv[1]["max_abs"] > 0][:8]
    for name, s in shown:
        where = f" (first at t = {s['first_time']:.4g} s)" if s["first_time"] is not None else ""
        lines.append(f"  {name:36s} {s['max_abs']:.3g}{where}")
    if not all_signals and not shown:
        lines.append(f"  all {len(ranked)} signals identical at every point")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    _child(sys.argv[1:])
