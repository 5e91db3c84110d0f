"""What the plant does on a road that changes, against an independent integration (docs/MODEL.md,
"Roads that change").

The rig's states are the wheel speeds (and distance); its friction models are pseudo-static (no state
of their own), so a change of road changes mu at once and the states stay continuous. The road reaches
the plant as an input held over each communication step (zero-order hold, like the brake torque).

Expected values: scipy's solve_ivp (DOP853, rtol 1e-11, atol 1e-12) on the rig's own right-hand side
(plant.rig.Rig.derivatives, with its friction scaled by the road factor):

* with the road sampled as the plant takes it - held over [t_k, t_k+1) at its value at the distance
  s(t_k) - the plant's fixed-step RK4 must agree to its own integration error (asserted 1e-7,
  measured at most 1.2e-9 in any state after 1.5 s);
* with the road inside the right-hand side (a continuous function of the distance; the integration
  restarted at each kink of the profile), the sampled road differs by the hold: a ramp becomes a
  staircase of steps V h long, an error that halves with the communication step h (first order); a
  step acts up to V h late (19 mm at 70 km/h and 1 ms), at a point set by where the grid falls.
  Measured at 1 ms, 1.5 s from 70 km/h under 2 N.m: 17 um (ramp) and 12 um (step) in the distance.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant.road import parse
from plant.rig import Rig
from plant.system import RigSystem

PLANT = {"friction_model": "lugre", "v0": 70 / 3.6}
TORQUE = 2.0            # N.m: below the snow lock, so the wheel rolls on both surfaces
END = 1.5               # s


def rhs_with(rig, factor_of):
    """The rig's right-hand side (w1, w2, s) with the road factor given by ``factor_of(t, s)``."""
    def f(t, y):
        rig.set_road(factor_of(t, y[2]))
        dw1, dw2, _ = rig.derivatives(y[0], y[1], 0.0, TORQUE)
        return [dw1, dw2, rig.r2 * y[1]]
    return f


def plant_run(profile, h):
    plant = RigSystem(PLANT)
    n = int(round(END / h))
    for k in range(n):
        plant.step(TORQUE, h, k * h, profile.factor_at(plant.distance))
    return np.array([plant.omega1, plant.omega2, plant.distance])


def held_truth(profile, h):
    """solve_ivp restarted at every t_k with the road held at its value at s(t_k)."""
    rig = Rig(PLANT)
    y = [rig.state[0], rig.state[1], 0.0]
    for k in range(int(round(END / h))):
        factor = profile.factor_at(y[2])
        sol = solve_ivp(rhs_with(rig, lambda t, s: factor), (k * h, (k + 1) * h), y, method="DOP853",
                        rtol=1e-11, atol=1e-12)
        y = list(sol.y[:, -1])
    return np.array(y)


def continuous_truth(profile):
    """solve_ivp with the road a function of the distance, restarted where the profile has a kink."""
    rig = Rig(PLANT)
    kinks = sorted({x for seg in profile.segments[1:] for x in (seg.start, seg.start + seg.ramp)})
    y, t0 = [rig.state[0], rig.state[1], 0.0], 0.0
    for kink in [*kinks, math.inf]:
        def reach(t, y, kink=kink):
            return y[2] - kink
        reach.terminal, reach.direction = True, 1
        sol = solve_ivp(rhs_with(rig, lambda t, s: profile.factor_at(s)), (t0, END), y, method="DOP853",
                        rtol=1e-11, atol=1e-12, events=[reach] if math.isfinite(kink) else None)
        t0, y = float(sol.t[-1]), list(sol.y[:, -1])
        if t0 >= END:
            break
    return np.array(y)


@pytest.mark.parametrize("road", ["dry:0,snow:6", "snow:0,dry:4+3"])
def test_plant_on_a_sampled_road_is_the_tight_integration(road):
    profile = parse(road)
    ours, truth = plant_run(profile, 1e-3), held_truth(profile, 1e-3)
    assert np.all(np.abs(ours - truth) <= 1e-7 * np.maximum(1.0, np.abs(truth))), ours - truth
    assert profile.factor_at(ours[2]) != profile.factor_at(0.0)         # the run crossed the change


def test_a_held_ramp_converges_at_first_order():
    """A ramp (snow to dry over 3 m) becomes a staircase of steps V h long: the error halves with h."""
    profile = parse("snow:0,dry:4+3")
    exact = continuous_truth(profile)
    errors = [abs(plant_run(profile, h)[2] - exact[2]) for h in (1e-3, 5e-4, 2.5e-4)]
    assert errors[0] < 0.02                                             # m, at the systems' 1 ms
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(1.8 < r < 2.2 for r in ratios), (errors, ratios)         # 2: first order in h


def test_a_held_step_acts_at_most_one_step_late():
    """A step takes effect at the first communication point at or after the crossing: up to V h of
    road late, which depends on where the grid falls (not smoothly on h); the error stays below the
    distance the car covers in that step."""
    profile = parse("dry:0,snow:6")
    exact = continuous_truth(profile)
    for h in (1e-3, 5e-4, 2.5e-4):
        assert abs(plant_run(profile, h)[2] - exact[2]) < PLANT["v0"] * h
