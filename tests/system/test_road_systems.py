"""The mu-jump systems (cosim.registry.ROAD_SYSTEMS) through the real FMUs, and ``abs-cosim run --road``.

Expected numbers: ``cosim.engines.road_loop`` - the plant, road, reference and controller classes
without FMI, sampled with each algorithm's convention (its module docstring) - given the systems'
parameter values (``cosim.scenario.system``, which are also their SSVs: tests/system/test_ssp.py).
The FMUs compute with the same floating-point operations in the same order, so the agreement asked
for is 1e-12 over every column and row (measured: 0), with the same number of rows, as for the
paper's systems (tests/system/test_cosim_fmus.py).

Plausibility of every system (through the road loop): the car stops within the systems' 10 s, the
road changes once, at the profile's distance, while the car is still braking above the ABS's 3 m/s.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import registry, scenario
from cosim.engines import road_loop
from cosim.run import simulate
from cosim.ssp import SSP_SOURCES, read_system

ROOT = Path(__file__).resolve().parents[2]
TOLERANCE = 1e-12
#: one system per controller, both transitions, both speeds and both reference variants among them
THROUGH_FMUS = ["pid-dry-snow-70kmh-known", "gpid-snow-dry-40kmh-initial", "smc-snow-dry-70kmh-known",
                "gsmc-dry-snow-40kmh-initial"]


def differences(a, b):
    n = min(len(a), len(b))
    return {c: float(np.max(np.abs(a[c][:n].astype(float) - b[c][:n].astype(float)))) for c in b.dtype.names}


@pytest.mark.parametrize("algorithm", road_loop.ALGORITHMS)
@pytest.mark.parametrize("name", THROUGH_FMUS)
def test_fmus_equal_the_road_loop(fmus, name, algorithm):
    with read_system(SSP_SOURCES / name, fmu_dir=fmus["AbsRig"].parent) as system:
        result = simulate(system, algorithm)
    assert result.error is None and result.stopped_by == "plant.stopped"
    core = road_loop.run_system(name, algorithm)
    assert len(result.data) == len(core)
    diff = differences(result.data, core)
    worst = max(diff, key=diff.get)
    assert diff[worst] <= TOLERANCE, f"{worst} differs by {diff[worst]:.3g}"


def test_a_road_along_time_through_the_fmus_equals_the_road_loop(fmus):
    """position = time: the road's output follows the clock, not the distance (fmus/RoadProfile.py)."""
    name = "pid-dry-snow-40kmh-known"
    road = {"position": "time", "segments": 2, "surface_1": "dry", "surface_2": "ice", "start_2": 0.2,
            "ramp_2": 0.05}
    with read_system(SSP_SOURCES / name, fmu_dir=fmus["AbsRig"].parent) as system:
        result = simulate(system, "jacobi", {"road": road})
    core = road_loop.run_system(name, "jacobi", {"road": road})
    assert result.error is None and len(result.data) == len(core)
    assert max(differences(result.data, core).values()) <= TOLERANCE
    t, q = core["time"], core["road.road_factor"]
    assert np.all(q[t < 0.2 - 1e-9] == 1.0) and np.all(q[t > 0.25 + 1e-9] == 0.043)
    assert 0.043 < q[np.searchsorted(t, 0.225)] < 1.0          # along the ramp


@pytest.mark.parametrize("name", list(registry.ROAD_SYSTEMS))
def test_every_mu_jump_system_brakes_across_its_change(name):
    system = registry.ROAD_SYSTEMS[name]
    data = road_loop.run_system(name, "jacobi")
    assert data["plant.stopped"][-1] and data["time"][-1] < scenario.STOP_TIME
    segments = data["road.segment"]
    k = int(np.flatnonzero(segments == 2)[0])
    assert set(segments[:k]) == {1} and set(segments[k:]) == {2}
    assert data["plant.distance"][k - 1] >= system.jump > data["plant.distance"][k - 2]   # Jacobi: one step late
    assert data["plant.vehicle_speed"][k] > 3.0 * 2                   # well above the ABS's switch-off speed
    before, after = (1.0, 0.162) if system.before == "dry" else (0.162, 1.0)
    assert data["road.road_factor"][0] == before and data["road.road_factor"][-1] == after


def test_reference_variants_differ_only_after_the_change():
    known = road_loop.run_system("pid-dry-snow-70kmh-known")
    initial = road_loop.run_system("pid-dry-snow-70kmh-initial")
    k = int(np.flatnonzero(known["road.segment"] == 2)[0])
    assert np.array_equal(known[:k + 1], initial[:k + 1])
    assert not np.array_equal(known["reference.slip_ref"][k + 2:k + 10], initial["reference.slip_ref"][k + 2:k + 10])


# -- abs-cosim run --road --------------------------------------------------------------------------------
def cli(*args, timeout=600):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_run_road_puts_a_mu_jump_system_on_another_road(fmus, tmp_path):
    out = tmp_path / "ice.csv"
    p = cli("run", "smc-dry-snow-70kmh-known", "--road", "dry:0,ice*0.5:3+1", "-o", out, "--stop-time", "0.5")
    assert p.returncode == 0, p.stdout + p.stderr
    core = road_loop.run_system("smc-dry-snow-70kmh-known", "jacobi",
                                {"road": {"segments": 2, "surface_2": "ice", "scale_2": 0.5, "start_2": 3.0,
                                          "ramp_2": 1.0}, "controller": {"road": "dry"}}, stop_time=0.5)
    import csv

    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(core)
    assert [float(r["road.road_factor"]) for r in rows] == list(core["road.road_factor"])
    assert [float(r["plant.slip"]) for r in rows] == list(core["plant.slip"])


@pytest.mark.parametrize("args, message", [
    (["gsmc-velocity", "--road", "dry:0,ice:5"], "the system has no road component"),
    (["gsmc-dry-snow-70kmh-known", "--road", "dry:0,lava:5"], "surface 'lava' is not allowed"),
    (["gsmc-dry-snow-70kmh-known", "--road", "dry:2"], "must start at 0"),
    (["gsmc-dry-snow-70kmh-known", "--param", "road.surface_2=tar"], "road.surface_2 = 'tar' is not allowed: "
                                                                     "must be one of 'dry' (0)"),
    (["gsmc-dry-snow-70kmh-know"], "unknown system 'gsmc-dry-snow-70kmh-know'"),
])
def test_bad_road_is_one_clear_line(fmus, args, message):
    p = cli("run", *args)
    assert p.returncode == 2, p.stdout + p.stderr
    assert message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_readable_names_set_choices_through_param(fmus, tmp_path):
    out = tmp_path / "snow.csv"
    p = cli("run", "pid-velocity", "--param", "plant.friction_model=lugre", "--param", "plant.road=snow",
            "--stop-time", "0.2", "-o", out)
    assert p.returncode == 0, p.stdout + p.stderr
    by_code = tmp_path / "code.csv"
    p = cli("run", "pid-velocity", "--param", "plant.friction_model=1", "--param", "plant.road=2",
            "--stop-time", "0.2", "-o", by_code)
    assert p.returncode == 0 and out.read_text() == by_code.read_text()
