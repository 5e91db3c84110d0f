"""libcosim (Open Simulation Platform, via libcosimpy) runs every packed system and gives our numbers.

Expected values: our own Jacobi master (``cosim.run.simulate``) on the same ``.ssp``, and our FMUs
driven through fmpy in libcosim's order of FMI calls (``cosim.engines.libcosim_order.simulate_libcosim_order``,
built from libcosim 0.11.2's source). Both engines call the same FMU code on the same doubles, so the
agreement asked for is exact (``cosim.checks.engines.TOLERANCE`` = 0; its comment says why not 1e-12):

* libcosim = our FMUs in libcosim's call order, exactly, on all eight systems (0.3 s each) and on one
  run to standstill - this holds now and says what libcosim computes;
* libcosim = our Jacobi master, exactly, on all eight systems and to standstill. This needed two
  fixes in fmus/ (the docstring of cosim.engines.libcosim_order): the plant builds its t_0 outputs with TB = 0
  whatever input a host sets during initialization (libcosim sets the controller's first torque), and
  it takes a step that is a whole number of nanoseconds up to double rounding as that number
  (libcosim's nanosecond clock passes t_(k+1) - t_k, a few ulps off h).

Parameters: the SSV values read back from the FMUs inside libcosim must equal the SSVs, including values
that differ from the FMUs' start values. Runs are 0.3 s (300 steps: the first braking phase, the
controllers' transients and the first ABS interventions) except one full run.
"""
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controllers.parameters import REFERENCE_PARAMETERS
from cosim.checks import engines
from cosim.engines import libcosim
from cosim import registry, scenario
from cosim.ssp import read_system

ROOT = Path(__file__).resolve().parents[2]
NAMES = list(registry.SYSTEMS)
SHORT = 0.3                     # [s] stop time of the eight short comparisons
FULL = "gsmc-constant"          # the system run to standstill

_reports: dict = {}


def report(packed, name, stop=SHORT):
    key = (name, stop)
    if key not in _reports:
        _reports[key] = engines.compare_engines(packed[name], stop_time=stop)
    return _reports[key]


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_runs_every_system(packed, name):
    r = report(packed, name)
    assert not r["errors"], r["errors"]
    assert r["rows_libcosim"] == r["rows_master"] == round(SHORT / scenario.STEP) + 1
    assert r["stopped_by"] == {"libcosim": "stop time", "master": "stop time"}
    assert not r["missing"], f"signals recorded by one engine only: {r['missing']}"


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_is_our_fmus_in_its_call_order(packed, name):
    """Every signal of libcosim's run equals, exactly, our FMUs driven in libcosim's order of calls."""
    r = report(packed, name)
    worst = max(r["order_signals"], key=lambda s: r["order_signals"][s]["max_abs"])
    assert r["explained"], f"{worst} differs by {r['order_signals'][worst]['max_abs']:.3g}"
    assert r["order_max_abs"] == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_applies_the_ssv_parameters(packed, name):
    r = report(packed, name)
    assert r["parameter_problems"] == []
    applied = r["parameters_libcosim"]
    # values that differ from the FMUs' start values, so a dropped binding would show
    assert applied["plant"]["noise_power"] == 1e-8                  # start 0
    assert applied["plant"]["v0"] == 70.0 / 3.6                     # start 19.44444444444445 (rounded)
    assert applied["plant"]["friction_model"] == 0                   # "inteco": choices are Integers
    modes = REFERENCE_PARAMETERS["mode"].choices
    assert modes[applied["reference"]["mode"]] == registry.SYSTEMS[name][1]  # start 0, "constant"
    assert applied["controller"]["Ts"] == scenario.STEP


def test_ssv_values_differ_from_the_fmu_start_values(fmus):
    """The values checked above are not the defaults (else the check would prove nothing)."""
    from fmpy import read_model_description

    start = {v.name: v.start for v in read_model_description(str(fmus["AbsRig"])).modelVariables}
    assert float(start["noise_power"]) == 0.0
    assert float(start["v0"]) != 70.0 / 3.6
    ref = {v.name: v.start for v in read_model_description(str(fmus["SlipReference"])).modelVariables}
    assert int(ref["mode"]) == REFERENCE_PARAMETERS["mode"].code("constant") == 0


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_equals_our_jacobi_master(packed, name):
    r = report(packed, name)
    assert r["ok"], engines.format_comparison(r)


def test_full_run_to_standstill(packed):
    r = report(packed, FULL, stop=None)
    assert not r["errors"], r["errors"]
    assert r["stopped_by"] == {"libcosim": "plant.stopped", "master": "plant.stopped"}
    assert r["rows_libcosim"] == r["rows_master"]
    assert 1.5 < (r["rows_libcosim"] - 1) * scenario.STEP < 5.0      # 70 km/h to rest: about 2.3 s
    assert r["explained"] and r["order_max_abs"] == 0.0
    assert r["parameter_problems"] == []


