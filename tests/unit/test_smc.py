"""SMC and GSMC (paper sections III-IV): the equivalent torque (19) against the plant core's own
dynamics, the switching term (24)-(26), the guards and bad inputs.

Expected values: dlambda/dt from (13) with the plant core's derivatives (plant.rig.Rig.derivatives),
the switching torque from (24) and (26) written literally (with its division by omega2^2), the
force-error default from the plant core's forces for its two documented parameter sets.
"""
import itertools
import math

import numpy as np
import pytest

from controllers.gray import GrayPredictor
from controllers.parameters import FORCE_ERROR_BOUND
from controllers.smc import SMC, GraySMC
from plant.rig import Rig

SLIPS = (0.05, 0.1, 0.2, 0.3, 0.5)
SPEEDS = (5.0, 10.0, 15.0, 19.0)


def wheel_speeds(rig, slip, speed):
    """omega1, omega2 of the rig at slip ``slip`` and car speed ``speed`` (from (6))."""
    return speed * (1.0 - slip) / rig.r1, speed / rig.r2


def slip_rate(rig, w1, w2, tb):
    """dlambda/dt of (13) from the plant core's dw1/dt, dw2/dt; and its scale (sum of |terms|)."""
    dw1, dw2, _ = rig.derivatives(w1, w2, 0.0, tb)
    v = w2 * rig.r2
    t1 = -dw1 * rig.r1 / v
    t2 = (w1 * rig.r1 / v) * dw2 * rig.r2 / v
    return t1 + t2, abs(t1) + abs(t2)


@pytest.mark.parametrize("slip, speed", list(itertools.product(SLIPS, SPEEDS)))
@pytest.mark.parametrize("friction", [{"friction_model": "inteco"}, {"friction_model": "lugre", "road": "wet"}])
def test_equivalent_torque_stops_the_slip_on_the_nominal_model(slip, speed, friction):
    """Nominal model = plant: with TB = TB_eq (19), solved exactly with Fn(TB) of (5), the plant core's
    own dynamics give dlambda/dt = 0 to 1e-9 of its scale, for the Inteco and the LuGre friction.
    (LuGre on a wet road: on dry road mu ~ 1.25 makes 1 - A c < 0 on the rig's lever geometry, see
    test_no_equivalent_torque_when_the_brake_is_self_energising.)"""
    rig = Rig(friction)
    ctrl = SMC(friction)
    w1, w2 = wheel_speeds(rig, slip, speed)
    true_slip, _ = rig.slip_mu(w1, w2)
    teq = ctrl.model.equivalent_torque(true_slip, w1, w2, speed)
    rate, scale = slip_rate(rig, w1, w2, teq)
    assert abs(rate) < 1e-9 * scale
    # through the controller: on the sliding surface (s = 0) the output is TB_eq itself
    u = ctrl.evaluate(true_slip, true_slip, w1, w2, speed)
    if 0.0 < teq < 9.03:
        assert u == pytest.approx(teq, rel=1e-14)
        rate, scale = slip_rate(rig, w1, w2, u)
        assert abs(rate) < 1e-9 * scale


def test_no_equivalent_torque_when_the_brake_is_self_energising():
    """Dry-road LuGre (mu = 1.25 at slip 0.2) on the rig: dFt/dTB (r1 + k r2) = A c > 1, so more brake
    torque *lowers* dlambda/dt (checked with the plant core's derivatives) and (19) has no meaningful
    solution; the law returns the documented safe output (full torque, abs_active False)."""
    params = {"friction_model": "lugre"}
    rig, ctrl = Rig(params), SMC(params)
    w1, w2 = wheel_speeds(rig, 0.2, 10.0)
    low, _ = slip_rate(rig, w1, w2, 1.0)
    high, _ = slip_rate(rig, w1, w2, 5.0)
    assert high < low
    assert ctrl.model.equivalent_torque(0.2, w1, w2, 10.0) is None
    assert ctrl.evaluate(0.2, 0.2, w1, w2, 10.0) == 9.03 and ctrl.abs_active is False


