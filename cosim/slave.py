"""One FMU instance driven through fmpy: typed parameters by name, batched get/set, captured log.

This is the "slave" of the co-simulation (libcosim's noun): the master talks to FMUs only through it.
Every FMI call's status is checked by fmpy (a status above fmi2Warning raises); :class:`FmuError`
adds which FMU failed, in which call, at which time, and the FMU's own log messages.
"""
from __future__ import annotations

import ctypes
import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from . import archives, interrupts
from .contract import Getter, Setter, Stepper
from .files import unpack_folder
from .fmi_api import api_for
from .values import Variable, convert, variables

#: True once this process has loaded a pythonfmu FMU (see :func:`exit_process`).
_loaded = False


def exit_process(code: int, hard: bool = False) -> None:
    """End the process with ``code``; after FMUs were loaded, without running C++ static destructors.

    The export library's unload destructor can abort a process at exit (docs/PYTHONFMU.md, "An abort
    at process exit"), so streams are flushed and the process leaves with ``os._exit`` once an FMU
    was loaded.
    """
    import os
    import sys

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):     # a closed pipe (``| head -1``) or a closed stream: nothing to add
            try:
                os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
            except (OSError, ValueError):
                pass
    if _loaded or hard:       # hard: the caller loaded FMUs by other means (fmpy directly)
        os._exit(code)
    sys.exit(code)


STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class FmuError(RuntimeError):
    """An FMI call failed: ``status`` is the FMI status name, ``log`` the FMU's messages."""

    def __init__(self, instance: str, call: str, status: str, time: float | None, log: list[str]):
        self.instance, self.call, self.status, self.time, self.log = instance, call, status, time, log
        when = "" if time is None else f" at t = {time:.6g} s"
        why = f": {log[-1]}" if log else ""
        prefix = call[:4] if call.startswith(("fmi2", "fmi3")) else "fmi2"
        super().__init__(f"{instance}: {call} returned {prefix}{status.capitalize()}{when}{why}")


