"""What a sweep folder holds, in 13 bytes per run: the index a resume checks its runs against, and the
merging of small parts.

A run key (24 hex digits) is kept as its 12 bytes (two sorted numpy arrays: a lookup is a binary
search) with one byte of state: ok, failed (the model's failure: final) or lost (an infrastructure failure:
redone). A run stored more than once (redone after an infrastructure failure, ``--retry-failed``, or a
merge cut off by a kill) counts by its best row: ok over failed over lost, then the last written.

:func:`compact` keeps the folder few files: parts smaller than :data:`PART_ROWS` rows are merged into
parts of up to that size, and rows that a better row of the same run supersedes are dropped, so that
a reader of the folder (pandas, polars, duckdb) sees every run once. It only removes parts it has
read and rewritten, so workers may keep writing new parts meanwhile.
"""
from __future__ import annotations

import binascii
import contextlib
import os
import uuid
from dataclasses import dataclass, field

import numpy as np

from .store import INFRASTRUCTURE, RUNS, STATUS_OK, Folder, part_name, read_part, table_bytes

LOST, FAILED, OK = 0, 1, 2
#: The target size of a merged part [rows]: ~15 MB of Arrow in memory while it is written, a few MB on disk.
PART_ROWS = 100_000
#: Merge the small parts once there are this many (during a sweep; at its end every small part).
MAX_SMALL_PARTS = 32
#: A run key's 12 bytes as read from its hex digits: the first 8 and the last 4, big-endian, so that
#: sorting (hi, lo) as numbers sorts the keys.
RAW = np.dtype([("hi", ">u8"), ("lo", ">u4")])
Keys = tuple  # (hi: uint64 array, lo: uint32 array)


def keys(ids) -> Keys:
    """Run keys (24-hex-digit strings: a list, or a pyarrow string array) as (hi, lo) arrays."""
    import pyarrow as pa

    if isinstance(ids, (pa.Array, pa.ChunkedArray)):
        chunks = ids.chunks if isinstance(ids, pa.ChunkedArray) else [ids]
        parts = [_chunk_keys(c) for c in chunks]
        return (np.concatenate([h for h, _ in parts] + [np.empty(0, np.uint64)]),
                np.concatenate([lo for _, lo in parts] + [np.empty(0, np.uint32)]))
    raw = "".join(ids)
    if len(raw) != 24 * len(ids):
        raise ValueError("a run key is not 24 hex digits")
    return _split(binascii.unhexlify(raw))


def _split(data) -> Keys:
    both = np.frombuffer(data, dtype=RAW)
    return both["hi"].astype(np.uint64), both["lo"].astype(np.uint32)


def _chunk_keys(chunk) -> Keys:
    """The keys of one Arrow string array, read from its buffers (no Python string per row)."""
    if chunk.null_count or not len(chunk):
        return keys([v for v in chunk.to_pylist() if v is not None])
    offsets = np.frombuffer(chunk.buffers()[1], dtype=np.int32)[chunk.offset:chunk.offset + len(chunk) + 1]
    if not np.all(np.diff(offsets) == 24):
        return keys(chunk.to_pylist())
    return _split(binascii.unhexlify(memoryview(chunk.buffers()[2])[offsets[0]:offsets[-1]]))


def states(table) -> np.ndarray:
    """ok / failed / lost of every row of a table with ``status`` and (if present) ``failure``."""
    ok = _equals(table.column("status"), STATUS_OK)
    lost = np.zeros(len(ok), bool)
    if "failure" in table.schema.names:
        lost = _equals(table.column("failure"), INFRASTRUCTURE)
    return np.where(ok, OK, np.where(lost, LOST, FAILED)).astype(np.int8)


def _equals(column, text: str) -> np.ndarray:
    """``column == text`` (null: False) for an Arrow string column, read from its buffers:
    pyarrow.compute would cost the resume 25 MB of memory for its first use."""
    import pyarrow as pa

    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    out = [_chunk_equals(c, text.encode()) for c in chunks]
    return np.concatenate(out) if out else np.zeros(0, bool)


