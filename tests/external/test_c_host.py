"""The six FMUs outside Python: hosts/c/fmu_host.c, a C host on the FMI 2.0 and 3.0 headers, built with gcc
WITHOUT libpython and run with a clean environment (PATH=/usr/bin:/bin and nothing else, as
`env -i PATH=/usr/bin:/bin` does). The FMUs' loader (fmus/loader/) finds the Python
that built them (recorded in the FMU) and starts it.

Expected numbers: the same FMU, parameters and inputs driven from this process through
cosim.slave.FmuSlave, in the same FMI call order (get the outputs, set the inputs, step). Both run the
same Python code of the FMU on the same numbers (the host prints %.17g, which round-trips a double,
and reads its inputs from a CSV written with repr), so the results are equal bit for bit.

The loader's failure messages are checked here too, through this host: a named interpreter without
numpy, a named interpreter that does not exist, every form of file: URI, and calls after fmi2Fatal.
"""
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [ROOT / "hosts" / "c" / name for name in ("fmu_host.c", "fmi2_backend.c", "fmi3_backend.c")]
STEP, STOP, SWITCH, TB0, TB1 = 1e-3, 3.0, 0.1, 0.0, 5.0
#: the choices by their codes: a C host sets the FMI Integer itself (lugre 1, wet 1; plant.parameters)
PARAMETERS = {"v0": 15.0, "friction_model": 1, "road": 1, "noise_power": 1e-8, "seed": 7}
COLUMNS = ["omega1", "omega2", "vehicle_speed", "slip", "distance"]
#: the clean environment of every host run
CLEAN = {"PATH": "/usr/bin:/bin"}
DEBIAN_PYTHON = Path("/usr/bin/python3")

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed: the C host cannot be built")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The host, compiled as hosts/c/Makefile does (gcc directly: make is not required), no -lpython."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2FunctionTypes.h").is_file(), f"fmpy ships no FMI 2.0 headers in {headers}"
    out = tmp_path_factory.mktemp("c-host") / "fmu_host"
    cmd = ["gcc", "-O2", "-std=c11", "-D_DEFAULT_SOURCE", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
           "-o", str(out), *map(str, SOURCES), "-ldl", "-lm"]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    needed = subprocess.run(["ldd", str(out)], capture_output=True, text=True).stdout
    assert "libpython" not in needed, needed
    return out


def _unzip(fmus, tmp_path_factory) -> dict:
    from fmpy import extract

    folders = {}
    for name, path in fmus.items():
        folders[name] = tmp_path_factory.mktemp(name)
        extract(str(path), str(folders[name]))
    return folders


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    """Name -> folder of each FMU, unzipped."""
    return _unzip(fmus, tmp_path_factory)


@pytest.fixture(scope="module")
def unzipped3(fmus3, tmp_path_factory):
    """Name -> folder of each FMI 3.0 FMU, unzipped."""
    return _unzip(fmus3, tmp_path_factory)


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def variant(request, fmus, unzipped, fmus3, unzipped3):
    """(built FMUs, unzipped FMUs) of one FMI version: the host runs both."""
    return (fmus, unzipped) if request.param == 2 else (fmus3, unzipped3)


def run_host(host, folder, parameters=None, *extra, env=None) -> subprocess.CompletedProcess:
    args = [str(host), str(folder)]
    for name, value in (parameters or {}).items():
        args += ["--set", f"{name}={value}"]
    return subprocess.run([*args, *extra], capture_output=True, text=True, env=env or CLEAN, timeout=300)


def profile_args():
    return ["--step", repr(STEP), "--stop", repr(STOP), "--switch", repr(SWITCH),
            "--torque-before", repr(TB0), "--torque-after", repr(TB1)]


def table(result) -> tuple[list[str], np.ndarray]:
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    return lines[0].split(","), np.array([[float(x) for x in line.split(",")] for line in lines[1:]])


