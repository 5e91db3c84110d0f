"""The FMI 2.0 face of the abs-cosim FMUs: pythonfmu 0.7.0's variable classes, enumerations, log and model
description over the version-neutral adapter ``abs_cosim_fmi`` (bundled into every FMI 2.0 FMU).

``cosim.build`` writes each FMU's script as ``<Model> = fmi.script_class(...)``: the class
``<Model>(Face, <the model of fmus/<Model>.py>, Fmi2Slave)``, made once. The pythonfmu defects handled
here (a class per instance, stray reference decrements of the script's globals, the model
description): docs/PYTHONFMU.md.
"""
from __future__ import annotations

import sys
from xml.etree.ElementTree import Element, SubElement

from abs_cosim_fmi import declared_unit, unit_definitions
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

__all__ = ["Face", "Fmi2Slave", "script_class"]

#: One reference to the script module's globals per instance (docs/PYTHONFMU.md#stray-decref).
_PINNED: list = []
#: (script module, model) -> the FMU class (:func:`script_class`).
_CLASSES: dict = {}


def script_class(module: str, model: type) -> type:
    """The FMU class of the script ``module`` over ``model``, made the first time only: pythonfmu 0.7.0
    runs the script again at every fmi2Instantiate and keeps every class defined there alive
    (docs/PYTHONFMU.md#class-per-instance), so the script binds this one instead of defining its own."""
    key = (module, model)
    if key not in _CLASSES:
        _CLASSES[key] = type(model.__name__, (Face, model, Fmi2Slave),
                             {"__module__": module, "__qualname__": model.__name__})
    return _CLASSES[key]


class UnitReal(Real):
    """A Real with its unit and an exact (``repr``) start value."""

    def __init__(self, name: str, unit: str = "", **kwargs):
        super().__init__(name, **kwargs)
        self._unit = declared_unit(name, unit)

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        if self._unit:
            real.set("unit", self._unit)
        if self.start is not None:
            real.set("start", repr(float(self.start)))
        return node


class Face:
    """What FMI 2.0 adds to a model: mixed in before it, with ``Fmi2Slave`` after it."""

    FMI_VERSION = 2
    TYPES = {bool: Boolean, int: Integer, float: UnitReal, str: String}
    KINDS = (Real, Integer, Boolean, String)
    CAUSALITY, VARIABILITY, INITIAL = Fmi2Causality, Fmi2Variability, Fmi2Initial

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # runs while the script module is imported, before pythonfmu's first stray decrement
        module = sys.modules.get(cls.__module__)
        if module is not None:
            _PINNED.append(vars(module))

    def __init__(self, **kwargs):
        module = sys.modules.get(type(self).__module__)
        if module is not None and kwargs.get("instance_name") != "dummyInstance":
            _PINNED.extend((vars(module), vars(module)))
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=self.STEP_SIZE)

    def log_error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def to_xml(self, model_options: dict | None = None) -> Element:
        root = super().to_xml({**(model_options or {}), **self.capabilities(2)})
        units = unit_definitions(self.VARIABLES)
        if units is not None:
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        index = {vr: i + 1 for i, vr in enumerate(self.vars)}     # FMI 2.0 refers to variables by index
        outputs = self.output_dependencies()
        if outputs:
            node = SubElement(structure, "Outputs")
            for vr, deps in outputs:
                SubElement(node, "Unknown", index=str(index[vr]), dependencies=" ".join(str(index[d]) for d in deps))
            node = SubElement(structure, "InitialUnknowns")
            for vr, _ in outputs:
                SubElement(node, "Unknown", index=str(index[vr]))
        return root

    def get_real(self, vrs):
        return self._fast_get(Real, vrs)

    def get_integer(self, vrs):
        return self._fast_get(Integer, vrs)

    def get_boolean(self, vrs):
        return self._fast_get(Boolean, vrs)

    def get_string(self, vrs):
        return self._fast_get(String, vrs)

    def set_real(self, vrs, values):
        self._fast_set(Real, vrs, values)

    def set_integer(self, vrs, values):
        self._fast_set(Integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._fast_set(Boolean, vrs, values)

    def set_string(self, vrs, values):
        self._fast_set(String, vrs, values)
