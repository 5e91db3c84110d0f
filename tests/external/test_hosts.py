"""The host matrix: the same packed ``.ssp`` (unchanged) in every engine we can run here, compared with our
own master on ``plant.slip``, ``plant.vehicle_speed`` and ``controller.brake_torque`` (docs/HOSTS.md).

Rows, each run to standstill (the paper's scenario, 1 ms):

* **our master** (``cosim.run.simulate``, FMUs through fmpy): the reference, Jacobi and Gauss-Seidel.
* **libcosim** (``cosim.engines.libcosim``): Jacobi with the same call order once initialized; expected
  and measured bit-exact (0.0) on every row (tests/external/test_libcosim.py checks every signal).
* **ecos** (``cosim.engines.ecos``, ecospy 0.7.2): the ``.ssp`` as built, ``init(parameter_set=
  cosim.ssp.PARAMETER_SET)``. Its stepping is Jacobi too (the module docstring has its call order from
  ecos's source), so the plant's signals are bit-exact row by row (measured 0.0). ecos reads every
  output once more *after* passing the connections and setting the inputs, so a feedthrough output
  (the controller's torque) is recorded as computed from y_k at t_k: its row k is our master's row
  k + 1, exactly (measured 0.0 on the shifted rows; 4.8 N.m (GSMC) / 9.03 N.m (PID) unshifted, the
  size of one step's torque change). Both stop at the same row.
* **container FMU** (``abs-cosim export``, ``cosim.export``, through ``fmpy.simulate_fmu``): its
  algorithm is our Gauss-Seidel (the docstring of ``cosim.export``); bit-exact with it (measured 0.0).
  It has no stop condition: compared over our master's rows.
* The C host row is tests/external/test_c_host.py (the FMUs from a C program without Python).

Also checked: ecos applies every SSV value (read back after ``init``), and documents that ecos 0.7.2
applies *no* parameter set on a plain ``init()`` (the FMUs then run on their start values: no noise).
"""
from pathlib import Path

import numpy as np
import pytest

from cosim import ssp
from cosim.run import simulate

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ["gsmc-constant", "pid-constant", "pid-velocity"]
SIGNALS = ["plant.slip", "plant.vehicle_speed", "controller.brake_torque"]
PLANT_SIGNALS = ["plant.slip", "plant.vehicle_speed"]
FEEDTHROUGH_SIGNALS = ["controller.brake_torque"]
#: container output name of each compared signal (cosim.export.SIGNALS)
CONTAINER = {"plant.slip": "slip", "plant.vehicle_speed": "vehicle_speed", "controller.brake_torque": "brake_torque"}
TOLERANCE = 0.0          # same FMU code, same doubles, same order of calls: bit for bit (see above)

_cache: dict = {}


def cached(key, make):
    if key not in _cache:
        _cache[key] = make()
    return _cache[key]


def master(packed, name, algorithm="jacobi"):
    def run():
        with ssp.read_system(packed[name]) as system:
            result = simulate(system, algorithm)
        assert result.error is None, result.error
        assert result.stopped_by == "plant.stopped"
        return result.data
    return cached(("master", str(packed[name]), algorithm), run)


def worst(a, b, names, shift=0):
    """Max |a - b| per signal over the common rows, with a's row k against b's row k + shift."""
    n = min(len(a), len(b) - shift)
    return {s: float(np.max(np.abs(a[s][:n].astype(float) - b[s][shift:shift + n].astype(float)))) for s in names}


# -- ecos ---------------------------------------------------------------------------------------------
def ecos_run(ecos_engine, packed, name, parameter_set=ssp.PARAMETER_SET):
    def run():
        result = ecos_engine.simulate(packed[name], parameter_set=parameter_set)
        assert result.error is None, result.error
        return result
    return cached(("ecos", name, parameter_set), run)


@pytest.mark.parametrize("name", SYSTEMS)
def test_ecos_applies_every_ssv_value_of_the_one_parameter_set(ecos_engine, packed, name):
    result = ecos_run(ecos_engine, packed, name)
    with ssp.read_system(packed[name]) as system:
        expected = system.parameters
    for comp, values in expected.items():
        for var, value in values.items():
            assert result.parameters[comp][var] == value, (comp, var)
    # values that differ from the FMUs' start values, so a dropped set shows
    assert result.parameters["plant"]["noise_power"] == 1e-8
    assert result.parameters["reference"]["mode"] == (1 if name.endswith("velocity") else 0)   # the codes


@pytest.mark.parametrize("name", SYSTEMS)
def test_ecos_plant_signals_are_our_jacobi_masters_row_by_row(ecos_engine, packed, name):
    result = ecos_run(ecos_engine, packed, name)
    ours = master(packed, name)
    assert result.stopped_by == "plant.stopped" and len(result.data) == len(ours)
    assert np.array_equal(result.data["time"], ours["time"])
    assert worst(result.data, ours, PLANT_SIGNALS) == {s: TOLERANCE for s in PLANT_SIGNALS}


