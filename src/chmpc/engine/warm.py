"""A controller's start-up: the compiled kernels loaded before the first timed decision.

numba reads each compiled kernel from its disk cache at the kernel's first call in a process,
and the first decision of a process pays for all the kernels it calls (about 0.3 s on a quiet
2-core machine, seconds under load; the first compilation after an install, much more). A
real-time controller pays that at start-up instead, as it opens its tables: :func:`warm_up`
decides once at a given state with throwaway models and drops them, so nothing it computed
reaches a later decision (every later number is the same with or without it; tested).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.game import FloatArray, Game, GameSpec
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.decision import SolverOptions, decide
from chmpc.engine.levelk import LevelKModels

if TYPE_CHECKING:
    from chmpc.engine.lattice_store import LatticeStore


def warm_up(game: Game, spec: GameSpec, state: FloatArray, store: LatticeStore | None = None,
            options: SolverOptions = SolverOptions()) -> float:
    """Decide once at ``state`` (the prior belief) with fresh models reading ``store``, and once
    more with fresh models computing on the spot, so the kernels of both paths are loaded;
    returns the wall seconds it took (0.0 without numba: nothing to load)."""
    if not AVAILABLE:
        return 0.0
    began = time.perf_counter()
    belief = np.asarray(spec.prior, dtype=np.float64)
    for source in ((store, None) if store is not None else (None,)):
        decide(LevelKModels(game, spec, store=source), state, belief, options=options)
    return time.perf_counter() - began


_WARMED: set[type] = set()


def warm_up_once(game: Game, spec: GameSpec, state: FloatArray) -> float:
    """:func:`warm_up` on the spot at ``state``, once per process and kind of game (the kernels
    are per game class and, once loaded, loaded for good); returns the wall seconds (0.0 when
    this kind was loaded before)."""
    kind = type(game)
    if kind in _WARMED:
        return 0.0
    _WARMED.add(kind)
    return warm_up(game, spec, state)


__all__ = ("warm_up", "warm_up_once")
