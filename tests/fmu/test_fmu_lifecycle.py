"""Repeated instantiation of every FMU in one process, each check in a fresh subprocess.

Why: pythonfmu 0.7.0's ``fmi2Instantiate`` and ``fmi2FreeInstance`` each drop one reference to the
``__dict__`` of the FMU's script module that they do not own; without the ``_PINNED`` compensation
of ``fmus/abs_cosim_fmi.py`` a script without methods loses its globals after one or two instances
and the interpreter's heap is corrupted (segfault at a later instantiation). A corrupted heap can
take the whole pytest process down, so every check here runs in its own interpreter
(``sys.executable``) and looks at that interpreter's exit code and its one-line JSON report. A
segfault shows as a negative return code (-11); the child's stderr is shown on failure.

The host of the first three checks is plain fmpy (``FMU2Slave``; the FMU extracted once); its
environment has no ``PYTHONPATH``, so the FMU runs the ``plant``/``controllers``/``abs_cosim_fmi``
copies it bundles, as in any other host.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import registry

ROOT = Path(__file__).resolve().parents[2]
FMUS = list(registry.FMU_NAMES)           # every FMU of the project
CYCLES = 25
STEPS = 5
#: One parameter out of its range per FMU (ranges: plant/parameters.py, controllers/parameters.py).
BAD_PARAMETER = {"AbsRig": ("J1", -1.0), "SlipReference": ("constant_slip", -1.0),
                 "PidController": ("Kp", -1.0), "GrayPidController": ("n", 3),
                 "SmcController": ("eta", -1.0), "GraySmcController": ("H", 0), "RoadProfile": ("scale_1", -1.0)}

#: Plain-fmpy child: ``cycles`` x (instantiate, setupExperiment, enter/exit initialization, ``steps``
#: doSteps of 1 ms with valid inputs, terminate, freeInstance). ``import`` = 0: the host never imports
#: the script module. 1: the host imports it first (from the FMU's resources: the same module object
#: the FMU then gets from sys.modules), compares sys.getrefcount of its namespace dict and of every
#: object in it before and after the cycles (both after gc.collect()), and records sys.getrefcount of
#: each instance's Python object right after fmi2FreeInstance. ``bad`` = 1: every cycle sets a
#: parameter out of range, so fmi2ExitInitializationMode fails; the instance is then terminated and
#: freed anyway (what cosim.slave.FmuSlave.close did before it learnt to leave fatal instances alone).
CHILD = r'''
import gc, importlib, json, math, os, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

path, host_import, bad = sys.argv[1], sys.argv[2] == "1", json.loads(sys.argv[3])
cycles, steps = int(sys.argv[4]), int(sys.argv[5])
md = read_model_description(path)
model = md.coSimulation.modelIdentifier
unzipped = extract(path, tempfile.mkdtemp(dir=os.environ["LIFECYCLE_TMP"]))
variables = {v.name: v for v in md.modelVariables}
# valid inputs: a rolling car at 19 m/s, slip 0.1 under a 2 N.m brake torque
INPUTS = {"brake_torque": 2.0, "slip": 0.1, "slip_ref": 0.2, "omega1": 60.0, "omega2": 61.0,
          "vehicle_speed": 19.0}
inputs = [(variables[n].valueReference, x) for n, x in INPUTS.items()
          if n in variables and variables[n].causality == "input"]
in_vrs, in_values = [vr for vr, _ in inputs], [x for _, x in inputs]
out_vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
h = float(md.defaultExperiment.stepSize)          # 1 ms: the controllers refuse any other step

namespace = None
if host_import:
    resources = os.path.join(unzipped, "resources")
    with open(os.path.join(resources, "slavemodule.txt")) as f:
        module_name = f.read().strip()
    sys.path.insert(0, resources)
    namespace = vars(importlib.import_module(module_name))

def counts():
    gc.collect()
    return {key: sys.getrefcount(value) for key, value in namespace.items()}, sys.getrefcount(namespace)

before = counts() if host_import else None
report = {"cycles": 0, "statuses": [], "instance_refs": []}
for i in range(cycles):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=model, instanceName=f"instance{i}")
    fmu.instantiate()
    instance = None
    if host_import:
        instance = next(o for o in gc.get_objects()
                        if type(o).__name__ == model and getattr(o, "instance_name", None) == f"instance{i}")
    fmu.setupExperiment(startTime=0.0)
    if bad:
        name, value = bad
        var = variables[name]
        (fmu.setReal if var.type == "Real" else fmu.setInteger)([var.valueReference], [value])
    fmu.enterInitializationMode()
    try:
        fmu.exitInitializationMode()
    except FMICallException as error:
        report["statuses"].append(error.status)
        try:
            fmu.terminate()
        except FMICallException:
            pass
    else:
        fmu.setReal(in_vrs, in_values)
        for k in range(steps):
            fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        values = fmu.getReal(out_vrs)
        if not all(math.isfinite(x) for x in values):
            raise SystemExit(f"cycle {i}: non-finite output {values}")
        fmu.terminate()
    fmu.freeInstance()
    report["cycles"] += 1
    if instance is not None:
        report["instance_refs"].append(sys.getrefcount(instance))
        del instance
gc.collect()
if host_import:
    (objects0, dict0), (objects1, dict1) = before, counts()
    report["namespace_dict"] = [dict0, dict1]
    report["lost"] = {key: [objects0[key], objects1.get(key)] for key in objects0
                      if objects1.get(key, 0) < objects0[key]}
    report["objects"] = sorted(objects0)
print(json.dumps(report), flush=True)
# after the final gc.collect() above (where a stray decrement crashes): leave as cosim.slave.exit_process
# does; pythonfmu's unload destructor aborts a finished process at exit now and then ("corrupted
# double-linked list", gray controllers, up to 2 of 4 runs in one checkout path)
os._exit(0)
'''

#: FmuSlave child: ``cycles`` refused initializations (one bad parameter) through the project's own
#: host wrapper, a full garbage collection, then one good instance that must still work.
CHILD_FMUSLAVE = r'''
import gc, json, math, sys
from cosim.slave import FmuError, FmuSlave

path, (name, value), cycles = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
report = {"statuses": [], "calls": [], "logs": []}
for i in range(cycles):
    with FmuSlave(path, f"refused{i}") as slave:
        try:
            slave.initialize({name: value})
        except FmuError as error:
            report["statuses"].append(error.status)
            report["calls"].append(error.call)
            report["logs"].append("\n".join(error.log))
    gc.collect()
with FmuSlave(path, "good") as slave:
    slave.initialize()
    for k in range(5):
        slave.do_step(k * 1e-3, 1e-3)
    values = slave.get_values([n for n in slave.names("output") if slave.variable(n).type == "Real"])
gc.collect()
report["finite"] = all(math.isfinite(v) for v in values.values())
print(json.dumps(report), flush=True)
# leave as every process of the project that loaded FMUs does: pythonfmu's library-unload destructor
# can abort an otherwise finished process at exit (seen here once in four full-suite runs, for
# SlipReference); a double release would already have crashed the explicit gc.collect() calls above
from cosim.slave import exit_process
exit_process(0)
'''


def run_child(tmp_path, source, args, pythonpath=None):
    script = tmp_path / "child.py"
    script.write_text(source)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(LIFECYCLE_TMP=str(tmp_path), TMPDIR=str(tmp_path))
    if pythonpath:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120)


def lifecycle(tmp_path, fmu, host_import, bad=None, cycles=CYCLES):
    return run_child(tmp_path, CHILD, [fmu, int(host_import), json.dumps(bad), cycles, STEPS])


def report_of(proc):
    assert proc.returncode == 0, (f"child exited with {proc.returncode}\nstdout:\n{proc.stdout}\n"
                                  f"stderr:\n{proc.stderr[-5000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", FMUS)
def test_repeated_instantiation_without_host_import_exits_cleanly(fmus, tmp_path, name):
    """25 full life cycles of one FMU in a fresh interpreter that never imported the script module:
    the interpreter must survive every cycle and its own shutdown (return code 0, not -11)."""
    report = report_of(lifecycle(tmp_path, fmus[name], host_import=False))
    assert report == {"cycles": CYCLES, "statuses": [], "instance_refs": []}


@pytest.mark.parametrize("name", FMUS)
def test_repeated_instantiation_keeps_script_module_references(fmus, tmp_path, name):
    """With the script module imported by the host first: after 25 cycles no object of its namespace
    (nor the namespace dict itself) has fewer references than before (sys.getrefcount, after
    gc.collect()); fewer would mean pythonfmu's stray decrements are not compensated."""
    report = report_of(lifecycle(tmp_path, fmus[name], host_import=True))
    assert report["cycles"] == CYCLES and report["statuses"] == []
    assert name in report["objects"], "the FMU class must be among the checked objects"
    assert report["lost"] == {}, f"objects that lost references: {report['lost']}"
    before, after = report["namespace_dict"]
    assert after >= before, f"the script module's __dict__ went from {before} to {after} references"
    assert len(set(report["instance_refs"])) == 1, "every freed instance is held the same way"


