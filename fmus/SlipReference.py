"""SlipReference: the reference slip (constant or velocity dependent) as an FMI 2.0 co-simulation FMU.

A thin adapter over ``controllers.reference.Reference``; only classes are imported
here (docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ReferenceSlave

from controllers.reference import Reference


class SlipReference(ReferenceSlave):
    DESCRIPTION = ("reference slip: constant, or the peak slip of the LuGre curves at the car speed "
                   "(Oniz et al. 2009, section V)")
    CORE = Reference
