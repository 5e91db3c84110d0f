"""PID and GPID: the discrete law of controllers/pid.py against its closed forms, anti-windup, the
evaluate/commit interface, the low-speed switch and bad inputs.

Expected values are the analytic solutions of the discrete law written in the module docstring
(I_k = I_{k-1} + Ki Ts e_k, D_k = (Tf D_{k-1} + Kd (e_k - e_{k-1})) / (Tf + Ts), e_{-1} = e_0).
"""
import math

import pytest

from controllers.gray import GrayPredictor
from controllers.pid import PID, GrayPID

# a state far above v_min with consistent wheel speeds (the PID ignores them)
V, W1, W2 = 15.0, 15.0 * 0.8 / 0.0995, 15.0 / 0.099


def step(ctrl, slip, ref=0.2, v=V):
    u = ctrl.evaluate(slip, ref, W1, W2, v)
    ctrl.commit()
    return u


@pytest.mark.parametrize("Tf", [0.0, 0.01])
def test_constant_error_step_response(Tf):
    """Constant e0 (no saturation): D = 0 for every k (e_{-1} = e_0), so u_k = Kp e0 + Ki Ts (k+1) e0
    exactly (analytic, paper gains Kp = 500, Ki = 15, Kd = 2, Ts = 1 ms)."""
    ctrl = PID({"Tf": Tf})
    e0 = 0.002
    for k in range(2000):
        u = step(ctrl, 0.2 - e0)
        expected = 500.0 * e0 + 15.0 * 1e-3 * (k + 1) * e0
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("Tf", [0.0, 0.01, 0.003])
def test_ramp_error_derivative_closed_form(Tf):
    """e_k = e0 + rho k. D_0 = 0 and D_k = alpha D_{k-1} + g rho (alpha = Tf / (Tf + Ts),
    g = Kd / (Tf + Ts)), so D_k = (Kd rho / Ts)(1 - alpha^k) (analytic; Tf = 0: Kd rho / Ts for k >= 1).
    I_k = Ki Ts sum_{j<=k} e_j = Ki Ts ((k+1) e0 + rho k (k+1) / 2)."""
    Ts, Kp, Ki, Kd = 1e-3, 50.0, 15.0, 0.02
    ctrl = PID({"Kp": Kp, "Kd": Kd, "Tf": Tf})
    e0, rho = 0.001, 1e-5
    alpha = Tf / (Tf + Ts)
    for k in range(300):
        e = e0 + rho * k
        u = step(ctrl, 0.2 - e)
        d = Kd * rho / Ts * (1.0 - alpha ** k)
        i = Ki * Ts * ((k + 1) * e0 + rho * k * (k + 1) / 2.0)
        # the slip 0.2 - e is rounded; 1e-9 relative covers it
        assert u == pytest.approx(Kp * e + i + d, rel=1e-9)


def test_anti_windup_holds_integrator_while_saturated():
    """Error 0.5 for 2 s saturates the output at 9.03 N.m (Kp e = 250): the integrator must stay 0
    (without anti-windup it would reach Ki Ts 2000 e = 15 N.m). When the error reverses, the output
    follows at once: Kp e < 0 gives 0 N.m at the first sample, and a small positive error afterwards
    gives exactly Kp e + Ki Ts e (analytic, nothing wound up)."""
    ctrl = PID()
    for _ in range(2000):
        assert step(ctrl, 0.2 - 0.5) == 9.03
        assert ctrl.integral == 0.0
    assert step(ctrl, 0.2 + 0.1) == 0.0          # saturated low, error negative: held again
    assert ctrl.integral == 0.0
    e = 0.004
    ctrl2 = PID({"Kd": 0.0})
    for _ in range(500):
        step(ctrl2, 0.2 - 0.5)
    assert step(ctrl2, 0.2 - e) == pytest.approx(500.0 * e + 15e-3 * e, rel=1e-12)


