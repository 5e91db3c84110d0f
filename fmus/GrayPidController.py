"""GrayPidController: gray PID: the PID fed the GM(1,1)-predicted slip, as an FMI 2.0 and 3.0 co-simulation FMU.

A thin adapter over ``controllers.pid.GrayPID``; only classes are imported here
(docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ControllerModel

from controllers.pid import GrayPID


class GrayPidController(ControllerModel):
    DESCRIPTION = "gray PID: the PID fed the GM(1,1)-predicted slip (Oniz et al. 2009, (27)-(39))"
    CORE = GrayPID
