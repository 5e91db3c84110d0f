"""What a system is made of, for ``abs-cosim info``: its components (FMU, model, tool, FMI version), its
connections with their units, every parameter of every component with its value, unit, range and
where that value comes from, and the signals a run records (the outputs, as ``run --signals`` names
them). Read from the SSD/SSVs and the FMUs' model descriptions; nothing is instantiated.

Where a value comes from, in the order that decides it: ``--param`` (given to ``info``/``run``), the
parameter set that binds it (``resources/<component>.ssv``, or ``SystemStructure.ssd`` for a value
bound inline), else the FMU's own start value (``start``).
"""
from __future__ import annotations

import json
import re
from typing import Any, Mapping

from . import archives
from .values import Variable, convert, variables


def model_descriptions(system) -> dict[str, Any]:
    """Instance name -> fmpy model description of each component of a :class:`cosim.ssp.SystemDescription`
    (ValueError naming the component and the FMU as the user knows it)."""
    from fmpy import read_model_description

    out = {}
    for name, fmu in system.components.items():
        where = system.describe(fmu)
        try:
            archives.check_fmu(fmu)
            out[name] = read_model_description(str(fmu), validate=False)
        except archives.ArchiveError as error:
            raise ValueError(f"{name}: {where} is not a valid FMU: {error.reason}") from None
        except Exception as error:       # noqa: BLE001 - fmpy raises whatever the XML parser does
            raise ValueError(f"{name}: {where} is not a valid FMU: "
                             f"{' '.join(str(error).split()) or type(error).__name__}") from None
    return out


def _unit(v) -> str | None:
    return getattr(v, "unit", None) or (v.declaredType.unit if getattr(v, "declaredType", None) else None)


def _bound(v, attribute: str) -> Any:
    own = getattr(v, attribute, None)
    if own is None and getattr(v, "declaredType", None) is not None:
        own = getattr(v.declaredType, attribute, None)
    return own


def units(descriptions: Mapping[str, Any]) -> dict[str, str | None]:
    """``component.variable`` -> unit of every variable of every component."""
    return {f"{c}.{v.name}": _unit(v) for c, md in descriptions.items() for v in md.modelVariables}


def outputs(descriptions: Mapping[str, Any]) -> list[str]:
    """The signals a run records, in its column order: every output of every component."""
    from .master import TYPES

    out = []
    for comp, md in descriptions.items():
        for kind in TYPES:
            out += [f"{comp}.{v.name}" for v in md.modelVariables if v.causality == "output" and v.type == kind]
    return out


def describe(system, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Everything ``abs-cosim info`` prints, as plain data (``--json`` prints it as JSON)."""
    descriptions = model_descriptions(system)
    overrides = overrides or {}
    components, parameters = [], []
    for comp, md in descriptions.items():
        components.append({"name": comp, "fmu": system.describe(system.components[comp]),
                           "model": md.coSimulation.modelIdentifier if md.coSimulation else md.modelName,
                           "fmi": md.fmiVersion, "tool": md.generationTool, "guid": md.guid,
                           "description": md.description})
        typed = variables(md)
        bound = system.parameters.get(comp, {})
        where = system.parameter_sources.get(comp, {})
        for v in md.modelVariables:
            if v.causality != "parameter":
                continue
            if v.name in overrides.get(comp, {}):
                value, source = overrides[comp][v.name], "--param"
            elif v.name in bound:
                value, source = bound[v.name], where.get(v.name, "SSV")
            else:
                value, source = v.start, "start"
            entry = {"name": f"{comp}.{v.name}", "type": v.type, "value": value, "unit": _unit(v),
                     "min": _bound(v, "min"), "max": _bound(v, "max"), "set_in": source, "description": v.description}
            entry["range"] = _range(entry)
            choices = typed[v.name].choices
            if choices:           # an Integer choice: its name, with the code the FMU gets
                code = _choice_code(typed[v.name], value)
                entry.update(value=choices[code] if code is not None else value, code=code, choices=list(choices),
                             range=" | ".join(f"{c} ({k})" for k, c in enumerate(choices)))
            parameters.append(entry)
    unit = units(descriptions)
    connections = [{"from": f"{c.source}.{c.output}", "to": f"{c.target}.{c.input}",
                    "unit": unit.get(f"{c.source}.{c.output}")} for c in system.connections]
    signals = [{"name": n, "unit": unit.get(n)} for n in outputs(descriptions)]
    return {"system": system.name, "file": str(system.archive or system.folder),
            "step": system.step, "start_time": system.start_time, "stop_time": system.stop_time,
            "components": components, "connections": connections, "parameters": parameters, "signals": signals}


def _table(rows: list[list[str]], header: list[str]) -> list[str]:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(header, widths)).rstrip()]
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    return lines


def _choice_code(var: Variable, value: Any) -> int | None:
    """The code of a choice given by its name or its code (:func:`cosim.values.convert`); None for neither."""
    try:
        return convert(var, value)
    except ValueError:
        return None


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


#: A range stated in a variable's description ("a finite number in [0.01, 1] m", "an integer in (0, 10]"),
#: as this project's FMUs give it (pythonfmu 0.7.0 writes no min/max attributes).
_STATED_RANGE = re.compile(r"\bin ([\[(][^\])]*[\])])")


def _range(p: Mapping[str, Any]) -> str:
    """``[min, max]`` from the model description's attributes, else the range its description states."""
    if p["min"] is not None or p["max"] is not None:
        return f"[{'' if p['min'] is None else p['min']}, {'' if p['max'] is None else p['max']}]"
    stated = _STATED_RANGE.search(p.get("description") or "")
    return stated.group(1) if stated else ""


def format_text(info: Mapping[str, Any]) -> str:
    lines = [f"system {info['system']} ({info['file']}): step {info['step']:g} s, "
             f"start {info['start_time']:g} s, stop {info['stop_time']:g} s (upper bound)", "",
             f"components ({len(info['components'])}):"]
    lines += ["  " + x for x in _table([[c["name"], c["model"], f"FMI {c['fmi']}", c["tool"] or "", c["fmu"]]
                                        for c in info["components"]],
                                       ["name", "model", "FMI", "generated by", "FMU"])]
    lines += ["", f"connections ({len(info['connections'])}):"]
    lines += ["  " + x for x in _table([[c["from"], "->", c["to"], c["unit"] or ""] for c in info["connections"]],
                                       ["from", "", "to", "unit"])]
    lines += ["", f"parameters ({len(info['parameters'])}; set in: --param, the parameter set that binds it, "
                  "else the FMU's start value):"]
    lines += ["  " + x for x in _table([[p["name"], _value(p["value"]), p["unit"] or "", p["range"], p["set_in"]]
                                        for p in info["parameters"]],
                                       ["parameter", "value", "unit", "range", "set in"])]
    lines += ["", f"signals recorded by run ({len(info['signals'])}; pick with --signals):"]
    lines += ["  " + x for x in _table([[s["name"], s["unit"] or ""] for s in info["signals"]], ["signal", "unit"])]
    return "\n".join(lines)


def format_json(info: Mapping[str, Any]) -> str:
    return json.dumps(info, indent=2, default=str)


__all__ = ["describe", "format_json", "format_text", "model_descriptions", "outputs", "units"]
