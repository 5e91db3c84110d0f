"""The co-simulation master: fixed communication step, Jacobi or Gauss-Seidel, on fmpy slaves.

Nouns (as in libcosim): a *slave* is one simulation unit, any object of the protocol
:class:`cosim.contract.Slave` (:class:`cosim.slave.FmuSlave`, one FMU through fmpy, or the mock slaves
of the tests), which also states its call contract; *connections* wire an output of one slave to an
input of another; the *algorithm* says in which order values move; the recorder keeps one row per
communication point; :class:`Master` is the execution.

Sampling conventions (t_k = t_0 + k h, k an integer step counter; y = outputs, u = inputs):

* **Jacobi** (default; what libcosim and most engines do): at t_k every slave's outputs are read
  first, then every input is set from them, then every slave steps from t_k. A slave with direct
  feedthrough returns, when read before its inputs are set, the value it computed in its last step,
  so a value crosses one connection per step: the plant applies over [t_k, t_k+1) the torque the
  controller computed at t_k-1 from y_k-1 - one step of delay per connection.
* **Gauss-Seidel**: at t_k the slaves without direct feedthrough (the plant) are read first; then the
  slaves with feedthrough are, in the order of the connections, given their inputs and read; last the
  inputs of the slaves without feedthrough are set, and every slave steps from t_k. The controller's
  torque at t_k is computed from the plant's y_k and applied over [t_k, t_k+1): no delay (the
  convention of a discrete controller in Simulink).

Initialization (both): slaves without feedthrough leave initialization first, then those with
feedthrough in dependency order, each given its inputs from the outputs already computed. So the
values at t_0 are consistent and the first step has no delay under either algorithm.

Feedthrough is read from the model description (:func:`cosim.wiring.feedthrough`); the wiring is
checked by :func:`cosim.wiring.wiring_problems` before anything runs.
"""
from __future__ import annotations

import math
import operator
import time as _time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import interrupts
from .contract import Getter, Setter, Slave

ALGORITHMS = ("jacobi", "gauss-seidel")
TYPES = ("Real", "Integer", "Boolean")
_DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_}


@dataclass(frozen=True)
class Connection:
    """``source.output`` -> ``target.input``."""

    source: str
    output: str
    target: str
    input: str

    def __str__(self):
        return f"{self.source}.{self.output} -> {self.target}.{self.input}"


class ConfigurationError(ValueError):
    """The system cannot be simulated as described (unknown variable, type mismatch, bad step...)."""


def dependency_order(feedthrough: Mapping[str, bool], connections: Sequence[Connection]) -> list[str]:
    """Components without direct feedthrough first, then those with feedthrough, each after every
    component it reads from (the Gauss-Seidel and initialization order); a loop of feedthrough
    components is an algebraic loop and raises :class:`ConfigurationError`."""
    order = [n for n, through in feedthrough.items() if not through]
    pending = [n for n, through in feedthrough.items() if through]
    while pending:
        ready = [n for n in pending if all(c.source in order for c in connections if c.target == n)]
        if not ready:
            raise ConfigurationError(f"algebraic loop between components with direct feedthrough: {', '.join(pending)}")
        order += ready
        pending = [n for n in pending if n not in ready]
    return order


@dataclass
class Result:
    """What a run produced: one row per communication point, and the error that ended it, if any."""

    data: np.ndarray
    error: str | None = None
    failed: str | None = None          # instance name of the slave that failed
    stopped_by: str = "stop time"
    wall_time: float = 0.0             # [s] stepping only (from t_0 to the end), not the initialization
    init_time: float = 0.0             # [s] initialization
    logs: dict[str, list[str]] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return max(len(self.data) - 1, 0)

    def write_csv(self, path) -> None:
        """FMI cross-check CSV: time first, one header row of quoted names, one row per point."""
        write_csv(path, self.data)


def _cell(value) -> str:
    """A CSV cell: Booleans as 0/1, integers as such, reals as the shortest decimal that reads back
    exactly (Python's repr)."""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def write_csv(path, data: np.ndarray) -> None:
    """FMI cross-check CSV of a structured array: quoted header, time first, one row per point."""
    names = data.dtype.names or ()
    columns = [[_cell(v) for v in data[n].tolist()] for n in names]
    with open(path, "w", newline="\n") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in zip(*columns):
            f.write(",".join(row) + "\n")


