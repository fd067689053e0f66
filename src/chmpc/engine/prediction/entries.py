"""The sparse distributions the prediction walks carry: entries (prefix, x, sigma, still safe)
with their masses, and when duplicates among them are merged.

Both walks (:mod:`chmpc.engine.prediction.numpy_walk`, :mod:`chmpc.engine.prediction.numba_walk`)
start from :func:`initial_entries` and merge under the same rule; merging changes only the
order of sums, never which mass goes where.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.levelk import LevelKModels

#: Merging duplicate entries costs a sort, worth it above this many entries where they are
#: expanded again, and only above the second (to bound memory) before the last step, whose
#: entries are only read. Read at call time (by :func:`merge_above` and the compiled walk's
#: driver), so the tests can move them.
MERGE_ABOVE = 1024
MERGE_BEFORE_LAST_ABOVE = 65536


def merge_above(tau: int, horizon: int) -> int:
    """The merge threshold of the layer built at step tau (of ``horizon`` steps)."""
    return MERGE_ABOVE if tau < horizon - 2 else MERGE_BEFORE_LAST_ABOVE


@dataclass
class Entries:
    """A sparse distribution: entry j is (prefix, state id, level index, still safe) with mass p;
    the prefix numbers the ego's actions so far (C order), the level index is into ``levels``."""

    prefix: IntArray
    sid: IntArray
    lev: IntArray
    alive: np.ndarray
    p: FloatArray
    levels: tuple[int, ...]


def initial_entries(models: LevelKModels, state: FloatArray, belief: FloatArray,
                    levels: tuple[int, ...] | None) -> Entries:
    """pi_{0|t}: the observed state with the belief over K (levels of zero belief dropped)."""
    levels = models.spec.levels if levels is None else tuple(int(k) for k in levels)
    b = np.asarray(belief, dtype=np.float64).ravel()
    if b.shape != (len(levels),):
        raise ValueError(f"belief must have {len(levels)} entries (levels {list(levels)}), got {b.shape}")
    x = models.graph.intern(np.asarray(state, dtype=np.float64).reshape(1, -1))[0]
    lev = np.flatnonzero(b > 0.0)
    n = len(lev)
    return Entries(np.zeros(n, np.int64), np.full(n, x, np.int64), lev.astype(np.int64),
                   np.ones(n, np.bool_), b[lev], levels)
