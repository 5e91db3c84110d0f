"""The AbsRig FMU, built with pythonfmu and driven through fmpy at 1 ms."""
import math
import re

import numpy as np
import pytest

from cosim.slave import FmuError, FmuSlave
from plant.parameters import PARAMETERS_BY_NAME
from cosim.engines.integration import integrate, open_loop_profile
from plant.rig import Rig

STEP = 1e-3
STATES = ["omega1", "omega2", "distance"]


def test_fmpy_validate_reports_no_problem(fmus):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus["AbsRig"])) == []


def test_model_description_has_units_version_and_stable_guid(fmus, tmp_path):
    from fmpy import read_model_description

    from cosim.build import RECIPES, build_fmu

    md = read_model_description(str(fmus["AbsRig"]))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["brake_torque"] == "N.m" and units["vehicle_speed"] == "m/s" and units["omega1"] == "rad/s"
    assert "0.1.0" in md.description and md.version == "0.1.0"
    again, built = build_fmu(RECIPES["AbsRig"], tmp_path, force=True)
    assert built
    assert read_model_description(str(again)).guid == md.guid


def test_outputs_are_right_at_t0(fmus):
    """At t = 0 both wheels roll at v0 (slip 0, mu 0) and Fn follows (5) with TB = 0 (hand formula)."""
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        fmu.initialize({"v0": 15.0})
        y = fmu.get_values(["omega1", "omega2", "vehicle_speed", "slip", "friction_coefficient",
                            "normal_force", "distance", "stopped"])
    p = {name: par.value for name, par in PARAMETERS_BY_NAME.items()}
    w1 = 15.0 / p["r1"]
    fn = (p["d1"] * w1 + p["M10"] * math.tanh(w1) + p["Mg"]) / (p["L"] * math.sin(math.radians(p["phi"])))
    assert y["omega1"] == pytest.approx(w1, rel=1e-15)
    assert y["omega2"] == pytest.approx(15.0 / p["r2"], rel=1e-15)
    assert y["vehicle_speed"] == pytest.approx(15.0, rel=1e-15)
    assert y["slip"] == 0.0 and y["friction_coefficient"] == 0.0 and y["distance"] == 0.0
    assert y["normal_force"] == pytest.approx(fn, rel=1e-14)
    assert not y["stopped"]


def run_open_loop(path, parameters=None, max_time=6.0):
    """Drive the FMU with ``open_loop_profile`` until the car stops; rows of all Real outputs."""
    with FmuSlave(path, "plant") as fmu:
        fmu.initialize(parameters or {})
        names = [n for n in fmu.names("output") if fmu.variable(n).type == "Real"]
        get = fmu.getter("Real", names)
        stopped = fmu.getter("Boolean", ["stopped"])
        set_torque = fmu.setter("Real", ["brake_torque"])
        rows, torques = [get()], []
        k = 0
        while not stopped()[0] and k * STEP < max_time:
            torque = open_loop_profile(k * STEP)
            set_torque([torque])
            fmu.do_step(k * STEP, STEP)
            torques.append(torque)
            rows.append(get())
            k += 1
        return names, np.array(rows), torques, bool(stopped()[0])


def test_open_loop_matches_tight_reference_while_rolling(fmus):
    """Reference: solve_ivp (DOP853, rtol 1e-11) on the same equations with the same zero-order hold,
    restarted at every communication point (cosim.engines.integration.integrate)."""
    names, rows, torques, stopped = run_open_loop(fmus["AbsRig"])
    assert stopped, "the car must come to rest under full brake torque"
    assert np.all(np.isfinite(rows)), "no NaN or inf in any output"
    ref = integrate(Rig(), torques, STEP)
    got = rows[:, [names.index(n) for n in STATES]]
    t = np.arange(len(rows)) * STEP
    rolling = (t > 0) & (t <= 1.0)           # the ramp keeps the wheel rolling up to t = 1 s
    assert rows[rolling, names.index("slip")].max() < 0.15, "the ramp must keep the wheel rolling"
    rel = np.abs(got[rolling] - ref[rolling, :3]) / np.abs(ref[rolling, :3])
    assert rel.max(axis=0).tolist() == pytest.approx([0, 0, 0], abs=1e-6)
    # after the lock the error stays bounded: measured 1.8e-4 rad/s at the lock transition
    # (benchmarks/integrator.py, rate_step 0.2), then ~1e-12
    assert np.abs(got[:, 0] - ref[:, 0]).max() < 1e-3
    assert np.abs(got[:, 2] - ref[:, 2]).max() < 1e-6