class _Port:
    """The batched access of one slave for one FMI type: names, a getter and where values go."""

    def __init__(self, slave: Slave, kind: str, outputs: Sequence[str], inputs: Sequence[str]):
        self.kind = kind
        self.outputs = list(outputs)
        self.inputs = list(inputs)
        self.get: Getter | None = slave.getter(kind, self.outputs) if self.outputs else None
        self.set: Setter | None = slave.setter(kind, self.inputs) if self.inputs else None
        self.out_index: list[int] = []      # positions of the outputs in the row
        self.in_index: list[int] = []       # positions in the row of the values for the inputs

    def reader(self):
        """``read(row)``: this port's outputs into ``row`` (a slice assignment: the outputs of a port
        are consecutive columns), or None without outputs."""
        if not self.get:
            return None
        get, index = self.get, self.out_index
        if index == list(range(index[0], index[0] + len(index))):
            where = slice(index[0], index[0] + len(index))

            def read(row):
                row[where] = get()
        else:
            def read(row):
                for i, v in zip(index, get()):
                    row[i] = v
        return read

    def writer(self):
        """``write(row)``: this port's connected inputs from ``row``, or None without inputs."""
        if not self.set:
            return None
        set_, index = self.set, self.in_index
        if len(index) == 1:
            i = index[0]
            return lambda row: set_((row[i],))
        pick = operator.itemgetter(*index)
        return lambda row: set_(pick(row))


def slave_ports(slaves: Mapping[str, Slave], order: Sequence[str], connections: Sequence[Connection]
                ) -> tuple[dict[str, list[_Port]], list[tuple[str, str]]]:
    """The batched access of every slave, and the columns of a row: ``time``, then every output of the
    slaves in ``order`` (by FMI type: Real, Integer, Boolean) as ``slave.output``. Each port's
    ``in_index`` says where in the row the values for its connected inputs are."""
    columns: list[tuple[str, str]] = [("time", "Real")]
    out: dict[str, list[_Port]] = {}
    position: dict[tuple[str, str], int] = {}
    for name in order:
        slave = slaves[name]
        out[name] = []
        for kind in TYPES:
            outputs = [v for v in slave.names("output") if slave.variable(v).type == kind]
            inputs = [c.input for c in connections if c.target == name and slave.variable(c.input).type == kind]
            if not outputs and not inputs:
                continue
            port = _Port(slave, kind, outputs, inputs)
            for v in outputs:
                position[(name, v)] = len(columns)
                port.out_index.append(len(columns))
                columns.append((f"{name}.{v}", kind))
            out[name].append(port)
    source = {(c.target, c.input): (c.source, c.output) for c in connections}
    for name, plist in out.items():
        for port in plist:
            port.in_index = [position[source[(name, v)]] for v in port.inputs]
    return out, columns


def read(plist: Sequence[_Port], row: list) -> None:
    """Every output of one slave's ports into ``row``."""
    for port in plist:
        if port.get:
            values = port.get()
            for i, v in zip(port.out_index, values):
                row[i] = v


def write(plist: Sequence[_Port], row: Sequence) -> None:
    """Every connected input of one slave's ports from ``row``."""
    for port in plist:
        if port.set:
            port.set([row[i] for i in port.in_index])


def records(rows: Sequence[Sequence], columns: Sequence[tuple[str, str]]) -> np.ndarray:
    """The rows as a structured array, one field per (name, FMI type) column."""
    return np.array([tuple(r) for r in rows], dtype=[(n, _DTYPES[kind]) for n, kind in columns])


