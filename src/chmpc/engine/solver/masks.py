"""DM_3 with masked actions, exactly: only rules whose support holds allowed sequences.

A game may forbid some of the ego's open-loop sequences
(:meth:`chmpc.core.game.Game.ego_sequences_available`: the driving games forbid an acceleration
that would leave the speed bounds). DM_3 is then solved over the rules Gamma whose support,
the product S_0 x ... x S_{N-1} of the supports S_tau = {u : gamma_tau(u) > 0}, holds allowed
sequences only. The masked sequences are excluded, not priced:

- :func:`penalized_tables` gives a disallowed sequence safety -1 (below every level
  1 - epsilon - tol) and a value below every allowed value by more than the allowed values'
  range. A disallowed point is then never feasible and worse than every feasible point, so no
  optimum of the solver's exact LPs puts mass on it: the LP over distributions on sequences
  (the upper bound), the best feasible pure sequence (the lower bound) and each one-step mix
  (an LP in one gamma_tau, the other steps pure) are exactly those over the allowed sequences;
- the search's other steps (the segment towards the LP's marginals, coordinate ascent, pair
  exchange, SLSQP) can still combine supports into a disallowed sequence with a small weight,
  which the penalty prices only in proportion. So the rule found is verified
  (:func:`support_is_allowed`) and, if its support holds a disallowed sequence, replaced by
  :func:`repair`: the best feasible of it with the offending mass removed
  (:func:`trim_to_allowed`), the best allowed pure sequence and the one-step mixes, improved by
  block-coordinate ascent inside the allowed set (:func:`box_coordinate_ascent`).
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.engine.solver import numpy_backend
from chmpc.engine.solver.multilinear import multilinear, multilinear_partial, pure_gamma
from chmpc.engine.solver.thresholds import ASCENT_GAIN

#: The safety of a disallowed sequence in the penalized tables: below every level 1 - epsilon - tol.
MASKED_SAFETY = -1.0


def allowed_table(allowed: BoolArray | None, shape: tuple[int, ...]) -> BoolArray | None:
    """``allowed`` as a boolean table of ``shape`` (given in that shape, or flat in C order);
    None when every sequence is allowed (None given, or no entry False)."""
    if allowed is None:
        return None
    table = np.asarray(allowed)
    if table.dtype != np.bool_:
        raise ConfigError("allowed", f"must be a boolean table, got dtype {table.dtype}")
    if table.shape != shape:
        if table.size != int(np.prod(shape)) or table.ndim != 1:
            raise ConfigError("allowed", f"must have the tables' shape {shape}, got {table.shape}")
        table = table.reshape(shape)
    if not table.any():
        raise ConfigError("allowed", "allows no sequence")
    return None if table.all() else table


def penalized_tables(f: FloatArray, g: FloatArray, allowed: BoolArray) -> tuple[FloatArray, FloatArray]:
    """F and G with every disallowed sequence given safety MASKED_SAFETY and the value
    min_allowed F - (range of allowed F) - max(1, |min_allowed F|): strictly below every
    allowed value, by more than the allowed values' range."""
    lo, hi = float(f[allowed].min()), float(f[allowed].max())
    below = lo - (hi - lo) - max(1.0, abs(lo))
    if not below < lo:
        raise ValueError(f"the values are too large to rank a penalty below them: {lo}")
    return np.where(allowed, f, below), np.where(allowed, g, MASKED_SAFETY)


def support_table(gamma: FloatArray) -> BoolArray:
    """The sequences s in the support of the product rule (gamma_tau(s_tau) > 0 for every tau),
    shape (|U^1|,)*N."""
    out = np.ones((), dtype=np.bool_)
    for row in gamma:
        out = np.logical_and.outer(out, row > 0.0)
    return out


def support_is_allowed(gamma: FloatArray, allowed: BoolArray) -> bool:
    """Whether every sequence in the support of ``gamma`` is allowed."""
    return not bool(np.any(support_table(gamma) & ~allowed))


def box_actions(gamma: FloatArray, allowed: BoolArray, tau: int) -> BoolArray:
    """The actions u that gamma_tau may use with the other steps' supports unchanged: every
    sequence s with s_tau = u and s_j in S_j (j != tau) is allowed, shape (|U^1|,)."""
    n = gamma.shape[0]
    others = np.ones((), dtype=np.bool_)
    for j in range(n):
        if j != tau:
            others = np.logical_and.outer(others, gamma[j] > 0.0)
    moved = np.moveaxis(allowed, tau, 0)  # the other steps' axes keep their order
    return np.all(moved | ~others[None], axis=tuple(range(1, n)))


