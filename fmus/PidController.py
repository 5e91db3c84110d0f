"""PidController: PID wheel-slip controller on e = slip_ref - slip, as an FMI 2.0 and 3.0 co-simulation FMU.

A thin adapter over ``controllers.pid.PID``; only classes are imported here
(docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ControllerModel

from controllers.pid import PID


class PidController(ControllerModel):
    DESCRIPTION = "PID wheel-slip controller on e = slip_ref - slip (Oniz et al. 2009, section V)"
    CORE = PID