def run_python_plant(path, parameters) -> np.ndarray:
    """The host's loop through FmuSlave: row at t_k, then the profile's torque held over [t_k, t_k+1)."""
    from cosim.slave import FmuSlave

    rows = []
    with FmuSlave(path, "plant") as fmu:
        fmu.initialize(parameters, stop_time=STOP)
        get, stopped = fmu.getter("Real", COLUMNS), fmu.getter("Boolean", ["stopped"])
        set_torque, n = fmu.setter("Real", ["brake_torque"]), round(STOP / STEP)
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


def test_c_host_runs_the_plant_without_python_and_reproduces_the_python_host(host, variant):
    fmus, unzipped = variant
    result = run_host(host, unzipped["AbsRig"], PARAMETERS, *profile_args())
    header, got = table(result)
    assert header == ["time", *COLUMNS]
    want = run_python_plant(fmus["AbsRig"], PARAMETERS)
    assert "car at rest" in result.stderr and got.shape == want.shape, (got.shape, want.shape, result.stderr)
    assert 1.0 < got[-1, 0] < STOP, "the wet-road LuGre car (15 m/s) stops under 5 N.m before 3 s"
    assert np.array_equal(got, want), np.abs(got - want).max()
    assert got[0, 3] == 15.0 and got[-1, 3] < 0.011, "v0 was set; the run ends at standstill (stop_speed)"


def input_profile(name: str, k: int) -> float:
    """A synthetic braking manoeuvre (1 s): speed falling from 19.4 m/s, slip rising then oscillating."""
    t = k * STEP
    speed = 19.4 - 8.0 * t
    slip = min(0.25, 2.0 * t) + 0.03 * math.sin(40.0 * t)
    omega2 = speed / 0.0995
    return {"vehicle_speed": speed, "slip": slip, "slip_ref": 0.2 + 0.01 * math.sin(5.0 * t),
            "omega2": omega2, "omega1": omega2 * (1.0 - slip), "road_factor": 1.0,
            "distance": 19.4 * t - 4.0 * t * t}[name]


#: parameters of the table runs: the reference in its velocity mode (its constant mode ignores the input)
TABLE_PARAMETERS = {"SlipReference": {"mode": 1},            # velocity, by its code
                    # dry, then ice (code 3) ramped in from 5 m to 9 m: the car covers 15.4 m in the 1 s
                    "RoadProfile": {"segments": 2, "surface_2": 3, "start_2": 5.0, "ramp_2": 4.0}}


def run_python_table(path, inputs, outputs, rows, parameters) -> np.ndarray:
    """The host's --inputs loop through FmuSlave: outputs at t_k, then row k's inputs over [t_k, t_k+1)."""
    from cosim.slave import FmuSlave

    out = []
    with FmuSlave(path, "fmu") as fmu:
        fmu.initialize(parameters, stop_time=STOP)
        kinds = {name: fmu.variable(name).type for name in outputs}
        reals = [n for n in outputs if kinds[n] == "Real"]
        bools = [n for n in outputs if kinds[n] == "Boolean"]
        get_real, get_bool = fmu.getter("Real", reals), fmu.getter("Boolean", bools) if bools else (lambda: [])
        set_inputs = fmu.setter("Real", inputs)
        for k in range(len(rows)):
            values = dict(zip(reals, get_real())) | dict(zip(bools, get_bool()))
            out.append([k * STEP, *[float(values[n]) for n in outputs]])
            if k == len(rows) - 1:
                break
            set_inputs(rows[k])
            fmu.do_step(k * STEP, STEP)
    return np.array(out)


@pytest.mark.parametrize("name", ["SlipReference", "PidController", "GrayPidController", "SmcController",
                                  "GraySmcController", "RoadProfile"])
