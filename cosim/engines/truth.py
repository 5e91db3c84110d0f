"""A monolithic reference of the closed loop: the continuous-time truth of a sampled controller.

No co-simulation, no FMU: the plant core's right-hand side (:meth:`plant.rig.Rig.derivatives`, states
w1, w2, s and the lag state M1) is integrated tightly with scipy's ``solve_ivp`` (DOP853, rtol 1e-10,
atol 1e-12 by default), and the reference slip and the controller (the classes of ``controllers``)
are sampled every ``step`` seconds with zero-order hold:

    t_k = k h (integer counter),  y_k = outputs of the exact state x(t_k),
    r_k = R(V_k),  u_k = C.evaluate(y_k, r_k),  x on [t_k, t_k+1] from solve_ivp with u_k held,
    then C.commit() (the controller's state advances with y_k, r_k).

The controller sees the plant's outputs at t_k and its torque acts over [t_k, t_k+1): the convention
of a discrete controller in Simulink, and the Gauss-Seidel convention of :mod:`cosim.master`. The
integration restarts at every sample, so no integrator step straddles a jump of the torque. The
controller's ``Ts`` is set to ``step``.

``delay=True`` reproduces the Jacobi master's sampling instead (one step of delay in each connection
into and out of a feedthrough component, :mod:`cosim.engines.core_loop`): the plant applies u_{k-1} over
[t_k, t_k+1) and the controller sees r_k = R(V_{k-1}). That is not the truth; it exists to show that
Jacobi differs from the truth by that delay only.

Measurement: the controller gets the true wheel speeds and the true slip, plus the plant's seeded
band-limited noise (:class:`plant.sensors.BandLimitedNoise`, sampled at t_k) when ``noise_power`` > 0
in ``plant_params``; the encoder model is not supported (it is off by default). The convergence study
(:func:`compare`, ``benchmarks/step_convergence.py``) runs without noise.

Stop: the run ends at the first sample where V_k <= ``stop_speed`` (the plant's ``stopped``), or at
the last sample not after ``stop_time``. The recorded rows have the field names of the master's
results (``plant.slip``, ``controller.brake_torque``...), so :func:`cosim.metrics.compute` applies.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

#: Fields of a truth record (the names of the co-simulation results).
FIELDS: tuple[tuple[str, type], ...] = (
    ("time", np.float64),
    ("plant.omega1", np.float64),
    ("plant.omega2", np.float64),
    ("plant.vehicle_speed", np.float64),
    ("plant.slip", np.float64),
    ("plant.slip_measured", np.float64),
    ("plant.distance", np.float64),
    ("plant.brake_torque_applied", np.float64),
    ("plant.stopped", np.bool_),
    ("reference.slip_ref", np.float64),
    ("controller.brake_torque", np.float64),
    ("controller.abs_active", np.bool_),
)

RTOL = 1e-10
ATOL = 1e-12
METHOD = "DOP853"


def _components(controller, reference, step, plant_params, controller_params, reference_params,
                open_loop: bool):
    """The plant core, its measurement noise, the reference and the controller (None in open loop)."""
    from controllers.reference import Reference
    from plant.rig import Rig
    from plant.sensors import BandLimitedNoise

    from .core_loop import make_controller

    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"step = {step!r} is not allowed: must be a finite number > 0 s")
    rig = Rig(plant_params)
    p = rig.params
    if p["encoder"]:
        raise ValueError("the truth does not model the encoder: set encoder = false")
    noise = BandLimitedNoise(p["noise_power"], p["noise_sample_time"], p["seed"])
    ref = Reference({"mode": reference, **(reference_params or {})})
    ctrl = None if open_loop else make_controller(controller, {**(controller_params or {}), "Ts": step})
    return rig, noise, ref, ctrl


def integrate_closed_loop(controller: str = "gsmc", reference: str = "constant", step: float = 1e-3,
                          plant_params: Mapping[str, Any] | None = None, controller_params: Mapping[str, Any] | None = None,
                          reference_params: Mapping[str, Any] | None = None, stop_time: float = 10.0,
                          delay: bool = False, rtol: float = RTOL, atol: float = ATOL,
                          method: str = METHOD, torque: Any = None) -> np.ndarray:
    """The monolithic closed loop (module docstring); one row per sample t_k, including t = 0.

    Parameters
    ----------
    controller, reference : "pid" | "gpid" | "smc" | "gsmc", "constant" | "velocity"
    step : sample time h [s] of the controller and the reference (the controller's ``Ts`` is set to it)
    plant_params, controller_params, reference_params : parameters of each component
    delay : the Jacobi master's one-step delays instead of the zero-order-hold truth
    torque : open loop instead: a function ``torque(t_k) -> brake torque`` held over [t_k, t_k+1)
        (the controller and reference are then not used; ``controller.brake_torque`` records it)

    Returns a structured array with the fields :data:`FIELDS`.
    """
    from .integration import hold_step

    rig, noise, ref, ctrl = _components(controller, reference, step, plant_params, controller_params,
                                        reference_params, open_loop=torque is not None)
    p = rig.params
    r2, stop_speed, clamp = rig.r2, p["stop_speed"], rig.clamp
    lag = rig.lag

    w1, w2, s, _, _, m1 = rig.state
    y = np.array([w1, w2, s, m1])
    last = int(math.floor(stop_time / step + 1e-9))

    rows = []
    held_u = None          # Jacobi: the torque computed at the previous sample
    held_r = None          # Jacobi: the reference computed from the previous sample's speed
    held_active = True
    applied_before = m1 if lag else 0.0   # plant output: the torque over the step that ended at t_k
    #                                       (at t = 0 the input's start value, as in cosim.master)
    k = 0
    while True:
        t = k * step
        w1, w2, s, m1 = y
        v = r2 * w2
        lam = rig.slip_mu(w1, w2)[0]
        measured = lam + noise.at(t)
        stopped = v <= stop_speed
        if torque is not None:
            u, active, r_k = clamp(float(torque(t))), True, math.nan
        else:
            r_now = ref.evaluate(v)[0]
            r_k = held_r if (delay and held_r is not None) else r_now
            u = ctrl.evaluate(measured, r_k, w1, w2, v)
            active = ctrl.abs_active
        if delay and held_u is not None:
            applied, active = held_u, held_active      # what the master reads at t_k under Jacobi
        else:
            applied = u
        tb = clamp(applied)
        rows.append((t, w1, w2, v, lam, measured, s, applied_before, stopped, r_k, applied, active))
        if stopped or k >= last:
            break
        try:
            y = hold_step(rig, y, tb, step, rtol, atol, method)
        except RuntimeError as error:
            raise RuntimeError(f"truth integration failed at t = {t:.6g} s: {error}") from None
        applied_before = y[3] if lag else tb
        if ctrl is not None:
            held_u, held_r, held_active = u, r_now, ctrl.abs_active
            ctrl.commit()
            ref.commit()
        k += 1
    return np.array(rows, dtype=list(FIELDS))


# -- comparison with a co-simulation ----------------------------------------------------------------
@dataclass(frozen=True)
class Difference:
    """How a co-simulation differs from the truth, on the common samples of the braking."""

    slip_rms: float            # RMS of the true-slip difference over the samples both runs have [-]
    slip_max: float            # largest |slip difference| over the same samples [-]
    slip_rms_fast: float       # the RMS over the samples where the truth's car speed is >= fast_speed
    distance: float            # stopping distance, co-simulation minus truth [m]
    stop_time: float           # stopping time, co-simulation minus truth [s]
    truth_distance: float      # the truth's stopping distance [m]
    samples: int               # samples compared


from ..metrics import stop_row  # noqa: E402  (re-exported: the truth study's callers use it)


#: Speed above which :attr:`Difference.slip_rms_fast` is measured [m/s]: the first half of the
#: braking, away from the low-speed end (the ABS switch-off at 3 m/s and the wheel lock after it, and
#: the limit cycles the sampled PID loops develop as the speed falls; at Ts >= 2 ms the PID and GPID
#: loops can limit-cycle above 10 m/s too).
FAST_SPEED = 10.0


def compare(cosim: np.ndarray, truth: np.ndarray, fast_speed: float = FAST_SPEED) -> Difference:
    """Slip RMS and max difference over the samples t_0 .. min(stop) both runs have (and the RMS
    over those where the truth's speed is >= ``fast_speed``), and the stopping distance and time
    differences (each run's value at its first stopped sample)."""
    a, b = stop_row(cosim), stop_row(truth)
    n = min(a, b) + 1
    if not np.allclose(cosim["time"][:n], truth["time"][:n], rtol=0, atol=1e-9):
        raise ValueError("the two runs are not on the same time grid")
    d = cosim["plant.slip"][:n] - truth["plant.slip"][:n]
    fast = truth["plant.vehicle_speed"][:n] >= fast_speed
    return Difference(float(np.sqrt(np.mean(d ** 2))), float(np.max(np.abs(d))),
                      float(np.sqrt(np.mean(d[fast] ** 2))) if fast.any() else math.nan,
                      float(cosim["plant.distance"][a] - truth["plant.distance"][b]),
                      float(cosim["time"][a] - truth["time"][b]), float(truth["plant.distance"][b]), n)
