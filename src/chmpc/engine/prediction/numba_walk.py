"""The forward walk of Propositions 1 and 2 as one compiled loop
(:func:`chmpc.engine.prediction.kernels.walk`, numba): the same entry, :func:`walk`, as
:mod:`chmpc.engine.prediction.numpy_walk`, for games whose safe sets do not change with t.

The loop reads the memoized one-step data (successor ids, step-safety flags, the rows
[reward | survival | pi^{2,k}] of :meth:`chmpc.engine.levelk.LevelKModels.step_terms_ids`) and
reports the ids of what it needed and did not find; that is computed here (in numpy, memoized)
and the loop is run again, so the numbers always come from one complete walk.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction import entries, kernels
from chmpc.engine.prediction.entries import Entries

#: The ``backend`` string of this walk.
NAME = "numba"


def walk(models: LevelKModels, start: Entries, t: int,
         gamma: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """(value, safety) from the entries ``start`` at time t: of the rule ``gamma`` (N, |U^1|) as
    arrays of one number, or with ``gamma`` None of every pure ego sequence, flat in C order
    (|U^1|^N numbers)."""
    graph, spec = models.graph, models.spec
    a1, a2 = graph.n_actions
    rule = np.zeros((spec.horizon, a1)) if gamma is None else np.ascontiguousarray(gamma)
    for _ in range(2 * spec.horizon + 1):  # each round gets at least one layer further
        nxt, has_next, safe = graph.walk_arrays()
        terms, known = models.step_terms_memo(start.levels, t)
        missing, value, safety = kernels.walk(
            start.sid, start.lev, start.p, nxt, has_next, safe, terms, known, a1, a2, spec.horizon,
            spec.discount, rule, gamma is None, entries.MERGE_ABOVE)  # the layers it builds are never the last two
        if len(missing) == 0:
            return value, safety
        _compute_missing(models, start.levels, missing, t)
    raise AssertionError("the walk kept finding missing data")


def _compute_missing(models: LevelKModels, levels: tuple[int, ...], missing: IntArray, t: int) -> None:
    """The one-step data the compiled walk reported missing (3 id + kind), memoized."""
    ids, kind = np.divmod(np.unique(missing), 3)
    terms = ids[kind == kernels.TERMS]
    if len(terms):
        models.step_terms_ids(levels, terms, np.zeros(len(terms), np.int64), t)
    successors = ids[kind == kernels.SUCCESSORS]
    if len(successors):
        models.graph.successors(successors)
    safety = ids[kind == kernels.SAFETY]
    if len(safety):
        models.graph.step_safe(safety, t)