@pytest.mark.parametrize("name", FMUS)
def test_refused_initializations_through_fmuslave_leave_the_process_sound(fmus, tmp_path, name):
    """The error path as the project's host takes it: 20 instances in one process whose
    fmi2ExitInitializationMode fails (one parameter out of range; fmi2Fatal, the log names it), closed
    by cosim.slave.FmuSlave, then gc.collect(); a good instance must still run (finite outputs) and
    the process must end with status 0 through cosim.slave.exit_process, as the CLI does."""
    parameter = BAD_PARAMETER[name]
    proc = run_child(tmp_path, CHILD_FMUSLAVE, [fmus[name], json.dumps(parameter), 20], pythonpath=ROOT)
    report = report_of(proc)
    assert report["statuses"] == ["fatal"] * 20
    assert set(report["calls"]) == {"fmi2ExitInitializationMode"}
    assert all(f"{parameter[0]} = {parameter[1]!r} is out of range" in log for log in report["logs"])
    assert report["finite"]


@pytest.mark.parametrize("name", ["AbsRig", "SmcController"])
def test_freeing_an_instance_after_fmi2fatal_drops_no_reference(fmus, tmp_path, name):
    """pythonfmu 0.7.0 bug: a Python exception in an FMI call (here the ValueError that
    exit_initialization_mode raises for a bad parameter: fmi2Fatal) runs handle_py_exception ->
    cleanPyObject(), which Py_XDECREFs pClass_, pInstance_ and pMessages_ without clearing them, and
    fmi2FreeInstance (~PySlaveInstance) decrefs them again (measured with pythonfmu's own binary: one
    reference fewer on the instance, and a process freeing 10 such instances with gc.collect() after
    each segfaulted in 13 of 15 runs). The FMUs' loader (fmus/loader) lets no call of such an instance
    reach pythonfmu, fmi2Terminate and fmi2FreeInstance included. 3 cycles whose initialization fails,
    each then terminated and freed through fmpy, against 3 successful cycles: right after
    fmi2FreeInstance the instance's Python object holds as many references on both paths."""
    good = report_of(lifecycle(tmp_path, fmus[name], host_import=True, cycles=3))
    bad = report_of(lifecycle(tmp_path, fmus[name], host_import=True, bad=BAD_PARAMETER[name], cycles=3))
    assert bad["statuses"] == [4] * 3, "each failed cycle must return fmi2Fatal"
    assert bad["instance_refs"] == good["instance_refs"]
    assert bad["lost"] == {}
