"""The FMUs under call sequences of other hosts (all legal in FMI 2.0), driven through fmpy's raw
``FMU2Slave`` as those hosts call them (fmus/abs_cosim_fmi.py, "Call sequences of other hosts").

* ecos sets parameters *in* Initialization Mode and reads outputs there: the outputs must reflect them.
* OMSimulator's last step can be 0 s or a few 1e-13 s: a zero step is a no-op (fmi2OK, nothing
  changes); a short step is integrated by the plant and held by a sampled controller, which then
  refuses a further step; NaN and negative steps stay refused.
* cofmupy steps without an initial exchange: the inputs' start values are the scenario's operating
  point, and a controller stepped first with a zero speed (below v_min) still gets its ABS back.

Where the expected numbers come from: the plant's defaults (``plant.parameters.RIG_PARAMETERS``: v0 =
70 / 3.6 m/s, r1, r2), the controllers' safe output (``controllers/base.py``: below v_min the torque is
brake_torque_max = 9.03 N.m with abs_active False), and for "nothing changes" a second instance
driven without the extra call: the same code on the same doubles, so equality is exact.
"""
import ctypes
import math
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from controllers.parameters import REFERENCE_PARAMETERS
from plant.parameters import RIG_PARAMETERS

STEP = 1e-3
RIG = {p.name: p.value for p in RIG_PARAMETERS}
V0 = float(RIG["v0"])      # the plant's default (70 km/h; 1 ulp above 70 / 3.6)
CONTROLLERS = ["PidController", "GrayPidController", "SmcController", "GraySmcController"]


class Raw:
    """One FMU instance called directly through fmpy's FMI 2.0 wrapper (no cosim code in between)."""

    def __init__(self, path, name="x"):
        self.dir = extract(str(path))
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)          # no stop time, as OMSimulator and fmusim
        self.fatal = False

    def step_status(self, t, h):
        """fmi2DoStep called on the FMU's own function: its status (0 fmi2OK, 2 fmi2Discard ...)."""
        f = self.fmu.dll.fmi2DoStep
        f.argtypes, f.restype = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int], ctypes.c_int
        return f(self.fmu.component, t, h, 1)

    def set(self, **values):
        for name, value in values.items():
            kind = self.types[name]
            if kind == "Real":
                self.fmu.setReal([self.vr[name]], [value])
            elif kind == "Integer":
                self.fmu.setInteger([self.vr[name]], [value])
            elif kind == "Boolean":
                self.fmu.setBoolean([self.vr[name]], [value])
            else:
                self.fmu.setString([self.vr[name]], [value])

    def get(self, *names):
        out = []
        for name in names:
            kind = self.types[name]
            getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                      "Boolean": self.fmu.getBoolean, "String": self.fmu.getString}[kind]
            out.append(getter([self.vr[name]])[0])
        return out

    def outputs(self):
        return self.get(*[v.name for v in self.md.modelVariables if v.causality == "output"])

    def close(self):
        if self.fatal:
            # FMI 2.0 allows no call after fmi2Fatal, and pythonfmu 0.7.0 would release its objects a
            # second time in fmi2FreeInstance (tests/fmu/test_fmu_lifecycle.py): leave it allocated
            shutil.rmtree(self.dir, ignore_errors=True)
            return
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def raw(fmus):
    made = []

    def make(model, name="x"):
        r = Raw(fmus[model], name)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


# -- parameters set in Initialization Mode ----------------------------------------------------------
def test_plant_parameter_set_in_initialization_mode_shows_in_outputs_read_there(raw):
    plant = raw("AbsRig")
    plant.fmu.enterInitializationMode()
    assert plant.get("vehicle_speed") == [V0]
    plant.set(v0=10.0)
    assert plant.get("vehicle_speed", "omega2") == [10.0, 10.0 / RIG["r2"]]
    plant.fmu.exitInitializationMode()
    assert plant.get("vehicle_speed") == [10.0]


def test_reference_mode_set_in_initialization_mode_shows_in_outputs_read_there(raw):
    ref = raw("SlipReference")
    ref.fmu.enterInitializationMode()
    assert ref.get("slip_ref") == [REFERENCE_PARAMETERS["constant_slip"].value]
    ref.set(constant_slip=0.15)
    assert ref.get("slip_ref") == [0.15]
    ref.set(mode=REFERENCE_PARAMETERS["mode"].code("velocity"))      # an Integer choice: its code
    from controllers.reference import Reference
    expected = Reference({"mode": "velocity"}).evaluate(V0)[0]
    assert ref.get("slip_ref") == [expected] and expected != 0.15
    ref.fmu.exitInitializationMode()
    assert ref.get("slip_ref") == [expected]


