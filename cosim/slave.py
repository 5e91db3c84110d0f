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

from . import interrupts
from .contract import Getter, Setter, Stepper
from .files import unpack_folder
from .values import Variable, convert, variables

#: True once this process has loaded a pythonfmu FMU (see :func:`exit_process`).
_loaded = False


def exit_process(code: int) -> None:
    """End the process with ``code``; after FMUs were loaded, without running C++ static destructors.

    pythonfmu 0.7.0's library-unload destructor touches its static interpreter state after the C++
    runtime has freed it, which aborts the process at exit now and then ("corrupted double-linked
    list", SIGABRT) although all work is done. So streams are flushed and the process leaves with
    ``os._exit`` once an FMU was loaded.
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
    if _loaded:
        os._exit(code)
    sys.exit(code)


_CTYPES = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class FmuError(RuntimeError):
    """An FMI call failed: ``status`` is the FMI status name, ``log`` the FMU's messages."""

    def __init__(self, instance: str, call: str, status: str, time: float | None, log: list[str]):
        self.instance, self.call, self.status, self.time, self.log = instance, call, status, time, log
        when = "" if time is None else f" at t = {time:.6g} s"
        why = f": {log[-1]}" if log else ""
        super().__init__(f"{instance}: {call} returned fmi2{status.capitalize()}{when}{why}")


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
            self.md = read_model_description(str(path), validate=True)
        except Exception as error:       # a corrupt archive, a broken or invalid modelDescription.xml
            why = " ".join(str(error).split()) or type(error).__name__
            raise ValueError(f"{instance_name}: {path} is not a valid FMU: {why}") from None
        if self.md.coSimulation is None:
            raise ValueError(f"{instance_name}: {path} is not a co-simulation FMU")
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
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks

        try:
            extract(str(path), self._dir)
        except Exception as error:
            raise ValueError(f"{instance_name}: {path} cannot be unpacked: {error}") from None

        def logger(_env, _name, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            self.log.append(f"[{label}] {text}")
            if self.echo:
                print(f"[{self.name}] [{label}] {text}")

        self._logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        except Exception as error:       # no binary for this platform, a library that does not load
            raise ValueError(f"{instance_name}: {path}: the FMU's library cannot be loaded: {error}") from None
        global _loaded
        _loaded = True
        self._call("fmi2Instantiate", lambda: self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True))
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
            setter = getattr(self.fmu, f"set{kind}")
            self._call(f"fmi2Set{kind}", lambda: setter(vrs, vals))

    def get_values(self, names: Iterable[str]) -> dict[str, Any]:
        out = {}
        for name in names:
            var = self.variable(name)
            getter = getattr(self.fmu, f"get{var.type}")
            out[name] = self._call(f"fmi2Get{var.type}", lambda: getter([var.vr]))[0]
        return out

    def setup(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        self.time = start_time
        self._call("fmi2SetupExperiment", lambda: self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time))

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)

    def initialize(self, parameters: dict[str, Any] | None = None, start_time: float = 0.0,
                   stop_time: float | None = None) -> None:
        """setupExperiment, parameters, enter and exit initialization mode."""
        self.setup(start_time, stop_time)
        self.set_values(parameters or {})
        self.enter_initialization()
        self.exit_initialization()

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self._call("fmi2DoStep", lambda: self.fmu.doStep(currentCommunicationPoint=time, communicationStepSize=step))

    def reset(self) -> None:
        """fmi2Reset: the instance back to its state right after fmi2Instantiate (every variable at its
        start value), its log emptied, ready for ``setup`` again; used to reuse one instance for many
        runs (``cosim.sweep``). Not allowed after fmi2Fatal (FmuError)."""
        if self._fatal or not self._alive:
            raise FmuError(self.name, "fmi2Reset", "fatal" if self._fatal else "error",
                           self.time, ["the instance cannot be reset"])
        self._call("fmi2Reset", self.fmu.reset)
        self.log.clear()
        self.time = None

    def close(self) -> None:
        """Terminate and free the instance (errors while closing are ignored: nothing is left to save)."""
        if self._alive:
            self._alive = False
            # after fmi2Fatal no FMI function may be called (FMI 2.0, section 2.1.3): the instance is
            # left allocated (pythonfmu 0.7.0 corrupts the interpreter if it is freed then)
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
        return self._batch(f"Get{kind}", names, _CTYPES[kind])

    def setter(self, kind: str, names: Sequence[str]) -> Setter:
        """A function setting the ``kind`` variables ``names`` from a sequence, with one fmi2Set<kind> call."""
        return self._batch(f"Set{kind}", names, _CTYPES[kind])

    def _batch(self, kind: str, names: Sequence[str], ctype) -> Any:
        """One FMI call per use, straight to the shared library (fmpy's wrapper costs ~6 us a call);
        the status is checked here as fmpy would: above fmi2Warning raises :class:`FmuError`.

        The call goes through a function pointer of its own without ``argtypes``, every argument
        already a ctypes object of the C type (component pointer, value-reference and value arrays,
        ``size_t`` count): ctypes then converts nothing per call (0.2-0.3 us less per call than with
        ``argtypes``). fmpy's own function object of the library is left as fmpy set it up."""
        vrs = [self.variable(n).vr for n in names]
        n = len(vrs)
        vr_array = (ctypes.c_uint * n)(*vrs)
        values = (ctype * n)()
        fn = ctypes.cast(getattr(self.fmu.dll, f"fmi2{kind}"), ctypes.CFUNCTYPE(ctypes.c_int))
        fn.argtypes = None  # type: ignore[assignment]  # ctypes: None turns argument checks off
        component = ctypes.c_void_p(self.fmu.component)
        count = ctypes.c_size_t(n)
        name = f"fmi2{kind}"

        def fail(status):
            self._fail(name, status, self.time)

        if kind.startswith("Get"):
            def get():
                status = fn(component, vr_array, count, values)
                if status > 1:
                    fail(status)
                return values[:]
            return get

        def set_(vals):
            values[:] = vals
            status = fn(component, vr_array, count, values)
            if status > 1:
                fail(status)
        return set_

    def stepper(self) -> Stepper:
        """``do_step(time, step)`` straight to fmi2DoStep (status checked as in :meth:`_batch`)."""
        fn = self.fmu.dll.fmi2DoStep
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        component = self.fmu.component

        def do_step(time, step):
            self.time = time
            status = fn(component, time, step, 1)
            if status > 1:
                self._fail("fmi2DoStep", status, time)
        return do_step