def test_c_host_drives_each_controller_fmu_from_a_csv_like_the_python_host(host, variant, name, tmp_path):
    from cosim.slave import FmuSlave

    fmus, unzipped = variant
    with FmuSlave(fmus[name], "probe") as probe:
        inputs = probe.names("input")
        outputs = [n for n in probe.names("output") if probe.variable(n).type in ("Real", "Boolean")]
    assert inputs and outputs, (inputs, outputs)
    n_rows = round(1.0 / STEP) + 1
    rows = [[input_profile(n, k) for n in inputs] for k in range(n_rows)]
    csv = tmp_path / "inputs.csv"
    csv.write_text("time," + ",".join(inputs) + "\n" +
                   "".join(repr(k * STEP) + "," + ",".join(map(repr, row)) + "\n" for k, row in enumerate(rows)))
    result = run_host(host, unzipped[name], TABLE_PARAMETERS.get(name), "--inputs", str(csv), "--outputs", ",".join(outputs),
                      "--step", repr(STEP), "--stop", repr(STOP))
    header, got = table(result)
    assert header == ["time", *outputs] and got.shape == (n_rows, 1 + len(outputs)), (header, got.shape)
    want = run_python_table(fmus[name], inputs, outputs, rows, TABLE_PARAMETERS.get(name, {}))
    assert np.array_equal(got, want), np.abs(got - want).max()
    assert np.ptp(got[:, 1]) > 0, f"{name}'s first output {outputs[0]} never moved: the inputs did not reach it"


def test_c_host_reports_an_fmi_error_with_the_fmu_message(host, unzipped):
    """A parameter out of range: fmi2ExitInitializationMode fails (pythonfmu: fmi2Fatal), the host
    says which call and passes on the FMU's message, exits with code 3 and prints no row."""
    result = run_host(host, unzipped["AbsRig"], {"v0": -1.0}, *profile_args())
    assert result.returncode == 3, result.stderr
    assert "fmi2ExitInitializationMode returned fmi2Fatal" in result.stderr
    assert "v0 = -1.0 is out of range" in result.stderr
    assert result.stdout == ""


def test_after_fmi2fatal_no_call_reaches_pythonfmu(host, unzipped):
    """After fmi2Fatal the host calls fmi2GetReal, fmi2DoStep and fmi2FreeInstance anyway: the loader
    refuses the calls with fmi2Error (logged) and frees nothing; the host ends normally (exit 3, no
    crash: without the guard pythonfmu would release its Python objects a second time)."""
    result = run_host(host, unzipped["AbsRig"], {"v0": -1.0}, "--probe-after-fatal", *profile_args())
    assert result.returncode == 3, result.stderr
    assert "after fmi2Fatal: fmi2GetReal -> fmi2Error" in result.stderr
    assert "after fmi2Fatal: fmi2DoStep -> fmi2Error" in result.stderr
    assert "after fmi2Fatal: fmi2FreeInstance returned" in result.stderr
    assert "fmi2GetReal refused: an earlier call of this instance returned fmi2Fatal" in result.stderr


def test_after_fmi3fatal_no_call_reaches_pythonfmu3(host, unzipped3):
    """The same for FMI 3.0: pythonfmu3 also releases its Python objects when it reports fmi3Fatal."""
    result = run_host(host, unzipped3["AbsRig"], {"v0": -1.0}, "--probe-after-fatal", *profile_args())
    assert result.returncode == 3, result.stderr
    assert "fmi3ExitInitializationMode returned fmi3Fatal" in result.stderr
    assert "v0 = -1.0 is out of range" in result.stderr
    assert "after fmi3Fatal: fmi3GetFloat64 -> fmi3Error" in result.stderr
    assert "after fmi3Fatal: fmi3DoStep -> fmi3Error" in result.stderr
    assert "after fmi3Fatal: fmi3FreeInstance returned" in result.stderr
    assert "fmi3GetFloat64 refused (plant): an earlier call of this instance returned fmi3Fatal" in result.stderr