def _chunk_equals(chunk, want: bytes) -> np.ndarray:
    n = len(chunk)
    if chunk.null_count == n:
        return np.zeros(n, bool)
    if not (chunk.type == "string" or str(chunk.type) == "string"):
        return np.array([v == want.decode() for v in chunk.to_pylist()], bool)
    validity, offsets, data = chunk.buffers()[:3]
    offsets = np.frombuffer(offsets, dtype=np.int32)[chunk.offset:chunk.offset + n + 1]
    data = np.frombuffer(data, dtype=np.uint8) if data is not None else np.zeros(0, np.uint8)
    starts = offsets[:-1]
    hit = np.diff(offsets) == len(want)
    for k, byte in enumerate(want):
        hit[hit] = data[starts[hit] + k] == byte
    if validity is not None and chunk.null_count:
        valid = np.unpackbits(np.frombuffer(validity, dtype=np.uint8), bitorder="little")[chunk.offset:chunk.offset + n]
        hit &= valid.astype(bool)
    return hit


def _best(k: Keys, s: np.ndarray, written: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Per distinct key, the index of its best row (highest state, then the last written: ``written``
    is (part, position) or (position,)), in key order, and a mask of the rows a better row supersedes."""
    hi, lo = k
    order = np.lexsort((*reversed(written), s, lo, hi))
    h, low = hi[order], lo[order]
    last = np.r_[(h[1:] != h[:-1]) | (low[1:] != low[:-1]), True]
    best = order[last]
    superseded = np.ones(len(hi), bool)
    superseded[best] = False
    return best, superseded


def best_rows(table) -> np.ndarray:
    """Indices of one row per run of ``table`` (its best), in the table's order."""
    if not len(table):
        return np.arange(0)
    best, _ = _best(keys(table.column("run_id")), states(table), (np.arange(len(table)),))
    return np.sort(best)


def read(out: str | os.PathLike, what: str = RUNS):
    """Every row stored in ``out`` as one Arrow table (the parts' schemas unified). Runs: one row per
    run (a run redone after an infrastructure failure, or with --retry-failed, shows its last row)."""
    import pyarrow as pa

    folder = Folder(out)
    tables = [read_part(folder, p) for p in folder.parts(what)]
    if not tables:
        raise FileNotFoundError(f"no results in {folder.path(what)}")
    table = pa.concat_tables(tables, promote_options="default")
    if what == RUNS:
        table = table.take(best_rows(table))
    return table


@dataclass
class Index:
    """The runs stored in a folder: their keys sorted (hi, lo) and the state of each."""

    hi: np.ndarray = field(default_factory=lambda: np.empty(0, np.uint64))
    lo: np.ndarray = field(default_factory=lambda: np.empty(0, np.uint32))
    state: np.ndarray = field(default_factory=lambda: np.empty(0, np.int8))
    rows: int = 0                                    # rows in the folder (duplicates counted)
    parts: dict[str, int] = field(default_factory=dict)       # part path -> rows
    stale: dict[str, np.ndarray] = field(default_factory=dict)  # part path -> its superseded rows

    @classmethod
    def load(cls, folder: Folder) -> "Index":
        """Read the key, status and failure columns of every part, a batch of rows at a time."""
        paths = folder.parts(RUNS)
        his, los, s, part, pos = [], [], [], [], []
        index = cls()
        for n, path in enumerate(paths):
            count = 0
            for batch in _batches(folder, path):
                hi, lo = keys(batch.column("run_id"))
                his.append(hi)
                los.append(lo)
                s.append(states(batch))
                part.append(np.full(len(batch), n, np.int32))
                pos.append(np.arange(count, count + len(batch), dtype=np.int32))
                count += len(batch)
            index.parts[path] = count
        if not sum(index.parts.values()):
            return index
        all_hi, all_lo, all_s = np.concatenate(his), np.concatenate(los), np.concatenate(s)
        all_part, all_pos = np.concatenate(part), np.concatenate(pos)
        del his, los, s, part, pos
        best, superseded = _best((all_hi, all_lo), all_s, (all_part, all_pos))
        index.hi, index.lo, index.state = all_hi[best], all_lo[best], all_s[best]
        index.rows = len(all_hi)
        for n in np.unique(all_part[superseded]):
            index.stale[paths[n]] = all_pos[superseded & (all_part == n)]
        return index

    def __len__(self) -> int:
        return len(self.hi)

    def lookup(self, ids) -> np.ndarray:
        """The state of each of the run keys ``ids`` (-1: not stored)."""
        qhi, qlo = keys(ids)
        out = np.full(len(qhi), -1, np.int8)
        if not len(self.hi) or not len(qhi):
            return out
        i = np.searchsorted(self.hi, qhi)
        at = np.minimum(i, len(self.hi) - 1)
        same_hi = self.hi[at] == qhi
        found = same_hi & (self.lo[at] == qlo)
        out[found] = self.state[at[found]]
        for q in np.flatnonzero(same_hi & ~found):       # two keys with the same first 8 bytes: rare
            j = int(at[q]) + 1
            while j < len(self.hi) and self.hi[j] == qhi[q]:
                if self.lo[j] == qlo[q]:
                    out[q] = self.state[j]
                    break
                j += 1
        return out

    def count(self, state: int) -> int:
        return int(np.count_nonzero(self.state == state))


#: Rows read at a time (reading a whole part at once costs tens of MB more memory).
BATCH_ROWS = 65536


def _batches(folder: Folder, path: str):
    """The run_id, status and failure columns of one part, in batches."""
    import pyarrow.parquet as pq

    with contextlib.ExitStack() as stack:
        source = path if folder.local else stack.enter_context(folder.fs.open(path, "rb"))
        parquet = pq.ParquetFile(source)
        names = [c for c in ("run_id", "status", "failure") if c in parquet.schema_arrow.names]
        yield from parquet.iter_batches(batch_size=BATCH_ROWS, columns=names)


def _rows(folder: Folder, path: str) -> int:
    import pyarrow.parquet as pq

    with folder.fs.open(path, "rb") as f:
        return pq.ParquetFile(f).metadata.num_rows


def compact(folder: Folder, writer: str, final: bool = False, index: Index | None = None,
            part_rows: int = PART_ROWS, max_small: int = MAX_SMALL_PARTS) -> int:
    """Merge the small parts of ``folder`` (once there are ``max_small`` of them, or every one with
    ``final``) and, with an ``index`` (a fresh :meth:`Index.load`), drop superseded rows. Returns the
    number of parts removed."""
    import pyarrow as pa

    stale = index.stale if index else {}
    sizes = dict(index.parts) if index else {p: _rows(folder, p) for p in folder.parts(RUNS)}
    small = [p for p, n in sizes.items() if n < part_rows or p in stale]
    if len(small) < (2 if final else max_small) and not stale:
        return 0
    removed, total, count = 0, 0, 0
    group: list[str] = []
    token = f"{writer}-{uuid.uuid4().hex[:6]}"
    for path in small + [None]:
        rows = sizes.get(path, 0) - len(stale.get(path, ())) if path else 0
        if path is not None and (not group or total + rows <= part_rows):
            group.append(path)
            total += rows
            continue
        if len(group) > 1 or any(p in stale for p in group):
            tables = [_fresh(folder, p, stale.get(p)) for p in group]
            merged = pa.concat_tables(tables, promote_options="default")
            merged = merged.take(best_rows(merged))
            if len(merged):
                folder.write(f"{RUNS}/{part_name(token, count)}", table_bytes(merged))
                count += 1
            folder.remove(group)
            removed += len(group)
        group, total = ([path], rows) if path else ([], 0)
    return removed


def _fresh(folder: Folder, path: str, drop: np.ndarray | None):
    table = read_part(folder, path)
    if drop is None or not len(drop):
        return table
    keep = np.ones(len(table), bool)
    keep[drop] = False
    return table.filter(keep)
