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
    <folder>/3.0/cs/linux64/fmus/<case>/...     the FMI 3.0 FMUs alone, files as above (``--fmi 3``)

``<Model>`` is the FMU's model identifier (a folder per case, so one FMU can have several cases).
CSV as the rules' appendix B: a quoted header, time first, unquoted numbers, Booleans as 0/1. Every
value is written as the shortest decimal that reads back to the same double (Python ``repr``), so a
reference holds the exact result; every row (1 ms) is kept and only the important signals are stored
(at most 10 per file, as the rules recommend), every CSV stays below the rules' 1 MB.

The cases (each FMU alone, every SSP system) and their tolerances: :mod:`cosim.checks.crosscheck_cases`;
the files: :mod:`cosim.checks.crosscheck_files`; the signal-by-signal differences: :mod:`cosim.checks.compare`.

**Comparison** (:func:`compare`): the same time grid (same number of rows, times equal to 1e-9 of a
step); Booleans equal at every row; every Real signal within RelTol (of ``_ref.opt``) times the
signal's range in the reference (max - min; its magnitude if constant; 1 if zero) at every row; and
fmpy's own cross-check validation must find no outlier: ``fmpy.util.validate_signal``, the band
test of ``fmpy.util.validate_result`` (the reference's min/max over 20 band samples, widened by 10 %
of its range), with one band sample per row (validate_result's 1000 would flag the identical
result: a one-row torque spike of the PID falls between two of 1000 samples over ~2300 rows). It is
a coarse plausibility test (a 10 % band); the RelTol test is the one that catches regressions. It
needs scipy (fmpy imports it for the band); without scipy only the RelTol test runs.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .. import registry
from .. import scenario as _scenario
from ..master import write_csv
from ..paths import FMU_DIR, SSP_SOURCES
from ..results import names
from .compare import common_rows, first_beyond, signal_differences
from .crosscheck_cases import CONTROLLER_INPUTS, STEP, Case, CrossCheckError, cases
from .crosscheck_files import (case_json, index_text, read_csv, read_opt, readme, stored_cases, tolerances,
                               versions, write_opt)

__all__ = ["Case", "CaseReport", "CrossCheckError", "FMI3_LAYOUT", "SignalReport", "STEP", "cases", "check", "check_case",
           "compare", "fmi_cases", "format_report", "main", "produce", "read_csv", "run_fmu", "run_system", "write"]


# -- running ----------------------------------------------------------------------------------------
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

    with _system(name, fmu_dir, ssp_dir) as system:
        result = simulate(system, "jacobi", stop_time=stop_time)
    if result.error:
        raise RuntimeError(f"system {name}: the simulation failed ({result.failed}): {result.error}")
    return result.data


def run_fmu(path: Path, inputs: np.ndarray | None, outputs: Sequence[str], start_values: dict[str, Any],
            stop_time: float, step: float = STEP, start_time: float = 0.0) -> np.ndarray:
    """One FMU alone through ``fmpy.simulate_fmu`` (module docstring)."""
    import fmpy

    if not Path(path).exists():
        raise CrossCheckError(f"FMU {path} not found: build the FMUs first (abs-cosim build)")
    # an input the case does not drive (the road input of a plant on one road) keeps its start value:
    # given as such, so that fmpy does not warn about it
    given = inputs.dtype.names or () if inputs is not None else ()
    held = {v.name: float(v.start) for v in fmpy.read_model_description(str(path)).modelVariables
            if v.causality == "input" and v.type in ("Real", "Float64") and v.name not in given}
    if inputs is not None and held:
        inputs = _structured({**{n: np.asarray(inputs[n]) for n in given},
                              **{n: np.full(len(inputs), x) for n, x in held.items()}})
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
    if inputs is None and (case.input_function is not None or case.source_system is not None):
        if case.input_function is not None:
            assert case.input_name is not None and case.stop_time is not None, case.name
            inputs = _sampled_input(case.input_function, case.input_name, case.stop_time, STEP)
        else:
            assert case.source_system is not None
            loops = closed_loops if closed_loops is not None else {}
            if case.source_system not in loops:
                loops[case.source_system] = run_system(case.source_system, fmu_dir, ssp_dir)
            loop = loops[case.source_system]
            inputs = _structured({"time": loop["time"],
                                  **{k: np.asarray(loop[v], dtype=np.float64) for k, v in CONTROLLER_INPUTS.items()}})
    stop = stop_time if stop_time is not None else (float(inputs["time"][-1]) if inputs is not None else case.stop_time)
    if stop is None:
        raise CrossCheckError(f"case {case.name}: no inputs and no stop time to run {case.model} to")
    result = run_fmu(Path(fmu_dir) / f"{case.model}.fmu", inputs, case.outputs, case.start_values, stop)
    return _select(result, case.outputs), inputs


