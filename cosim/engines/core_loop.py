"""A plain-Python closed loop: plant, reference and controller wired as the co-simulation master will.

Components: the plant :class:`plant.system.RigSystem` (outputs y_k at t_k, no direct feedthrough),
the reference :class:`controllers.reference.Reference` (direct feedthrough V -> lambda_R, no state)
and a controller (direct feedthrough, state; ``evaluate`` then ``commit``, see
:mod:`controllers.base`). Communication points t_k = k h, k = 0, 1, 2, ... (integer counter).
Connections: plant.vehicle_speed -> reference; plant.slip_measured, reference.slip_ref,
plant.omega1_measured, plant.omega2_measured, plant.vehicle_speed -> controller;
controller.brake_torque -> plant.

Initialization (both algorithms), in dependency order: y_0 = the plant's outputs at t = 0,
r_0 = R(V_0), u_0 = C(x_0; y_0, r_0). The plant has no direct feedthrough, so it leaves
initialization first, with its input at the start value 0: its t = 0 outputs that depend on the held
torque (``normal_force``, ``brake_torque_applied``) are those of TB = 0, as in the FMU master.

**Gauss-Seidel** (components in dependency order at every step k):

    r_k = R(V_k),  u_k = C.evaluate(y_k, r_k),  plant.step(u_k, h),  C.commit()   (x_{k+1} from y_k, r_k)

**Jacobi** (every component reads the outputs of the others at the same communication point, then
all inputs are set, then all step). An FMU holds its last computed output until its inputs are set
again, so at t_k the master reads the reference output computed from V_{k-1} and the controller
output computed at step k-1:

    r_k = R(V_{k-1}) (r_0 = R(V_0)),   u_k = C.evaluate(y_k, r_k),  then C.commit(),
    the plant applies u_{k-1} over [t_k, t_{k+1}] (u_0 over [t_0, t_1]).

That is one extra sample of delay in each connection into and out of a feedthrough component.

Recording: one row per communication point t_k, k = 0 .. K, holding every output as the master reads
it at t_k: the plant's y_k, the reference output r_k (as defined per algorithm) and the controller
outputs that the plant applies over [t_k, t_{k+1}] (Gauss-Seidel: u_k; Jacobi: u_{k-1}, u_0 at
k = 0). The loop ends after the row at which the plant reports ``stopped``, or at the last
communication point not after ``stop_time``.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from plant.system import OUTPUTS as PLANT_OUTPUTS
from plant.system import RigSystem

from controllers.base import OUTPUTS as CONTROLLER_OUTPUTS
from controllers.base import Controller
from controllers.reference import OUTPUTS as REFERENCE_OUTPUTS
from controllers.reference import Reference

from .. import registry

__all__ = ["CONTROLLERS", "ALGORITHMS", "make_controller", "run", "record_dtype"]

#: Controller name -> class (from the registry).
CONTROLLERS: dict[str, type[Controller]] = {name: c.cls for name, c in registry.CONTROLLERS.items()}
#: Master algorithms.
ALGORITHMS = ("jacobi", "gauss-seidel")

_BOOLEAN = {"stopped", "abs_active"}


def make_controller(name: str, params: Mapping[str, Any] | None = None) -> Controller:
    """The controller ``name`` ("pid", "gpid", "smc", "gsmc") with parameters ``params``."""
    return registry.controller(name).cls(params)


def record_dtype() -> np.dtype:
    """The structured dtype of :func:`run`'s result: ``time``, then plant, reference, controller outputs."""
    fields: list[tuple[str, type]] = [("time", np.float64)]
    for prefix, names in (("plant", PLANT_OUTPUTS), ("reference", REFERENCE_OUTPUTS),
                          ("controller", CONTROLLER_OUTPUTS)):
        fields += [(f"{prefix}.{n}", np.bool_ if n in _BOOLEAN else np.float64) for n in names]
    return np.dtype(fields)


def run(controller: str = "gsmc", reference: str = "constant", plant_params: Mapping[str, Any] | None = None,
        controller_params: Mapping[str, Any] | None = None, reference_params: Mapping[str, Any] | None = None,
        algorithm: str = "jacobi", step: float = 1e-3, stop_time: float = 10.0) -> np.ndarray:
    """Simulate the closed loop; see the module docstring for the exact algorithms.

    Parameters
    ----------
    controller : str
        "pid", "gpid", "smc" or "gsmc".
    reference : str
        Reference mode, "constant" or "velocity" (``reference_params`` may not contradict it).
    plant_params, controller_params, reference_params : mapping, optional
        Parameters of each component. The controller's ``Ts`` defaults to ``step`` and must equal it.
    algorithm : str
        "jacobi" or "gauss-seidel".
    step : float
        Communication step h [s].
    stop_time : float
        Last time [s]; the run ends earlier when the plant reports ``stopped``.

    Returns
    -------
    numpy.ndarray
        Structured array (:func:`record_dtype`), one row per communication point including t = 0.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm = {algorithm!r} is not allowed: must be one of "
                         + ", ".join(repr(a) for a in ALGORITHMS))
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"step = {step!r} is not allowed: must be a finite number > 0 s")
    if not (math.isfinite(stop_time) and stop_time >= 0.0):
        raise ValueError(f"stop_time = {stop_time!r} is not allowed: must be a finite number >= 0 s")
    ref_params = dict(reference_params or {})
    if ref_params.setdefault("mode", reference) != reference:
        raise ValueError(f"reference = {reference!r} contradicts reference_params mode = {ref_params['mode']!r}")
    ctrl_params = dict(controller_params or {})
    if not math.isclose(float(ctrl_params.setdefault("Ts", step)), step, rel_tol=1e-12):
        raise ValueError(f"Ts = {ctrl_params['Ts']!r} is not allowed: the controller must be sampled at "
                         f"the communication step {step!r} s")

    ref = Reference(ref_params)
    ctrl = make_controller(controller, ctrl_params)
    plant = RigSystem(plant_params)
    last = int(math.floor(stop_time / step + 1e-9))
    jacobi = algorithm == "jacobi"

    plant_names = tuple(PLANT_OUTPUTS)
    ctrl_names = tuple(CONTROLLER_OUTPUTS)

    def evaluate_controller(r: float) -> None:
        ctrl.evaluate(plant.slip_measured, r, plant.omega1_measured, plant.omega2_measured, plant.vehicle_speed)

    # initialization in dependency order (the plant first, with its input at the start value 0)
    r, mu_peak = ref.evaluate(plant.vehicle_speed)
    evaluate_controller(r)
    held = tuple(getattr(ctrl, n) for n in ctrl_names)      # controller outputs as read at t_k
    rows = []
    k = 0
    while True:
        if k:
            if jacobi:
                # r_k = R(V_{k-1}) is held from the previous step; u_k from y_k and r_k
                evaluate_controller(r)
            else:
                r, mu_peak = ref.evaluate(plant.vehicle_speed)
                evaluate_controller(r)
                held = tuple(getattr(ctrl, n) for n in ctrl_names)
        rows.append((k * step, *(getattr(plant, n) for n in plant_names), r, mu_peak, *held))
        if plant.stopped or k >= last:
            break
        applied = held[0]                       # Jacobi: u_{k-1} (u_0 at k = 0); Gauss-Seidel: u_k
        if jacobi:
            held = tuple(getattr(ctrl, n) for n in ctrl_names)
            r, mu_peak = ref.evaluate(plant.vehicle_speed)      # held until the next step's read
        plant.step(applied, step, time=k * step)
        ctrl.commit()
        ref.commit()
        k += 1
    return np.array(rows, dtype=record_dtype())
