"""hosts/compare_csv.py ``simulate``: one FMU driven from an input CSV with fmusim's calling sequence.

Expected numbers: a closed-loop run of the system through cosim's Jacobi master (cosim.run.simulate,
the scenario's parameters). In that master every FMU gets, at t_k, the outputs the others had at
t_k and is then stepped to t_k + h; so one component alone, fed the loop's recorded values of its
inputs, with the same parameters, computes the same floating-point operations and must reproduce
its own columns of the loop exactly (asked: max |difference| <= 1e-12; measured 0.0). The input
file goes through the CSV writer (repr, round-trip exact), so the FMU sees the very same doubles.
"""
import importlib.util
from pathlib import Path

import pytest

from cosim import registry, scenario
from cosim.run import simulate
from cosim.ssp import SSP_SOURCES, read_system

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("compare_csv", ROOT / "hosts" / "compare_csv.py")
cc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cc)

TOLERANCE = 1e-12
STOP = 0.8            # [s] long enough for the controllers to leave saturation (ABS active from ~0.05 s)
CONTROLLER_INPUTS = [("slip", "plant.slip_measured"), ("slip_ref", "reference.slip_ref"),
                     ("omega1", "plant.omega1_measured"), ("omega2", "plant.omega2_measured"),
                     ("vehicle_speed", "plant.vehicle_speed")]


def loop(fmus, name):
    controller, reference = registry.SYSTEMS[name]
    values = scenario.scenario(controller, reference)
    system = read_system(SSP_SOURCES / name, fmu_dir=fmus["AbsRig"].parent)
    result = simulate(system, "jacobi", values, stop_time=STOP, step=scenario.STEP)
    assert result.error is None, result.error
    data = result.data
    header = list(data.dtype.names)
    rows = [[float(row[n]) for n in header] for row in data]
    return system, values, header, rows


def run_alone(tmp_path, fmu, header, rows, inputs, start_values):
    names, table = cc.pick_columns(header, rows, inputs)
    cc.write_csv(tmp_path / "in.csv", names, table)
    stop = table[-1][0]
    return cc.simulate(fmu, tmp_path / "in.csv", stop, scenario.STEP, start_values=start_values)


@pytest.mark.parametrize("name", ["pid-constant", "gsmc-velocity"])
def test_controller_alone_reproduces_the_closed_loop(fmus, tmp_path, name):
    system, values, header, rows = loop(fmus, name)
    fmu = system.components["controller"]
    out_header, out_rows = run_alone(tmp_path, fmu, header, rows, CONTROLLER_INPUTS, values["controller"])
    outputs = out_header[1:]
    assert {"brake_torque", "slip_predicted"} <= set(outputs)
    expected = cc.pick_columns(header, rows, [(o, f"controller.{o}") for o in outputs])
    diffs, n = cc.compare((out_header, out_rows), expected)
    assert n == len(rows) == round(STOP / scenario.STEP) + 1
    assert max(diffs.values()) <= TOLERANCE, diffs


def test_plant_alone_reproduces_the_closed_loop(fmus, tmp_path):
    system, values, header, rows = loop(fmus, "smc-constant")
    fmu = system.components["plant"]
    out_header, out_rows = run_alone(tmp_path, fmu, header, rows, [("brake_torque", "controller.brake_torque")],
                                     values["plant"])
    outputs = out_header[1:]
    assert {"omega1", "vehicle_speed", "slip_measured", "stopped"} <= set(outputs)
    expected = cc.pick_columns(header, rows, [(o, f"plant.{o}") for o in outputs])
    diffs, n = cc.compare((out_header, out_rows), expected)
    assert n == len(rows)
    assert max(diffs.values()) <= TOLERANCE, diffs


def test_last_step_is_shortened_to_the_stop_time(fmus):
    """No input file: the plant from its start values; stop time 2.5 steps -> points 0, h, 2h, 2.5h."""
    header, rows = cc.simulate(fmus["AbsRig"], None, 2.5 * scenario.STEP, scenario.STEP)
    assert [r[0] for r in rows] == [0.0, 0.001, 0.002, 0.0025]
    assert header[0] == "time" and "omega1" in header


def test_bad_step_and_input_type_are_refused(fmus, tmp_path):
    with pytest.raises(ValueError, match="step = 0.0: must be a finite number > 0"):
        cc.simulate(fmus["AbsRig"], None, 1.0, 0.0)
    with pytest.raises(ValueError, match="stop time = 0.0: must be a finite number > the start time"):
        cc.simulate(fmus["AbsRig"], None, 0.0, 1e-3)
    unknown = tmp_path / "unknown.csv"
    unknown.write_text("time,torque\n0,1\n")
    with pytest.raises(ValueError, match="column 'torque' is no variable of AbsRig.fmu; inputs: brake_torque"):
        cc.simulate(fmus["AbsRig"], unknown, 0.01, 1e-3)
    parameter = tmp_path / "parameter.csv"
    parameter.write_text("time,v0\n0,10\n")
    with pytest.raises(ValueError, match="column 'v0' is a fixed Real parameter; only continuous Real inputs"):
        cc.simulate(fmus["AbsRig"], parameter, 0.01, 1e-3)
