"""Our FMUs driven through fmpy in libcosim 0.11.2's order of FMI calls: the explanation of every
difference between libcosim (:mod:`cosim.engines.libcosim`) and our master (:mod:`cosim.master`).

What libcosim does differently from our master (its source: ``fixed_step_algorithm.cpp``,
``slave_simulator.cpp``, ``time.hpp``). This module (:func:`simulate_libcosim_order`) repeats these
calls on our FMUs through fmpy and reproduces libcosim bit for bit (max |difference| 0.0, same rows,
all eight systems run to standstill), so libcosim computes nothing else than our FMUs do and these are the only causes:

1. Initialization. libcosim sets the SSV values, enters initialization mode in every slave, runs N = 3
   (the number of slaves) rounds of "give each slave the values transferred after the last round, read
   its outputs", then gives the inputs again, exits initialization in every slave and reads. Our master
   exits the plant first and gives each component with feedthrough its sources' t_0 outputs. Both give
   the same t_0 values provided an FMU's outputs in initialization mode follow its parameters and inputs.
   Until commit 14e6cda they did not (the core was built from the parameters only when leaving
   initialization): the controller then left initialization with the plant's default outputs
   (noise_power 0) and, in the velocity systems, the reference's default-mode slip_ref 0.2; measured
   differences up to 4.9 N.m in the torque (smc-velocity, abs_active flipping at 1.27 s). Since 14e6cda
   (core built on entering initialization) the controller's and reference's t_0 outputs agree exactly.
2. The plant's t_0 row. libcosim sets plant.brake_torque during initialization to the controller's t_0
   torque u_0, and the plant builds its t_0 outputs with that input, so its t_0 brake_torque_applied
   (= u_0) and normal_force differ from our master's, which leaves the input at its start value 0 (the
   convention of cosim.master and cosim.engines.core_loop: the t_0 outputs are those of TB = 0). Only those two
   t_0 cells; the state is the same. Fixed in fmus/: ``RigSlave.make_core`` ignores the input (TB = 0 at t_0).
3. The clock. libcosim counts integer nanoseconds and gives each FMU t_k = k h_ns / 1e9 and the step
   t_(k+1) - t_k, computed in doubles, which differs from h = 1e-3 in the last bits. The plant integrates
   with that step; the loop amplifies the 1e-16 relative difference to at most 4.6e-9 (GPID), 1.7e-9
   (PID) and 4.1e-13 (SMC/GSMC) over full runs. Fixed in fmus/: the plant takes a step that is a whole
   number of nanoseconds up to double rounding (1e-3 ns) as that number: exactly h for cosim.master
   (which passes h), for libcosim and for fmpy.simulate_fmu (which also passes (n+1) h - n h), so the
   plant's trajectory no longer depends on how a host adds up time.

With fixes 2 and 3, libcosim and our master agree exactly (0.0) in every signal of all eight systems
run to standstill (tests/external/test_libcosim.py).

Stepping itself is the same Jacobi: in a step every slave (in parallel, on libcosim's thread pool) is
given the values transferred after the previous step, steps and is read; then every connection is
transferred. A feedthrough component (controller, reference) is read right after its own step and so
returns what it computed from the inputs it stepped with - what our master reads at the next point.
"""
from __future__ import annotations

from typing import Any

from .. import scenario
from ..master import Result, dependency_order, read, records, slave_ports, write


