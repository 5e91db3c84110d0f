"""Through the real FMUs, each master algorithm equals the plain-Python core loop with its convention.

Expected numbers: ``cosim.engines.core_loop.run`` - the same plant, reference and controller classes
without FMI, stepped with the sampling convention of each algorithm (its module docstring and
cosim/master.py's state them) - given the scenario's parameters (``cosim.scenario.scenario``), which
are also the parameter sets (SSVs) of the systems in ``ssp/``. The FMUs compute with the same
floating-point operations in the same order, so the agreement asked for is 1e-12 (max abs difference
over every common column and every row), with the same number of rows.

Every cell is compared, t = 0 included: the plant leaves initialization first with its input at the
start value (it has no direct feedthrough), in the master and in the core loop alike.
"""
import math

import numpy as np
import pytest

from cosim.engines.core_loop import run as core_run
from cosim import registry
from cosim import scenario
from cosim.master import Master
from cosim.run import simulate
from cosim.slave import FmuSlave
from cosim.ssp import read_system

TOLERANCE = 1e-12
#: The four controllers with the constant reference, and one PID-family and one SMC-family controller
#: with the velocity-dependent reference (all eight take ~2x the time; they agree the same way).
SYSTEMS = ["pid-constant", "gpid-constant", "smc-constant", "gsmc-constant", "pid-velocity", "gsmc-velocity"]
ALGORITHMS = ("jacobi", "gauss-seidel")

_cache: dict = {}


def pair(fmus, name, algorithm):
    """(FMU result, core loop array) for one system and algorithm, computed once per session."""
    key = (name, algorithm)
    if key not in _cache:
        controller, reference = registry.SYSTEMS[name]
        values = scenario.scenario(controller, reference)
        system = read_system(systems_folder(name), fmu_dir=fmus["AbsRig"].parent)
        # the scenario passed explicitly to both (the SSVs hold the same values; test_ssp checks that)
        result = simulate(system, algorithm, values, stop_time=scenario.STOP_TIME, step=scenario.STEP)
        core = core_run(controller, reference, plant_params=values["plant"],
                        controller_params=values["controller"], reference_params=values["reference"],
                        algorithm=algorithm, step=scenario.STEP, stop_time=scenario.STOP_TIME)
        _cache[key] = (result, core)
    return _cache[key]


def systems_folder(name):
    from cosim.ssp import SSP_SOURCES

    return SSP_SOURCES / name


def differences(a, b):
    """Column -> max abs difference over the common rows."""
    out = {}
    for col in a.dtype.names:
        if col not in b.dtype.names:
            continue
        x, y = a[col].astype(np.float64), b[col].astype(np.float64)
        n = min(len(x), len(y))
        d = np.abs(x[:n] - y[:n])
        d = np.where(np.isnan(d), np.inf, d)        # a NaN on either side is a difference, not a match
        out[col] = float(d.max()) if len(d) else 0.0
    return out


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("name", SYSTEMS)
def test_fmus_equal_core_loop(fmus, name, algorithm):
    result, core = pair(fmus, name, algorithm)
    assert result.error is None, result.error
    assert result.stopped_by == "plant.stopped"
    data = result.data
    assert set(core.dtype.names) <= set(data.dtype.names), "every core-loop column is recorded by the master"
    assert len(data) == len(core), f"{len(data)} rows through FMUs, {len(core)} in the core loop"
    assert np.array_equal(data["time"], np.arange(len(data)) * scenario.STEP)
    diff = differences(data, core)
    worst = max(diff, key=diff.get)
    assert diff[worst] <= TOLERANCE, f"{worst} differs by {diff[worst]:.3g}"


def test_algorithms_differ_by_the_jacobi_delay(fmus):
    """A sanity check that the two comparisons above are not the same comparison: Jacobi and
    Gauss-Seidel give different runs (one step of delay per connection)."""
    jacobi, _ = pair(fmus, registry.DEFAULT_SYSTEM, "jacobi")
    seidel, _ = pair(fmus, registry.DEFAULT_SYSTEM, "gauss-seidel")
    n = min(len(jacobi.data), len(seidel.data))
    assert np.max(np.abs(jacobi.data["plant.slip"][:n] - seidel.data["plant.slip"][:n])) > 1e-6


