"""What the project is made of, in one place: the controllers, the reference modes and the systems.

Everything that lists controllers (the FMU build, the scenario, the SSP systems, the core loop, the
report, the cross-check) reads :data:`CONTROLLERS`. A new controller is a core class in
``controllers/``, a three-line adapter in ``fmus/`` and one entry here.
"""
from __future__ import annotations

from dataclasses import dataclass

from controllers.parameters import CONTROLLER_PARAMETERS
from controllers.pid import PID, GrayPID
from controllers.smc import SMC, GraySMC

__all__ = ["Controller", "CONTROLLERS", "REFERENCES", "SYSTEMS", "DEFAULT_SYSTEM", "PLANT_FMU",
           "REFERENCE_FMU", "FMU_NAMES", "controller", "system"]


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
#: Every FMU of the project, plant first.
FMU_NAMES: tuple[str, ...] = (PLANT_FMU, REFERENCE_FMU, *(c.fmu for c in CONTROLLERS.values()))

#: System name -> (controller, reference), e.g. "gsmc-constant": every controller with every reference.
SYSTEMS: dict[str, tuple[str, str]] = {f"{c}-{r}": (c, r) for c in CONTROLLERS for r in REFERENCES}
DEFAULT_SYSTEM = "gsmc-constant"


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
        raise ValueError(f"unknown system {name!r}; known: {', '.join(SYSTEMS)} "
                         f"(or a path to an .ssp or .ssd)") from None