def simulate_libcosim_order(system, stop_time: float | None = None,
                            stop_when: tuple[str, str] | None = scenario.STOP_WHEN,
                            clock: str = "libcosim") -> Result:
    """Our FMUs, driven through fmpy (:class:`cosim.slave.FmuSlave`) in exactly libcosim 0.11.2's order of
    FMI calls (``fixed_step_algorithm::initialize``/``do_step``, ``slave_simulator``): the evidence that
    libcosim computes nothing else than our FMUs do, and that any difference to our master comes from
    this order (the initialization; the stepping is the same Jacobi).

    Every slave: parameters, setup, enter initialization, read outputs. Then N rounds (N = number of
    slaves): every slave is given the inputs transferred after the previous round (none in the first)
    and read, then every connection is transferred. Then every slave is given its inputs, leaves
    initialization and is read (the t_0 row); transfer. Each step: every slave is given its inputs,
    steps, is read; transfer. ``system`` is a :class:`cosim.ssp.SystemDescription`.

    ``clock``: "libcosim" gives each FMU the times libcosim gives (t_k = k h_ns / 1e9 and the step
    t_(k+1) - t_k, in doubles, which differs from h in the last bits); "master" gives t_0 + k h and h,
    as our master does.
    """
    if clock not in ("libcosim", "master"):
        raise ValueError(f"clock {clock!r}: choose 'libcosim' or 'master'")
    from ..slave import FmuSlave

    stop = float(stop_time if stop_time is not None else system.stop_time)
    slaves: dict[str, FmuSlave] = {}
    run = None
    try:
        for name, fmu in system.components.items():
            slaves[name] = FmuSlave(fmu, name)
        run = _Run(system, slaves, stop_when)
        run.initialize(stop)
        run.step(stop, clock)
    except Exception as exc:
        run = run or _Run.empty()
        run.error, run.failed = str(exc), getattr(exc, "instance", None)
    finally:
        for s in slaves.values():
            s.close()
    return Result(records(run.rows, run.columns), run.error, run.failed,
                  run.stopped_by if run.error is None else "error")


class _Run:
    """The state of one run in libcosim's order: the ports of every slave (as our master's), the row
    read last and the values transferred last (``pending``; None before the first transfer)."""

    def __init__(self, system, slaves, stop_when):
        self.system, self.slaves = system, slaves
        self.order = dependency_order({n: s.feedthrough for n, s in slaves.items()}, system.connections)
        self.ports, self.columns = slave_ports(slaves, self.order, system.connections)
        names = [c for c, _ in self.columns]
        if stop_when and f"{stop_when[0]}.{stop_when[1]}" not in names:
            stop_when = None
        self.stop_key = f"{stop_when[0]}.{stop_when[1]}" if stop_when else ""
        self.stop_index = names.index(self.stop_key) if self.stop_key else None
        self.row: list[Any] = [0.0] * len(self.columns)
        self.pending: list[Any] | None = None
        self.rows: list[list[Any]] = []
        self.error = self.failed = None
        self.stopped_by = "stop time"

    @classmethod
    def empty(cls) -> "_Run":
        """A run that failed before its slaves were wired: no rows, only the time column."""
        run = cls.__new__(cls)
        run.rows, run.columns, run.stopped_by = [], [("time", "Real")], "error"
        return run

    def give(self, name: str) -> None:
        if self.pending is not None:
            write(self.ports[name], self.pending)

    def initialize(self, stop: float) -> None:
        system = self.system
        for name in self.order:
            s = self.slaves[name]
            s.set_values(system.parameters.get(name, {}))
            s.setup(system.start_time, stop)
            s.enter_initialization()
            read(self.ports[name], self.row)
        for _ in range(len(self.slaves)):
            for name in self.order:
                self.give(name)
                read(self.ports[name], self.row)
            self.pending = list(self.row)
        for name in self.order:
            self.give(name)
            self.slaves[name].exit_initialization()
            read(self.ports[name], self.row)
        self.pending = list(self.row)

    def step(self, stop: float, clock: str) -> None:
        system = self.system
        h = system.step
        h_ns, t0_ns = int(round(h * 1e9)), int(round(system.start_time * 1e9))
        n_steps = int(round((stop - system.start_time) / h))
        steppers = {n: self.slaves[n].stepper() for n in self.order}
        k = 0
        while True:
            self.row[0] = system.start_time + k * h
            self.rows.append(list(self.row))
            if self.stop_index is not None and self.row[self.stop_index]:
                self.stopped_by = self.stop_key
                break
            if k >= n_steps:
                break
            # libcosim's clock counts integer nanoseconds; an FMU is given t_k = k h_ns / 1e9 and the step
            # t_(k+1) - t_k, both as doubles (libcosim's time.hpp: to_double_time_point, to_double_duration)
            if clock == "libcosim":
                t = (t0_ns + k * h_ns) / 1e9
                dt = (t0_ns + (k + 1) * h_ns) / 1e9 - t
            else:
                t, dt = system.start_time + k * h, h
            for name in self.order:
                self.give(name)
                steppers[name](t, dt)
                read(self.ports[name], self.row)
            self.pending = list(self.row)
            k += 1
