"""The eight systems (and two mu-jump systems) on the FMI 3.0 FMUs: through the master (Jacobi and Gauss-Seidel), through the
command line, from the FMI 3.0 ``.ssp`` files, and ``validate``; and the FMI 3.0 cross-check references.

Expected values: the same system on the FMI 2.0 FMUs. Both variants run the same Python model
(fmus/abs_cosim_fmi.py and the cores), fed the same doubles in the same call order, so the results
are equal bit for bit - any difference is a bug of a face, the loader or the slave, not rounding.
The FMI 2.0 results themselves are checked against the stored references (test_crosscheck.py).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import registry

ROOT = Path(__file__).resolve().parents[2]

#: A child running every system on both FMI versions through cosim.run.simulate (both variants of
#: each FMU in one process: their script modules differ, the shared ones are identical); it prints,
#: per system and algorithm, whether the results are equal bit for bit, and their sizes.
SIMULATE_CHILD = r"""
import json, sys
import numpy as np
from cosim import registry
from cosim.build import fmu_folder
from cosim.run import simulate
from cosim.slave import exit_process
from cosim.ssp import read_system
from cosim.paths import SSP_SOURCES
build, names = sys.argv[1], sys.argv[2:]
out = {}
for name in names:
    for algorithm in ("jacobi", "gauss-seidel"):
        runs = []
        for fmi in (2, 3):
            with read_system(SSP_SOURCES / name, fmu_dir=fmu_folder(build, fmi)) as system:
                result = simulate(system, algorithm)
            assert not result.error, (name, fmi, result.error)
            runs.append(result.data)
        a, b = runs
        out[f"{name} {algorithm}"] = [a.dtype == b.dtype and all(np.array_equal(a[n], b[n]) for n in a.dtype.names),
                                      len(a), len(a.dtype.names)]
print(json.dumps(out))
exit_process(0)
"""


#: The paper's eight systems and a high->low and a low->high mu-jump system (with the RoadProfile FMU).
FMI3_SYSTEMS = [*registry.SYSTEMS, "gsmc-dry-snow-70kmh-known", "pid-snow-dry-40kmh-initial"]


def test_every_system_on_fmi3_equals_fmi2_with_both_algorithms(fmus, fmus3):
    result = subprocess.run([sys.executable, "-c", SIMULATE_CHILD, str(ROOT / "build"), *FMI3_SYSTEMS],
                            capture_output=True, text=True, cwd=ROOT, timeout=1800,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.splitlines()[-1])
    assert sorted(out) == sorted(f"{n} {a}" for n in FMI3_SYSTEMS for a in ("jacobi", "gauss-seidel"))
    for key, (equal, rows, columns) in out.items():
        # every run brakes to standstill: more than 1 s at 1 ms (1.3 s from 40 km/h, > 2 s from 70 km/h)
        assert equal and rows > 1000 and columns > 20, (key, rows, columns)


def test_abs_cosim_run_fmi3_writes_the_csv_of_the_fmi2_run(fmus, fmus3, tmp_path):
    """The command line with --fmi 3 (the FMUs of build/fmi3/fmus) and without: the same bytes."""
    csvs = []
    for fmi in ("2", "3"):
        csv = tmp_path / f"fmi{fmi}.csv"
        run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "gpid-velocity", "--fmi", fmi, "-o", str(csv),
                              "--algorithm", "gauss-seidel"], capture_output=True, text=True, cwd=ROOT, timeout=600,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert run.returncode == 0, run.stderr[-3000:]
        csvs.append(csv.read_bytes())
    assert csvs[0] == csvs[1] and csvs[0].count(b"\n") > 2000


def test_fmi3_with_a_system_file_is_refused_with_a_message(tmp_path):
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(ROOT / "ssp" / "pid-constant"), "--fmi", "3"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert run.returncode == 2 and "--fmi select a named system" in run.stderr, run.stderr


@pytest.fixture(scope="module")
def fmi3_ssps(fmus3):
    """The eight systems packed with the FMI 3.0 FMUs (what `abs-cosim build --fmi 3` writes)."""
    from cosim.ssp import pack

    folder = ROOT / "build" / "fmi3" / "ssp"
    return {name: pack(name, folder, fmu_dir=fmus3["AbsRig"].parent)[0] for name in registry.SYSTEMS}


def test_the_fmi3_ssp_files_hold_fmi3_fmus_and_pass_validate(fmi3_ssps):
    """SSP 1.0 with FMI 2.0 type names in the connectors (ecos reads only SSP 1.0; SSP 1.0 allows any
    FMU), FMI 3.0 FMUs inside; `abs-cosim validate` (schema, wiring, parameters) finds 0 problems."""
    import zipfile

    for path in fmi3_ssps.values():
        with zipfile.ZipFile(path) as z:
            ssd = z.read("SystemStructure.ssd").decode()
            assert 'version="1.0"' in ssd and "<ssc:Real" in ssd
            with z.open("resources/AbsRig.fmu") as f, zipfile.ZipFile(f) as fmu:
                assert b'fmiVersion="3.0"' in fmu.read("modelDescription.xml")
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", *map(str, fmi3_ssps.values())],
                         capture_output=True, text=True, cwd=ROOT, timeout=900,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert run.returncode == 0 and "0 problem(s) in 8 file(s)" in run.stdout, run.stdout[-3000:] + run.stderr[-2000:]


def test_a_system_read_from_its_fmi3_ssp_runs_like_the_template(fmi3_ssps, fmus3):
    from cosim.run import simulate
    from cosim.slave import FmuSlave  # noqa: F401  (the process loads FMUs: leave as cosim does)
    from cosim.ssp import read_system
    from cosim.paths import SSP_SOURCES

    import numpy as np

    with read_system(fmi3_ssps["smc-velocity"]) as system:
        packed = simulate(system, "jacobi").data
    with read_system(SSP_SOURCES / "smc-velocity", fmu_dir=fmus3["AbsRig"].parent) as system:
        template = simulate(system, "jacobi").data
    assert all(np.array_equal(packed[n], template[n]) for n in packed.dtype.names)


def test_the_fmi3_fmus_reproduce_the_fmi3_cross_check_references(fmus3):
    """`python -m cosim.checks.crosscheck check tests/data/crosscheck --fmi 3` in a fresh process (the
    FMUs run the code they bundle), and the references are those of FMI 2.0, byte for byte: the
    stored FMI 3.0 results are the FMI 2.0 ones because the two variants compute the same."""
    from cosim.checks.crosscheck import FMI3_LAYOUT, fmi_cases

    folder = ROOT / "tests" / "data" / "crosscheck"
    run = subprocess.run([sys.executable, "-m", "cosim.checks.crosscheck", "check", str(folder), "--fmi", "3",
                          "--fmus", str(fmus3["AbsRig"].parent)], capture_output=True, text=True, cwd=ROOT,
                         timeout=1200, env=dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1"))
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    cases = fmi_cases(3)
    assert cases and f"all {len(cases)} cases match" in run.stdout and f"({len(cases)} bit-identical)" in run.stdout
    for case in cases:
        for suffix in ("_ref.csv", "_in.csv", "_ref.opt"):
            three = folder / FMI3_LAYOUT / case.folder / f"{case.model}{suffix}"
            assert three.read_bytes() == (folder / case.folder / f"{case.model}{suffix}").read_bytes(), three
