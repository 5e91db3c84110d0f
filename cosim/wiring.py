"""How components are wired, in one place: direct feedthrough and the checks of a system's connections.

Used by the master (:class:`cosim.master.Master` raises ConfigurationError with the problems), the
exporter (:mod:`cosim.export` raises ExportError), libcosim's engine and ``abs-cosim validate``
(:mod:`cosim.checks.validate` lists them).

A variable here is anything with ``type`` (FMI type name: Real, Integer, Boolean, String) and
``causality``: fmpy's ``ModelVariable`` or :class:`cosim.slave.Variable`.
"""
from __future__ import annotations

from typing import Any, Collection, Iterable, Mapping

#: Causalities a parameter set (an SSV, ``--param``) may give a value to before initialization.
SETTABLE = ("parameter", "input")


def feedthrough(model_description) -> bool:
    """True when an output of the FMU depends directly on an input, from its ModelStructure: an
    ``<Outputs>`` entry without a ``dependencies`` attribute depends on every input (FMI 2.0, section
    2.2.8); one listing an input's index depends on it. An FMU without inputs has no feedthrough."""
    inputs = {v.valueReference for v in model_description.modelVariables if v.causality == "input"}
    if not inputs:
        return False
    return any(u.dependencies is None or any(d.valueReference in inputs for d in u.dependencies)
               for u in model_description.outputs)


def variables(model_description) -> dict[str, Any]:
    """Name -> fmpy ``ModelVariable`` of a model description (what :func:`wiring_problems` reads). An FMI
    3.0 variable comes as a copy whose ``type`` is in FMI 2.0 words (Float64 -> Real, Int32 -> Integer:
    :data:`cosim.fmi_api.TYPE_NAMES`), the vocabulary of cosim for both versions."""
    if not str(model_description.fmiVersion).startswith("3"):
        return {v.name: v for v in model_description.modelVariables}
    import copy

    from .fmi_api import TYPE_NAMES

    out = {}
    for v in model_description.modelVariables:
        out[v.name] = copy.copy(v)
        out[v.name].type = TYPE_NAMES.get(v.type, v.type)
    return out


def _lookup(components: Mapping[str, Mapping[str, Any]], component: str, name: str, wanted: str):
    """(variable, None) or (None, problem) for ``component.name``; ``wanted`` names the causality
    expected, to list the candidates in the problem."""
    if component not in components:
        return None, f"no component {component!r}; components: {', '.join(components)}"
    found = components[component].get(name)
    if found is None:
        known = sorted(n for n, v in components[component].items() if v.causality == wanted)
        return None, f"{component} has no variable {name!r} ({wanted}s: {', '.join(known) or 'none'})"
    return found, None


def connection_problems(components: Mapping[str, Mapping[str, Any]], connections: Iterable,
                        types: Collection[str] | None = None) -> list[str]:
    """Problems of ``connections`` (``source.output -> target.input``, :class:`cosim.master.Connection`):
    both variables exist, an output feeds an input, of the same type (one of ``types`` if given),
    and every input is driven at most once."""
    problems: list[str] = []
    driven: dict[tuple[str, str], Any] = {}
    for c in connections:
        found = []
        for comp, name, causality in ((c.source, c.output, "output"), (c.target, c.input, "input")):
            var, problem = _lookup(components, comp, name, causality)
            if problem:
                problems.append(f"connection {c}: {problem}")
            elif var.causality != causality:
                problems.append(f"connection {c}: {comp}.{name} has causality {var.causality}, not an {causality}")
            found.append(var)
        out, inp = found
        if out is not None and inp is not None:
            if out.type != inp.type:
                problems.append(f"connection {c}: type mismatch, {out.type} output to {inp.type} input")
            elif types is not None and out.type not in types:
                problems.append(f"connection {c}: {out.type} connections are not supported "
                                f"(only {', '.join(types)})")
        if (c.target, c.input) in driven:
            problems.append(f"connection {c}: {c.target}.{c.input} is already driven by {driven[(c.target, c.input)]}")
        driven.setdefault((c.target, c.input), c)
    return problems


def parameter_problems(components: Mapping[str, Mapping[str, Any]],
                       parameters: Mapping[str, Iterable[str]]) -> list[str]:
    """Problems of a parameter set (component -> variable names): each names an existing variable
    that can be set before initialization (:data:`SETTABLE`)."""
    problems = []
    for comp, names in parameters.items():
        for name in names:
            var, problem = _lookup(components, comp, name, "parameter")
            if problem:
                problems.append(f"parameter {comp}.{name}: {problem}")
            elif var.causality not in SETTABLE:
                problems.append(f"parameter {comp}.{name} has causality {var.causality}, which cannot be set")
    return problems


def wiring_problems(components: Mapping[str, Mapping[str, Any]], connections: Iterable,
                    parameters: Mapping[str, Iterable[str]] | None = None,
                    types: Collection[str] | None = None) -> list[str]:
    """Every problem of a system's wiring, [] when it can run: the connections
    (:func:`connection_problems`), the parameters (:func:`parameter_problems`), and no parameter
    value for an input that a connection drives.

    ``components``: component -> {variable name: variable}; ``parameters``: component -> the names
    given values (a mapping of values will do); ``types``: the FMI types the engine can pass."""
    problems = connection_problems(components, connections, types) + parameter_problems(components, parameters or {})
    driven = {(c.target, c.input): c for c in connections}
    for comp, names in (parameters or {}).items():
        for name in names:
            if (comp, name) in driven:
                problems.append(f"parameter {comp}.{name} is a connected input (driven by "
                                f"{driven[(comp, name)].source}.{driven[(comp, name)].output}): a value "
                                f"given to it would be overwritten before the first step")
    return problems
