"""The FMI 3.0 FMUs (``abs-cosim build --fmi 3``): the same models as the FMI 2.0 ones behind
pythonfmu3, with our loader (fmus/loader/fmi3.c) as their Linux binary.

Expected values: the FMI 2.0 FMU of the same model (its model description, its results), which the
rest of the suite checks against the paper, the cores and the stored references; and the FMI 3.0
standard for the calls (a function the FMU does not offer returns fmi3Error; fmi3DoStep writes its
output arguments). The calls that abort a host without the loader run in child processes, so that a
regression fails a test instead of killing the session.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cosim import registry

ROOT = Path(__file__).resolve().parents[2]
FMUS = list(registry.FMU_NAMES)           # every FMU of the project
#: FMI 2.0 type -> FMI 3.0 type of the same variable
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def _child(code: str, *args, timeout=300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("name", FMUS)
def test_every_fmi3_fmu_passes_fmpys_validation(fmus3, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus3[name])) == []


@pytest.mark.parametrize("name", FMUS)
def test_the_fmi3_fmu_declares_what_the_fmi2_fmu_declares(fmus, fmus3, name):
    """Every variable with the same name, value reference, causality, variability, initial, unit,
    start and description, in FMI 3.0 types; the same units, default experiment and output
    dependencies; and one more variable, the independent ``time``."""
    from fmpy import read_model_description

    two, three = read_model_description(str(fmus[name])), read_model_description(str(fmus3[name]))
    v2, v3 = two.modelVariables, three.modelVariables
    assert [v.name for v in v3] == [v.name for v in v2] + ["time"]
    time = v3[-1]
    assert (time.causality, time.variability, time.type, time.unit) == ("independent", "continuous", "Float64", "s")
    for a, b in zip(v2, v3):
        assert (b.valueReference, b.causality, b.variability, b.initial, b.description) == \
               (a.valueReference, a.causality, a.variability, a.initial, a.description), a.name
        assert b.type == TYPES[a.type] and b.unit == a.unit and b.start == a.start, a.name
    assert {u.name for u in three.unitDefinitions} == {u.name for u in two.unitDefinitions} | {"s"}
    assert (three.defaultExperiment.startTime, three.defaultExperiment.stepSize) == \
           (two.defaultExperiment.startTime, two.defaultExperiment.stepSize)
    deps = lambda md: {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in md.outputs}  # noqa: E731
    assert deps(three) == deps(two) and {u.variable.name for u in three.initialUnknowns} == set(deps(two))
    assert three.guid != two.guid, "the two variants are different FMUs: their tokens differ"


def test_the_fmi3_fmu_carries_the_loader_and_pythonfmu3s_library(fmus3):
    from importlib.metadata import distribution

    export = Path(distribution("pythonfmu3").locate_file("pythonfmu3/resources/binaries/x86_64-linux"))
    with zipfile.ZipFile(fmus3["AbsRig"]) as z:
        names = set(z.namelist())
        assert {"binaries/x86_64-linux/AbsRig.so", "binaries/x86_64-linux/pythonfmu3_export.so",
                "binaries/x86_64-windows/AbsRig.dll", "resources/AbsRig_fmi3.py", "resources/AbsRig.py",
                "resources/abs_cosim_fmi.py", "resources/abs_cosim_fmi3.py"} <= names
        assert not [n for n in names if n.startswith("sources/")], "pythonfmu3's C++ sources are not the FMU's"
        assert z.read("binaries/x86_64-linux/pythonfmu3_export.so") == next(export.glob("*.so")).read_bytes()
        assert z.read("resources/slavemodule.txt").decode() == "AbsRig_fmi3"


def test_the_fmi3_loader_exports_every_fmi3_function(tmp_path):
    """Every function fmi3Functions.h declares (FMI 3.0, all three interfaces) and nothing else."""
    from cosim.build import compile_loader, fmi_headers

    lib = compile_loader(tmp_path / "loader3.so", fmi=3)
    out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
    exported = sorted(line.split()[-1] for line in out.splitlines() if " T " in line)
    header = (fmi_headers(3) / "fmi3Functions.h").read_text()
    want = sorted(set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", header)))
    assert len(want) > 60 and exported == want


#: A child: the FMU ``fmu`` unzipped to ``folder``, one instance through fmpy's FMU3Slave whose logger
#: collects the messages in ``log``, initialized; ``lib`` is its library (ctypes).
PRELUDE = r"""
import ctypes, json, os, sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
fmu, folder = sys.argv[1], sys.argv[2]
extract(fmu, folder)
md = read_model_description(folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
log = []
def logger(env, status, category, message):
    log.append(message.decode(errors="replace"))
slave = FMU3Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="plant")
slave.instantiate(loggingOn=True, logMessage=logger)
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
lib, c = slave.dll, ctypes.c_void_p(slave.component)
def call(name, *args):
    fn = getattr(lib, name)
    fn.restype, fn.argtypes = ctypes.c_int, None
    return fn(c, *args)
