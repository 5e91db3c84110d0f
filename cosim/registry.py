"""What the project is made of, in one place: the controllers, the reference modes and the systems.

Everything that lists controllers (the FMU build, the scenario, the SSP systems, the core loop, the
report, the cross-check) reads :data:`CONTROLLERS`. A new controller is a core class in
``controllers/``, a three-line adapter in ``fmus/`` and one entry here.

Two families of systems: the paper's (:data:`SYSTEMS`, controller x reference on one road) and the
mu-jump systems (:data:`ROAD_SYSTEMS`: the road changes under the wheel, with a ``road`` component).
:data:`SHIPPED` names them all; :func:`parameter_tables` maps every FMU to its parameter table (where
the readable names of its choices live).
"""
from __future__ import annotations

from dataclasses import dataclass

from controllers.parameters import CONTROLLER_PARAMETERS
from controllers.pid import PID, GrayPID
from controllers.smc import SMC, GraySMC

__all__ = ["Controller", "CONTROLLERS", "REFERENCES", "SYSTEMS", "DEFAULT_SYSTEM", "PLANT_FMU",
           "REFERENCE_FMU", "ROAD_FMU", "FMU_NAMES", "RoadSystem", "ROAD_SYSTEMS", "TRANSITIONS", "ROAD_SPEEDS",
           "ROAD_VARIANTS", "SHIPPED", "controller", "system", "road_system", "resolve", "parameter_tables"]


@dataclass(frozen=True)
class Controller:
    """One slip controller: its short name (CLI, system names), its label (tables, figures), the FMU
    model identifier (``fmus/<fmu>.py``), its core class and whether it has the gray predictor."""

    name: str
    label: str
    fmu: str
    cls: type
    gray: bool

    @property
    def parameters(self):
        """The controller's parameter table (:mod:`controllers.parameters`)."""
        return CONTROLLER_PARAMETERS[self.name]


#: Controller name -> entry, in the paper's order.
CONTROLLERS: dict[str, Controller] = {c.name: c for c in (
    Controller("pid", "PID", "PidController", PID, gray=False),
    Controller("gpid", "GPID", "GrayPidController", GrayPID, gray=True),
    Controller("smc", "SMC", "SmcController", SMC, gray=False),
    Controller("gsmc", "GSMC", "GraySmcController", GraySMC, gray=True),
)}

#: The two reference slips of the paper (the SlipReference FMU's ``mode`` parameter).
REFERENCES: tuple[str, ...] = ("constant", "velocity")

PLANT_FMU = "AbsRig"
REFERENCE_FMU = "SlipReference"
ROAD_FMU = "RoadProfile"
#: Every FMU of the project, plant first.
FMU_NAMES: tuple[str, ...] = (PLANT_FMU, REFERENCE_FMU, *(c.fmu for c in CONTROLLERS.values()), ROAD_FMU)

#: System name -> (controller, reference), e.g. "gsmc-constant": every controller with every reference.
SYSTEMS: dict[str, tuple[str, str]] = {f"{c}-{r}": (c, r) for c in CONTROLLERS for r in REFERENCES}
DEFAULT_SYSTEM = "gsmc-constant"


@dataclass(frozen=True)
class RoadSystem:
    """A mu-jump system: ``controller`` with the velocity reference brakes from ``speed`` km/h on the
    LuGre road ``before`` and crosses, at ``jump`` metres, onto ``after`` (a step). ``follow_road``:
    the reference reads the road (true) or keeps the road of the first sample (false)."""

    controller: str
    before: str
    after: str
    speed: int            # km/h
    jump: float           # m
    follow_road: bool
    reference: str = "velocity"

    @property
    def transition(self) -> str:
        return f"{self.before}-{self.after}"

    @property
    def variant(self) -> str:
        return ROAD_VARIANTS[self.follow_road]

    @property
    def name(self) -> str:
        return f"{self.controller}-{self.transition}-{self.speed}kmh-{self.variant}"


