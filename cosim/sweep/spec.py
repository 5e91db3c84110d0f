"""A sweep spec (TOML): what to run, checked completely before anything runs.

Layout (every key but ``systems`` is optional; see ``examples/*.toml``)::

    name = "road-speed"                     # a label, written into the results' metadata
    algorithm = "jacobi"                    # or "gauss-seidel"
    stop_time = 30.0                        # [s] upper bound of every run
    step = 1e-3                             # [s] communication step (default: the system's)
    stop_when = "plant.stopped"             # Boolean output ending a run; "" runs to stop_time
    metrics = ["stopping_distance", ...]    # default: every metric of cosim.metrics
    signals = ["plant.slip", ...]           # per-run time series to keep (default: none)
    systems = ["pid-velocity", ...]         # names, .ssp/.ssd paths, or tables (below)

    [[systems]]                             # the table form: a label and parameters of its own
    system = "pid-velocity"
    label = "locked wheel"
    params = { "controller.v_min" = 100.0 }

    [fixed]                                 # parameters of every run, component.variable = value
    "plant.friction_model" = "lugre"

    [vary."plant.v0"]                       # the grid: every combination of every entry of [vary]
    start = 20.0                            # start/stop/num: evenly spaced, both ends included
    stop = 120.0
    num = 6
    scale = 0.2777777777777778              # values x scale (here km/h -> m/s)
    [vary.road]                             # a named factor setting several variables at once
    values = ["dry", "wet", "snow", "ice"]
    set = ["plant.road", "reference.road"]
    optional = ["controller.road"]          # only in the systems that have it (the SMCs)

    [sample]                                # n random or Latin-hypercube points, crossed with the grid
    method = "lhs"                          # or "random"
    n = 64
    seed = 1
    [sample.params."controller.Kp"]
    low = 50.0
    high = 150.0

    [seeds]                                 # noise seeds, crossed with everything
    parameter = "plant.seed"
    count = 1000                            # seeds start .. start+count-1, or values = [0, 7, ...]
    start = 0

Every ``component.variable`` is checked against the FMU's model description (the component exists,
the variable exists and is a parameter, the value converts to its FMI type: the checks of
:func:`cosim.run.simulate`) and, for this project's FMUs, against the allowed range of its parameter
table (:mod:`plant.parameters`, :mod:`controllers.parameters`): :class:`SpecError` names the entry.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import metrics as _metrics

TOP_KEYS = {"name", "algorithm", "stop_time", "step", "stop_when", "metrics", "signals", "systems", "fixed",
            "vary", "sample", "seeds"}
SAMPLE_METHODS = ("random", "lhs")


class SpecError(ValueError):
    """A sweep spec that cannot run: the message names the entry and what is allowed."""


def metric_names() -> dict[str, str]:
    """Every metric a sweep can keep: cosim.metrics.compute's, its tracking metrics, and the mu-jump
    metrics (a system with a road; the utilisations against the ideal stop, cosim.engines.ideal)."""
    return {**{k: "cosim.metrics" for k in _metrics.COLUMNS},
            **{k: "cosim.metrics.tracking_metrics" for k in _metrics.TRACKING_COLUMNS},
            **{k: "cosim.metrics.jump_metrics" for k in _metrics.JUMP_COLUMNS}}


@dataclass(frozen=True)
class Case:
    """One system of the sweep: ``label`` (the ``case`` column), the system and its own parameters."""

    label: str
    system: str
    params: dict[str, Any] = field(default_factory=dict)      # "component.variable" -> value


@dataclass(frozen=True)
class Factor:
    """One entry of [vary]: a column name, the values and the variables each value goes to."""

    name: str
    values: tuple
    targets: tuple[str, ...]
    optional: tuple[str, ...] = ()            # set only in the systems that have the variable


@dataclass(frozen=True)
class Sample:
    method: str
    n: int
    seed: int
    bounds: dict[str, tuple[float, float]]     # "component.variable" -> (low, high)
    integer: frozenset = frozenset()           # variables rounded to integers


@dataclass(frozen=True)
class Spec:
    name: str
    cases: tuple[Case, ...]
    algorithm: str = "jacobi"
    stop_time: float = 30.0
    step: float | None = None
    stop_when: tuple[str, str] | None = ("plant", "stopped")
    metrics: tuple[str, ...] = tuple(_metrics.COLUMNS)
    signals: tuple[str, ...] = ()
    fixed: dict[str, Any] = field(default_factory=dict)
    factors: tuple[Factor, ...] = ()
    sample: Sample | None = None
    seed_parameter: str | None = None
    seeds: tuple[int, ...] = ()
    source: str = "<spec>"
    text: str = ""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its key, its columns (case, system, varied values, seed) and what it sets."""

    run_id: str
    case: str
    system: str
    columns: dict[str, Any]                    # column -> value (every varied parameter, the seed)
    params: dict[str, dict[str, Any]]          # component -> {variable: value} on top of the system's


