"""The system a command works on, from its arguments: a named system (``gsmc-constant``, or picked
with ``--controller``/``--reference``) or the path of an ``.ssp``, ``.ssd`` or SSP folder, and where its
FMUs come from (``--fmus DIR``, else ``build/fmus`` - or ``$ABS_COSIM_BUILD/fmus`` - built there first
when out of date, with a word on stderr since that takes 10-20 s).

:func:`selected` checks the arguments before any work; :func:`prepare` then builds what is needed and
reads the system.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from .arguments import UsageError, close_matches, readable_folder


def is_path(system: str) -> bool:
    return system.endswith((".ssp", ".ssd")) or os.sep in system or Path(system).is_dir()


def system_name(system: str | None, controller: str | None, reference: str | None) -> str:
    """The shipped system that ``system`` (default gsmc-constant), ``--controller`` and ``--reference``
    pick (:func:`cosim.registry.resolve`); an option that contradicts the named system is an error, not
    silently preferred."""
    from . import registry

    name = system or registry.DEFAULT_SYSTEM
    if name in registry.ROAD_SYSTEMS:
        own = (registry.ROAD_SYSTEMS[name].controller, "velocity")
    else:
        try:
            own = registry.system(name)
        except ValueError as error:
            raise UsageError(f"{error}{close_matches(name, registry.SHIPPED)}") from None
    if system:
        for option, given, mine in (("--controller", controller, own[0]), ("--reference", reference, own[1])):
            if given and given != mine:
                try:
                    meant = f"name the system ({registry.resolve(name, controller, reference)})"
                except ValueError:
                    meant = "name another system"
                raise UsageError(f"{option} {given} contradicts the system {system} (its {option[2:]} is "
                                 f"{mine}): {meant} or give only the options")
    try:
        return registry.resolve(name, controller, reference)
    except ValueError as error:
        raise UsageError(str(error)) from None


def selected(args) -> str | None:
    """The system the arguments name, checked before any work: a named system (its name), a path
    (None), and --controller/--reference that must not contradict it."""
    system = getattr(args, "system", None)
    controller, reference = getattr(args, "controller", None), getattr(args, "reference", None)
    if system and is_path(system):
        if controller or reference or getattr(args, "fmi", None):
            raise UsageError("--controller, --reference and --fmi select a named system; they cannot change "
                             f"the system file {system}")
        if not Path(system).exists():
            raise UsageError(f"system file not found: {system}")
        return None
    return system_name(system, controller, reference)


def build_if_needed(fmu_dir: Path, fmi: int = 2) -> None:
    """Build what is out of date in ``fmu_dir`` (FMUs of FMI version ``fmi``); when that is anything,
    say so first (on stderr: stdout carries the results), since the first build takes 10-20 s."""
    from .build import build_all, out_of_date

    missing = out_of_date(fmu_dir, fmi=fmi)
    if missing:
        print(f"abs-cosim: building {len(missing)} FMU(s) into {fmu_dir} ({', '.join(missing)}); this takes "
              "10-20 s once, later commands reuse them", file=sys.stderr, flush=True)
    build_all(fmu_dir, progress=(lambda line: print(f"  {line}", file=sys.stderr, flush=True)) if missing else None,
              fmi=fmi)


def prepare(args, name: str | None):
    """The SystemDescription to run: the named system ``name`` (its template with the FMUs of
    ``--fmus DIR``, else those of build/fmus - build/fmi3/fmus for ``--fmi 3`` - built there first if
    needed) or the path of an .ssp, .ssd or SSP folder (components it lacks from ``--fmus DIR``)."""
    from .paths import SSP_SOURCES
    from .ssp import SspError, read_system

    fmi = getattr(args, "fmi", None) or 2
    fmus = fmu_folder(getattr(args, "fmus", None), fmi)
    try:
        if name is None:
            return read_system(args.system, fmu_dir=fmus)
        if fmus is None:
            fmus = default_fmus(fmi)
            build_if_needed(fmus, fmi)
        return read_system(SSP_SOURCES / name, fmu_dir=fmus)
    except SspError as error:
        raise UsageError(str(error)) from None


def default_fmus(fmi: int = 2) -> Path:
    """Where the FMUs of FMI version ``fmi`` are built when no ``--fmus`` is given."""
    from .build import fmu_folder as build_layout
    from .paths import BUILD

    return build_layout(BUILD, fmi)


def fmu_folder(path: str | None, fmi: int = 2) -> Path | None:
    """``--fmus DIR``: a folder of FMUs, or a build folder (``build -o DIR``) whose ``fmus/`` (for FMI
    3.0 ``fmi3/fmus/``) holds them."""
    from .build import fmu_folder as build_layout

    folder = readable_folder("--fmus", path)
    if folder is not None and not any(folder.glob("*.fmu")) and build_layout(folder, fmi).is_dir():
        return build_layout(folder, fmi)
    return folder


def prepare_fmus(path: str | None) -> Path:
    """The FMU folder of ``check``: ``--fmus DIR``, else the default build folder, built if needed."""
    from .paths import FMU_DIR

    folder = fmu_folder(path)
    if folder is None:
        build_if_needed(FMU_DIR)
        folder = FMU_DIR
    return folder


def check_times(args, name: str | None) -> None:
    """``--stop-time``, ``--step`` and ``--output-interval`` against the system's SSD (its start time and
    step), before any work: read from the SSD alone, so a named system needs no FMU for it."""
    from .master import time_grid_problem
    from .paths import SSP_SOURCES
    from .results import rows_per_output
    from .ssp import SspError, experiment

    stop_time, step, interval = (getattr(args, a, None) for a in ("stop_time", "step", "output_interval"))
    if stop_time is None and step is None and interval is None:
        return
    try:
        start, own_stop, own_step = experiment(SSP_SOURCES / name if name else args.system)
    except SspError as error:
        raise UsageError(str(error)) from None
    step = step or own_step
    if stop_time is not None or getattr(args, "step", None) is not None:
        problem = time_grid_problem(start, own_stop if stop_time is None else stop_time, step)
        if problem:
            raise UsageError(f"{'--stop-time' if stop_time is not None else '--step'}: {problem}")
    if interval is not None:
        try:
            rows_per_output(interval, step)
        except ValueError as error:
            raise UsageError(str(error)) from None
