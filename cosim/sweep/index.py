"""What a sweep folder holds, in 13 bytes per run: the index a resume checks its runs against, and the
merging of small parts.

A run key (24 hex digits) is kept as its 12 bytes (numpy ``V12``, sorted: a lookup is a binary search)
with one byte of state: ok, failed (the model's failure: final) or lost (an infrastructure failure:
redone). A run stored more than once (redone after an infrastructure failure, ``--retry-failed``, or a
merge cut off by a kill) counts by its best row: ok over failed over lost, then the last written.

:func:`compact` keeps the folder few files: parts smaller than :data:`PART_ROWS` rows are merged into
parts of up to that size, and rows that a better row of the same run supersedes are dropped, so that
a reader of the folder (pandas, polars, duckdb) sees every run once. It only removes parts it has
read and rewritten, so workers may keep writing new parts meanwhile.
"""
from __future__ import annotations

import binascii
import uuid
from dataclasses import dataclass, field

import numpy as np

from .store import INFRASTRUCTURE, RUNS, STATUS_OK, Folder, part_name, read_part, table_bytes

LOST, FAILED, OK = 0, 1, 2
#: The target size of a merged part [rows]: ~15 MB of Arrow in memory while it is written, a few MB on disk.
PART_ROWS = 100_000
#: Merge the small parts once there are this many (during a sweep; at its end every small part).
MAX_SMALL_PARTS = 32
KEY = np.dtype("V12")


def keys(ids) -> np.ndarray:
    """Run keys (24-hex-digit strings: a list, or a pyarrow string array) as 12-byte keys."""
    import pyarrow as pa

    if isinstance(ids, (pa.Array, pa.ChunkedArray)):
        chunks = ids.chunks if isinstance(ids, pa.ChunkedArray) else [ids]
        return np.concatenate([_chunk_keys(c) for c in chunks] + [np.empty(0, KEY)])
    raw = "".join(ids)
    if len(raw) != 24 * len(ids):
        raise ValueError("a run key is not 24 hex digits")
    return np.frombuffer(binascii.unhexlify(raw), dtype=KEY)


def _chunk_keys(chunk) -> np.ndarray:
    """The keys of one Arrow string array, read from its buffers (no Python string per row)."""
    if chunk.null_count or not len(chunk):
        return keys([v for v in chunk.to_pylist() if v is not None])
    offsets = np.frombuffer(chunk.buffers()[1], dtype=np.int32)[chunk.offset:chunk.offset + len(chunk) + 1]
    if not np.all(np.diff(offsets) == 24):
        return keys(chunk.to_pylist())
    data = memoryview(chunk.buffers()[2])[offsets[0]:offsets[-1]]
    return np.frombuffer(binascii.unhexlify(data), dtype=KEY)


def states(table) -> np.ndarray:
    """ok / failed / lost of every row of a table with ``status`` and (if present) ``failure``."""
    import pyarrow.compute as pc

    ok = pc.equal(table.column("status"), STATUS_OK).to_numpy(zero_copy_only=False)
    lost = np.zeros(len(ok), bool)
    if "failure" in table.column_names:
        lost = pc.fill_null(pc.equal(table.column("failure"), INFRASTRUCTURE), False).to_numpy(zero_copy_only=False)
    return np.where(ok, OK, np.where(lost, LOST, FAILED)).astype(np.int8)


def _best(k: np.ndarray, s: np.ndarray, order_key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per distinct key, the index of its best row (highest state, then highest ``order_key``), and
    a mask of the rows that a better row supersedes."""
    rank = np.unique(k, return_inverse=True)[1].ravel()
    order = np.lexsort((order_key, s, rank))
    last = np.r_[rank[order][1:] != rank[order][:-1], True]
    best = order[last]
    superseded = np.ones(len(k), bool)
    superseded[best] = False
    return best, superseded


def best_rows(table) -> np.ndarray:
    """Indices of one row per run of ``table`` (its best), in the table's order."""
    if not len(table):
        return np.arange(0)
    best, _ = _best(keys(table.column("run_id")), states(table), np.arange(len(table)))
    return np.sort(best)


@dataclass
class Index:
    """The runs stored in a folder: sorted 12-byte keys and the state of each."""

    keys: np.ndarray = field(default_factory=lambda: np.empty(0, KEY))
    state: np.ndarray = field(default_factory=lambda: np.empty(0, np.int8))
    rows: int = 0                                    # rows in the folder (duplicates counted)
    parts: dict[str, int] = field(default_factory=dict)       # part path -> rows
    stale: dict[str, np.ndarray] = field(default_factory=dict)  # part path -> its superseded rows

    @classmethod
    def load(cls, folder: Folder) -> "Index":
        """Read the key, status and failure columns of every part."""
        paths = folder.parts(RUNS)
        k, s, part, pos = [], [], [], []
        index = cls()
        for n, path in enumerate(paths):
            table = read_part(folder, path, _columns(folder, path))
            index.parts[path] = len(table)
            k.append(keys(table.column("run_id")))
            s.append(states(table))
            part.append(np.full(len(table), n, np.int32))
            pos.append(np.arange(len(table), dtype=np.int32))
        if not paths or not sum(index.parts.values()):
            return index
        all_k, all_s = np.concatenate(k), np.concatenate(s)
        all_part, all_pos = np.concatenate(part), np.concatenate(pos)
        del k, s, part, pos
        best, superseded = _best(all_k, all_s, all_part.astype(np.int64) << 32 | all_pos)   # best: key order
        index.keys, index.state, index.rows = all_k[best].copy(), all_s[best].copy(), len(all_k)
        for n in np.unique(all_part[superseded]):
            index.stale[paths[n]] = all_pos[superseded & (all_part == n)]
        return index

    def __len__(self) -> int:
        return len(self.keys)

    def lookup(self, ids) -> np.ndarray:
        """The state of each of the run keys ``ids`` (-1: not stored)."""
        q = keys(ids)
        out = np.full(len(q), -1, np.int8)
        if not len(self.keys) or not len(q):
            return out
        i = np.minimum(np.searchsorted(self.keys, q), len(self.keys) - 1)
        found = self.keys[i] == q
        out[found] = self.state[i[found]]
        return out

    def count(self, state: int) -> int:
        return int(np.count_nonzero(self.state == state))


def _columns(folder: Folder, path: str) -> list[str]:
    import pyarrow.parquet as pq

    with folder.fs.open(path, "rb") as f:
        names = pq.ParquetFile(f).schema_arrow.names
    return [c for c in ("run_id", "status", "failure") if c in names]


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
