"""SlipReference: the reference slip (constant or velocity dependent) as an FMI 2.0 and 3.0 co-simulation FMU.

A thin adapter over ``controllers.reference.Reference``; only classes are imported
here (docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import ReferenceModel

from controllers.reference import Reference


class SlipReference(ReferenceModel):
    DESCRIPTION = ("reference slip: constant, or the peak slip of the LuGre curves at the car speed "
                   "(Oniz et al. 2009, section V)")
    CORE = Reference