def test_full_run_equals_our_jacobi_master(packed):
    r = report(packed, FULL, stop=None)
    assert r["ok"], engines.format_comparison(r)


def test_libcosim_result_layout(packed):
    """Same columns, dtypes and time stamps as our master's results."""
    from cosim.run import simulate

    lc = libcosim.simulate(packed["pid-velocity"], stop_time=0.01)
    with read_system(packed["pid-velocity"]) as system:
        ours = simulate(system, "jacobi", stop_time=0.01)
    assert lc.data.dtype == ours.data.dtype
    assert np.array_equal(lc.data["time"], ours.data["time"])
    assert lc.step_ns == 1_000_000
    assert lc.error is None and lc.stopped_by == "stop time"


def test_format_comparison(packed):
    text = engines.format_comparison(report(packed, "smc-constant"))
    assert text.startswith("smc-constant: libcosim vs our Jacobi master: ")
    assert "libcosim's order of FMI calls" in text


def test_refused_step_is_reported_with_the_rows_before(packed):
    """A 2 ms step: the controller refuses it (its sample time is 1 ms) - fmi2Discard, not a crash."""
    r = libcosim.simulate(packed["gsmc-constant"], stop_time=0.02, step=0.002)
    assert r.stopped_by == "error" and r.failed == "controller"
    assert "Step not complete" in r.error
    assert len(r.data) == 1 and r.data["time"][0] == 0.0
    assert r.data["plant.vehicle_speed"][0] == pytest.approx(70 / 3.6)


def test_failed_initialization_does_not_abort_the_caller(packed, tmp_path):
    """libcosim 0.11.2 aborts its process when an FMU fails in initialization (here v0 = -5 m/s, out of
    range): isolated, the caller gets the error with the FMU's message."""
    folder = tmp_path / "bad"
    with zipfile.ZipFile(packed["gsmc-constant"]) as zf:
        zf.extractall(folder)
    ssv = folder / "resources" / "plant.ssv"
    text = ssv.read_text()
    assert 'value="19.444444444444443"' in text
    ssv.write_text(text.replace('value="19.444444444444443"', 'value="-5.0"'))
    bad = tmp_path / "bad.ssp"
    shutil.make_archive(str(bad.with_suffix("")), "zip", folder)
    bad.with_suffix(".zip").rename(bad)
    r = libcosim.simulate(bad, stop_time=0.01)
    assert r.stopped_by == "error" and len(r.data) == 0
    assert "v0" in r.error and "out of range" in r.error
    assert "SIGABRT" in r.error


def test_missing_system_raises(tmp_path):
    with pytest.raises(libcosim.LibcosimError, match="not found"):
        libcosim.simulate(tmp_path / "nothing.ssp")


def test_step_must_be_whole_nanoseconds(packed):
    with pytest.raises(libcosim.LibcosimError, match="nanoseconds"):
        libcosim.simulate(packed["pid-constant"], stop_time=0.01, step=1e-3 + 1e-13)


def test_libcosim_clock_is_what_the_emulation_uses():
    """libcosim's step t_(k+1) - t_k (integer ns / 1e9, in doubles) is not always h: cause 3."""
    h_ns = 1_000_000
    steps = {(k + 1) * h_ns / 1e9 - k * h_ns / 1e9 for k in range(3000)}
    assert 1e-3 in steps and len(steps) > 1
    assert max(abs(s - 1e-3) for s in steps) < 1e-15
    assert all(math.isclose(s, 1e-3, rel_tol=1e-12) for s in steps)


def test_cli_validate_engine_libcosim(packed):
    """`abs-cosim validate --engine libcosim SYSTEM`: both engines, every signal; exit 0 = agreement."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", "--engine", "libcosim", "gsmc-velocity",
                        "--stop-time", "0.2"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "AGREE (tolerance 0" in p.stdout and "0 problem(s) in 1 system(s)" in p.stdout


def test_a_non_ascii_tmpdir_still_runs_libcosim(fmus, tmp_path):
    """libcosim unpacks the FMUs under its process's TMPDIR; pythonfmu cannot load them from a non-ASCII
    folder, so the engine's child gets an ASCII one (cosim.files.ascii_temp_root). Before, the
    comparison below failed (libcosim's run ended without a result) whenever TMPDIR was not ASCII."""
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    odd = tmp_path / "temp ä€"
    odd.mkdir()
    env = {**os.environ, "PYTHONPATH": str(root), "TMPDIR": str(odd), "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", "--engine", "libcosim", "gsmc-constant",
                        "--stop-time", "0.2"], cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 problem(s) in 1 system(s)" in p.stdout
    assert os.listdir(odd) == []
