"""Mu-jump systems (a road component, the road changing under the wheel) in every engine we run here,
unchanged, against our master (docs/HOSTS.md, "Roads that change").

Systems: a high -> low one (GSMC, dry -> snow, the reference reads the road) and a low -> high one
(PID, snow -> dry, the reference keeps the initial road), each from 70 km/h to standstill.

Expected values: our own master on the same ``.ssp``. The engines call the same FMU code on the same
doubles, so the agreement asked for is exact, as for the paper's systems (tests/external/test_hosts.py,
test_libcosim.py):

* our master, Jacobi and Gauss-Seidel: both run to standstill, and the road changes where the profile
  says: under Gauss-Seidel the road's segment at t_k is that of the plant's distance at t_k, under
  Jacobi that of the distance at t_(k-1) (one step of delay into the feedthrough road component);
* libcosim = our Jacobi master, every signal at every point (tolerance 0);
* ecos = our Jacobi master: the plant's signals row by row, and every feedthrough output (road,
  reference, controller) one row early (ecos reads the outputs again after setting the inputs; the
  module docstring of tests/external/test_hosts.py); every SSV value applied.
"""
from pathlib import Path

import numpy as np
import pytest

from cosim import registry, ssp
from cosim.checks import engines
from cosim.run import simulate

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ["gsmc-dry-snow-70kmh-known", "pid-snow-dry-70kmh-initial"]
FEEDTHROUGH = ("road.", "reference.", "controller.")

_cache: dict = {}


def cached(key, make):
    if key not in _cache:
        _cache[key] = make()
    return _cache[key]


@pytest.fixture(scope="module")
def packed(fmus):
    return {name: ssp.pack(name, ROOT / "build" / "ssp", fmu_dir=ROOT / "build" / "fmus")[0] for name in SYSTEMS}


def master(packed, name, algorithm="jacobi"):
    def run():
        with ssp.read_system(packed[name]) as system:
            result = simulate(system, algorithm)
        assert result.error is None, result.error
        return result
    return cached((name, algorithm), run)


def differences(a, b, names, shift=0):
    n = min(len(a), len(b) - shift)
    return {s: float(np.max(np.abs(a[s][:n].astype(float) - b[s][shift:shift + n].astype(float)))) for s in names}


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_master_runs_to_standstill_across_the_change(packed, name, algorithm):
    result = master(packed, name, algorithm)
    data = result.data
    assert result.stopped_by == "plant.stopped"
    jump = registry.ROAD_SYSTEMS[name].jump
    crossed = data["plant.distance"] >= jump
    if algorithm == "jacobi":                    # the road reads the distance of the previous point
        crossed = np.concatenate([[False], crossed[:-1]])
    assert np.array_equal(data["road.segment"] == 2, crossed)
    assert crossed.any() and not crossed.all()


@pytest.mark.parametrize("name", SYSTEMS)
def test_libcosim_equals_our_jacobi_master(packed, name):
    report = engines.compare_engines(packed[name], stop_time=None)
    assert report["ok"], engines.format_comparison(report)
    assert report["stopped_by"] == {"libcosim": "plant.stopped", "master": "plant.stopped"}
    assert "road.road_factor" in report["signals"] and report["parameter_problems"] == []


@pytest.mark.parametrize("name", SYSTEMS)
def test_ecos_equals_our_jacobi_master(ecos_engine, packed, name):
    result = cached(("ecos", name), lambda: ecos_engine.simulate(packed[name]))
    assert result.error is None, result.error
    ours = master(packed, name).data
    assert result.stopped_by == "plant.stopped" and len(result.data) == len(ours)
    plant = [s for s in result.data.dtype.names if s.startswith("plant.")]
    through = [s for s in result.data.dtype.names if s.startswith(FEEDTHROUGH)]
    assert "road.road_factor" in through
    assert differences(result.data, ours, plant) == dict.fromkeys(plant, 0.0)
    assert differences(result.data, ours, through, shift=1) == dict.fromkeys(through, 0.0)
    with ssp.read_system(packed[name]) as system:
        expected = system.parameters
    assert {c: {v: result.parameters[c][v] for v in values} for c, values in expected.items()} == expected