def test_anti_windup_integrates_out_of_saturation():
    """Integral-only law (Kp = Kd = 0, Ki = 1000: Ki Ts e = 0.01 N.m per sample at e = 0.01). The
    integrator climbs 0.01 per sample and stops at the limit (its candidate would exceed 9.03 with
    e > 0); with the error reversed it decreases at once, 0.01 per sample (hand computation)."""
    ctrl = PID({"Kp": 0.0, "Kd": 0.0, "Ki": 1000.0})
    for k in range(2000):
        u = step(ctrl, 0.2 - 0.01)
        assert u == pytest.approx(min(0.01 * (k + 1), 9.03), abs=1e-9)
        assert ctrl.integral <= 9.03 + 1e-9
    top = ctrl.integral
    assert top == pytest.approx(9.03, abs=0.0100001)
    for k in range(5):
        u = step(ctrl, 0.2 + 0.01)
        assert u == pytest.approx(top - 0.01 * (k + 1), abs=1e-9)


def test_output_clamped():
    """The output lies in [0, brake_torque_max] (here 5 N.m) for large errors of both signs."""
    ctrl = PID({"brake_torque_max": 5.0})
    assert ctrl.evaluate(0.0, 0.2, W1, W2, V) == 5.0
    assert ctrl.evaluate(0.9, 0.2, W1, W2, V) == 0.0


def test_evaluate_does_not_change_state_and_commit_uses_last_inputs():
    """Any number of evaluate calls leave the state alone; commit advances with the last inputs."""
    a, b = PID(), PID()
    for slip in (0.15, 0.19, 0.21):
        a.evaluate(slip, 0.2, W1, W2, V)
        assert a.integral == 0.0
    a.evaluate(0.195, 0.2, W1, W2, V)
    a.commit()
    step(b, 0.195)
    assert a.integral == b.integral
    assert a.evaluate(0.19, 0.2, W1, W2, V) == b.evaluate(0.19, 0.2, W1, W2, V)


def test_commit_without_evaluate_reuses_held_inputs():
    """commit() with no evaluate since the last commit evaluates with the held inputs first."""
    a, b = PID(), PID()
    step(a, 0.19)
    a.commit()                     # inputs held: equivalent to evaluate(0.19, ...) + commit
    step(b, 0.19)
    step(b, 0.19)
    assert a.integral == b.integral
    assert a.brake_torque == b.brake_torque


def test_commit_before_any_evaluate_raises():
    """No inputs exist before the first evaluate: commit refuses (controllers/base.py contract)."""
    with pytest.raises(RuntimeError, match="before the first evaluate"):
        PID().commit()


def test_low_speed_switch_latches():
    """Below v_min: full torque, abs_active False; evaluate alone does not latch, commit does once the
    ABS has been on at a committed step, and the ABS stays off when the speed rises again (latched)."""
    ctrl = PID({"v_min": 3.0})
    assert ctrl.evaluate(0.2, 0.2, W1, W2, 2.9) == 9.03
    assert ctrl.abs_active is False
    ctrl.evaluate(0.2, 0.2, W1, W2, 3.0)
    assert ctrl.abs_active is True                 # V == v_min is not below it; nothing latched yet
    ctrl.commit()                                  # the ABS has been on
    ctrl.evaluate(0.2, 0.2, W1, W2, 2.9)
    ctrl.commit()
    assert ctrl.evaluate(0.2, 0.2, W1, W2, 10.0) == 9.03
    assert ctrl.abs_active is False


def test_low_speed_switch_does_not_latch_before_the_abs_was_on():
    """A first committed step at 0 m/s (a master without initial exchange starts the inputs at 0) gives
    the regular brake at that step only: at the car's real speed the ABS acts (controllers/switch.py)."""
    ctrl = PID({"v_min": 3.0})
    assert ctrl.evaluate(0.0, 0.0, 0.0, 0.0, 0.0) == 9.03 and ctrl.abs_active is False
    ctrl.commit()
    ctrl.evaluate(0.2, 0.2, W1, W2, 19.0)
    assert ctrl.abs_active is True


def test_diagnostics_of_pid():
    """Non-gray, non-sliding controller: slip_predicted is the slip, sliding_variable 0 (interface contract)."""
    ctrl = PID()
    ctrl.evaluate(0.17, 0.2, W1, W2, V)
    assert ctrl.slip_predicted == 0.17 and ctrl.sliding_variable == 0.0 and ctrl.abs_active is True


