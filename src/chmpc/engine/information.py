"""What the human's unknown level is worth at one decision: the information bounds.

Per level k of K the pure-sequence tables V_k(s), S_k(s) are Props. 1-2 with the belief one-hot
on k (:func:`chmpc.engine.prediction.sparse.sequence_tables`); the tables of a belief b are
their mixture, V_b = sum_k b_k V_k and S_b = sum_k b_k S_k (the level is drawn once per
predicted trajectory). With the chance constraint (Eq. ``DM_3``) per level:

    informed = sum_k b_k max{ V_k(s) : s allowed, S_k(s) >= 1 - epsilon }   (told the level, then commit)
    blind    = max{ V_b(s) : s allowed, S_b(s) >= 1 - epsilon }             (one sequence for the belief)

(>= up to the solver's feasibility tolerance).

``gap = informed - blind`` is what being told the level before committing to an open-loop
sequence would be worth (the QMDP-style bound minus blind commitment), a diagnostic of how much
a decision is a bet on the belief. Without the constraint it is the expected value of perfect
information, ``evpi`` >= 0; with it the gap may be negative (knowing the level can rule out the
belief's best sequence). None where a maximum has no feasible sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.decision import SolverOptions
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import SequenceTables, sequence_tables
from chmpc.engine.solver.masks import allowed_table


@dataclass(frozen=True)
class InformationBounds:
    """The bounds of the module docstring at one decision; ``per_level[i]``: max V_k over the
    sequences feasible for level ``levels[i]`` alone (None: none is)."""

    levels: tuple[int, ...]
    belief: tuple[float, ...]
    per_level: tuple[float | None, ...]
    informed: float | None
    blind: float | None
    evpi: float

    @property
    def gap(self) -> float | None:
        return None if self.informed is None or self.blind is None else self.informed - self.blind


def level_tables(models: LevelKModels, state: FloatArray, t: int = 0, levels: tuple[int, ...] | None = None,
                 backend: str = "auto") -> dict[int, SequenceTables]:
    """V_k and S_k for every level k of ``levels`` (the spec's K by default): the sequence tables
    with the belief one-hot on k."""
    levels = tuple(models.spec.levels) if levels is None else tuple(levels)
    return {k: sequence_tables(models, state, np.eye(len(levels))[i], t, levels, backend=backend)
            for i, k in enumerate(levels)}


def _best(values: FloatArray, feasible: np.ndarray) -> float | None:
    return float(values[feasible].max()) if feasible.any() else None


def information_bounds(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                       levels: tuple[int, ...] | None = None, backend: str = "auto",
                       options: SolverOptions = SolverOptions()) -> InformationBounds:
    """The information bounds at ``state`` for ``belief`` over ``levels`` (module docstring), over
    the ego's available sequences (:meth:`chmpc.core.game.Game.ego_sequences_available`); a
    sequence is feasible as DM_3's solver takes it, safety >= 1 - epsilon - ``options.feasibility_tol``."""
    levels = tuple(models.spec.levels) if levels is None else tuple(levels)
    b = np.asarray(belief, dtype=np.float64).reshape(-1)
    if b.shape != (len(levels),):
        raise ValueError(f"belief must hold one probability per level of {levels}, got shape {b.shape}")
    tables = level_tables(models, state, t, levels, backend)
    row = np.asarray(state, dtype=np.float64).reshape(-1)
    shape = tables[levels[0]].value.shape
    mask = allowed_table(models.game.ego_sequences_available(row, models.spec.horizon), shape)
    allowed = np.ones(int(np.prod(shape)), dtype=np.bool_) if mask is None else mask.reshape(-1)
    floor = models.spec.safety_level - options.feasibility_tol
    v = {k: tables[k].value.reshape(-1) for k in levels}
    s = {k: tables[k].safety.reshape(-1) for k in levels}
    per_level = tuple(_best(v[k], allowed & (s[k] >= floor)) for k in levels)
    mixed_v = sum(bk * v[k] for bk, k in zip(b, levels))
    mixed_s = sum(bk * s[k] for bk, k in zip(b, levels))
    informed = (None if any(p is None for bk, p in zip(b, per_level) if bk > 0.0)
                else float(sum(bk * p for bk, p in zip(b, per_level) if bk > 0.0)))
    evpi = float(sum(bk * v[k][allowed].max() for bk, k in zip(b, levels)) - mixed_v[allowed].max())
    return InformationBounds(levels, tuple(float(x) for x in b), per_level, informed,
                             _best(mixed_v, allowed & (mixed_s >= floor)), evpi)


__all__ = ("InformationBounds", "information_bounds", "level_tables")