def _models(case: Case, ssp_dir: Path | None) -> list[str]:
    if case.kind == "fmu":
        return [case.model]
    return list(_scenario.system(case.model).components.values())


#: Where the FMI 3.0 references go inside a reference folder (the fmi-cross-check repository's
#: <FMI version>/<type>/<platform> levels); FMI 2.0 keeps the folder's top level.
FMI3_LAYOUT = Path("3.0") / "cs" / "linux64"


def fmi_cases(fmi: int = 2) -> list[Case]:
    """The cases of FMI version ``fmi``: every case for 2.0, the FMUs alone for 3.0 (the systems run on
    FMI 3.0 FMUs are checked equal to the FMI 2.0 runs instead: tests/system/test_fmi3_systems.py)."""
    return cases() if fmi == 2 else [c for c in cases() if c.kind == "fmu"]


def _root(folder: Path, fmi: int) -> Path:
    return Path(folder) if fmi == 2 else Path(folder) / FMI3_LAYOUT


def write(folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None,
          progress: Callable[[str], None] | None = print, fmi: int = 2) -> list[Path]:
    """Simulate every case and write its reference files under ``folder`` (replacing what is there;
    ``fmi`` 3: under ``folder/3.0/cs/linux64``, the FMI 2.0 files are left alone)."""
    top = Path(folder)
    if top.exists():
        foreign = (sorted(p.name for p in top.iterdir() if p.name not in ("README.md", "fmus", "systems", "3.0"))
                   if top.is_dir() else [top.name])
        if foreign:
            raise CrossCheckError(f"{top} is not a reference folder (it holds {', '.join(foreign)}): write "
                                  f"replaces the whole folder, so give a new folder or the reference folder")
    folder = _root(top, fmi)
    all_cases = fmi_cases(fmi)
    models = sorted({m for c in all_cases for m in _models(c, ssp_dir)})
    produced_with = versions(fmu_dir, models)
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
        info = case_json(case, len(data), stop, produced_with, _models(case, ssp_dir))
        (target / "crosscheck.json").write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
        (target / "ReadMe.md").write_text(readme(case, info, inputs is not None))
        size = sum(p.stat().st_size for p in target.iterdir())
        summary.append((case, len(data), stop, size))
        written.append(target)
        if progress:
            progress(f"wrote {folder / case.folder}: {len(data)} rows to t = {stop:g} s, {size / 1024:.0f} KiB")
    (staging / "README.md").write_text(index_text(summary, produced_with))
    if fmi == 2 and (folder / "3.0").exists():
        (folder / "3.0").rename(staging / "3.0")       # the FMI 3.0 references stay
    if folder.exists():
        shutil.rmtree(folder)
    staging.parent.mkdir(parents=True, exist_ok=True)
    staging.rename(folder)
    return [folder / c.folder for c in all_cases]


# -- checking ---------------------------------------------------------------------------------------
@dataclass
class SignalReport:
    name: str
    deviation: float          # max |y - y_ref| / scale (Booleans: number of differing rows)
    boolean: bool
    identical: bool
    tolerance: float = 0.0    # the RelTol it was held to (Booleans: 0 differing rows)
    scale: float = 1.0        # what the RelTol is relative to: the reference's range

    @property
    def passed(self) -> bool:
        return self.deviation <= self.tolerance


@dataclass
class CaseReport:
    case: Case
    problems: list[str]
    signals: list[SignalReport] = field(default_factory=list)
    rows: int = 0
    band_outliers: float | None = None      # fmpy validate_signal fraction, worst signal (None: not run)
    seconds: float = 0.0                     # wall time of the simulation and the comparison
    error: bool = False                      # the case could not be simulated (not a mismatch)
    result: np.ndarray | None = field(default=None, repr=False)
    reference: np.ndarray | None = field(default=None, repr=False)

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


def _grid_problems(t: np.ndarray, t_ref: np.ndarray, step: float) -> list[str]:
    """The same number of rows, at times equal to 1e-9 of a step."""
    problems = []
    n = min(len(t), len(t_ref))
    if len(t) != len(t_ref):
        problems.append(f"{len(t)} rows to t = {t[-1]:.6g} s, the reference has {len(t_ref)} rows to "
                        f"t = {t_ref[-1]:.6g} s")
    if n and np.max(np.abs(t[:n] - t_ref[:n])) > 1e-9 * step:
        i = int(np.argmax(np.abs(t[:n] - t_ref[:n]) > 1e-9 * step))
        problems.append(f"time grid differs from row {i}: t = {t[i]!r} s, reference {t_ref[i]!r} s")
    return problems


