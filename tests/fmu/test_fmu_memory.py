"""Memory over instantiate/free: 1,000 cycles of each FMU, FMI 2.0 and 3.0, in one process each.

Why: pythonfmu 0.7.0 runs an FMU's script again at every fmi2Instantiate and keeps every class the
script defines alive; the adapter used to define one per instance and to key its reader cache by that
class, and each class rebuilt the model's variable table: ~8.5 kB per cycle (measured with this test's
child, PidController; ~20 kB per instance in a C host). Now the script binds one class made once
(``abs_cosim_fmi2.script_class``) and the cache is keyed by the class name (docs/PYTHONFMU.md).

What is left is pythonfmu's own per-instance leak (objects its C++ keeps a reference to: ~25 small
blocks, ~2 kB a cycle, measured with sys.getallocatedblocks), which the adapter cannot reach; the
bound - less than 5 MB over 1,000 cycles, resident set after gc, measured after 50 cycles of warm-up
(the allocator's arenas and the interpreter's caches fill during the first ones) - holds with it.

Each FMU runs in its own child (a plain fmpy host, no PYTHONPATH: the FMU runs the code it bundles).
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
CYCLES = 1000
WARM_UP = 50
LIMIT_MB = 5.0

CHILD = r"""
import gc, json, os, sys
from fmpy import extract, read_model_description
fmu, fmi, warm_up, cycles = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
if fmi == "2":
    from fmpy.fmi2 import FMU2Slave as Slave
else:
    from fmpy.fmi3 import FMU3Slave as Slave
folder = extract(fmu)
md = read_model_description(folder)
slave = Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="cycled")

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6

def cycle():
    slave.instantiate()
    if fmi == "2":
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
    else:
        slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    slave.doStep(0.0, 1e-3)
    slave.terminate()
    slave.freeInstance()

for _ in range(warm_up):
    cycle()
gc.collect()
before = rss()
for _ in range(cycles):
    cycle()
gc.collect()
print(json.dumps({"before": before, "after": rss()}))
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.parametrize("fmi", ["2", "3"])
@pytest.mark.parametrize("name", FMUS)
def test_a_thousand_instantiate_free_cycles_keep_the_resident_set_flat(fmus, fmus3, name, fmi, tmp_path):
    path = (fmus if fmi == "2" else fmus3)[name]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run([sys.executable, "-c", CHILD, str(path), fmi, str(WARM_UP), str(CYCLES)],
                            capture_output=True, text=True, cwd=tmp_path, timeout=900, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.splitlines()[-1])
    growth = out["after"] - out["before"]
    assert growth < LIMIT_MB, f"{name} FMI {fmi}: {out['before']:.1f} -> {out['after']:.1f} MB over {CYCLES} cycles"