# -- failures mid-run ---------------------------------------------------------------------------
def test_controller_refusing_the_step_stops_the_run(fmus):
    """Ts = 2 ms with a 1 ms communication step: the controller FMU holds over its first fmi2DoStep (a
    step shorter than a sample, as a last step would be) and refuses the second (fmi2Discard). The run
    stops, names the controller, the time and the FMU's own message, and keeps the rows of t = 0 and
    1 ms (everything computed before the failure)."""
    system = read_system(systems_folder(registry.DEFAULT_SYSTEM), fmu_dir=fmus["AbsRig"].parent)
    result = simulate(system, "jacobi", {"controller": {"Ts": 2e-3}})
    assert result.failed == "controller"
    assert result.stopped_by == "error"
    assert "fmi2DoStep" in result.error and "fmi2Discard" in result.error
    assert "t = 0.001 s" in result.error
    assert "Ts = 0.002 s" in result.error            # the FMU's log message, carried into the error
    assert any("Ts = 0.002 s" in line for line in result.logs["controller"])
    assert len(result.data) == 2 and list(result.data["time"]) == [0.0, 0.001]
    assert math.isfinite(result.data["plant.slip"][0])


class NanAfter:
    """A real FMU slave whose batched Real outputs read NaN for ``name`` from the ``after``-th read on
    (the master's first read is the initialization's, then one per step: read n is at t_n)."""

    def __init__(self, slave, name, after):
        self.slave, self.name, self.after, self.reads = slave, name, after, 0

    def __getattr__(self, attr):
        return getattr(self.slave, attr)

    def getter(self, kind, names):
        get = self.slave.getter(kind, names)
        if kind != "Real" or self.name not in names:
            return get
        index = list(names).index(self.name)

        def nan_get():
            values = get()
            if self.reads >= self.after:
                values[index] = math.nan
            self.reads += 1
            return values
        return nan_get


def test_nan_torque_mid_run_stops_at_that_time_and_keeps_the_rows(fmus):
    """The controller's torque reads NaN at t = 0.5 s (k = 500); under Jacobi the master gives it to
    the plant before the step from t_500, and the AbsRig FMU refuses that step with fmi2Discard
    (README: NaN is refused). Expected: the plant named, t = 0.5 s, the plant's log message, and the
    501 rows t_0 .. t_500, the first 500 of them equal to the undisturbed run."""
    system = read_system(systems_folder(registry.DEFAULT_SYSTEM), fmu_dir=fmus["AbsRig"].parent)
    slaves = {name: FmuSlave(path, name) for name, path in system.components.items()}
    try:
        slaves["controller"] = NanAfter(slaves["controller"], "brake_torque", 500)
        master = Master(slaves, system.connections, system.step, system.stop_time, algorithm="jacobi",
                        parameters=system.parameters, stop_when=scenario.STOP_WHEN)
        result = master.run()
    finally:
        for slave in slaves.values():
            slave.close()
    assert result.failed == "plant"
    assert result.stopped_by == "error"
    assert "fmi2DoStep" in result.error and "fmi2Discard" in result.error
    assert "t = 0.5 s" in result.error
    message = result.logs["plant"][-1]
    assert "nan" in message.lower() and message.split("] ", 1)[-1] in result.error
    assert len(result.data) == 501 and result.data["time"][-1] == 0.5
    assert math.isnan(result.data["controller.brake_torque"][-1])
    reference, _ = pair(fmus, registry.DEFAULT_SYSTEM, "jacobi")
    for col in ("plant.slip", "plant.vehicle_speed", "controller.brake_torque"):
        assert np.array_equal(result.data[col][:500], reference.data[col][:500])