# -- reading ------------------------------------------------------------------------------------
def _fail(where: str, text: str) -> SpecError:
    return SpecError(f"{where}: {text}")


def _number(where: str, value: Any, integer: bool = False, positive: bool = False) -> float | int:
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not math.isfinite(value):
        raise _fail(where, f"{value!r} is not {'an integer' if integer else 'a finite number'}")
    if positive and value <= 0:
        raise _fail(where, f"{value!r} is not allowed: must be > 0")
    return value


def _name(where: str, value: Any) -> str:
    if not isinstance(value, str) or value.count(".") < 1 or not all(value.split(".", 1)):
        raise _fail(where, f"{value!r} is not a component.variable name (e.g. plant.v0)")
    return value


def _scalar(where: str, value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)):
        if isinstance(value, float) and not math.isfinite(value):
            raise _fail(where, f"{value!r} is not a finite number")
        return value
    raise _fail(where, f"{value!r} is not a number, a string or a Boolean")


def _factor(key: str, entry: Any) -> Factor:
    where = f"vary.{key}"
    if isinstance(entry, list):
        entry = {"values": entry}
    if not isinstance(entry, dict):
        raise _fail(where, "expected a list of values or a table with values, or start/stop/num")
    unknown = set(entry) - {"values", "start", "stop", "num", "scale", "set", "optional"}
    if unknown:
        raise _fail(where, f"unknown key {sorted(unknown)[0]!r}; allowed: values, start, stop, num, scale, set, "
                           f"optional")
    if "values" in entry:
        if {"start", "stop", "num"} & set(entry):
            raise _fail(where, "give either values or start/stop/num, not both")
        values = entry["values"]
        if not isinstance(values, list):
            raise _fail(where + ".values", f"{values!r} is not a list")
        values = [_scalar(f"{where}.values[{i}]", v) for i, v in enumerate(values)]
    elif {"start", "stop", "num"} <= set(entry):
        start = _number(where + ".start", entry["start"])
        stop = _number(where + ".stop", entry["stop"])
        num = _number(where + ".num", entry["num"], integer=True)
        if num < 0:
            raise _fail(where + ".num", f"{num} is not allowed: must be >= 1")
        values = [start + (stop - start) * i / (num - 1) for i in range(num)] if num > 1 else [start] * num
        values = [float(v) for v in values]
    else:
        raise _fail(where, "expected values = [...] or start, stop and num")
    if not values:
        raise _fail(where, "the grid is empty: give at least one value")
    if "scale" in entry:
        scale = _number(where + ".scale", entry["scale"])
        if any(isinstance(v, (str, bool)) for v in values):
            raise _fail(where + ".scale", "only numbers can be scaled")
        values = [v * scale for v in values]
    targets = entry.get("set", [key])
    if isinstance(targets, str):
        targets = [targets]
    if not isinstance(targets, list) or not targets:
        raise _fail(where + ".set", f"{targets!r} is not a list of component.variable names")
    targets = tuple(_name(f"{where}.set", t) for t in targets)
    if "set" not in entry:
        _name(where, key)
    optional = entry.get("optional", [])
    if not isinstance(optional, list):
        raise _fail(where + ".optional", f"{optional!r} is not a list of component.variable names")
    optional = tuple(_name(f"{where}.optional", t) for t in optional)
    return Factor(key, tuple(values), targets + optional, optional)


def _sample(entry: Any) -> Sample:
    if not isinstance(entry, dict):
        raise _fail("sample", "expected a table with method, n, seed and params")
    unknown = set(entry) - {"method", "n", "seed", "params"}
    if unknown:
        raise _fail("sample", f"unknown key {sorted(unknown)[0]!r}; allowed: method, n, seed, params")
    method = entry.get("method", "lhs")
    if method not in SAMPLE_METHODS:
        raise _fail("sample.method", f"{method!r} is not known; choose one of {', '.join(SAMPLE_METHODS)}")
    if "n" not in entry:
        raise _fail("sample.n", "missing: the number of samples")
    n = _number("sample.n", entry["n"], integer=True)
    if n < 1:
        raise _fail("sample.n", f"{n} is not allowed: the sample is empty (n must be >= 1)")
    seed = _number("sample.seed", entry.get("seed", 0), integer=True)
    params = entry.get("params")
    if not isinstance(params, dict) or not params:
        raise _fail("sample.params", "give at least one variable with low and high")
    bounds: dict[str, tuple[float, float]] = {}
    integer = set()
    for key, b in params.items():
        where = f"sample.params.{_name('sample.params', key)}"
        if not isinstance(b, dict) or not {"low", "high"} <= set(b) or set(b) - {"low", "high", "integer"}:
            raise _fail(where, "expected { low = ..., high = ... } (and optionally integer = true)")
        low, high = _number(where + ".low", b["low"]), _number(where + ".high", b["high"])
        if not low < high:
            raise _fail(where, f"low {low!r} must be less than high {high!r}")
        if b.get("integer", False) is True:
            integer.add(key)
        bounds[key] = (float(low), float(high))
    return Sample(method, n, seed, bounds, frozenset(integer))


