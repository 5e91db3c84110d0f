"""Shared FMI machinery of the abs-cosim FMUs (bundled into every FMU; keep it identical across them).

An FMU adapter subclasses :class:`CoreSlave`, lists its variables as :class:`Var` descriptions and
says how to build its core object from the parameters. This module then

* declares every variable with its unit (``UnitDefinitions`` are added to the model description),
* writes ``ModelStructure`` with the real output dependencies and ``InitialUnknowns`` (so that
  ``fmpy validate`` accepts the outputs as ``initial="calculated"``),
* builds the core when the FMU leaves initialization mode, so that parameters set after instantiation
  take effect and the outputs are right at t = 0,
* gives a deterministic GUID (from the model name, the project version and the variable table), and
* for models with direct feedthrough (``FEEDTHROUGH = True``), recomputes the outputs from the current
  inputs when they are read after an input was set, and otherwise returns the value held since the
  last step (the sampling convention of ``cosim``).

pythonfmu 0.7.0 pitfall: ``fmi2Instantiate`` and ``fmi2FreeInstance`` each drop one reference to the
``__dict__`` of the FMU's script module that they do not own (measured with ``sys.getrefcount``;
hidden when the script's own methods run during construction). A script without methods then loses
its globals after one or two instances and the interpreter's heap is corrupted (a segfault at the
next instantiation). :class:`CoreSlave` compensates by keeping a reference from the moment the
script defines its class and two more per instance (:data:`_PINNED`; 16 bytes each), and
``tests/fmu/test_fmu_lifecycle.py`` checks in a fresh process that repeated instantiation leaves every
object of the script module with at least the references it had.

A second pythonfmu 0.7.0 pitfall: an exception that leaves a method makes the call return fmi2Fatal,
and pythonfmu releases its Python objects then; freeing that instance later releases them again and
corrupts the heap after a few such instances. FMI 2.0 allows no further call after fmi2Fatal anyway:
``cosim.slave.FmuSlave`` leaves such an instance allocated (measured: 30 refused initializations in
one process, then a full garbage collection, without a crash).

Call sequences of other hosts (every one legal in FMI 2.0; docs/HOSTS.md):

* **Parameters set in Initialization Mode** (ecos sets them after fmi2EnterInitializationMode and reads
  outputs before leaving) mark the core stale; the next read there rebuilds it from the parameters, so
  outputs read in Initialization Mode always reflect every parameter set so far. A parameter that
  cannot build a core leaves the previous outputs and is reported when the mode is left.
* **A zero-length step** (legal in FMI 2.0; a master may close on one at its stop time) is a no-op:
  fmi2OK, state and outputs unchanged. NaN, infinite and negative steps stay refused (fmi2Discard, logged).
* **A short last step** (OMSimulator's last step can be a few 1e-13 s; fmusim shortens the last step to
  end at its stop time) is integrated by the plant like any step. A sampled controller (a
  ``SAMPLE_TIME``) cannot take part of a sample: over a step shorter than the sample time it holds its
  output and state (zero-order hold), and it refuses any further non-zero step, because its sample grid
  is lost. Neither OMSimulator nor fmusim gives a stop time in fmi2SetupExperiment, so "last" cannot be
  known in advance: a master stepping at Ts / 2 gets one held step and then the refusal, which names
  the sample time. A step longer than the sample time is refused at once.
* **Input start values** are the plant's initial operating point (:func:`input_starts`): a host that
  steps without an initial exchange (cofmupy) gives the controllers the car's 70 km/h, not 0 m/s.
* **Start values** are written with ``repr`` (shortest exact form), not pythonfmu's 16 digits, so a host
  that sets every start value from the model description sets the exact default.

Errors: a bad parameter raises in ``exit_initialization_mode`` (pythonfmu reports fmi2Fatal with the
message, which names the variable and its allowed range, in the FMU log). A bad input or a failed step
is logged at error level and refused with fmi2Discard; the state is left as it was before the step.
So is a step that is NaN, infinite or negative, or one that does not start where the previous one
ended (:meth:`CoreSlave.check_step`). fmi2GetFMUstate/fmi2SetFMUstate deep-copy the instance's state
(:meth:`CoreSlave._get_fmu_state`); :meth:`CoreSlave.capabilities` gives the matching capability
flags (pythonfmu's build takes them from its command line: ``--handle-state``, ``--no-variable-step``).
"""
from __future__ import annotations

