"""The package as users get it: ``python -m build`` makes an sdist and a wheel; the wheel, installed
into a fresh venv in a temporary folder outside the repository, builds, runs, exports and validates
with nothing from the checkout.

Expected results: the run's CSV equals, byte for byte, the same run done from the checkout (same
sources, same FMU build fingerprint, so the same numbers); nothing is written into site-packages.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUN = ["run", "pid-constant", "--stop-time", "0.3", "--param", "plant.noise_power=0"]


def _env() -> dict[str, str]:
    """The caller's environment without anything that would point Python at the checkout (nor
    PYTHONDONTWRITEBYTECODE, which makes setuptools warn that it does not byte-compile)."""
    drop = ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONDONTWRITEBYTECODE")
    return {k: v for k, v in os.environ.items() if k not in drop}


def _run(cmd, cwd, timeout=900, both=False):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr if both else proc.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    # no --sdist/--wheel: the wheel is built from the sdist in a temporary folder, which proves the sdist
    # complete and keeps stale files of the checkout's build/ out of the wheel
    log = _run([sys.executable, "-m", "build", "--outdir", out, ROOT], cwd=ROOT, both=True)
    wheels, sdists = sorted(out.glob("*.whl")), sorted(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1, sorted(p.name for p in out.iterdir())
    return wheels[0], sdists[0], log


def test_the_build_prints_no_warning(dist):
    """setuptools used to warn that project.license as a table is deprecated (no builds after
    2027-02-18) and that cosim.fmu_sources.loader was missing from the packages."""
    warnings = [line for line in dist[2].splitlines() if "warning" in line.lower() or "deprecat" in line.lower()]
    assert warnings == []


def test_the_wheel_carries_the_license_as_its_metadata_says(dist):
    wheel = zipfile.ZipFile(dist[0])
    assert "abs_cosim-0.1.0.dist-info/licenses/LICENSE" in wheel.namelist()
    metadata = wheel.read("abs_cosim-0.1.0.dist-info/METADATA").decode()
    assert "License-Expression: MIT" in metadata.splitlines()
    assert wheel.read("abs_cosim-0.1.0.dist-info/licenses/LICENSE") == (ROOT / "LICENSE").read_bytes()


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory):
    """A fresh venv (no system site-packages) with the wheel and its dependencies."""
    venv = tmp_path_factory.mktemp("venv") / "env"
    _run([sys.executable, "-m", "venv", venv], cwd=venv.parent)
    _run([venv / "bin" / "python", "-m", "pip", "install", "-q", dist[0]], cwd=venv.parent)
    return venv


def test_wheel_and_sdist_carry_the_fmu_sources_and_the_ssp_templates(dist):
    wheel, sdist, _ = dist
    names = zipfile.ZipFile(wheel).namelist()
    assert "cosim/fmu_sources/abs_cosim_fmi.py" in names and "cosim/fmu_sources/AbsRig.py" in names
    loader = sorted(p.name for p in (ROOT / "fmus" / "loader").iterdir() if p.is_file())
    assert [n for n in loader if f"cosim/fmu_sources/loader/{n}" not in names] == [], "the loader's whole folder"
    assert "cosim/ssp_templates/gsmc-constant/SystemStructure.ssd" in names
    assert "cosim/ssp_templates/gsmc-constant/resources/controller.ssv" in names
    assert "cosim/engines/core_loop.py" in names and "cosim/report/__init__.py" in names
    assert "cosim/report/templates/summary.md" in names, "the report's text"
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "build/"))]
    with tarfile.open(sdist) as tar:
        members = {m.split("/", 1)[1] for m in tar.getnames() if "/" in m}
    assert {"fmus/AbsRig.py", "fmus/loader/interpreter.c", "ssp/pid-velocity/SystemStructure.ssd",
            "pyproject.toml"} <= members


def test_installed_wheel_builds_runs_exports_and_validates_outside_the_repository(installed, tmp_path):
    exe = installed / "bin" / "abs-cosim"
    site = next((installed / "lib").glob("python3*/site-packages"))
    before = sorted(str(p.relative_to(site)) for p in site.rglob("*") if "__pycache__" not in p.parts)
    work = tmp_path / "work"
    work.mkdir()

    from plant.version import __version__
    assert _run([exe, "--version"], work).strip() == f"abs-cosim {__version__}"
    out = _run([exe, "build", "-o", "out"], work)
    assert out.count("built: ") == 7 and out.count("packed: ") == 40      # the paper's 8 + 32 mu-jump systems
    assert sorted(p.name for p in (work / "out" / "fmus").glob("*.fmu")) == sorted(
        f"{n}.fmu" for n in ("AbsRig", "SlipReference", "PidController", "GrayPidController",
                             "SmcController", "GraySmcController", "RoadProfile"))
    _run([exe, *RUN, "-o", "wheel.csv"], work)
    _run([exe, "export", "pid-velocity", "-o", "closed_loop.fmu"], work)
    report = _run([exe, "validate", "out/fmus/AbsRig.fmu", "out/ssp/gsmc-constant.ssp", "closed_loop.fmu"], work)
    assert "0 problem(s) in 3 file(s)" in report

    # the same run from the checkout gives the same bytes
    checkout = tmp_path / "checkout"
    checkout.mkdir()
    env = dict(_env(), PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "cosim.cli", *RUN, "-o", "checkout.csv"], cwd=checkout, env=env,
                   check=True, capture_output=True, timeout=600)
    assert (work / "wheel.csv").read_bytes() == (checkout / "checkout.csv").read_bytes()

    after = sorted(str(p.relative_to(site)) for p in site.rglob("*") if "__pycache__" not in p.parts)
    assert after == before, "the commands wrote into site-packages"
    assert (work / "build" / "fmus").is_dir()      # run and export built their FMUs under the current directory
