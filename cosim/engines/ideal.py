"""The ideal stop: the shortest stop a slip controller could reach on a given road, integrated on its own.

A perfect slip controller holds, at every instant, the slip that gives the largest deceleration on
the surface under the wheel, within the brake-torque limit. Holding a slip lambda fixes the wheel's
speed to the car's, w1 = (1 - lambda) r2 w2 / r1, so dw1/dt = c dw2/dt with c = (1 - lambda) r2 / r1.
With that, the rig's equations (2), (3), (5) (plant/rig.py; s1 = tanh(w1 / omega_eps),
s2 = tanh(w2 / omega_eps), D = sin(phi) - mu cos(phi)) are linear in Ft, TB and dw2/dt:

    J1 c dw2/dt = r1 Ft - d1 w1 - (M10 + TB) s1                                   (2)
    J2 dw2/dt   = -r2 Ft - d2 w2 - M20 s2                                          (3)
    Ft L D / mu = d1 w1 + (M10 + TB) s1 + Mg                                     (4), (5)

Eliminating TB between (2) and (5) and dw2/dt with (3), with k = J1 c / J2:

    Ft = (Mg + k (d2 w2 + M20 s2)) / (L D / mu - r1 - k r2),
    TB = (r1 Ft - d1 w1 - J1 c dw2/dt) / s1 - M10.

The holding torque grows with the slip on the rising side of the curve; near lambda = 1 it grows
without bound (s1 -> 0). The ideal slip lambda_i(V, road) maximises Ft, hence the deceleration
-dV/dt = r2 (r2 Ft + d2 w2 + M20 s2) / J2, over the slips whose holding torque is in [0, TB_max]: the
peak where the brake reaches it, else the slip at which the holding torque is the limit (a full
brake that does not lock: LuGre on a dry road, where the 9.03 N.m limit is below the peak's torque).
The search: a grid of :data:`GRID` slips, then golden-section refinement to 1e-10 between the best
feasible point's neighbours (the objective is taken as -inf where the torque is infeasible). Only
slips at which the wheel still turns at w1 >= 2.65 omega_eps are held (:data:`TURNING`): below, the
model's regularisation of sgn(w1) would let a nearly locked wheel be held with less torque than the
friction on it, which is numerics, not the rig.

Changes of the ideal slip are taken as instantaneous (a perfect controller), so the wheel's own
angular momentum is counted only through the term that keeps the slip constant: a real controller
can beat the ideal by a hair during a transient (e.g. a wheel spinning up on a high-mu road), never
for long.

The car's speed and distance (V, s) are integrated by scipy's ``solve_ivp`` (DOP853, rtol 1e-10,
atol 1e-12), restarted wherever the road's factor has a kink (the start and the end of every change)
and ended at ``end_speed``; no part of the co-simulation (FMUs, master, the rig's integrator) is used.
Below the rig's v_eps the slip and friction fade out (a regularisation), so ``end_speed`` must stay
above the combined-speed scale: :data:`END_SPEED` (3 m/s, where the controllers switch the ABS off).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from controllers.parameters import V_MIN

#: Slips of the first search grid (then golden section to 1e-10).
GRID = 100
#: The slowest wheel the ideal holds, in units of the rig's omega_eps: tanh(2.65) = 0.99 (module docstring).
TURNING = 2.65
#: Default end of the ideal stop [m/s]: where the controllers switch the ABS off (controllers.switch).
END_SPEED = V_MIN
RTOL = 1e-10
ATOL = 1e-12
#: Longest integrator step [s]: the ideal slip switches between the torque limit and the curve's peak,
#: where the deceleration has a kink; short steps keep the trial points near the trajectory.
MAX_STEP = 0.05
#: Spacing of the recorded trajectory [s] (from the integrator's dense output), and of its ideal slips
#: (each costs a search; NaN between).
SAMPLE = 1e-3
SLIP_SAMPLE = 5e-2


@dataclass(frozen=True)
class Hold:
    """What holding the slip ``slip`` at car speed ``speed`` takes and gives."""

    slip: float
    friction_force: float    # N
    brake_torque: float      # N.m, the torque that holds the slip
    deceleration: float      # m/s2, -dV/dt


class IdealController:
    """The holding torque and the best slip of a rig (its parameters; the friction scaled by a road
    factor), from the closed forms of the module docstring."""

    def __init__(self, plant_params: Mapping[str, Any] | None = None, friction=None):
        from plant.rig import Rig

        rig = Rig(plant_params, friction=friction)
        self.rig = rig
        self.friction = rig.friction
        self._scaled: dict[float, Any] = {}

    def hold(self, slip: float, speed: float, road_factor: float = 1.0) -> Hold:
        """Ft, the holding torque and the deceleration of holding ``slip`` at car speed ``speed``."""
        r = self.rig
        mu = self._model(road_factor).mu(slip, speed)
        w2 = speed / r.r2
        w1 = (1.0 - slip) * speed / r.r1
        s1, s2 = math.tanh(w1 / r.w_eps), math.tanh(w2 / r.w_eps)
        c = (1.0 - slip) * r.r2 / r.r1
        k = r.J1 * c / r.J2
        drag = r.d2 * w2 + r.M20 * s2
        den = r.L * (r.sin_phi - mu * r.cos_phi) / mu - r.r1 - k * r.r2 if mu > 0.0 else math.inf
        ft = (r.Mg + k * drag) / den if den > 0.0 else math.inf
        dw2 = -(r.r2 * ft + drag) / r.J2
        tb = (r.r1 * ft - r.d1 * w1 - r.J1 * c * dw2) / s1 - r.M10 if s1 > 0.0 else math.inf
        return Hold(slip, ft, tb, -r.r2 * dw2)

    def best(self, speed: float, road_factor: float = 1.0) -> Hold:
        """The hold with the largest friction force among the slips whose torque is in [0, TB_max]."""
        tb_max = self.rig.tb_max

        def force(slip: float) -> float:
            h = self.hold(slip, speed, road_factor)
            return h.friction_force if 0.0 <= h.brake_torque <= tb_max and math.isfinite(h.friction_force) else -math.inf

        # slips at which the wheel turns fast enough that the model's sgn(w1) = tanh(w1 / omega_eps) is
        # ~1 (w1 >= TURNING omega_eps): the brake torque of a nearly locked wheel is regularised away
        top = min(1.0, 1.0 - TURNING * self.rig.w_eps * self.rig.r1 / speed) if speed > 0.0 else 0.0
        slips = np.linspace(0.0, top, GRID + 1)[1:]
        values = np.array([force(x) for x in slips])
        i = int(np.argmax(values))
        if not math.isfinite(values[i]):
            raise ArithmeticError(f"no slip can be held at V = {speed:g} m/s within [0, {tb_max:g}] N.m")
        lo, hi = (slips[i - 1] if i else 0.0), (slips[i + 1] if i + 1 < len(slips) else slips[i])
        return self.hold(_golden_max(force, float(lo), float(hi)), speed, road_factor)

    def _model(self, factor: float):
        model = self._scaled.get(factor)
        if model is None:
            model = self._scaled[factor] = self.friction.scaled(factor)
        return model


def _golden_max(f: Callable[[float], float], lo: float, hi: float, tol: float = 1e-10) -> float:
    """The best point golden-section search (:func:`plant.friction.golden_max`) finds in [lo, hi]: the
    best of every point it evaluated and of the bracket's ends (the objective is -inf beyond a torque
    limit, so the last midpoint may be just outside it)."""
    from plant.friction import golden_max

    seen: dict[float, float] = {lo: f(lo), hi: f(hi)}

    def g(x: float) -> float:
        seen[x] = f(x)
        return seen[x]

    g(golden_max(g, lo, hi, tol))
    return max(seen, key=lambda x: seen[x])


@dataclass
class IdealStop:
    """The ideal stop's trajectory (``time``, ``speed``, ``distance``, ``road_factor`` every
    :data:`SAMPLE` seconds from the integrator's dense output; ``slip`` every :data:`SLIP_SAMPLE`
    seconds, NaN between) and its end: ``stop_time`` [s] and ``stop_distance`` [m] at ``end_speed``."""

    time: np.ndarray
    speed: np.ndarray
    distance: np.ndarray
    slip: np.ndarray
    road_factor: np.ndarray
    end_speed: float
    stop_time: float
    stop_distance: float

    def distance_at_speed(self, speed: float) -> float:
        """Distance [m] at which the ideal stop slows to ``speed`` (>= end_speed)."""
        return float(np.interp(-speed, -self.speed, self.distance))

    def time_at_distance(self, distance: float) -> float:
        return float(np.interp(distance, self.distance, self.time))

    def speed_at_time(self, time: float) -> float:
        return float(np.interp(time, self.time, self.speed))


def stop(plant_params: Mapping[str, Any] | None = None, road=None, end_speed: float = END_SPEED,
         max_time: float = 60.0, friction=None) -> IdealStop:
    """The ideal stop of the rig ``plant_params`` (its v0, friction model and road; ``friction``
    overrides the model as in :class:`plant.rig.Rig`) on ``road`` (a :class:`plant.road.Profile`, its
    factors on the plant's road; None: the plant's own road) down to ``end_speed`` [m/s]. See the
    module docstring."""
    from scipy.integrate import solve_ivp

    ideal = IdealController(plant_params, friction)
    v0 = ideal.rig.params["v0"]
    if not end_speed < v0:
        raise ValueError(f"end_speed = {end_speed!r} is not allowed: must be below v0 = {v0:g} m/s")
    timed = road is not None and road.position == "time"

    def factor(t: float, s: float) -> float:
        return 1.0 if road is None else road.factor_at(t if timed else s)

    def rhs(t, y):
        # a trial point of the integrator past the end speed is evaluated at the end speed (the
        # deceleration is continuous there; the event ends the run before any such point is kept)
        return [-ideal.best(max(y[0], end_speed), factor(t, y[1])).deceleration, y[0]]

    def slow(t, y):
        return y[0] - end_speed
    slow.terminal, slow.direction = True, -1                      # type: ignore[attr-defined]

    kinks = sorted({x for seg in (road.segments[1:] if road else ()) for x in (seg.start, seg.start + seg.ramp)})
    t0, y0, pieces = 0.0, [v0, 0.0], []
    for kink in [*kinks, math.inf]:
        def reach(t, y, kink=kink):
            return (t if timed else y[1]) - kink
        reach.terminal, reach.direction = True, 1                 # type: ignore[attr-defined]
        sol = solve_ivp(rhs, (t0, max_time), y0, method="DOP853", rtol=RTOL, atol=ATOL, max_step=MAX_STEP,
                        events=[slow, reach] if math.isfinite(kink) else [slow], dense_output=True)
        if sol.status != 1:
            raise ArithmeticError(f"the ideal stop did not reach {end_speed:g} m/s within {max_time:g} s")
        t1 = float(sol.t[-1])
        # dense samples every SAMPLE seconds (the solver's own points are up to MAX_STEP apart)
        times = np.append(np.arange(t0, t1, SAMPLE), t1)
        pieces.append((times, sol.sol(times)))
        t0, y0 = t1, [float(sol.y[0, -1]), float(sol.y[1, -1])]
        if len(sol.t_events[0]):
            break
    t = np.concatenate([p[0] for p in pieces])
    v = np.concatenate([p[1][0] for p in pieces])
    s = np.concatenate([p[1][1] for p in pieces])
    factors = np.array([factor(a, b) for a, b in zip(t, s)])
    every = max(1, int(round(SLIP_SAMPLE / SAMPLE)))
    slips = np.array([ideal.best(max(a, end_speed), f).slip if i % every == 0 or i == len(t) - 1 else math.nan
                      for i, (a, f) in enumerate(zip(v, factors))])
    return IdealStop(t, v, s, slips, factors, end_speed, float(t[-1]), float(s[-1]))


#: Plant parameters that do not enter the ideal stop: it is noise-free and reads the true speeds, so
#: the measurement noise and the encoder play no part (the runs of a sweep's seeds share one stop).
NOT_IDEAL = frozenset({"seed", "noise_power", "noise_sample_time", "encoder", "encoder_resolution",
                       "encoder_sample_time"})


def stop_for(plant_params: Mapping[str, Any], road_params: Mapping[str, Any] | None = None) -> IdealStop:
    """:func:`stop` for the parameter values of a run (the plant's, and the road component's if the
    system has one), kept per distinct pair of what enters it (:data:`NOT_IDEAL` left out)."""
    import json

    plant = {k: v for k, v in plant_params.items() if k not in NOT_IDEAL}
    return _stop_for(json.dumps(plant, sort_keys=True, default=str),
                     json.dumps(dict(road_params or {}), sort_keys=True, default=str))


@functools.lru_cache(maxsize=64)
def _stop_for(plant_json: str, road_json: str) -> IdealStop:
    import json

    from plant.road import Profile

    road = json.loads(road_json)
    return stop(json.loads(plant_json), Profile.from_parameters(road) if road else None)


def jump_metrics_for(data: np.ndarray, values: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """The mu-jump metrics of one run (:func:`cosim.metrics.jump_metrics`) against the ideal stop of its
    plant and road, and that stop's distance (``ideal_distance``). ``values``: the run's parameter
    values per component (``plant`` and, if the system has one, ``road``)."""
    from ..metrics import jump_metrics

    ideal = stop_for(values.get("plant", {}), values.get("road"))
    return {**jump_metrics(data, ideal), "ideal_distance": ideal.stop_distance}