@pytest.mark.parametrize("model", CONTROLLERS)
def test_controller_parameter_set_in_initialization_mode_shows_in_outputs_read_there(raw, model):
    """v_min = 25 m/s set in Initialization Mode: the start speed 19.4 m/s is below it, so the output
    read there is the regular brake (brake_torque_max, ABS off)."""
    ctrl = raw(model)
    ctrl.fmu.enterInitializationMode()
    assert ctrl.get("abs_active") == [True]
    ctrl.set(v_min=25.0, brake_torque_max=8.0)
    assert ctrl.get("brake_torque", "abs_active") == [8.0, False]
    ctrl.fmu.exitInitializationMode()
    assert ctrl.get("brake_torque", "abs_active") == [8.0, False]


def test_bad_parameter_in_initialization_mode_is_still_refused_when_leaving_it(raw):
    plant = raw("AbsRig")
    plant.fmu.enterInitializationMode()
    plant.set(v0=-1.0)
    assert plant.get("vehicle_speed") == [V0]       # the last good outputs
    plant.fatal = True
    with pytest.raises(FMICallException):
        plant.fmu.exitInitializationMode()


# -- zero, short, bad steps -------------------------------------------------------------------------
def _initialized(raw, model, name):
    r = raw(model, name)
    r.fmu.enterInitializationMode()
    r.fmu.exitInitializationMode()
    return r


@pytest.mark.parametrize("model", ["AbsRig", "SlipReference", *CONTROLLERS])
def test_zero_step_is_a_no_op(raw, model):
    """A 0 s step between two 1 ms steps changes nothing: the outputs equal a second instance's that
    never saw it, after the zero step and after the next real step."""
    a, b = _initialized(raw, model, "a"), _initialized(raw, model, "b")
    for r in (a, b):
        r.fmu.doStep(0.0, STEP)
    before = a.outputs()
    assert a.step_status(STEP, 0.0) == 0                       # fmi2OK
    assert a.outputs() == before == b.outputs()
    for r in (a, b):
        r.fmu.doStep(STEP, STEP)
    assert a.outputs() == b.outputs()


@pytest.mark.parametrize("model", ["AbsRig", "SlipReference", *CONTROLLERS])
@pytest.mark.parametrize("step", [-1e-3, math.nan, math.inf])
def test_negative_and_non_finite_steps_are_refused(raw, model, step):
    r = _initialized(raw, model, "a")
    before = r.outputs()
    assert r.step_status(0.0, step) == 2                        # fmi2Discard
    assert r.outputs() == before


def test_plant_integrates_a_short_last_step(raw):
    """1.5e-13 s after 10 ms of full braking: the plant advances (its speed falls by about that time
    times the deceleration, ~1e-12 m/s) and stays finite."""
    plant = _initialized(raw, "AbsRig", "a")
    plant.set(brake_torque=9.0)
    for k in range(10):
        plant.fmu.doStep(k * STEP, STEP)
    v = plant.get("vehicle_speed")[0]
    assert plant.step_status(10 * STEP, 1.5e-13) == 0
    after = plant.get("vehicle_speed")[0]
    assert after < v and v - after < 1e-10


@pytest.mark.parametrize("model", CONTROLLERS)
def test_sampled_controller_holds_over_a_short_last_step_then_refuses_more(raw, model):
    """OMSimulator's remnant last step of ~1e-13 s (it gives no stop time): held, then nothing more."""
    ctrl = _initialized(raw, model, "a")
    ctrl.fmu.doStep(0.0, STEP)
    before = ctrl.outputs()
    assert ctrl.step_status(STEP, 1.5e-13) == 0
    assert ctrl.outputs() == before
    assert ctrl.step_status(STEP + 1.5e-13, 0.0) == 0          # a zero step after it is still fine
    assert ctrl.step_status(STEP + 1.5e-13, STEP) == 2          # fmi2Discard


@pytest.mark.parametrize("model", CONTROLLERS)
def test_half_sample_steps_get_one_held_step_then_the_refusal(raw, model):
    """A master stepping at Ts / 2: the first half step is held (outputs unchanged), the second refused
    with a message naming the sample time; a step longer than Ts is refused at once."""
    ctrl = _initialized(raw, model, "a")
    before = ctrl.outputs()
    assert ctrl.step_status(0.0, STEP / 2) == 0
    assert ctrl.outputs() == before
    assert ctrl.step_status(STEP / 2, STEP / 2) == 2                  # fmi2Discard
    longer = _initialized(raw, model, "b")
    assert longer.step_status(0.0, 2 * STEP) == 2


