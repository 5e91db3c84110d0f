"""The results of a sweep: a Parquet dataset written in parts as runs finish.

Layout of the output folder (a path, or an fsspec URL such as ``s3://bucket/study``)::

    runs/part-<time>-<writer>-<n>.parquet      one row per run (columns: see :func:`schema`)
    series/part-<time>-<writer>-<n>.parquet    with ``signals``: one row per run and communication point
    spec.toml                                  the spec of the last sweep into the folder
    sweep.json                                 its name, the runs planned and done, the abs-cosim version
    .lock                                      held while a sweep writes (cosim.sweep.lock)

Every part holds the same columns, so ``pandas.read_parquet("DIR/runs")``, ``polars.read_parquet(
"DIR/runs/*.parquet")``, ``dask.dataframe.read_parquet("DIR/runs")`` and duckdb's
``read_parquet('DIR/runs/*.parquet')`` read the folder directly. A metric that a run does not have
(a failed run, or no ABS phase to measure) is null, never NaN. Units and descriptions are in the
schema: each field's metadata has ``unit`` and ``description`` (SI units; a varied column keeps the
unit the spec wrote it in, and says so).

On a local disk a part is written to a hidden temporary file and renamed, so a part is either
complete or absent; on an object store a part appears when its upload completes. A run's time series
is written before its row, so a stored row always has its series. Small parts are merged
(:mod:`cosim.sweep.index`) so that a folder of a million rows stays a few dozen files.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import time
import uuid
from pathlib import Path
from typing import Any, Iterable

RUNS, SERIES = "runs", "series"
STATUS_OK, STATUS_FAILED = "ok", "failed"
#: Kinds of failure (the ``failure`` column): the model's are final, the infrastructure's are retried.
MODEL, INFRASTRUCTURE = "model", "infrastructure"
#: Columns of every row besides the varied parameters and the metrics: name -> (type, unit, description).
FIXED_COLUMNS = {
    "run_id": ("string", "", "key of the run: SHA-256 (24 hex digits) of what decides its result (the FMUs' "
                             "result fingerprints, the system, the algorithm and stop settings, the parameters)"),
    "case": ("string", "", "label of the run's system in the spec"),
    "system": ("string", "", "the system: a name of cosim.registry or an .ssp/.ssd path"),
    "status": ("string", "", "ok, or failed (see failure and error)"),
    "failure": ("string", "", "null when ok; model: the FMUs or the system failed (a re-run fails the same "
                              "way); infrastructure: a worker died, a disk was full...: retried, and redone by "
                              "the next sweep into the folder"),
    "error": ("string", "", "the FMU's or the worker's message when failed"),
    "stopped_by": ("string", "", "the output that ended the run (stop_when), null if it ran to stop_time"),
    "steps": ("int64", "", "communication steps done"),
    "end_time": ("float64", "s", "simulation time of the last communication point"),
    "fingerprint": ("string", "", "JSON: component -> result fingerprint of its FMU (cosim.build)"),
    "worker": ("string", "", "host:pid of the worker process that ran it"),
    "wall_time": ("float64", "s", "seconds the run took inside its worker"),
}
HEAD, TAIL = ("run_id", "case", "system"), ("fingerprint", "worker", "wall_time")
STATE = ("status", "failure", "error", "stopped_by", "steps", "end_time")


def _arrow_type(values: Iterable[Any]):
    import pyarrow as pa

    values = list(values)
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pa.float64()
    return pa.string()


def _field(name: str, type_, unit: str, description: str):
    import pyarrow as pa

    return pa.field(name, type_, metadata={"unit": unit, "description": description})


def varied_types(spec) -> dict[str, Any]:
    """The Arrow type of every varied column, from the spec (no run is listed)."""
    import pyarrow as pa

    from .spec import Linspace

    types = {f.name: pa.float64() if isinstance(f.values, Linspace) else _arrow_type(f.values) for f in spec.factors}
    if spec.sample:
        types.update({n: pa.int64() if n in spec.sample.integer else pa.float64() for n in spec.sample.bounds})
    if spec.seed_parameter:
        types["seed"] = pa.int64()
    return types


def schema(spec, columns: dict[str, dict[str, str]] | None = None):
    """The Arrow schema of a sweep's rows: run_id, case, system, every varied column, status, failure,
    error, stopped_by, steps, end_time, the metrics, fingerprint, worker, wall_time; each field with its
    unit and description, the schema with the abs-cosim version."""
    import pyarrow as pa

    from plant.version import __version__

    from .spec import metric_names

    columns = columns or {}
    fields = [_field(n, getattr(pa, FIXED_COLUMNS[n][0])(), *FIXED_COLUMNS[n][1:]) for n in HEAD]
    fields += [_field(k, t, columns.get(k, {}).get("unit", ""), columns.get(k, {}).get("description", "varied"))
               for k, t in varied_types(spec).items() if k not in FIXED_COLUMNS]
    fields += [_field(n, getattr(pa, FIXED_COLUMNS[n][0])(), *FIXED_COLUMNS[n][1:]) for n in STATE]
    fields += [_field(m, pa.float64(), *_metric_text(m)) for m in spec.metrics if m in metric_names()]
    fields += [_field(n, getattr(pa, FIXED_COLUMNS[n][0])(), *FIXED_COLUMNS[n][1:]) for n in TAIL]
    meta = {"abs_cosim_version": __version__, "sweep": spec.name,
            "units": "SI unless a field's unit says otherwise; null = not measured"}
    return pa.schema(fields, metadata={"abs_cosim": json.dumps(meta)})


def _metric_text(name: str) -> tuple[str, str]:
    from .. import metrics

    label, unit, _ = metrics.ALL_COLUMNS[name]
    return ("" if unit == "-" else unit), f"{label} (cosim.metrics; null when the run does not have it)"


def rows_table(rows: list[dict], schema):
    """The rows as a table of ``schema``: missing keys and every NaN are null."""
    import pyarrow as pa

    arrays = []
    for f in schema:
        values = [r.get(f.name) for r in rows]
        if pa.types.is_floating(f.type):
            values = [None if v is None or v != v else v for v in values]
        arrays.append(pa.array(values, type=f.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def series_table(series: list[tuple[str, dict]]):
    """The time series of several runs as one long table: run_id, time, the signals."""
    import numpy as np
    import pyarrow as pa

    names = sorted({k for _, s in series for k in s})
    columns: dict[str, list] = {"run_id": []}
    columns.update({n: [] for n in names})
    for run_id, s in series:
        n = len(s["time"])
        columns["run_id"].append(np.array([run_id] * n, dtype=object))
        for name in names:
            columns[name].append(np.asarray(s[name]) if name in s else np.full(n, np.nan))
    return pa.table({k: np.concatenate(v) for k, v in columns.items()})


class Folder:
    """The output folder, local or an fsspec URL: the few file operations a sweep needs."""

    def __init__(self, location: str | os.PathLike):
        import fsspec
        from fsspec.implementations.local import LocalFileSystem

        self.location = str(location)
        self.fs, self.root = fsspec.core.url_to_fs(self.location)
        self.local = isinstance(self.fs, LocalFileSystem)
        self.root = self.root.rstrip("/") or "/"

    def __str__(self) -> str:
        return self.location

    def path(self, *parts: str) -> str:
        return "/".join([self.root, *parts])

    def exists(self, *parts: str) -> bool:
        return self.fs.exists(self.path(*parts))

    def make(self) -> None:
        for sub in (RUNS, SERIES):
            self.fs.makedirs(self.path(sub), exist_ok=True)

    def parts(self, sub: str = RUNS) -> list[str]:
        """The paths of the finished parts in ``sub``, in name (= time) order."""
        try:
            names = self.fs.ls(self.path(sub), detail=False)
        except FileNotFoundError:
            return []
        return sorted(n for n in names if n.rsplit("/", 1)[-1].startswith("part-") and n.endswith(".parquet"))

    def write(self, name: str, data: bytes) -> str:
        """Write ``data`` as ``name`` (relative to the folder) atomically; returns the path. On a
        failure (a full disk) nothing is left behind and the error names the file."""
        final = self.path(name)
        if not self.local:
            self.fs.pipe_file(final, data)
            return final
        head, tail = final.rsplit("/", 1)
        tmp = f"{head}/.{tail}.tmp"
        try:
            with open(tmp, "wb") as f:
                f.write(data)
            os.replace(tmp, final)
        except OSError as error:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise OSError(error.errno, f"{error.strerror or error}: {tmp}") from None
        return final

    def read_text(self, name: str) -> str:
        with self.fs.open(self.path(name), "r", encoding="utf-8") as f:
            return f.read()

    def remove(self, paths: list[str]) -> None:
        for p in paths:
            with contextlib.suppress(OSError):
                self.fs.rm_file(p)

    def clean(self) -> None:
        """Remove what a write cut off by a kill left (hidden temporary files)."""
        if not self.local:
            return
        for sub in (RUNS, SERIES, ""):
            folder = Path(self.path(sub)) if sub else Path(self.root)
            for stale in folder.glob(".*.tmp"):
                stale.unlink(missing_ok=True)


def table_bytes(table) -> bytes:
    import pyarrow.parquet as pq

    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    return buffer.getvalue()


def part_name(writer: str, count: int) -> str:
    return f"part-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{writer}-{count:05d}.parquet"


def write_rows(folder: Folder, writer: str, count: int, rows: list[dict], schema,
               series: list[tuple[str, dict]] | None = None) -> None:
    """One part of ``rows`` (and first their series, if any) into ``folder``."""
    name = part_name(writer, count)
    if series:
        folder.write(f"{SERIES}/{name}", table_bytes(series_table(series)))
    folder.write(f"{RUNS}/{name}", table_bytes(rows_table(rows, schema)))


def read_part(folder: Folder, path: str, columns: list[str] | None = None):
    import pyarrow.parquet as pq

    with folder.fs.open(path, "rb") as f:
        return pq.read_table(f, columns=columns)


def stored_ids(out: str | os.PathLike) -> set[str]:
    """Keys of the runs stored in ``out`` (a sweep folder), of any status."""
    folder = Folder(out)
    ids: set[str] = set()
    for part in folder.parts(RUNS):
        ids.update(read_part(folder, part, ["run_id"]).column("run_id").to_pylist())
    return ids


class Store:
    """Buffers rows and writes a part every ``rows`` rows or ``seconds`` seconds (and at the end, and
    on an interrupt): a killed client loses at most the last few seconds of rows, which a resume redoes.
    ``on_part`` is called after each part (the sweep merges small parts from there)."""

    def __init__(self, folder: Folder, schema, rows: int = 500, seconds: float = 5.0, on_part=None):
        self.folder = folder
        self.schema = schema
        self.rows, self.seconds = rows, seconds
        self.buffer: list[dict] = []
        self.series: list[tuple[str, dict]] = []
        self.last = time.monotonic()
        self.count = 0
        self.token = uuid.uuid4().hex[:8]
        self.on_part = on_part

    def add(self, row: dict, series: dict | None = None) -> None:
        self.buffer.append(row)
        if series is not None:
            self.series.append((row["run_id"], series))
        if len(self.buffer) >= self.rows or time.monotonic() - self.last >= self.seconds:
            self.flush()

    def flush(self) -> None:
        self.last = time.monotonic()
        if not self.buffer:
            return
        rows, series = self.buffer, self.series
        self.buffer, self.series = [], []
        write_rows(self.folder, self.token, self.count, rows, self.schema, series)
        self.count += 1
        if self.on_part:
            self.on_part()