def test_full_torque_locks_the_wheel_and_distance_is_monotonic(fmus):
    names, rows, _, stopped = run_open_loop(fmus["AbsRig"])
    slip = rows[:, names.index("slip")]
    t = np.arange(len(rows)) * STEP
    assert stopped
    assert slip[(t > 1.3) & (rows[:, names.index("vehicle_speed")] > 1.0)].min() > 0.95
    assert np.all(np.diff(rows[:, names.index("distance")]) >= 0.0)


def test_lugre_wet_road_open_loop_is_finite_and_stops(fmus):
    names, rows, _, stopped = run_open_loop(fmus["AbsRig"], {"friction_model": "lugre", "road": "wet"})
    assert stopped and np.all(np.isfinite(rows))


# -- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name, value, expect", [
    ("J1", -1.0, "J1 = -1.0 is out of range: must be a finite number in [1e-05, 100] kg.m2"),
    ("J1", 0.0, "J1 = 0.0 is out of range"),
    ("r1", 0.0, "r1 = 0.0 is out of range: must be a finite number in [0.01, 1] m"),
    ("r2", -0.1, "r2 = -0.1 is out of range"),
    ("v0", float("nan"), "v0 = nan is out of range: must be a finite number in [0, 100] m/s"),
])
def test_bad_parameter_is_an_fmi_error_naming_it(fmus, name, value, expect):
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        with pytest.raises(FmuError) as info:
            fmu.initialize({name: value})
    assert info.value.call == "fmi2ExitInitializationMode"
    assert info.value.status in ("error", "fatal")
    assert expect in "\n".join(info.value.log)


def test_bad_choice_code_is_an_fmi_error_naming_it(fmus):
    """A choice is an FMI Integer: a code outside its names, set by a host with fmi2SetInteger, fails
    fmi2ExitInitializationMode with every name and code in the FMU's log. Through our slave the same
    value (or a name that is none) is refused before any FMI call, in the same words."""
    message = "road = 7 is not allowed: must be one of 'dry' (0), 'wet' (1), 'snow' (2), 'ice' (3)"
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        fmu.setup()
        fmu.fmu.setInteger([fmu.variable("road").vr], [7])           # the raw FMI call, no conversion
        fmu.enter_initialization()
        with pytest.raises(FmuError) as info:
            fmu.exit_initialization()
    assert info.value.call == "fmi2ExitInitializationMode" and message in "\n".join(info.value.log)
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        with pytest.raises(ValueError, match=re.escape(message)):
            fmu.initialize({"road": 7})
        with pytest.raises(ValueError, match="road = 'gravel' is not allowed"):
            fmu.initialize({"road": "gravel"})


def test_geometry_without_normal_force_is_refused(fmus):
    """sin(phi) - mu cos(phi) <= 0: with LuGre (mu up to ~1.6) any phi below atan(1.6) = 58 deg."""
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        with pytest.raises(FmuError) as info:
            fmu.initialize({"friction_model": "lugre", "phi": 40.0})
    log = "\n".join(info.value.log)
    assert "phi = 40 deg" in log and "sin(phi) - mu cos(phi) must stay > 0" in log and "90) deg" in log


def test_nan_brake_torque_is_refused_and_loses_nothing(fmus):
    with FmuSlave(fmus["AbsRig"], "plant") as fmu:
        fmu.initialize()
        get = fmu.getter("Real", ["omega1", "distance"])
        for k in range(10):
            fmu.set_values({"brake_torque": 2.0})
            fmu.do_step(k * STEP, STEP)
        before = get()
        fmu.set_values({"brake_torque": float("nan")})
        with pytest.raises(FmuError) as info:
            fmu.do_step(10 * STEP, STEP)
        assert info.value.status == "discard"
        assert "brake_torque = nan is not allowed" in info.value.log[-1]
        assert get() == before, "a refused step leaves the state as it was"
        fmu.set_values({"brake_torque": 2.0})
        fmu.do_step(10 * STEP, STEP)          # the instance is still usable
        assert all(math.isfinite(v) for v in get())


def test_out_of_range_brake_torque_is_clamped(fmus):
    """Documented clamp (Rig.clamp): -5 N.m acts exactly like 0 N.m and 50 N.m like TB_max = 9.03 N.m."""
    def outputs_after(torques):
        with FmuSlave(fmus["AbsRig"], "plant") as fmu:
            fmu.initialize()
            names = [n for n in fmu.names("output") if fmu.variable(n).type == "Real"]
            for k, torque in enumerate(torques):
                fmu.set_values({"brake_torque": torque})
                fmu.do_step(k * STEP, STEP)
            return fmu.get_values(names)

    clamped = outputs_after([-5.0] * 20 + [50.0] * 20)
    assert clamped == outputs_after([0.0] * 20 + [9.03] * 20)
    assert clamped["brake_torque_applied"] == 9.03
