"""The FMU side of the reliability table (docs/RELIABILITY.md; :mod:`cosim.checks.reliability` runs it):
the FMI call contract, memory over instantiate/free, the FMI 3.0 functions the FMUs do not offer, and
the loader's search for a Python (a hanging ``python3`` wrapper, a Python without numpy under PEP 668).

Each case runs the child of its test (tests/fmu/test_fmu_call_contract.py, test_fmu_memory.py,
test_fmi3.py; the C host of tests/external/test_c_host.py), so the table and the tests try the same
thing; rows are ``(family, case, tries, what happened, as expected)``.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from .. import registry

ROOT = Path.cwd()
FAMILY = "FMU calls"


def _child_source(test: str, name: str) -> str:
    """The child script ``name = [PRELUDE + ]r\"\"\"...\"\"\"`` of tests/fmu/``test``."""
    source = (ROOT / "tests" / "fmu" / test).read_text()
    match = re.search(rf'^{name} = (PRELUDE \+ )?r"""(.*?)"""', source, re.S | re.M)
    if match is None:
        raise RuntimeError(f"tests/fmu/{test} has no child script {name}")
    return (_child_source(test, "PRELUDE") if match.group(1) else "") + match.group(2)


def _run(code: str, *args, timeout=1800) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def _fmus(fmi: int) -> list[Path]:
    from ..build import build_all, fmu_folder

    return build_all(fmu_folder(ROOT / "build", fmi), fmi=fmi)


def call_contract() -> list[tuple]:
    """Calls out of order on every FMU of each FMI version: Error with a message, instance usable."""
    rows = []
    for fmi in (2, 3):
        p = _run(_child_source("test_fmu_call_contract.py", "CHILD"), str(fmi), *_fmus(fmi))
        if p.returncode:
            rows.append((FAMILY, f"FMI {fmi}.0: calls out of order", 0, f"child ended with {p.returncode}", False))
            continue
        out = json.loads(p.stdout.strip().splitlines()[-1])
        cases = [(case, v) for r in out.values() for case, v in r.items()]
        refused = [v for case, v in cases if case not in ("then initialized, a step", "the instance still steps")]
        errors = sum(1 for v in refused if (v[1] if len(v) == 3 else v[0]) == 3 and v[-1])
        usable = sum(1 for case, v in cases if case == "the instance still steps" and v[0] == 0)
        rows.append((FAMILY, f"FMI {fmi}.0: a step before initialization, a state freed twice, another instance's "
                     "or a freed state set, unknown and mistyped value references, an output or a fixed "
                     f"parameter set in Step Mode ({len(registry.FMU_NAMES)} FMUs)", len(refused),
                     f"refused with fmi{fmi}Error and a message: {errors} of {len(refused)}; the instance steps on "
                     f"afterwards: {usable} of {len(out)}", errors == len(refused) and usable == len(out)))
    return rows


def memory(cycles: int = 1000) -> list[tuple]:
    """Instantiate/free cycles of each FMU in one process: the growth of the resident set."""
    code = _child_source("test_fmu_memory.py", "CHILD")
    rows = []
    for fmi in (2, 3):
        growth = {}
        for path in _fmus(fmi):
            p = _run(code, path, str(fmi), "50", str(cycles))
            out = json.loads(p.stdout.strip().splitlines()[-1]) if p.returncode == 0 else None
            growth[path.stem] = out["after"] - out["before"] if out else float("inf")
        worst = max(growth, key=lambda k: growth[k])
        rows.append((FAMILY, f"FMI {fmi}.0: {cycles} instantiate/free cycles of each FMU in one process",
                     cycles * len(growth), f"resident set growth per FMU {min(growth.values()):.2f} to "
                     f"{growth[worst]:.2f} MB ({worst}); limit 5 MB", growth[worst] < 5.0))
    return rows


