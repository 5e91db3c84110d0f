"""Export a whole system (an SSP description) as ONE co-simulation FMU: fmpy's container FMU.

``export_system("build/ssp/gsmc-constant.ssp", "closed_loop.fmu")`` packs the system's FMUs into an
FMI 2.0 co-simulation FMU whose binary is the Rust container of fmpy (``fmpy.container_fmu``, since
fmpy 0.3.28; the nested FMUs are stored unzipped under ``resources/<Model>/`` and driven by it).

What the exported FMU has:

* **parameters**: every value of the system's parameter sets (the SSVs), named
  ``<component>.<variable>`` (``plant.v0``, ``controller.eta``, ...), with the SSV value as start
  value. The container sets start values on the nested FMUs right after instantiating them, and
  forwards any value set from outside (``simulate_fmu(..., start_values={"plant.v0": 15.0})``).
  Real, Integer, Boolean and String parameters all pass.
* **outputs** (:data:`SIGNALS` by default): ``slip``, ``slip_measured``, ``slip_ref``,
  ``vehicle_speed``, ``wheel_speed``, ``distance``, ``brake_torque`` and ``stopped`` (a Boolean: the
  container reads FMI 2 Booleans and passes them on).
* no inputs. The container's internal step is fixed (``fixedStepSize`` = ``step``); a ``doStep`` of
  a multiple of it runs that many internal steps, any other size is refused with fmi2Error
  ("must be an even multiple of fixedStepSize"). ``simulate_fmu(..., output_interval=1e-3)``.

The container's algorithm (its source: ``native/container-fmu`` in the FMPy repository; checked by
``tests/system/test_export.py``): at every internal step it steps every nested FMU from t_k, then walks the
connections *in their order*, each reading its source and setting its target. Ordered so that a
source's own inputs are set before it is read (the plant first, then the feedthrough blocks in
dependency order: :func:`ordered_connections`), this is our **Gauss-Seidel**: the controller's torque
at t_k is computed from the plant's y_k and applied over [t_k, t_k+1). ``simulate_fmu`` records row k
at t_k = k h after the k-th ``doStep``, as our master does: no offset between the two results. Jacobi
differs by the one-step torque delay (measured 4.9 N.m on the torque, 3 cm on the distance).

Initialization differs from :class:`cosim.master.Master`: the container passes the connections once
while every nested FMU is still in initialization mode, then lets them all leave it, and passes
nothing more before the first step. The master initializes the plant first and hands the controller
the plant's initialized outputs. The two agree only if an FMU's outputs read in initialization mode
already follow the parameters set before it. abs-cosim 0.1.0's FMUs build their core from the
parameters only in ``exit_initialization_mode``: in initialization mode they answer with a
default-parameter core (no measurement noise; the reference slip in its default mode), so the
controller's first step differs, which the closed loop carries on (measured, all 8 systems against
Gauss-Seidel: torque 5e-5 .. 1.6 N.m, distance up to 1.6 mm; identical stop times). With the core
also built in ``enter_initialization_mode`` the container and Gauss-Seidel agree bit for bit on every
signal of all 8 systems (measured 0.0). Outputs that at t_0 depend on the brake torque the plant was
initialized with (``normal_force``, ``brake_torque_applied``) still differ at t_0 only: the container's
plant leaves initialization with the controller's u_0, the master's with 0 (as ``cosim.engines.core_loop``).

The container has no stop condition (our master stops when ``plant.stopped`` becomes true): simulate
it to a stop time (the default experiment stops at ``stop_time`` = 2.6 s; every system of the paper's
scenario is at rest by 2.35 s) and cut the result where ``stopped`` becomes true.

Known limits of fmpy 0.3.32's container, measured: a nested FMU's log messages do not reach the host
unless ``debug_logging=True``, and with ``debug_logging=True`` a run whose nested FMU failed (a
parameter out of range) crashed the Python process (segfault, 2 runs of 2); with logging off such an
error is only a status (``fmi2ExitInitializationMode failed with status 3``), without the message.
"""
from __future__ import annotations

import copy
import os
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Any, Iterable, Mapping

from .master import ConfigurationError, Connection, dependency_order
from .ssp import SystemDescription, read_system
from .wiring import feedthrough, variables, wiring_problems

#: Output name of the exported FMU -> ``component.variable`` of the system.
SIGNALS: dict[str, str] = {
    "slip": "plant.slip",
    "slip_measured": "plant.slip_measured",
    "slip_ref": "reference.slip_ref",
    "vehicle_speed": "plant.vehicle_speed",
    "wheel_speed": "plant.wheel_speed",
    "distance": "plant.distance",
    "brake_torque": "controller.brake_torque",
    "stopped": "plant.stopped",
}

#: Default stop time of the exported FMU's default experiment [s]: every system of the paper's
#: scenario (70 km/h, dry road) is at rest by 2.35 s.
STOP_TIME = 2.6

