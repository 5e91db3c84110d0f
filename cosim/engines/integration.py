"""A tight reference integration of the rig with scipy's ``solve_ivp``, for tests and benchmarks.

The brake torque is held (zero-order hold) over each communication step, exactly as the FMU sees it,
and the integration restarts at every communication point so that no step straddles a jump of the
input. scipy is imported here only: the rest of ``plant`` does not need it.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from plant.rig import Rig


def open_loop_profile(t: float, ramp_time: float = 1.0, ramp_torque: float = 2.5,
                      full_torque: float = 9.03) -> float:
    """Brake torque [N.m]: a ramp 0 -> ``ramp_torque`` over ``ramp_time`` (the wheel keeps rolling),
    then a step to ``full_torque``, which locks the wheel."""
    return ramp_torque * t / ramp_time if t < ramp_time else full_torque


def hold_step(rig: Rig, y: np.ndarray, torque: float, step: float, rtol: float = 1e-11,
              atol: float = 1e-12, method: str = "DOP853") -> np.ndarray:
    """Integrate the state ``y`` = (w1, w2, s, M1) over one step [0, ``step``] with the brake command
    ``torque`` held (clamped as the rig clamps it); returns the state at the end of the step."""
    from scipy.integrate import solve_ivp

    tb = rig.clamp(torque)

    def f(_t, x):
        d1, d2, dm = rig.derivatives(x[0], x[1], x[3], tb)
        return (d1, d2, rig.r2 * x[1], dm)

    sol = solve_ivp(f, (0.0, step), y, method=method, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1]


def integrate(rig: Rig, torques: Sequence[float], step: float, rtol: float = 1e-11,
              atol: float = 1e-12, method: str = "DOP853") -> np.ndarray:
    """States w1, w2, s (and M1) at every communication point of a tight integration.

    ``torques[k]`` is held over [k step, (k + 1) step]. Returns an array of shape (len(torques) + 1, 4)
    with columns w1, w2, s, M1, starting from ``rig``'s current state (which is not changed).
    """
    w1, w2, s, _, _, m1 = rig.state
    y = np.array([w1, w2, s, m1])
    out = np.empty((len(torques) + 1, 4))
    out[0] = y
    for k, torque in enumerate(torques):
        try:
            y = hold_step(rig, y, torque, step, rtol, atol, method)
        except RuntimeError as error:
            raise RuntimeError(f"reference integration failed at step {k}: {error}") from None
        out[k + 1] = y
    return out
