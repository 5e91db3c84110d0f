"""The closed loop exported as ONE co-simulation FMU (cosim.export: fmpy's container FMU).

Expected numbers come from our own master (cosim.run.simulate) on the same SSP: the container steps
every nested FMU, then passes the connections in order, which with the order of
``cosim.export.ordered_connections`` is our Gauss-Seidel algorithm. Same FMU code, same FMI calls in
the same order: the trajectories are expected bit for bit (measured max |difference| 0.0 on every
signal, once the initialization-mode values agree: see test_paper_scenario_matches_gauss_seidel);
the tests allow 1e-12, far below the one-step delay of Jacobi (measured 4.9 N.m on the torque).
Row k of simulate_fmu and row k of the master are both at t_k = k h: no offset to align.
"""
import zipfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

from cosim.export import SIGNALS, ExportError, export_system, ordered_connections
from cosim.master import Connection
from cosim.run import simulate
from cosim.ssp import SystemDescription, pack, read_system

ROOT = Path(__file__).resolve().parents[2]
STOP = 2.6            # [s] every system of the scenario is at rest before (no stop condition in the FMU)
STEP = 1e-3
TOL = 1e-12
SYSTEMS = ("gsmc-constant", "pid-velocity")


@pytest.fixture(scope="module")
def systems(fmus):
    """Name -> SystemDescription of the systems under test (cleaned up at the end of the module)."""
    with ExitStack() as stack:
        yield {name: stack.enter_context(read_system(pack(name, ROOT / "build" / "ssp",
                                                          fmu_dir=ROOT / "build" / "fmus")[0]))
               for name in SYSTEMS}


