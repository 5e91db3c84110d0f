"""A second, independent engine: run an SSP system in libcosim (Open Simulation Platform, via libcosimpy
0.0.6 = libcosim 0.11.2), recorded so that it compares signal by signal with our Jacobi master.

libcosim loads the ``.ssp`` (or the unpacked folder / its ``.ssd``) itself: it unpacks the FMUs, applies
the SSV parameter sets and makes the connections; we only step it and record. Recorded: every output of
every component as ``component.variable`` columns next to ``time``, with the names and types of
:mod:`cosim.master`'s results, so that the two compare column by column.

API: :func:`simulate` (one libcosim run). Both engines on one system: :mod:`cosim.checks.engines`
(``compare_engines``, ``format_comparison``, ``parameter_problems``); our FMUs through fmpy in
libcosim's order of FMI calls: :mod:`cosim.engines.libcosim_order`.

How values are observed:

* Real and Integer outputs: a time-series observer; it samples after initialization (step 0, t_0) and
  after every step, in full double precision.
* Boolean outputs: the time-series observer refuses Booleans, and the last-value observer cannot be read
  before the first step (libcosim's C API initializes inside the first ``cosim_execution_step``), so
  t_0 comes from libcosim's file observer, restricted to the Boolean outputs (its file is complete when
  the execution is destroyed). After every step the Booleans are read from a last-value observer (the
  run stops on ``plant.stopped`` with it); the two must agree.
* Parameters: read back from the FMUs after the run through the last-value observer (libcosim reads all
  variables of every slave): ``result.parameters``; ``cosim.checks.engines.parameter_problems`` compares
  them with the SSVs.
  Measured: every SSV value arrives exactly, Strings (``mode``, ``friction_model``) and Integers included,
  e.g. ``plant.v0 = 19.444444444444443`` (the modelDescription's start is 19.44444444444445),
  ``plant.noise_power = 1e-8`` (start 0), ``reference.mode = velocity`` (start constant).

What libcosim does differently from our master, and why the two now agree exactly: the docstring of
:mod:`cosim.engines.libcosim_order`, which repeats libcosim's order of FMI calls on our FMUs.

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
import re
import shutil
import tempfile
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenario
from ..master import Result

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
    return (np.frombuffer(memoryview(values), dtype=np.float64 if kind == "Real" else np.intc)[:n].copy(),
            np.frombuffer(memoryview(steps), dtype=np.int64)[:n].copy(),
            np.frombuffer(memoryview(times), dtype=np.int64)[:n].copy())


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
    """Components in our master's order (:func:`cosim.master.dependency_order` of their feedthrough),
    so the columns come out in the order of :func:`cosim.run.simulate`'s."""
    from fmpy import read_model_description

    from ..master import dependency_order
    from ..wiring import feedthrough

    through = {name: feedthrough(read_model_description(str(fmu))) for name, fmu in system.components.items()}
    order = dependency_order(through, system.connections)
    return order if set(order) == set(slaves) else sorted(slaves, key=lambda name: slaves[name])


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
        dest = target / c.get("source", "")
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
        return Isolated(path, stop_time, stop_when, step).result()
    return _run(path, stop_time, stop_when, step)


@dataclass
class _Loaded:
    """A system loaded into libcosim: the execution, its slaves and variables, the time grid."""

    execution: Any
    slaves: dict[str, int]
    variables: list[_Var]
    order: list[str]
    h: float
    h_ns: int
    t0: float
    n_steps: int


def _load(path: Path, stop_time, step, log_dir: Path) -> _Loaded:
    """The execution of ``path`` with a step of whole nanoseconds, from t = 0 to ``stop_time``."""
    from libcosimpy.CosimExecution import CosimExecution

    from ..ssp import read_system

    with read_system(path) as system:          # the SSD's step and times; the SSP schema check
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
        try:
            execution = CosimExecution.from_ssp_file(str(run_path), step_size=h_ns)
        except AssertionError:
            raise LibcosimError(f"libcosim cannot load {path}: {_last_error()}") from None
        slaves, variables = _variables(execution)
        return _Loaded(execution, slaves, variables, _component_order(system, slaves), h, h_ns, t0, n_steps)