import math
import operator
import sys
import uuid
from dataclasses import dataclass
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

from plant.units import UNITS
from plant.version import __version__

#: One reference to the script module's globals per instance (see the pythonfmu note above).
_PINNED: list = []
#: (class, FMI type, value references...) -> a function returning those variables of an instance as a
#: list (pythonfmu reads the result with PyList_GetItem): one ``operator.attrgetter`` on the core when
#: every variable is an output. Built at the first read of a batch; the value references of a class
#: are the same in every instance (registered in the order of ``VARIABLES``).
_BATCHES: dict = {}

_NS = uuid.UUID("5d0c5f6e-8a8e-4c59-9d5e-2f1f6a0b4a11")


@dataclass(frozen=True)
class Var:
    """One FMU variable: ``causality`` is "parameter", "input" or "output"; the type follows ``start``."""

    name: str
    causality: str
    start: Any
    unit: str = ""
    description: str = ""
    tunable: bool = False


class _UnitReal(Real):
    def __init__(self, name: str, unit: str = "", **kwargs):
        super().__init__(name, **kwargs)
        if unit not in UNITS and unit not in ("", "1"):
            raise ValueError(f"unit {unit!r} of {name} has no definition in plant.units.UNITS")
        self._unit = unit if unit in UNITS else ""

    def to_xml(self) -> Element:
        node = super().to_xml()
        real = node.find("Real")
        if self._unit:
            real.set("unit", self._unit)
        if self.start is not None:
            real.set("start", repr(float(self.start)))
        return node


_TYPES = {bool: Boolean, int: Integer, float: _UnitReal, str: String}


def plant_parameter_vars(table, skip: tuple[str, ...] = ()) -> tuple[Var, ...]:
    """FMU parameters from a table of ``plant.parameters.Parameter``."""
    out = []
    for p in table:
        if p.name in skip:
            continue
        # a choice is an FMI Integer, its code (plant.parameters.Parameter): no engine needs a String
        start = float(p.value) if p.kind == "real" else p.code(p.value) if p.kind == "choice" else p.value
        text = p.description + (f" [{p.unit}]" if p.unit and p.unit != "1" else "")
        allowed = p.allowed()
        out.append(Var(p.name, "parameter", start, p.unit, f"{text}; {allowed}; source: {p.source}"))
    return tuple(out)


def table_vars(table, skip: tuple[str, ...] = ()) -> tuple[Var, ...]:
    """FMU parameters from a {name: Parameter} table."""
    return plant_parameter_vars(table.values(), skip)


def input_starts() -> dict[str, float]:
    """Start values of the inputs: the plant's default initial operating point, from its defaults.

    The car at v0 with the wheels rolling (omega1 = v0 / r1, omega2 = v0 / r2, slip 0), the default
    reference slip; the plant's brake torque 0. So a controller stepped before any input was set (a
    master without an initial exchange) sees the state the plant starts in, not a car at 0 m/s.
    """
    from controllers.parameters import REFERENCE_PARAMETERS
    from plant.parameters import RIG_PARAMETERS

    rig = {p.name: p.value for p in RIG_PARAMETERS}
    v0 = float(rig["v0"])
    return {"slip": 0.0, "slip_ref": float(REFERENCE_PARAMETERS["constant_slip"].value),
            "omega1": v0 / float(rig["r1"]), "omega2": v0 / float(rig["r2"]), "vehicle_speed": v0,
            "brake_torque": 0.0}


def port_vars(ports: dict, causality: str, booleans: tuple[str, ...] = ()) -> tuple[Var, ...]:
    """FMU inputs or outputs from a {name: (unit, description)} table; inputs start at
    :func:`input_starts`."""
    starts = input_starts() if causality == "input" else {}
    return tuple(Var(name, causality, False if name in booleans else float(starts.get(name, 0.0)), unit, text)
                 for name, (unit, text) in ports.items())


