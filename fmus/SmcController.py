"""SmcController: sliding-mode wheel-slip controller, as an FMI 2.0 and 3.0 co-simulation FMU.

A thin adapter over ``controllers.smc.SMC``; only classes are imported here
(docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ControllerModel

from controllers.smc import SMC


class SmcController(ControllerModel):
    DESCRIPTION = "sliding-mode wheel-slip controller (Oniz et al. 2009, (9)-(26))"
    CORE = SMC
