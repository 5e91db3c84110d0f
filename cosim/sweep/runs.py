"""The runs of a spec, made when they are asked for: a plan of a million runs costs the memory of the
runs in flight, not of the million.

A run is one point of cases x grid x sample x seeds, in that order (seeds vary fastest). :class:`Runs`
is that list without its elements: its length is a product, run ``i`` is computed from ``i``, and
iterating makes the runs one after the other. Only a random or Latin-hypercube sample is made in
full (``n`` x variables floats: scipy's Latin hypercube needs every stratum at once).

A run's key (``run_id``) is a SHA-256 of what decides its result: its system's identity (the FMUs'
result fingerprints, wiring, parameter sets, step, the algorithm and stop settings; hashed once per
system) and the parameters the run sets on top.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

from .spec import Run, Sample, Spec


def sample_points(sample: Sample) -> list[dict[str, float]]:
    """The ``n`` points of the sample: uniform random (numpy) or a Latin hypercube (scipy.stats.qmc),
    both from the sample's seed, scaled to [low, high) per variable (integers rounded)."""
    unit = _unit_sample(sample)
    return [_point(sample, row) for row in unit]


def _unit_sample(sample: Sample):
    import numpy as np

    if sample.method == "lhs":
        from scipy.stats import qmc

        return qmc.LatinHypercube(d=len(sample.bounds), seed=sample.seed).random(sample.n)
    return np.random.default_rng(sample.seed).random((sample.n, len(sample.bounds)))


def _point(sample: Sample, row) -> dict[str, float]:
    point = {}
    for name, u in zip(sample.bounds, row):
        low, high = sample.bounds[name]
        value = float(low + (high - low) * u)
        point[name] = int(round(value)) if name in sample.integer else value
    return point


def identity_digest(identity: dict[str, Any]) -> str:
    """The SHA-256 of a system's identity (hashed once; every run key starts from it)."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=repr).encode()).hexdigest()


def run_key(digest: str, params: dict[str, dict[str, Any]]) -> str:
    """SHA-256 (hex, 24 digits) of a system's identity digest and the parameters set on top."""
    blob = digest + json.dumps(params, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


@dataclass(frozen=True)
class CaseRuns:
    """What the runs of one case share: its label, system, identity digest and base parameters."""

    label: str
    system: str
    digest: str
    base: dict[str, Any]                       # "component.variable" -> value (fixed, then the case's)
    skip: frozenset = frozenset()              # optional targets its system does not have


class Runs(Sequence[Run]):
    """Every run of ``spec`` (cases x grid x sample x seeds), each made from its index."""

    def __init__(self, spec: Spec, cases: Sequence[CaseRuns]):
        self.spec = spec
        self.cases = list(cases)
        self.points = _unit_sample(spec.sample) if spec.sample else None
        self.sizes = [len(f.values) for f in spec.factors]
        self.per_case = math.prod(self.sizes) * (spec.sample.n if spec.sample else 1) * (len(spec.seeds) or 1)

    def __len__(self) -> int:
        return len(self.cases) * self.per_case

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self._make(i)

    def __iter__(self) -> Iterator[Run]:
        for i in range(len(self)):
            yield self._make(i)

    def _make(self, i: int) -> Run:
        spec = self.spec
        seeds = spec.seeds or (None,)
        i, seed_index = divmod(i, len(seeds))
        point_index = 0
        if spec.sample:
            i, point_index = divmod(i, spec.sample.n)
        combo = []
        for size in reversed(self.sizes):
            i, k = divmod(i, size)
            combo.append(k)
        case = self.cases[i]
        columns: dict[str, Any] = {}
        values = dict(case.base)
        for f, k in zip(spec.factors, reversed(combo)):
            v = f.values[k]
            columns[f.name] = v
            setting = f.setting(v)
            values.update({t: setting for t in f.targets if t not in case.skip})
        if spec.sample is not None and self.points is not None:
            point = _point(spec.sample, self.points[point_index])
            columns.update(point)
            values.update(point)
        seed = seeds[seed_index]
        if seed is not None and spec.seed_parameter:
            columns["seed"] = seed
            values[spec.seed_parameter] = seed
        params = split(values)
        return Run(run_key(case.digest, params), case.label, case.system, columns, params)


def split(params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """{"component.variable": value} as {component: {variable: value}}."""
    out: dict[str, dict[str, Any]] = {}
    for name, value in params.items():
        comp, var = name.split(".", 1)
        out.setdefault(comp, {})[var] = value
    return out


def check_distinct(spec: Spec, cases: Sequence[CaseRuns]) -> None:
    """SpecError if two cases would make the same runs: the same system identity and the same
    parameters once the varied ones are set (within one case runs differ by construction: a value
    or a seed given twice is refused by the parser)."""
    from .spec import SpecError

    varied = {t for f in spec.factors for t in f.targets} | set(spec.sample.bounds if spec.sample else ())
    varied |= {spec.seed_parameter} if spec.seed_parameter else set()
    seen: dict[tuple, str] = {}
    for case in cases:
        fixed = {k: v for k, v in case.base.items() if k not in varied}
        mark = (case.digest, json.dumps(fixed, sort_keys=True, default=repr), tuple(sorted(case.skip)))
        if mark in seen:
            raise SpecError(f"{spec.source}: systems {seen[mark]!r} and {case.label!r} give identical runs; "
                            f"make them differ or drop one")
        seen[mark] = case.label