def _cases(systems: Any) -> tuple[Case, ...]:
    if isinstance(systems, str):
        systems = [systems]
    if not isinstance(systems, list) or not systems:
        raise _fail("systems", "give at least one system: a name such as gsmc-constant or an .ssp path")
    cases = []
    for i, item in enumerate(systems):
        where = f"systems[{i}]"
        if isinstance(item, str):
            item = {"system": item}
        if not isinstance(item, dict) or not isinstance(item.get("system"), str):
            raise _fail(where, "expected a system name or a table with system = NAME")
        unknown = set(item) - {"system", "label", "params"}
        if unknown:
            raise _fail(where, f"unknown key {sorted(unknown)[0]!r}; allowed: system, label, params")
        params = item.get("params", {})
        if not isinstance(params, dict):
            raise _fail(where + ".params", "expected a table of component.variable = value")
        params = {_name(where + ".params", k): _scalar(f"{where}.params.{k}", v) for k, v in params.items()}
        label = item.get("label", item["system"])
        if not isinstance(label, str) or not label:
            raise _fail(where + ".label", f"{label!r} is not a label")
        cases.append(Case(label, item["system"], params))
    labels = [c.label for c in cases]
    for label in labels:
        if labels.count(label) > 1:
            raise _fail("systems", f"label {label!r} is used twice; give each system its own label")
    return tuple(cases)


def parse(text: str, source: str = "<spec>") -> Spec:
    """The spec in the TOML ``text`` (SpecError naming the first problem; no FMU is read here)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{source}: not valid TOML: {error}") from None
    try:
        return _parse(doc, source, text)
    except SpecError as error:
        raise SpecError(f"{source}: {error}") from None


def _parse(doc: dict, source: str, text: str) -> Spec:
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise SpecError(f"unknown key {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(TOP_KEYS))}")
    if "systems" not in doc:
        raise _fail("systems", "missing: name at least one system")
    from ..master import ALGORITHMS

    algorithm = doc.get("algorithm", "jacobi")
    if algorithm not in ALGORITHMS:
        raise _fail("algorithm", f"{algorithm!r} is not known; choose one of {', '.join(ALGORITHMS)}")
    stop_time = float(_number("stop_time", doc.get("stop_time", 30.0), positive=True))
    step = doc.get("step")
    step = None if step is None else float(_number("step", step, positive=True))
    stop_when = doc.get("stop_when", "plant.stopped")
    if not isinstance(stop_when, str):
        raise _fail("stop_when", f"{stop_when!r} is not a component.output name (or \"\")")
    stop = tuple(_name("stop_when", stop_when).split(".", 1)) if stop_when else None
    known = metric_names()
    metrics = doc.get("metrics", list(_metrics.COLUMNS))
    if not isinstance(metrics, list) or not metrics:
        raise _fail("metrics", "expected a non-empty list of metric names")
    for m in metrics:
        if m not in known:
            raise _fail("metrics", f"unknown metric {m!r}; known: {', '.join(known)}")
    signals = doc.get("signals", [])
    if not isinstance(signals, list):
        raise _fail("signals", "expected a list of component.variable names")
    signals = [_name("signals", s) for s in signals]
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise _fail("fixed", "expected a table of component.variable = value")
    fixed = {_name("fixed", k): _scalar(f"fixed.{k}", v) for k, v in fixed.items()}
    vary = doc.get("vary", {})
    if not isinstance(vary, dict):
        raise _fail("vary", "expected a table of parameters to vary")
    factors = tuple(_factor(k, v) for k, v in vary.items())
    sample = _sample(doc["sample"]) if "sample" in doc else None
    seed_parameter, seeds = None, ()
    if "seeds" in doc:
        s = doc["seeds"]
        if not isinstance(s, dict):
            raise _fail("seeds", "expected a table with parameter and count (or values)")
        unknown = set(s) - {"parameter", "count", "start", "values"}
        if unknown:
            raise _fail("seeds", f"unknown key {sorted(unknown)[0]!r}; allowed: parameter, count, start, values")
        seed_parameter = _name("seeds.parameter", s.get("parameter", "plant.seed"))
        if "values" in s:
            if not isinstance(s["values"], list):
                raise _fail("seeds.values", f"{s['values']!r} is not a list of integers")
            seeds = tuple(_number(f"seeds.values[{i}]", v, integer=True) for i, v in enumerate(s["values"]))
        elif "count" in s:
            count = _number("seeds.count", s["count"], integer=True)
            start = _number("seeds.start", s.get("start", 0), integer=True)
            seeds = tuple(range(start, start + count))
        else:
            raise _fail("seeds", "give count (and start) or values")
        if not seeds:
            raise _fail("seeds", "no seeds: count must be >= 1 or values non-empty")
    targets = [t for f in factors for t in f.targets] + list(sample.bounds if sample else ())
    targets += [seed_parameter] if seed_parameter else []
    for t in targets:
        if targets.count(t) > 1:
            raise _fail("vary", f"{t} is varied twice (in vary, sample or seeds)")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise _fail("name", f"{name!r} is not a string")
    return Spec(name, _cases(doc["systems"]), algorithm, stop_time, step, stop, tuple(metrics), tuple(signals),
                fixed, factors, sample, seed_parameter, seeds, source, text)


def load(path: str | Path) -> Spec:
    """The spec in the TOML file ``path`` (SpecError if it is missing or wrong)."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"sweep spec not found: {path}")
    return parse(path.read_text(encoding="utf-8"), str(path))


