"""The FMI 3.0 face of the abs-cosim FMUs: pythonfmu3 0.3.4's variable classes, enumerations, log and model
description over the version-neutral adapter ``abs_cosim_fmi`` (bundled into every FMI 3.0 FMU).

``cosim.build`` writes each FMU's script as ``class <Model>(fmi.Face, <the model of fmus/<Model>.py>,
fmi.Fmi3Slave)`` (pythonfmu3 finds the class by the name ``Fmi3Slave`` in that line). What this face adds
for pythonfmu3's defects - the independent ``time``, the whole ``CoSimulation`` element, the adapter's
full FMU state instead of pythonfmu3's registered variables: docs/PYTHONFMU.md.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from abs_cosim_fmi import Var, declared_unit, unit_definitions
from pythonfmu3 import (Boolean, Fmi3Causality, Fmi3Initial, Fmi3Slave, Fmi3Status, Fmi3StepResult, Fmi3Variability,
                        Float64, Int32, String)
from pythonfmu3.default_experiment import DefaultExperiment

__all__ = ["Face", "Fmi3Slave"]

#: The independent variable (fmpy's validation wants exactly one; pythonfmu3 declares none).
TIME = Var("time", "independent", 0.0, "s", "communication point: the start of the next step (0 before the first one)")


class UnitFloat64(Float64):
    """A Float64 with its unit and an exact (``repr``) start value."""

    def __init__(self, name: str, unit: str = "", **kwargs):
        super().__init__(name, unit=declared_unit(name, unit) or None, **kwargs)

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.start is not None:
            node.set("start", repr(float(self.start)))
        return node


class Face:
    """What FMI 3.0 adds to a model: mixed in before it, with ``Fmi3Slave`` after it."""

    FMI_VERSION = 3
    TYPES = {bool: Boolean, int: Int32, float: UnitFloat64, str: String}
    KINDS = (Float64, Int32, Boolean, String)
    CAUSALITY, VARIABILITY, INITIAL = Fmi3Causality, Fmi3Variability, Fmi3Initial
    # pythonfmu3 reads ``status`` and ``terminateSimulation`` of a step's result: a bool has neither, and
    # each failed lookup raises and clears an AttributeError in its C++, every step
    STEPPED, REFUSED = Fmi3StepResult(Fmi3Status.ok), Fmi3StepResult(Fmi3Status.discard)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=self.STEP_SIZE)

    def declare_variables(self) -> None:
        super().declare_variables()
        self.register_variable(UnitFloat64(TIME.name, unit=TIME.unit, causality=Fmi3Causality.independent,
                                           variability=Fmi3Variability.continuous, description=TIME.description,
                                           getter=lambda: self.time))

    @property
    def time(self) -> float:
        """The independent variable: where the next communication step starts."""
        return self._next_point if self._next_point is not None else 0.0

    def log_error(self, message: str) -> None:
        self.log(message, Fmi3Status.error)


    def to_xml(self, model_options: dict | None = None) -> Element:
        root = super().to_xml(model_options or {})
        cosim = root.find("CoSimulation")
        # written here, not by pythonfmu3, which takes one flag from a stale loop variable and drops the
        # attributes it does not know (docs/PYTHONFMU.md#fmi3-flags)
        for key, value in self.capabilities(3).items():
            cosim.set(key, str(value).lower() if isinstance(value, bool) else repr(value))
        units = unit_definitions((*self.VARIABLES, TIME))
        if units is not None:
            root.insert(list(root).index(cosim) + 1, units)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = self.output_dependencies()
        for vr, deps in outputs:
            SubElement(structure, "Output", valueReference=str(vr), dependencies=" ".join(map(str, deps)))
        for vr, _ in outputs:
            SubElement(structure, "InitialUnknown", valueReference=str(vr))
        return root

    def get_float64(self, vrs):
        return self._fast_get(Float64, vrs)

    def get_int32(self, vrs):
        return self._fast_get(Int32, vrs)

    def get_boolean(self, vrs):
        return self._fast_get(Boolean, vrs)

    def get_string(self, vrs):
        return self._fast_get(String, vrs)

    def set_float64(self, vrs, values):
        self._fast_set(Float64, vrs, values)

    def set_int32(self, vrs, values):
        self._fast_set(Int32, vrs, values)

    def set_boolean(self, vrs, values):
        self._fast_set(Boolean, vrs, values)

    def set_string(self, vrs, values):
        self._fast_set(String, vrs, values)