@pytest.mark.skipif(not DEBIAN_PYTHON.exists(), reason="no /usr/bin/python3")
def test_a_python_without_numpy_is_named_with_the_command_that_fixes_it(host, unzipped):
    check = subprocess.run([str(DEBIAN_PYTHON), "-c", "import numpy"], capture_output=True)
    if check.returncode == 0:
        pytest.skip(f"{DEBIAN_PYTHON} has numpy here")
    env = dict(CLEAN, ABS_COSIM_PYTHON=str(DEBIAN_PYTHON))
    result = run_host(host, unzipped["AbsRig"], None, "--stop", "0.01", env=env)
    assert result.returncode == 3 and "fmi2Instantiate returned NULL" in result.stderr, result.stderr
    assert "[fmi2Error] [logStatusError] fmi2Instantiate failed: numpy is not importable in the Python " \
           f"{DEBIAN_PYTHON} (ModuleNotFoundError: No module named 'numpy')" in result.stderr, result.stderr
    # Debian 12's Python is externally managed (PEP 668): `pip install numpy` fails there, so the advice is
    # what works - the distribution's package, or a venv named by ABS_COSIM_PYTHON
    assert f"{DEBIAN_PYTHON} is externally managed (PEP 668)" in result.stderr, result.stderr
    assert "apt install python3-numpy" in result.stderr and "ABS_COSIM_PYTHON=" in result.stderr
    assert "-m pip install numpy" not in result.stderr


#: How each FMI version's loader begins the message when it finds no Python.
NO_PYTHON = {2: "fmi2Instantiate failed: no Python found",
             3: "fmi3InstantiateCoSimulation failed (plant): no Python found"}


def test_no_python_found_lists_what_was_tried(host, variant, tmp_path, request):
    _, unzipped = variant
    missing = tmp_path / "no" / "python3"
    result = run_host(host, unzipped["AbsRig"], None, "--stop", "0.01",
                      env=dict(CLEAN, ABS_COSIM_PYTHON=str(missing)))
    assert result.returncode == 3, result.stderr
    assert NO_PYTHON[request.node.callspec.params["variant"]] in result.stderr
    assert f"ABS_COSIM_PYTHON {missing}: No such file or directory" in result.stderr


def _without_the_build_interpreter(unzipped, tmp_path) -> Path:
    """A copy of the unzipped plant whose recorded build interpreter no longer exists (an FMU taken to
    another machine), so that the loader goes on to python3 on PATH and the sonames."""
    folder = tmp_path / "AbsRig"
    shutil.copytree(unzipped["AbsRig"], folder)
    (folder / "resources" / "abs_cosim_python.txt").write_text(str(tmp_path / "gone" / "python3") + "\n")
    return folder


def test_a_python3_wrapper_that_hangs_is_stopped_with_everything_it_started(host, unzipped, tmp_path):
    """A `python3` on PATH that does not exec (a shell script running a child and waiting): at the probe
    timeout the loader kills the candidate's whole process group - the script and its child - and goes on
    to the next candidate; the message names every candidate tried and why it was rejected. Before, only
    the script was killed (its child ran on) and the message named only the last candidate."""
    marker = f"{os.getpid()}.{abs(hash(str(tmp_path))) % 10**6}"          # a unique sleep length
    bindir = tmp_path / "bin"
    bindir.mkdir()
    wrapper = bindir / "python3"
    wrapper.write_text(f"#!/bin/sh\nsleep 6{marker}\nexit 0\n")    # not `exec`: sleep is a child of sh
    wrapper.chmod(0o755)
    folder = _without_the_build_interpreter(unzipped, tmp_path)
    env = dict(CLEAN, PATH=f"{bindir}:/usr/bin:/bin", ABS_COSIM_PROBE_TIMEOUT="2")
    try:
        result = run_host(host, folder, None, "--stop", "0.01", env=env)
        left = subprocess.run(["pgrep", "-f", f"sleep 6{marker}"], capture_output=True, text=True).stdout.split()
    finally:
        for pid in subprocess.run(["pgrep", "-f", f"sleep 6{marker}"], capture_output=True, text=True).stdout.split():
            os.kill(int(pid), 9)         # only what this test started, if the loader left it running
    assert left == [], f"the wrapper's child still runs after the probe timeout: {left}"
    text = result.stderr
    assert f"python3 on PATH: {wrapper}: no answer within 2 s" in text, text
    assert f"the interpreter that built the FMU {tmp_path / 'gone' / 'python3'}: No such file or directory" in text, text
    assert "soname libpython3." in text, text        # the next candidates, after the wrapper
    if result.returncode == 0:       # a soname with numpy took over: the run went on
        assert "car at rest" in text or "stop time" in text
    else:
        assert "fmi2Instantiate failed:" in text and "; tried:" in text, text