def unsupported_fmi3() -> list[tuple]:
    """FMI 3.0 functions pythonfmu3 does not implement (it would abort the host): Error with a message."""
    fmu = next(p for p in _fmus(3) if p.stem == "AbsRig")
    with tempfile.TemporaryDirectory(prefix="abs-cosim-reliability-") as tmp:
        p = _run(_child_source("test_fmi3.py", "UNSUPPORTED_CHILD"), fmu, Path(tmp) / "AbsRig")
    if p.returncode:
        return [(FAMILY, "FMI 3.0 functions the FMUs do not offer", 0, f"host ended with {p.returncode}", False)]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    after = out.pop("after")
    good = sum(1 for status, message in out.values() if status == 3 and "is not supported" in message)
    return [(FAMILY, "FMI 3.0 functions the FMUs do not offer (clocks, Float32, Int64, Binary, event and "
             "configuration mode, serialised states, dependencies, adjoint derivatives, Scheduled Execution)",
             len(out), f"fmi3Error with a message: {good} of {len(out)}; the host lives and steps on (t = {after})",
             good == len(out) and after == 1e-3)]


def _c_host(work: Path) -> Path | None:
    import fmpy

    if not shutil.which("gcc"):
        return None
    out = work / "fmu_host"
    sources = [ROOT / "hosts" / "c" / n for n in ("fmu_host.c", "fmi2_backend.c", "fmi3_backend.c")]
    subprocess.run(["gcc", "-O2", "-std=c11", "-D_DEFAULT_SOURCE", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    "-o", str(out), *map(str, sources), "-ldl", "-lm"], check=True, capture_output=True)
    return out


def _unzipped_without_build_python(work: Path) -> Path:
    """The FMI 2.0 plant unzipped, its recorded build interpreter gone (an FMU on another machine)."""
    fmu = next(p for p in _fmus(2) if p.stem == "AbsRig")
    folder = work / "AbsRig"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    (folder / "resources" / "abs_cosim_python.txt").write_text(str(work / "gone" / "python3") + "\n")
    return folder


def probe() -> list[tuple]:
    """The loader's search for a Python from a C host without Python, in a clean environment."""
    with tempfile.TemporaryDirectory(prefix="abs-cosim-reliability-") as tmp:
        work = Path(tmp)
        host = _c_host(work)
        if host is None:
            return [(FAMILY, "the loader's Python search (C host)", 0, "no gcc: not tried", False)]
        folder = _unzipped_without_build_python(work)
        bindir = work / "bin"
        bindir.mkdir()
        marker = f"7{os.getpid()}.25"
        (bindir / "python3").write_text(f"#!/bin/sh\nsleep {marker}\nexit 0\n")
        (bindir / "python3").chmod(0o755)
        env = {"PATH": f"{bindir}:/usr/bin:/bin", "ABS_COSIM_PROBE_TIMEOUT": "2"}
        p = subprocess.run([str(host), str(folder), "--stop", "0.01"], capture_output=True, text=True, env=env,
                           timeout=300)
        left = subprocess.run(["pgrep", "-f", f"sleep {marker}"], capture_output=True, text=True).stdout.split()
        for pid in left:
            os.kill(int(pid), 9)       # only what this case started
        named = all(w in p.stderr for w in ("the interpreter that built the FMU", "python3 on PATH", "no answer within 2 s"))
        rows = [(FAMILY, "a python3 on PATH that does not exec and hangs (ABS_COSIM_PROBE_TIMEOUT=2)", 1,
                 f"exit {p.returncode}; processes left running: {len(left)}; every candidate named with its reason: "
                 f"{named}", not left and named)]
        debian = Path("/usr/bin/python3")
        if debian.exists() and subprocess.run([str(debian), "-c", "import numpy"], capture_output=True).returncode:
            q = subprocess.run([str(host), str(folder), "--stop", "0.01"], capture_output=True, text=True,
                               env={"PATH": "/usr/bin:/bin", "ABS_COSIM_PYTHON": str(debian)}, timeout=300)
            advice = "apt install python3-numpy" in q.stderr and "externally managed" in q.stderr
            rows.append((FAMILY, "ABS_COSIM_PYTHON = Debian 12's python3 without numpy (PEP 668)", 1,
                         f"exit {q.returncode}; advice that works there (apt or a venv, not pip): {advice}",
                         q.returncode == 3 and advice and "-m pip install numpy" not in q.stderr))
    return rows


def fmu_rows() -> list[tuple]:
    """Every FMU-side row of the reliability table."""
    return call_contract() + unsupported_fmi3() + memory() + probe()
