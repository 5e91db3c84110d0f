"""After fmi2Fatal from the batched getter/setter or the direct stepper, an instance is never freed.

FMI 2.0 (section 2.1.3): after fmi2Fatal no function of the instance may be called; pythonfmu 0.7.0
crashes the process later when such an instance is freed. The fast paths of cosim.slave.FmuSlave
(``getter``/``setter``/``stepper``, what the master uses) call the FMU's C functions directly, so
they must record the fatal status themselves, as the fmpy path (``_call``) does. How fmi2Fatal is
provoked: the FMUs run in this interpreter, so the child replaces a method of the FMUs' shared
FMI 2.0 face (``abs_cosim_fmi2.Face``) by one raising KeyboardInterrupt - what a Ctrl-C inside
the model's Python does - and pythonfmu answers fmi2Fatal. Each check runs in its own interpreter
(a crash shows as a negative return code); the child prints one JSON line.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

CHILD = r'''
import gc, json, sys
from cosim.slave import FmuError, FmuSlave, exit_process

fmus, path = sys.argv[1], sys.argv[2]
slaves = [FmuSlave(f"{fmus}/{n}.fmu", n) for n in ("AbsRig", "SlipReference", "GraySmcController")]
for s in slaves:
    s.initialize()
core = sys.modules["abs_cosim_fmi2"].Face

def interrupted(self, *args):
    raise KeyboardInterrupt

statuses = []
for s in slaves:
    if path == "getter":
        core.get_real = interrupted
        call = lambda: s.getter("Real", s.names("output")[:1])()
    elif path == "setter":
        core.set_real = interrupted
        name = (s.names("input") or s.names("parameter"))[0]
        call = lambda: s.setter("Real", [name])([0.0])
    else:
        core.do_step = interrupted
        call = lambda: s.stepper()(0.0, 1e-3)
    try:
        call()
        statuses.append("ok")
    except FmuError as error:
        statuses.append(error.status)
marked = [bool(getattr(s, "_fatal", False)) for s in slaves]
for s in slaves:
    s.close()
gc.collect()
print(json.dumps({"statuses": statuses, "marked": marked}))
exit_process(0)
'''


@pytest.mark.parametrize("path", ["getter", "setter", "stepper"])
def test_a_fatal_status_on_the_fast_path_leaves_the_instance_allocated(fmus, tmp_path, path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, str(script), str(fmus["AbsRig"].parent), path], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    report = json.loads(p.stdout.strip().splitlines()[-1])
    assert report["statuses"] == ["fatal"] * 3
    assert report["marked"] == [True] * 3
