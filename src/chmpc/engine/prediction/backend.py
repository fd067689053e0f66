"""The prediction's two walks, with the same entry ``walk``, and the choice between them.

:mod:`chmpc.engine.prediction.numpy_walk` (numpy, layer by layer: the reference) and
:mod:`chmpc.engine.prediction.numba_walk` (one compiled loop) compute the same value and safety,
up to the order of sums; the tests hold them to each other.
"""

from __future__ import annotations

from typing import Protocol

from chmpc.core.game import FloatArray
from chmpc.engine.backend import use_compiled
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction import numba_walk, numpy_walk
from chmpc.engine.prediction.entries import Entries


class PredictionWalk(Protocol):
    """The forward walk of Props. 1 and 2 from a sparse distribution."""

    #: The ``backend`` string that chooses it ("numpy" or "numba").
    NAME: str

    def walk(self, models: LevelKModels, start: Entries, t: int,
             gamma: FloatArray | None) -> tuple[FloatArray, FloatArray]:
        """(value, safety) of the rule ``gamma`` (arrays of one number), or with ``gamma`` None of
        every pure ego sequence (flat, C order)."""


def walk_backend(models: LevelKModels, backend: str) -> PredictionWalk:
    """The walk for ``backend`` ("auto", "numba" or "numpy", as ``SolverOptions.backend``): the
    compiled one where numba is chosen and the game's safe sets do not change with t (its loop
    reads one safety table for every step), else the numpy one."""
    compiled = use_compiled(backend) and models.game.time_invariant_safety
    return numba_walk if compiled else numpy_walk
