"""Reference results in the FMI cross-check layout, and the check of the built FMUs against them.

    python -m cosim.checks.crosscheck write tests/data/crosscheck      # (re)generate every reference
    python -m cosim.checks.crosscheck check tests/data/crosscheck      # simulate the built FMUs and compare

Layout (https://github.com/modelica/fmi-cross-check, FMI-CROSS-CHECK-RULES.md, section 9.1.4)::

    <folder>/README.md                          the cases, how they were made, the tolerances
    <folder>/fmus/<case>/<Model>_ref.csv        outputs of one FMU driven alone
    <folder>/fmus/<case>/<Model>_in.csv         its inputs
    <folder>/fmus/<case>/<Model>_ref.opt        StartTime, StopTime, StepSize, RelTol
    <folder>/fmus/<case>/ReadMe.md              what the case is and how to reproduce it
    <folder>/fmus/<case>/crosscheck.json        the same, machine-readable (start values, signals)
    <folder>/systems/<system>/<system>_ref.csv  the closed loop of an SSP system (no _in.csv)
    <folder>/systems/<system>/...               _ref.opt, ReadMe.md, crosscheck.json as above

``<Model>`` is the FMU's model identifier (a folder per case, so one FMU can have several cases).
CSV as the rules' appendix B: a quoted header, time first, unquoted numbers, Booleans as 0/1. Every
value is written as the shortest decimal that reads back to the same double (Python ``repr``), so a
reference holds the exact result; every row (1 ms) is kept and only the important signals are stored
(at most 10 per file, as the rules recommend), every CSV stays below the rules' 1 MB.

**FMU cases** (each FMU on its own): run with ``fmpy.simulate_fmu`` (``output_interval`` = StepSize;
fmpy ignores ``step_size`` for co-simulation), inputs from ``_in.csv`` set at every communication
point t_k before the step from t_k (the inputs are sampled at the grid; the FMUs hold them over the
step), outputs recorded after each step, at t_k+1, before the next inputs are set. For the
feedthrough FMUs (controllers, reference) the row at t_k+1 therefore holds the output computed from
the inputs of t_k: the value the FMU holds until its inputs change.

* ``AbsRig``: the plant at its defaults with a brake-torque profile that rolls, locks, releases (a
  negative command, clamped to 0) and locks again (a command above the limit, clamped to 9.03 N.m)
  until standstill; ``AbsRig-options``: the same profile with every optional model on (LuGre
  friction on a wet road, brake lag, encoders, seeded noise).
* ``SlipReference``: velocity mode on a speed ramp 32 -> 0 m/s (covers both clamps of the table).
* the four controllers: the inputs the controller received in the closed loop of its
  ``<controller>-velocity`` system (Jacobi, the paper's scenario with its seeded noise), at their
  defaults (the scenario's values). Its outputs then equal that run's controller columns exactly.

**System cases**: the eight SSP systems through :mod:`cosim.master`, Jacobi, the scenario parameters
of their SSVs (70 km/h, noise power 1e-8 with seed 0), 1 ms, until the plant reports ``stopped``.

**Comparison** (:func:`compare`): the same time grid (same number of rows, times equal to 1e-9 of a
step); Booleans equal at every row; every Real signal within RelTol (of ``_ref.opt``) times the
signal's range in the reference (max - min; its magnitude if constant; 1 if zero) at every row; and
fmpy's own cross-check validation must find no outlier: ``fmpy.util.validate_signal``, the band
test of ``fmpy.util.validate_result`` (the reference's min/max over 20 band samples, widened by 10 %
of its range), with one band sample per row (validate_result's 1000 would flag the identical
result: a one-row torque spike of the PID falls between two of 1000 samples over ~2300 rows). It is
a coarse plausibility test (a 10 % band); the RelTol test is the one that catches regressions. It
needs scipy (fmpy imports it for the band); without scipy only the RelTol test runs.

**Tolerances**: the RelTol of each case is :data:`REL_TOL`, the smallest power of ten at least 20
times the largest deviation that round-off can cause in that case (at least 1e-9), measured by
running the Python cores the FMUs wrap with every result of math.tanh, exp, expm1 and sqrt moved by
one ulp at random (a stand-in for another platform's libm). ``tests/test_crosscheck.py`` repeats that measurement
(each case must stay within a tenth of its RelTol) and shows that a relative change of 1e-4 in the
rig inertia J1, or another noise seed, exceeds the RelTol of every system.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .. import registry
from .. import scenario as _scenario
from ..master import write_csv
from ..paths import FMU_DIR, SSP_SOURCES

STEP = 1e-3

#: Real signals of the systems' references (component.variable, as the master names its columns).
SYSTEM_SIGNALS = ("plant.omega1", "plant.omega2", "plant.slip", "plant.slip_measured", "plant.distance",
                  "plant.stopped", "reference.slip_ref", "controller.brake_torque", "controller.abs_active")
#: The controller's own diagnostic, stored as the tenth signal.
SYSTEM_EXTRA = {"pid": (), "gpid": ("controller.slip_predicted",), "smc": ("controller.sliding_variable",),
                "gsmc": ("controller.sliding_variable",)}
#: Controller inputs -> the closed-loop column that drives them (cosim.scenario.CONNECTIONS).
CONTROLLER_INPUTS = {c.input: f"{c.source}.{c.output}" for c in _scenario.CONNECTIONS if c.target == "controller"}
CONTROLLER_OUTPUTS = ("brake_torque", "abs_active", "slip_predicted", "sliding_variable")
PLANT_OUTPUTS = ("omega1", "omega2", "slip", "slip_measured", "friction_coefficient", "normal_force",
                 "friction_force", "brake_torque_applied", "distance", "stopped")

#: Comparison tolerance per case, relative to each signal's range: max(1e-9, the smallest power of
#: ten at least 20 x the largest round-off deviation measured; module docstring). Below 1e-9 the
#: one-ulp model (4 functions; not pow, not another evaluation order) is not worth trusting, and
#: 1e-9 of a range is still far below any physical effect. Measured worst cases (largest over the
#: stored signals, 6 runs with random 1-ulp errors in tanh/exp/expm1/sqrt): AbsRig 1.9e-13 (both
#: cases), the controllers driven alone <= 5.3e-14, SlipReference 7.5e-8 (the golden-section
#: search of the lambda*(V) table ends within ~1e-8, so its last digits follow the round-off),
#: constant-reference systems <= 6.0e-10, velocity-reference systems: SMC and GSMC 1.5e-7, PID
#: 1.1e-6, GPID 4.4e-5 (the table's last digits amplified by the loop gain: Kp = 500, and the
#: gray extrapolation 10 steps ahead).
REL_TOL: dict[str, float] = {
    "AbsRig": 1e-9, "AbsRig-options": 1e-9, "SlipReference": 1e-5,
    "PidController": 1e-9, "GrayPidController": 1e-9, "SmcController": 1e-9, "GraySmcController": 1e-9,
    "pid-constant": 1e-7, "gpid-constant": 1e-7, "smc-constant": 1e-7, "gsmc-constant": 1e-7,
    "pid-velocity": 1e-4, "gpid-velocity": 1e-3, "smc-velocity": 1e-5, "gsmc-velocity": 1e-5,
}


# -- the cases --------------------------------------------------------------------------------------
def brake_profile(t: float) -> float:
    """AbsRig input [N.m]: ramp 0 -> 2.5 over 1 s (rolling), 9.03 (locks), -1 from 1.4 s (clamped to
    0: the wheel spins up again), 12 from 1.7 s (clamped to 9.03) until standstill."""
    if t < 1.0:
        return 2.5 * t
    if t < 1.4:
        return 9.03
    if t < 1.7:
        return -1.0
    return 12.0


def speed_ramp(t: float) -> float:
    """SlipReference input [m/s]: 32 -> 0 over 3.2 s (above and below the 6-30 m/s table)."""
    return max(32.0 - 10.0 * t, 0.0)


@dataclass(frozen=True)
class Case:
    """One reference: an FMU driven alone (kind "fmu") or an SSP system (kind "system")."""

    name: str                     # folder name
    kind: str                     # "fmu" | "system"
    model: str                    # FMU model identifier, or the system name (the file prefix)
    outputs: tuple[str, ...]      # stored signals (without time)
    description: str
    start_values: dict[str, Any] = field(default_factory=dict)
    stop_time: float | None = None          # fixed stop time (FMU cases with a defined input)
    input_function: Callable[[float], float] | None = None
    input_name: str | None = None
    source_system: str | None = None        # controllers: the system whose run gives the inputs

    @property
    def folder(self) -> str:
        return f"{'fmus' if self.kind == 'fmu' else 'systems'}/{self.name}"

    @property
    def rel_tol(self) -> float:
        return REL_TOL[self.name]


def cases() -> list[Case]:
    """Every case, in the order they are written (systems first: they record the controllers' inputs)."""
    out = []
    for name, (controller, reference) in registry.SYSTEMS.items():
        out.append(Case(name, "system", name, SYSTEM_SIGNALS + SYSTEM_EXTRA[controller],
                        f"{controller.upper()} controller, {reference} reference slip: the closed loop of "
                        f"the SSP system {name} (the paper's scenario), Jacobi, 1 ms, to standstill"))
    out.append(Case("AbsRig", "fmu", "AbsRig", PLANT_OUTPUTS,
                    "the plant at its defaults, driven by a brake-torque profile (roll, lock, release, lock "
                    "to standstill)", stop_time=3.2, input_function=brake_profile, input_name="brake_torque"))
    out.append(Case("AbsRig-options", "fmu", "AbsRig", PLANT_OUTPUTS,
                    "the plant with every optional model on (LuGre friction on a wet road, brake lag, "
                    "encoders, seeded noise), the same brake-torque profile",
                    start_values={"friction_model": "lugre", "road": "wet", "brake_lag": True, "encoder": True,
                                  "noise_power": 1e-8, "seed": 7},
                    stop_time=3.2, input_function=brake_profile, input_name="brake_torque"))
    out.append(Case("SlipReference", "fmu", "SlipReference", ("slip_ref", "mu_peak"),
                    "the velocity-dependent reference slip on a speed ramp 32 -> 0 m/s",
                    start_values={"mode": "velocity"}, stop_time=3.2, input_function=speed_ramp,
                    input_name="vehicle_speed"))
    for controller, model in ((c.name, c.fmu) for c in registry.CONTROLLERS.values()):
        out.append(Case(model, "fmu", model, CONTROLLER_OUTPUTS,
                        f"the {controller.upper()} controller at its defaults, driven with the inputs it "
                        f"received in the closed loop of {controller}-velocity (Jacobi, seeded noise)",
                        source_system=f"{controller}-velocity"))
    return out


# -- running ----------------------------------------------------------------------------------------
class CrossCheckError(Exception):
    """A usage problem: a missing reference, FMU or system (exit code 2)."""


def _system(name: str, fmu_dir: Path, ssp_dir: Path | None):
    from ..ssp import read_system

    path = Path(ssp_dir) / f"{name}.ssp" if ssp_dir else SSP_SOURCES / name
    if not path.exists():
        raise CrossCheckError(f"system {name}: {path} not found")
    return read_system(path, fmu_dir=fmu_dir)


def run_system(name: str, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None,
               stop_time: float | None = None) -> np.ndarray:
    """The closed loop of system ``name``: Jacobi, its SSV parameters, until the plant is stopped.
    The system is read from ``ssp_dir/<name>.ssp`` or, by default, from ``ssp/<name>`` of the
    repository with the FMUs of ``fmu_dir``."""
    from ..run import simulate

    system = _system(name, fmu_dir, ssp_dir)
    try:
        result = simulate(system, "jacobi", stop_time=stop_time)
    finally:
        system.cleanup()
    if result.error:
        raise RuntimeError(f"system {name}: the simulation failed ({result.failed}): {result.error}")
    return result.data


def run_fmu(path: Path, inputs: np.ndarray, outputs: Sequence[str], start_values: dict[str, Any],
            stop_time: float, step: float = STEP, start_time: float = 0.0) -> np.ndarray:
    """One FMU alone through ``fmpy.simulate_fmu`` (module docstring)."""
    import fmpy

    if not Path(path).exists():
        raise CrossCheckError(f"FMU {path} not found: build the FMUs first (abs-cosim build)")
    return fmpy.simulate_fmu(str(path), start_time=start_time, stop_time=stop_time, output_interval=step,
                             start_values=dict(start_values), input=inputs, output=list(outputs),
                             validate=True)


def _structured(columns: dict[str, np.ndarray]) -> np.ndarray:
    names = list(columns)
    out = np.zeros(len(columns[names[0]]), dtype=[(n, columns[n].dtype) for n in names])
    for n in names:
        out[n] = columns[n]
    return out


def _select(data: np.ndarray, names: Sequence[str]) -> np.ndarray:
    return _structured({n: np.asarray(data[n]) for n in ("time", *names)})


def _sampled_input(function: Callable[[float], float], name: str, stop_time: float, step: float) -> np.ndarray:
    n = int(round(stop_time / step))
    t = np.arange(n + 1) * step           # t_k = k h, as the masters compute it
    return _structured({"time": t, name: np.array([function(x) for x in t])})


def produce(case: Case, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None,
            inputs: np.ndarray | None = None, stop_time: float | None = None,
            closed_loops: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """(results, inputs) of ``case``: the stored signals, and the FMU's inputs (None for systems).

    ``inputs`` and ``stop_time`` (for checking) come from the stored reference; otherwise they are
    made here (for writing): from the case's input function, or, for a controller, from the closed
    loop of its source system (``closed_loops`` caches system runs by name).
    """
    if case.kind == "system":
        data = run_system(case.model, fmu_dir, ssp_dir, stop_time=stop_time)
        return _select(data, case.outputs), None
    if inputs is None:
        if case.input_function is not None:
            inputs = _sampled_input(case.input_function, case.input_name, case.stop_time, STEP)
        else:
            loops = closed_loops if closed_loops is not None else {}
            if case.source_system not in loops:
                loops[case.source_system] = run_system(case.source_system, fmu_dir, ssp_dir)
            loop = loops[case.source_system]
            inputs = _structured({"time": loop["time"],
                                  **{k: np.asarray(loop[v], dtype=np.float64) for k, v in CONTROLLER_INPUTS.items()}})
    stop = stop_time if stop_time is not None else float(inputs["time"][-1])
    result = run_fmu(Path(fmu_dir) / f"{case.model}.fmu", inputs, case.outputs, case.start_values, stop)
    return _select(result, case.outputs), inputs


# -- files ------------------------------------------------------------------------------------------
def read_csv(path: Path) -> np.ndarray:
    """A cross-check CSV as a structured array of float64 (fmpy's reader)."""
    from fmpy.util import read_csv as fmpy_read_csv

    if not Path(path).exists():
        raise CrossCheckError(f"reference file {path} not found")
    return fmpy_read_csv(str(path))


def write_opt(path: Path, start: float, stop: float, step: float, rel_tol: float) -> None:
    Path(path).write_text(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {rel_tol!r}\n"
                          f"OutputIntervalLength, {step!r}\n")


def read_opt(path: Path) -> dict[str, float]:
    from fmpy.util import read_ref_opt_file

    if not Path(path).exists():
        raise CrossCheckError(f"options file {path} not found")
    return read_ref_opt_file(str(path))


def _versions(fmu_dir: Path, models: Sequence[str]) -> dict[str, Any]:
    import fmpy
    from fmpy import read_model_description

    out: dict[str, Any] = {"fmpy": fmpy.__version__, "numpy": np.__version__,
                           "python": platform.python_version(), "platform": f"{platform.system()} {platform.machine()}"}
    fmus = {}
    for model in models:
        md = read_model_description(str(Path(fmu_dir) / f"{model}.fmu"))
        fmus[model] = {"guid": md.guid, "version": md.version, "generationTool": md.generationTool}
    out["fmus"] = fmus
    return out


def _case_json(case: Case, rows: int, stop: float, versions: dict[str, Any], models: Sequence[str]) -> dict:
    info: dict[str, Any] = {"case": case.name, "kind": case.kind, "model": case.model,
                            "description": case.description, "signals": list(case.outputs),
                            "rows": rows, "step": STEP, "stop_time": stop, "rel_tol": case.rel_tol}
    if case.kind == "fmu":
        info.update(driver="fmpy.simulate_fmu(output_interval=StepSize, input=_in.csv, start_values)",
                    start_values=case.start_values)
        if case.source_system:
            info["inputs_from"] = f"system {case.source_system} (Jacobi), columns " + ", ".join(
                f"{v} -> {k}" for k, v in CONTROLLER_INPUTS.items())
    else:
        info.update(driver="cosim.master (Jacobi), the SSVs of the system, stop when plant.stopped",
                    algorithm="jacobi", stop_when=".".join(_scenario.STOP_WHEN))
    info["produced_with"] = {**{k: v for k, v in versions.items() if k != "fmus"},
                             "fmus": {m: versions["fmus"][m] for m in models}}
    return info


def _readme(case: Case, info: dict, has_input: bool) -> str:
    files = ([f"`{case.model}_ref.csv` (outputs)"] + ([f"`{case.model}_in.csv` (inputs)"] if has_input else [])
             + [f"`{case.model}_ref.opt` (StartTime, StopTime, StepSize, RelTol)",
                "`crosscheck.json` (the same, machine-readable)"])
    title = f"{case.name} ({case.model}.fmu alone)" if case.kind == "fmu" else f"{case.name} (SSP system)"
    lines = [f"# {title}", "", f"{case.description[0].upper()}{case.description[1:]}.", "",
             "Files: " + ", ".join(files) + ".", ""]
    if case.kind == "fmu":
        sv = ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in case.start_values.items()) or "none (defaults)"
        lines += [f"Start values: {sv}.", "",
                  "Produced with `fmpy.simulate_fmu` (`output_interval` = StepSize): the inputs of `_in.csv` are "
                  "set at every communication point t_k before the step from t_k; the outputs are recorded "
                  "after each step, at t_k+1, before the next inputs are set (for a feedthrough FMU: the output "
                  "computed from the inputs of t_k)."]
        if case.source_system:
            lines += ["", f"Inputs: {info['inputs_from']}; the outputs equal that run's controller columns."]
    else:
        lines += ["Produced by the abs-cosim master (`cosim.master`, Jacobi: every output is read at t_k, then "
                  "every input is set, then every FMU steps from t_k), with the parameter sets (SSVs) of the "
                  f"system, until `{info['stop_when']}` is true. Columns are named component.variable; the "
                  "system has no inputs."]
    lines += ["", f"{info['rows']} rows, t = 0 .. {info['stop_time']!r} s, step {STEP!r} s. Comparison: time grid "
              f"and Booleans exact, every Real signal within RelTol = {case.rel_tol:g} of its range, and no "
              "outlier in fmpy's cross-check band (`fmpy.util.validate_signal`, one band sample per row).", "",
              "Regenerate: `python -m cosim.checks.crosscheck write tests/data/crosscheck`; check: "
              "`python -m cosim.checks.crosscheck check tests/data/crosscheck`.", "",
              "Produced with: " + ", ".join(f"{k} {v}" for k, v in info["produced_with"].items() if k != "fmus")
              + "; " + "; ".join(f"{m} GUID {d['guid']} (version {d['version']})"
                                  for m, d in info["produced_with"]["fmus"].items()) + ".", ""]
    return "\n".join(lines)


def _models(case: Case, ssp_dir: Path | None) -> list[str]:
    if case.kind == "fmu":
        return [case.model]
    return list(_scenario.components(registry.SYSTEMS[case.model][0]).values())


def write(folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None,
          progress: Callable[[str], None] | None = print) -> list[Path]:
    """Simulate every case and write its reference files under ``folder`` (replacing what is there)."""
    folder = Path(folder)
    if folder.exists():
        foreign = (sorted(p.name for p in folder.iterdir() if p.name not in ("README.md", "fmus", "systems"))
                   if folder.is_dir() else [folder.name])
        if foreign:
            raise CrossCheckError(f"{folder} is not a reference folder (it holds {', '.join(foreign)}): write "
                                  f"replaces the whole folder, so give a new folder or the reference folder")
    all_cases = cases()
    models = sorted({m for c in all_cases for m in _models(c, ssp_dir)})
    versions = _versions(fmu_dir, models)
    staging = folder.with_name(folder.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    loops: dict[str, np.ndarray] = {}
    written = []
    summary = []
    for case in all_cases:
        if case.kind == "system":
            full = run_system(case.model, fmu_dir, ssp_dir)
            loops[case.model] = full
            data, inputs = _select(full, case.outputs), None
        else:
            data, inputs = produce(case, fmu_dir, ssp_dir, closed_loops=loops)
        target = staging / case.folder
        target.mkdir(parents=True)
        stop = float(data["time"][-1])
        write_csv(target / f"{case.model}_ref.csv", data)
        if inputs is not None:
            write_csv(target / f"{case.model}_in.csv", inputs)
        write_opt(target / f"{case.model}_ref.opt", 0.0, stop, STEP, case.rel_tol)
        info = _case_json(case, len(data), stop, versions, _models(case, ssp_dir))
        (target / "crosscheck.json").write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
        (target / "ReadMe.md").write_text(_readme(case, info, inputs is not None))
        size = sum(p.stat().st_size for p in target.iterdir())
        summary.append((case, len(data), stop, size))
        written.append(target)
        if progress:
            progress(f"wrote {folder / case.folder}: {len(data)} rows to t = {stop:g} s, {size / 1024:.0f} KiB")
    (staging / "README.md").write_text(_index(summary, versions))
    if folder.exists():
        shutil.rmtree(folder)
    staging.rename(folder)
    return [folder / c.folder for c in all_cases]


def _index(summary, versions) -> str:
    total = sum(s for *_, s in summary)
    lines = ["# Reference results (FMI cross-check layout)", "",
             "Written by `python -m cosim.checks.crosscheck write tests/data/crosscheck`; checked by "
             "`python -m cosim.checks.crosscheck check tests/data/crosscheck` (see docs/CROSSCHECK.md and the docstring of "
             "`cosim/crosscheck.py`). Do not edit by hand.", "",
             "| case | model | rows | stop time [s] | RelTol | size [KiB] |", "|---|---|---|---|---|---|"]
    for case, rows, stop, size in summary:
        lines.append(f"| {case.folder} | {case.model} | {rows} | {stop:g} | {case.rel_tol:g} | {size / 1024:.0f} |")
    lines += ["", f"Total {total / 1024:.0f} KiB. Produced with fmpy {versions['fmpy']}, numpy {versions['numpy']}, "
              f"Python {versions['python']} ({versions['platform']}).", ""]
    return "\n".join(lines)


# -- checking ---------------------------------------------------------------------------------------
@dataclass
class SignalReport:
    name: str
    deviation: float          # max |y - y_ref| / scale (Booleans: number of differing rows)
    boolean: bool
    identical: bool


@dataclass
class CaseReport:
    case: Case
    problems: list[str]
    signals: list[SignalReport] = field(default_factory=list)
    rows: int = 0
    band_outliers: float | None = None      # fmpy validate_signal fraction, worst signal (None: not run)

    @property
    def passed(self) -> bool:
        return not self.problems

    @property
    def identical(self) -> bool:
        return self.passed and all(s.identical for s in self.signals)


def _scale(y: np.ndarray) -> float:
    span = float(np.max(y) - np.min(y)) if len(y) else 0.0
    if span > 0.0:
        return span
    size = float(np.max(np.abs(y))) if len(y) else 0.0
    return size if size > 0.0 else 1.0


def compare(result: np.ndarray, reference: np.ndarray, rel_tol: float, step: float = STEP,
            booleans: Sequence[str] = (), band: bool = True) -> tuple[list[str], list[SignalReport], float | None]:
    """Problems (empty: passed), per-signal deviations and fmpy's band outlier fraction."""
    problems: list[str] = []
    reports: list[SignalReport] = []
    t, t_ref = np.asarray(result["time"], float), np.asarray(reference["time"], float)
    n = min(len(t), len(t_ref))
    if len(t) != len(t_ref):
        problems.append(f"{len(t)} rows to t = {t[-1]:.6g} s, the reference has {len(t_ref)} rows to "
                        f"t = {t_ref[-1]:.6g} s")
    if n and np.max(np.abs(t[:n] - t_ref[:n])) > 1e-9 * step:
        i = int(np.argmax(np.abs(t[:n] - t_ref[:n]) > 1e-9 * step))
        problems.append(f"time grid differs from row {i}: t = {t[i]!r} s, reference {t_ref[i]!r} s")
    for name in reference.dtype.names[1:]:
        if name not in result.dtype.names:
            problems.append(f"{name}: not in the results")
            continue
        y, y_ref = np.asarray(result[name], float)[:n], np.asarray(reference[name], float)[:n]
        if name in booleans:
            differ = np.flatnonzero(y != y_ref)
            reports.append(SignalReport(name, float(len(differ)), True, len(differ) == 0))
            if len(differ):
                i = differ[0]
                problems.append(f"{name}: differs at {len(differ)} rows, first at t = {t[i]:.6g} s "
                                f"({int(y[i])}, reference {int(y_ref[i])})")
            continue
        if not np.all(np.isfinite(y)):
            i = int(np.flatnonzero(~np.isfinite(y))[0])
            problems.append(f"{name}: not finite at t = {t[i]:.6g} s ({y[i]})")
            reports.append(SignalReport(name, math.inf, False, False))
            continue
        scale = _scale(y_ref)
        err = np.abs(y - y_ref)
        dev = float(np.max(err) / scale) if n else 0.0
        reports.append(SignalReport(name, dev, False, bool(np.array_equal(y, y_ref))))
        if dev > rel_tol:
            i = int(np.argmax(err))
            first = int(np.argmax(err > rel_tol * scale))
            problems.append(f"{name}: deviates by {dev:.3g} of its range {scale:.4g} (tolerance {rel_tol:g}), "
                            f"largest at t = {t[i]:.6g} s ({y[i]!r}, reference {y_ref[i]!r}), first beyond the "
                            f"tolerance at t = {t[first]:.6g} s")
    outliers = None
    if band and n > 1:
        try:
            from fmpy.util import validate_signal
        except ImportError:          # scipy missing
            validate_signal = None
        if validate_signal is not None:
            # fmpy's cross-check band (as validate_result: 10 % of the range, 20 band samples wide),
            # with one band sample per row: validate_result's default of 1000 samples cannot hold a
            # signal that changes at every one of ~2300 rows (a one-row torque spike falls between two
            # band samples and is flagged even when the results are identical)
            outliers = 0.0
            worst = ""
            for name in reference.dtype.names[1:]:
                if name not in result.dtype.names:
                    continue
                y = np.asarray(result[name], float)[:n].copy()
                y_ref = np.asarray(reference[name], float)[:n].copy()
                _, _, _, out = validate_signal(t=t[:n].copy(), y=y, t_ref=t_ref[:n].copy(), y_ref=y_ref, num=n)
                fraction = float(np.sum(out)) / n
                if fraction > outliers:
                    outliers, worst = fraction, name
            if outliers > 0:
                problems.append(f"fmpy.util.validate_signal: {100 * outliers:.2g} % of the samples of {worst} lie "
                                f"outside the cross-check band")
    return problems, reports, outliers


def check_case(case: Case, folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None) -> CaseReport:
    """Simulate ``case`` with the built FMUs and compare with its stored reference in ``folder``."""
    where = Path(folder) / case.folder
    reference = read_csv(where / f"{case.model}_ref.csv")
    opts = read_opt(where / f"{case.model}_ref.opt")
    step, stop = opts["StepSize"], opts["StopTime"]
    if abs(step - STEP) > 1e-15 or opts["StartTime"] != 0.0:
        raise CrossCheckError(f"{where}: StartTime {opts['StartTime']!r}, StepSize {step!r}: expected 0 and {STEP!r}")
    missing = [s for s in case.outputs if s not in reference.dtype.names]
    if missing:
        return CaseReport(case, [f"the reference lacks {', '.join(missing)}: regenerate it"])
    inputs = read_csv(where / f"{case.model}_in.csv") if case.kind == "fmu" else None
    try:
        result, _ = produce(case, fmu_dir, ssp_dir, inputs=inputs, stop_time=stop)
    except CrossCheckError:
        raise
    except Exception as error:     # the FMU failed: a mismatch, not a usage error
        return CaseReport(case, [f"simulation failed: {error}"])
    booleans = [n for n in result.dtype.names if result.dtype[n] == np.bool_]
    problems, signals, outliers = compare(result, reference, opts["RelTol"], step, booleans)
    return CaseReport(case, problems, signals, len(result), outliers)


def check(folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None, names: Sequence[str] | None = None,
          progress: Callable[[CaseReport], None] | None = None) -> list[CaseReport]:
    """Check every case (or those named) against ``folder``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CrossCheckError(f"reference folder {folder} not found")
    selected = cases()
    if names:
        unknown = sorted(set(names) - {c.name for c in selected})
        if unknown:
            raise CrossCheckError(f"unknown case {', '.join(unknown)}; known: {', '.join(c.name for c in selected)}")
        selected = [c for c in selected if c.name in names]
    reports = []
    for case in selected:
        report = check_case(case, folder, fmu_dir, ssp_dir)
        reports.append(report)
        if progress:
            progress(report)
    return reports


def format_report(report: CaseReport) -> str:
    worst = max((s for s in report.signals if not s.boolean), key=lambda s: s.deviation, default=None)
    if report.passed:
        how = "bit-identical" if report.identical else (
            f"max deviation {worst.deviation:.2g} of range ({worst.name})" if worst else "")
        band = "" if report.band_outliers is None else ", fmpy band: no outlier"
        return f"PASS {report.case.folder}: {report.rows} rows, {len(report.signals)} signals, {how}{band}"
    return f"FAIL {report.case.folder}:\n" + "\n".join(f"    {p}" for p in report.problems)


# -- command line -----------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    """``write FOLDER`` or ``check FOLDER``; exit 0 (all passed), 1 (a mismatch), 2 (usage error)."""
    ap = argparse.ArgumentParser(prog="python -m cosim.checks.crosscheck", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("write", "check"))
    ap.add_argument("folder", help="reference folder, e.g. tests/data/crosscheck")
    ap.add_argument("--fmus", default=str(FMU_DIR), help="folder of the built FMUs (default build/fmus)")
    ap.add_argument("--ssp", default=None, help="read the systems from DIR/<name>.ssp (default: ssp/<name> of "
                                                  "the repository with the FMUs of --fmus)")
    ap.add_argument("--case", action="append", default=None, help="check only this case (repeatable)")
    args = ap.parse_args(argv)
    fmu_dir, ssp_dir = Path(args.fmus), Path(args.ssp) if args.ssp else None
    try:
        if not fmu_dir.is_dir():
            raise CrossCheckError(f"FMU folder {fmu_dir} not found: build the FMUs first (abs-cosim build)")
        if args.command == "write":
            if args.case:
                raise CrossCheckError("write regenerates every case; --case is for check only")
            write(Path(args.folder), fmu_dir, ssp_dir)
            return 0
        reports = check(Path(args.folder), fmu_dir, ssp_dir, args.case,
                        progress=lambda r: print(format_report(r), flush=True))
    except CrossCheckError as error:
        print(f"crosscheck: error: {error}", file=sys.stderr)
        return 2
    failed = [r for r in reports if not r.passed]
    if failed:
        print(f"crosscheck: {len(failed)} of {len(reports)} cases differ from the references in {args.folder}: "
              + ", ".join(r.case.name for r in failed) + ". If the change is intended, regenerate them with "
              f"'python -m cosim.checks.crosscheck write {args.folder}' and review the diff.", file=sys.stderr)
        return 1
    identical = sum(r.identical for r in reports)
    print(f"crosscheck: all {len(reports)} cases match the references in {args.folder} "
          f"({identical} bit-identical)")
    return 0


if __name__ == "__main__":
    status = main()
    # leave without the interpreter's shutdown, as cosim/libcosim.py's child does: a process that ran
    # the systems' pythonfmu FMUs through cosim.master and then used scipy (fmpy's band check) aborts
    # at exit in ~1 of 8 runs ("corrupted double-linked list", SIGABRT), after every result is out
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
