"""A run's results as files: the signals and rows a user asked for, in the format the file's suffix names.

Formats (:data:`FORMATS`, chosen by the suffix of ``run -o``; a name without one gets CSV):

* ``.csv`` - the FMI cross-check CSV (:func:`cosim.master.write_csv`): a quoted header, time first,
  every value as the shortest decimal that reads back to the same double, Booleans as 0/1;
* ``.mat`` - a MATLAB 5 MAT file (``scipy.io.savemat``): ``time`` as a column vector and one struct per
  component with a field per signal (``plant.slip`` is ``plant.slip`` in MATLAB too), Booleans as
  logical; ``units`` holds the same structs with each signal's unit as text;
* ``.parquet`` - an Apache Parquet table (pyarrow): one column per signal, named ``component.variable``,
  with its unit in the column's metadata (``unit``).

Rows: every communication point, or every k-th with :func:`every` (``--output-interval``), always
with the last row (where the run ended, e.g. when the car stopped). Signals: all that were recorded
(the outputs of every component), or those :func:`cosim.arguments.select_signals` picks.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from .arguments import write_atomically

#: The signals the ABS metrics (:func:`cosim.metrics.compute`) and the run picture
#: (:func:`cosim.figures.plot_run`) read: a system that records them all is an ABS loop.
ABS_SIGNALS = frozenset({"plant.slip", "plant.vehicle_speed", "plant.wheel_speed", "plant.distance", "plant.stopped",
                         "reference.slip_ref", "controller.brake_torque", "controller.abs_active"})
#: suffix -> what it is (for help and errors).
FORMATS = {".csv": "FMI cross-check CSV", ".mat": "MATLAB MAT file (v5)", ".parquet": "Apache Parquet table"}


def names(data: np.ndarray) -> tuple[str, ...]:
    """The field names of a structured result (time first)."""
    return data.dtype.names or ()


def format_problem(path: str | Path) -> str | None:
    """Why results cannot be written to ``path`` (its suffix names no format we write), or None; a
    name without a suffix (``-o /dev/stdout``, ``-o results``) gets CSV."""
    suffix = Path(path).suffix.lower()
    if suffix in FORMATS or not suffix:
        return None
    return (f"its suffix {suffix} names no result format; use "
            + ", ".join(f"{s} ({what})" for s, what in FORMATS.items()))


def rows_per_output(output_interval: float, step: float) -> int:
    """How many communication steps one ``output_interval`` spans (ValueError unless a whole number >= 1)."""
    k = output_interval / step
    n = int(round(k))
    if n < 1 or abs(k - n) > 1e-9 * max(k, 1.0):
        raise ValueError(f"--output-interval {output_interval!r} s is not a whole number of communication "
                         f"steps of {step!r} s (nearest: {max(n, 1) * step:.9g} s)")
    return n


def every(data: np.ndarray, k: int) -> np.ndarray:
    """Every ``k``-th row of ``data`` from the first, and the last row."""
    if k <= 1 or len(data) == 0:
        return data
    index = np.arange(0, len(data), k)
    if index[-1] != len(data) - 1:
        index = np.append(index, len(data) - 1)
    return data[index]


def columns(data: np.ndarray, signals: Sequence[str] | None) -> np.ndarray:
    """``data`` with ``time`` and only ``signals`` (all when None)."""
    if signals is None:
        return data
    keep = ["time", *signals]
    out = np.zeros(len(data), dtype=[(n, data.dtype[n]) for n in keep])
    for n in keep:
        out[n] = data[n]
    return out


def _matlab_name(name: str) -> str:
    """A MATLAB identifier (letters, digits, _; a letter first; at most 63 characters)."""
    safe = re.sub(r"\W", "_", name, flags=re.ASCII)
    if not safe or not safe[0].isalpha():
        safe = "x" + safe
    return safe[:63]


def write_mat(path: str, data: np.ndarray, units: Mapping[str, str | None]) -> None:
    from scipy.io import savemat

    structs: dict[str, dict[str, np.ndarray]] = {}
    unit_structs: dict[str, dict[str, str]] = {}
    for name in names(data)[1:]:
        comp, _, var = name.partition(".")
        c, v = _matlab_name(comp), _matlab_name(var or comp)
        if c == "time" or v in structs.get(c, {}):
            raise ValueError(f"{name}: its MATLAB name {c}.{v} is taken by another signal")
        structs.setdefault(c, {})[v] = np.asarray(data[name])
        unit_structs.setdefault(c, {})[v] = units.get(name) or ""
    contents = {"time": np.asarray(data["time"], dtype=float), **structs, "units": unit_structs}
    savemat(path, contents, do_compression=True, oned_as="column")


def write_parquet(path: str, data: np.ndarray, units: Mapping[str, str | None]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields, arrays = [], []
    for name in names(data):
        array = pa.array(np.asarray(data[name]))
        unit = "s" if name == "time" else units.get(name)
        fields.append(pa.field(name, array.type, metadata={"unit": unit} if unit else None))
        arrays.append(array)
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)


def writer(path: str | Path, data: np.ndarray, units: Mapping[str, str | None]) -> Callable[[str], None]:
    """A function that writes ``data`` to the file it is given, in the format of ``path``'s suffix."""
    from .master import write_csv

    suffix = Path(path).suffix.lower()
    if suffix == ".mat":
        return lambda tmp: write_mat(tmp, data, units)
    if suffix == ".parquet":
        return lambda tmp: write_parquet(tmp, data, units)
    return lambda tmp: write_csv(tmp, data)


