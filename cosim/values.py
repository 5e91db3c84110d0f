"""FMU variables and their values: one rule for turning a user's value into a variable's FMI type.

The master, the CLI, the SSP reader, the sweep planner and ``validate`` all convert through
:func:`convert`, so a value accepted in one place is accepted everywhere, with the same message when
it is not.

A choice of this project's FMUs (``plant.road``, ``reference.mode``, a road profile's surfaces) is an
FMI Integer; :func:`variables` gives its :class:`Variable` the readable names of its codes from the
FMU's parameter table (:func:`cosim.registry.parameter_tables`, the one place they live), so that
``road = ice`` and ``road = 3`` convert alike.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Variable", "INT_MIN", "INT_MAX", "convert", "to_integer", "variables"]


@dataclass(frozen=True)
class Variable:
    """One variable of an FMU's model description (FMI 2.0 type names)."""

    name: str
    vr: int
    type: str            # Real, Integer, Boolean, String
    causality: str
    variability: str
    unit: str | None
    start: Any
    #: the names of an Integer choice's codes 0, 1, ... (empty: a plain Integer, or not an Integer)
    choices: tuple[str, ...] = ()


def variables(model_description: Any) -> dict[str, Variable]:
    """Name -> :class:`Variable` of every variable of an fmpy model description, FMI 2.0 or 3.0, its
    type in FMI 2.0 words (:data:`cosim.fmi_api.TYPE_NAMES`); the Integer choices of this project's
    FMUs (by model identifier) carry the names of their codes."""
    from .fmi_api import TYPE_NAMES
    from .registry import parameter_tables

    cs = model_description.coSimulation
    table = parameter_tables().get(cs.modelIdentifier, {}) if cs is not None else {}
    out = {}
    for v in model_description.modelVariables:
        p = table.get(v.name)
        kind = TYPE_NAMES.get(v.type, v.type)
        choices = tuple(p.choices) if p is not None and p.kind == "choice" and kind == "Integer" else ()
        unit = getattr(v, "unit", None) or (v.declaredType.unit if v.declaredType else None)
        out[v.name] = Variable(v.name, v.valueReference, kind, v.causality, v.variability, unit, v.start, choices)
    return out


#: The range of fmi2Integer (a C int): larger values would wrap modulo 2**32 in the FMU.
INT_MIN, INT_MAX = -2**31, 2**31 - 1


def to_integer(value: Any) -> int:
    """``value`` as an exact int (ValueError, TypeError or OverflowError if it is not a whole number)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lstrip("+-").isdigit():
        return int(value)                 # exact: float() would round integers beyond 2**53
    number = float(value)
    if number != int(number):
        raise ValueError
    return int(number)


def convert(var: Variable, value: Any) -> Any:
    """``value`` as the Python value of ``var``'s FMI type, or ValueError naming the variable."""
    try:
        if var.type == "Real":
            return float(value)
        if var.type == "Integer":
            if var.choices and isinstance(value, str) and value.strip() in var.choices:
                return var.choices.index(value.strip())
            number = to_integer(value)
        elif var.type == "Boolean":
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                return value.lower() in ("true", "1")
            return bool(value)
        else:
            return str(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{var.name} = {value!r} is not " + (_named(var) if var.choices else
                         f"a valid {var.type} value")) from None
    if var.choices and not 0 <= number < len(var.choices):
        raise ValueError(f"{var.name} = {value!r} is not " + _named(var))
    if not INT_MIN <= number <= INT_MAX:
        raise ValueError(f"{var.name} = {value!r} is out of range: an FMI 2.0 Integer is 32-bit, "
                         f"in [{INT_MIN}, {INT_MAX}]")
    return number


def _named(var: Variable) -> str:
    return "allowed: must be one of " + ", ".join(f"{c!r} ({i})" for i, c in enumerate(var.choices))