def _observers(execution, outputs: list[_Var], booleans: list[_Var], log_dir: Path):
    """(time series, last value, file observer or None) added to ``execution``; the time series of
    every Real and Integer output started."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    series = CosimObserver.create_time_series()
    last = CosimObserver.create_last_value()
    files = None
    if booleans:
        _log_config(log_dir / "LogConfig.xml", booleans)
        files = _file_observer(log_dir / "csv", log_dir / "LogConfig.xml")
    for observer in (series, last, files):
        if observer is not None and not execution.add_observer(observer):
            raise LibcosimError(f"cannot add an observer to libcosim's execution: {_last_error()}")
    for v in outputs:
        if v.type != "Boolean":
            kind = CosimVariableType.REAL if v.type == "Real" else CosimVariableType.INTEGER
            if not series.start_time_series(v.slave, v.ref, kind):
                raise LibcosimError(f"cannot observe {v.component}.{v.name}: {_last_error()}")
    return series, last, files


@dataclass
class _Stepped:
    """What stepping produced: steps completed, the Booleans read after each, how it ended, times."""

    k: int = 0
    bool_rows: list[dict[str, bool]] = field(default_factory=list)     # read after step k = 1, 2, ...
    error: str | None = None
    stopped_by: str = "stop time"
    init_time: float = 0.0
    wall: float = 0.0


def _step(loaded: _Loaded, last, booleans: list[_Var], stop_key: str | None) -> _Stepped:
    """Step to the stop time, to ``stop_key`` true or to a failed step, reading the Booleans after each."""
    groups = [(loaded.slaves[c], [v for v in booleans if v.component == c])
              for c in dict.fromkeys(v.component for v in booleans)]
    out = _Stepped()
    clock = started = _time.perf_counter()
    while out.k < loaded.n_steps:
        ok = loaded.execution.step(1)
        if out.k == 0:       # the C API initializes inside the first step
            out.init_time = _time.perf_counter() - clock
            started = _time.perf_counter()
        if not ok:
            out.error = (f"libcosim failed in the step from t = {loaded.t0 + out.k * loaded.h:.6g} s: "
                         f"{_last_error().strip()}")
            break
        out.k += 1
        row: dict[str, Any] = {}
        for index, group in groups:
            got = last.last_boolean_values(index, [v.ref for v in group])
            row.update((f"{v.component}.{v.name}", bool(x)) for v, x in zip(group, got))
        out.bool_rows.append(row)
        if stop_key and row[stop_key]:
            out.stopped_by = stop_key
            break
    out.wall = _time.perf_counter() - started
    return out


def _boolean_columns(booleans: list[_Var], stepped: _Stepped, file_values: dict[int, dict[str, bool]],
                     rows: int) -> dict[str, np.ndarray]:
    """Each Boolean output: t_0 from the file observer, then the last-value readings (which must agree
    with the file where it has them)."""
    columns = {}
    for v in booleans:
        name = f"{v.component}.{v.name}"
        later = [r[name] for r in stepped.bool_rows][: max(rows - 1, 0)]
        if stepped.error is None:
            if name not in file_values.get(0, {}):
                raise LibcosimError(f"{name}: libcosim's file observer recorded no value at t_0")
            for step_no in range(1, rows):
                if step_no in file_values and file_values[step_no][name] != later[step_no - 1]:
                    raise LibcosimError(f"{name}: libcosim's file and last-value observers disagree at step {step_no}")
        columns[name] = np.array(([file_values.get(0, {}).get(name, False)] if rows else []) + later, dtype=np.bool_)
    return columns


def _file_booleans(log_dir: Path, booleans: list[_Var]) -> dict[int, dict[str, bool]]:
    """step number -> {component.variable: value} of every Boolean output from the file observer."""
    file_values: dict[int, dict[str, bool]] = {}
    for comp in {v.component for v in booleans}:
        names = [v.name for v in booleans if v.component == comp]
        for step_no, values in _read_booleans(log_dir / "csv", comp, names).items():
            file_values.setdefault(step_no, {}).update((f"{comp}.{n}", x) for n, x in values.items())
    return file_values


def _run(path: Path, stop_time, stop_when, step) -> LibcosimResult:
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    tmp = tempfile.TemporaryDirectory(prefix="abs-cosim-libcosim-")
    log_dir = Path(tmp.name)
    log_output_level(CosimLogLevel.ERROR)
    loaded = _load(path, stop_time, step, log_dir)
    outputs = [v for c in loaded.order for kind in ("Real", "Integer", "Boolean")
               for v in loaded.variables if v.component == c and v.causality == "output" and v.type == kind]
    booleans = [v for v in outputs if v.type == "Boolean"]
    stop_key = f"{stop_when[0]}.{stop_when[1]}" if stop_when else None
    if stop_key not in {f"{v.component}.{v.name}" for v in booleans}:
        stop_key = None
    series, last, files = _observers(loaded.execution, outputs, booleans, log_dir)
    try:
        stepped = _step(loaded, last, booleans, stop_key)
        columns, rows = _collect(series, outputs, stepped.k + 1, loaded.h_ns, allow_empty=stepped.error is not None)
        parameters = _read_parameters(last, loaded.slaves, loaded.variables) if stepped.k else {}
    except BaseException:
        _LEAKED.append((loaded, series, last, files, tmp))
        raise
    file_values: dict[int, dict[str, bool]] = {}
    error = stepped.error
    if error is not None:
        # never free the FMU instances after a failure: one may have reported fmi2Fatal (pythonfmu
        # releases its objects twice then); libcosim does not say which status it saw
        _LEAKED.append((loaded, series, last, files, tmp))
        if booleans and rows:
            error += "; the Boolean outputs at t_0 are unknown after a failure and reported as False"
    else:
        loaded.execution = None
        del files      # the file observer writes its CSV when the execution is destroyed
        file_values = _file_booleans(log_dir, booleans)
        tmp.cleanup()
    columns.update(_boolean_columns(booleans, stepped, file_values, rows))
    data, stopped_by = _table(columns, outputs, rows, loaded, stop_key if error is None else None, stepped.stopped_by)
    failed = None
    if error:
        match = re.search(r"Simulation error: ([^:\s]+):", error)
        failed = match.group(1) if match and match.group(1) in loaded.slaves else None
    return LibcosimResult(data, error, failed, "error" if error else stopped_by, stepped.wall, stepped.init_time,
                          {}, parameters, loaded.h_ns)


def _table(columns: dict[str, np.ndarray], outputs: list[_Var], rows: int, loaded: _Loaded,
           stop_key: str | None, stopped_by: str) -> tuple[np.ndarray, str]:
    """The result table (``time`` = t_0 + k h, then every output), cut at the first row where
    ``stop_key`` is true (already true at t_0: one row, as our master)."""
    dtype = [("time", np.float64)] + [(f"{v.component}.{v.name}", _DTYPES[v.type]) for v in outputs]
    data = np.zeros(rows, dtype=dtype)
    data["time"] = loaded.t0 + np.arange(rows) * loaded.h
    for v in outputs:
        data[f"{v.component}.{v.name}"] = columns[f"{v.component}.{v.name}"]
    if stop_key and rows:
        hits = np.flatnonzero(data[stop_key])
        if len(hits) and hits[0] < rows - 1:
            data, stopped_by = data[: hits[0] + 1], stop_key
    return data, stopped_by


class Isolated:
    """:func:`_run` in a child process (``python -m cosim.engines.libcosim``), started at once; :meth:`result`
    waits for it. The result comes back as files in a temporary folder."""

    def __init__(self, path: Path, stop_time, stop_when, step):
        import json
        import os
        import subprocess
        import sys

        root = Path(__file__).resolve().parent.parent
        from ..files import ascii_temp_root

        # an ASCII path: libcosim unpacks the FMUs under the child's TMPDIR, and pythonfmu cannot load
        # an FMU from a non-ASCII folder (cosim.files.ascii_temp_root)
        self._tmp = tempfile.TemporaryDirectory(prefix="abs-cosim-libcosim-run-", dir=ascii_temp_root())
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
    """Entry of the child process of :class:`Isolated`: run, write the result, leave at once."""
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
    # that loaded numpy-using pythonfmu 0.7.0 FMUs can abort at exit: its library-unload destructor
    # touches interpreter state the C++ runtime has already freed ("corrupted double-linked list", SIGABRT)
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


if __name__ == "__main__":
    import sys

    _child(sys.argv[1:])