_NS = uuid.UUID("0f1c7f2e-3b0a-4d61-9a52-6f1d2a7c9e03")
#: FMI 2 type of a component variable -> the container's type name (its JSON configuration uses the
#: FMI 3 names; fmpy 0.3.32's container does not understand a connection declared "Real").
CONTAINER_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


class ExportError(ValueError):
    """The system cannot be exported as asked (unknown signal, unsupported type...)."""


def _literal(kind: str, value: Any) -> str:
    if kind == "Real":
        return repr(float(value))
    if kind == "Integer":
        return str(int(value))
    if kind == "Boolean":
        return "true" if value else "false"
    return str(value)


def _signals(signals: Mapping[str, str] | Iterable[str] | None) -> dict[str, str]:
    """Output name -> ``component.variable``; a list of ``component.variable`` names its outputs by the
    variable (or by the full name when two components have a variable of that name)."""
    if signals is None:
        return dict(SIGNALS)
    if isinstance(signals, Mapping):
        return dict(signals)
    signals = list(signals)
    short = [s.split(".", 1)[-1] for s in signals]
    return {(n if short.count(n) == 1 else s): s for n, s in zip(short, signals)}


def ordered_connections(system: SystemDescription, feedthrough: Mapping[str, bool]) -> list[Connection]:
    """The connections in the order the container must pass them to be Gauss-Seidel: grouped by
    source, sources without direct feedthrough first, then the feedthrough components so that every
    source's inputs are set before it is read (a loop of feedthrough components is refused)."""
    try:
        sources = dependency_order({c: feedthrough[c] for c in system.components}, system.connections)
    except ConfigurationError as error:
        raise ExportError(str(error)) from None
    rank = {c: i for i, c in enumerate(sources)}
    return sorted(system.connections, key=lambda k: rank[k.source])


def export_system(system_path_or_description: str | os.PathLike | SystemDescription, out_path,
                  signals: Mapping[str, str] | Iterable[str] | None = None, step: float | None = None,
                  stop_time: float = STOP_TIME) -> Path:
    """Write the closed loop of a system as one co-simulation FMU (fmpy container) to ``out_path``.

    Parameters
    ----------
    system_path_or_description : an ``.ssp``, an unpacked SSP folder, an ``.ssd``, or a
        :class:`cosim.ssp.SystemDescription` (as :func:`cosim.ssp.read_system` returns)
    out_path : the ``.fmu`` to write (replaced atomically; its folder is created)
    signals : the outputs: {output name: "component.variable"} or a list of "component.variable";
        default :data:`SIGNALS`
    step : the container's fixed internal step [s]; default: the system's communication step (1 ms for
        every system of ``ssp/``; the controllers refuse a step other than their Ts)
    stop_time : stop time of the default experiment [s]

    Returns the path written. The GUID is derived from the nested FMUs' GUIDs, the wiring, the
    parameter values, the outputs and the step, so the same export gives the same GUID.
    """
    if isinstance(system_path_or_description, SystemDescription):
        return _export(system_path_or_description, out_path, signals, step, stop_time)
    with read_system(Path(system_path_or_description)) as system:
        return _export(system, out_path, signals, step, stop_time)


