"""What ``abs-cosim validate`` checks, for the command line to print: the compliance checks of
:mod:`cosim.checks.compliance` on FMUs (fmpy validate, and fmutool's check when fmu-manipulation-toolbox
is installed) and on SSP systems (the SSP 1.0 schema), plus the wiring of every system against its FMUs'
model descriptions (:func:`cosim.wiring.wiring_problems`); with ``--engine libcosim``, the count of
problems in a comparison of libcosim with our master (:mod:`cosim.checks.engines`).

Every problem is one string, prefixed with the file it is about.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from . import compliance


def default_paths() -> list[Path]:
    """What ``abs-cosim validate`` checks without arguments: every built FMU and every system of ``ssp/``."""
    from ..paths import FMU_DIR, SSP_SOURCES

    return sorted(Path(FMU_DIR).glob("*.fmu")) + sorted(p.parent for p in SSP_SOURCES.glob("*/SystemStructure.ssd"))


def fmu_problems(path: Path) -> list[str]:
    """fmpy validate and, when installed, fmutool's check of one FMU."""
    if not path.exists():
        return [f"{path}: file not found"]
    return [f"{path}: {p}" for p in compliance.check_fmu(path, fmutool=compliance.fmutool_installed())]


def system_wiring_problems(system, path: Path) -> list[str]:
    """The connections and parameter sets of a :class:`cosim.ssp.SystemDescription` against its FMUs."""
    from fmpy import read_model_description

    from ..wiring import variables, wiring_problems

    components = {name: variables(read_model_description(str(fmu))) for name, fmu in system.components.items()}
    return [f"{path}: {p}" for p in wiring_problems(components, system.connections, system.parameters)]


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
