"""The ideal stop (cosim.engines.ideal) and the mu-jump metrics (cosim.metrics.jump_metrics).

Where the expected numbers come from:

* the holding torque: the rig's own right-hand side (plant.rig.Rig.derivatives) at the held state
  must keep the slip constant (d lambda/dt = 0 to round-off) and give the closed form's deceleration;
* the best slip: a brute-force maximum over 5001 slips of the same feasibility rule;
* the integration: a friction coefficient that does not depend on the slip (a test model) on bearings
  without friction makes the ideal deceleration a constant a = r2^2 Ft / J2, so the distance from V0
  to V_end is (V0^2 - V_end^2) / (2 a), per surface of a road with a jump (analytic);
* the metrics: synthetic runs whose values are known by construction.
"""
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from cosim import metrics
from cosim.engines import ideal
from plant.friction import ROAD_CONDITIONS, PseudoStaticLuGre, find_peak
from plant.road import parse
from plant.rig import Rig

LUGRE = {"friction_model": "lugre"}


@pytest.mark.parametrize("theta, slip, speed", [(1.0, 0.02, 19.0), (ROAD_CONDITIONS["snow"], 0.05, 12.0),
                                                (ROAD_CONDITIONS["wet"], 0.6, 8.0), (0.3, 0.15, 4.0)])
def test_holding_torque_keeps_the_slip_in_the_rigs_own_equations(theta, slip, speed):
    c = ideal.IdealController({**LUGRE, "road": "dry"})
    hold = c.hold(slip, speed, theta)
    rig = Rig({**LUGRE, "road": "dry"})
    rig.set_road(theta)
    w2 = speed / rig.r2
    w1 = (1.0 - slip) * speed / rig.r1
    dw1, dw2, _ = rig.derivatives(w1, w2, 0.0, hold.brake_torque)
    # lambda = 1 - r1 w1 / (r2 w2) is constant iff dw1 / w1 = dw2 / w2
    assert dw1 / w1 == pytest.approx(dw2 / w2, rel=1e-12)
    assert -rig.r2 * dw2 == pytest.approx(hold.deceleration, rel=1e-12)
    assert rig.forces(w1, w2, hold.brake_torque)[3] == pytest.approx(hold.friction_force, rel=1e-12)


@pytest.mark.parametrize("theta, speed", [(1.0, 18.0), (1.0, 5.0), (ROAD_CONDITIONS["wet"], 15.0),
                                          (ROAD_CONDITIONS["snow"], 10.0), (ROAD_CONDITIONS["ice"], 6.0)])
def test_best_slip_is_the_best_feasible_one_on_a_fine_grid(theta, speed):
    c = ideal.IdealController(LUGRE)
    best = c.best(speed, theta)
    top = 1.0 - ideal.TURNING * c.rig.w_eps * c.rig.r1 / speed
    grid = [c.hold(x, speed, theta) for x in np.linspace(1e-5, top, 5001)]
    feasible = [h.friction_force if 0.0 <= h.brake_torque <= c.rig.tb_max else -math.inf for h in grid]
    i = int(np.argmax(feasible))
    assert 0.0 <= best.brake_torque <= c.rig.tb_max * (1 + 1e-12)
    assert best.friction_force >= feasible[i] * (1 - 1e-9)
    # no better than the grid can hide: near an interior peak a parabola through the best point rises
    # at most a quarter of its drop to the lower neighbour; at the torque limit, to the next neighbour
    neighbours = [grid[j].friction_force for j in (i - 1, i + 1) if 0 <= j < len(grid)]
    parabola = feasible[i] + 0.25 * (feasible[i] - min(neighbours))
    assert best.friction_force <= max(parabola, *neighbours)


def test_dry_road_is_brake_limited_snow_is_not():
    """Issue item 6: on dry LuGre the 9.03 N.m limit is reached below the curve's peak slip; on snow the
    ideal slip is near the curve's peak (it maximises Ft, whose lever term moves it a little)."""
    c = ideal.IdealController(LUGRE)
    dry = c.best(15.0, 1.0)
    assert dry.brake_torque == pytest.approx(9.03, rel=1e-7)     # slip to 1e-10, dTB/dslip ~ 400 N.m
    assert dry.slip < find_peak(PseudoStaticLuGre(), 15.0).slip
    snow = c.best(15.0, ROAD_CONDITIONS["snow"])
    assert snow.brake_torque < 9.03
    assert snow.slip == pytest.approx(find_peak(PseudoStaticLuGre(theta=ROAD_CONDITIONS["snow"]), 15.0).slip,
                                      abs=0.01)


