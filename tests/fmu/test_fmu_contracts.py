"""FMI contracts of the FMUs, through fmpy on the built FMUs (fmus/abs_cosim_fmi.py, ``CoreModel``).

* fmi2GetFMUstate / fmi2SetFMUstate restore everything: stepping on from a restored state reproduces
  the run bit for bit (noise on, so the random generator is part of the state), and one state can be
  restored twice. Before, both returned fmi2OK and restored nothing.
* A step that is NaN, infinite or negative, or a communication point that goes back or jumps ahead
  (not the previous point plus the previous step), is refused with fmi2Discard and a log message
  naming it; the instance steps on normally from the right point afterwards.
* Controller inputs beyond the physical range (>= 1e308 gave sliding_variable = inf with fmi2OK)
  are refused like NaN: the read keeps the last outputs, which stay finite, and the step is refused.
* The declared capabilities (``capabilities()``): state yes, serialisation no, a variable step only
  for the FMUs without a sample time (FMI 3.0: and the sample time as the fixed internal step).

The behaviour is checked on the FMI 2.0 and the FMI 3.0 FMUs alike (the ``built`` fixture): one
adapter, two faces.
"""
import math
import sys

import pytest

from cosim import registry

from cosim.slave import FmuError, FmuSlave

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "fmus"))

FMUS = list(registry.FMU_NAMES)           # every FMU of the project
#: Inputs held during the runs: a braking wheel at 70 km/h (values of the paper's scenario).
INPUTS = {"brake_torque": 5.0, "vehicle_speed": 19.4, "slip": 0.1, "slip_ref": 0.2, "omega1": 170.0,
          "omega2": 196.0}
H = 1e-3


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def built(request, fmus, fmus3):
    """The FMUs of one FMI version."""
    return fmus if request.param == 2 else fmus3


def start(fmus, name, parameters=None):
    slave = FmuSlave(fmus[name], name)
    slave.initialize(parameters or {})
    return slave


def drive(slave, k0, k1):
    """Steps k0..k1-1 with :data:`INPUTS`; every Real output after each step."""
    inputs = {n: v for n, v in INPUTS.items() if n in slave.names("input")}
    outputs = [n for n in slave.names("output") if slave.variable(n).type == "Real"]
    rows = []
    for k in range(k0, k1):
        slave.set_values({n: v * (1.0 - 1e-3 * k) for n, v in inputs.items()})   # a slowly braking car
        slave.do_step(k * H, H)
        rows.append(list(slave.get_values(outputs).values()))
    return rows


@pytest.mark.parametrize("name", FMUS)
def test_a_restored_state_reproduces_the_run_bit_for_bit(built, name):
    # the road changes in the window compared (dry to ice, ramped over 0.1 s to 0.2 s of time)
    params = {"AbsRig": {"noise_power": 1e-5}, "SlipReference": {"mode": "velocity"},
              "RoadProfile": {"position": "time", "segments": 2, "surface_2": "ice", "start_2": 0.1,
                              "ramp_2": 0.1}}.get(name, {})
    slave = start(built, name, params)
    try:
        drive(slave, 0, 50)
        state = slave.fmu.getFMUState()
        first = drive(slave, 50, 250)
        slave.fmu.setFMUState(state)
        second = drive(slave, 50, 250)
        slave.fmu.setFMUState(state)
        third = drive(slave, 50, 250)
        slave.fmu.freeFMUState(state)
        assert first == second == third
        assert any(a != b for a, b in zip(first[0], first[-1]))   # the run does move: a real check
    finally:
        slave.close()


