"""The FMI call contract of every FMU (fmus/loader/contract.c), FMI 2.0 and 3.0: calls out of order are
refused with Error and a message, and leave the instance usable.

Expected values: the FMI standards' state machines (FMI 2.0, section 4.2.4; FMI 3.0, section 4.2.5:
fmi2DoStep/fmi3DoStep only in Step Mode; a value reference must name a variable of the call's type; a
set only for an input or a parameter that may still change; only states this instance issued may be
set or freed, each once) and their status codes: 0 OK, 3 Error, 4 Fatal. Before the loader checked
them, pythonfmu and pythonfmu3 answered OK to a step before initialization (0), to a second free of a
state (0) and to another instance's state (0, then Fatal at the next step), and Fatal (4) to an
unknown value reference.

The calls go through the FMUs' C functions directly (ctypes, as a C host makes them), in a child
process per FMI version: a crash fails the test instead of the session.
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
FMUS = list(registry.FMU_NAMES)           # every FMU of the project

CHILD = r"""
import ctypes, json, os, sys
from fmpy import extract, read_model_description
fmi, paths = sys.argv[1], sys.argv[2:]
C, D, B, V = ctypes.c_int, ctypes.c_double, ctypes.c_bool, ctypes.c_void_p
REAL = "Real" if fmi == "2" else "Float64"
log = []

def raw(slave, name):
    fn = getattr(slave.dll, name)
    fn.restype, fn.argtypes = C, None
    return lambda *args: fn(V(slave.component), *args)

def open_fmu(path, name):
    folder = extract(path)
    md = read_model_description(folder)
    if fmi == "2":
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=name)
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda e, n, s, c, m: log.append(m.decode(errors="replace")))
        cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
        slave._keep = cb
        slave.instantiate(callbacks=cb)
    else:
        from fmpy.fmi3 import FMU3Slave
        slave = FMU3Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=name)
        slave.instantiate(logMessage=lambda e, s, c, m: log.append(m.decode(errors="replace")))
    slave.md = md
    return slave

def vr_of(slave, causality, type_, variability=None):
    return next(v.valueReference for v in slave.md.modelVariables if v.causality == causality and v.type == type_
                and variability in (None, v.variability))

def step(slave, t):
    if fmi == "2":
        return raw(slave, "fmi2DoStep")(D(t), D(1e-3), C(1))
    flags = [B(), B(), B(), D()]
    return raw(slave, "fmi3DoStep")(D(t), D(1e-3), B(True), *[ctypes.byref(f) for f in flags])

def initialize(slave):
    if fmi == "2":
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
    else:
        slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()

def get_real(slave, vr):
    value = (D * 1)()
    args = ((ctypes.c_uint * 1)(vr), ctypes.c_size_t(1), value) + ((ctypes.c_size_t(1),) if fmi == "3" else ())
    return raw(slave, f"fmi{fmi}Get{REAL}")(*args)

def set_real(slave, vr, x):
    value = (D * 1)(x)
    args = ((ctypes.c_uint * 1)(vr), ctypes.c_size_t(1), value) + ((ctypes.c_size_t(1),) if fmi == "3" else ())
    return raw(slave, f"fmi{fmi}Set{REAL}")(*args)

def state_calls(slave):
    suffix = "FMUstate" if fmi == "2" else "FMUState"
    return raw(slave, f"fmi{fmi}Get{suffix}"), raw(slave, f"fmi{fmi}Set{suffix}"), raw(slave, f"fmi{fmi}Free{suffix}")

def last(n):
    return " | ".join(log[-n:]) if n else ""

out = {}
for path in paths:
    model = os.path.basename(path)[:-4]
    r = {}
    a = open_fmu(path, "a")
    before = len(log)
    r["step before initialization"] = [step(a, 0.0), " | ".join(log[before:])]
    initialize(a)
    r["then initialized, a step"] = [step(a, 0.0), ""]
    before = len(log)
    r["get an unknown value reference"] = [get_real(a, 99999), " | ".join(log[before:])]
    boolean = (vr_of(a, "output", "Boolean")
               if any(v.type == "Boolean" and v.causality == "output" for v in a.md.modelVariables) else None)
    if boolean is not None:
        before = len(log)
        r["get a Boolean as a Real"] = [get_real(a, boolean), " | ".join(log[before:])]
    before = len(log)
    r["set an output"] = [set_real(a, vr_of(a, "output", REAL), 1.0), " | ".join(log[before:])]
    fixed = [v.valueReference for v in a.md.modelVariables if v.causality == "parameter" and v.type == REAL
             and v.variability == "fixed"]
    before = len(log)
    r["set a fixed parameter in Step Mode"] = [set_real(a, fixed[0], 1.0), " | ".join(log[before:])]
    get, set_, free = state_calls(a)
    state = V()
    get(ctypes.byref(state))
    copy = V(state.value)
    first = free(ctypes.byref(state))
    before = len(log)
    r["free a state twice"] = [first, free(ctypes.byref(copy)), " | ".join(log[before:])]
    b = open_fmu(path, "b")
    initialize(b)
    bget, _, bfree = state_calls(b)
    other = V()
    bget(ctypes.byref(other))
    before = len(log)
    r["set another instance's state"] = [set_(other), " | ".join(log[before:])]
    bfree(ctypes.byref(V(other.value)))
    before = len(log)
    r["set a freed state"] = [set_(other), " | ".join(log[before:])]
    r["the instance still steps"] = [step(a, 1e-3), ""]
    out[model] = r
print(json.dumps(out))
sys.stdout.flush()
os._exit(0)
"""

#: case -> (status, words the message must contain); 3 = Error
EXPECTED = {
    "step before initialization": (3, "is not allowed in Instantiated"),
    "then initialized, a step": (0, ""),
    "set another instance's state": (3, "not one this instance issued"),
    "set a freed state": (3, "not one this instance issued"),
    "get an unknown value reference": (3, "value reference 99999 is not a variable of this FMU"),
    "get a Boolean as a Real": (3, "is a variable of another type"),
    "set an output": (3, "not an input or parameter"),
    "set a fixed parameter in Step Mode": (3, "a fixed parameter is set before Step Mode"),
    "the instance still steps": (0, ""),
}


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_calls_out_of_order_are_refused_with_error_and_a_message(fmus, fmus3, fmi):
    paths = [(fmus if fmi == "2" else fmus3)[name] for name in FMUS]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run([sys.executable, "-c", CHILD, fmi, *map(str, paths)], capture_output=True, text=True,
                            timeout=600, env=env, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.splitlines()[-1])
    assert sorted(out) == sorted(FMUS)
    for model, cases in out.items():
        # every case ran (only the Boolean one depends on the FMU having a Boolean output)
        assert set(cases) | {"get a Boolean as a Real"} == set(EXPECTED) | {"free a state twice"}, (model, sorted(cases))
        first, second, words = cases.pop("free a state twice")
        assert (first, second) == (0, 3) and "it was freed already" in words, (model, first, second, words)
        for case, (status, message) in cases.items():
            want, text = EXPECTED[case]
            assert status == want and text in message, (model, case, status, message)
            if want == 3:
                assert message.startswith(f"fmi{fmi}"), (model, case, message)
