"""From a spec to the runs: the systems read (FMUs built if needed), every value checked, the run keys.

Nothing here loads an FMU: the checks read the model descriptions (fmpy) and this project's parameter
tables, so a bad spec fails in a second, before a worker starts. The runs themselves are not listed
(:class:`cosim.sweep.runs.Runs` makes each when it is asked for): planning a million runs takes the
time and memory of planning ten.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from .runs import CaseRuns, Runs, check_distinct, identity_digest
from .spec import UNITS, Factor, Spec, SpecError

#: A factor with more values than this has its values checked at this many evenly spread indices
#: (both ends included): the ranges of the parameter tables are intervals, so the ends decide.
CHECKED_VALUES = 10_000


@dataclass
class SystemPlan:
    """What a worker needs to rebuild one system: plain data, FMUs by fingerprint."""

    name: str
    components: dict[str, tuple[str, str]]         # instance -> (FMU file name, result fingerprint)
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
    runs: Runs                                     # made when asked for
    columns: dict[str, dict[str, str]] = field(default_factory=dict)   # varied column -> unit, description

    def context(self) -> dict[str, Any]:
        """What every worker gets once (Dask scatters it): systems, FMU files, settings."""
        s = self.spec
        return {"id": hashlib.sha256(repr(sorted(self.fmus)).encode() + repr(self.systems).encode()).hexdigest()[:16],
                "systems": self.systems, "fmus": self.fmus, "algorithm": s.algorithm, "stop_time": s.stop_time,
                "step": s.step, "stop_when": s.stop_when, "metrics": s.metrics, "signals": s.signals}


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
        self.descriptions: dict[str, str] = {}
        self.tables: dict[str, dict] = {}
        tables = parameter_tables()
        for comp, path in system.components.items():
            md = read_model_description(str(path))
            self.variables[comp] = variables(md)
            self.descriptions.update({f"{comp}.{v.name}": v.description or "" for v in md.modelVariables})
            model = md.coSimulation.modelIdentifier if md.coSimulation else None
            self.tables[comp] = tables.get(model or "", {})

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

    def has(self, name: str) -> bool:
        comp, var = name.split(".", 1)
        return var in self.variables.get(comp, {})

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

    def unit(self, where: str, factor: Factor, target: str) -> None:
        """A factor written in ``unit`` must convert into the target's own unit."""
        if factor.unit is None:
            return
        own = self.variable(where, target).unit
        if UNITS[factor.unit][0] != own:
            raise SpecError(f"{where}.unit: {factor.unit} converts to {UNITS[factor.unit][0]}, but {target} is in "
                            f"{own or 'no unit'}")


