"""Compliance checks that users run in their own CI: ``fmpy validate`` and ``fmutool -check`` on every
FMU, the SSP 1.0 schema on every SSD and SSV.

Each check returns a list of problems (strings, one per finding; empty = compliant), so that the
command line and the tests can print them and count them.

``fmutool -check`` (fmu-manipulation-toolbox 2.0) runs two checkers on ``modelDescription.xml``: the
FMI 2.0/3.0 XSD schema ("FMU Generic Conformity Checks") and the rules the schema cannot express
("FMU Semantic Checks": unique names, causality/variability/initial combinations, start values,
ModelStructure indices and dependencies, every output listed in <Outputs>). It logs one line per
finding at ERROR level (``ERROR    | <message>``) plus summary lines, and exits with 7 when a
check failed, 3/4 when the file is unreadable or not an FMU (CRITICAL line), 1 with a Python traceback
when the tool itself crashes (it does on an out-of-range ``<Unknown index>``, measured). The tool is
run as a separate process through its console-script entry point, exactly as a user's CI runs it.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_LINE = re.compile(r"^(DEBUG|INFO|WARNING|ERROR|CRITICAL)\s*\|\s?(.*)$")
#: fmutool's summary lines: they repeat a count, not a finding.
_SUMMARIES = (
    re.compile(r"^-check: \d+ error\(s\) found\.$"),
    re.compile(r"^\d+ semantic error\(s\) against the FMI-\d standard\.$"),
    re.compile(r"^This FMU does not validate with FMI standard\.$"),
)
#: What fmutool 2.0 says when each of its two checkers found nothing.
_PASSED = ("This FMU seems to be compliant with FMI-", "No semantic error against the FMI-")
_EXIT_CODES = {1: "internal error", 2: "usage error", 3: "input unreadable", 4: "invalid input",
               5: "operation failed", 6: "output error", 7: "check failed"}


def _fmutool_command() -> list[str]:
    """How to start fmutool: its console-script entry point, run by this interpreter."""
    from importlib.metadata import entry_points

    found = [e for e in entry_points(group="console_scripts") if e.name == "fmutool"]
    target = found[0].value if found else "fmu_manipulation_toolbox.cli.fmutool:fmutool"
    module, function = target.split(":")
    code = f"import sys; sys.argv[0] = 'fmutool'; from {module} import {function} as main; sys.exit(main())"
    return [sys.executable, "-c", code]


def parse_fmutool_output(output: str, returncode: int) -> list[str]:
    """Problems in the output (stdout and stderr) of ``fmutool -input X -check`` that exited with
    ``returncode``: every ERROR/CRITICAL line except the summaries, a crash's last traceback line, and a
    problem whenever the exit code or a missing "passed" line says the check did not pass."""
    problems: list[str] = []
    passed = {marker: False for marker in _PASSED}
    traceback: list[str] = []
    for raw in _ANSI.sub("", output).splitlines():
        line = raw.rstrip()
        match = _LINE.match(line.strip())
        if match:
            level, message = match.group(1), match.group(2).strip()
            for marker in _PASSED:
                if message.startswith(marker):
                    passed[marker] = True
            if level in ("ERROR", "CRITICAL") and not any(p.match(message) for p in _SUMMARIES):
                problems.append(message)
        elif line.startswith("Traceback") or traceback:
            traceback.append(line)
    if traceback:
        last = next((x.strip() for x in reversed(traceback) if x.strip()), "Traceback")
        problems.append(f"fmutool crashed: {last}")
    if returncode != 0 and not problems:
        problems.append(f"fmutool -check exited with {returncode} "
                        f"({_EXIT_CODES.get(returncode, 'unknown')}) without naming a problem")
    if returncode == 0 and not problems:
        for marker, seen in passed.items():
            if not seen:
                problems.append(f"fmutool -check did not report {marker!r}...: a checker did not run")
    return problems


def fmutool_check(fmu_path: str | Path, timeout: float = 120.0) -> list[str]:
    """Problems ``fmutool -input <fmu> -check`` (fmu-manipulation-toolbox) reports; [] = compliant."""
    from ..children import child_env, run_child
    from ..files import temporary_folder

    path = Path(fmu_path)
    if not path.is_file():
        return [f"{path}: no such FMU"]
    # fmutool unpacks the FMU into its TMPDIR: a folder of ours, removed even when the timeout kills it
    with temporary_folder("fmutool") as folder:
        try:
            proc = run_child(_fmutool_command() + ["-input", str(path), "-check"], env=child_env(folder),
                             timeout=timeout)
        except subprocess.TimeoutExpired:
            return [f"fmutool -check did not finish within {timeout:g} s"]
        except OSError as error:
            return [f"cannot run fmutool: {error}"]
    return parse_fmutool_output(proc.stdout + "\n" + proc.stderr, proc.returncode)


def fmpy_validate(fmu_path: str | Path) -> list[str]:
    """Problems ``fmpy validate`` reports (its model-description schema and consistency checks)."""
    from fmpy.validation import validate_fmu

    path = Path(fmu_path)
    if not path.is_file():
        return [f"{path}: no such FMU"]
    try:
        return [str(p) for p in validate_fmu(str(path))]
    except Exception as error:  # noqa: BLE001 - not an FMU, unreadable zip...
        return [f"fmpy cannot read {path}: {error}"]


def installed(module: str) -> bool:
    """Whether ``module`` can be imported in this interpreter's environment (without importing it)."""
    from importlib.util import find_spec

    try:
        return find_spec(module) is not None
    except (ImportError, ValueError):      # a module hidden or broken in this environment
        return False


