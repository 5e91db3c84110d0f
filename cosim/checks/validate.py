"""What ``abs-cosim validate`` checks, for the command line to print: the compliance checks of
:mod:`cosim.checks.compliance` on FMUs (fmpy validate, and fmutool's check when fmu-manipulation-toolbox
is installed) and on SSP systems (the SSP 1.0 schema), plus the wiring of every system against its FMUs'
model descriptions (:func:`cosim.wiring.wiring_problems`); with ``--engine libcosim``, the count of
problems in a comparison of libcosim with our master (:mod:`cosim.checks.engines`).

Every problem is one string, prefixed with the file it is about.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Mapping

from . import compliance


def default_paths() -> list[Path]:
    """What ``abs-cosim validate`` checks without arguments: every built FMU and every system of ``ssp/``."""
    from ..paths import FMU_DIR, SSP_SOURCES

    return sorted(Path(FMU_DIR).glob("*.fmu")) + sorted(p.parent for p in SSP_SOURCES.glob("*/SystemStructure.ssd"))


def fmu_problems(path: Path) -> list[str]:
    """One FMU: the archive limits and member names (:mod:`cosim.archives`, as ``run`` refuses them), a
    readable model description, then fmpy validate and, when installed, fmutool's check."""
    if not path.exists():
        return [f"{path}: file not found"]
    first = archive_problem(path)
    if first:
        return [f"{path}: {first}"]
    return [f"{path}: {p}" for p in compliance.check_fmu(path, fmutool=compliance.fmutool_installed())]


def archive_problem(fmu: Path) -> str | None:
    """Why ``fmu`` would be refused before it is read (a zip bomb, a ``../`` member, an empty or broken
    model description: :func:`cosim.archives.check_fmu`, as ``run`` refuses it), or None."""
    from ..archives import ArchiveError, check_fmu

    try:
        check_fmu(fmu)
    except ArchiveError as error:
        return f"not a valid FMU: {error.reason}"
    return None


#: The parameter a sampled component (the reference, the controllers) refuses every other
#: communication step than (fmus/abs_cosim_fmi.py, ``SampledModel.SAMPLE_TIME``).
SAMPLE_TIME = "Ts"


def system_wiring_problems(system, path: Path) -> list[str]:
    """Everything about a :class:`cosim.ssp.SystemDescription` that the master would refuse before or at
    its first step, found from the FMUs' model descriptions without running anything: FMUs that cannot
    be read, the wiring (:func:`cosim.wiring.wiring_problems`: connections, a doubly-driven input, a
    parameter for an output or a connected input), :func:`run_problems`."""
    from fmpy import read_model_description

    from ..wiring import variables, wiring_problems

    components, descriptions, problems = {}, {}, []
    for name, fmu in system.components.items():
        refused = archive_problem(fmu)
        if refused:
            problems.append(f"component {name!r}: {system.describe(fmu)} is {refused}")
            continue
        try:
            descriptions[name] = read_model_description(str(fmu), validate=True)
        except Exception as error:
            problems.append(f"component {name!r}: {Path(fmu).name} is not a valid FMU: "
                            f"{' '.join(str(error).split()) or type(error).__name__}")
            continue
        components[name] = variables(descriptions[name])
    if problems:
        return [f"{path}: {p}" for p in problems]
    problems = wiring_problems(components, system.connections, system.parameters, ("Real", "Integer", "Boolean"))
    if not problems:
        problems = run_problems(system, descriptions, components)
    return [f"{path}: {p}" for p in problems]


