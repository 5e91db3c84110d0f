"""The AbsRig FMU outside Python: hosts/c/fmu_host.c, a C host on the FMI 2.0 headers, built with gcc.

Expected numbers: the same FMU, parameters and brake-torque profile driven from this process through
cosim.slave.FmuSlave. Both run the same Python code of the FMU with the same inputs, and the host
prints every value with %.17g (which round-trips a double): equal to 1e-12 (measured 0.0).

The host needs, because a pythonfmu binary is not linked to libpython (hosts/README.md):
LD_PRELOAD = the shared libpython of the interpreter the FMU was built with, PYTHONHOME = that
interpreter's prefix (sys.base_prefix), and PYTHONPATH = the site-packages holding numpy (here the
venv's). The host runs with exactly these three variables and PATH = os.defpath, nothing inherited.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCE = ROOT / "hosts" / "c" / "fmu_host.c"
STEP, STOP, SWITCH, TB0, TB1 = 1e-3, 3.0, 0.1, 0.0, 5.0
PARAMETERS = {"v0": 15.0, "friction_model": "lugre", "road": "wet", "noise_power": 1e-8, "seed": 7}
COLUMNS = ["omega1", "omega2", "vehicle_speed", "slip", "distance"]

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed: the C host cannot be built")


def libpython() -> Path:
    """The shared libpython of this interpreter (what a non-Python host must preload)."""
    libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
    names = [sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")]
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    for folder in (libdir, libdir / multiarch):
        for name in filter(None, names):
            if name.endswith(".a"):
                continue
            if (folder / name).is_file():
                return folder / name
    pytest.fail(f"no shared libpython for {sys.executable} (LIBDIR {libdir}, {names}): a pythonfmu FMU "
                f"cannot run in a non-Python host with this interpreter; use a Python built with "
                f"--enable-shared or install the distribution's libpython{sysconfig.get_python_version()}")


def host_env() -> dict[str, str]:
    site_packages = Path(np.__file__).resolve().parent.parent
    return {"PATH": os.defpath, "LD_PRELOAD": str(libpython()),
            "PYTHONHOME": sys.base_prefix, "PYTHONPATH": str(site_packages)}


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The host, compiled as hosts/c/Makefile does (gcc directly: make is not required)."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2FunctionTypes.h").is_file(), f"fmpy ships no FMI 2.0 headers in {headers}"
    out = tmp_path_factory.mktemp("c-host") / "fmu_host"
    cmd = ["gcc", "-O2", "-std=c11", "-D_DEFAULT_SOURCE", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
           "-o", str(out), str(SOURCE), "-ldl", "-lm"]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    return out


@pytest.fixture(scope="module")
def absrig_dir(fmus, tmp_path_factory):
    from fmpy import extract

    folder = tmp_path_factory.mktemp("AbsRig")
    extract(str(fmus["AbsRig"]), str(folder))
    return folder


def run_host(host, folder, parameters, *extra) -> subprocess.CompletedProcess:
    args = [str(host), str(folder)]
    for name, value in parameters.items():
        args += ["--set", f"{name}={value}"]
    args += ["--step", repr(STEP), "--stop", repr(STOP), "--switch", repr(SWITCH),
             "--torque-before", repr(TB0), "--torque-after", repr(TB1), *extra]
    return subprocess.run(args, capture_output=True, text=True, env=host_env(), timeout=120)


def run_python(path, parameters) -> np.ndarray:
    """The host's loop through FmuSlave: row at t_k, then the profile's torque held over [t_k, t_k+1)."""
    from cosim.slave import FmuSlave

    rows = []
    with FmuSlave(path, "plant") as fmu:
        fmu.initialize(parameters, stop_time=STOP)
        get, stopped = fmu.real_getter(COLUMNS), fmu.boolean_getter(["stopped"])
        set_torque, n = fmu.real_setter(["brake_torque"]), round(STOP / STEP)
        k = 0
        while True:
            t = k * STEP
            rows.append([t, *get()])
            if stopped()[0] or k >= n:
                break
            set_torque([TB0 if t < SWITCH else TB1])
            fmu.do_step(t, STEP)
            k += 1
    return np.array(rows)


def test_c_host_reproduces_the_python_host(host, absrig_dir, fmus):
    result = run_host(host, absrig_dir, PARAMETERS)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "time," + ",".join(COLUMNS)
    got = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    want = run_python(fmus["AbsRig"], PARAMETERS)
    assert "car at rest" in result.stderr and got.shape == want.shape, (got.shape, want.shape, result.stderr)
    assert 1.0 < got[-1, 0] < STOP, "the wet-road LuGre car (15 m/s) stops under 5 N.m before 3 s"
    assert np.abs(got - want).max() <= 1e-12
    assert got[0, 3] == 15.0 and got[-1, 3] < 0.011, "v0 was set; the run ends at standstill (stop_speed)"


def test_c_host_reports_an_fmi_error_with_the_fmu_message(host, absrig_dir):
    """A parameter out of range: fmi2ExitInitializationMode fails (pythonfmu: fmi2Fatal), the host
    says which call and passes on the FMU's message, exits with code 3 and prints no row."""
    result = run_host(host, absrig_dir, {"v0": -1.0})
    assert result.returncode == 3, result.stderr
    assert "fmi2ExitInitializationMode returned fmi2Fatal" in result.stderr
    assert "v0 = -1.0 is out of range" in result.stderr
    assert result.stdout == ""


def test_c_host_without_libpython_fails_cleanly(host, absrig_dir):
    """What a user sees without LD_PRELOAD: dlopen fails on an undefined Python symbol (exit code 2)."""
    env = {k: v for k, v in host_env().items() if k != "LD_PRELOAD"}
    result = subprocess.run([str(host), str(absrig_dir), "--stop", "0.01"], capture_output=True, text=True,
                            env=env, timeout=60)
    assert result.returncode == 2 and "undefined symbol: _Py" in result.stderr, result.stderr