def test_stale_torque_would_not_stop_the_slip():
    """Contrast: evaluating Fn of (5) at TB = 0 instead of solving for TB_eq leaves dlambda/dt of order
    1/s: the exact solution above is what makes the test meaningful."""
    rig, ctrl = Rig(), SMC()
    w1, w2 = wheel_speeds(rig, 0.2, 15.0)
    m = ctrl.model
    ft = m.friction_force(0.2, w1, 0.0)
    k = w1 * m.J1 / (w2 * m.J2)
    stale = ft * m.r1 - m.d1 * w1 - m.M10 + k * (ft * m.r2 + m.d2 * w2 + m.M20)
    rate, _ = slip_rate(rig, w1, w2, stale)
    assert abs(rate) > 0.1


@pytest.mark.parametrize("s", [0.1, 0.01, -0.01, -0.15, 0.0])
@pytest.mark.parametrize("bound", [0.0, FORCE_ERROR_BOUND, 2.0])
def test_switching_term_sign_and_size(s, bound):
    """TB = TB_eq - TB_h s / (|s| + delta) with TB_h = (w2 r2 J1 / r1)(F + eta) (24) and
    F = r1 (w2 r1 J2 + w1 r2 J1) / (w2^2 r2 J1 J2) |Ft - F^t|max (26) written literally here.
    s > 0 (slip above the reference) lowers the torque below TB_eq, s < 0 raises it: s is driven to 0."""
    rig = Rig()
    ctrl = SMC({"force_error_bound": bound})
    slip, speed = 0.2, 15.0
    w1, w2 = wheel_speeds(rig, slip, speed)
    teq = ctrl.model.equivalent_torque(slip, w1, w2, speed)
    r1, r2, J1, J2 = rig.r1, rig.r2, rig.J1, rig.J2
    F = r1 * (w2 * r1 * J2 + w1 * r2 * J1) / (w2 ** 2 * r2 * J1 * J2) * bound
    th = w2 * r2 * J1 / r1 * (F + 1.2)
    u = ctrl.evaluate(slip, slip - s, w1, w2, speed)
    assert ctrl.sliding_variable == pytest.approx(s, abs=1e-15)
    assert u == pytest.approx(teq - th * s / (abs(s) + 0.2), rel=1e-12)
    if s > 0:
        assert u < teq
    elif s < 0:
        assert u > teq
    else:
        assert u == pytest.approx(teq, rel=1e-14)


def test_zero_boundary_layer_is_sign():
    """delta = 0: the switching function is sgn(s), sgn(0) = 0 (no 0/0)."""
    rig, ctrl = Rig(), SMC({"delta": 0.0})
    w1, w2 = wheel_speeds(rig, 0.2, 15.0)
    teq = ctrl.model.equivalent_torque(0.2, w1, w2, 15.0)
    th = w2 * rig.r2 * rig.J1 / rig.r1 * (1.2 + 0.0) + (rig.r1 + w1 * rig.J1 / (w2 * rig.J2) * rig.r2) * FORCE_ERROR_BOUND
    assert ctrl.evaluate(0.2, 0.2, w1, w2, 15.0) == pytest.approx(teq, rel=1e-14)
    assert ctrl.evaluate(0.2, 0.19, w1, w2, 15.0) == pytest.approx(teq - th, rel=1e-12)
    assert ctrl.evaluate(0.2, 0.21, w1, w2, 15.0) == pytest.approx(teq + th, rel=1e-12)