class FmuSlave:
    """An instance of a co-simulation FMU.

    Parameters
    ----------
    path : path of the ``.fmu``
    instance_name : name used in messages and results (e.g. ``plant``)
    echo_log : also print the FMU's log messages
    """

    def __init__(self, path: str | Path, instance_name: str, echo_log: bool = False):
        from fmpy import read_model_description

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"FMU not found: {path}")
        self.path = path
        self.name = instance_name
        self.log: list[str] = []
        self.echo = echo_log
        self.time: float | None = None
        self._alive = False             # instantiated and not yet freed
        self._fatal = False             # an FMI call returned fmi2Fatal: no further call is allowed
        try:
            archives.check_fmu(path)       # a zip bomb or an empty model description, before fmpy reads it
        except archives.ArchiveError as error:
            raise ValueError(f"{instance_name}: {path} is not a valid FMU: {error.reason}") from None
        try:
            self.md = read_model_description(str(path), validate=True)
        except Exception as error:       # a corrupt archive, a broken or invalid modelDescription.xml
            why = " ".join(str(error).split()) or type(error).__name__
            raise ValueError(f"{instance_name}: {path} is not a valid FMU: {why}") from None
        if self.md.coSimulation is None:
            raise ValueError(f"{instance_name}: {path} is not a co-simulation FMU")
        try:
            self.api = api_for(self.md)      # FMI 2.0 or 3.0, decided here once
        except ValueError as error:
            raise ValueError(f"{instance_name}: {path}: {error}") from None
        self.variables: dict[str, Variable] = variables(self.md)
        # an ASCII path whatever the instance name and TMPDIR: pythonfmu cannot load an FMU unpacked
        # under a non-ASCII folder (cosim.files.unpack_folder)
        self._dir = unpack_folder(instance_name)
        try:
            self._load(path, instance_name)
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)     # a failed load leaves no temporary folder
            raise

    def _load(self, path: Path, instance_name: str) -> None:
        try:
            archives.extract(path, self._dir, archives.FMU_LIMITS)    # counted: never beyond the limits
        except (archives.ArchiveError, OSError) as error:
            raise ValueError(f"{instance_name}: {path} cannot be unpacked: {error}") from None

        def record(status: int, text: str) -> None:
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            self.log.append(f"[{label}] {text}")
            if self.echo:
                print(f"[{self.name}] [{label}] {text}")

        try:
            self.fmu = self.api.open(self.md, self._dir, instance_name)
        except Exception as error:       # no binary for this platform, a library that does not load
            raise ValueError(f"{instance_name}: {path}: the FMU's library cannot be loaded: {error}") from None
        global _loaded
        _loaded = True
        self._call(self.api.call("Instantiate"), lambda: self.api.instantiate(self.fmu, record))
        self._alive = True

    # -- errors -----------------------------------------------------------------------------------
    def _fail(self, call: str, status: int, time: float | None) -> None:
        """Raise :class:`FmuError` for an FMI status above fmi2Warning; after fmi2Fatal the instance is
        marked so that :meth:`close` never calls it again."""
        known = 0 <= status < len(STATUS)
        if status == 4 or not known:     # fmi2Fatal, or a status FMI does not define: treated as fatal
            self._fatal = True
        raise FmuError(self.name, call, STATUS[status] if known else "fatal", time, self.log)

    def _call(self, call: str, fn):
        from fmpy.fmi1 import FMICallException

        try:
            with interrupts.hold():      # a Ctrl-C waits until the call has returned
                return fn()
        except FMICallException as error:
            status = error.status
        except Exception as error:
            raise FmuError(self.name, call, "error", self.time, self.log + [str(error)]) from None
        self._fail(call, status, self.time)

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            known = ", ".join(sorted(self.variables))
            raise KeyError(f"{self.name} has no variable {name!r}; known: {known}") from None

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]

    # -- life cycle -------------------------------------------------------------------------------
    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name, each converted to its FMI type (one call per type)."""
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            var = self.variable(name)
            vrs, vals = by_type.setdefault(var.type, ([], []))
            vrs.append(var.vr)
            vals.append(convert(var, value))
        for kind, (vrs, vals) in by_type.items():
            self._call(self.api.call("Set", kind), lambda: self.api.set(self.fmu, kind, vrs, vals))

    def get_values(self, names: Iterable[str]) -> dict[str, Any]:
        out = {}
        for name in names:
            var = self.variable(name)
            read = lambda: self.api.get(self.fmu, var.type, [var.vr])  # noqa: E731
            out[name] = self._call(self.api.call("Get", var.type), read)[0]
        return out

    def setup(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        self.time = start_time
        self._call(self.api.call("SetupExperiment"), lambda: self.api.setup(self.fmu, start_time, stop_time))

    def enter_initialization(self) -> None:
        self._call(self.api.call("EnterInitializationMode"), lambda: self.api.enter_initialization(self.fmu))

    def exit_initialization(self) -> None:
        self._call(self.api.call("ExitInitializationMode"), self.fmu.exitInitializationMode)

    def initialize(self, parameters: dict[str, Any] | None = None, start_time: float = 0.0,
                   stop_time: float | None = None) -> None:
        """setupExperiment, parameters, enter and exit initialization mode."""
        self.setup(start_time, stop_time)
        self.set_values(parameters or {})
        self.enter_initialization()
        self.exit_initialization()

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self._call(self.api.call("DoStep"),
                   lambda: self.fmu.doStep(currentCommunicationPoint=time, communicationStepSize=step))

    def reset(self) -> None:
        """fmi2Reset: the instance back to its state right after fmi2Instantiate (every variable at its
        start value), its log emptied, ready for ``setup`` again; used to reuse one instance for many
        runs (``cosim.sweep``). Not allowed after fmi2Fatal (FmuError)."""
        if self._fatal or not self._alive:
            raise FmuError(self.name, self.api.call("Reset"), "fatal" if self._fatal else "error",
                           self.time, ["the instance cannot be reset"])
        self._call(self.api.call("Reset"), self.fmu.reset)
        self.log.clear()
        self.time = None

    def close(self) -> None:
        """Terminate and free the instance (errors while closing are ignored: nothing is left to save)."""
        if self._alive:
            self._alive = False
            # after Fatal no FMI function may be called (FMI 2.0, section 2.1.3): the instance is left
            # allocated (docs/PYTHONFMU.md, "An exception makes the instance unusable, ...")
            calls = () if self._fatal else (self.fmu.terminate, self.fmu.freeInstance)
            with interrupts.hold():
                for fn in calls:
                    try:
                        fn()
                    except Exception:
                        pass
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def feedthrough(self) -> bool:
        """True when an output depends directly on an input (:func:`cosim.wiring.feedthrough`)."""
        from .wiring import feedthrough

        return feedthrough(self.md)

    # -- fast batched access (the master's per-step calls) ------------------------------------------
    def getter(self, kind: str, names: Sequence[str]) -> Getter:
        """A function returning the ``kind`` (Real, Integer, Boolean) variables ``names`` as a list,
        with one fmi2Get<kind> call."""
        return self._batch("Get", kind, names)

    def setter(self, kind: str, names: Sequence[str]) -> Setter:
        """A function setting the ``kind`` variables ``names`` from a sequence, with one fmi2Set<kind> call."""
        return self._batch("Set", kind, names)

    def _batch(self, direction: str, kind: str, names: Sequence[str]) -> Any:
        """One FMI call per use, straight to the shared library (fmpy's wrapper costs ~6 us a call;
        :meth:`cosim.fmi_api.FmiApi.batch`); the status is checked here as fmpy would: above Warning
        raises :class:`FmuError`."""
        fn, args, values = self.api.batch(self.fmu, direction, kind, [self.variable(n).vr for n in names])
        name = self.api.call(direction, kind)

        def fail(status):
            self._fail(name, status, self.time)

        if direction == "Get":
            def get():
                status = fn(*args)
                if status > 1:
                    fail(status)
                return values[:]
            return get

        def set_(vals):
            values[:] = vals
            status = fn(*args)
            if status > 1:
                fail(status)
        return set_

    def stepper(self) -> Stepper:
        """``do_step(time, step)`` straight to the library's DoStep (status checked as in :meth:`_batch`)."""
        fn, component, tail = self.api.stepper(self.fmu)
        name = self.api.call("DoStep")
        double = ctypes.c_double

        def do_step(time, step):
            self.time = time
            status = fn(component, double(time), double(step), *tail)
            if status > 1:
                self._fail(name, status, time)
        return do_step
