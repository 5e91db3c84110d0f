"""The call contract between the master and a slave, as types: what any slave must offer.

A *slave* is one simulation unit the master steps (libcosim's noun): :class:`cosim.slave.FmuSlave`
(one FMU through fmpy) and the mock slaves of ``tests/unit/test_master.py`` conform to :class:`Slave`;
mypy checks it (``tests/unit/test_types.py``). The master calls, per slave:

``variables`` / ``variable`` / ``names`` and ``feedthrough`` (to wire and order the system), then
``setup`` -> ``set_values`` (parameters) -> ``enter_initialization`` -> ``exit_initialization``, then,
every step, the functions made once by ``getter``/``setter`` (one batched call per FMI type) and
``stepper``; the caller of the master finally calls ``close``.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol, Sequence

__all__ = ["VariableInfo", "Slave", "Getter", "Setter", "Stepper"]

#: ``get()`` -> the current values of a batch of outputs, in the order asked for.
Getter = Callable[[], list[Any]]
#: ``set(values)`` sets a batch of inputs in the order asked for.
Setter = Callable[[Sequence[Any]], None]
#: ``step(time, step)``: one communication step from ``time`` [s] of length ``step`` [s].
Stepper = Callable[[float, float], None]


class VariableInfo(Protocol):
    """What the master reads of a variable (:class:`cosim.values.Variable` has it)."""

    @property
    def name(self) -> str: ...

    @property
    def type(self) -> str:
        """FMI 2.0 type name: Real, Integer, Boolean or String."""

    @property
    def causality(self) -> str: ...


class Slave(Protocol):
    """A simulation unit the master can wire, initialize and step (see the module docstring)."""

    @property
    def variables(self) -> Mapping[str, VariableInfo]: ...

    @property
    def feedthrough(self) -> bool:
        """True when an output depends directly on an input (the Gauss-Seidel order needs it)."""

    @property
    def log(self) -> Sequence[str]:
        """The slave's log messages so far (kept in the result)."""

    def variable(self, name: str) -> VariableInfo:
        """The variable ``name`` (KeyError naming the known ones)."""

    def names(self, causality: str) -> list[str]:
        """Names of the variables of ``causality`` ("input", "output", "parameter")."""

    def setup(self, start_time: float, stop_time: float | None) -> None: ...

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name (parameters before initialization)."""

    def enter_initialization(self) -> None: ...

    def exit_initialization(self) -> None: ...

    def getter(self, kind: str, names: Sequence[str]) -> Getter:
        """A function reading the ``kind`` (Real, Integer, Boolean) variables ``names`` in one call."""

    def setter(self, kind: str, names: Sequence[str]) -> Setter:
        """A function setting the ``kind`` variables ``names`` in one call."""

    def stepper(self) -> Stepper:
        """The function that makes one communication step."""

    def close(self) -> None: ...
