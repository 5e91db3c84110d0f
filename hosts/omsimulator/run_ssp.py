"""Simulate one of our ``.ssp`` files, unchanged, through OMSimulator's Python package (its v3 API).

usage: python run_ssp.py SSP --stop-time T [--step H] -o RESULT.mat [--string-workaround]

The interpreter must find OMSimulator's package (PYTHONPATH = the folder holding ``OMSimulator/``,
LD_LIBRARY_PATH = the one holding libOMSimulator.so) and numpy (the FMUs import it). The FMUs run
in this process, so a pythonfmu binary needs nothing else here.

``--string-workaround`` works around two limits of OMSimulator (measured at v3.0.0-114-gacb56d9):
its ``capi.setString`` hands a ``str`` to ctypes where bytes are needed (``ctypes.ArgumentError``
as soon as an SSV holds an ``ssv:String``), and a String start value set before instantiation is
stored but never passed to the FMU. With the option, setString encodes its value, and every
``ssv:String`` of the components' parameter bindings is set again after instantiation, before
initialization (printed as ``set system/component/name = 'value'``).

Exit code 0 when the simulation ran, 1 when OMSimulator raised (the message is printed), 2 for a
bad argument.
"""
from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
import zipfile

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def ssv_strings(path: str) -> list[tuple[str, str, str, str]]:
    """(system, component, parameter, value) of every ssv:String bound to a component of the SSP."""
    out = []
    with zipfile.ZipFile(path) as z:
        system = ET.fromstring(z.read("SystemStructure.ssd")).find("ssd:System", NS)
        elements = system.find("ssd:Elements", NS)
        for comp in elements.findall("ssd:Component", NS) if elements is not None else []:
            for binding in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
                source = binding.get("source")
                if not source:
                    continue
                parameters = ET.fromstring(z.read(source)).find("ssv:Parameters", NS)
                for par in parameters.findall("ssv:Parameter", NS) if parameters is not None else []:
                    string = par.find("ssv:String", NS)
                    if string is not None:
                        out.append((system.get("name"), comp.get("name"), par.get("name"), string.get("value")))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("ssp")
    parser.add_argument("--stop-time", type=float, required=True)
    parser.add_argument("--step", type=float, default=None, help="fixed step [s] (OMSimulator's default: 1e-3)")
    parser.add_argument("-o", "--output", required=True, help="result file (.mat: full precision; .csv: 12 digits)")
    parser.add_argument("--string-workaround", action="store_true")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        print(f"error: --stop-time {args.stop_time}: must be a finite number > 0", file=sys.stderr)
        return 2
    if args.step is not None and not (math.isfinite(args.step) and args.step > 0):
        print(f"error: --step {args.step}: must be a finite number > 0", file=sys.stderr)
        return 2

    from OMSimulator import SSP, CRef, capi

    if args.string_workaround:
        def set_string(self, cref, value):
            return capi.Status(self.obj.oms_setString(cref.encode(), str(value).encode()))
        type(capi.Capi).setString = set_string
    try:
        model = SSP(args.ssp)
        inst = model.instantiate()
        if args.string_workaround:
            for system, comp, name, value in ssv_strings(args.ssp):
                inst.setValue(CRef(system, comp, name), value)
                print(f"set {system}/{comp}/{name} = {value!r}", flush=True)
        inst.setResultFile(args.output)
        inst.setStopTime(args.stop_time)
        if args.step is not None:
            inst.setFixedStepSize(args.step)
        inst.initialize()
        inst.simulate()
        inst.terminate()
        inst.delete()
    except Exception as error:                  # OMSimulator raises RuntimeError, ctypes ArgumentError, ...
        print(f"error: {type(error).__name__}: {error}", flush=True)
        return 1
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    import os

    os._exit(code)          # FMUs were loaded in this process: skip their exit-time destructors