def fmutool_installed() -> bool:
    """Whether fmu-manipulation-toolbox (fmutool) is installed in this interpreter's environment."""
    return installed("fmu_manipulation_toolbox")


def check_fmu(fmu_path: str | Path, fmutool: bool = True) -> list[str]:
    """Both FMU checks (``fmutool``: False leaves fmutool out); each problem prefixed with the tool
    that found it."""
    return ([f"fmpy validate: {p}" for p in fmpy_validate(fmu_path)]
            + ([f"fmutool -check: {p}" for p in fmutool_check(fmu_path)] if fmutool else []))


def ssp_problems(path: str | Path) -> list[str]:
    """SSP 1.0 schema problems of a system: an unpacked folder, its ``SystemStructure.ssd`` or a
    packed ``.ssp`` (the SSD and every SSV it binds; :func:`cosim.ssp.validate_folder`)."""
    from ..ssp import SspError, extract_archive, validate_folder

    path = Path(path)
    if not path.exists():
        return [f"{path}: not found"]
    if path.is_dir():
        return validate_folder(path)
    if path.suffix == ".ssd":
        return validate_folder(path.parent) if path.name == "SystemStructure.ssd" else \
            [f"{path}: an SSP's description must be named SystemStructure.ssd"]
    try:       # with the limits on members and sizes of cosim.ssp.extract_archive
        tmp = extract_archive(path)
    except SspError as error:
        return [str(error)]
    try:
        problems = validate_folder(Path(tmp), path)
        return [p.replace(tmp, f"{path}!") for p in problems]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_all(fmus: list[Path] | None = None, systems: list[Path] | None = None) -> dict[str, list[str]]:
    """Problems per file: every FMU (default ``build/fmus/*.fmu``) and every system (default the
    folders of ``ssp/``)."""
    from ..paths import FMU_DIR, SSP_SOURCES

    if fmus is None:
        fmus = sorted(Path(FMU_DIR).glob("*.fmu"))
    if systems is None:
        systems = sorted(p for p in SSP_SOURCES.iterdir() if (p / "SystemStructure.ssd").exists())
    report = {str(p): check_fmu(p) for p in fmus}
    report.update({str(p): ssp_problems(p) for p in systems})
    return report
