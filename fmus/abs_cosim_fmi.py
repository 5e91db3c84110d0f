"""The FMU adapter of the abs-cosim FMUs, for FMI 2.0 and FMI 3.0 alike (bundled into every FMU; keep it
identical across them).

A model (``fmus/<Model>.py``) subclasses :class:`RigModel`, :class:`ControllerModel` or
:class:`ReferenceModel`, names its core class and description, and so lists its variables as
:class:`Var` descriptions. An FMI face (``abs_cosim_fmi2.Face`` over pythonfmu, ``abs_cosim_fmi3.Face``
over pythonfmu3) supplies the variable classes, the enumerations, the log and the model description of
its FMI version; ``cosim.build`` writes the script that joins a model and a face into one class. This
module then

* declares every variable with its unit (``UnitDefinitions`` are added to the model description),
* gives the faces the real output dependencies for ``ModelStructure`` (so that ``fmpy validate``
  accepts the outputs as ``initial="calculated"``),
* builds the core when the FMU leaves initialization mode, so that parameters set after instantiation
  take effect and the outputs are right at t = 0,
* gives a deterministic GUID / instantiation token (from the model name, the project version, the
  variable table and the FMI version), and
* for models with direct feedthrough (``FEEDTHROUGH = True``), recomputes the outputs from the current
  inputs when they are read after an input was set, and otherwise returns the value held since the
  last step (the sampling convention of ``cosim``).

The pythonfmu and pythonfmu3 defects the adapter works around: docs/PYTHONFMU.md.

Call sequences of other hosts (every one legal in FMI 2.0 and 3.0; docs/HOSTS.md):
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

Errors: a bad parameter raises in ``exit_initialization_mode`` (the export library reports Fatal with
the message, which names the variable and its allowed range, in the FMU log). A bad input or a failed
step is logged at error level and refused with Discard; the state is left as it was before the step.
So is a step that is NaN, infinite or negative, or one that does not start where the previous one
ended (:meth:`CoreModel.check_step`). Getting and setting the FMU state deep-copy the instance's state
(:meth:`CoreModel._get_fmu_state`); :meth:`CoreModel.capabilities` gives the matching capability
flags.
"""
from __future__ import annotations

import copy
import math
import operator
import sys
import uuid
from dataclasses import dataclass
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from plant.units import UNITS
from plant.version import __version__

#: (class name, FMI type, value references...) -> a function returning those variables of an instance
#: as a list (the export libraries read the result with PyList_GetItem): one ``operator.attrgetter`` on
#: the core when every variable is an output. Built at the first read of a batch; the value references
#: of a class are the same in every instance (registered in the order of ``VARIABLES``). Keyed by the
#: class's name, not the class: pythonfmu makes a new class per instance, which must not be kept alive.
_BATCHES: dict = {}

_NS = uuid.UUID("5d0c5f6e-8a8e-4c59-9d5e-2f1f6a0b4a11")
_INF = math.inf
_ULPS4 = 4 * sys.float_info.epsilon


@dataclass(frozen=True)
class Var:
    """One FMU variable: ``causality`` is "parameter", "input" or "output"; the type follows ``start``."""

    name: str
    causality: str
    start: Any
    unit: str = ""
    description: str = ""
    tunable: bool = False


def declared_unit(name: str, unit: str) -> str:
    """The unit written for a real variable: one of ``plant.units.UNITS``, or "" for none and "1"."""
    if unit not in UNITS and unit not in ("", "1"):
        raise ValueError(f"unit {unit!r} of {name} has no definition in plant.units.UNITS")
    return unit if unit in UNITS else ""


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


def unit_definitions(variables: tuple[Var, ...]) -> Element | None:
    """``UnitDefinitions`` of the units the real variables use (the same element in FMI 2.0 and 3.0)."""
    used = sorted({v.unit for v in variables if v.unit in UNITS and isinstance(v.start, float)})
    if not used:
        return None
    units = Element("UnitDefinitions")
    for unit in used:
        node = SubElement(units, "Unit", name=unit)
        attrib = {k: (repr(float(x)) if k == "factor" else str(int(x))) for k, x in UNITS[unit].items()}
        SubElement(node, "BaseUnit", attrib)
    return units