def final_values(data: np.ndarray, units: Mapping[str, str | None], limit: int = 20) -> str:
    """A table of each signal's value at the last row, with its minimum and maximum (a summary for a
    system that has no ABS metrics)."""
    signals = list(names(data)[1:])
    width = max([len(n) for n in signals[:limit]] + [6])
    lines = [f"{'signal'.ljust(width)}  {'final':>12}  {'min':>12}  {'max':>12}  unit"]
    for name in signals[:limit]:
        y = np.asarray(data[name], dtype=float)
        cells = [f"{v:12.6g}" if math.isfinite(v) else f"{v!s:>12}" for v in (y[-1], y.min(), y.max())]
        lines.append(f"{name.ljust(width)}  {'  '.join(cells)}  {units.get(name) or ''}")
    if len(signals) > limit:
        lines.append(f"... and {len(signals) - limit} more (choose with --signals, write all with -o)")
    return "\n".join(lines)


def plot_signals(data: np.ndarray, path: str, units: Mapping[str, str | None], title: str, limit: int = 8) -> None:
    """One panel per signal over time (at most ``limit``): the picture of a system that is not an ABS loop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    signals = list(names(data)[1:])[:limit]
    fig, axes = plt.subplots(len(signals), 1, sharex=True, figsize=(8, 1.8 + 1.6 * len(signals)), squeeze=False)
    t = data["time"]
    for ax, name in zip(axes[:, 0], signals):
        ax.plot(t, np.asarray(data[name], dtype=float), lw=1.0)
        ax.set_ylabel(f"{name}\n[{units.get(name) or '-'}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# -- what run does with its result -----------------------------------------------------------
def write_results(data: np.ndarray, out: Path, keep: Mapping) -> None:
    """The rows (``keep["every"]``) and signals (``keep["signals"]``) a user asked for, written to
    ``out`` in the format of its suffix, with ``keep["units"]``."""
    rows = columns(every(data, keep["every"]), keep["signals"])
    write_atomically(out, writer(out, rows, keep["units"]))
    print(f"wrote {out} ({len(rows)} rows, {len(names(rows))} columns)")


def plot_results(data: np.ndarray, plot: Path, system, algorithm: str, recorded: Sequence[str],
                 units: Mapping[str, str | None]) -> None:
    """The run picture of an ABS loop (cosim.figures), else one panel per recorded signal."""
    title = f"{system.name} ({algorithm})"
    if ABS_SIGNALS <= set(recorded):
        from .figures import plot_run

        write_atomically(plot, lambda tmp: plot_run(data, tmp, title=title))
    else:                    # not an ABS loop: its signals, one panel each
        write_atomically(plot, lambda tmp: plot_signals(data, tmp, units, title))
    print(f"wrote {plot}")


def summary(system, result, algorithm: str, units: Mapping[str, str | None], signals: Sequence[str] | None) -> None:
    """The run's line, then the ABS metrics (a car that has not stopped gets no stopping distance) or,
    for a system that is not an ABS loop, the final values of its signals (those of ``--signals``)."""
    from . import metrics

    steps = result.steps
    print(f"{system.name}: {algorithm}, step {system.step * 1e3:g} ms, {steps} steps, "
          f"stopped by {result.stopped_by}; {result.wall_time:.2f} s wall "
          f"({steps * system.step / max(result.wall_time, 1e-9):.1f}x real time)")
    if not ABS_SIGNALS <= set(names(result.data)):
        print(final_values(columns(result.data, signals), units))
        return
    table = metrics.table({system.name: metrics.compute(result.data)})
    stopped = bool(result.data["plant.stopped"][-1])
    if stopped:
        print(table)
        return
    print("\n".join(line for line in table.splitlines() if not line.startswith("stopping ")))
    last = result.data[-1]
    print(f"the car has not stopped by t = {last['time']:.3f} s: {3.6 * last['plant.vehicle_speed']:.1f} km/h, "
          f"{last['plant.distance']:.3f} m braked so far (no stopping distance; a longer --stop-time lets it stop)")


def beside(out: Path, tag: str) -> Path:
    """Where the rows of a run that failed (``tag`` "failed") or was interrupted ("interrupted") go:
    beside ``out``, never over it (``results.csv`` -> ``results.failed.csv``)."""
    return out.with_name(f"{out.stem}.{tag}{out.suffix}")
