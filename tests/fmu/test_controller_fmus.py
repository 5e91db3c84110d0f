"""The controller and reference FMUs driven alone through fmpy: validation, agreement with their
cores, the feedthrough semantics of fmus/abs_cosim_fmi.py (SampledModel) and bad input.

Where the expected numbers come from:

* the input sequences are recorded from real closed loops, ``cosim.engines.core_loop.run(..., algorithm=
  "gauss-seidel")`` (plain Python), the controller's inputs per row;
* the expected outputs are those of the core classes (``cosim.engines.core_loop.make_controller``,
  ``controllers.reference.Reference``) driven with the same inputs in the same order (evaluate, read,
  commit). The FMU bundles byte-identical copies of ``plant/`` and ``controllers/`` (checked below)
  and, in this process, even runs the modules the host imported (the FMUs share ``sys.modules``,
  README): the same floating-point operations in the same order, so the comparison is EXACT
  equality, no tolerance;
* the error messages and ranges are those of ``controllers/parameters.py`` (formatted by
  ``plant.parameters.Parameter.allowed``), the safe output that of ``controllers/base.py`` and
  ``controllers/smc.py`` (omega2 <= 0: brake_torque_max = 9.03 N.m, abs_active False).
"""
import functools
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim import registry

from cosim.engines.core_loop import make_controller, run
from controllers.reference import Reference
from cosim.slave import FmuError, FmuSlave

ROOT = Path(__file__).resolve().parents[2]
STEP = 1e-3
ALL_FMUS = list(registry.FMU_NAMES)           # every FMU of the project
CONTROLLER_FMUS = {"pid": "PidController", "gpid": "GrayPidController", "smc": "SmcController",
                   "gsmc": "GraySmcController"}
INPUTS = ["slip", "slip_ref", "omega1", "omega2", "vehicle_speed"]
#: the loop columns that feed the controller inputs, in the order of INPUTS (cosim.engines.core_loop docstring)
LOOP_COLUMNS = ["plant.slip_measured", "reference.slip_ref", "plant.omega1_measured", "plant.omega2_measured",
                "plant.vehicle_speed"]
OUTPUTS = ["brake_torque", "abs_active", "slip_predicted", "sliding_variable"]
REAL_OUTPUTS = ["brake_torque", "slip_predicted", "sliding_variable"]
WARM_UP = 300           # samples before the bad-input and feedthrough checks: full gray window, PID state set


@functools.lru_cache(maxsize=None)
def _recorded(controller, params=(), reference="constant"):
    rows = run(controller, reference, controller_params=dict(params), algorithm="gauss-seidel")
    return np.column_stack([rows[c] for c in LOOP_COLUMNS])


def recorded_inputs(controller, params=None, reference="constant"):
    """Controller inputs per communication point of a Gauss-Seidel closed loop (one row per t_k)."""
    return _recorded(controller, tuple(sorted((params or {}).items())), reference)


class ControllerFmu:
    """One controller FMU instance with batched access, stepped as a master would."""

    def __init__(self, path, params=None):
        self.slave = FmuSlave(path, "controller")
        self.slave.initialize(params or {})
        self.set_inputs = self.slave.setter("Real", INPUTS)
        self._reals = self.slave.getter("Real", REAL_OUTPUTS)
        self._active = self.slave.getter("Boolean", ["abs_active"])
        self.step = self.slave.stepper()

    def read(self):
        torque, predicted, sliding = self._reals()
        return (torque, float(self._active()[0]), predicted, sliding)

    def cycle(self, k, inputs):
        """Set the inputs of t_k, read the outputs, step to t_{k+1}."""
        self.set_inputs(list(inputs))
        out = self.read()
        self.step(k * STEP, STEP)
        return out

    def close(self):
        self.slave.close()


def core_outputs(core):
    return (core.brake_torque, float(core.abs_active), core.slip_predicted, core.sliding_variable)


def drive_core(core, rows):
    out = []
    for row in rows:
        core.evaluate(*row)
        out.append(core_outputs(core))
        core.commit()
    return np.array(out)


def drive_fmu(path, params, rows):
    fmu = ControllerFmu(path, params)
    try:
        return np.array([fmu.cycle(k, row) for k, row in enumerate(rows)])
    finally:
        fmu.close()


def max_abs_differences(a, b, names):
    return {name: float(np.max(np.abs(a[:, i] - b[:, i]))) for i, name in enumerate(names)}


