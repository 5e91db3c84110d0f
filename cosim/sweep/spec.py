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
    unit = "km/h"                           # the values' unit: stored so, converted for the FMU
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

Units of a varied value: with ``unit`` (one of :data:`UNITS`) the results keep the spec's own numbers
and the FMU gets them converted into the variable's unit (km/h: value / 3.6 m/s); with ``scale`` the
results keep the scaled numbers, in the variable's unit. Either way the Parquet schema says which.

A spec plans at most :data:`MAX_RUNS` runs (counted from the sizes, before any run is listed), and no
two of its runs may be identical (a value twice in a list, a seed twice): runs are keyed by what
decides their result, so a duplicate could not be stored twice.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .. import metrics as _metrics

#: The most runs one spec may plan: the client keeps 13 bytes per stored run to resume (see
#: ``cosim.sweep.store.Index``) and a Latin hypercube 8 bytes per sampled value; split larger studies.
MAX_RUNS = 10_000_000
#: Units a varied value may be written in: unit -> (the variable's unit, a, b): the FMU gets value * a / b.
UNITS = {"km/h": ("m/s", 1.0, 3.6), "deg": ("rad", math.pi, 180.0), "rad": ("deg", 180.0, math.pi)}
FACTOR_KEYS = ("values", "start", "stop", "num", "scale", "unit", "set", "optional")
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
    values: Sequence[Any]                      # a tuple, or a Linspace (its values made when asked)
    targets: tuple[str, ...]
    optional: tuple[str, ...] = ()            # set only in the systems that have the variable
    unit: str | None = None                   # the unit of ``values`` (a key of UNITS), converted when set
    scale: float | None = None                # ``values`` are already scaled by it

    def setting(self, value: Any) -> Any:
        """The value the FMU variables get for the column value ``value`` (converted from ``unit``)."""
        if self.unit is None or self.unit not in UNITS:
            return value
        _, a, b = UNITS[self.unit]
        return value * a / b


class Linspace(Sequence[float]):
    """``num`` evenly spaced values from ``start`` to ``stop`` (both included), each times ``scale``,
    made one at a time: a grid of a billion points costs nothing until its runs are listed."""

    def __init__(self, start: float, stop: float, num: int, scale: float | None = None):
        self.start, self.stop, self.num, self.scale = start, stop, num, scale

    def __len__(self) -> int:
        return self.num

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.num))]
        if i < 0:
            i += self.num
        if not 0 <= i < self.num:
            raise IndexError(i)
        value = float(self.start + (self.stop - self.start) * i / (self.num - 1)) if self.num > 1 else float(self.start)
        return value * self.scale if self.scale is not None else value

    def __repr__(self) -> str:
        return f"Linspace({self.start!r}, {self.stop!r}, {self.num!r}, scale={self.scale!r})"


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
    seeds: Sequence[int] = ()                  # a tuple, or a range for count/start
    source: str = "<spec>"
    text: str = ""

    @property
    def size(self) -> int:
        """The number of runs: cases x grid x sample x seeds."""
        return planned_runs(self.cases, self.factors, self.sample, self.seeds)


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


def _integer(where: str, value: Any) -> int:
    return int(_number(where, value, integer=True))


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


def _values(where: str, entry: dict) -> Sequence[Any]:
    """The values of a [vary] entry: a list, or start/stop/num (made lazily: see Linspace)."""
    if "values" in entry:
        if {"start", "stop", "num"} & set(entry):
            raise _fail(where, "give either values or start/stop/num, not both")
        values = entry["values"]
        if not isinstance(values, list):
            raise _fail(where + ".values", f"{values!r} is not a list")
        return tuple(_scalar(f"{where}.values[{i}]", v) for i, v in enumerate(values))
    if not {"start", "stop", "num"} <= set(entry):
        raise _fail(where, "expected values = [...] or start, stop and num")
    start = _number(where + ".start", entry["start"])
    stop = _number(where + ".stop", entry["stop"])
    num = _integer(where + ".num", entry["num"])
    if num < 0:
        raise _fail(where + ".num", f"{num} is not allowed: must be >= 1")
    if num > MAX_RUNS:
        raise _fail(where + ".num", f"{num} is not allowed: a sweep plans at most {MAX_RUNS:,} runs")
    if num > 1 and start == stop:
        raise _fail(where, f"start = stop = {start!r} with num = {num}: every value would be the same run")
    return Linspace(start, stop, num)