def test_a_python_without_numpy_found_on_path_is_named_with_every_other_candidate(host, unzipped, tmp_path):
    """The loader tries the recorded interpreter (gone), python3 on PATH (Debian's, no numpy) and stops
    there (numpy is checked before the sonames): the message has the numpy advice and every candidate."""
    if not DEBIAN_PYTHON.exists() or subprocess.run([str(DEBIAN_PYTHON), "-c", "import numpy"],
                                                    capture_output=True).returncode == 0:
        pytest.skip(f"needs {DEBIAN_PYTHON} without numpy")
    folder = _without_the_build_interpreter(unzipped, tmp_path)
    result = run_host(host, folder, None, "--stop", "0.01")
    assert result.returncode == 3, result.stderr
    text = result.stderr
    assert f"numpy is not importable in the Python {DEBIAN_PYTHON}" in text and "; tried:" in text, text
    assert f"the interpreter that built the FMU {tmp_path / 'gone' / 'python3'}: No such file or directory" in text
    assert f"python3 on PATH: {DEBIAN_PYTHON} (Python 3." in text and "numpy not importable" in text, text


def test_abs_cosim_python_may_name_a_libpython(host, unzipped):
    """ABS_COSIM_PYTHON = the build interpreter's shared libpython: found, but that library alone does
    not know the venv, so numpy is only there when the base installation has it (here: not): the
    message names the Python's interpreter and the fix."""
    import sysconfig
    import sys

    lib = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("INSTSONAME") or "")
    if not lib.is_file():
        pytest.skip(f"{sys.executable} has no shared libpython")
    result = run_host(host, unzipped["AbsRig"], None, "--stop", "0.01", env=dict(CLEAN, ABS_COSIM_PYTHON=str(lib)))
    base_has_numpy = subprocess.run([str(Path(sys.base_prefix) / "bin" / "python3"), "-c", "import numpy"],
                                    capture_output=True).returncode == 0
    if base_has_numpy:
        assert result.returncode == 0, result.stderr
    else:
        assert result.returncode == 3, result.stderr
        assert f"loaded from {lib}" in result.stderr and "-m pip install numpy" in result.stderr, result.stderr


@pytest.mark.parametrize("form", ["file:///{p}", "file:/{p}", "file://localhost/{p}", "file://LOCALHOST/{p}",
                                  "FILE:///{p}", "percent-encoded"])
def test_every_file_uri_form_reaches_the_fmu(host, unzipped, form):
    """pythonfmu 0.7.0 alone segfaults on file:/p and file://localhost/p; the loader decodes them all."""
    from urllib.parse import quote

    resources = (unzipped["AbsRig"] / "resources").resolve()
    if form == "percent-encoded":
        # every byte of every path segment escaped (the separators stay: %2F would be data, not a "/")
        uri = "file://" + "/".join("".join(f"%{b:02X}" for b in part.encode()) for part in str(resources).split("/"))
    else:
        uri = form.format(p=quote(str(resources).lstrip("/")))
    result = run_host(host, unzipped["AbsRig"], {"v0": 12.0}, "--resource-uri", uri, "--stop", "0.01")
    header, got = table(result)
    assert got.shape == (11, 6) and got[0, 3] == 12.0, (uri, result.stderr)


def test_a_remote_or_malformed_uri_is_refused_with_a_message(host, unzipped):
    for uri, why in [("file://example.org/tmp/x", "names the host 'example.org'"),
                     ("http://localhost/x", "is not a file URI"),
                     ("file:///tmp/%zz/x", "invalid percent escape")]:
        result = run_host(host, unzipped["AbsRig"], None, "--resource-uri", uri, "--stop", "0.01")
        assert result.returncode == 3 and why in result.stderr, (uri, result.stderr)