@pytest.mark.parametrize("w2", [0.0, -1.0, 1e-300, 5e-324])
@pytest.mark.parametrize("cls", [SMC, GraySMC])
def test_omega2_guard(cls, w2):
    """omega2 <= 0 (and a vanishing omega2 that makes k overflow): the documented safe output, full
    torque with abs_active False, never an exception or NaN (speed input kept above v_min)."""
    ctrl = cls()
    u = ctrl.evaluate(0.2, 0.2, 150.0, w2, 15.0)
    assert u == 9.03 and ctrl.abs_active is False
    ctrl.commit()
    # not latched: a valid speed restores the law
    ctrl.evaluate(0.2, 0.2, 120.0, 150.0, 15.0)
    assert ctrl.abs_active is True


def test_zero_wheel_speed_is_finite():
    """omega1 = 0 (locked wheel), omega2 > 0: k = 0, finite torque."""
    ctrl = SMC()
    u = ctrl.evaluate(1.0, 0.2, 0.0, 150.0, 15.0)
    assert math.isfinite(u) and 0.0 <= u <= 9.03


def test_slip_outside_unit_interval_is_clamped_for_the_friction():
    """Noisy slip beyond [-1, 1]: mu^ is taken at the clamped slip, the torque stays finite."""
    ctrl = SMC()
    for slip in (-3.0, -1.0, 1.0, 4.0):
        assert math.isfinite(ctrl.evaluate(slip, 0.2, 120.0, 150.0, 15.0))
    assert ctrl.model.mu(4.0, 15.0) == ctrl.model.mu(1.0, 15.0)


def test_gsmc_sliding_point():
    """(40): s = e + e_p, e = lambda - lambda_R, e_p = lambda_p - lambda_R, with lambda_p from an
    independent GrayPredictor fed the same samples; the torque is the SMC law at that s."""
    rig = Rig()
    gsmc, smc, gray = GraySMC(), SMC(), GrayPredictor(5, 10, 1.0)
    for slip in (0.02, 0.05, 0.09, 0.12, 0.15, 0.17, 0.18, 0.19):
        w1, w2 = wheel_speeds(rig, slip, 15.0)
        lp = gray.predict(slip)
        u = gsmc.evaluate(slip, 0.2, w1, w2, 15.0)
        s = (slip - 0.2) + (lp - 0.2)
        assert gsmc.slip_predicted == lp
        assert gsmc.sliding_variable == pytest.approx(s, abs=1e-15)
        # the same law on s: the SMC with reference slip - s has sliding variable s
        assert u == pytest.approx(smc.evaluate(slip, slip - s, w1, w2, 15.0), rel=1e-12)
        gsmc.commit()
        gray.push(slip)


def test_model_mismatch_changes_the_equivalent_torque():
    """A nominal Mg 10 % high: F^n and so TB_eq grow; the plant then sees dlambda/dt != 0."""
    rig = Rig()
    w1, w2 = wheel_speeds(rig, 0.2, 15.0)
    exact = SMC().model.equivalent_torque(0.2, w1, w2, 15.0)
    wrong = SMC({"Mg": 19.62 * 1.1}).model.equivalent_torque(0.2, w1, w2, 15.0)
    assert wrong > exact
    rate, scale = slip_rate(rig, w1, w2, wrong)
    assert rate > 1e-3 * scale                       # more torque: the slip grows


def test_force_error_bound_default_covers_parameter_sets():
    """The default |Ft - F^t|max (0.01 N) bounds the friction-force difference between the rig's two
    documented parameter sets (docs/MODEL.md, "Parameters": manual vs model file), measured with the plant
    core's own forces over slip [0, 1], torque [0, 9.03] N.m and speeds 1-19.4 m/s (0.0030 N)."""
    manual = Rig()
    model_file = Rig({"J1": 7.5281e-3, "J2": 25.603e-3, "d1": 1.2e-4, "d2": 2.25e-4, "M10": 0.003,
                      "M20": 0.093, "Mg": 19.6181})
    worst = 0.0
    for speed in np.linspace(1.0, 70 / 3.6, 8):
        for slip in np.linspace(0.0, 1.0, 41):
            for tb in np.linspace(0.0, 9.03, 5):
                w1, w2 = wheel_speeds(manual, slip, speed)
                worst = max(worst, abs(manual.forces(w1, w2, tb)[3] - model_file.forces(w1, w2, tb)[3]))
    assert 0.002 < worst < FORCE_ERROR_BOUND