# -- validation and packaging ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_validate_reports_no_problem(fmus, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", ALL_FMUS)
def test_bundled_cores_are_the_repository_sources(fmus, name):
    """The premise of the exact comparisons: the FMU carries byte-identical copies of the packages of
    its recipe (cosim.build.RECIPES: plant/, and controllers/ for all but AbsRig), read from the
    repository folders, and nothing else of them (no bytecode, no tools the FMU does not run)."""
    from cosim.build import RECIPES

    packages = RECIPES[name].packages
    with zipfile.ZipFile(fmus[name]) as archive:
        bundled = {n[len("resources/"):]: archive.read(n) for n in archive.namelist()
                   if n.startswith(tuple(f"resources/{p}/" for p in packages)) and not n.endswith("/")}
    expected = {p.relative_to(ROOT).as_posix(): p.read_bytes()
                for package in packages for p in sorted((ROOT / package).rglob("*.py"))}
    assert sorted(bundled) == sorted(expected)
    assert [n for n in expected if bundled[n] != expected[n]] == []
    with zipfile.ZipFile(fmus[name]) as archive:
        assert [n for n in archive.namelist() if "__pycache__" in n or n.endswith(".pyc")] == []


# -- FMU against core ------------------------------------------------------------------------------
@pytest.mark.parametrize("controller, params, others", [
    ("pid", {}, None),
    ("gpid", {}, None),
    ("smc", {}, None),
    ("gsmc", {}, None),
    # non-default parameters set through the FMU: the outputs must follow them (and differ from the
    # defaults' on the same inputs, else the comparison could not see a parameter that is dropped)
    ("gsmc", {"n": 6, "H": 5, "eta": 2.0}, "differ"),
    ("pid", {"Kp": 300.0}, "differ"),
])
def test_controller_fmu_equals_its_core_on_a_closed_loop_record(fmus, controller, params, others):
    """Inputs: the Gauss-Seidel closed loop with the constant reference 0.2 until the car stops (70 km/h,
    ~2300 samples, through the low-speed switch). Expected: the core, exactly (max |diff| = 0 per output)."""
    rows = recorded_inputs(controller, params)
    got = drive_fmu(fmus[CONTROLLER_FMUS[controller]], params, rows)
    expected = drive_core(make_controller(controller, params), rows)
    assert np.all(np.isfinite(got))
    assert 0 < expected[:, 1].sum() < len(rows), "the record must cover ABS on and off (v_min switch)"
    diff = max_abs_differences(got, expected, OUTPUTS)
    assert np.array_equal(got, expected), f"max |FMU - core| per output: {diff}"
    if others:
        default = drive_core(make_controller(controller), rows)
        assert np.max(np.abs(default[:, 0] - expected[:, 0])) > 0.1, "the parameters must change the torque"


@pytest.mark.parametrize("params", [{"mode": "velocity"}, {"mode": "velocity", "road": "wet"},
                                    {"mode": "constant", "constant_slip": 0.15}])
def test_reference_fmu_equals_its_core_on_a_closed_loop_record(fmus, params):
    """Inputs: the car speed of the Gauss-Seidel GSMC loop with the velocity reference (19.4 m/s to
    rest, across the 6-30 m/s table and its clamp). Expected: Reference(params), exactly."""
    speeds = recorded_inputs("gsmc", reference="velocity")[:, 4]
    core = Reference(params)
    expected = []
    for v in speeds:
        expected.append(core.evaluate(v))
        core.commit()
    slave = FmuSlave(fmus["SlipReference"], "reference")
    try:
        slave.initialize(params)
        set_speed, get = slave.setter("Real", ["vehicle_speed"]), slave.getter("Real", ["slip_ref", "mu_peak"])
        step = slave.stepper()
        got = []
        for k, v in enumerate(speeds):
            set_speed([v])
            got.append(tuple(get()))
            step(k * STEP, STEP)
    finally:
        slave.close()
    got, expected = np.array(got), np.array(expected)
    diff = max_abs_differences(got, expected, ["slip_ref", "mu_peak"])
    assert np.array_equal(got, expected), f"max |FMU - core| per output: {diff}"
    if params["mode"] == "velocity":
        assert len(np.unique(expected[:, 0])) > 100, "the record must sweep the velocity table"


