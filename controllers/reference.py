"""The reference slip lambda_R of the two cases of the paper's section V (docs/MODEL.md, "Reference slip").

* ``mode = "constant"``: lambda_R = ``constant_slip`` (default 0.2). The reported ``mu_peak`` is then
  the rig's Inteco curve (7) at that slip, mu(lambda_R) (0.3953 at 0.2): the friction the controller
  aims at, which is the peak value only if lambda_R is the curve's peak slip (0.1875).
* ``mode = "velocity"``: lambda_R = lambda*(V), the peak slip of the pseudo-static LuGre curves (8)
  of Fig. 3, tabulated at V = 6, 9, ..., 30 m/s (:data:`plant.friction.FIG3_SPEEDS`) with
  :func:`plant.friction.peak_table` for the selected road condition (LuGre parameters: the plant's
  defaults), linearly interpolated and clamped outside 6-30 m/s (:func:`plant.friction.interpolate`);
  ``mu_peak`` = mu*(V) of the same table.

On a road that changes (input ``road_factor``, the road profile's output: a factor on the road
condition ``road``), the velocity mode offers two references (docs/MODEL.md, "Roads that change"):
``follow_road = true`` uses the peaks of the road under the wheel at every sample (it reads the road);
``follow_road = false`` those of the road under the wheel at the first sample, kept for the whole stop
(it cannot see the change: what a real ABS faces, which must estimate the road). Until the first
sample is committed both read the input, so the t = 0 outputs are those of the road at t = 0.

The only state is that kept road: ``evaluate`` is a pure function of the car speed and the road
factor, ``commit`` keeps the road of the first sample.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from plant import parameters as plant_parameters
from plant.friction import (FIG3_SPEEDS, ROAD_CONDITIONS, IntecoPolynomial, Peak, interpolate, make_friction,
                            peak_table)
from plant.rig import MIN_ROAD_FACTOR

from .parameters import REFERENCE_PARAMETERS, resolve

__all__ = ["Reference", "OUTPUTS", "velocity_table"]

#: Reference outputs: name -> (unit, description).
OUTPUTS: dict[str, tuple[str, str]] = {
    "slip_ref": ("1", "reference slip lambda_R"),
    "mu_peak": ("1", "friction coefficient at the reference slip (mu*(V) in the velocity mode)"),
}


def velocity_table(road: str = "dry", factor: float = 1.0) -> list[Peak]:
    """The peaks (lambda*, mu*) of the LuGre curves at the Fig. 3 speeds for road condition ``road``,
    its factor multiplied by ``factor`` (computed once per road factor and kept: :data:`_TABLES`)."""
    theta = ROAD_CONDITIONS[road] * factor
    table = _TABLES.get(theta)
    if table is None:
        params = plant_parameters.resolve({"friction_model": "lugre", "road": road})
        table = peak_table(make_friction(params).scaled(factor), FIG3_SPEEDS)
        if len(_TABLES) >= _TABLES_KEPT:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[theta] = table
    return table


#: Largest road factor the reference takes. A road profile gives at most 1, but a host may probe a
#: feedthrough input a little beyond: OMSimulator's initialization solves its algebraic loop by finite
#: differences and sets road_factor = 1 + 1.5e-8 (measured); refused, that was an error line in its log.
MAX_ROAD_FACTOR = 2.0
#: Road factor -> its peak table (each costs ~30 ms; a ramp visits many factors, a step two).
_TABLES: dict[float, list[Peak]] = {}
_TABLES_KEPT = 512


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
        self.follow_road = p["follow_road"]
        self.kept_road: float | None = None       # the road factor of the first sample (follow_road false)
        self.road_factor = 1.0
        if self.mode == "velocity":
            self.table = velocity_table(p["road"])
            first = self.table[0]
            self.slip_ref, self.mu_peak = first.slip, first.mu
        else:
            self.table = []
            self.slip_ref = p["constant_slip"]
            self.mu_peak = IntecoPolynomial().mu(self.slip_ref)

    def evaluate(self, vehicle_speed: float, road_factor: float = 1.0) -> tuple[float, float]:
        """(slip_ref, mu_peak) at car speed ``vehicle_speed`` [m/s] on the road ``road_factor`` (a factor
        on the road parameter's); NaN/inf or a factor outside [1e-5, :data:`MAX_ROAD_FACTOR`] raise
        ``ValueError``."""
        if not math.isfinite(vehicle_speed):
            raise ValueError(f"vehicle_speed = {vehicle_speed!r} is not allowed: the reference input "
                             f"must be a finite number")
        if not (math.isfinite(road_factor) and MIN_ROAD_FACTOR <= road_factor <= MAX_ROAD_FACTOR):
            raise ValueError(f"road_factor = {road_factor!r} is not allowed: must be a finite number in "
                             f"[{MIN_ROAD_FACTOR:g}, {MAX_ROAD_FACTOR:g}]")
        self.road_factor = road_factor
        if self.table:
            seen = road_factor if self.follow_road or self.kept_road is None else self.kept_road
            table = self.table if seen == 1.0 else velocity_table(self.params["road"], seen)
            peak = interpolate(table, vehicle_speed)
            self.slip_ref, self.mu_peak = peak.slip, peak.mu
        return self.slip_ref, self.mu_peak

    def commit(self) -> None:
        """Keep the road of the first sample (used with ``follow_road`` false)."""
        if self.kept_road is None:
            self.kept_road = self.road_factor

    def outputs(self) -> dict[str, float]:
        """The outputs of the last ``evaluate`` by name."""
        return {"slip_ref": self.slip_ref, "mu_peak": self.mu_peak}