"""

UNSUPPORTED_CHILD = PRELUDE + r"""
n = ctypes.c_size_t(0)
vrs, f32, clock = (ctypes.c_uint * 1)(0), (ctypes.c_float * 1)(), (ctypes.c_bool * 1)()
flags = [ctypes.c_bool() for _ in range(5)]
calls = {
    "fmi3GetClock": (vrs, ctypes.c_size_t(1), clock),
    "fmi3GetFloat32": (vrs, ctypes.c_size_t(1), f32, ctypes.c_size_t(1)),
    "fmi3GetInt64": (vrs, ctypes.c_size_t(1), (ctypes.c_int64 * 1)(), ctypes.c_size_t(1)),
    "fmi3GetBinary": (vrs, ctypes.c_size_t(1), (ctypes.c_size_t * 1)(), (ctypes.c_void_p * 1)(), ctypes.c_size_t(1)),
    "fmi3EnterEventMode": (),
    "fmi3EnterConfigurationMode": (),
    "fmi3UpdateDiscreteStates": (*[ctypes.byref(f) for f in flags], ctypes.byref(ctypes.c_double())),
    "fmi3SerializedFMUStateSize": (ctypes.c_void_p(0), ctypes.byref(n)),
    "fmi3GetNumberOfVariableDependencies": (ctypes.c_uint(0), ctypes.byref(n)),
    "fmi3GetAdjointDerivative": (vrs, ctypes.c_size_t(1), vrs, ctypes.c_size_t(1), (ctypes.c_double * 1)(),
                                 ctypes.c_size_t(1), (ctypes.c_double * 1)(), ctypes.c_size_t(1)),
    "fmi3ActivateModelPartition": (ctypes.c_uint(0), ctypes.c_double(0.0)),
}
out = {}
for name, args in calls.items():
    before = len(log)
    out[name] = [call(name, *args), " | ".join(log[before:])]
slave.doStep(0.0, 1e-3)          # the instance is still usable
out["after"] = slave.getFloat64([vr["time"]])[0]
print(json.dumps(out))
sys.stdout.flush()
os._exit(0)
"""


def test_a_function_the_fmu_does_not_offer_returns_fmi3error_with_a_message(fmus3, tmp_path):
    """pythonfmu3 alone throws a C++ exception out of these (the host aborts); the loader answers
    fmi3Error (3), says why, and the instance steps on."""
    result = _child(UNSUPPORTED_CHILD, fmus3["AbsRig"], tmp_path / "AbsRig")
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.splitlines()[-1])
    assert out.pop("after") == 1e-3
    for name, (status, message) in out.items():
        assert status == 3 and f"{name} is not supported by this FMU (plant)" in message, (name, status, message)


FLAGS_CHILD = PRELUDE + r"""
flags = [ctypes.c_bool(True) for _ in range(3)]
last = ctypes.c_double(-1.0)
fn = lib.fmi3DoStep
fn.restype = ctypes.c_int
fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
               *[ctypes.POINTER(ctypes.c_bool)] * 3, ctypes.POINTER(ctypes.c_double)]
