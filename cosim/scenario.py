"""The paper's scenario (section V): the wiring of every system and its parameter values.

Every system is flat, with the components ``plant`` (AbsRig), ``reference`` (SlipReference) and
``controller``. The wiring feeds the controller the plant's *measured* signals.
"""
from __future__ import annotations

from typing import Any

from controllers.parameters import REFERENCE_PARAMETERS
from plant.parameters import PAPER

from . import registry
from .master import Connection

CONNECTIONS: tuple[Connection, ...] = (
    Connection("plant", "slip_measured", "controller", "slip"),
    Connection("plant", "omega1_measured", "controller", "omega1"),
    Connection("plant", "omega2_measured", "controller", "omega2"),
    Connection("plant", "vehicle_speed", "controller", "vehicle_speed"),
    Connection("plant", "vehicle_speed", "reference", "vehicle_speed"),
    Connection("reference", "slip_ref", "controller", "slip_ref"),
    Connection("controller", "brake_torque", "plant", "brake_torque"),
)

STEP = 1e-3          # the paper's 1 ms sampling period
STOP_TIME = 10.0     # [s] an upper bound: the run ends when the car is at rest (plant.stopped)
STOP_WHEN = ("plant", "stopped")

#: Noise of the paper's simulations (section V): "noise power 1e-5", its sample time not given. Read
#: as the variance of the 1 ms samples (sigma = 3.2e-3 on the slip), i.e. a Simulink power of
#: 1e-5 x 1 ms = 1e-8. The other reading, Simulink power 1e-5 at Tn = 1 ms (variance 1e-2, sigma 0.1,
#: half the reference slip), makes every controller lose the reference, which the paper's Figs. 6-10
#: do not show; the report compares both (docs/MODEL.md, "Measurement noise and sensors").
PAPER_NOISE = {"noise_power": 1e-8, "noise_sample_time": 1e-3, "seed": 0}


def components(controller: str) -> dict[str, str]:
    """Component name -> FMU model identifier."""
    return {"plant": registry.PLANT_FMU, "reference": registry.REFERENCE_FMU,
            "controller": registry.controller(controller).fmu}


def paper_values(table) -> dict[str, Any]:
    """The values of a parameter table that the paper gives (section V): its gains and design values."""
    items = table.values() if isinstance(table, dict) else table
    return {p.name: p.value for p in items if p.source.startswith(PAPER)}


def scenario(controller: str, reference: str) -> dict[str, dict[str, Any]]:
    """The paper's scenario (section V) as parameter values per component.

    70 km/h on the rig's friction curve (7), 1 ms sampling, the paper's gains and design values (the
    defaults of :mod:`controllers.parameters` whose source is the paper), the reference slip 0.2 or
    lambda*(V), measurement noise of power 1e-5.
    """
    if reference not in registry.REFERENCES:
        raise ValueError(f"reference = {reference!r} is not allowed: must be one of "
                         + ", ".join(repr(r) for r in registry.REFERENCES))
    plant = {"v0": 70.0 / 3.6, "friction_model": "inteco", **PAPER_NOISE}
    ref = {"mode": reference, "constant_slip": REFERENCE_PARAMETERS["constant_slip"].value}
    ctrl = paper_values(registry.controller(controller).parameters)
    return {"plant": plant, "reference": ref, "controller": ctrl}
