"""What all four controllers share: parameters, inputs, the evaluate/commit cycle, clamping, the switch.

The interface is made for an FMU with direct feedthrough, sampled every Ts:

* ``evaluate(slip, slip_ref, omega1, omega2, vehicle_speed) -> brake_torque`` computes
  u_k = f(x_k, y_k) from the state x_k and the inputs y_k *without* changing the state; it may be
  called any number of times with different inputs (an FMU re-evaluates whenever an input is set).
  It also sets the diagnostics ``abs_active``, ``slip_predicted`` (the gray prediction; the slip
  input for the non-gray controllers) and ``sliding_variable`` (s of the sliding-mode controllers;
  0 for PID and GPID), and ``brake_torque``.
* ``commit()`` advances x_{k+1} = g(x_k, y_k) with the inputs of the last ``evaluate``. If no
  ``evaluate`` happened since the last commit, it first evaluates with the last inputs (the FMU's
  inputs are held); before any ``evaluate`` it raises ``RuntimeError``.

The output is clamped to [0, brake_torque_max]. Below ``v_min`` (latched, see
:mod:`controllers.switch`) the output is brake_torque_max and ``abs_active`` is False. A law that
has no defined value at the current inputs (the sliding-mode laws at omega2 <= 0) returns the same
safe output: full brake torque with ``abs_active`` False, as a car whose ABS is unavailable brakes.

Bad inputs: a NaN or infinite input raises ``ValueError`` naming it (the FMU turns this into an FMI
error); the torque is never NaN.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from plant.parameters import Parameter, resolve

from .switch import LowSpeedSwitch

__all__ = ["Controller", "INPUTS", "OUTPUTS"]

#: The controller inputs, in the order of ``evaluate``: name -> (unit, description).
INPUTS: dict[str, tuple[str, str]] = {
    "slip": ("1", "measured wheel slip"),
    "slip_ref": ("1", "reference slip"),
    "omega1": ("rad/s", "measured upper (car) wheel angular speed"),
    "omega2": ("rad/s", "measured lower (road) wheel angular speed"),
    "vehicle_speed": ("m/s", "car speed"),
}

#: The controller outputs: name -> (unit, description).
OUTPUTS: dict[str, tuple[str, str]] = {
    "brake_torque": ("N.m", "brake torque command, in [0, brake_torque_max]"),
    "abs_active": ("", "true while the slip control acts; false below v_min (latched) or at the safe output"),
    "slip_predicted": ("1", "gray prediction lambda^(k+H) of the slip (gray controllers), else the slip"),
    "sliding_variable": ("1", "sliding variable s (9) or (40) (sliding-mode controllers), else 0"),
}

_isfinite = math.isfinite


def _check_inputs(slip: float, slip_ref: float, omega1: float, omega2: float, vehicle_speed: float) -> None:
    """Raise ``ValueError`` naming the first non-finite input."""
    for name, value in zip(INPUTS, (slip, slip_ref, omega1, omega2, vehicle_speed)):
        if not _isfinite(value):
            raise ValueError(f"{name} = {value!r} is not allowed: the controller input must be a finite number")


class Controller:
    """Base class of the four controllers: parameter handling and the evaluate/commit cycle.

    Parameters
    ----------
    params : mapping, optional
        Parameter values by name, checked against the class's table :attr:`PARAMETERS`; missing ones
        take their default. A bad value raises ``ValueError`` naming the parameter and its range.

    Subclasses implement ``_law(slip, slip_ref, omega1, omega2, vehicle_speed, active)``, which
    returns the unclamped torque (or None for the safe output), sets the diagnostics and prepares the
    next state, and ``_advance()``, which makes the prepared state current.
    """

    #: Name of the controller ("pid", "gpid", "smc", "gsmc").
    name = "controller"
    #: Parameter table {name: Parameter}.
    PARAMETERS: Mapping[str, Parameter] = {}

    def __init__(self, params: Mapping[str, Any] | None = None):
        p = resolve(params, self.PARAMETERS)
        self.params = p
        self.Ts = p["Ts"]
        self.brake_torque_max = p["brake_torque_max"]
        self.switch = LowSpeedSwitch(p["v_min"])
        self.brake_torque = 0.0
        self.abs_active = True
        self.slip_predicted = 0.0
        self.sliding_variable = 0.0
        self._inputs: tuple[float, float, float, float, float] | None = None
        self._pending = False          # evaluated since the last commit

    # -- the cycle --------------------------------------------------------------------------------
    def evaluate(self, slip: float, slip_ref: float, omega1: float, omega2: float,
                 vehicle_speed: float) -> float:
        """Brake torque u_k = f(x_k, y_k) [N.m]; the state is not changed.

        Parameters
        ----------
        slip, slip_ref : float
            Measured and reference wheel slip [-].
        omega1, omega2 : float
            Measured wheel speeds [rad/s] (upper = car wheel, lower = road wheel).
        vehicle_speed : float
            Car speed V [m/s], for the low-speed switch and the LuGre nominal friction.
        """
        # one test for the common case; the slow path names the bad input
        if not _isfinite(slip + slip_ref + omega1 + omega2 + vehicle_speed):
            _check_inputs(slip, slip_ref, omega1, omega2, vehicle_speed)
        self._inputs = (slip, slip_ref, omega1, omega2, vehicle_speed)
        self._pending = True
        active = self.switch.active(vehicle_speed)
        torque = self._law(slip, slip_ref, omega1, omega2, vehicle_speed, active)
        if torque is None or not active:
            # ABS off (low speed) or the law undefined: the regular brake, full torque
            self.abs_active = False
            torque = self.brake_torque_max
        else:
            self.abs_active = True
            if torque > self.brake_torque_max:
                torque = self.brake_torque_max
            elif not torque >= 0.0:          # also catches a NaN, which the laws never produce
                torque = 0.0
        self.brake_torque = torque
        return torque

    def commit(self) -> None:
        """Advance the state to x_{k+1} = g(x_k, y_k) with the inputs of the last ``evaluate``."""
        if not self._pending:
            if self._inputs is None:
                raise RuntimeError(f"{self.name}: commit() before the first evaluate(): no inputs to advance with")
            self.evaluate(*self._inputs)
        assert self._inputs is not None   # set by the evaluate just above
        self.switch.commit(self._inputs[4])
        self._advance()
        self._pending = False

    # -- for subclasses ---------------------------------------------------------------------------
    def _law(self, slip: float, slip_ref: float, omega1: float, omega2: float, vehicle_speed: float,
             active: bool) -> float | None:
        raise NotImplementedError

    def _advance(self) -> None:
        raise NotImplementedError

    def outputs(self) -> dict[str, Any]:
        """The outputs of the last ``evaluate`` by name (see :data:`OUTPUTS`)."""
        return {name: getattr(self, name) for name in OUTPUTS}
