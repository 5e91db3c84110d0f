"""AbsRig: the Inteco two-wheel ABS rig as an FMI 2.0 co-simulation FMU (thin adapter over ``plant``).

Only classes are imported here (docs/PYTHONFMU.md#stray-decref).
"""
from abs_cosim_fmi import RigSlave

from plant.system import RigSystem


class AbsRig(RigSlave):
    DESCRIPTION = "Inteco two-wheel ABS laboratory rig (Oniz, Kayacan, Kaynak 2009, eqs. (2)-(8))"
    CORE = RigSystem
