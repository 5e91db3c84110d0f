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
    return _hash(digest, json.dumps(params, sort_keys=True, default=repr))


@dataclass(frozen=True)
class CaseRuns:
    """What the runs of one case share: its label, system, identity digest and base parameters."""

    label: str
    system: str
    digest: str
    base: dict[str, Any]                       # "component.variable" -> value (fixed, then the case's)
    skip: frozenset = frozenset()              # optional targets its system does not have


def as_json(value: Any) -> str:
    """``json.dumps(value, default=repr)`` of one parameter value, without json's machinery."""
    if isinstance(value, str):
        return _string(value)
    if value is None or value is True or value is False:
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, int):
        return int.__repr__(value)
    if isinstance(value, float):
        return float.__repr__(value) if math.isfinite(value) else json.dumps(value)
    return _string(repr(value))


def _string(text: str) -> str:
    from json.encoder import encode_basestring_ascii

    return encode_basestring_ascii(text)


class _KeyText:
    """The JSON of one case's run parameters (``json.dumps(params, sort_keys=True)``, which
    :func:`run_key` hashes) from a template: the constant parts written once, the varied values
    filled in per run. Planning a million runs spends its time here, so no dict is made per run."""

    def __init__(self, spec: Spec, case: CaseRuns):
        source: dict[str, tuple] = {name: ("value", as_json(v)) for name, v in case.base.items()}
        for k, f in enumerate(spec.factors):
            source.update({t: ("factor", k) for t in f.targets if t not in case.skip})
        source.update({name: ("point", name) for name in (spec.sample.bounds if spec.sample else ())})
        if spec.seed_parameter and spec.seeds:
            source[spec.seed_parameter] = ("seed", None)
        self.pieces: list = []            # literal text, or (kind, argument) to fill in
        comps: dict[str, dict[str, tuple]] = {}
        for name, where in source.items():
            comp, var = name.split(".", 1)
            comps.setdefault(comp, {})[var] = where
        text = "{"
        for n, comp in enumerate(sorted(comps)):
            text += (", " if n else "") + _string(comp) + ": {"
            for m, var in enumerate(sorted(comps[comp])):
                text += (", " if m else "") + _string(var) + ": "
                kind, arg = comps[comp][var]
                if kind == "value":
                    text += arg
                else:
                    self.pieces += [text, (kind, arg)]
                    text = ""
            text += "}"
        self.pieces.append(text + "}")

    def halves(self, settings: list, point: dict[str, Any]) -> tuple[str, str | None]:
        """The text before the seed's value and after it (None: no seed), every other value filled in."""
        out: list[str] = []
        before = None
        for piece in self.pieces:
            if isinstance(piece, str):
                out.append(piece)
            elif piece[0] == "factor":
                out.append(as_json(settings[piece[1]]))
            elif piece[0] == "point":
                out.append(as_json(point[piece[1]]))
            else:
                before, out = "".join(out), []
        return (before, "".join(out)) if before is not None else ("".join(out), None)

    def fill(self, settings: list, point: dict[str, Any], seed: Any) -> str:
        before, after = self.halves(settings, point)
        return before if after is None else before + as_json(seed) + after


class Runs(Sequence[Run]):
    """Every run of ``spec`` (cases x grid x sample x seeds), each made from its index."""

    def __init__(self, spec: Spec, cases: Sequence[CaseRuns]):
        self.spec = spec
        self.cases = list(cases)
        self.points = _unit_sample(spec.sample) if spec.sample else None
        self.sizes = [len(f.values) for f in spec.factors]
        self.per_case = math.prod(self.sizes) * (spec.sample.n if spec.sample else 1) * (len(spec.seeds) or 1)
        self.texts = [_KeyText(spec, case) for case in self.cases]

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

    def _where(self, i: int) -> tuple[int, list, dict[str, Any], Any]:
        """Run ``i`` as (case index, its factors' values, its sample point, its seed)."""
        spec = self.spec
        seeds = spec.seeds or (None,)
        i, seed_index = divmod(i, len(seeds))
        point: dict[str, Any] = {}
        if spec.sample is not None and self.points is not None:
            i, point_index = divmod(i, spec.sample.n)
            point = _point(spec.sample, self.points[point_index])
        combo = []
        for size in reversed(self.sizes):
            i, k = divmod(i, size)
            combo.append(k)
        values = [f.values[k] for f, k in zip(spec.factors, reversed(combo))]
        return i, values, point, seeds[seed_index]

    def keys(self, start: int, stop: int) -> Iterator[str]:
        """The run keys of runs ``start`` .. ``stop - 1``: the text around the seed is made once per
        point of the grid and sample, then only the seed changes (the resume pass over the plan)."""
        seeds = self.spec.seeds or (None,)
        i = start
        while i < stop:
            c, values, point, _ = self._where(i)
            before, after = self.texts[c].halves([f.setting(v) for f, v in zip(self.spec.factors, values)], point)
            first = i % len(seeds)
            count = min(stop - i, len(seeds) - first)
            digest = self.cases[c].digest + before
            if after is None:
                yield from (_hash(digest, "") for _ in range(count))
            else:
                for seed in seeds[first:first + count]:
                    yield _hash(digest, as_json(seed) + after)
            i += count

    def key(self, i: int) -> str:
        """The run key of run ``i`` (what :meth:`_make` gives it, without making the run)."""
        c, values, point, seed = self._where(i)
        settings = [f.setting(v) for f, v in zip(self.spec.factors, values)]
        return _hash(self.cases[c].digest, self.texts[c].fill(settings, point, seed))

    def _make(self, i: int) -> Run:
        spec = self.spec
        c, values, point, seed = self._where(i)
        case = self.cases[c]
        columns: dict[str, Any] = {}
        params = dict(case.base)
        settings = []
        for f, v in zip(spec.factors, values):
            columns[f.name] = v
            settings.append(f.setting(v))
            params.update({t: settings[-1] for t in f.targets if t not in case.skip})
        columns.update(point)
        params.update(point)
        if seed is not None and spec.seed_parameter:
            columns["seed"] = seed
            params[spec.seed_parameter] = seed
        key = _hash(case.digest, self.texts[c].fill(settings, point, seed))
        return Run(key, case.label, case.system, columns, split(params))


def _hash(digest: str, text: str) -> str:
    return hashlib.sha256((digest + text).encode()).hexdigest()[:24]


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
