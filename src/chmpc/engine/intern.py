"""The exact map from state rows to integer ids behind :class:`chmpc.engine.graph.GameGraph`.

Two rows are the same state when their float64 bit patterns are equal (the graph adds 0.0
first, so -0.0 and 0.0 are one state). Ids are 0, 1, 2, ... in order of first appearance:
within one batch, a new row gets its id where it first occurs. :class:`StateIndex` keeps the
map in one of two forms with the same ids: a compiled open-addressing hash table over the rows'
64-bit words (numba) or a Python dict keyed by the rows' bytes (the reference).
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.backend import jit, use_compiled

_EMPTY = -1


@jit
def _mix(z: np.uint64) -> np.uint64:
    """The splitmix64 finalizer: every output bit depends on every input bit (state rows are
    floats whose low mantissa bits are mostly zero, so a weaker mix would crowd the table)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@jit
def _hash(row: np.ndarray) -> np.uint64:
    """A 64-bit hash of a row's words: one splitmix64 round per word."""
    h = np.uint64(0x9E3779B97F4A7C15)
    for d in range(len(row)):
        h = _mix(h ^ np.uint64(row[d]))
    return h


@jit
def _same(a: np.ndarray, b: np.ndarray) -> bool:
    for d in range(len(a)):
        if a[d] != b[d]:
            return False
    return True


@jit
def _place(table: np.ndarray, keys: np.ndarray, row: np.ndarray) -> tuple[int, int]:
    """(slot, id) of ``row``: the slot holding its id, or the empty slot where it belongs (id -1)."""
    mask = np.uint64(len(table) - 1)
    slot = np.int64(_hash(row) & mask)
    while True:
        j = table[slot]
        if j == _EMPTY or _same(keys[j], row):
            return slot, j
        slot = np.int64((np.uint64(slot) + np.uint64(1)) & mask)


@jit
def _insert(table: np.ndarray, keys: np.ndarray, n_keys: int, batch: np.ndarray, start: int,
            ids: np.ndarray, new_pos: np.ndarray, n_new: int) -> tuple[int, int]:
    """Ids of the rows ``batch[start:]`` (into ``ids``), adding the new ones after the known keys
    (``n_keys`` before this batch, ``n_new`` added from it so far: their rows copied into
    ``keys``, their positions in ``batch`` into ``new_pos``). Stops before a new key would fill
    ``keys`` or the table beyond half; returns (rows done, keys added from the batch)."""
    limit = min(len(keys), len(table) // 2)
    for i in range(start, len(batch)):
        slot, j = _place(table, keys, batch[i])
        if j == _EMPTY:
            j = n_keys + n_new
            if j >= limit:
                return i, n_new
            keys[j] = batch[i]
            table[slot] = j
            new_pos[n_new] = i
            n_new += 1
        ids[i] = j
    return len(batch), n_new


@jit
def _rehash(table: np.ndarray, keys: np.ndarray, n_keys: int) -> None:
    """Enter keys 0..n_keys-1 (distinct) into the empty ``table``."""
    for j in range(n_keys):
        slot, _ = _place(table, keys, keys[j])
        table[slot] = j


class StateIndex:
    """Ids of state rows of ``dim`` numbers, added in order of first appearance; ``backend``
    "auto" (compiled when numba is installed), "numba" or "numpy" (the dict)."""

    def __init__(self, dim: int, backend: str = "auto") -> None:
        self.dim = int(dim)
        self.compiled = use_compiled(backend)
        self.n = 0
        if self.compiled:
            self._keys = np.zeros((64, self.dim), dtype=np.int64)
            self._table = np.full(128, _EMPTY, dtype=np.int64)
        else:
            self._dict: dict[bytes, int] = {}

    def get_one(self, row: FloatArray) -> int | None:
        """The id of one row (contiguous float64, normalized), or None when it is new."""
        if not self.compiled:
            return self._dict.get(row.tobytes())
        _, j = _place(self._table, self._keys, row.view(np.int64))
        return None if j == _EMPTY else int(j)

    def add(self, rows: FloatArray) -> tuple[IntArray, IntArray]:
        """(ids of ``rows``, positions in ``rows`` of the rows that were new, in id order)."""
        rows = np.ascontiguousarray(rows, dtype=np.float64).reshape(-1, self.dim)
        return self._add_compiled(rows) if self.compiled else self._add_dict(rows)

    def _add_dict(self, rows: FloatArray) -> tuple[IntArray, IntArray]:
        ids = np.empty(len(rows), dtype=np.int64)
        new_pos = []
        index = self._dict
        for i, key in enumerate(rows.view(np.dtype((np.void, 8 * self.dim))).ravel().tolist()):
            got = index.get(key)
            if got is None:
                got = index[key] = len(index)
                new_pos.append(i)
            ids[i] = got
        self.n = len(index)
        return ids, np.asarray(new_pos, dtype=np.int64)

    def _add_compiled(self, rows: FloatArray) -> tuple[IntArray, IntArray]:
        ids = np.empty(len(rows), dtype=np.int64)
        new_pos = np.empty(len(rows), dtype=np.int64)
        words = rows.view(np.int64)
        done, added = 0, 0
        while True:
            done, added = _insert(self._table, self._keys, self.n, words, done, ids, new_pos, added)
            if done == len(rows):
                break
            self._grow(self.n + added)  # full: double the keys and the table, then go on
        self.n += int(added)
        return ids, new_pos[:added]

    def _grow(self, n: int) -> None:
        """Double the key store and the hash table, rehashing the first ``n`` keys."""
        keys = np.zeros((2 * len(self._keys), self.dim), dtype=np.int64)
        keys[: len(self._keys)] = self._keys
        self._keys = keys
        self._table = np.full(2 * len(self._table), _EMPTY, dtype=np.int64)
        _rehash(self._table, self._keys, n)