def test_on_the_inteco_curve_the_locked_wheel_is_near_the_ideal():
    """Issue item 6: mu(1) = 0.399 is the curve's largest value, yet the held slip that brakes best is
    near its local peak (0.19): the brake torque of a turning wheel also presses the lever; a wheel at
    slip 0.99 brakes within 3 % of it."""
    c = ideal.IdealController({})
    best = c.best(15.0)
    assert 0.1 < best.slip < 0.25
    nearly_locked = c.hold(0.99, 15.0)
    assert 0.97 * best.deceleration < nearly_locked.deceleration < best.deceleration


@dataclass(frozen=True)
class FlatFriction:
    """A test model: mu = level, whatever the slip and speed (scaled by a road factor)."""

    level: float = 0.3

    def mu(self, slip, speed):
        return math.copysign(self.level, slip) if slip else 0.0

    def bound(self, speed_max):
        return self.level

    def fast(self):
        return self.mu

    def scaled(self, factor):
        return self if factor == 1.0 else replace(self, level=self.level * factor)


def _flat_deceleration(level, plant):
    """-dV/dt of the best hold on a flat mu: Ft is largest at the smallest slip (k = J1 (1 - lambda)
    r2 / (J2 r1) largest), i.e. lambda -> 0; without bearing friction Ft = Mg / (L D / mu - r1 - k r2)."""
    rig = Rig(plant, friction=FlatFriction(level))
    k = rig.J1 * rig.r2 / (rig.J2 * rig.r1)
    ft = rig.Mg / (rig.L * (rig.sin_phi - level * rig.cos_phi) / level - rig.r1 - k * rig.r2)
    return rig.r2 ** 2 * ft / rig.J2


def test_ideal_stop_on_a_jump_is_the_analytic_stop():
    plant = {"v0": 20.0, "d1": 0.0, "d2": 0.0, "M10": 0.0, "M20": 0.0}
    road = parse("dry:0,dry*0.2:6")
    result = ideal.stop(plant, road, end_speed=3.0, friction=FlatFriction(0.3))
    a1, a2 = _flat_deceleration(0.3, plant), _flat_deceleration(0.06, plant)
    v_jump2 = 20.0 ** 2 - 2 * a1 * 6.0
    expected = 6.0 + (v_jump2 - 3.0 ** 2) / (2 * a2)
    # the best slip is the grid's first point above 0 (refined): k differs from lambda = 0 by ~1e-10
    assert result.stop_distance == pytest.approx(expected, rel=1e-8)
    assert result.stop_time == pytest.approx((20.0 - math.sqrt(v_jump2)) / a1 + (math.sqrt(v_jump2) - 3.0) / a2,
                                             rel=1e-8)
    assert result.distance_at_speed(math.sqrt(v_jump2)) == pytest.approx(6.0, rel=1e-6)
    assert result.road_factor[0] == 1.0 and result.road_factor[-1] == 0.2


def test_the_noise_and_the_encoder_do_not_enter_the_ideal_stop():
    # the ideal reads the true speeds of the rig (plant.rig.Rig, which has no noise): two runs that
    # differ only in their noise and encoder share one stop; another v0 is another stop
    base = {**LUGRE, "v0": 12.0}
    noisy = {**base, "seed": 7, "noise_power": 1e-4, "encoder": True}
    assert ideal.stop_for({**base, "seed": 1}) is ideal.stop_for(noisy)
    assert ideal.stop_for(base).stop_distance == ideal.stop(base).stop_distance
    assert ideal.stop_for({**base, "v0": 11.0}).stop_distance < ideal.stop_for(base).stop_distance


def test_ideal_stop_refuses_an_end_above_the_start():
    with pytest.raises(ValueError, match="end_speed = 30.0 is not allowed: must be below v0 = 20 m/s"):
        ideal.stop({"v0": 20.0}, end_speed=30.0)