status = fn(c, 0.0, 1e-3, True, *[ctypes.byref(f) for f in flags], ctypes.byref(last))
values = (ctypes.c_double * 2)()
mismatch = call("fmi3GetFloat64", (ctypes.c_uint * 1)(vr["slip"]), ctypes.c_size_t(1), values, ctypes.c_size_t(2))
state = ctypes.c_void_p()
got = call("fmi3GetFMUState", ctypes.byref(state))
freed = [call("fmi3FreeFMUState", ctypes.byref(state)), state.value]
again = call("fmi3FreeFMUState", ctypes.byref(state))
print(json.dumps({"status": status, "flags": [f.value for f in flags], "last": last.value, "mismatch": mismatch,
                  "log": log[-1], "state": [got, *freed, again]}))
sys.stdout.flush()
os._exit(0)
"""


def test_dostep_writes_every_output_argument_and_the_state_is_freed_once(fmus3, tmp_path):
    """The host leaves eventHandlingNeeded, terminateSimulation and earlyReturn true: fmi3DoStep
    writes them (false; pythonfmu3 alone leaves two). A get of more values than value references is
    refused (pythonfmu3 would read past its list). fmi3FreeFMUState sets the state to NULL (FMI 3.0);
    freeing NULL again is a no-op."""
    result = _child(FLAGS_CHILD, fmus3["AbsRig"], tmp_path / "AbsRig")
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.splitlines()[-1])
    assert out["status"] == 0 and out["flags"] == [False, False, False] and out["last"] == 1e-3, out
    assert out["mismatch"] == 3 and "2 values for 1 value references" in out["log"], out
    assert out["state"] == [0, 0, None, 0], out


def _with_binary(fmu: Path, binary: bytes, out: Path) -> Path:
    """A copy of the FMI 3.0 ``fmu`` whose Linux binary is ``binary``."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = binary if info.filename == f"binaries/x86_64-linux/{fmu.stem}.so" else src.read(info)
            dst.writestr(info, data)
    return out


def _run(path, parameters, steps=300):
    from cosim.slave import FmuSlave

    with FmuSlave(path, "plant") as fmu:
        fmu.initialize(parameters, stop_time=1.0)
        get = fmu.getter("Real", ["omega1", "omega2", "vehicle_speed", "slip_measured", "distance"])
        set_torque, step = fmu.setter("Real", ["brake_torque"]), fmu.stepper()
        rows = []
        for k in range(steps):
            rows.append(get())
            set_torque([5.0 if k >= 50 else 0.0])
            step(k * 1e-3, 1e-3)
        return np.array(rows)


def test_in_a_python_host_the_fmi3_loader_changes_no_result_and_fmi3_equals_fmi2(fmus, fmus3, tmp_path):
    """The FMI 3.0 FMU with pythonfmu3's own binary as its Linux binary, with the loader, and the
    FMI 2.0 FMU: equal bit for bit (noise on: the random generator runs too)."""
    with zipfile.ZipFile(fmus3["AbsRig"]) as z:
        export = z.read("binaries/x86_64-linux/pythonfmu3_export.so")
    bare = _with_binary(fmus3["AbsRig"], export, tmp_path / "AbsRig.fmu")
    parameters = {"v0": 14.0, "noise_power": 1e-8, "seed": 3}
    loaded = _run(fmus3["AbsRig"], parameters)
    assert np.array_equal(loaded, _run(bare, parameters))
    assert np.array_equal(loaded, _run(fmus["AbsRig"], parameters))
    assert np.ptp(loaded[:, 3]) > 0, "the measured slip moved: the noise and the torque reached the plant"


def test_the_fmi3_build_is_up_to_date_after_a_build_and_the_scripts_differ_by_version(fmus3, tmp_path):
    from cosim.build import build_fmu, recipes

    path, built = build_fmu(recipes(3)["AbsRig"], fmus3["AbsRig"].parent)
    assert path == fmus3["AbsRig"] and not built
    two, three = recipes(2)["AbsRig"], recipes(3)["AbsRig"]
    assert "class AbsRig(fmi.Face, model.AbsRig, fmi.Fmi3Slave):" in three.script()
    assert 'AbsRig = fmi.script_class("AbsRig_fmi2", model.AbsRig)' in two.script()   # made once (pythonfmu)
    root = ET.fromstring(zipfile.ZipFile(fmus3["AbsRig"]).read("modelDescription.xml"))
    assert root.get("fmiVersion") == "3.0" and root.find("CoSimulation").get("modelIdentifier") == "AbsRig"