class CoreModel:
    """Base of every abs-cosim model: variables from a table, a core built from the parameters.

    Subclasses set ``VARIABLES`` and ``DESCRIPTION`` and implement :meth:`make_core`, :meth:`compute`
    (outputs from the core and the inputs, without changing the core's state) and :meth:`advance`
    (one communication step). The FMI face (mixed in before this class, with its export library's
    slave class after it) sets ``FMI_VERSION``, ``TYPES``, ``KINDS``, the three enumerations, what a
    step returns (``STEPPED``, ``REFUSED``) and :meth:`log_error`.
    """

    VARIABLES: tuple[Var, ...] = ()
    DESCRIPTION = ""
    FEEDTHROUGH = False
    STEP_SIZE = 1e-3
    # -- from the face --
    FMI_VERSION = 0
    TYPES: dict = {}          # Python type of a start value -> the face's variable class
    KINDS: tuple = ()         # the face's variable classes, one per FMI type
    CAUSALITY: Any = None
    VARIABILITY: Any = None
    INITIAL: Any = None
    STEPPED: Any = True       # what do_step returns for a step taken, and for one refused
    REFUSED: Any = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        name = type(self).__name__
        self.description = f"{self.DESCRIPTION} (abs-cosim {__version__})"
        self.version = __version__
        self.author = "abs-cosim"
        self.license = "MIT"
        table = ";".join(f"{v.name}:{v.causality}:{type(v.start).__name__}:{v.unit}" for v in self.VARIABLES)
        flavour = "" if self.FMI_VERSION == 2 else f"/fmi{self.FMI_VERSION}"
        self.guid = uuid.uuid5(_NS, f"{name}/{__version__}/{table}{flavour}")
        self._dirty = False
        self._initializing = False     # in Initialization Mode
        self._stale = False            # a parameter was set there since the core was built
        self._next_point: float | None = None   # where the next communication step must start
        self._window = 0.0                      # how far a host's communication point may be from it
        self.declare_variables()
        self._tables()
        self.core = self.make_core(self.parameters())
        self.compute()

    def log_error(self, message: str) -> None:
        raise NotImplementedError

    # -- declaration ------------------------------------------------------------------------------
    def declare_variables(self) -> None:
        """Register every variable of ``VARIABLES`` (value references 0, 1, ... in that order)."""
        for var in self.VARIABLES:
            self._declare(var)

    def _declare(self, var: Var) -> None:
        cls = self.TYPES[type(var.start)]
        real = isinstance(var.start, float)
        extra = {"unit": var.unit} if real else {}
        name = var.name
        C, V = self.CAUSALITY, self.VARIABILITY
        if var.causality == "output":
            self.register_variable(cls(name, causality=C.output, variability=V.continuous if real else V.discrete,
                                       initial=self.INITIAL.calculated, description=var.description,
                                       getter=lambda: self._output(name), **extra))
            return
        setattr(self, name, var.start)
        if var.causality == "input":
            def setter(value, name=name):
                setattr(self, name, value)
                self._dirty = True
            self.register_variable(cls(name, start=var.start, causality=C.input,
                                       variability=V.continuous if real else V.discrete,
                                       description=var.description, setter=setter, **extra))
        else:
            def setter(value, name=name):
                setattr(self, name, value)
                if self._initializing:
                    self._stale = True
            self.register_variable(cls(name, start=var.start, causality=C.parameter,
                                       variability=V.tunable if var.tunable else V.fixed,
                                       initial=self.INITIAL.exact, description=var.description,
                                       setter=setter, **extra))

    def output_dependencies(self) -> list[tuple[int, list[int]]]:
        """(value reference, value references it depends on) of every output, for ``ModelStructure``:
        the inputs for a model with direct feedthrough, none otherwise."""
        by_name = {v.name: vr for vr, v in self.vars.items()}
        inputs = [by_name[v.name] for v in self.VARIABLES if v.causality == "input"]
        return [(by_name[v.name], inputs if self.FEEDTHROUGH else [])
                for v in self.VARIABLES if v.causality == "output"]

    # -- fast access: the export libraries check each variable's type with an ABC isinstance per call --
    def _tables(self) -> None:
        """Per FMI type: value reference -> (reads from the core?, attribute name), and the setters."""
        kinds = self.KINDS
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
        key = (type(self).__qualname__, kind, *vrs)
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
        # the core is built once more from the final parameters: a bad one raises here (Fatal)
        self._initializing = self._stale = False
        self.core = self.make_core(self.parameters())
        self._refresh()
        self.check_outputs_finite()

    def do_step(self, current_time: float, step_size: float) -> Any:
        """One communication step: the face's ``STEPPED``, or ``REFUSED`` (Discard) with the reason logged."""
        if step_size == 0.0:
            # FMI allows a zero-length step: nothing changes
            return self.STEPPED
        try:
            self.check_step(current_time, step_size)
            self.advance(current_time, step_size)
        except (ValueError, ArithmeticError) as error:
            self.log_error(f"{type(self).__name__} refused the step at t = {current_time:.6g} s: {error}")
            return self.REFUSED
        self.stepped(current_time, step_size)
        self._dirty = False
        return self.STEPPED

    # -- declared capabilities, the step contract and FMU state ------------------------------------
    #: Relative tolerance on a communication point: it must be the previous point plus the previous
    #: step (hosts on an integer-nanosecond clock, such as libcosim, are a few ulps off).
    TIME_TOLERANCE = 1e-6

    @classmethod
    def capabilities(cls, fmi: int = 2) -> dict[str, Any]:
        """The CoSimulation capability flags of FMI version ``fmi``, as they are: getting and setting the
        FMU state restore everything (:meth:`_get_fmu_state`); serialising a state is not supported; a
        sampled block refuses every step but its sample time, so it cannot handle a variable step, and
        (FMI 3.0) its fixed internal step is the default sample time."""
        sample_time = getattr(cls, "SAMPLE_TIME", None)
        if fmi == 2:
            return {"canGetAndSetFMUstate": True, "canSerializeFMUstate": False,
                    "canHandleVariableCommunicationStepSize": not sample_time}
        caps: dict[str, Any] = {"canGetAndSetFMUState": True, "canSerializeFMUState": False,
                                "canHandleVariableCommunicationStepSize": not sample_time}
        if sample_time:
            caps["fixedInternalStepSize"] = next(v.start for v in cls.VARIABLES if v.name == sample_time)
        return caps

    def check_step(self, current_time: float, step_size: float) -> None:
        """ValueError (the step is refused with Discard) for a step that is not a finite number
        >= 0, a communication point that is not finite, or one that is not the previous point plus the
        previous step (going back or jumping ahead): the model has no way to represent either."""
        # comparisons only, on the hot path (a chained comparison is False for NaN and the infinities)
        if not (0.0 <= step_size < _INF) or step_size.__class__ is not float:
            raise ValueError(f"communication step {step_size!r} is not allowed: must be a finite number >= 0 s")
        if not (-_INF < current_time < _INF):
            raise ValueError(f"communication point {current_time!r} is not allowed: must be finite")
        expected = self._next_point
        if expected is not None and abs(current_time - expected) > self._window:
            raise ValueError(f"communication point {current_time!r} s is not the end of the previous "
                             f"step ({expected!r} s): going back or jumping ahead is not supported")

    def stepped(self, current_time: float, step_size: float) -> None:
        """Remember where the next communication step has to start, and how far from it a host's point may
        be: ``TIME_TOLERANCE`` of the step and 4 ulps of the point."""
        expected = current_time + step_size
        self._next_point = expected
        self._window = self.TIME_TOLERANCE * step_size + _ULPS4 * abs(expected)

    #: Attributes of an instance that are not its state (the export library's tables, the log, identity).
    _NOT_STATE = frozenset({"vars", "log_queue", "_get", "_set", "instance_name", "resources", "visible",
                            "guid", "author", "license", "version", "copyright", "modelName", "description",
                            "default_experiment", "event_indicators", "type_definitions", "units"})

    def _get_fmu_state(self):
        """Get FMU state: a deep copy of everything the instance computes with (the core with its
        random generator, parameters, inputs, pending flags, the next communication point)."""
        return copy.deepcopy({k: v for k, v in vars(self).items() if k not in self._NOT_STATE})

    def _set_fmu_state(self, state):
        """Set FMU state: back to a state from :meth:`_get_fmu_state` (copied again, so one state
        can be restored any number of times)."""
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


