"""The rig as a sampled system: dynamics, sensors, time and the outputs the FMU exposes.

Sampling convention: the brake torque and the road factor set before a step are held over that step
(zero-order hold).
The outputs at t_k are evaluated from the state at t_k and the torque held over the step that ended
at t_k (at t = 0: the current input), so no output feeds through from the input directly and no
algebraic loop can form with a controller.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from .rig import Rig
from .sensors import BandLimitedNoise, Encoder

#: Output name -> (unit, description). The FMU and the SSP connectors are declared from this table.
OUTPUTS: dict[str, tuple[str, str]] = {
    "omega1": ("rad/s", "upper (car) wheel angular speed"),
    "omega2": ("rad/s", "lower (road) wheel angular speed"),
    "vehicle_speed": ("m/s", "car speed V = r2 omega2"),
    "wheel_speed": ("m/s", "wheel circumferential speed r1 omega1"),
    "slip": ("1", "wheel slip (6), regularised at standstill"),
    "slip_measured": ("1", "measured slip: from the encoder speeds when the encoder is on, plus noise"),
    "omega1_measured": ("rad/s", "measured upper wheel speed (encoder quotient, or the true speed)"),
    "omega2_measured": ("rad/s", "measured lower wheel speed (encoder quotient, or the true speed)"),
    "friction_coefficient": ("1", "friction coefficient mu between the wheels"),
    "normal_force": ("N", "normal force Fn (5)"),
    "friction_force": ("N", "friction force Ft = mu Fn (4)"),
    "brake_torque_applied": ("N.m", "brake torque acting on the wheel (clamped input, or the lag state)"),
    "distance": ("m", "distance travelled by the car since t = 0"),
    "stopped": ("", "true once the car speed has fallen below stop_speed (latched)"),
}


class RigSystem:
    """The rig with its sensors, advanced one communication step at a time.

    Parameters
    ----------
    params : mapping
        Rig parameters by name; see :data:`plant.parameters.RIG_PARAMETERS`.
    brake_torque : float
        The brake command at t = 0 [N.m], used for the t = 0 outputs.
    """

    def __init__(self, params: Mapping[str, Any] | None = None, brake_torque: float = 0.0):
        self.rig = Rig(params)
        p = self.rig.params
        self.noise = BandLimitedNoise(p["noise_power"], p["noise_sample_time"], p["seed"])
        w1, w2 = self.rig.state[0], self.rig.state[1]
        self.encoder = Encoder(p["encoder_resolution"], p["encoder_sample_time"], w1, w2) if p["encoder"] else None
        self.stop_speed = p["stop_speed"]
        self.time = 0.0
        self.stopped = False
        self._evaluate(self.rig.clamp(brake_torque))

    def step(self, brake_torque: float, step: float, time: float | None = None, road_factor: float = 1.0) -> None:
        """Advance from ``time`` (default: the current time) by ``step`` [s] with ``brake_torque`` and
        ``road_factor`` (the road under the wheel, a factor on the parameters' road) held."""
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"step = {step!r} is not allowed: must be a finite number > 0 s")
        self.rig.clamp(brake_torque)            # a bad torque is refused before the road changes
        self.rig.set_road(road_factor)
        self.rig.advance(brake_torque, step)
        self.time = (self.time if time is None else time) + step
        self._evaluate(self.rig.applied_torque)

    def _evaluate(self, tb: float) -> None:
        rig = self.rig
        w1, w2, s, th1, th2, _ = rig.state
        lam, mu, fn, ft = rig.forces(w1, w2, tb)
        self.omega1, self.omega2 = w1, w2
        self.vehicle_speed = rig.r2 * w2
        self.wheel_speed = rig.r1 * w1
        self.slip, self.friction_coefficient = lam, mu
        self.normal_force, self.friction_force = fn, ft
        self.brake_torque_applied = tb
        self.distance = s
        if self.encoder is not None:
            m1, m2 = self.encoder.measure(self.time, th1, th2)
            measured, _ = rig.slip_mu(m1, m2)
        else:
            m1, m2, measured = w1, w2, lam
        self.omega1_measured, self.omega2_measured = m1, m2
        self.slip_measured = measured + self.noise.at(self.time)
        if self.vehicle_speed <= self.stop_speed:
            self.stopped = True

    def outputs(self) -> dict[str, float]:
        """Every output of :data:`OUTPUTS` by name."""
        return {name: getattr(self, name) for name in OUTPUTS}
