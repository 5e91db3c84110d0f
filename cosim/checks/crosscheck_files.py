"""The files of the cross-check layout (:mod:`cosim.checks.crosscheck`): CSV and ``_ref.opt`` through
fmpy's readers, and what ``write`` puts next to each reference (``crosscheck.json``, ``ReadMe.md``, the
folder's ``README.md``)."""
from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import scenario as _scenario
from .crosscheck_cases import CONTROLLER_INPUTS, STEP, Case, CrossCheckError


# -- reading and writing ------------------------------------------------------------------------------------------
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


def versions(fmu_dir: Path, models: Sequence[str]) -> dict[str, Any]:
    """What a reference was produced with: fmpy, numpy, Python, the platform and each FMU's GUID."""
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


def case_json(case: Case, rows: int, stop: float, versions: dict[str, Any], models: Sequence[str]) -> dict:
    """The case's ``crosscheck.json``: what it is, how it was produced, its signals and tolerance."""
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


def readme(case: Case, info: dict, has_input: bool) -> str:
    """The case's ``ReadMe.md``."""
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


def index_text(summary, versions) -> str:
    """The reference folder's ``README.md``: one row per case."""
    total = sum(s for *_, s in summary)
    lines = ["# Reference results (FMI cross-check layout)", "",
             "Written by `python -m cosim.checks.crosscheck write tests/data/crosscheck`; checked by "
             "`python -m cosim.checks.crosscheck check tests/data/crosscheck` (see docs/CROSSCHECK.md and the docstring of "
             "`cosim/checks/crosscheck.py`). Do not edit by hand.", "",
             "| case | model | rows | stop time [s] | RelTol | size [KiB] |", "|---|---|---|---|---|---|"]
    for case, rows, stop, size in summary:
        lines.append(f"| {case.folder} | {case.model} | {rows} | {stop:g} | {case.rel_tol:g} | {size / 1024:.0f} |")
    lines += ["", f"Total {total / 1024:.0f} KiB. Produced with fmpy {versions['fmpy']}, numpy {versions['numpy']}, "
              f"Python {versions['python']} ({versions['platform']}).", ""]
    return "\n".join(lines)


# -- the cases a reference folder holds -----------------------------------------------------------------------------
#: The two kinds of case and the folder each lives in.
KIND_FOLDERS = {"fmu": "fmus", "system": "systems"}


def _case_info(folder: Path) -> dict[str, Any]:
    path = folder / "crosscheck.json"
    if not path.exists():
        return {}
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CrossCheckError(f"{path}: not readable JSON ({error})") from None
    if not isinstance(info, dict):
        raise CrossCheckError(f"{path}: expected a JSON object")
    return info


def tolerances(folder: Path) -> dict[str, float]:
    """Per-signal RelTol of the case in ``folder``: ``crosscheck.json``'s ``"tolerances"`` (signal ->
    RelTol); a signal not named there takes the RelTol of ``_ref.opt``."""
    given = _case_info(folder).get("tolerances", {})
    if not isinstance(given, dict) or not all(isinstance(v, (int, float)) and v >= 0 for v in given.values()):
        raise CrossCheckError(f"{folder / 'crosscheck.json'}: \"tolerances\" must map signal names to RelTol >= 0")
    return {str(k): float(v) for k, v in given.items()}


def stored_cases(folder: Path) -> list[Case]:
    """Every case the reference ``folder`` holds, found from its files (not from this project's list):
    each folder under ``fmus/`` or ``systems/`` (at any depth) with one ``<Model>_ref.csv``. Its signals
    are the reference's columns; start values and description come from ``crosscheck.json`` when there
    is one (the fmi-cross-check layout itself has none: an FMU then starts from its start values)."""
    found = []
    for kind, sub in KIND_FOLDERS.items():
        base = Path(folder) / sub
        for ref in sorted(base.rglob("*_ref.csv")) if base.is_dir() else []:
            where = ref.parent
            refs = sorted(where.glob("*_ref.csv"))
            if len(refs) != 1:
                raise CrossCheckError(f"{where}: {len(refs)} *_ref.csv files; a case folder holds one")
            with open(ref, newline="") as f:
                header = [h.strip().strip('"') for h in f.readline().strip().split(",")]
            if not header or header[0] != "time":
                raise CrossCheckError(f"{ref}: the first column must be time (FMI cross-check rules)")
            info = _case_info(where)
            model = ref.name[: -len("_ref.csv")]
            found.append(Case(where.relative_to(base).as_posix(), kind, model, tuple(header[1:]),
                              str(info.get("description", f"{model} ({kind})")),
                              start_values=dict(info.get("start_values", {}))))
    return found