def run_problems(system, descriptions: Mapping[str, Any], components: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """What the master and the FMUs refuse once the wiring is right: an algebraic loop, a parameter value
    that is not of its variable's FMI type or outside its declared range, a stop time that is not a
    whole number of steps, and a step other than a sampled component's sample time."""
    import math

    from ..master import ConfigurationError, dependency_order, time_grid_problem
    from ..values import convert
    from ..values import variables as typed_variables
    from ..wiring import feedthrough

    problems = []
    try:
        dependency_order({n: feedthrough(md) for n, md in descriptions.items()}, system.connections)
    except ConfigurationError as error:
        problems.append(str(error))
    for comp, values in system.parameters.items():
        typed = typed_variables(descriptions[comp])      # with the names of the choices
        for name, value in values.items():
            var = components[comp][name]
            try:
                number = convert(typed[name], value)
            except ValueError as error:
                problems.append(f"parameter {comp}.{error}")
                continue
            if var.type == "Real" and not math.isfinite(number):
                problems.append(f"parameter {comp}.{name} = {value!r} is not a finite number")
                continue
            if var.type in ("Real", "Integer"):
                low, high = (None if x is None else float(x) for x in (var.min, var.max))
                if (low is not None and number < low) or (high is not None and number > high):
                    problems.append(f"parameter {comp}.{name} = {value!r} is outside its declared range "
                                    f"[{var.min}, {var.max}]")
    for comp, variables in components.items():
        sample_time = variables.get(SAMPLE_TIME)
        if sample_time is not None:
            try:      # the value the parameter set gives, else the FMU's start value
                ts = float(system.parameters.get(comp, {}).get(SAMPLE_TIME, sample_time.start))
            except (TypeError, ValueError):
                continue                          # reported above as a value of the wrong type
            if abs(system.step - ts) > 1e-9 * ts:
                problems.append(f"component {comp!r}: the communication step {system.step:g} s is not its "
                                f"sample time {SAMPLE_TIME} = {ts:g} s (it refuses every other step)")
    start, stop = system.start_time, system.stop_time
    if not (math.isfinite(start) and math.isfinite(stop) and stop > start):
        problems.append(f"stop time {stop!r} s must be greater than start time {start!r} s")
    elif time_grid_problem(start, stop, system.step):
        problems.append(str(time_grid_problem(start, stop, system.step)))
    return problems


def system_problems(path: Path) -> list[str]:
    """The SSP 1.0 schema of a system (``.ssp``, ``.ssd`` or folder) and, if it passes, its wiring."""
    from ..ssp import SspError, read_system

    problems = compliance.ssp_problems(path)
    if problems:
        return problems
    try:
        with read_system(path) as system:
            return system_wiring_problems(system, path)
    except SspError as error:
        return [f"{path}: {error}"]


def validate_path(path: str | Path) -> list[str]:
    """Every problem of one file: an FMU, an SSP archive, an SSD or an unpacked SSP folder."""
    path = Path(path)
    if path.suffix == ".fmu":
        return fmu_problems(path)
    if path.suffix in (".ssp", ".ssd") or (path / "SystemStructure.ssd").exists():
        return system_problems(path)
    return [f"{path}: not an FMU, SSP archive, SSD or SSP folder"]


def engine_problems(report: Mapping[str, Any]) -> int:
    """Problems in :func:`cosim.checks.engines.compare_engines`'s report: 0 when the engines agree, else
    the signals beyond the tolerance (at least 1) plus the engines that failed."""
    if report["ok"]:
        return 0
    differing = [n for n, d in report.get("signals", {}).items() if d.get("max_abs", 0) > report.get("tolerance", 0)]
    return max(1, len(differing)) + len(report.get("errors", []))


# -- the command ------------------------------------------------------------------------------------
def _engines(args) -> int:
    """Run each system in libcosim and in our Jacobi master (cosim.checks.engines); print the comparison."""
    from ..arguments import UsageError, positive
    from ..selection import prepare, selected
    from .engines import compare_engines, format_comparison

    if not compliance.installed("libcosimpy"):
        raise UsageError("--engine libcosim needs libcosimpy, which comes with the test extra: "
                         "pip install 'abs-cosim[test]'")
    if not args.paths:
        raise UsageError("--engine libcosim needs a system: a name such as gsmc-constant or an .ssp path")
    positive("--stop-time", args.stop_time, "s", "the stop time")
    named = {item: selected(argparse.Namespace(system=item)) for item in args.paths}   # all checked first
    problems = 0
    for item in args.paths:
        with prepare(argparse.Namespace(system=item, fmus=None), named[item]) as system:
            report = compare_engines(system.folder or item, stop_time=args.stop_time)
        print(format_comparison(report))
        problems += engine_problems(report)
    print(f"{problems} problem(s) in {len(args.paths)} system(s)")
    return min(problems, 255)


def run_validate(args) -> int:
    """Each file's verdict followed by its problems, in the order given; a check that could not run
    (fmutool not installed) is said, not skipped silently."""
    from ..arguments import UsageError

    if args.engine == "libcosim":
        return _engines(args)
    paths = [Path(p) for p in args.paths] or default_paths()
    if not paths:
        raise UsageError("nothing to validate: run 'abs-cosim build' first or name the files")
    problems = 0
    for path in paths:
        found = validate_path(path)
        problems += len(found)
        print(f"{'ok' if not found else f'{len(found)} problem(s)'}: {path}")
        for line in found:
            print(f"  {line}")
    if any(p.suffix == ".fmu" for p in paths) and not compliance.fmutool_installed():
        print("note: fmutool's check did not run (fmu-manipulation-toolbox is not installed; it comes with "
              "pip install 'abs-cosim[test]'): the FMUs were checked by fmpy only")
    print(f"{problems} problem(s) in {len(paths)} file(s)")
    return min(problems, 255)