@pytest.mark.parametrize("name", ["AbsRig", "GraySmcController"])
@pytest.mark.parametrize("time, step, words", [
    (1 * H, float("nan"), "nan is not allowed"),
    (1 * H, float("inf"), "inf is not allowed"),
    (1 * H, -H, "-0.001 is not allowed"),
    (0.0, H, "not the end of the previous step"),          # back to the previous point
    (5 * H, H, "not the end of the previous step"),        # jumping ahead
])
def test_a_bad_step_or_communication_point_is_refused(built, name, time, step, words):
    slave = start(built, name)
    try:
        drive(slave, 0, 1)
        with pytest.raises(FmuError) as info:
            slave.do_step(time, step)
        assert info.value.status == "discard" and words in slave.log[-1], slave.log[-1]
        drive(slave, 1, 3)                                   # the right point still works
    finally:
        slave.close()


@pytest.mark.parametrize("name", ["SmcController", "GraySmcController", "PidController", "GrayPidController"])
@pytest.mark.parametrize("value", [1e308, -1e308, 1e7])
def test_a_controller_input_beyond_the_physical_range_is_refused(built, name, value):
    slave = start(built, name)
    try:
        drive(slave, 0, 2)
        slave.set_values({n: (value if n == "slip" else v) for n, v in INPUTS.items() if n in slave.names("input")})
        outputs = slave.get_values([n for n in slave.names("output") if slave.variable(n).type == "Real"])
        assert all(math.isfinite(v) for v in outputs.values()), outputs
        assert "slip = " in slave.log[-1] and "physical range" in slave.log[-1], slave.log[-1]
        with pytest.raises(FmuError) as info:
            slave.do_step(2 * H, H)
        assert info.value.status == "discard"
    finally:
        slave.close()


@pytest.mark.parametrize("name, variable_step", [("AbsRig", True), ("SlipReference", True),
                                                 ("PidController", False), ("GraySmcController", False)])
def test_declared_capabilities(name, variable_step):
    module = __import__(name)
    caps = getattr(module, name).capabilities()
    assert caps == {"canGetAndSetFMUstate": True, "canSerializeFMUstate": False,
                    "canHandleVariableCommunicationStepSize": variable_step}
    fixed = {} if variable_step else {"fixedInternalStepSize": 1e-3}     # Ts, controllers/parameters.py
    assert getattr(module, name).capabilities(3) == {"canGetAndSetFMUState": True, "canSerializeFMUState": False,
                                                     "canHandleVariableCommunicationStepSize": variable_step, **fixed}


@pytest.mark.parametrize("name", FMUS)
def test_model_description_declares_the_capabilities(fmus, name):
    """The built FMU's CoSimulation element says what the adapter does (``cosim.build`` passes the
    matching ``pythonfmu build`` options; pythonfmu's defaults said no state and a variable step)."""
    from fmpy import read_model_description

    cosim = read_model_description(str(fmus[name])).coSimulation
    caps = getattr(__import__(name), name).capabilities()
    assert {key: getattr(cosim, key) for key in caps} == caps


@pytest.mark.parametrize("name", FMUS)
def test_fmi3_model_description_declares_the_capabilities_and_nothing_more(fmus3, name):
    """The FMI 3.0 FMU's CoSimulation element as written (pythonfmu3 alone writes one flag from a stale
    loop variable and drops fixedInternalStepSize): the adapter's capabilities, no event mode, no
    intermediate update, no early return, and no other interface (Model Exchange, Scheduled Execution)."""
    import zipfile
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(fmus3[name]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert [e.tag for e in root if e.tag in ("CoSimulation", "ModelExchange", "ScheduledExecution")] == ["CoSimulation"]
    cosim = root.find("CoSimulation").attrib
    caps = getattr(__import__(name), name).capabilities(3)
    assert {key: cosim.get(key) for key in caps} == {k: str(v).lower() if isinstance(v, bool) else repr(v)
                                                      for k, v in caps.items()}
    for flag in ("hasEventMode", "providesIntermediateUpdate", "mightReturnEarlyFromDoStep",
                 "canReturnEarlyAfterIntermediateUpdate", "providesEvaluateDiscreteStates"):
        assert cosim.get(flag, "false") == "false", flag