# -- feedthrough -----------------------------------------------------------------------------------
@pytest.mark.parametrize("controller", list(CONTROLLER_FMUS))
def test_outputs_follow_the_inputs_set_last_without_changing_the_state(fmus, controller):
    """At t_k two input sets are read one after the other without a step: A (slip + 0.05, car speed
    1 m/s < v_min) then B (the recorded inputs). Each read must equal evaluate() of that set, and the
    step must advance with B only: the output at t_{k+1} equals that of a core that never saw A. A core
    that committed A would have latched the ABS off (abs_active False, 9.03 N.m ever after)."""
    rows = recorded_inputs(controller)
    k = WARM_UP
    b, c = rows[k], rows[k + 1]
    a = b.copy()
    a[0] += 0.05
    a[4] = 1.0

    def core_after_warm_up():
        core = make_controller(controller)
        drive_core(core, rows[:k])
        return core

    seen_b = core_after_warm_up()
    seen_b.evaluate(*b)
    seen_b.commit()
    seen_b.evaluate(*c)
    committed_a = core_after_warm_up()
    committed_a.evaluate(*a)
    committed_a.commit()
    committed_a.evaluate(*c)
    reference = core_after_warm_up()

    fmu = ControllerFmu(fmus[CONTROLLER_FMUS[controller]])
    try:
        for j in range(k):
            fmu.cycle(j, rows[j])
        fmu.set_inputs(list(a))
        read_a = fmu.read()
        fmu.set_inputs(list(b))
        read_b = fmu.read()
        assert read_b == fmu.read(), "a second read without new inputs returns the same outputs"
        fmu.step(k * STEP, STEP)
        fmu.set_inputs(list(c))
        read_c = fmu.read()
    finally:
        fmu.close()

    reference.evaluate(*a)
    assert read_a == core_outputs(reference)
    assert read_a[:2] == (9.03, 0.0), "A is below v_min: full torque, ABS off"
    reference.evaluate(*b)
    assert read_b == core_outputs(reference)
    assert read_b[1] == 1.0
    assert read_c == core_outputs(seen_b)
    assert read_c[1] == 1.0 and not committed_a.abs_active, "the check must be able to see a commit of A"


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["slip", "vehicle_speed"])
@pytest.mark.parametrize("controller", list(CONTROLLER_FMUS))
def test_nan_input_keeps_the_outputs_and_refuses_the_step(fmus, controller, name):
    """SampledModel: a NaN found on read is logged, the outputs keep their last values (never NaN),
    the next fmi2DoStep returns fmi2Discard, and the state is as before (a retry with good inputs
    continues exactly like the core that never saw the NaN)."""
    rows = recorded_inputs(controller)
    k = WARM_UP
    core = make_controller(controller)
    drive_core(core, rows[:k])
    fmu = ControllerFmu(fmus[CONTROLLER_FMUS[controller]])
    try:
        for j in range(k):
            held = fmu.cycle(j, rows[j])
        bad = rows[k].copy()
        bad[INPUTS.index(name)] = math.nan
        fmu.set_inputs(list(bad))
        assert fmu.read() == held
        message = f"{name} = nan is not allowed: the controller input must be a finite number"
        assert any(message in line and "the outputs keep their last values" in line for line in fmu.slave.log)
        with pytest.raises(FmuError) as info:
            fmu.step(k * STEP, STEP)
        assert (info.value.call, info.value.status) == ("fmi2DoStep", "discard")
        assert f"refused the step at t = 0.3 s: {message}" in info.value.log[-1]
        after = fmu.read()
        assert after == held and all(math.isfinite(x) for x in after)
        out = fmu.cycle(k, rows[k])              # the retry with good inputs
        core.evaluate(*rows[k])
        assert out == core_outputs(core)
    finally:
        fmu.close()


def test_nan_speed_on_the_reference_keeps_its_outputs_and_refuses_the_step(fmus):
    slave = FmuSlave(fmus["SlipReference"], "reference")
    try:
        slave.initialize({"mode": "velocity"})
        set_speed, get = slave.setter("Real", ["vehicle_speed"]), slave.getter("Real", ["slip_ref", "mu_peak"])
        set_speed([12.0])
        held = get()
        slave.do_step(0.0, STEP)
        set_speed([math.nan])
        assert get() == held
        with pytest.raises(FmuError) as info:
            slave.do_step(STEP, STEP)
        assert info.value.status == "discard"
        assert ("vehicle_speed = nan is not allowed: the reference input must be a finite number"
                in info.value.log[-1])
        assert get() == held and all(math.isfinite(x) for x in held)
        assert held == list(Reference({"mode": "velocity"}).evaluate(12.0))
    finally:
        slave.close()