@pytest.mark.parametrize("name", SYSTEMS)
def test_ecos_records_the_torque_one_row_early(ecos_engine, packed, name):
    """ecos's row k of the controller's torque is our master's row k + 1 (the value computed from y_k,
    applied over [t_k+1, t_k+2) in both); at t_0 both hold the initialization's torque."""
    result = ecos_run(ecos_engine, packed, name)
    ours = master(packed, name)
    assert worst(result.data, ours, FEEDTHROUGH_SIGNALS, shift=1) == {s: TOLERANCE for s in FEEDTHROUGH_SIGNALS}
    assert result.data["controller.brake_torque"][0] == ours["controller.brake_torque"][0]
    # not a vacuous shift: unshifted, the torques differ by a step's change of torque
    assert worst(result.data, ours, FEEDTHROUGH_SIGNALS)["controller.brake_torque"] > 1.0


def test_ecos_plain_init_applies_no_parameter_set(ecos_engine, packed):
    """ecos 0.7.2 applies a set only when init() names it (src/ecos/simulation.cpp): a plain init()
    runs the FMUs on their start values (no measurement noise), which changes the stop."""
    result = ecos_run(ecos_engine, packed, "gsmc-constant", parameter_set=None)
    assert result.parameters["plant"]["noise_power"] == 0.0
    ours = master(packed, "gsmc-constant")
    assert worst(result.data, ours, PLANT_SIGNALS)["plant.slip"] > 1e-4


# -- libcosim -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SYSTEMS[:2])
def test_libcosim_is_our_jacobi_master(packed, name):
    from cosim.engines import libcosim

    result = libcosim.simulate(packed[name])
    assert result.error is None, result.error
    ours = master(packed, name)
    assert result.stopped_by == "plant.stopped" and len(result.data) == len(ours)
    assert worst(result.data, ours, SIGNALS) == {s: TOLERANCE for s in SIGNALS}


# -- the exported container FMU -----------------------------------------------------------------------
@pytest.mark.parametrize("name", SYSTEMS[:2])
def test_container_fmu_is_our_gauss_seidel_master(packed, name, tmp_path):
    from fmpy import simulate_fmu

    from cosim.export import export_system

    fmu = export_system(packed[name], tmp_path / f"{name}.fmu")
    with ssp.read_system(packed[name]) as system:
        stop = system.stop_time
    rows = simulate_fmu(str(fmu), output_interval=1e-3, stop_time=min(stop, 2.6))
    ours = master(packed, name, "gauss-seidel")
    assert len(rows) >= len(ours)                       # no stop condition: compared over our rows
    renamed = {s: rows[CONTAINER[s]] for s in SIGNALS}
    assert {s: float(np.max(np.abs(renamed[s][:len(ours)] - ours[s]))) for s in SIGNALS} == \
        {s: TOLERANCE for s in SIGNALS}
    # Gauss-Seidel is not Jacobi here: the comparison can tell the two algorithms apart
    assert worst(ours, master(packed, name), ["controller.brake_torque"])["controller.brake_torque"] > 1.0


# -- FMI 3.0: the same systems with the FMI 3.0 FMUs ------------------------------------------------------
@pytest.fixture(scope="module")
def packed3(fmus3):
    """The FMI 3.0 systems (build/fmi3/ssp: the same SSD and SSVs, FMI 3.0 FMUs inside)."""
    return {name: ssp.pack(name, ROOT / "build" / "fmi3" / "ssp", fmu_dir=ROOT / "build" / "fmi3" / "fmus")[0]
            for name in SYSTEMS}


@pytest.mark.parametrize("direct", [False, True], ids=["from-the-ssp", "direct"])
@pytest.mark.parametrize("name", SYSTEMS)
def test_ecos_runs_the_fmi3_systems_as_our_jacobi_master(ecos_engine, packed, packed3, name, direct):
    """ecos on the FMI 3.0 FMUs, from the .ssp unmodified and given the FMUs, connections and parameter
    set through its API (``direct``): the same rows as our master on the FMI 3.0 FMUs, which are the
    rows of the FMI 2.0 master (tests/system/test_fmi3_systems.py); the torque one row early, as in FMI 2.0.
    Tolerance 0.0, measured: the same Python model, the same doubles, the same Jacobi order."""
    result = ecos_engine.simulate(packed3[name], direct=direct)
    assert result.error is None, result.error
    assert result.parameters["plant"]["noise_power"] == 1e-8, "the parameter set was applied"
    ours = master(packed3, name)
    assert result.stopped_by == "plant.stopped" and len(result.data) == len(ours)
    assert worst(result.data, ours, PLANT_SIGNALS) == {s: TOLERANCE for s in PLANT_SIGNALS}
    assert worst(result.data, ours, FEEDTHROUGH_SIGNALS, shift=1) == {s: TOLERANCE for s in FEEDTHROUGH_SIGNALS}
    assert worst(ours, master(packed, name), SIGNALS) == {s: 0.0 for s in SIGNALS}, "FMI 3.0 = FMI 2.0"


def test_libcosim_refuses_fmi3_with_a_message(packed3):
    """libcosim 0.0.6 reads FMI 1.0 and 2.0 only: the FMI 3.0 systems are for the other engines."""
    from cosim.engines import libcosim

    with pytest.raises(libcosim.LibcosimError, match="Unsupported FMI version for FMU"):
        libcosim.simulate(packed3["pid-constant"])