def trim_to_allowed(gamma: FloatArray, allowed: BoolArray) -> FloatArray | None:
    """``gamma`` with the offending mass removed: while its support holds a disallowed
    sequence, the smallest weight of an action that such a sequence uses (in a step with more
    than one action) is set to 0 and its row renormalized. None if a disallowed pure sequence
    is all that is left."""
    gamma = np.array(gamma, dtype=np.float64)
    while True:
        bad = support_table(gamma) & ~allowed
        if not bad.any():
            return gamma
        pick, smallest = None, np.inf
        for tau in range(gamma.shape[0]):
            used = np.moveaxis(bad, tau, 0).reshape(gamma.shape[1], -1).any(axis=1)
            if np.count_nonzero(gamma[tau] > 0.0) < 2:
                continue
            for u in np.flatnonzero(used):
                if gamma[tau, u] < smallest:
                    pick, smallest = (tau, int(u)), float(gamma[tau, u])
        if pick is None:
            return None
        gamma[pick] = 0.0
        gamma[pick[0]] /= gamma[pick[0]].sum()


def box_coordinate_ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, allowed: BoolArray,
                          level: float, sweeps: int) -> FloatArray:
    """Exact block-coordinate ascent from a rule whose support is allowed, kept inside the
    allowed set: block tau is the LP in gamma_tau (with the others fixed, value and safety are
    linear in it) over the actions :func:`box_actions` admits, the others given value and
    safety -inf so that the LP never takes them."""
    gamma = np.array(gamma, dtype=np.float64)
    current = multilinear(f, gamma)
    for _ in range(sweeps):
        before = current
        for tau in range(gamma.shape[0]):
            inside = box_actions(gamma, allowed, tau)
            a = np.where(inside, multilinear_partial(f, gamma, tau), -np.inf)
            b = np.where(inside, multilinear_partial(g, gamma, tau), -np.inf)
            value, weights = numpy_backend.block_lp(a, b, level)
            if value > float(np.where(inside, a, 0.0) @ gamma[tau]) + ASCENT_GAIN:
                gamma[tau] = weights
        current = multilinear(f, gamma)
        if current <= before + ASCENT_GAIN:
            break
    return gamma


def best_allowed_pure(f: FloatArray, g: FloatArray, allowed: BoolArray, level: float) -> FloatArray:
    """The best allowed pure sequence with safety >= level (ties: the first), as a rule."""
    ok = np.flatnonzero((allowed & (g >= level)).ravel())
    best = int(ok[np.argmax(f.ravel()[ok])])
    return pure_gamma(np.unravel_index(best, f.shape), f.shape[0])


def repair(f: FloatArray, g: FloatArray, allowed: BoolArray, gamma: FloatArray, level: float, tol: float,
           sweeps: int) -> FloatArray:
    """A feasible rule with allowed support in place of ``gamma`` (whose support is not): the
    best of ``gamma`` trimmed (if still feasible), the best allowed feasible pure sequence and
    the one-step mixes of the penalized tables, then :func:`box_coordinate_ascent` from it.
    Some allowed pure sequence must reach ``level - tol``."""
    f_pen, g_pen = penalized_tables(f, g, allowed)
    candidates = [best_allowed_pure(f, g, allowed, level - tol), *numpy_backend.one_step_mixes(f_pen, g_pen, level)]
    trimmed = trim_to_allowed(gamma, allowed)
    if trimmed is not None:
        candidates.append(trimmed)
    clean = np.stack([c for c in candidates if support_is_allowed(c, allowed)])
    values, safety = numpy_backend.evaluate_many(f, g, clean)
    scores = np.where(safety >= level - tol, values, -np.inf)
    best = clean[int(np.argmax(scores))]  # the pure sequence is always feasible
    cand = box_coordinate_ascent(f, g, best, allowed, level, sweeps)
    (cand_value, best_value), (cand_safety, _) = numpy_backend.evaluate_many(f, g, np.stack([cand, best]))
    return cand if cand_safety >= level - tol and cand_value > best_value else best