@pytest.mark.parametrize("controller", list(CONTROLLER_FMUS))
def test_zero_road_wheel_speed(fmus, controller):
    """omega2 = 0: the sliding-mode laws are undefined (k = w1 J1 / (w2 J2)); controllers/smc.py
    ("Guards") and base.py document the safe output: brake_torque_max (9.03 N.m, the default of
    controllers/parameters.py) with abs_active False, no error. The PID laws do not use omega2:
    their output is the core's. Either way the step is accepted and nothing is NaN."""
    rows = recorded_inputs(controller)
    k = WARM_UP
    core = make_controller(controller)
    drive_core(core, rows[:k])
    zero = rows[k].copy()
    zero[3] = 0.0
    fmu = ControllerFmu(fmus[CONTROLLER_FMUS[controller]])
    try:
        for j in range(k):
            fmu.cycle(j, rows[j])
        out = fmu.cycle(k, zero)
        after = fmu.read()
    finally:
        fmu.close()
    core.evaluate(*zero)
    assert out == core_outputs(core)
    assert all(math.isfinite(x) for x in out + after)
    if controller in ("smc", "gsmc"):
        assert out[:2] == (9.03, 0.0)
    else:
        assert out[1] == 1.0


@pytest.mark.parametrize("fmu_name, name, value, expect", [
    # ranges from controllers/parameters.py: GRAY n in [4, 1000], H in [1, 100000]; SMC delta in
    # [0, 100], eta in (0, inf) 1/s; PID Kp in [0, inf) N.m; REFERENCE constant_slip in (0, 1]
    ("GrayPidController", "n", 3, "n = 3 is out of range: must be an integer in [4, 1000]"),
    ("GraySmcController", "n", 3, "n = 3 is out of range: must be an integer in [4, 1000]"),
    ("GrayPidController", "H", 0, "H = 0 is out of range: must be an integer in [1, 100000]"),
    ("GraySmcController", "H", 0, "H = 0 is out of range: must be an integer in [1, 100000]"),
    ("SmcController", "delta", -0.1, "delta = -0.1 is out of range: must be a finite number in [0, 100]"),
    ("GraySmcController", "delta", -0.1, "delta = -0.1 is out of range: must be a finite number in [0, 100]"),
    ("SmcController", "eta", -1.0, "eta = -1.0 is out of range: must be a finite number in (0, inf) 1/s"),
    ("GraySmcController", "eta", -1.0, "eta = -1.0 is out of range: must be a finite number in (0, inf) 1/s"),
    ("PidController", "Kp", -1.0, "Kp = -1.0 is out of range: must be a finite number in [0, inf) N.m"),
    ("GrayPidController", "Kp", -1.0, "Kp = -1.0 is out of range: must be a finite number in [0, inf) N.m"),
    ("SlipReference", "constant_slip", 1.5,
     "constant_slip = 1.5 is out of range: must be a finite number in (0, 1]"),
])
def test_bad_parameter_fails_initialization_naming_it_and_its_range(fmus, fmu_name, name, value, expect):
    """Validated when leaving initialization mode: fmi2ExitInitializationMode fails (pythonfmu reports
    the exception as fmi2Fatal). After fmi2Fatal FMI 2.0 allows no further call, so no output is read."""
    slave = FmuSlave(fmus[fmu_name], "controller")
    try:
        with pytest.raises(FmuError) as info:
            slave.initialize({name: value})
    finally:
        slave.close()
    assert info.value.call == "fmi2ExitInitializationMode"
    assert info.value.status in ("error", "fatal")
    assert expect in "\n".join(info.value.log)


@pytest.mark.parametrize("controller", list(CONTROLLER_FMUS))
def test_communication_step_other_than_ts_is_refused(fmus, controller):
    """A 2 ms step for Ts = 1 ms: fmi2Discard with the reason logged; the outputs stay as read (finite)
    and the state as it was: a following 1 ms step continues exactly like the core."""
    rows = recorded_inputs(controller)
    k = WARM_UP
    core = make_controller(controller)
    drive_core(core, rows[: k + 1])
    fmu = ControllerFmu(fmus[CONTROLLER_FMUS[controller]])
    try:
        for j in range(k):
            fmu.cycle(j, rows[j])
        fmu.set_inputs(list(rows[k]))
        before = fmu.read()
        with pytest.raises(FmuError) as info:
            fmu.step(k * STEP, 2e-3)
        assert (info.value.call, info.value.status) == ("fmi2DoStep", "discard")
        assert ("refused the step at t = 0.3 s: communication step 0.002 s is not the sample time Ts = 0.001 s"
                in info.value.log[-1])
        after = fmu.read()
        assert after == before and all(math.isfinite(x) for x in after)
        fmu.step(k * STEP, STEP)
        out = fmu.cycle(k + 1, rows[k + 1])
        core.evaluate(*rows[k + 1])
        assert out == core_outputs(core)
    finally:
        fmu.close()