class Master:
    """A fixed-step co-simulation of connected slaves.

    Parameters
    ----------
    slaves : mapping of instance name -> :class:`cosim.contract.Slave` (instantiated, not yet initialized)
    connections : the wiring; each must join an output to an input of the same FMI type
    step : communication step [s], > 0
    stop_time, start_time : [s]; ``stop_time`` > ``start_time``
    algorithm : "jacobi" or "gauss-seidel"
    parameters : instance name -> {variable: value}, applied before initialization
    stop_when : (instance, Boolean output) ending the run once true (e.g. ("plant", "stopped"))
    progress : called as progress(fraction) about every 2 % of the run
    """

    def __init__(self, slaves: Mapping[str, Slave], connections: Sequence[Connection], step: float,
                 stop_time: float, start_time: float = 0.0, algorithm: str = "jacobi",
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 stop_when: tuple[str, str] | None = None, progress: Callable[[float], None] | None = None):
        if algorithm not in ALGORITHMS:
            raise ConfigurationError(f"algorithm {algorithm!r} is not known; choose one of {', '.join(ALGORITHMS)}")
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ConfigurationError(f"step = {step!r} is not allowed: the communication step must be > 0 s")
        if not (math.isfinite(start_time) and math.isfinite(stop_time) and stop_time > start_time):
            raise ConfigurationError(f"stop time {stop_time!r} must be greater than start time {start_time!r}")
        self.slaves = dict(slaves)
        self.connections = list(connections)
        self.step = float(step)
        self.start_time = float(start_time)
        self.stop_time = float(stop_time)
        self.algorithm = algorithm
        self.parameters = {k: dict(v) for k, v in (parameters or {}).items()}
        self.stop_when = stop_when
        self.progress = progress
        steps = (self.stop_time - self.start_time) / self.step
        self.n_steps = int(round(steps))
        if abs(steps - self.n_steps) > 1e-6:    # rounding would run to another time than asked for
            raise ConfigurationError(
                f"stop time {self.stop_time!r} s is not a whole number of communication steps of "
                f"{self.step!r} s from the start time {self.start_time!r} s (nearest: "
                f"{self.start_time + max(self.n_steps, 1) * self.step:.9g} s)")
        self._check()
        self.order = self._order()

    # -- checks and order -------------------------------------------------------------------------
    def _check(self) -> None:
        from .wiring import wiring_problems

        components = {name: slave.variables for name, slave in self.slaves.items()}
        problems = wiring_problems(components, self.connections, self.parameters, TYPES)
        if self.stop_when:
            instance, name = self.stop_when
            var = components.get(instance, {}).get(name)
            if var is None or var.type != "Boolean" or var.causality != "output":
                problems.append(f"stop condition {instance}.{name} must be a Boolean output")
        if problems:
            raise ConfigurationError("; ".join(problems))

    def _order(self) -> list[str]:
        return dependency_order({n: s.feedthrough for n, s in self.slaves.items()}, self.connections)

    # -- run --------------------------------------------------------------------------------------
    def _ports(self) -> tuple[dict[str, list[_Port]], list[tuple[str, str]]]:
        return slave_ports(self.slaves, self.order, self.connections)

    def _initialize(self, ports, row) -> None:
        for name in self.order:
            slave = self.slaves[name]
            slave.setup(self.start_time, self.stop_time)
            slave.set_values(self.parameters.get(name, {}))
            slave.enter_initialization()
        for name in self.order:
            slave = self.slaves[name]
            if slave.feedthrough:
                write(ports[name], row)
            slave.exit_initialization()
            read(ports[name], row)

    def run(self) -> Result:
        """Initialize, step to the stop time or the stop condition; results up to any failure.

        SIGINT and SIGTERM are held meanwhile (:mod:`cosim.interrupts`): the run stops before the next
        step and raises :class:`cosim.interrupts.Interrupted` with the rows so far as its ``result``
        (``stopped_by`` = "interrupted"); the slaves are left for the caller to close.
        """
        with interrupts.hold():
            result = self._run()
            signum = interrupts.pending()
            if signum is not None:
                result.stopped_by = "interrupted"
                raise interrupts.Interrupted(signum, result)
            return result

    def _run(self) -> Result:
        ports, columns = self._ports()
        row: list[Any] = [0.0] * len(columns)
        rows: list[list[Any]] = []
        stop_name = f"{self.stop_when[0]}.{self.stop_when[1]}" if self.stop_when else ""
        stop_index = columns.index((stop_name, "Boolean")) if stop_name else None
        error = failed = None
        stopped_by = "stop time"
        plain = [n for n in self.order if not self.slaves[n].feedthrough]
        through = [n for n in self.order if self.slaves[n].feedthrough]
        everyone = self.order
        steppers = {name: self.slaves[name].stepper() for name in self.order}

        # the work of one step as flat lists of (instance name, function): no lookups in the loop
        def reads(names):
            return [(n, f) for n in names for f in (p.reader() for p in ports[n]) if f]

        def writes(names):
            return [(n, f) for n in names for f in (p.writer() for p in ports[n]) if f]

        if self.algorithm == "jacobi":
            exchange = reads(everyone)               # then every input is set
            inputs = writes(everyone)
        else:
            exchange = reads(plain) + [(n, f) for name in through
                                       for n, f in writes([name]) + reads([name])]
            inputs = writes(plain)
        first_inputs = writes(everyone)              # k = 0: the values come from the initialization
        steps = [(n, steppers[n]) for n in everyone]
        t0 = self.start_time
        h = self.step
        n_steps = self.n_steps
        wall = _time.perf_counter()
        tick = max(1, self.n_steps // 50)
        progress = self.progress
        pending = interrupts.pending
        k = 0
        current = None
        init_time = 0.0
        try:
            current = "initialization"
            self._initialize(ports, row)
            init_time = _time.perf_counter() - wall
            wall = _time.perf_counter()
            while True:
                if pending() is not None:
                    stopped_by = "interrupted"
                    break
                t = t0 + k * h
                row[0] = t
                if k:  # at k = 0 the values come from the initialization
                    for current, fn in exchange:
                        fn(row)
                rows.append(row[:])
                if stop_index is not None and row[stop_index]:
                    stopped_by = stop_name
                    break
                if k >= n_steps:
                    break
                for current, fn in (inputs if k else first_inputs):
                    fn(row)
                for current, fn in steps:
                    fn(t, h)
                k += 1
                if progress and k % tick == 0:
                    progress(k / n_steps)
        except Exception as exc:   # keep what was computed; say who failed and why
            failed = getattr(exc, "instance", current)
            error = str(exc)
        data = records(rows, columns)
        logs = {n: list(getattr(s, "log", [])) for n, s in self.slaves.items()}
        return Result(data, error, failed, stopped_by if error is None else "error",
                      _time.perf_counter() - wall, init_time, logs)