#: The transitions of the mu-jump systems: high to low adhesion (the wheel must not lock) and low to
#: high (the deceleration must come back). Dry asphalt (peak mu 1.25-1.42 on the rig's LuGre tyre) and
#: snow (0.23-0.28) stand for the high and low surfaces (a ratio of ~5).
TRANSITIONS: tuple[tuple[str, str], ...] = (("dry", "snow"), ("snow", "dry"))
#: Initial speeds [km/h] -> where the road changes [m], per transition: the car crosses the change at
#: about 80 % of its initial speed in every system (cosim.scenario; docs/MODEL.md, "Roads that change").
ROAD_SPEEDS: dict[int, dict[tuple[str, str], float]] = {
    70: {("dry", "snow"): 2.0, ("snow", "dry"): 10.0},
    40: {("dry", "snow"): 0.6, ("snow", "dry"): 3.0},
}
#: follow_road -> the variant's name: the reference reads the road, or keeps the initial one.
ROAD_VARIANTS: dict[bool, str] = {True: "known", False: "initial"}

#: System name -> mu-jump system: every controller, transition, speed and reference variant.
ROAD_SYSTEMS: dict[str, RoadSystem] = {s.name: s for s in (
    RoadSystem(c, before, after, speed, jumps[(before, after)], follow)
    for c in CONTROLLERS for (before, after) in TRANSITIONS for speed, jumps in ROAD_SPEEDS.items()
    for follow in ROAD_VARIANTS)}
#: Every shipped system (ssp/), the paper's first.
SHIPPED: tuple[str, ...] = (*SYSTEMS, *ROAD_SYSTEMS)


def controller(name: str) -> Controller:
    """The registry entry of controller ``name`` (ValueError naming the allowed names)."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"controller = {name!r} is not allowed: must be one of "
                         + ", ".join(repr(c) for c in CONTROLLERS)) from None


def system(name: str) -> tuple[str, str]:
    """(controller, reference) of the system ``name`` (ValueError naming the known systems)."""
    try:
        return SYSTEMS[name]
    except KeyError:
        raise ValueError(f"unknown system {name!r}; known: {', '.join(SYSTEMS)}, the mu-jump systems such as "
                         f"{next(iter(ROAD_SYSTEMS))} (docs/SYSTEMS.md) (or a path to an .ssp or .ssd)") from None


def road_system(name: str) -> RoadSystem:
    """The mu-jump system ``name`` (ValueError naming a few known ones)."""
    try:
        return ROAD_SYSTEMS[name]
    except KeyError:
        raise ValueError(f"unknown mu-jump system {name!r}; known e.g.: {', '.join(list(ROAD_SYSTEMS)[:4])}, ... "
                         f"(<controller>-<before>-<after>-<speed>kmh-<known|initial>)") from None


def resolve(name: str, controller: str | None = None, reference: str | None = None) -> str:
    """The shipped system that ``name`` with another ``controller`` (and, for the paper's systems,
    ``reference``) names; ValueError naming what is allowed."""
    if controller is not None and controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")
    if name in ROAD_SYSTEMS:
        if reference not in (None, "velocity"):
            raise ValueError(f"--reference {reference}: the mu-jump system {name} runs the velocity reference "
                             f"(its variants: -known, -initial)")
        found = ROAD_SYSTEMS[name]
        return RoadSystem(controller or found.controller, found.before, found.after, found.speed, found.jump,
                          found.follow_road).name
    c0, r0 = system(name)
    r = reference or r0
    if r not in REFERENCES:
        raise ValueError(f"unknown reference {r!r}; choose one of {', '.join(REFERENCES)}")
    return f"{controller or c0}-{r}"


def parameter_tables() -> dict[str, dict]:
    """FMU model identifier -> its parameter table ({name: plant.parameters.Parameter}): the allowed
    values of every parameter and the names of every choice (an FMI Integer in the FMU)."""
    from controllers.parameters import REFERENCE_PARAMETERS
    from plant.parameters import PARAMETERS_BY_NAME
    from plant.road import PARAMETERS_BY_NAME as ROAD_PARAMETERS

    tables = {PLANT_FMU: PARAMETERS_BY_NAME, REFERENCE_FMU: REFERENCE_PARAMETERS, ROAD_FMU: ROAD_PARAMETERS}
    tables.update({c.fmu: c.parameters for c in CONTROLLERS.values()})
    return tables
