"""A plain-Python closed loop of a mu-jump system: plant, road, reference and controller, wired and
sampled as the co-simulation master does (:mod:`cosim.engines.core_loop` for the paper's systems).

Components: the plant :class:`plant.system.RigSystem` (no direct feedthrough), the road
:class:`plant.road.Road` (direct feedthrough: distance -> road factor), the reference
:class:`controllers.reference.Reference` (direct feedthrough: V, road factor -> lambda_R) and a
controller (direct feedthrough, state). Connections: :data:`cosim.scenario.CONNECTIONS` and
:data:`cosim.scenario.ROAD_CONNECTIONS` (plant.distance -> road; road.road_factor -> plant, reference).

Initialization in dependency order: y_0 (the plant, road factor 1 and torque 0 at t = 0: its t = 0
outputs do not depend on either), q_0 = Road(s_0), r_0 = R(V_0, q_0), u_0 = C(y_0, r_0).

**Gauss-Seidel** (dependency order at every step k):

    q_k = Road(s_k, t_k),  r_k = R(V_k, q_k),  u_k = C(y_k, r_k),  plant.step(u_k, q_k),  commit

**Jacobi** (every output read at t_k, then every input set, then every component steps; a
feedthrough component read before its inputs are set gives what it computed in its last step):

    read q_k = Road(s_(k-1)), r_k = R(V_(k-1), q_(k-1)), u_k = C(y_(k-1), r_(k-1)) (the values of t_0 at k = 0),
    the plant applies u_k and q_k over [t_k, t_k+1); the reference commits with (V_k, q_k).

A road along time gives Road(t_k) at t_k in both (its output is brought to the new time after each
step, fmus/RoadProfile.py), with the FMU's clock: t_k is where its previous step ended, t_(k-1) + h
in doubles (not k h: the FMU learns the master's t_k only when it steps). Recording: one row per t_k with every output as the master reads it, the
master's column names; the run ends after the row at which the plant reports ``stopped``, or at the
last point not after ``stop_time``. ``tests/system/test_road_systems.py`` shows that the FMUs
through :mod:`cosim.master` give these rows exactly.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from controllers.base import OUTPUTS as CONTROLLER_OUTPUTS
from controllers.reference import OUTPUTS as REFERENCE_OUTPUTS
from controllers.reference import Reference
from plant.road import OUTPUTS as ROAD_OUTPUTS
from plant.road import Road
from plant.system import OUTPUTS as PLANT_OUTPUTS
from plant.system import RigSystem

from .. import registry

__all__ = ["ALGORITHMS", "record_dtype", "run", "run_system"]

ALGORITHMS = ("jacobi", "gauss-seidel")
_BOOLEAN = {"stopped", "abs_active"}
_INTEGER = {"segment"}


def record_dtype() -> np.dtype:
    """``time``, then the plant's, the road's, the reference's and the controller's outputs."""
    fields: list[tuple[str, Any]] = [("time", np.float64)]
    for prefix, names in (("plant", PLANT_OUTPUTS), ("road", ROAD_OUTPUTS), ("reference", REFERENCE_OUTPUTS),
                          ("controller", CONTROLLER_OUTPUTS)):
        fields += [(f"{prefix}.{n}", np.bool_ if n in _BOOLEAN else np.int64 if n in _INTEGER else np.float64)
                   for n in names]
    return np.dtype(fields)


def run_system(name: str, algorithm: str = "jacobi", overrides: Mapping[str, Mapping[str, Any]] | None = None,
               stop_time: float = 10.0, step: float = 1e-3) -> np.ndarray:
    """:func:`run` with the parameter values of the shipped mu-jump system ``name``
    (:func:`cosim.scenario.system`) updated by ``overrides`` (component -> values)."""
    from .. import scenario

    values = {c: dict(v) for c, v in scenario.system(name).values.items()}
    for comp, items in (overrides or {}).items():
        values.setdefault(comp, {}).update(items)
    return run(registry.road_system(name).controller, values, algorithm, step, stop_time)


def run(controller: str, values: Mapping[str, Mapping[str, Any]], algorithm: str = "jacobi",
        step: float = 1e-3, stop_time: float = 10.0) -> np.ndarray:
    """Simulate the mu-jump loop of ``controller`` with the parameter values ``values`` (component ->
    {name: value}: plant, road, reference, controller); see the module docstring."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm = {algorithm!r} is not allowed: must be one of "
                         + ", ".join(repr(a) for a in ALGORITHMS))
    if not (math.isfinite(step) and step > 0.0 and math.isfinite(stop_time) and stop_time >= 0.0):
        raise ValueError(f"step = {step!r}, stop_time = {stop_time!r}: must be finite, step > 0, stop_time >= 0")
    plant = RigSystem(values.get("plant"))
    road = Road(values.get("road"))
    ref = Reference(values.get("reference"))
    ctrl = registry.controller(controller).cls({**values.get("controller", {}), "Ts": step})
    jacobi = algorithm == "jacobi"
    last = int(math.floor(stop_time / step + 1e-9))
    names = [(plant, tuple(PLANT_OUTPUTS)), (road, tuple(ROAD_OUTPUTS)), (ref, tuple(REFERENCE_OUTPUTS)),
             (ctrl, tuple(CONTROLLER_OUTPUTS))]

    def clock(k: int) -> float:
        """The road FMU's time at t_k: where the previous step ended (fmus/RoadProfile.py)."""
        return (k - 1) * step + step if k else 0.0

    def evaluate(k: int, factor: float, slip_ref: float | None = None) -> None:
        """The feedthrough components with the plant's outputs of t_k: the reference on the road factor
        ``factor``, the controller on ``slip_ref`` (None: the reference's new output)."""
        road.evaluate(plant.distance, clock(k))
        ref.evaluate(plant.vehicle_speed, factor)
        ctrl.evaluate(plant.slip_measured, ref.slip_ref if slip_ref is None else slip_ref,
                      plant.omega1_measured, plant.omega2_measured, plant.vehicle_speed)

    road.evaluate(plant.distance, 0.0)
    evaluate(0, road.road_factor)
    held = [tuple(getattr(c, n) for n in ns) for c, ns in names[1:]]       # road, reference, controller as read
    rows = []
    k = 0
    while True:
        if k and not jacobi:
            road.evaluate(plant.distance, clock(k))
            evaluate(k, road.road_factor)
            held = [tuple(getattr(c, n) for n in ns) for c, ns in names[1:]]
        rows.append((k * step, *(getattr(plant, n) for n in names[0][1]), *held[0], *held[1], *held[2]))
        if plant.stopped or k >= last:
            break
        factor, torque = held[0][0], held[2][0]
        if jacobi:       # the inputs set at t_k are the values read at t_k: what is held for t_k+1
            evaluate(k, factor, held[1][0])
            held = [tuple(getattr(c, n) for n in ns) for c, ns in names[1:]]
        plant.step(torque, step, time=k * step, road_factor=factor)
        ctrl.commit()
        ref.commit()
        k += 1
        if jacobi and road.profile.position == "time":     # brought to the new time after the step
            held[0] = road.evaluate(plant.distance, clock(k))
    return np.array(rows, dtype=record_dtype())