@pytest.mark.parametrize("params, name", [({"delta": -0.1}, "delta"), ({"eta": 0.0}, "eta"), ({"eta": -1.2}, "eta"),
                                          ({"force_error_bound": -1.0}, "force_error_bound"),
                                          ({"J1": 0.0}, "J1"), ({"phi": 95.0}, "phi"),
                                          ({"friction_model": "magic"}, "friction_model")])
@pytest.mark.parametrize("cls", [SMC, GraySMC])
def test_bad_parameters(cls, params, name):
    """Out-of-range design or nominal-model parameters: ValueError naming the parameter and range."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be"):
        cls(params)


def test_nominal_geometry_checked_against_friction():
    """phi with sin(phi) - mu cos(phi) <= 0 somewhere (here 20 deg, mu up to 0.40): ValueError naming
    phi and the allowed range (as the plant's own check)."""
    with pytest.raises(ValueError, match=r"^phi = 20 deg .*phi must be in \(21\.\d\d, 90\) deg"):
        SMC({"phi": 20.0})


@pytest.mark.parametrize("params, name", [({"n": 3}, "n"), ({"H": 0}, "H")])
def test_bad_gray_parameters(params, name):
    """GSMC's gray parameters: n < 4 (27), H < 1 raise ValueError naming them."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be"):
        GraySMC(params)


@pytest.mark.parametrize("index, name", list(enumerate(["slip", "slip_ref", "omega1", "omega2", "vehicle_speed"])))
@pytest.mark.parametrize("cls", [SMC, GraySMC])
def test_nan_input_named(cls, index, name):
    """A NaN input raises ValueError naming the input (the FMU turns it into an FMI error)."""
    inputs = [0.2, 0.2, 120.0, 150.0, 15.0]
    inputs[index] = math.nan
    with pytest.raises(ValueError, match=rf"^{name} = nan"):
        cls().evaluate(*inputs)


def test_low_speed_switch_shared():
    """Below v_min the SMC outputs full torque too (the same switch as the PID), latched on commit
    once the ABS has been on."""
    ctrl = SMC({"v_min": 2.0})
    ctrl.evaluate(0.2, 0.2, 120.0, 150.0, 15.0)
    ctrl.commit()                                  # the ABS has been on
    assert ctrl.evaluate(0.2, 0.2, 15.0, 19.0, 1.9) == 9.03 and ctrl.abs_active is False
    ctrl.commit()
    assert ctrl.evaluate(0.2, 0.2, 120.0, 150.0, 15.0) == 9.03 and ctrl.abs_active is False


# -- the explicit reading of (19) -------------------------------------------------------------------

def explicit_eq19_by_hand(rig, slip, w1, w2, tb_prev):
    """(19) written as the paper writes it, with F^t = mu F^n of (4)-(5) at the previous torque tb_prev:
    TB_eq = (F^t r1 - d1 w1 - M10) + (w1 J1 / (w2 J2)) (F^t r2 + d2 w2 + M20)."""
    mu = rig.friction.mu(slip, w2 * rig.r2)
    phi = math.radians(rig.params["phi"])
    fn = (rig.d1 * w1 + rig.M10 + tb_prev + rig.Mg) / (rig.L * (math.sin(phi) - mu * math.cos(phi)))
    ft = mu * fn
    k = w1 * rig.J1 / (w2 * rig.J2)
    return (ft * rig.r1 - rig.d1 * w1 - rig.M10) + k * (ft * rig.r2 + rig.d2 * w2 + rig.M20)


@pytest.mark.parametrize("slip, speed", list(itertools.product(SLIPS, SPEEDS)))
@pytest.mark.parametrize("tb_prev", [0.0, 2.5, 9.03])
def test_explicit_equivalent_torque_is_eq19_by_hand(slip, speed, tb_prev):
    rig = Rig()
    w1, w2 = wheel_speeds(rig, slip, speed)
    smc = SMC({"equivalent_torque": "explicit"})
    got = smc.model.equivalent_torque(slip, w1, w2, speed, previous_torque=tb_prev)
    assert got == pytest.approx(explicit_eq19_by_hand(rig, slip, w1, w2, tb_prev), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("slip", SLIPS)
def test_explicit_form_at_the_exact_torque_is_the_exact_torque(slip):
    """The exact TB_eq is the fixed point of the explicit form: fed back as the previous torque it returns
    itself (to rounding)."""
    rig = Rig()
    w1, w2 = wheel_speeds(rig, slip, 15.0)
    model = SMC().model
    exact = model.equivalent_torque(slip, w1, w2, 15.0)
    assert model.equivalent_torque(slip, w1, w2, 15.0, previous_torque=exact) == pytest.approx(exact, rel=1e-12)


def test_explicit_smc_uses_its_previous_output():
    """The controller's explicit law: TB = TB_eq(previous output) - TB_h s / (|s| + delta); the previous
    output is 0 before the first commit and the committed torque after it; evaluate does not move it."""
    rig = Rig()
    smc = SMC({"equivalent_torque": "explicit"})
    slip, speed = 0.15, 15.0
    w1, w2 = wheel_speeds(rig, slip, speed)
    s = slip - 0.2
    previous = 0.0
    for _ in range(3):
        teq, th = smc.model.torques(slip, w1, w2, speed, smc.eta, smc.force_error_bound, previous)
        expected = min(max(teq - th * s / (abs(s) + smc.delta), 0.0), smc.brake_torque_max)
        assert smc.evaluate(slip, 0.2, w1, w2, speed) == pytest.approx(expected, rel=1e-12)
        assert smc.evaluate(slip, 0.2, w1, w2, speed) == pytest.approx(expected, rel=1e-12)   # no state change
        smc.commit()
        assert smc.previous_torque == smc.brake_torque
        previous = smc.brake_torque
    # the exact default does not read the previous torque
    exact = SMC()
    assert exact.params["equivalent_torque"] == "exact"
    teq, th = exact.model.torques(slip, w1, w2, speed, exact.eta, exact.force_error_bound)
    assert exact.evaluate(slip, 0.2, w1, w2, speed) == pytest.approx(teq - th * s / (abs(s) + exact.delta),
                                                                      rel=1e-12)


def test_equivalent_torque_reading_checked():
    with pytest.raises(ValueError, match=r"equivalent_torque.*'exact' \(0\), 'explicit' \(1\)"):
        SMC({"equivalent_torque": "implicit"})


def test_gsmc_forecasts_the_reference_when_asked():
    """predict_reference: s = (lambda - lambda_R) + (lambda_p - lambda_Rp), lambda_Rp from an independent
    GrayPredictor fed the reference samples; off (the default), the reference itself."""
    rig = Rig()
    gsmc = GraySMC({"predict_reference": True})
    slip_gray, ref_gray = GrayPredictor(5, 10, 1.0), GrayPredictor(5, 10, 1.0)
    for k, slip in enumerate((0.02, 0.05, 0.09, 0.12, 0.15, 0.17, 0.18, 0.19)):
        ref = 0.15 + 0.005 * k                  # a rising reference, as lambda*(V) while the car slows
        w1, w2 = wheel_speeds(rig, slip, 15.0)
        gsmc.evaluate(slip, ref, w1, w2, 15.0)
        s = (slip - ref) + (slip_gray.predict(slip) - ref_gray.predict(ref))
        assert gsmc.sliding_variable == pytest.approx(s, abs=1e-15)
        gsmc.commit()
        slip_gray.push(slip)
        ref_gray.push(ref)
    assert GraySMC().reference_predictor is None
