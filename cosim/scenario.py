"""The paper's scenario (section V) and the mu-jump scenarios: the wiring of every system and its
parameter values.

Every system is flat, with the components ``plant`` (AbsRig), ``reference`` (SlipReference) and
``controller``; a mu-jump system (:data:`cosim.registry.ROAD_SYSTEMS`) adds ``road`` (RoadProfile),
driven by the plant's distance and giving the plant and the reference the road under the wheel. The
wiring feeds the controller the plant's *measured* signals. :func:`system` gives any shipped system.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controllers.parameters import REFERENCE_PARAMETERS
from plant.parameters import PAPER
from plant.road import Profile, Segment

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


#: The road's connections in a mu-jump system (added to :data:`CONNECTIONS`).
ROAD_CONNECTIONS: tuple[Connection, ...] = (
    Connection("plant", "distance", "road", "distance"),
    Connection("road", "road_factor", "plant", "road_factor"),
    Connection("road", "road_factor", "reference", "road_factor"),
)


@dataclass(frozen=True)
class System:
    """A shipped system: components (name -> FMU model identifier), connections, parameter values per
    component and a one-line description."""

    components: dict[str, str]
    connections: tuple[Connection, ...]
    values: dict[str, dict[str, Any]]
    description: str


def road_profile(road: "registry.RoadSystem") -> Profile:
    """The road of a mu-jump system: ``before`` from the start, ``after`` from ``jump`` metres (a step)."""
    return Profile([Segment(road.before), Segment(road.after, start=road.jump)])


def road_scenario(road: "registry.RoadSystem") -> dict[str, dict[str, Any]]:
    """Parameter values of a mu-jump system: the paper's scenario with the velocity reference on the
    LuGre road family (whose peaks the reference tabulates), the plant at ``road.speed`` on a dry base
    road (so the road factor is the surface's own), the profile, and the reference variant. The SMC
    controllers' nominal model is the LuGre tyre on the initial surface: what they were tuned for."""
    values = scenario(road.controller, road.reference)
    values["plant"].update(v0=road.speed / 3.6, friction_model="lugre", road="dry")
    values["reference"].update(road="dry", follow_road=road.follow_road)
    values["road"] = road_profile(road).parameters()
    if "friction_model" in registry.controller(road.controller).parameters:
        values["controller"].update(friction_model="lugre", road=road.before)
    return values


def system(name: str) -> System:
    """The shipped system ``name`` (:data:`cosim.registry.SHIPPED`; ValueError if unknown)."""
    if name in registry.ROAD_SYSTEMS:
        road = registry.ROAD_SYSTEMS[name]
        label = registry.controller(road.controller).label
        knows = "reads the road" if road.follow_road else "keeps the initial road"
        return System({**components(road.controller), "road": registry.ROAD_FMU}, CONNECTIONS + ROAD_CONNECTIONS,
                      road_scenario(road),
                      f"ABS slip control on a road that changes: {label} controller, {road.before} to "
                      f"{road.after} at {road.jump:g} m, from {road.speed} km/h, velocity reference that "
                      f"{knows}")
    controller, reference = registry.system(name)
    return System(components(controller), CONNECTIONS, scenario(controller, reference),
                  f"ABS slip control on the Inteco rig: {controller.upper()} controller, {reference} reference "
                  f"slip (Oniz, Kayacan, Kaynak 2009, section V)")


def road_values(text: str, components: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The parameter values that put a mu-jump system on the road ``text`` (``dry:0,ice:12``, see
    :func:`plant.road.parse`): the profile, and a controller with a nominal friction model (SMC, GSMC)
    tuned for its first surface, as in the shipped systems. ValueError for a bad profile or a system
    without a ``road`` component."""
    from plant.road import parse

    if "road" not in components:
        raise ValueError(f"--road {text}: the system has no road component (components: {', '.join(components)}); "
                         f"run a mu-jump system, e.g. {next(iter(registry.ROAD_SYSTEMS))}")
    profile = parse(text)
    out: dict[str, dict[str, Any]] = {"road": profile.parameters()}
    nominal = registry.parameter_tables().get(components.get("controller", ""), {})
    if "road" in nominal:
        out["controller"] = {"road": profile.segments[0].surface}
    return out
