"""GraySmcController: gray sliding-mode controller with the gray sliding point, as an FMI 2.0 and 3.0 co-simulation FMU.

A thin adapter over ``controllers.smc.GraySMC``; only classes are imported here
(docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ControllerModel

from controllers.smc import GraySMC


class GraySmcController(ControllerModel):
    DESCRIPTION = "gray sliding-mode controller with the gray sliding point (40) (Oniz et al. 2009)"
    CORE = GraySMC
