"""The FMI calls of a slave, for FMI 2.0 and FMI 3.0: one small class per version over fmpy's ``FMU2Slave``
and ``FMU3Slave``, chosen once from the model description (:func:`api_for`).

:class:`cosim.slave.FmuSlave` talks FMI 2.0 type names (Real, Integer, Boolean, String) whatever the
FMU's version: an FMI 3.0 FMU's Float64 is a Real and its Int32 an Integer here (``Variable.type``), so
the master, the SSP reader and ``validate`` see one vocabulary. What differs between the versions lives
here: how an instance is made and logs, how initialization gets the start time (FMI 3.0 has no
SetupExperiment), the C types of the batched calls (fmi3Boolean is a C ``bool``, and FMI 3.0 get/set
take the number of values too) and the step's output arguments.
"""
from __future__ import annotations

import ctypes
from typing import Any, Callable

__all__ = ["FmiApi", "Fmi2Api", "Fmi3Api", "api_for", "TYPE_NAMES"]

#: FMI 3.0 type -> the FMI 2.0 name used throughout cosim.
TYPE_NAMES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}

#: record(status, text): what an FMU's log message becomes.
Recorder = Callable[[int, str], None]


class FmiApi:
    """The calls one version makes; ``prefix`` names its functions (``fmi2``, ``fmi3``)."""

    version = 0
    prefix = ""
    #: FMI 2.0 type name -> (this version's type name, ctypes type of one value)
    KINDS: dict[str, tuple[str, Any]] = {}

    def __init__(self) -> None:
        self.start_time = 0.0
        self.stop_time: float | None = None
        self._keep: list[Any] = []       # ctypes callbacks that must outlive the instance

    def call(self, function: str, kind: str | None = None) -> str:
        """The C name of ``function`` (``GetReal`` in FMI 2.0 words) in this version."""
        if kind is not None:
            return f"{self.prefix}{function}{self.KINDS[kind][0]}"
        return f"{self.prefix}{function}"

    def open(self, md, folder: str, name: str):
        raise NotImplementedError

    def instantiate(self, fmu, record: Recorder) -> None:
        raise NotImplementedError

    def setup(self, fmu, start_time: float, stop_time: float | None) -> None:
        self.start_time, self.stop_time = start_time, stop_time

    def enter_initialization(self, fmu) -> None:
        raise NotImplementedError

    def get(self, fmu, kind: str, vrs: list[int]) -> list[Any]:
        return getattr(fmu, f"get{self.KINDS[kind][0]}")(vrs)

    def set(self, fmu, kind: str, vrs: list[int], values: list[Any]) -> None:
        getattr(fmu, f"set{self.KINDS[kind][0]}")(vrs, values)

    def batch(self, fmu, direction: str, kind: str, vrs: list[int]) -> tuple[Any, tuple, Any]:
        """(fn, args, values): ``fn(*args)`` makes one ``Get``/``Set`` call (``direction``) of the
        variables ``vrs`` of ``kind`` straight through the library, on the ctypes array ``values``, and
        returns its status. The function pointer has no ``argtypes``: every argument is already a
        ctypes object of the C type, so ctypes converts nothing per call (0.2-0.3 us less per call).
        fmpy's own function object of the library is left as fmpy set it up."""
        n = len(vrs)
        vr_array = (ctypes.c_uint * n)(*vrs)
        values = (self.KINDS[kind][1] * n)()
        fn = self._raw(fmu, self.call(direction, kind))
        return fn, (ctypes.c_void_p(fmu.component), vr_array, ctypes.c_size_t(n), values, *self._counts(n)), values

    def _counts(self, n: int) -> tuple:
        return ()

    def stepper(self, fmu) -> tuple[Any, Any, tuple]:
        """(fn, component, tail): ``fn(component, c_double(time), c_double(step), *tail)`` is the library's
        DoStep, through a function pointer without ``argtypes`` like :meth:`batch` (measured: 0.4 us less
        per FMI 2.0 step, 1.3 us less per FMI 3.0 step, whose four output pointers ctypes would check)."""
        raise NotImplementedError

    @staticmethod
    def _raw(fmu, name: str):
        fn = ctypes.cast(getattr(fmu.dll, name), ctypes.CFUNCTYPE(ctypes.c_int))
        fn.argtypes = None  # type: ignore[assignment]  # ctypes: None turns argument checks off
        return fn


class Fmi2Api(FmiApi):
    version = 2
    prefix = "fmi2"
    KINDS = {"Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
             "Boolean": ("Boolean", ctypes.c_int), "String": ("String", ctypes.c_char_p)}

    def open(self, md, folder: str, name: str):
        from fmpy.fmi2 import FMU2Slave

        return FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                         instanceName=name)

    def instantiate(self, fmu, record: Recorder) -> None:
        from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        def logger(_env, _name, status, _category, message):
            record(status, message.decode("utf-8", "replace") if message else "")

        callback = fmi2CallbackLoggerTYPE(logger)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = callback
        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        self._keep = [callback, callbacks]
        fmu.instantiate(callbacks=callbacks, loggingOn=True)

    def setup(self, fmu, start_time: float, stop_time: float | None) -> None:
        super().setup(fmu, start_time, stop_time)
        fmu.setupExperiment(startTime=start_time, stopTime=stop_time)

    def enter_initialization(self, fmu) -> None:
        fmu.enterInitializationMode()

    def stepper(self, fmu) -> tuple[Any, Any, tuple]:
        return self._raw(fmu, "fmi2DoStep"), ctypes.c_void_p(fmu.component), (ctypes.c_int(1),)


class Fmi3Api(FmiApi):
    version = 3
    prefix = "fmi3"
    KINDS = {"Real": ("Float64", ctypes.c_double), "Integer": ("Int32", ctypes.c_int32),
             "Boolean": ("Boolean", ctypes.c_bool), "String": ("String", ctypes.c_char_p)}

    def call(self, function: str, kind: str | None = None) -> str:
        return super().call("InstantiateCoSimulation" if function == "Instantiate" else function, kind)

    def open(self, md, folder: str, name: str):
        from fmpy.fmi3 import FMU3Slave

        return FMU3Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                         instanceName=name)

    def instantiate(self, fmu, record: Recorder) -> None:
        def logger(_env, status, _category, message):
            record(status, message.decode("utf-8", "replace") if message else "")

        fmu.instantiate(loggingOn=True, logMessage=logger)

    def enter_initialization(self, fmu) -> None:
        fmu.enterInitializationMode(startTime=self.start_time, stopTime=self.stop_time)

    def _counts(self, n: int) -> tuple:
        return (ctypes.c_size_t(n),)

    def stepper(self, fmu) -> tuple[Any, Any, tuple]:
        # eventHandlingNeeded, terminateSimulation, earlyReturn (never set by these FMUs: no event mode,
        # no early return; the loader writes them) and lastSuccessfulTime
        self._outputs: list[Any] = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        return (self._raw(fmu, "fmi3DoStep"), ctypes.c_void_p(fmu.component),
                (ctypes.c_bool(True), *[ctypes.byref(x) for x in self._outputs]))


def api_for(md) -> FmiApi:
    """The calls of the FMI version of the model description ``md`` (ValueError for another version)."""
    version = str(md.fmiVersion)
    if version.startswith("2."):
        return Fmi2Api()
    if version.startswith("3."):
        return Fmi3Api()
    raise ValueError(f"FMI {version} is not supported (FMI 2.0 and 3.0 are)")
