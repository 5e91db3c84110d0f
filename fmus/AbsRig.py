"""AbsRig: the Inteco two-wheel ABS rig as an FMI 2.0 and 3.0 co-simulation FMU (a thin adapter over ``plant``).

Only classes are imported here (docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import RigModel

from plant.system import RigSystem


class AbsRig(RigModel):
    DESCRIPTION = "Inteco two-wheel ABS laboratory rig (Oniz, Kayacan, Kaynak 2009, eqs. (2)-(8))"
    CORE = RigSystem