def _boolean_signal(name: str, err: np.ndarray, y: np.ndarray, y_ref: np.ndarray, t: np.ndarray
                    ) -> tuple[SignalReport, list[str]]:
    differ = np.flatnonzero(err > 0)
    problems = []
    if len(differ):
        i = differ[0]
        problems.append(f"{name}: differs at {len(differ)} rows, first at t = {t[i]:.6g} s "
                        f"({int(y[i])}, reference {int(y_ref[i])})")
    return SignalReport(name, float(len(differ)), True, len(differ) == 0, 0.0, 1.0), problems


def _real_signal(name: str, err: np.ndarray, y: np.ndarray, y_ref: np.ndarray, t: np.ndarray, rel_tol: float
                 ) -> tuple[SignalReport, list[str]]:
    if not np.all(np.isfinite(y)):
        i = int(np.flatnonzero(~np.isfinite(y))[0])
        return (SignalReport(name, math.inf, False, False, rel_tol, _scale(y_ref)),
                [f"{name}: not finite at t = {t[i]:.6g} s ({y[i]})"])
    scale = _scale(y_ref)
    dev = float(np.max(err) / scale) if len(err) else 0.0
    problems = []
    if dev > rel_tol:
        i = int(np.argmax(err))
        first = first_beyond(err, rel_tol * scale)
        problems.append(f"{name}: deviates by {dev:.3g} of its range {scale:.4g} (tolerance {rel_tol:g}), "
                        f"largest at t = {t[i]:.6g} s ({float(y[i])!r}, reference {float(y_ref[i])!r}), first beyond the "
                        f"tolerance at t = {t[first]:.6g} s")
    return SignalReport(name, dev, False, not np.any(err > 0), rel_tol, scale), problems


def _band_outliers(result: np.ndarray, reference: np.ndarray, n: int) -> tuple[float | None, str]:
    """fmpy's cross-check band (as validate_result: 10 % of the range, 20 band samples wide), with one
    band sample per row: validate_result's default of 1000 samples cannot hold a signal that changes at
    every one of ~2300 rows (a one-row torque spike falls between two band samples and is flagged even
    when the results are identical). (worst outlier fraction, its signal); None without scipy."""
    try:
        from fmpy.util import validate_signal
    except ImportError:          # scipy missing
        return None, ""
    t, t_ref = np.asarray(result["time"], float)[:n], np.asarray(reference["time"], float)[:n]
    outliers, worst = 0.0, ""
    for name in names(reference)[1:]:
        if name not in names(result):
            continue
        y = np.asarray(result[name], float)[:n].copy()
        y_ref = np.asarray(reference[name], float)[:n].copy()
        _, _, _, out = validate_signal(t=t.copy(), y=y, t_ref=t_ref.copy(), y_ref=y_ref, num=n)
        fraction = float(np.sum(out)) / n
        if fraction > outliers:
            outliers, worst = fraction, name
    return outliers, worst


def compare(result: np.ndarray, reference: np.ndarray, rel_tol: float, step: float = STEP,
            booleans: Sequence[str] = (), band: bool = True, tolerances: dict[str, float] | None = None
            ) -> tuple[list[str], list[SignalReport], float | None]:
    """Problems (empty: passed), per-signal deviations and fmpy's band outlier fraction; a signal
    named in ``tolerances`` is held to its own RelTol instead of ``rel_tol``."""
    t, t_ref = np.asarray(result["time"], float), np.asarray(reference["time"], float)
    n = common_rows(result, reference)
    problems = _grid_problems(t, t_ref, step)
    reports: list[SignalReport] = []
    errors = signal_differences(result, reference, names(reference)[1:])
    for name in names(reference)[1:]:
        if name not in errors:
            problems.append(f"{name}: not in the results")
            continue
        y, y_ref = np.asarray(result[name], float)[:n], np.asarray(reference[name], float)[:n]
        if name in booleans:
            report, found = _boolean_signal(name, errors[name], y, y_ref, t)
        else:
            report, found = _real_signal(name, errors[name], y, y_ref, t, (tolerances or {}).get(name, rel_tol))
        reports.append(report)
        problems += found
    outliers = None
    if band and n > 1:
        outliers, worst = _band_outliers(result, reference, n)
        if outliers:
            problems.append(f"fmpy.util.validate_signal: {100 * outliers:.2g} % of the samples of {worst} lie "
                            f"outside the cross-check band")
    return problems, reports, outliers


