"""The low-speed switch shared by all controllers (paper, section V).

"When the velocity of the vehicle decreases below a minimum value, the ABS controller is switched off,
and the regular brakes are applied": below ``v_min`` the controllers output the full brake torque.
The switch is latched: once the car speed has been below ``v_min`` at a committed step *after the ABS
has been on* (a committed step at a speed >= ``v_min``), the ABS stays off, so that a speed hovering
around ``v_min`` cannot make the torque chatter between the control law and full braking. A speed below
``v_min`` before the ABS was ever on does not latch: a master that starts the inputs at 0 and steps
without an initial exchange (cofmupy) would otherwise latch the ABS off at t = 0 for the whole stop
(a locked wheel). In a stop that starts above ``v_min`` (every scenario) both rules give the same
torque; a stop that starts below ``v_min`` brakes fully throughout under both.

Default ``v_min`` = 3 m/s (:data:`controllers.parameters.V_MIN`); the paper gives no number. Why:
the loop gain of the slip dynamics grows like 1 / V (d(dlambda/dt)/dTB = r1 (1 - A c) / (omega2 r2 J1),
A c from (5) and (19)) and the open-loop slip time constant J1 V / (r1^2 Fn dmu/dlambda) falls to
the 1 ms sample time near 1-2 m/s. Measured with :func:`cosim.engines.core_loop.run` with ``v_min = 0``
(ABS never off), 70 km/h, no noise, Jacobi and Gauss-Seidel, constant 0.2 and velocity-dependent
reference: the highest speed below 10 m/s at which |lambda - lambda_R| exceeds 0.03 is

    ============  ========  ============
    controller    Jacobi    Gauss-Seidel
    ============  ========  ============
    PID           2.31      1.16           (velocity reference: 2.36, 1.44)
    SMC, GSMC     0.60      0.61           (inside the plant's v_eps = 1 m/s fade-out) [*]
    GPID          6.81      6.34           (limit cycle at every speed, amplitude ~ 1 / V)
    ============  ========  ============

[*] constant reference; with the velocity reference the SMC lags the rising lambda*(V) by up to
0.036 between 5 and 10 m/s (a tracking lag of its slow reaching phase, not a low-speed loss).

3 m/s lies above the worst regular case (PID with the one-step delay of Jacobi, 2.3 m/s) with a
30 % margin. GPID is not a case a switch can fix: the 10-step gray extrapolation acts like an
unfiltered derivative of gain Kp (H + (n - 1)/2) Ts = 6 N.m.s, which makes the sampled loop
oscillate (torque switching between 0 and 9 N.m) at all speeds; with v_min = 3 m/s its slip stays
within +0.09 of the reference. ``tests/unit/test_core_loop.py::test_v_min_default_above_measured_loss``
repeats the measurement.
"""
from __future__ import annotations

__all__ = ["LowSpeedSwitch"]


class LowSpeedSwitch:
    """Latched "ABS off below v_min" decision.

    Parameters
    ----------
    v_min : float
        Minimum car speed for the ABS [m/s]; 0 keeps the ABS on down to standstill.

    ``active(V)`` tells whether the ABS acts at speed ``V`` without changing the latch; ``commit(V)``
    arms the switch if ``V >= v_min`` and latches an armed switch off if ``V < v_min``.
    """

    __slots__ = ("v_min", "latched_off", "armed")

    def __init__(self, v_min: float):
        self.v_min = float(v_min)
        self.latched_off = False
        self.armed = False          # the ABS has been on at a committed step

    def active(self, vehicle_speed: float) -> bool:
        """True if the ABS acts: not latched off and ``vehicle_speed >= v_min``."""
        return not self.latched_off and vehicle_speed >= self.v_min

    def commit(self, vehicle_speed: float) -> None:
        """Latch the switch off if ``vehicle_speed < v_min`` and the ABS has been on; else arm it when
        ``vehicle_speed >= v_min``."""
        if vehicle_speed < self.v_min:
            if self.armed:
                self.latched_off = True
        else:
            self.armed = True