def _scaled(where: str, entry: dict, values: Sequence[Any]) -> tuple[Sequence[Any], float | None, str | None]:
    """``values`` times ``scale`` (if given), and the ``unit`` they are written in (if given)."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values[:1000])
    unit = entry.get("unit")
    if unit is not None and unit not in UNITS:
        raise _fail(where + ".unit", f"{unit!r} is not known; known: {', '.join(UNITS)} (or leave it out: "
                                     f"the variable's own unit)")
    if unit is not None and "scale" in entry:
        raise _fail(where, "give unit or scale, not both")
    if unit is not None and not numeric:
        raise _fail(where + ".unit", "only numbers have a unit")
    if "scale" not in entry:
        return values, None, unit
    scale = float(_number(where + ".scale", entry["scale"]))
    if not numeric:
        raise _fail(where + ".scale", "only numbers can be scaled")
    if isinstance(values, Linspace):
        return Linspace(values.start, values.stop, values.num, scale), scale, None
    return tuple(v * scale for v in values), scale, None


def _targets(where: str, key: str, entry: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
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
    return targets, tuple(_name(f"{where}.optional", t) for t in optional)


def _factor(key: str, entry: Any) -> Factor:
    where = f"vary.{key}"
    if isinstance(entry, list):
        entry = {"values": entry}
    if not isinstance(entry, dict):
        raise _fail(where, "expected a list of values or a table with values, or start/stop/num")
    unknown = set(entry) - set(FACTOR_KEYS)
    if unknown:
        raise _fail(where, f"unknown key {sorted(unknown)[0]!r}; allowed: {', '.join(FACTOR_KEYS)}")
    values = _values(where, entry)
    if not len(values):
        raise _fail(where, "the grid is empty: give at least one value")
    if isinstance(values, tuple):
        _distinct(where + ".values", values)
    values, scale, unit = _scaled(where, entry, values)
    targets, optional = _targets(where, key, entry)
    return Factor(key, values, targets + optional, optional, unit, scale)


def _distinct(where: str, values: Sequence[Any]) -> None:
    """Two equal values would be two identical runs (one key): refuse them."""
    seen: set = set()
    for v in values:
        marker = (type(v) is bool, v)         # True and 1 are different settings
        if marker in seen:
            raise _fail(where, f"{v!r} is given twice: it would be the same run twice")
        seen.add(marker)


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
    n = _integer("sample.n", entry["n"])
    if n < 1:
        raise _fail("sample.n", f"{n} is not allowed: the sample is empty (n must be >= 1)")
    seed = _integer("sample.seed", entry.get("seed", 0))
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


def _settings(doc: dict) -> dict[str, Any]:
    """The run settings: algorithm, stop_time, step, stop_when, metrics, signals."""
    from ..master import ALGORITHMS

    algorithm = doc.get("algorithm", "jacobi")
    if algorithm not in ALGORITHMS:
        raise _fail("algorithm", f"{algorithm!r} is not known; choose one of {', '.join(ALGORITHMS)}")
    step = doc.get("step")
    stop_when = doc.get("stop_when", "plant.stopped")
    if not isinstance(stop_when, str):
        raise _fail("stop_when", f"{stop_when!r} is not a component.output name (or \"\")")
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
    return {"algorithm": algorithm,
            "stop_time": float(_number("stop_time", doc.get("stop_time", 30.0), positive=True)),
            "step": None if step is None else float(_number("step", step, positive=True)),
            "stop_when": tuple(_name("stop_when", stop_when).split(".", 1)) if stop_when else None,
            "metrics": tuple(metrics), "signals": tuple(_name("signals", s) for s in signals)}


def _seeds(s: Any) -> tuple[str, Sequence[int]]:
    """The [seeds] table: the parameter and its seeds (a range for count/start)."""
    if not isinstance(s, dict):
        raise _fail("seeds", "expected a table with parameter and count (or values)")
    unknown = set(s) - {"parameter", "count", "start", "values"}
    if unknown:
        raise _fail("seeds", f"unknown key {sorted(unknown)[0]!r}; allowed: parameter, count, start, values")
    parameter = _name("seeds.parameter", s.get("parameter", "plant.seed"))
    seeds: Sequence[int]
    if "values" in s:
        if not isinstance(s["values"], list):
            raise _fail("seeds.values", f"{s['values']!r} is not a list of integers")
        seeds = tuple(_integer(f"seeds.values[{i}]", v) for i, v in enumerate(s["values"]))
        _distinct("seeds.values", seeds)
    elif "count" in s:
        count = _integer("seeds.count", s["count"])
        start = _integer("seeds.start", s.get("start", 0))
        if count > MAX_RUNS:
            raise _fail("seeds.count", f"{count} is not allowed: a sweep plans at most {MAX_RUNS:,} runs")
        seeds = range(start, start + count)
    else:
        raise _fail("seeds", "give count (and start) or values")
    if not seeds:
        raise _fail("seeds", "no seeds: count must be >= 1 or values non-empty")
    return parameter, seeds


def planned_runs(cases, factors, sample, seeds) -> int:
    """cases x grid x sample x seeds, counted without listing a run."""
    return len(cases) * math.prod(len(f.values) for f in factors) * (sample.n if sample else 1) * (len(seeds) or 1)


def _check_size(cases, factors, sample, seeds) -> None:
    total = planned_runs(cases, factors, sample, seeds)
    if total > MAX_RUNS:
        sizes = [f"{len(cases)} systems"] + [f"{len(f.values):,} {f.name}" for f in factors]
        sizes += [f"{sample.n:,} samples"] if sample else []
        sizes += [f"{len(seeds):,} seeds"] if seeds else []
        raise _fail("vary", f"the spec plans {total:,} runs ({' x '.join(sizes)}); at most {MAX_RUNS:,} are "
                            f"allowed in one sweep: split it into several specs")


def _parse(doc: dict, source: str, text: str) -> Spec:
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise SpecError(f"unknown key {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(TOP_KEYS))}")
    if "systems" not in doc:
        raise _fail("systems", "missing: name at least one system")
    settings = _settings(doc)
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise _fail("fixed", "expected a table of component.variable = value")
    fixed = {_name("fixed", k): _scalar(f"fixed.{k}", v) for k, v in fixed.items()}
    vary = doc.get("vary", {})
    if not isinstance(vary, dict):
        raise _fail("vary", "expected a table of parameters to vary")
    factors = tuple(_factor(k, v) for k, v in vary.items())
    sample = _sample(doc["sample"]) if "sample" in doc else None
    seed_parameter, seeds = _seeds(doc["seeds"]) if "seeds" in doc else (None, ())
    targets = [t for f in factors for t in f.targets] + list(sample.bounds if sample else ())
    targets += [seed_parameter] if seed_parameter else []
    for t in targets:
        if targets.count(t) > 1:
            raise _fail("vary", f"{t} is varied twice (in vary, sample or seeds)")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise _fail("name", f"{name!r} is not a string")
    cases = _cases(doc["systems"])
    _check_size(cases, factors, sample, seeds)
    return Spec(name, cases, fixed=fixed, factors=factors, sample=sample, seed_parameter=seed_parameter,
                seeds=seeds, source=source, text=text, **settings)


def load(path: str | Path) -> Spec:
    """The spec in the TOML file ``path`` (SpecError if it is missing or wrong)."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"sweep spec not found: {path}")
    return parse(path.read_text(encoding="utf-8"), str(path))
