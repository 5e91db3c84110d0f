"""``abs-cosim check REFERENCES``: the FMUs' and systems' outputs against stored references, for a
user's CI (:mod:`cosim.checks.crosscheck` does the comparing).

* Every case the folder holds is checked (:func:`cosim.checks.crosscheck_files.stored_cases`: the
  fmi-cross-check layout, ``fmus/<case>/<Model>_ref.csv`` with ``_in.csv`` and ``_ref.opt``,
  ``systems/<case>/<system>_ref.csv``); one PASS/FAIL line each on stdout.
* ``--junit FILE``: the same as JUnit XML (:mod:`cosim.checks.junit`), one test case per reference.
* For each signal that fails, a picture of the reference, the result and the tolerance band
  (:mod:`cosim.checks.crosscheck_plots`) in ``--plots DIR`` (default: ``<FILE stem>-plots`` beside
  the JUnit file, else ``check-failures/``), attached to its test case in the XML.
* ``--update``: write the references instead of checking them. A new or empty folder, or the
  project's own reference folder, gets every case of this project
  (:func:`cosim.checks.crosscheck.write`); a folder of other cases has each of them produced again
  from its stored inputs and options, in place.

Exit codes: 0 every case matches; 1 a case differs or could not be simulated; 2 a usage error.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable, Sequence

from ..arguments import UsageError, readable_folder, writable_folder
from .crosscheck_cases import CrossCheckError, cases
from .junit import TestCase
from .junit import write as write_junit

SUITE = "abs-cosim-check"


def run_check(args, prepare_fmus: Callable[[str | None], Path]) -> int:
    """The command (``args`` from :mod:`cosim.cli`); ``prepare_fmus(--fmus)`` gives the FMU folder."""
    folder = Path(args.references)
    junit = Path(args.junit) if args.junit else None
    if junit is not None:        # as pytest --junitxml does, a folder that does not exist yet is made
        writable_folder(junit.parent, "the JUnit report")
        if junit.is_dir():
            raise UsageError(f"cannot write the JUnit report {junit}: it is a folder")
    plots = Path(args.plots) if args.plots else (
        junit.with_name(f"{junit.stem}-plots") if junit else Path("check-failures"))
    writable_folder(plots, "the pictures of failing signals")
    ssp_dir = readable_folder("--ssp", args.ssp)
    if not args.update and not folder.is_dir():
        raise UsageError(f"reference folder {folder} not found (write one with: abs-cosim check {folder} --update)")
    fmu_dir = prepare_fmus(args.fmus)
    try:
        if args.update:
            return update(folder, fmu_dir, ssp_dir, args.case)
        return _check(folder, fmu_dir, ssp_dir, args.case, junit, plots)
    except CrossCheckError as error:
        raise UsageError(str(error)) from None


def _check(folder: Path, fmu_dir: Path, ssp_dir: Path | None, names: Sequence[str] | None, junit: Path | None,
           plots: Path) -> int:
    from ..arguments import write_atomically
    from .crosscheck import check, format_report

    reports = check(folder, fmu_dir, ssp_dir, names, progress=lambda r: print(format_report(r), flush=True))
    tests = []
    for report in reports:
        pictures = draw_failures(report, plots) if not report.passed else []
        for picture in pictures:
            print(f"    picture: {picture}")
        tests.append(TestCase(report.case.kind + "s", report.case.name, report.seconds, list(report.problems),
                              report.error, pictures, format_report(report).splitlines()[0]))
    if junit is not None:
        junit.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(junit, lambda tmp: write_junit(tmp, SUITE, tests))
        print(f"wrote {junit}")
    failed = [r for r in reports if not r.passed]
    if failed:
        print(f"abs-cosim check: {len(failed)} of {len(reports)} cases differ from the references in {folder}: "
              + ", ".join(r.case.name for r in failed) + f". If the change is intended, write new references "
              f"with 'abs-cosim check {folder} --update' and review the diff.")
        return 1
    identical = sum(r.identical for r in reports)
    print(f"abs-cosim check: all {len(reports)} cases match the references in {folder} ({identical} bit-identical)")
    return 0


def draw_failures(report, folder: Path) -> list[Path]:
    """A picture of every signal of ``report`` that is beyond its tolerance, in ``folder``."""
    from .crosscheck_plots import file_name, plot_signal

    if report.result is None or report.reference is None:
        return []
    paths = []
    for signal in report.signals:
        if signal.passed or signal.name not in report.result.dtype.names:
            continue
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / file_name(report.case.name, signal.name)
        plot_signal(path, report.case.name, signal.name, report.reference["time"], report.result[signal.name],
                    report.reference[signal.name], signal.tolerance, signal.scale, signal.boolean)
        paths.append(path)
    return paths


# -- writing references on purpose ----------------------------------------------------------------------------
def update(folder: Path, fmu_dir: Path, ssp_dir: Path | None, names: Sequence[str] | None) -> int:
    """``--update`` (module docstring)."""
    from .crosscheck import write
    from .crosscheck_files import stored_cases

    stored = stored_cases(folder) if folder.is_dir() else []
    own = {c.name for c in cases()}
    if not stored or {c.name for c in stored} == own:
        if names:
            raise UsageError("--case: the project's references are written together (the controllers' inputs "
                             "come from the systems' runs); leave out --case")
        write(folder, fmu_dir, ssp_dir)
        return 0
    selected = [c for c in stored if not names or c.name in names]
    unknown = sorted(set(names or ()) - {c.name for c in stored})
    if unknown:
        raise UsageError(f"--case {', '.join(unknown)}: not in {folder}; cases: {', '.join(c.name for c in stored)}")
    for case in selected:
        print(_update_case(folder, case, fmu_dir, ssp_dir))
    return 0


def _update_case(folder: Path, case, fmu_dir: Path, ssp_dir: Path | None) -> str:
    """Produce ``case`` again from its stored inputs and options; rewrite its reference in place."""
    from ..master import write_csv
    from .crosscheck import produce
    from .crosscheck_files import read_csv, read_opt, versions, write_opt

    started = time.perf_counter()
    where = folder / case.folder
    opts = read_opt(where / f"{case.model}_ref.opt")
    inputs_file = where / f"{case.model}_in.csv"
    inputs = read_csv(inputs_file) if case.kind == "fmu" and inputs_file.exists() else None
    data, _ = produce(case, fmu_dir, ssp_dir, inputs=inputs, stop_time=opts["StopTime"])
    stop = float(data["time"][-1])
    write_csv(where / f"{case.model}_ref.csv", data)
    write_opt(where / f"{case.model}_ref.opt", opts["StartTime"], stop, opts["StepSize"], opts["RelTol"])
    info_path = where / "crosscheck.json"
    if info_path.exists():
        info = json.loads(info_path.read_text())
        models = [case.model] if case.kind == "fmu" else list(info.get("produced_with", {}).get("fmus", {}))
        info.update(rows=len(data), stop_time=stop,
                    produced_with=versions(fmu_dir, [m for m in models if (fmu_dir / f"{m}.fmu").exists()]))
        info_path.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return f"wrote {where}: {len(data)} rows to t = {stop:g} s ({time.perf_counter() - started:.1f} s)"