# -- start values and a master without initial exchange ---------------------------------------------
@pytest.mark.parametrize("model", ["SlipReference", *CONTROLLERS])
def test_input_start_values_are_the_plants_initial_operating_point(fmus, model):
    md = read_model_description(str(fmus[model]))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    expected = {"vehicle_speed": V0, "omega1": V0 / RIG["r1"], "omega2": V0 / RIG["r2"], "slip": 0.0,
                "slip_ref": REFERENCE_PARAMETERS["constant_slip"].value, "road_factor": 1.0}   # the rig's own road
    assert starts == {k: expected[k] for k in starts}
    assert "vehicle_speed" in starts


def test_real_start_values_are_exact(fmus):
    md = read_model_description(str(fmus["AbsRig"]))
    assert {v.name: v.start for v in md.modelVariables}["v0"] == repr(V0)       # not 19.44444444444445


@pytest.mark.parametrize("model", CONTROLLERS)
def test_a_first_step_at_zero_speed_does_not_latch_the_abs_off(raw, model):
    """Inputs all 0 at the first step (a master without initial exchange): the regular brake then,
    as below v_min; from the next step at 19.4 m/s the ABS acts again."""
    ctrl = _initialized(raw, model, "a")
    ctrl.set(slip=0.0, slip_ref=0.0, omega1=0.0, omega2=0.0, vehicle_speed=0.0)
    assert ctrl.get("abs_active") == [False]
    ctrl.fmu.doStep(0.0, STEP)
    ctrl.set(slip=0.0, slip_ref=0.2, omega1=V0 / RIG["r1"], omega2=V0 / RIG["r2"], vehicle_speed=V0)
    assert ctrl.get("abs_active") == [True]
    ctrl.fmu.doStep(STEP, STEP)
    ctrl.set(vehicle_speed=2.0)             # below v_min after the ABS was on: latched off ...
    ctrl.fmu.doStep(2 * STEP, STEP)
    ctrl.set(vehicle_speed=V0)              # ... for good
    assert ctrl.get("abs_active") == [False]


#: the scenario's wiring (cosim.scenario.CONNECTIONS), repeated as a plain master would configure it
WIRING = [("plant", "slip_measured", "controller", "slip"), ("plant", "omega1_measured", "controller", "omega1"),
          ("plant", "omega2_measured", "controller", "omega2"),
          ("plant", "vehicle_speed", "controller", "vehicle_speed"),
          ("plant", "vehicle_speed", "reference", "vehicle_speed"), ("reference", "slip_ref", "controller", "slip_ref"),
          ("controller", "brake_torque", "plant", "brake_torque")]


@pytest.mark.parametrize("model", ["PidController", "GraySmcController"])
def test_a_master_without_initial_exchange_still_gets_abs(raw, model):
    """cofmupy's way: every input set to 0, no exchange before the first step, then Jacobi. The first
    step brakes fully (0 m/s is below v_min), from the second the ABS acts and holds the slip near the
    reference 0.2 (measured max 0.20 GSMC, 0.23 PID after 0.3 s above v_min); with the switch latching
    at the first step, as before, the ABS never came on and the wheel locked (slip 0.997)."""
    from cosim import scenario

    assert [(c.source, c.output, c.target, c.input) for c in scenario.CONNECTIONS] == WIRING
    fmus = {"plant": _initialized(raw, "AbsRig", "plant"), "reference": _initialized(raw, "SlipReference", "ref"),
            "controller": _initialized(raw, model, "controller")}
    for _, _, target, name in WIRING:
        fmus[target].set(**{name: 0.0})
    speed, slip, active = [], [], []
    for k in range(4000):
        speed.append(fmus["plant"].get("vehicle_speed")[0])
        slip.append(fmus["plant"].get("slip")[0])
        active.append(fmus["controller"].get("abs_active")[0])
        if fmus["plant"].get("stopped")[0]:
            break
        values = [fmus[s].get(o)[0] for s, o, _, _ in WIRING]
        for f in fmus.values():
            f.fmu.doStep(k * STEP, STEP)
        for (_, _, target, name), value in zip(WIRING, values):
            fmus[target].set(**{name: value})
    speed, slip, active = np.array(speed), np.array(slip), np.array(active, bool)
    assert speed[-1] <= 0.01                                 # stopped
    assert not active[0] and active[1]
    fast = speed >= 3.0                                      # above v_min
    assert active[fast].mean() > 0.99
    assert slip[300:][fast[300:]].max() < 0.3
