"""The reference slip: constant (paper section V, lambda_R = 0.2) and velocity-dependent (the peaks of
the pseudo-static LuGre curves of Fig. 3, docs/MODEL.md, "Reference slip").

Expected values come from the plant core's friction module (find_peak on its LuGre model, the Inteco
polynomial) and from linear interpolation by hand between two table points.
"""
import math

import pytest

from controllers.reference import Reference, velocity_table
from plant.friction import FIG3_SPEEDS, ROAD_CONDITIONS, IntecoPolynomial, PseudoStaticLuGre, find_peak


@pytest.mark.parametrize("speed", [0.0, 3.0, 19.44, 45.0])
def test_constant_mode(speed):
    """lambda_R = 0.2 at every speed; mu_peak is the Inteco curve (7) at 0.2 (documented choice)."""
    ref = Reference()
    slip, mu = ref.evaluate(speed)
    assert slip == 0.2
    assert mu == pytest.approx(IntecoPolynomial().mu(0.2), rel=1e-15)
    assert mu == pytest.approx(0.3953, abs=2e-4)      # the curve's peak is 0.3954 at 0.1875


def test_constant_mode_value():
    """Another constant slip; mu_peak from the plant core's Inteco polynomial at it."""
    slip, mu = Reference({"constant_slip": 0.12}).evaluate(10.0)
    assert slip == 0.12 and mu == pytest.approx(IntecoPolynomial().mu(0.12))


@pytest.mark.parametrize("speed", FIG3_SPEEDS)
def test_velocity_mode_at_table_speeds(speed):
    """At the Fig. 3 speeds the reference is the peak of the plant core's LuGre curve (find_peak)."""
    peak = find_peak(PseudoStaticLuGre(), speed)
    slip, mu = Reference({"mode": "velocity"}).evaluate(speed)
    assert slip == pytest.approx(peak.slip, rel=1e-12)
    assert mu == pytest.approx(peak.mu, rel=1e-12)


def test_velocity_mode_interpolates_linearly():
    """Halfway between 18 and 21 m/s the reference is the mean of the two peaks (hand interpolation);
    at 19 m/s one third of the way."""
    lo, hi = find_peak(PseudoStaticLuGre(), 18.0), find_peak(PseudoStaticLuGre(), 21.0)
    ref = Reference({"mode": "velocity"})
    slip, mu = ref.evaluate(19.5)
    assert slip == pytest.approx(0.5 * (lo.slip + hi.slip), rel=1e-12)
    assert mu == pytest.approx(0.5 * (lo.mu + hi.mu), rel=1e-12)
    slip, _ = ref.evaluate(19.0)
    assert slip == pytest.approx(lo.slip + (hi.slip - lo.slip) / 3.0, rel=1e-12)


def test_velocity_mode_clamped_outside_table():
    """Below 6 m/s the 6 m/s peak, above 30 m/s the 30 m/s peak (docs/MODEL.md, "Reference slip")."""
    ref = Reference({"mode": "velocity"})
    p6, p30 = find_peak(PseudoStaticLuGre(), 6.0), find_peak(PseudoStaticLuGre(), 30.0)
    for v in (0.0, 1.0, 5.99, -2.0):
        assert ref.evaluate(v)[0] == pytest.approx(p6.slip, rel=1e-12)
    for v in (30.0, 31.0, 100.0):
        assert ref.evaluate(v)[0] == pytest.approx(p30.slip, rel=1e-12)


def test_velocity_table_trend():
    """Fig. 3: the peak slip falls with speed (0.27 at 6 m/s to 0.14 at 30 m/s on a dry road)."""
    table = velocity_table("dry")
    slips = [p.slip for p in table]
    assert all(a > b for a, b in zip(slips, slips[1:]))
    assert 0.25 < slips[0] < 0.28 and 0.13 < slips[-1] < 0.15


@pytest.mark.parametrize("road", [r for r in ROAD_CONDITIONS if r != "dry"])
def test_road_condition_selectable(road):
    """Another road scales h of the LuGre model: the table's mu* are lower than on a dry road, and
    equal to find_peak on the plant's LuGre model with that road factor."""
    wet = Reference({"mode": "velocity", "road": road})
    dry = Reference({"mode": "velocity"})
    peak = find_peak(PseudoStaticLuGre(theta=ROAD_CONDITIONS[road]), 12.0)
    slip, mu = wet.evaluate(12.0)
    assert slip == pytest.approx(peak.slip, rel=1e-12) and mu == pytest.approx(peak.mu, rel=1e-12)
    assert mu < dry.evaluate(12.0)[1]


def test_outputs_and_commit():
    """The reference is stateless: commit changes nothing; outputs() reports the last evaluate."""
    ref = Reference({"mode": "velocity"})
    ref.evaluate(12.0)
    ref.commit()                       # stateless: nothing changes
    assert ref.outputs() == {"slip_ref": ref.slip_ref, "mu_peak": ref.mu_peak}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_speed(bad):
    """A non-finite car speed raises ValueError naming vehicle_speed."""
    with pytest.raises(ValueError, match=r"^vehicle_speed = .*finite"):
        Reference().evaluate(bad)


@pytest.mark.parametrize("params, name", [({"mode": "table"}, "mode"), ({"constant_slip": 1.5}, "constant_slip"),
                                          ({"constant_slip": 0.0}, "constant_slip"), ({"road": "mud"}, "road")])
def test_bad_parameters(params, name):
    """Unknown mode or road, slip outside (0, 1]: ValueError naming the parameter and its range."""
    with pytest.raises(ValueError, match=rf"^{name} = .*must be"):
        Reference(params)
