"""The reference slip lambda_R of the two cases of the paper's section V (docs/MODEL.md, "Reference slip").

* ``mode = "constant"``: lambda_R = ``constant_slip`` (default 0.2). The reported ``mu_peak`` is then
  the rig's Inteco curve (7) at that slip, mu(lambda_R) (0.3953 at 0.2): the friction the controller
  aims at, which is the peak value only if lambda_R is the curve's peak slip (0.1875).
* ``mode = "velocity"``: lambda_R = lambda*(V), the peak slip of the pseudo-static LuGre curves (8)
  of Fig. 3, tabulated at V = 6, 9, ..., 30 m/s (:data:`plant.friction.FIG3_SPEEDS`) with
  :func:`plant.friction.peak_table` for the selected road condition (LuGre parameters: the plant's
  defaults), linearly interpolated and clamped outside 6-30 m/s (:func:`plant.friction.interpolate`);
  ``mu_peak`` = mu*(V) of the same table.

The reference has no state: ``evaluate`` is a pure function of the car speed, ``commit`` does nothing
(it exists so that every component has the same cycle).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from plant import parameters as plant_parameters
from plant.friction import FIG3_SPEEDS, IntecoPolynomial, Peak, interpolate, make_friction, peak_table

from .parameters import REFERENCE_PARAMETERS, resolve

__all__ = ["Reference", "OUTPUTS", "velocity_table"]

#: Reference outputs: name -> (unit, description).
OUTPUTS: dict[str, tuple[str, str]] = {
    "slip_ref": ("1", "reference slip lambda_R"),
    "mu_peak": ("1", "friction coefficient at the reference slip (mu*(V) in the velocity mode)"),
}


def velocity_table(road: str = "dry") -> list[Peak]:
    """The peaks (lambda*, mu*) of the LuGre curves at the Fig. 3 speeds for road condition ``road``."""
    params = plant_parameters.resolve({"friction_model": "lugre", "road": road})
    return peak_table(make_friction(params), FIG3_SPEEDS)


class Reference:
    """Reference slip generator; see the module docstring.

    Parameters
    ----------
    params : mapping, optional
        See :data:`controllers.parameters.REFERENCE_PARAMETERS`: mode, constant_slip, road.
    """

    PARAMETERS = REFERENCE_PARAMETERS

    def __init__(self, params: Mapping[str, Any] | None = None):
        p = resolve(params, REFERENCE_PARAMETERS)
        self.params = p
        self.mode = p["mode"]
        if self.mode == "velocity":
            self.table = velocity_table(p["road"])
            first = self.table[0]
            self.slip_ref, self.mu_peak = first.slip, first.mu
        else:
            self.table = []
            self.slip_ref = p["constant_slip"]
            self.mu_peak = IntecoPolynomial().mu(self.slip_ref)

    def evaluate(self, vehicle_speed: float) -> tuple[float, float]:
        """(slip_ref, mu_peak) at car speed ``vehicle_speed`` [m/s]; NaN/inf raise ``ValueError``."""
        if not math.isfinite(vehicle_speed):
            raise ValueError(f"vehicle_speed = {vehicle_speed!r} is not allowed: the reference input "
                             f"must be a finite number")
        if self.table:
            peak = interpolate(self.table, vehicle_speed)
            self.slip_ref, self.mu_peak = peak.slip, peak.mu
        return self.slip_ref, self.mu_peak

    def commit(self) -> None:
        """No state to advance."""

    def outputs(self) -> dict[str, float]:
        """The outputs of the last ``evaluate`` by name."""
        return {"slip_ref": self.slip_ref, "mu_peak": self.mu_peak}