def test_gpid_feeds_the_gray_prediction():
    """GPID = PID on lambda_p: equal to a PID fed an independent GrayPredictor's predictions
    (the same n, H, floor) step by step, including the warm-up (lambda_p = lambda)."""
    gpid, pid, gray = GrayPID(), PID(), GrayPredictor(5, 10, 1.0)
    slips = [0.0, 0.02, 0.05, 0.09, 0.12, 0.15, 0.17, 0.18, 0.19, 0.2, 0.205, 0.2]
    for slip in slips:
        predicted = gray.predict(slip)
        u = step(gpid, slip)
        assert gpid.slip_predicted == predicted
        assert u == step(pid, predicted)
        gray.push(slip)


@pytest.mark.parametrize("params, name", [({"Kp": -1.0}, "Kp"), ({"Ki": -0.1}, "Ki"), ({"Kd": -2.0}, "Kd"),
                                          ({"Tf": -0.01}, "Tf"), ({"Ts": 0.0}, "Ts"), ({"Ts": math.nan}, "Ts"),
                                          ({"brake_torque_max": 0.0}, "brake_torque_max"),
                                          ({"v_min": -1.0}, "v_min")])
def test_bad_parameters(params, name):
    """Negative gains, a nonpositive sample time or torque limit: ValueError naming the parameter
    and its allowed range (plant.parameters.Parameter.check)."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be a finite number in"):
        PID(params)


@pytest.mark.parametrize("params, name", [({"n": 3}, "n"), ({"H": 0}, "H"), ({"shift_floor": 0.0}, "shift_floor")])
def test_bad_gray_parameters(params, name):
    """GPID's gray parameters: n < 4 (27), H < 1, floor <= 0 raise ValueError naming them."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be"):
        GrayPID(params)


def test_unknown_parameter():
    """A misspelt parameter is refused by plant.parameters.resolve, naming it."""
    with pytest.raises(ValueError, match="unknown parameter 'kp'"):
        PID({"kp": 1.0})


@pytest.mark.parametrize("index, name", list(enumerate(["slip", "slip_ref", "omega1", "omega2", "vehicle_speed"])))
@pytest.mark.parametrize("bad", [math.nan, math.inf])
@pytest.mark.parametrize("cls", [PID, GrayPID])
def test_non_finite_input_named(cls, index, name, bad):
    """A NaN or infinite input raises ValueError naming the input (the FMU reports an error)."""
    inputs = [0.2, 0.2, W1, W2, V]
    inputs[index] = bad
    with pytest.raises(ValueError, match=rf"^{name} = "):
        cls().evaluate(*inputs)


def test_gpid_forecasts_the_reference_when_asked():
    """predict_reference: GPID = PID on lambda_p with the reference replaced by its own forecast
    lambda_Rp; a PID fed both forecasts by independent GrayPredictors gives the same torque."""
    gpid, pid = GrayPID({"predict_reference": True}), PID()
    slip_gray, ref_gray = GrayPredictor(5, 10, 1.0), GrayPredictor(5, 10, 1.0)
    slips = [0.0, 0.02, 0.05, 0.09, 0.12, 0.15, 0.17, 0.18, 0.19, 0.2, 0.205, 0.2]
    for k, slip in enumerate(slips):
        ref = 0.15 + 0.004 * k
        lp, lrp = slip_gray.predict(slip), ref_gray.predict(ref)
        u = gpid.evaluate(slip, ref, 50.0, 60.0, 15.0)
        gpid.commit()
        assert u == pid.evaluate(lp, lrp, 50.0, 60.0, 15.0)
        pid.commit()
        slip_gray.push(slip)
        ref_gray.push(ref)


def test_constant_reference_forecasts_to_itself():
    """A constant window fits a = 0 in (34): the forecast reference is the reference, so with a constant
    reference predict_reference changes the GPID's torque by rounding at most."""
    on, off = GrayPID({"predict_reference": True}), GrayPID()
    for slip in [0.0, 0.05, 0.1, 0.15, 0.18, 0.2, 0.21, 0.19, 0.2]:
        a, b = on.evaluate(slip, 0.2, 50.0, 60.0, 15.0), off.evaluate(slip, 0.2, 50.0, 60.0, 15.0)
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9)
        on.commit()
        off.commit()
