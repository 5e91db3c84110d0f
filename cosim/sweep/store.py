"""The results of a sweep: a Parquet dataset written in parts as runs finish.

Layout of the output folder::

    runs/part-<time>-<n>.parquet      one row per run (columns: see :func:`schema`)
    series/part-<time>-<n>.parquet    with ``signals``: one row per run and communication point
    spec.toml                         the spec of the last sweep into the folder
    sweep.json                        its name, the runs planned and done

A part is written to a hidden temporary file and renamed, so a part is either complete or absent:
an interrupted sweep keeps every part written. The run key (``run_id``) is a hash of the run's
parameters and the FMUs' fingerprints; a sweep into a folder skips every run whose key is stored.
"""
from __future__ import annotations

import os
import time
import uuid
from pathlib import Path
from typing import Any, Iterable

RUNS, SERIES = "runs", "series"
#: Columns of every row besides the varied parameters and the metrics.
FIXED_COLUMNS = (("run_id", "string"), ("case", "string"), ("system", "string"), ("status", "string"),
                 ("error", "string"), ("stopped_by", "string"), ("steps", "int64"), ("end_time", "float64"),
                 ("fingerprint", "string"), ("worker", "string"), ("wall_time", "float64"))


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


def schema(runs, metrics: Iterable[str]):
    """The Arrow schema of the rows of ``runs``: run_id, case, system, every varied column (typed from
    its values), status, error, stopped_by, steps, end_time, the metrics, fingerprint, worker, wall_time."""
    import pyarrow as pa

    columns: dict[str, list] = {}
    for r in runs:
        for k, v in r.columns.items():
            columns.setdefault(k, []).append(v)
    fixed = dict(FIXED_COLUMNS)
    fields = [pa.field(n, pa.string()) for n in ("run_id", "case", "system")]
    fields += [pa.field(k, _arrow_type(v)) for k, v in columns.items() if k not in fixed]
    fields += [pa.field(n, getattr(pa, fixed[n])()) for n in ("status", "error", "stopped_by", "steps", "end_time")]
    fields += [pa.field(m, pa.float64()) for m in metrics]
    fields += [pa.field(n, getattr(pa, fixed[n])()) for n in ("fingerprint", "worker", "wall_time")]
    return pa.schema(fields)


def _parts(folder: Path) -> list[Path]:
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


def stored_ids(out: str | Path) -> set[str]:
    """Keys of the runs stored in ``out`` (a sweep folder)."""
    import pyarrow.parquet as pq

    ids: set[str] = set()
    for part in _parts(Path(out) / RUNS):
        ids.update(pq.read_table(part, columns=["run_id"]).column("run_id").to_pylist())
    return ids


def read(out: str | Path, what: str = RUNS):
    """Every row stored in ``out`` as one Arrow table (schemas of the parts unified)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(p) for p in _parts(Path(out) / what)]
    if not tables:
        raise FileNotFoundError(f"no results in {Path(out) / what}")
    return pa.concat_tables(tables, promote_options="default")


class Store:
    """Buffers rows and writes a part every ``rows`` rows or ``seconds`` seconds (and at the end, and
    on an interrupt): a killed client loses at most the last few seconds of rows, which a resume redoes."""

    def __init__(self, out: str | Path, schema, rows: int = 500, seconds: float = 5.0):
        self.out = Path(out)
        self.schema = schema
        self.rows, self.seconds = rows, seconds
        self.buffer: list[dict] = []
        self.series: list[tuple[str, dict]] = []
        self.last = time.monotonic()
        self.count = 0
        self.token = uuid.uuid4().hex[:8]
        for sub in (RUNS, SERIES):
            (self.out / sub).mkdir(parents=True, exist_ok=True)
            for stale in (self.out / sub).glob(".part-*.tmp"):     # a write cut off by a kill
                stale.unlink(missing_ok=True)
        self.written: set[str] = stored_ids(self.out)

    def add(self, row: dict, series: dict | None = None) -> bool:
        """Buffer ``row`` (False, and nothing kept, if its run is already stored)."""
        if row["run_id"] in self.written:
            return False
        self.written.add(row["run_id"])
        self.buffer.append(row)
        if series is not None:
            self.series.append((row["run_id"], series))
        if len(self.buffer) >= self.rows or time.monotonic() - self.last >= self.seconds:
            self.flush()
        return True

    def _write(self, sub: str, table) -> None:
        import pyarrow.parquet as pq

        name = f"part-{time.strftime('%Y%m%dT%H%M%S')}-{self.token}-{self.count:05d}.parquet"
        tmp = self.out / sub / f".{name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.out / sub / name)

    def flush(self) -> None:
        import numpy as np
        import pyarrow as pa

        self.last = time.monotonic()
        if not self.buffer:
            return
        rows = [{f.name: r.get(f.name) for f in self.schema} for r in self.buffer]
        self._write(RUNS, pa.Table.from_pylist(rows, schema=self.schema))
        if self.series:
            names = sorted({k for _, s in self.series for k in s})
            columns: dict[str, list] = {"run_id": []}
            columns.update({n: [] for n in names})
            for run_id, s in self.series:
                n = len(s["time"])
                columns["run_id"].append(np.array([run_id] * n, dtype=object))
                for name in names:
                    columns[name].append(np.asarray(s[name]) if name in s else np.full(n, np.nan))
            self._write(SERIES, pa.table({k: np.concatenate(v) for k, v in columns.items()}))
        self.count += 1
        self.buffer, self.series = [], []
