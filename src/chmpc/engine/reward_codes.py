"""The lattice builder's reward store: R^i(e, h, u^1, u^2) as codes into its distinct values.

A driving game's rewards take a few hundred distinct values over millions of entries (penalties
and speed terms on a lattice of 0.5 m and integer speeds), so :class:`RewardCodes` keeps a
table of the distinct floats and one small unsigned code per entry: two bytes an entry where
a dense store took nine (the float and a "known" flag), exactly (codes number bit patterns,
so ``values[codes]`` is the float that was put, -0.0 and NaN included). Code 0 means "not
computed yet" and reads 0.0, as the zeros of a dense store did (a term of probability 0 may
be multiplied by it: 0 * 0.0, never 0 * NaN). The codes widen from uint16 to uint32 when a
game has more than 65 535 distinct rewards (a continuous-valued game's), and stay exact.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray

#: Distinct values the uint16 codes number (code 0 is "unknown").
_U16_VALUES = int(np.iinfo(np.uint16).max)
#: Codes per block when renumbering a rectangle (bounds the temporaries).
_BLOCK_CODES = 1 << 24


class RewardCodes:
    """R^i on a rectangle (ne, nh, |U^1|, |U^2|): ``codes`` (0 = unknown) into ``values``
    (``values[0]`` = 0.0 is what an unknown entry reads, never a reward's code)."""

    def __init__(self, shape: tuple[int, int, int, int]) -> None:
        self.codes: np.ndarray = np.zeros(shape, dtype=np.uint16)
        self.values: FloatArray = np.zeros(1)
        self._bits = np.zeros(0, dtype=np.uint64)  # the distinct bit patterns, sorted
        self._code_of = np.zeros(0, dtype=np.int64)  # their codes, aligned with _bits

    @property
    def shape(self) -> tuple[int, ...]:
        return self.codes.shape

    def put(self, flat: IntArray, values: FloatArray) -> None:
        """R at the entries of flat (C-order) indices ``flat`` := ``values``."""
        bits = np.ascontiguousarray(values, dtype=np.float64).view(np.uint64).reshape(-1)
        distinct, inverse = np.unique(bits, return_inverse=True)
        self.codes.reshape(-1)[flat] = self._codes_of(distinct)[inverse]

    def _codes_of(self, distinct: np.ndarray) -> IntArray:
        """The codes of sorted distinct bit patterns, numbering the new ones."""
        pos = np.minimum(np.searchsorted(self._bits, distinct), max(len(self._bits) - 1, 0))
        seen = (self._bits[pos] == distinct) if len(self._bits) else np.zeros(len(distinct), dtype=np.bool_)
        new = distinct[~seen]
        if len(new):
            first = len(self.values)
            self.values = np.concatenate([self.values, new.view(np.float64)])
            if len(self.values) - 1 > _U16_VALUES and self.codes.dtype == np.uint16:
                self.codes = self.codes.astype(np.uint32)
            merged = np.concatenate([self._bits, new])
            order = np.argsort(merged, kind="stable")
            self._bits = merged[order]
            self._code_of = np.concatenate([self._code_of, np.arange(first, len(self.values))])[order]
            pos = np.searchsorted(self._bits, distinct)
        return self._code_of[pos]

    def known(self) -> np.ndarray:
        """Whether each entry was computed (bool, the store's shape)."""
        return self.codes != 0

    def at(self, e: IntArray, h: IntArray) -> FloatArray:
        """R rows (n, |U^1|, |U^2|) at (e, h); 0.0 where not computed."""
        return self.values[self.codes[e, h]]

    def table(self) -> FloatArray:
        """The whole store as floats (0.0 where not computed): for small games and tests."""
        return self.values[self.codes]

    def recoded(self, ne: int, nh: int) -> tuple[FloatArray, np.ndarray]:
        """(values, codes) of the rectangle [0, ne) x [0, nh) alone, numbered afresh from 0 in
        the smallest unsigned type: ``values[codes]`` equals it bit for bit. ValueError where an
        entry of it was not computed."""
        part = self.codes[:ne, :nh]
        step = max(1, _BLOCK_CODES // max(1, part[:1].size))  # lattice rows per block
        used = np.zeros(len(self.values), dtype=np.bool_)
        for start in range(0, ne, step):
            used[np.unique(part[start: start + step])] = True
        if used[0]:
            raise ValueError("an entry of the rectangle was not computed")
        renumber = np.cumsum(used) - 1
        n_used = int(used.sum())
        dtype = next(t for t in (np.uint8, np.uint16, np.uint32) if n_used <= np.iinfo(t).max + 1)
        codes = np.empty(part.shape, dtype=dtype)
        for start in range(0, ne, step):
            codes[start: start + step] = renumber[part[start: start + step]]
        return self.values[used], codes


__all__ = ("RewardCodes",)
