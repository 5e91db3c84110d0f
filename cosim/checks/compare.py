"""Two results compared signal by signal: the comparison the cross-check (:mod:`cosim.checks.crosscheck`)
and the engine comparison (:mod:`cosim.checks.engines`) share.

A result is a structured array with a ``time`` field and one field per signal (as
:class:`cosim.master.Result` ``.data``). Rows are compared by position (row k with row k: both sides
stamp t_k = t_0 + k h) over the rows both have.
"""
from __future__ import annotations

from typing import Any, Iterable

import numpy as np


def common_rows(result: np.ndarray, reference: np.ndarray) -> int:
    """How many rows both results have (compared row by row)."""
    return min(len(result), len(reference))


def abs_difference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """|x - y| in doubles, element by element; NaN on both sides counts as equal (0), NaN on one side
    as infinitely different."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        d = np.abs(x - y)
    d = np.where(np.isnan(x) & np.isnan(y), 0.0, d)
    return np.where(np.isnan(d), np.inf, d)


def signal_differences(result: np.ndarray, reference: np.ndarray,
                       names: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """Signal -> |result - reference| over the common rows, for every signal of ``names`` (default:
    every field of ``reference``, ``time`` included) that both results have, in that order."""
    n = common_rows(result, reference)
    ours, theirs = result.dtype.names or (), reference.dtype.names or ()
    return {name: abs_difference(result[name][:n], reference[name][:n])
            for name in (theirs if names is None else names) if name in ours and name in theirs}


def first_beyond(difference: np.ndarray, limit: float = 0.0) -> int | None:
    """The first row where ``difference`` exceeds ``limit``; None if it never does."""
    beyond = np.flatnonzero(difference > limit)
    return int(beyond[0]) if len(beyond) else None


def summary(difference: np.ndarray, time: np.ndarray) -> dict[str, Any]:
    """``max_abs`` (over every row), ``first_index``/``first_time`` (first row that differs at all, None
    if none) and ``max_abs_t0`` (the difference at the first row) of one signal."""
    first = first_beyond(difference)
    return {"max_abs": float(difference.max()) if len(difference) else 0.0,
            "first_index": first,
            "first_time": float(time[first]) if first is not None else None,
            "max_abs_t0": float(difference[0]) if len(difference) else 0.0}


def differences(result: np.ndarray, reference: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per signal of ``reference`` also in ``result``: its :func:`summary` (times of ``reference``)."""
    return {name: summary(d, reference["time"]) for name, d in signal_differences(result, reference).items()}


def worst(summaries: dict[str, dict[str, Any]]) -> str | None:
    """The signal with the largest ``max_abs`` of :func:`differences`' summaries (None if there is none)."""
    return max(summaries, key=lambda s: summaries[s]["max_abs"]) if summaries else None


def only_in_one(a: np.ndarray, b: np.ndarray) -> list[str]:
    """The signals recorded in one of the two results only, sorted."""
    return sorted(set(a.dtype.names or ()) ^ set(b.dtype.names or ()))