def check_case(case: Case, folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None) -> CaseReport:
    """Simulate ``case`` with the built FMUs and compare with its stored reference in ``folder``
    (RelTol from ``_ref.opt``, per signal from ``crosscheck.json``'s "tolerances")."""
    started = time.perf_counter()
    where = Path(folder) / case.folder
    reference = read_csv(where / f"{case.model}_ref.csv")
    opts = read_opt(where / f"{case.model}_ref.opt")
    step, stop = opts["StepSize"], opts["StopTime"]
    if abs(step - STEP) > 1e-15 or opts["StartTime"] != 0.0:
        raise CrossCheckError(f"{where}: StartTime {opts['StartTime']!r}, StepSize {step!r}: expected 0 and {STEP!r}")
    missing = [s for s in case.outputs if s not in names(reference)]
    if missing:
        return CaseReport(case, [f"the reference lacks {', '.join(missing)}: regenerate it"])
    has_inputs = case.kind == "fmu" and (where / f"{case.model}_in.csv").exists()
    inputs = read_csv(where / f"{case.model}_in.csv") if has_inputs else None
    try:
        result, _ = produce(case, fmu_dir, ssp_dir, inputs=inputs, stop_time=stop)
    except CrossCheckError:
        raise
    except Exception as error:     # the FMU failed: a mismatch, not a usage error
        return CaseReport(case, [f"simulation failed: {error}"], seconds=time.perf_counter() - started,
                          error=True, reference=reference)
    booleans = [n for n in names(result) if result.dtype[n] == np.bool_]
    problems, signals, outliers = compare(result, reference, opts["RelTol"], step, booleans,
                                          tolerances=tolerances(where))
    return CaseReport(case, problems, signals, len(result), outliers, time.perf_counter() - started,
                      result=result, reference=reference)


def check(folder: Path, fmu_dir: Path = FMU_DIR, ssp_dir: Path | None = None, names: Sequence[str] | None = None,
          progress: Callable[[CaseReport], None] | None = None, fmi: int = 2) -> list[CaseReport]:
    """Check every case of FMI version ``fmi`` that ``folder`` holds
    (:func:`cosim.checks.crosscheck_files.stored_cases`), or those named."""
    folder = _root(Path(folder), fmi)
    if not folder.is_dir():
        raise CrossCheckError(f"reference folder {folder} not found")
    selected = stored_cases(folder)
    if not selected:
        raise CrossCheckError(f"{folder} holds no reference (no fmus/*/<Model>_ref.csv or systems/*/<System>_ref.csv)")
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
    ap.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                    help="FMI version of the FMUs (default 2; 3: the references under FOLDER/3.0/cs/linux64)")
    ap.add_argument("--fmus", default=None, help="folder of the built FMUs (default build/fmus, with --fmi 3 "
                                                 "build/fmi3/fmus)")
    ap.add_argument("--ssp", default=None, help="read the systems from DIR/<name>.ssp (default: ssp/<name> of "
                                                  "the repository with the FMUs of --fmus)")
    ap.add_argument("--case", action="append", default=None, help="check only this case (repeatable)")
    args = ap.parse_args(argv)
    from ..build import fmu_folder
    from ..paths import BUILD

    fmu_dir, ssp_dir = Path(args.fmus or fmu_folder(BUILD, args.fmi)), Path(args.ssp) if args.ssp else None
    try:
        if not fmu_dir.is_dir():
            raise CrossCheckError(f"FMU folder {fmu_dir} not found: build the FMUs first (abs-cosim build)")
        if args.command == "write":
            if args.case:
                raise CrossCheckError("write regenerates every case; --case is for check only")
            write(Path(args.folder), fmu_dir, ssp_dir, fmi=args.fmi)
            return 0
        reports = check(Path(args.folder), fmu_dir, ssp_dir, args.case,
                        progress=lambda r: print(format_report(r), flush=True), fmi=args.fmi)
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
    # leave without the interpreter's shutdown, as cosim.engines.libcosim's child does: a process that ran
    # the systems' pythonfmu FMUs through cosim.master and then used scipy (fmpy's band check) aborts
    # at exit in ~1 of 8 runs ("corrupted double-linked list", SIGABRT), after every result is out
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