class SampledModel(CoreModel):
    """A sampled block with direct feedthrough: the reference slip and the four controllers.

    The core has ``evaluate(*inputs)`` (output from the state and the inputs, state unchanged),
    ``commit()`` (advance the state with the inputs of the last evaluate) and ``outputs()``.
    ``INPUT_NAMES`` lists the inputs in the order of ``evaluate``. When ``SAMPLE_TIME`` names a
    parameter, a communication step other than that sample time is refused (logged, Discard).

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
            self.log_error(f"{type(self).__name__}: {error}; the outputs keep their last values")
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


class ControllerModel(SampledModel):
    """A wheel-slip controller FMU: set ``CORE`` to a ``controllers`` class; the variables follow from
    ``controllers.base.INPUTS``/``OUTPUTS`` and the class's ``PARAMETERS`` table."""

    SAMPLE_TIME = "Ts"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "CORE" not in vars(cls):
            return               # a script's class over the model (docs/PYTHONFMU.md#class-per-instance)
        from controllers.base import INPUTS, OUTPUTS

        cls.INPUT_NAMES = tuple(INPUTS)
        cls.VARIABLES = (*port_vars(INPUTS, "input"), *port_vars(OUTPUTS, "output", booleans=("abs_active",)),
                         *table_vars(cls.CORE.PARAMETERS))


class ReferenceModel(SampledModel):
    """The reference-slip FMU: input ``vehicle_speed``, outputs of ``controllers.reference.OUTPUTS``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "CORE" not in vars(cls):
            return
        from controllers.reference import OUTPUTS
        from plant.road import ROAD_INPUT

        cls.INPUT_NAMES = ("vehicle_speed", "road_factor")
        cls.VARIABLES = (Var("vehicle_speed", "input", input_starts()["vehicle_speed"], "m/s", "car speed"),
                         *port_vars(OUTPUTS, "output"), *table_vars(cls.CORE.PARAMETERS),
                         Var("road_factor", "input", 1.0, "1", ROAD_INPUT))


class RigModel(CoreModel):
    """The rig FMU: set ``CORE`` to ``plant.system.RigSystem``; input ``brake_torque``, its outputs and
    every parameter of ``plant.parameters.RIG_PARAMETERS``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "CORE" not in vars(cls):
            return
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