class _Container:
    """The pieces of the container's configuration for one system: its components, their model
    descriptions and variables, and the variables it maps (with the identity they give the GUID)."""

    def __init__(self, system: SystemDescription):
        from fmpy import read_model_description
        from fmpy.container_fmu.config import Component
        from fmpy.model_description import ModelVariable

        self.system = system
        self.mds = {name: read_model_description(str(path)) for name, path in system.components.items()}
        self.variables = {name: variables(md) for name, md in self.mds.items()}
        self.components = {name: Component(name=name, filename=Path(path), modelDescription=self.mds[name])
                           for name, path in system.components.items()}
        problems = wiring_problems(self.variables, system.connections, system.parameters, CONTAINER_TYPES)
        if problems:
            raise ExportError("; ".join(problems))
        # the container's value reference i + 1 is its i-th mapped variable; 0 is the time
        self.model_variables = [ModelVariable(name="time", type="Real", causality="independent",
                                              variability="continuous", description="simulation time")]
        self.mappings: dict[Any, list] = {}
        self.outputs: list = []
        self.identity: list[str] = []

    def lookup(self, component: str, var: str, what: str):
        if component not in self.variables:
            raise ExportError(f"{what}: no component {component!r}; known: {', '.join(self.variables)}")
        try:
            v = self.variables[component][var]
        except KeyError:
            raise ExportError(f"{what}: {component} has no variable {var!r}") from None
        if v.type not in CONTAINER_TYPES:
            raise ExportError(f"{what}: {component}.{var} is of type {v.type}, which the container "
                              f"does not pass (only {', '.join(CONTAINER_TYPES)})")
        return v

    def connections(self) -> list:
        """The container's connections, in the order of :func:`ordered_connections`."""
        from fmpy.container_fmu.config import Connection as ContainerConnection

        def typed(v):
            # the container's configuration takes the FMI 3 type names for connections: a connection
            # declared "Real" is not understood by fmpy 0.3.32's container
            c = copy.copy(v)
            c.type = CONTAINER_TYPES[v.type]
            return c

        out = []
        for c in ordered_connections(self.system, {n: feedthrough(md) for n, md in self.mds.items()}):
            src, dst = self.variables[c.source][c.output], self.variables[c.target][c.input]
            out.append(ContainerConnection(self.components[c.source], [typed(src)],
                                           self.components[c.target], [typed(dst)]))
            self.identity.append(str(c))
        return out

    def map_parameters(self) -> None:
        """Every SSV value as a parameter ``component.variable`` of the container."""
        from fmpy.model_description import ModelVariable

        for comp, values in self.system.parameters.items():
            for var, value in values.items():
                v = self.lookup(comp, var, "parameter")
                p = ModelVariable(name=f"{comp}.{var}", type=v.type, causality="parameter",
                                  variability="fixed", initial="exact", start=_literal(v.type, value),
                                  description=v.description, unit=v.unit)
                self.model_variables.append(p)
                self.mappings[p] = [(self.components[comp], v)]
                self.identity.append(f"{p.name}={p.start}")

    def map_outputs(self, signals: Mapping[str, str] | Iterable[str] | None) -> None:
        from fmpy.model_description import ModelVariable

        for out, ref in _signals(signals).items():
            comp, _, var = ref.partition(".")
            v = self.lookup(comp, var, f"signal {out!r}")
            if v.causality != "output":
                raise ExportError(f"signal {out!r}: {ref} has causality {v.causality}, not output")
            o = ModelVariable(name=out, type=v.type, causality="output",
                              variability="continuous" if v.type == "Real" else "discrete",
                              initial="calculated", description=f"{ref}: {v.description or ''}".rstrip(": "),
                              unit=v.unit)
            self.model_variables.append(o)
            self.mappings[o] = [(self.components[comp], v)]
            self.outputs.append(o)
            self.identity.append(f"{out}<-{ref}")

    def units(self) -> list:
        units: dict = {}
        for name, md in self.mds.items():
            self.identity.append(f"{name}:{md.guid}")
            for u in md.unitDefinitions:
                if any(v.unit == u.name for v in self.model_variables):
                    units.setdefault(u.name, u)
        return list(units.values())


def _export(system: SystemDescription, out_path, signals, step, stop_time) -> Path:
    from fmpy.container_fmu.config import Configuration
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, Unknown

    step = system.step if step is None else float(step)
    if not step > 0:
        raise ExportError(f"step = {step!r} must be > 0")
    parts = _Container(system)
    parts.identity.append(f"step={step!r}")
    parts.map_parameters()
    parts.map_outputs(signals)
    units = parts.units()
    connections = parts.connections()
    guid = str(uuid.uuid5(_NS, "\n".join(parts.identity)))
    md = ModelDescription(
        fmiVersion="2.0", modelName=f"abs_cosim_{system.name}".replace("-", "_"),
        instantiationToken="{" + guid + "}",
        description=f"closed loop of the abs-cosim system {system.name} "
                    f"({', '.join(f'{c}: {m.modelName}' for c, m in parts.mds.items())}) in fmpy's container FMU",
        generationTool="abs-cosim (cosim.export, fmpy.container_fmu)",
        variableNamingConvention="structured",
        defaultExperiment=DefaultExperiment(startTime="0.0", stopTime=repr(float(stop_time)),
                                            stepSize=repr(float(step))),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=step),
        unitDefinitions=units,
        modelVariables=parts.model_variables,
        outputs=[Unknown(variable=o, dependencies=[]) for o in parts.outputs],
        initialUnknowns=[Unknown(variable=o) for o in parts.outputs],
    )
    config = Configuration(parallelDoStep=False, modelDescription=md,
                           components=list(parts.components.values()), connections=connections,
                           variableMappings=parts.mappings)
    return _write_fmu(config, Path(out_path))


def _write_fmu(config, out_path: Path) -> Path:
    """The container FMU of ``config`` at ``out_path``, built in a temporary folder and written with
    :func:`cosim.files.atomic_write` (symlinks followed, permissions kept, never half-written)."""
    from fmpy.container_fmu.cli import create_container_fmu

    from .files import atomic_write

    out_path.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="abs-cosim-export-"))
    try:
        unzipped = work / "unzipped"
        unzipped.mkdir()
        create_container_fmu(config, unzipped, work / "fmpy.fmu")
        # fmpy zips the folder into itself, so its archive holds a stray partial "Container.zip";
        # zip the folder again, without it and reproducibly (sorted, fixed time stamps)
        atomic_write(out_path, lambda tmp: _zip_folder(unzipped, Path(tmp)))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out_path


def _zip_folder(folder: Path, target: Path) -> None:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, path.read_bytes())