# -- the metrics ------------------------------------------------------------------------------------------
def _run(speeds, slips, refs, segments, step=1e-3):
    n = len(speeds)
    dtype = [("time", float), ("plant.vehicle_speed", float), ("plant.slip", float), ("plant.distance", float),
             ("reference.slip_ref", float), ("road.segment", np.int64)]
    data = np.zeros(n, dtype=dtype)
    data["time"] = np.arange(n) * step
    data["plant.vehicle_speed"], data["plant.slip"] = speeds, slips
    data["reference.slip_ref"], data["road.segment"] = refs, segments
    data["plant.distance"] = np.concatenate([[0.0], np.cumsum(np.asarray(speeds)[:-1] * step)])
    return data


def test_jump_metrics_of_a_constructed_run():
    """Speed falls 20 -> 10 m/s in 0.5 s (20 m/s2), then 10 -> 2 m/s in 1 s (8 m/s2); the road changes at
    row 500; the slip jumps to 0.95 for 30 rows, then is off the reference for 100 rows, then on it."""
    n1, n2 = 500, 1001
    speeds = np.concatenate([20.0 - 20.0 * np.arange(n1) * 1e-3, 10.0 - 8.0 * np.arange(n2) * 1e-3])
    slips = np.full(n1 + n2, 0.1)
    slips[n1:n1 + 30] = 0.95
    slips[n1 + 30:n1 + 130] = 0.2
    data = _run(speeds, slips, np.full(n1 + n2, 0.1), np.r_[np.ones(n1), 2 * np.ones(n2)].astype(int))
    m = metrics.jump_metrics(data)
    end = int(np.flatnonzero(speeds <= 3.0)[0])
    assert metrics.change_row(data) == n1
    assert m["lock_time"] == pytest.approx(0.030)
    assert m["change_speed"] == 10.0 and m["peak_slip_after"] == 0.95
    assert m["recovery_time"] == pytest.approx(0.130)
    assert m["decel_before"] == pytest.approx((20.0 - 10.0) / 0.5)
    assert m["decel_after"] == pytest.approx((10.0 - speeds[end]) / ((end - n1) * 1e-3))
    assert m["distance"] == data["plant.distance"][end]
    assert math.isnan(m["utilisation"])


def test_a_lock_below_the_end_speed_does_not_count_and_no_recovery_is_nan():
    speeds = np.linspace(10.0, 0.0, 1001)
    slips = np.where(speeds < 3.0, 1.0, 0.3)
    data = _run(speeds, slips, np.full(1001, 0.1), np.r_[np.ones(300), 2 * np.ones(701)].astype(int))
    m = metrics.jump_metrics(data)
    assert m["lock_time"] == 0.0 and math.isnan(m["recovery_time"])


def test_a_run_without_a_road_has_no_change_metrics():
    data = _run(np.linspace(10.0, 0.0, 101), np.full(101, 0.1), np.full(101, 0.1), np.ones(101, int))
    data = data[[n for n in data.dtype.names if n != "road.segment"]]
    m = metrics.jump_metrics(data)
    assert metrics.change_row(data) is None
    assert math.isnan(m["change_speed"]) and math.isnan(m["decel_before"]) and m["lock_time"] == 0.0


def test_utilisation_is_the_ideal_distance_over_the_runs():
    """A run braking at half the ideal's constant deceleration (a flat mu) needs twice its distance."""
    plant = {"v0": 20.0, "d1": 0.0, "d2": 0.0, "M10": 0.0, "M20": 0.0}
    best = ideal.stop(plant, friction=FlatFriction(0.3))
    a = _flat_deceleration(0.3, plant) / 2
    n = int((20.0 - 2.9) / a / 1e-3) + 2
    speeds = 20.0 - a * np.arange(n) * 1e-3
    k = n // 6                                       # the change at ~12 m, within the ideal stop (21.9 m)
    data = _run(speeds, np.full(n, 0.1), np.full(n, 0.1), np.r_[np.ones(k), 2 * np.ones(n - k)].astype(int))
    m = metrics.jump_metrics(data, best)
    assert m["utilisation"] == best.stop_distance / m["distance"]
    assert m["utilisation"] == pytest.approx(0.5, rel=2e-3)          # the run's distance is sampled at 1 ms
    assert m["utilisation_before"] == pytest.approx(0.5, rel=1e-6)
    assert m["utilisation_after"] == pytest.approx(0.5, rel=2e-3)