def test_an_fmu_under_a_non_ascii_folder_loads(host, fmus, tmp_path):
    """fmpy and this host hand pythonfmu a percent-encoded URI for such a folder (RFC 8089), which
    pythonfmu 0.7.0 cannot decode; the loader decodes it to the UTF-8 path."""
    from fmpy import extract

    folder = tmp_path / "Bremsprüfstand ü€ 試験" / "AbsRig"
    folder.mkdir(parents=True)
    extract(str(fmus["AbsRig"]), str(folder))
    uri = (folder / "resources").resolve().as_uri()
    assert "%C3%BC" in uri
    result = run_host(host, folder, {"v0": 11.0}, "--resource-uri", uri, "--stop", "0.01")
    header, got = table(result)
    assert got[0, 3] == 11.0, result.stderr
    # and the host's own URI (file:// + the raw UTF-8 path)
    header, got = table(run_host(host, folder, {"v0": 11.0}, "--stop", "0.01"))
    assert got[0, 3] == 11.0


TWO_FMUS = r"""
/* two FMUs in one process without Python: the second loader finds the Python the first one started */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)c; fprintf(stderr, "[%s] %d %s\n", n, (int)s, m);
}

int main(int argc, char **argv) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    for (int i = 1; i + 3 < argc; i += 4) {
        /* argv: library guid resources-uri output-vr, per FMU */
        void *lib = dlopen(argv[i], RTLD_NOW | RTLD_LOCAL);
        if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
        fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
        fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
        fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
        fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
        fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
        fmi2FreeInstanceTYPE *release = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
        fmi2Component c = inst("fmu", fmi2CoSimulation, argv[i + 1], argv[i + 2], &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i + 3]);
        fmi2Real y = 0;
        if (setup(c, fmi2False, 0, 0, fmi2False, 0) || enter(c) || leave(c)) return 3;
        for (int k = 0; k < 5; k++) if (step(c, k * 1e-3, 1e-3, fmi2True)) return 3;
        if (get(c, &vr, 1, &y)) return 3;
        printf("%.17g\n", y);
        release(c);
    }
    fflush(stdout);
    return 0;
}
"""


def test_two_fmus_in_one_process_without_python(unzipped, tmp_path):
    """The plant and a controller in one C process (no libpython): the first loader starts Python, the
    second finds it running and uses it, as in a Python host."""
    import fmpy
    from fmpy import read_model_description

    source = tmp_path / "two.c"
    source.write_text(TWO_FMUS)
    exe = tmp_path / "two"
    headers = Path(fmpy.__file__).parent / "c-code"
    build = subprocess.run(["gcc", "-O2", "-std=c11", "-Wall", "-Werror", f"-I{headers}", "-o", str(exe),
                            str(source), "-ldl"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    args, outputs = [], {"AbsRig": "vehicle_speed", "PidController": "brake_torque"}
    for name, output in outputs.items():
        md = read_model_description(str(unzipped[name]))
        vr = next(v.valueReference for v in md.modelVariables if v.name == output)
        args += [str(unzipped[name] / "binaries" / "linux64" / f"{name}.so"), md.guid,
                 (unzipped[name] / "resources").resolve().as_uri(), str(vr)]
    result = subprocess.run([str(exe), *args], capture_output=True, text=True, env=CLEAN, timeout=300)
    assert result.returncode == 0, result.stderr
    speed, torque = map(float, result.stdout.split())
    assert 19.0 < speed < 19.5 and math.isfinite(torque), result.stdout


def test_a_loader_built_with_ziglang_runs_in_the_c_host_like_the_gcc_one(host, fmus, unzipped, tmp_path):
    """The loader as a machine without a C compiler builds it (python -m ziglang cc): same rows."""
    pytest.importorskip("ziglang")
    from fmpy import extract

    from cosim.build import compile_loader, find_compiler

    folder = tmp_path / "AbsRig"
    extract(str(fmus["AbsRig"]), str(folder))
    compile_loader(folder / "binaries" / "linux64" / "AbsRig.so", find_compiler("zig"))
    args = ["--stop", "0.2", "--step", repr(STEP)]
    header, zig = table(run_host(host, folder, {"v0": 16.0}, *args))
    header, gcc = table(run_host(host, unzipped["AbsRig"], {"v0": 16.0}, *args))
    assert zig.shape == (201, 6) and np.array_equal(zig, gcc)