# -- the runs -----------------------------------------------------------------------------------
def sample_points(sample: Sample) -> list[dict[str, float]]:
    """The ``n`` points of the sample: uniform random (numpy) or a Latin hypercube (scipy.stats.qmc),
    both from the sample's seed, scaled to [low, high) per variable."""
    import numpy as np

    names = list(sample.bounds)
    if sample.method == "lhs":
        from scipy.stats import qmc

        unit = qmc.LatinHypercube(d=len(names), seed=sample.seed).random(sample.n)
    else:
        unit = np.random.default_rng(sample.seed).random((sample.n, len(names)))
    points = []
    for row in unit:
        point = {}
        for name, u in zip(names, row):
            low, high = sample.bounds[name]
            value = float(low + (high - low) * u)
            point[name] = int(round(value)) if name in sample.integer else value
        points.append(point)
    return points


def _split(params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, value in params.items():
        comp, var = name.split(".", 1)
        out.setdefault(comp, {})[var] = value
    return out


def run_key(system: dict[str, Any], params: dict[str, dict[str, Any]]) -> str:
    """SHA-256 (hex, 24 digits) of what decides a run's result: the system (its FMU fingerprints,
    wiring, parameter sets, step), the algorithm and stop settings, and the parameters set on top."""
    blob = json.dumps({"system": system, "params": params}, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def expand(spec: Spec, identities: dict[str, dict[str, Any]], missing: dict[str, set[str]] | None = None
           ) -> list[Run]:
    """Every run of ``spec``: cases x grid x sample x seeds, in that order. ``identities`` gives, per
    case label, what identifies its system (see :func:`run_key`); ``missing`` the optional targets
    a case's system does not have."""
    grid = list(itertools.product(*[f.values for f in spec.factors]))
    points = sample_points(spec.sample) if spec.sample else [{}]
    seeds = spec.seeds or (None,)
    runs, seen = [], {}
    for case in spec.cases:
        for combo in grid:
            for point in points:
                for seed in seeds:
                    columns: dict[str, Any] = {}
                    values = {**spec.fixed, **case.params}
                    for f, v in zip(spec.factors, combo):
                        columns[f.name] = v
                        skip = (missing or {}).get(case.label, set())
                        values.update({t: v for t in f.targets if t not in skip})
                    columns.update(point)
                    values.update(point)
                    if seed is not None:
                        columns["seed"] = seed
                        values[spec.seed_parameter] = seed
                    params = _split(values)
                    key = run_key(identities[case.label], params)
                    if key in seen:
                        raise SpecError(f"{spec.source}: systems {seen[key]!r} and {case.label!r} give identical "
                                        f"runs ({columns}); make them differ or drop one")
                    seen[key] = case.label
                    runs.append(Run(key, case.label, case.system, columns, params))
    return runs