@pytest.fixture(scope="module")
def exported(systems, tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    return {name: export_system(system, folder / f"{name}.fmu") for name, system in systems.items()}


def run_container(path, start_values=None):
    from fmpy import simulate_fmu

    return simulate_fmu(str(path), output_interval=STEP, stop_time=STOP, start_values=start_values or {})


def run_master(system, algorithm, parameters=None):
    result = simulate(system, algorithm, parameters=parameters, stop_time=STOP, stop_when=None)
    assert result.error is None, result.error
    return result.data


def differences(container, master) -> dict[str, float]:
    """Max |container - master| per exported signal, row k against row k (both at t_k = k h)."""
    assert len(container) == len(master) == round(STOP / STEP) + 1
    assert np.abs(container["time"] - master["time"]).max() < 1e-12
    return {out: float(np.abs(container[out].astype(float) - master[ref].astype(float)).max())
            for out, ref in SIGNALS.items()}


def init_mode_outputs_follow_parameters(path) -> bool:
    """Do the FMUs compute their outputs in initialization mode from the parameters set before it?

    The container passes its connections once in initialization mode, before the nested FMUs leave
    it; our master hands values over only after each FMU has left it. The two agree at t_0 only when
    the outputs read in initialization mode already use the parameters."""
    from cosim.slave import FmuSlave

    with FmuSlave(path, "probe") as fmu:
        fmu.setup(0.0)
        fmu.set_values({"v0": 10.0})
        fmu.enter_initialization()
        speed = fmu.get_values(["vehicle_speed"])["vehicle_speed"]
        fmu.exit_initialization()
    return speed == 10.0


# -- the FMU --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SYSTEMS)
def test_exported_fmu_passes_fmpy_validation(exported, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(exported[name])) == []


def test_model_description_exposes_signals_and_parameters(exported, systems, tmp_path):
    from fmpy import read_model_description

    md = read_model_description(str(exported["gsmc-constant"]))
    variables = {v.name: v for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert outputs == list(SIGNALS)
    assert variables["stopped"].type == "Boolean" and variables["vehicle_speed"].unit == "m/s"
    assert not [v for v in md.modelVariables if v.causality == "input"]
    assert md.coSimulation.modelIdentifier == "container_fmu"
    assert float(md.defaultExperiment.stopTime) == STOP and float(md.defaultExperiment.stepSize) == STEP
    # every value of the SSVs is a parameter <component>.<variable> with that value as start
    expected = {f"{c}.{k}": v for c, values in systems["gsmc-constant"].parameters.items() for k, v in values.items()}
    parameters = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    assert set(parameters) == set(expected)
    assert float(parameters["plant.v0"].start) == expected["plant.v0"]
    assert parameters["controller.n"].start == "5"
    # the choices are Integers in the SSVs (cosim/ssp.py: no ssv:String), so they are container parameters
    # with their codes: reference.mode 0 (constant) here, 1 (velocity) in a velocity system
    assert parameters["reference.mode"].type == "Integer" and parameters["reference.mode"].start == "0"
    assert parameters["plant.friction_model"].start == "0"
    velocity = read_model_description(str(exported["pid-velocity"]))
    assert {v.name: v.start for v in velocity.modelVariables}["reference.mode"] == "1"
    # fmpy's own archive holds a stray "Container.zip" (it zips the folder into itself): not ours
    names = zipfile.ZipFile(exported["gsmc-constant"]).namelist()
    assert "resources/container.json" in names and not [n for n in names if n.endswith("Container.zip")]
    # the same export gives the same file (GUID derived from the content, fixed zip time stamps)
    again = export_system(systems["gsmc-constant"], tmp_path / "again.fmu")
    assert again.read_bytes() == exported["gsmc-constant"].read_bytes()


def test_unknown_signal_is_refused(systems, tmp_path):
    with pytest.raises(ExportError, match="plant has no variable 'nope'"):
        export_system(systems["gsmc-constant"], tmp_path / "x.fmu", signals={"x": "plant.nope"})
    with pytest.raises(ExportError, match="has causality input, not output"):
        export_system(systems["gsmc-constant"], tmp_path / "x.fmu", signals=["plant.brake_torque"])
    assert not list(tmp_path.iterdir()), "a refused export leaves nothing behind"


def test_connections_are_ordered_sources_first():
    """Whatever the SSD's order, the plant (no feedthrough) is read first, then the reference, then the
    controller, whose torque goes back to the plant: Gauss-Seidel in the container."""
    conns = [Connection("controller", "brake_torque", "plant", "brake_torque"),
             Connection("reference", "slip_ref", "controller", "slip_ref"),
             Connection("plant", "vehicle_speed", "reference", "vehicle_speed"),
             Connection("plant", "slip_measured", "controller", "slip")]
    system = SystemDescription("x", {"plant": Path(), "reference": Path(), "controller": Path()}, conns, {}, STEP)
    order = ordered_connections(system, {"plant": False, "reference": True, "controller": True})
    assert [c.source for c in order] == ["plant", "plant", "reference", "controller"]
    loop = SystemDescription("x", {"a": Path(), "b": Path()},
                             [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")], {}, STEP)
    with pytest.raises(ExportError, match="algebraic loop"):
        ordered_connections(loop, {"a": True, "b": True})


# -- trajectories -----------------------------------------------------------------------------------
def test_container_is_gauss_seidel_not_jacobi(exported, systems):
    """gsmc-constant without measurement noise (set through the container's parameter plant.noise_power):
    the FMUs' initialization-mode outputs then coincide with the initialized ones (see the next test),
    and the container reproduces Gauss-Seidel exactly. Measured: 0.0 on every signal but the torque at
    t_0 (2.2e-16); Jacobi differs by the one-step torque delay (measured 4.9 N.m)."""
    container = run_container(exported["gsmc-constant"], {"plant.noise_power": 0.0})
    quiet = {"plant": {"noise_power": 0.0}}
    gs = differences(container, run_master(systems["gsmc-constant"], "gauss-seidel", quiet))
    assert max(gs.values()) <= TOL, gs
    jacobi = differences(container, run_master(systems["gsmc-constant"], "jacobi", quiet))
    assert jacobi["brake_torque"] > 1.0 and jacobi["distance"] > 1e-3, jacobi
    stop = np.argmax(container["stopped"])
    assert container["stopped"][stop] and 2.0 < container["time"][stop] < STOP, "the car stops before STOP"


@pytest.mark.parametrize("name", SYSTEMS)
def test_paper_scenario_matches_gauss_seidel(exported, systems, fmus, name):
    """The paper's scenario as exported (SSV values, noise on). The container passes its connections
    while the FMUs are in initialization mode, so exact agreement needs initialization-mode outputs
    that already use the parameters: the FMUs build their core in enter_initialization_mode for that
    (before, the first controller step differed: gsmc-constant 4.9e-5 N.m, pid-velocity 8.4e-2 N.m on
    the torque). Measured 0.0 on every signal of both systems."""
    assert init_mode_outputs_follow_parameters(fmus["AbsRig"])
    container = run_container(exported[name])
    diff = differences(container, run_master(systems[name], "gauss-seidel"))
    np.testing.assert_array_equal(container["stopped"][:1], [False])
    assert max(diff.values()) <= TOL, diff