class CoreSlave(Fmi2Slave):
    """Base of every abs-cosim FMU: variables from a table, a core built from the parameters.

    Subclasses set ``VARIABLES`` and ``DESCRIPTION`` and implement :meth:`make_core`, :meth:`compute`
    (outputs from the core and the inputs, without changing the core's state) and :meth:`advance`
    (one communication step).
    """

    VARIABLES: tuple[Var, ...] = ()
    DESCRIPTION = ""
    FEEDTHROUGH = False
    STEP_SIZE = 1e-3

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
        name = type(self).__name__
        self.description = f"{self.DESCRIPTION} (abs-cosim {__version__})"
        self.version = __version__
        self.author = "abs-cosim"
        self.license = "MIT"
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=self.STEP_SIZE)
        table = ";".join(f"{v.name}:{v.causality}:{type(v.start).__name__}:{v.unit}" for v in self.VARIABLES)
        self.guid = uuid.uuid5(_NS, f"{name}/{__version__}/{table}")
        self._dirty = False
        self._initializing = False     # in Initialization Mode
        self._stale = False            # a parameter was set there since the core was built
        self._next_point: float | None = None   # where the next communication step must start
        self._last_step = 0.0
        for var in self.VARIABLES:
            self._declare(var)
        self._tables()
        self.core = self.make_core(self.parameters())
        self.compute()

    # -- declaration ------------------------------------------------------------------------------
    def _declare(self, var: Var) -> None:
        cls = _TYPES[type(var.start)]
        extra = {"unit": var.unit} if cls is _UnitReal else {}
        name = var.name
        if var.causality == "output":
            self.register_variable(cls(name, causality=Fmi2Causality.output, variability=(
                Fmi2Variability.continuous if cls is _UnitReal else Fmi2Variability.discrete),
                initial=Fmi2Initial.calculated, description=var.description,
                getter=lambda: self._output(name), **extra))
            return
        setattr(self, name, var.start)
        if var.causality == "input":
            def setter(value, name=name):
                setattr(self, name, value)
                self._dirty = True
            self.register_variable(cls(name, start=var.start, causality=Fmi2Causality.input,
                                       variability=(Fmi2Variability.continuous if cls is _UnitReal
                                                    else Fmi2Variability.discrete),
                                       description=var.description, setter=setter, **extra))
        else:
            def setter(value, name=name):
                setattr(self, name, value)
                if self._initializing:
                    self._stale = True
            self.register_variable(cls(name, start=var.start, causality=Fmi2Causality.parameter,
                                       variability=(Fmi2Variability.tunable if var.tunable
                                                    else Fmi2Variability.fixed),
                                       initial=Fmi2Initial.exact, description=var.description,
                                       setter=setter, **extra))

    def to_xml(self, model_options: dict | None = None) -> Element:
        root = super().to_xml({**(model_options or {}), **self.capabilities()})
        used = sorted({v.unit for v in self.VARIABLES if v.unit in UNITS and isinstance(v.start, float)})
        if used:
            units = Element("UnitDefinitions")
            for unit in used:
                base = dict(UNITS[unit])
                node = SubElement(units, "Unit", name=unit)
                attrib = {k: (repr(float(x)) if k == "factor" else str(int(x))) for k, x in base.items()}
                SubElement(node, "BaseUnit", attrib)
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        inputs = " ".join(str(index[v.name]) for v in self.VARIABLES if v.causality == "input")
        outputs = [v for v in self.VARIABLES if v.causality == "output"]
        if outputs:
            deps = inputs if self.FEEDTHROUGH else ""
            node = SubElement(structure, "Outputs")
            for v in outputs:
                SubElement(node, "Unknown", index=str(index[v.name]), dependencies=deps)
            node = SubElement(structure, "InitialUnknowns")
            for v in outputs:
                SubElement(node, "Unknown", index=str(index[v.name]))
        return root

    # -- fast access: pythonfmu checks each variable's type with an ABC isinstance on every call ----
    def _tables(self) -> None:
        """Per FMI type: value reference -> (reads from the core?, attribute name), and the setters."""
        kinds = (Real, Integer, Boolean, String)
        outputs = {v.name for v in self.VARIABLES if v.causality == "output"}
        self._get = {kind: {} for kind in kinds}
        self._set = {kind: {} for kind in kinds}
        for vr, var in self.vars.items():
            kind = next(k for k in kinds if isinstance(var, k))
            self._get[kind][vr] = (var.name in outputs, var.name)
            if var.setter is not None:
                self._set[kind][vr] = var.setter

    def _fast_get(self, kind, vrs):
        if self._stale:
            self._rebuild()
        if self._dirty and self.FEEDTHROUGH:
            self._refresh()
        key = (type(self), kind, *vrs)
        read = _BATCHES.get(key)
        if read is None:
            read = self._batch_reader(kind, vrs)
            if len(_BATCHES) < 4096:     # bounded, whatever batches a host reads
                _BATCHES[key] = read
        return read(self)

    def _batch_reader(self, kind, vrs):
        """The reader of one batch of value references (TypeError for one that is not of ``kind``)."""
        table = self._get[kind]
        try:
            entries = [table[vr] for vr in vrs]
        except KeyError as error:
            raise TypeError(f"variable with valueReference={error.args[0]} is not of type {kind.__name__}") from None
        names = [name for _, name in entries]
        if not entries:
            return lambda slave: []
        if all(from_core for from_core, _ in entries):
            get = operator.attrgetter(*names)
            if len(names) == 1:
                return lambda slave: [get(slave.core)]
            return lambda slave: list(get(slave.core))
        return lambda slave: [getattr(slave.core if from_core else slave, name) for from_core, name in entries]

    def _fast_set(self, kind, vrs, values):
        table = self._set[kind]
        try:
            for vr, value in zip(vrs, values):
                table[vr](value)
        except KeyError as error:
            raise TypeError(f"variable with valueReference={error.args[0]} is not a settable "
                            f"{kind.__name__}") from None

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

    # -- values -----------------------------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        return {v.name: getattr(self, v.name) for v in self.VARIABLES if v.causality == "parameter"}

    def inputs(self) -> dict[str, Any]:
        return {v.name: getattr(self, v.name) for v in self.VARIABLES if v.causality == "input"}

    def _output(self, name: str) -> Any:
        """An output: the core's attribute of that name (feedthrough models refresh it first)."""
        if self._stale:
            self._rebuild()
        if self._dirty and self.FEEDTHROUGH:
            self._refresh()
        return getattr(self.core, name)

    def _refresh(self) -> None:
        self.compute()
        self._dirty = False

    # -- FMI life cycle ---------------------------------------------------------------------------
    def _rebuild(self) -> None:
        """Build the core again from the parameters set in Initialization Mode (outputs read there must
        reflect them); a parameter that cannot build one keeps the last outputs until the mode is left,
        where it is reported."""
        self._stale = False
        try:
            core = self.make_core(self.parameters())
        except (ValueError, ArithmeticError):
            return
        self.core = core
        self._dirty = True
        self._refresh()

    def enter_initialization_mode(self):
        # outputs read in initialization mode (e.g. by a container FMU that passes its connections
        # then) must already reflect the parameters; a bad one is reported when leaving the mode
        self._initializing = True
        self._stale = True
        self._rebuild()

    def exit_initialization_mode(self):
        # the core is built once more from the final parameters: a bad one raises here (fmi2Fatal)
        self._initializing = self._stale = False
        self.core = self.make_core(self.parameters())
        self._refresh()
        self.check_outputs_finite()

    def do_step(self, current_time: float, step_size: float) -> bool:
        if step_size == 0.0:
            # FMI 2.0 allows a zero-length step: nothing changes
            return True
        try:
            self.check_step(current_time, step_size)
            self.advance(current_time, step_size)
        except (ValueError, ArithmeticError) as error:
            self.log(f"{type(self).__name__} refused the step at t = {current_time:.6g} s: {error}",
                     Fmi2Status.error)
            return False
        self.stepped(current_time, step_size)
        self._dirty = False
        return True

    # -- declared capabilities, the step contract and FMU state ------------------------------------
    #: Relative tolerance on a communication point: it must be the previous point plus the previous
    #: step (hosts on an integer-nanosecond clock, such as libcosim, are a few ulps off).
    TIME_TOLERANCE = 1e-6

    @classmethod
    def capabilities(cls) -> dict[str, bool]:
        """The CoSimulation capability flags, as they are: fmi2GetFMUstate/fmi2SetFMUstate restore
        everything (:meth:`_get_fmu_state`); serialising a state is not supported; a sampled block
        refuses every step but its sample time, so it cannot handle a variable step."""
        return {"canGetAndSetFMUstate": True, "canSerializeFMUstate": False,
                "canHandleVariableCommunicationStepSize": not getattr(cls, "SAMPLE_TIME", None)}

    def check_step(self, current_time: float, step_size: float) -> None:
        """ValueError (the step is refused with fmi2Discard) for a step that is not a finite number
        >= 0, a communication point that is not finite, or one that is not the previous point plus the
        previous step (going back or jumping ahead): the model has no way to represent either."""
        if not (isinstance(step_size, float) and math.isfinite(step_size) and step_size >= 0.0):
            raise ValueError(f"communication step {step_size!r} is not allowed: must be a finite number >= 0 s")
        if not math.isfinite(current_time):
            raise ValueError(f"communication point {current_time!r} is not allowed: must be finite")
        expected = self._next_point
        if expected is not None:
            tolerance = self.TIME_TOLERANCE * self._last_step + 4 * sys.float_info.epsilon * abs(expected)
            if abs(current_time - expected) > tolerance:
                raise ValueError(f"communication point {current_time!r} s is not the end of the previous "
                                 f"step ({expected!r} s): going back or jumping ahead is not supported")

    def stepped(self, current_time: float, step_size: float) -> None:
        """Remember where the next communication step has to start."""
        self._next_point = current_time + step_size
        self._last_step = step_size

    #: Attributes of an instance that are not its state (pythonfmu's tables, the log, identity).
    _NOT_STATE = frozenset({"vars", "log_queue", "_get", "_set", "instance_name", "resources", "visible",
                            "guid", "author", "license", "version", "copyright", "modelName", "description",
                            "default_experiment"})

    def _get_fmu_state(self):
        """fmi2GetFMUstate: a deep copy of everything the instance computes with (the core with its
        random generator, parameters, inputs, pending flags, the next communication point)."""
        import copy

        return copy.deepcopy({k: v for k, v in vars(self).items() if k not in self._NOT_STATE})

    def _set_fmu_state(self, state):
        """fmi2SetFMUstate: back to a state from :meth:`_get_fmu_state` (copied again, so one state
        can be restored any number of times)."""
        import copy

        for key, value in copy.deepcopy(state).items():
            setattr(self, key, value)
        for key in [k for k in vars(self) if k not in self._NOT_STATE and k not in state]:
            delattr(self, key)             # e.g. a communication point remembered after the state was taken

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        raise NotImplementedError("serialising an FMU state is not supported (canSerializeFMUstate = false)")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        raise NotImplementedError("serialising an FMU state is not supported (canSerializeFMUstate = false)")

    def check_outputs_finite(self) -> None:
        """ArithmeticError naming the first Real output that is NaN or infinite (parameters inside their
        ranges may still combine into values the model cannot represent)."""
        for var in self.VARIABLES:
            if var.causality == "output" and isinstance(var.start, float):
                value = getattr(self.core, var.name)
                if not math.isfinite(value):
                    raise ArithmeticError(f"output {var.name} = {value!r} after initialization: the parameters "
                                          "give values the model cannot represent")

    # -- for subclasses ---------------------------------------------------------------------------
    def make_core(self, params: dict[str, Any]) -> Any:
        raise NotImplementedError

    def compute(self) -> None:
        """Bring the core's outputs up to date with the inputs, without changing its state."""

    def advance(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError


class SampledSlave(CoreSlave):
    """A sampled block with direct feedthrough: the reference slip and the four controllers.

    The core has ``evaluate(*inputs)`` (output from the state and the inputs, state unchanged),
    ``commit()`` (advance the state with the inputs of the last evaluate) and ``outputs()``.
    ``INPUT_NAMES`` lists the inputs in the order of ``evaluate``. When ``SAMPLE_TIME`` names a
    parameter, a communication step other than that sample time is refused (logged, fmi2Discard).

    A bad input (NaN) found while the outputs are read is logged at error level; the read returns the
    outputs held from the last good evaluation (never a NaN) and the next step is refused.
    """

    FEEDTHROUGH = True
    CORE: Any = None
    INPUT_NAMES: tuple[str, ...] = ()
    SAMPLE_TIME: str | None = None

    def __init__(self, **kwargs):
        self._error: str | None = None
        self._short: float | None = None     # length of a step shorter than the sample time, if any
        super().__init__(**kwargs)

    def make_core(self, params):
        self._error = None
        self._short = None
        return self.CORE(params)

    #: Largest magnitude of an input (every input is a slip, a speed in m/s or rad/s: physically
    #: below 1e4): beyond it the controllers' arithmetic overflows (inputs >= 1e308 gave
    #: sliding_variable = inf with fmi2OK), so such an input is refused like a NaN.
    INPUT_LIMIT = 1e6

    def compute(self):
        values = [getattr(self, name) for name in self.INPUT_NAMES]
        for name, value in zip(self.INPUT_NAMES, values):
            if math.isfinite(value) and abs(value) > self.INPUT_LIMIT:
                raise ValueError(f"{name} = {value!r} is not allowed: beyond the physical range "
                                 f"[-{self.INPUT_LIMIT:g}, {self.INPUT_LIMIT:g}]")
        self.core.evaluate(*values)

    def _refresh(self) -> None:
        # the cores check their inputs before changing anything: a refused input keeps the outputs
        try:
            self.compute()
            self._error = None
        except (ValueError, ArithmeticError) as error:
            self._error = str(error)
            self.log(f"{type(self).__name__}: {error}; the outputs keep their last values", Fmi2Status.error)
        self._dirty = False

    def advance(self, current_time, step_size):
        if self.SAMPLE_TIME:
            ts = getattr(self, self.SAMPLE_TIME)
            if self._short is not None:
                raise ValueError(f"communication step {step_size:.9g} s after a step of {self._short:.9g} s: "
                                 f"a step shorter than the sample time {self.SAMPLE_TIME} = {ts:.9g} s is held "
                                 f"only as the last one")
            if step_size < ts * (1.0 - 1e-9):
                # shorter than a sample (a last step): the controller holds its output and its state
                self._short = step_size
                return
            if abs(step_size - ts) > 1e-9 * ts:
                raise ValueError(f"communication step {step_size:.9g} s is not the sample time "
                                 f"{self.SAMPLE_TIME} = {ts:.9g} s")
        if self._dirty or self._error:
            self._refresh()
            if self._error:
                raise ValueError(self._error)
        self.core.commit()




class ControllerSlave(SampledSlave):
    """A wheel-slip controller FMU: set ``CORE`` to a ``controllers`` class; the variables follow from
    ``controllers.base.INPUTS``/``OUTPUTS`` and the class's ``PARAMETERS`` table."""

    SAMPLE_TIME = "Ts"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        from controllers.base import INPUTS, OUTPUTS

        cls.INPUT_NAMES = tuple(INPUTS)
        cls.VARIABLES = (*port_vars(INPUTS, "input"), *port_vars(OUTPUTS, "output", booleans=("abs_active",)),
                         *table_vars(cls.CORE.PARAMETERS))


class ReferenceSlave(SampledSlave):
    """The reference-slip FMU: input ``vehicle_speed``, outputs of ``controllers.reference.OUTPUTS``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        from controllers.reference import OUTPUTS
        from plant.road import ROAD_INPUT

        cls.INPUT_NAMES = ("vehicle_speed", "road_factor")
        cls.VARIABLES = (Var("vehicle_speed", "input", input_starts()["vehicle_speed"], "m/s", "car speed"),
                         *port_vars(OUTPUTS, "output"), *table_vars(cls.CORE.PARAMETERS),
                         Var("road_factor", "input", 1.0, "1", ROAD_INPUT))


class RigSlave(CoreSlave):
    """The rig FMU: set ``CORE`` to ``plant.system.RigSystem``; input ``brake_torque``, its outputs and
    every parameter of ``plant.parameters.RIG_PARAMETERS``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        from plant.parameters import RIG_PARAMETERS
        from plant.road import ROAD_INPUT
        from plant.system import OUTPUTS

        cls.VARIABLES = (
            Var("brake_torque", "input", 0.0, "N.m",
                "brake torque command; clamped to [0, brake_torque_max]; NaN is refused"),
            *port_vars(OUTPUTS, "output", booleans=("stopped",)),
            *plant_parameter_vars(RIG_PARAMETERS),
            # last: the variables declared before it keep their value references
            Var("road_factor", "input", 1.0, "1", ROAD_INPUT),
        )

    def make_core(self, params):
        # the t_0 outputs are those of TB = 0 (no torque has been held yet), whatever a host set as the
        # input during initialization (libcosim sets the controller's first torque there)
        return self.CORE(params)

    def advance(self, current_time, step_size):
        # libcosim (integer-ns clock) and fmpy.simulate_fmu pass t_(k+1) - t_k computed in doubles, a
        # few ulps off h (cosim.master passes h itself): a step that is a whole number of nanoseconds up
        # to that rounding (1e-3 ns) is taken as that number; any other step is used as given (also one
        # shorter than 1 ns, such as OMSimulator's last step of a few 1e-13 s: it is integrated)
        ns = step_size * 1e9
        whole = round(ns)
        snapped = whole >= 1 and abs(ns - whole) < 1e-3
        self.core.step(self.brake_torque, whole / 1e9 if snapped else step_size, current_time, self.road_factor)
