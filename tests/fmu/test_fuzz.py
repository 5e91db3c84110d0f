"""Fuzzing every FMU's parameters and inputs through fmpy (hypothesis), in a child interpreter.

What must hold for every drawn case (``CHECKS`` in the child): no crash (the child's exit code is 0;
a segfault would show as a negative code and fail here with its stderr); an initialization is either
accepted with every Real output finite, or refused with an FMU log message that names one of the
parameters set; at every step the outputs read are finite (no silent NaN: an input the FMU refuses
keeps the last good outputs) and a step is either accepted or refused with fmi2Discard/fmi2Error and
a log message naming an input, the step or the model quantity that failed. Values drawn: inside the
declared [min, max] (up to two parameters per case), and the edges beyond (0, +-5e-324, +-1e308, +-inf, NaN, huge integers, unknown
strings). Hypothesis runs derandomized (a fixed sequence, so CI is reproducible) with ``EXAMPLES``
cases per FMU, each 1 to 20 communication steps of 1 ms.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = 40

CHILD = r'''
import json, math, sys
from fmpy import read_model_description
from hypothesis import HealthCheck, given, settings, strategies as st

from cosim import registry
from cosim.slave import FmuError, FmuSlave, exit_process

fmus, examples = sys.argv[1], int(sys.argv[2])
NAMES = list(registry.FMU_NAMES)           # every FMU of the project
EDGES = [0.0, -0.0, 5e-324, -5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan, 1e-12, 1e12]
#: phrases of the model's own refusals that name the quantity, not a variable (e.g. the rig's lever)
QUANTITIES = ("normal force", "state became non-finite", "communication step", "communication point", "phi")
report = {"cases": 0, "refused_init": 0, "refused_steps": 0, "steps": 0, "problems": []}


def values_for(var):
    if var.type == "Boolean":
        return st.booleans()
    if var.type == "Integer":
        return st.one_of(st.integers(-2**31, 2**31 - 1), st.sampled_from([0, -1, 2**31 - 1]))
    if var.type == "String":
        return st.sampled_from([str(var.start), "bogus", ""])
    low = float(var.min) if var.min is not None else -1e6
    high = float(var.max) if var.max is not None else 1e6
    return st.one_of(st.floats(low, high, allow_nan=False), st.sampled_from(EDGES),
                     st.floats(allow_nan=True, allow_infinity=True))


def named(message, names):
    return any(n in message for n in names) or any(q in message for q in QUANTITIES)


def fuzz(name):
    md = read_model_description(f"{fmus}/{name}.fmu")
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    reals = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    # up to 2 parameters per case (more and nearly every case is refused at initialization)
    case = st.lists(st.sampled_from(sorted(params)), max_size=2, unique=True).flatmap(
        lambda keys: st.fixed_dictionaries({k: values_for(params[k]) for k in keys}))
    steps = st.lists(st.fixed_dictionaries({v.name: values_for(v) for v in inputs}), min_size=1, max_size=20)

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case, steps)
    def one(parameters, inputs_per_step):
        report["cases"] += 1
        slave = FmuSlave(f"{fmus}/{name}.fmu", name)
        try:
            slave.initialize(parameters)
        except (FmuError, ValueError) as error:
            report["refused_init"] += 1
            text = " ".join(slave.log) + " " + str(error)
            if not named(text, parameters):
                report["problems"].append(f"{name}: init refused without naming a parameter {parameters}: {text[-300:]}")
            return                              # a refused instance is never called again (fmi2Fatal)
        try:
            out = slave.get_values(reals)
            bad = {k: v for k, v in out.items() if not math.isfinite(v)}
            if bad:
                report["problems"].append(f"{name}: non-finite outputs {bad} after an accepted init {parameters}")
            for k, values in enumerate(inputs_per_step):
                report["steps"] += 1
                before = len(slave.log)
                try:
                    slave.set_values(values)
                    out = slave.get_values(reals)
                    slave.do_step(k * 1e-3, 1e-3)
                except FmuError as error:
                    report["refused_steps"] += 1
                    if error.status not in ("discard", "error") or not named(" ".join(slave.log[before:]), values):
                        report["problems"].append(f"{name}: step {k} refused as {error.status} without a named "
                                                  f"reason {values}: {slave.log[before:]}")
                    break
                bad = {n: v for n, v in out.items() if not math.isfinite(v)}
                if bad:
                    report["problems"].append(f"{name}: non-finite outputs {bad} read with fmi2OK, inputs {values}")
                    break
        finally:
            slave.close()

    one()


for name in NAMES:
    fuzz(name)
print(json.dumps(report))
exit_process(0)
'''


def test_fuzzed_parameters_and_inputs_never_crash_nor_give_a_silent_nan(fmus, tmp_path):
    script = tmp_path / "fuzz.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, str(script), str(fmus["AbsRig"].parent), str(EXAMPLES)], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"the fuzzing child ended with {p.returncode}:\n{p.stderr[-3000:]}"
    report = json.loads(p.stdout.strip().splitlines()[-1])
    assert report["problems"] == []
    assert report["cases"] >= 6 * EXAMPLES
    assert report["refused_init"] > 0 and report["cases"] > report["refused_init"]   # both paths were exercised