def checked(values: Sequence[Any]) -> Iterable[Any]:
    """Every value, or CHECKED_VALUES of them evenly spread (both ends) when there are more."""
    n = len(values)
    if n <= CHECKED_VALUES:
        return values
    return (values[(n - 1) * k // (CHECKED_VALUES - 1)] for k in range(CHECKED_VALUES))


def check(spec: Spec, label: str, system, c: _Checker | None = None) -> set[str]:
    """Every value the spec gives ``system`` (case ``label``): SpecError naming the first bad one.
    Returns the optional targets the system does not have."""
    c = c or _Checker(label, system)
    case = next(x for x in spec.cases if x.label == label)
    for name, value in spec.fixed.items():
        c.value(f"fixed.{name}", name, value)
    for name, value in case.params.items():
        c.value(f"systems[{label}].params.{name}", name, value)
    missing = set()
    for f in spec.factors:
        for t in f.targets:
            if t in f.optional and not c.has(t):
                missing.add(t)
                continue
            c.unit(f"vary.{f.name}", f, t)
            for value in checked(f.values):
                c.value(f"vary.{f.name}", t, f.setting(value))
    if spec.sample:
        for name, (low, high) in spec.sample.bounds.items():
            for value in (low, high):
                c.value(f"sample.params.{name}", name, int(round(value)) if name in spec.sample.integer else value)
    if spec.seed_parameter:
        for seed in checked(spec.seeds):
            c.value("seeds", spec.seed_parameter, seed)
    if spec.stop_when:
        v = c.variable("stop_when", ".".join(spec.stop_when), ("output",))
        if v.type != "Boolean":
            raise SpecError(f"stop_when: {'.'.join(spec.stop_when)} is a {v.type} output, not a Boolean")
    for s in spec.signals:
        c.variable("signals", s, ("output",))
    return missing


def describe_columns(spec: Spec, c: _Checker) -> dict[str, dict[str, str]]:
    """Unit and description of every varied column (the Parquet schema's field metadata)."""
    columns = {}
    for f in spec.factors:
        present = [t for t in f.targets if c.has(t)]
        units = {c.variable("", t).unit or "" for t in present if c.variable("", t).type == "Real"}
        own = units.pop() if len(units) == 1 else ""
        text = f"varied (vary.{f.name}): sets {', '.join(f.targets)}"
        if f.unit:
            _, a, b = UNITS[f.unit]
            text += f"; stored in {f.unit} as written in the spec, the FMUs get value * {a:g} / {b:g} in {own}"
        elif f.scale is not None:
            text += f"; the spec's numbers x {f.scale!r}, stored in the variables' unit {own or '(none)'}"
        if len(present) == 1 and c.descriptions.get(present[0]):
            text += f"; {present[0]}: {c.descriptions[present[0]]}"
        columns[f.name] = {"unit": f.unit or own, "description": text}
    if spec.sample:
        for name in spec.sample.bounds:
            columns[name] = {"unit": c.variable("", name).unit or "",
                             "description": f"sampled ({spec.sample.method}, seed {spec.sample.seed}): "
                                            f"{c.descriptions.get(name, name)}"}
    if spec.seed_parameter:
        columns["seed"] = {"unit": "", "description": f"noise seed, sets {spec.seed_parameter}"}
    return columns


def _system_plan(spec: Spec, case, fmu_dir: Path, fmus: dict) -> tuple[SystemPlan, set[str], dict]:
    """Read, check and describe one case's system; its FMUs go into ``fmus`` by fingerprint."""
    from ..build import result_fingerprint
    from ..ssp import SspError

    try:
        system = _read_system(case.system, fmu_dir)
    except SspError as error:
        raise SpecError(f"{spec.source}: systems: {error}") from None
    try:
        try:
            checker = _Checker(case.label, system)
            missing = check(spec, case.label, system, checker)
            columns = describe_columns(spec, checker)
        except SpecError as error:
            raise SpecError(f"{spec.source}: {error}") from None
        components = {}
        for comp, path in system.components.items():
            # the FMU's contents without the build's time, interpreter path and loader: a run's key does
            # not depend on where or with which Python it was built
            fp = result_fingerprint(Path(path))
            fmus.setdefault(fp, (Path(path).name, Path(path).read_bytes()))
            components[comp] = (Path(path).name, fp)
        plan = SystemPlan(system.name, components, [(c.source, c.output, c.target, c.input) for c in system.connections],
                          {k: dict(v) for k, v in system.parameters.items()}, system.step, system.start_time,
                          system.stop_time)
    finally:
        system.cleanup()
    return plan, missing, columns


def make_plan(spec: Spec, fmu_dir: str | Path | None = None) -> Plan:
    """Read every system of ``spec`` (building the FMUs if needed), check every value; the runs are
    made when asked for (``plan.runs``, a sequence of ``spec.size`` runs)."""
    from ..paths import FMU_DIR

    fmu_dir = Path(fmu_dir) if fmu_dir else FMU_DIR
    systems: dict[str, SystemPlan] = {}
    fmus: dict[str, tuple[str, bytes]] = {}
    cases = []
    columns: dict[str, dict[str, str]] = {}
    for case in spec.cases:
        plan, missing, described = _system_plan(spec, case, fmu_dir, fmus)
        systems[case.label] = plan
        for name, meta in described.items():
            columns.setdefault(name, meta)
        cases.append(CaseRuns(case.label, case.system, identity_digest(plan.identity(spec)),
                              {**spec.fixed, **case.params}, frozenset(missing)))
    check_distinct(spec, cases)
    return Plan(spec, systems, fmus, Runs(spec, cases), columns)
