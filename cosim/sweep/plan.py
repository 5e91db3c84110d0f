"""From a spec to the runs: the systems read (FMUs built if needed), every value checked, the run keys.

Nothing here loads an FMU: the checks read the model descriptions (fmpy) and this project's parameter
tables, so a bad spec fails in a second, before a worker starts.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .spec import Run, Spec, SpecError, expand


@dataclass
class SystemPlan:
    """What a worker needs to rebuild one system: plain data, FMUs by fingerprint."""

    name: str
    components: dict[str, tuple[str, str]]         # instance -> (FMU file name, fingerprint)
    connections: list[tuple[str, str, str, str]]
    parameters: dict[str, dict[str, Any]]
    step: float
    start_time: float
    stop_time: float

    def identity(self, spec: Spec) -> dict[str, Any]:
        """What decides a run's result besides its own parameters (part of the run key)."""
        return {"components": {c: fp for c, (_, fp) in sorted(self.components.items())},
                "connections": sorted(self.connections), "parameters": self.parameters,
                "step": spec.step or self.step, "start_time": self.start_time, "stop_time": spec.stop_time,
                "algorithm": spec.algorithm, "stop_when": list(spec.stop_when or ())}


@dataclass
class Plan:
    spec: Spec
    systems: dict[str, SystemPlan]                 # case label -> system
    fmus: dict[str, tuple[str, bytes]]             # fingerprint -> (file name, content)
    runs: list[Run] = field(default_factory=list)

    def context(self) -> dict[str, Any]:
        """What every worker gets once (Dask scatters it): systems, FMU files, settings."""
        s = self.spec
        return {"id": hashlib.sha256(repr(sorted(self.fmus)).encode() + repr(self.systems).encode()).hexdigest()[:16],
                "systems": self.systems, "fmus": self.fmus, "algorithm": s.algorithm, "stop_time": s.stop_time,
                "step": s.step, "stop_when": s.stop_when, "metrics": s.metrics, "signals": s.signals}


def fmu_fingerprint(path: Path) -> str:
    """The build fingerprint of an FMU: the stamp ``abs-cosim build`` writes next to it
    (:func:`cosim.build.fingerprint` of its sources) when present, else the SHA-256 of the file."""
    stamp = path.with_name(path.name + ".sha256")
    if stamp.is_file():
        return stamp.read_text().strip()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_system(name: str, fmu_dir: Path):
    from .. import registry
    from ..build import build_all
    from ..paths import SSP_SOURCES
    from ..ssp import read_system

    if name in registry.SHIPPED:
        build_all(fmu_dir)
        return read_system(SSP_SOURCES / name, fmu_dir=fmu_dir)
    if name.endswith((".ssp", ".ssd")) or Path(name).is_dir():
        return read_system(name)
    raise SpecError(f"unknown system {name!r}; known: {', '.join(registry.SYSTEMS)}, the mu-jump systems "
                    f"such as {next(iter(registry.ROAD_SYSTEMS))} (or an .ssp/.ssd path)")


class _Checker:
    """Checks ``component.variable = value`` against one system's model descriptions."""

    def __init__(self, label: str, system):
        from fmpy import read_model_description

        from ..registry import parameter_tables
        from ..values import Variable, variables

        self.label = label
        self.variables: dict[str, dict[str, Variable]] = {}
        self.tables: dict[str, dict] = {}
        tables = parameter_tables()
        for comp, path in system.components.items():
            md = read_model_description(str(path))
            self.variables[comp] = variables(md)
            model = md.coSimulation.modelIdentifier if md.coSimulation else None
            self.tables[comp] = tables.get(model, {})

    def variable(self, where: str, name: str, causality: tuple[str, ...] = ("parameter",)):
        comp, var = name.split(".", 1)
        if comp not in self.variables:
            raise SpecError(f"{where}: {name}: system {self.label!r} has no component {comp!r}; components: "
                            f"{', '.join(self.variables)}")
        v = self.variables[comp].get(var)
        if v is None:
            known = ", ".join(sorted(n for n, x in self.variables[comp].items() if x.causality in causality))
            raise SpecError(f"{where}: {name}: {comp} has no variable {var!r}; its {'/'.join(causality)}s: {known}")
        if v.causality not in causality:
            raise SpecError(f"{where}: {name} is an {v.causality}, not a {' or '.join(causality)}")
        return v

    def value(self, where: str, name: str, value: Any) -> None:
        from ..values import convert

        v = self.variable(where, name)
        try:
            converted = convert(v, value)
            table = self.tables[name.split(".", 1)[0]]
            if v.name in table:
                table[v.name].check(converted)
        except ValueError as error:
            raise SpecError(f"{where}: {name.split('.', 1)[0]}.{error}") from None


def check(spec: Spec, label: str, system) -> set[str]:
    """Every value the spec gives ``system`` (case ``label``): SpecError naming the first bad one.
    Returns the optional targets the system does not have."""
    c = _Checker(label, system)
    case = next(x for x in spec.cases if x.label == label)
    for name, value in spec.fixed.items():
        c.value(f"fixed.{name}", name, value)
    for name, value in case.params.items():
        c.value(f"systems[{label}].params.{name}", name, value)
    missing = set()
    for f in spec.factors:
        for t in f.targets:
            comp, var = t.split(".", 1)
            if t in f.optional and var not in c.variables.get(comp, {}):
                missing.add(t)
                continue
            for value in f.values:
                c.value(f"vary.{f.name}", t, value)
    if spec.sample:
        for name, (low, high) in spec.sample.bounds.items():
            for value in (low, high):
                c.value(f"sample.params.{name}", name, int(round(value)) if name in spec.sample.integer else value)
    if spec.seed_parameter:
        for seed in spec.seeds:
            c.value("seeds", spec.seed_parameter, seed)
    if spec.stop_when:
        v = c.variable("stop_when", ".".join(spec.stop_when), ("output",))
        if v.type != "Boolean":
            raise SpecError(f"stop_when: {'.'.join(spec.stop_when)} is a {v.type} output, not a Boolean")
    for s in spec.signals:
        c.variable("signals", s, ("output",))
    return missing


def make_plan(spec: Spec, fmu_dir: Path | None = None) -> Plan:
    """Read every system of ``spec`` (building the FMUs if needed), check every value, list the runs."""
    from ..paths import FMU_DIR
    from ..ssp import SspError

    fmu_dir = Path(fmu_dir) if fmu_dir else FMU_DIR
    systems: dict[str, SystemPlan] = {}
    fmus: dict[str, tuple[str, bytes]] = {}
    identities = {}
    missing: dict[str, set[str]] = {}
    for case in spec.cases:
        try:
            system = _read_system(case.system, fmu_dir)
        except SspError as error:
            raise SpecError(f"{spec.source}: systems: {error}") from None
        try:
            try:
                missing[case.label] = check(spec, case.label, system)
            except SpecError as error:
                raise SpecError(f"{spec.source}: {error}") from None
            components = {}
            for comp, path in system.components.items():
                fp = fmu_fingerprint(Path(path))
                fmus.setdefault(fp, (Path(path).name, Path(path).read_bytes()))
                components[comp] = (Path(path).name, fp)
            plan = SystemPlan(system.name, components,
                              [(c.source, c.output, c.target, c.input) for c in system.connections],
                              {k: dict(v) for k, v in system.parameters.items()}, system.step, system.start_time,
                              system.stop_time)
        finally:
            system.cleanup()
        systems[case.label] = plan
        identities[case.label] = plan.identity(spec)
    plan = Plan(spec, systems, fmus)
    plan.runs = expand(spec, identities, missing)
    return plan
