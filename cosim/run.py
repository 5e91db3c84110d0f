"""Run a system (an SSP description) through the master with real FMUs."""
from __future__ import annotations

from typing import Any, Callable, Mapping

from . import interrupts, scenario
from .master import Master, Result
from .slave import FmuSlave
from .ssp import SystemDescription
from .values import convert


def merge(base: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Mapping[str, Any]] | None
          ) -> dict[str, dict[str, Any]]:
    """Parameters per component: ``base`` with ``overrides`` on top."""
    out = {k: dict(v) for k, v in base.items()}
    for comp, values in (overrides or {}).items():
        out.setdefault(comp, {}).update(values)
    return out


def _check_values(slaves: Mapping[str, FmuSlave], values: Mapping[str, Mapping[str, Any]]) -> None:
    """Every value convertible to its variable's FMI type, before anything runs (ValueError naming
    ``component.variable``); unknown names are left to the master's checks."""
    for comp, items in values.items():
        slave = slaves.get(comp)
        for name, value in items.items():
            if slave is not None and name in slave.variables:
                var = slave.variables[name]
                try:
                    convert(var, value)
                except ValueError as error:   # names the variable: "<name> = <value> is ..."
                    raise ValueError(f"parameter {comp}.{error}") from None


def simulate(system: SystemDescription, algorithm: str = "jacobi",
             parameters: Mapping[str, Mapping[str, Any]] | None = None, stop_time: float | None = None,
             step: float | None = None, progress: Callable[[float], None] | None = None,
             stop_when: tuple[str, str] | None = scenario.STOP_WHEN) -> Result:
    """Co-simulate ``system`` with its parameter sets plus ``parameters`` (component -> values).

    Stops when ``stop_when`` (default: the car at rest) becomes true, or at ``stop_time``. A SIGINT or
    SIGTERM meanwhile stops the run between two steps: the FMUs are freed, then
    :class:`cosim.interrupts.Interrupted` is raised with the rows so far as its ``result``.
    """
    with interrupts.hold():      # a signal ends the run between steps; the FMUs are freed first
        return _simulate(system, algorithm, parameters, stop_time, step, progress, stop_when)


def _simulate(system, algorithm, parameters, stop_time, step, progress, stop_when) -> Result:
    slaves: dict[str, FmuSlave] = {}
    try:
        for name, path in system.components.items():
            signum = interrupts.pending()
            if signum is not None:
                raise interrupts.Interrupted(signum)
            try:
                slaves[name] = FmuSlave(path, name)
            except ValueError as error:     # name the archive member, not the temporary folder
                raise ValueError(str(error).replace(str(path), system.describe(path))) from None
        return run_slaves(slaves, system, algorithm, parameters, stop_time, step, progress, stop_when)
    finally:
        for slave in slaves.values():
            slave.close()


def run_slaves(slaves: Mapping[str, FmuSlave], system: SystemDescription, algorithm: str = "jacobi",
               parameters: Mapping[str, Mapping[str, Any]] | None = None, stop_time: float | None = None,
               step: float | None = None, progress: Callable[[float], None] | None = None,
               stop_when: tuple[str, str] | None = scenario.STOP_WHEN) -> Result:
    """:func:`simulate` on slaves that already exist (instantiated, or reset with
    :meth:`cosim.slave.FmuSlave.reset`), one per component of ``system``; they are left open (a
    sweep reuses them for its next run)."""
    if stop_when and (stop_when[0] not in slaves or stop_when[1] not in slaves[stop_when[0]].variables):
        stop_when = None
    values = merge(system.parameters, parameters)
    _check_values(slaves, values)
    master = Master(slaves, system.connections, step or system.step,
                    stop_time if stop_time is not None else system.stop_time, system.start_time,
                    algorithm, values, stop_when, progress)
    return master.run()
