"""The DM_3 solver's steps on the pure-sequence tables F (values) and G (safety), in numpy: the
oracle of :mod:`chmpc.engine.solver.numba_backend`, which has the same names for the same steps
(the :class:`chmpc.engine.solver.backend.SolverBackend` protocol).

Tables f, g have shape (|U^1|,)*N; a rule gamma has shape (N, |U^1|). Two steps run the loops of
:mod:`chmpc.engine.solver.kernels` interpreted (:func:`block_lp`, :func:`pair_exchange`): for a
handful of numbers plain Python beats array calls, and the loops are the same either way.
"""

from __future__ import annotations

import sys
from functools import lru_cache

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.backend import interpreted
from chmpc.engine.solver import kernels
from chmpc.engine.solver.lp import best_on_simplex
from chmpc.engine.solver.multilinear import multilinear, multilinear_batch, multilinear_grads, multilinear_partial, pure_gamma
from chmpc.engine.solver.search import search_by_steps
from chmpc.engine.solver.thresholds import (
    ASCENT_GAIN,
    CHECKED_SQUARES,
    KKT_TOL,
    SLOPE_TOL,
    SUPPORT_TOL,
    TWO_BLOCK_GAIN,
)
from chmpc.engine.solver.two_block import action_pairs, best_on_squares, block_pairs

__all__ = ["NAME", "block_lp", "coordinate_ascent", "evaluate_many", "gradients", "is_kkt_point", "lp_on_simplex",
           "one_step_mixes", "pair_exchange", "rowwise_lp", "search", "segment_values", "two_block_step"]

#: The ``backend`` string (``SolverOptions.backend``) that chooses this module.
NAME = "numpy"


# -- the LPs -----------------------------------------------------------------------------
def lp_on_simplex(a: FloatArray, b: FloatArray, level: float) -> tuple[float, int, int, float]:
    """argmax_p a.p s.t. b.p >= level on the simplex (:func:`chmpc.engine.solver.lp.best_on_simplex`)
    as (value, i, j, theta), p = theta e_i + (1 - theta) e_j, i <= j; i = -1 when nothing is feasible."""
    p = best_on_simplex(a, b, level)
    if p is None:
        return -np.inf, -1, -1, 1.0
    support = np.flatnonzero(p > 0.0)
    return float(p @ a), int(support[0]), int(support[-1]), float(p[support[0]])


def block_lp(a: FloatArray, b: FloatArray, level: float) -> tuple[float, FloatArray]:
    """The LP on the simplex for a handful of actions (one block of the coordinate ascent), by the
    loop of :func:`chmpc.engine.solver.kernels.block_lp` in plain Python: (value, weights);
    value -inf and weights 0 when no point is feasible."""
    n = len(a)
    best, bi, bj, theta = interpreted(kernels.block_lp)(np.asarray(a, dtype=np.float64).tolist(),
                                                       np.asarray(b, dtype=np.float64).tolist(), level)
    weights = np.zeros(n)
    if bi >= 0:
        weights[bi] += theta
        weights[bj] += 1.0 - theta
    return best, weights


def rowwise_lp(a: FloatArray, b: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """The LP on the simplex of every row of (R, A) arrays at once: (values (R,), weights (R, A));
    value -inf and weights 0 where a row has no feasible point."""
    rows, n = a.shape
    ok = b >= level
    pure = np.where(ok, a, -np.inf)
    best_pure = pure.argmax(axis=1)
    value = pure[np.arange(rows), best_pure]
    # pairs: i feasible, j infeasible with a_j > a_i, mixed so that b is exactly level
    bi, bj = b[:, :, None], b[:, None, :]
    pair_ok = ok[:, :, None] & ~ok[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = (level - bj) / (bi - bj)
        mix = np.where(pair_ok, theta * a[:, :, None] + (1.0 - theta) * a[:, None, :], -np.inf)
    flat = mix.reshape(rows, -1).argmax(axis=1)
    mix_value = mix.reshape(rows, -1)[np.arange(rows), flat]
    weights = np.zeros((rows, n))
    weights[np.arange(rows), best_pure] = ok[np.arange(rows), best_pure]  # 0 where nothing is feasible
    use_mix = mix_value > value
    i, j = np.divmod(flat, n)
    r = np.flatnonzero(use_mix)
    weights[r] = 0.0
    weights[r, i[r]] = theta[r, i[r], j[r]]
    weights[r, j[r]] += 1.0 - theta[r, i[r], j[r]]
    return np.maximum(value, mix_value), weights


# -- the multilinear forms -----------------------------------------------------------------
def evaluate_many(f: FloatArray, g: FloatArray, gammas: FloatArray) -> tuple[FloatArray, FloatArray]:
    """value and safety (:func:`chmpc.engine.solver.multilinear.multilinear`) at each rule of
    ``gammas`` (K, N, |U^1|): two arrays (K,)."""
    values, safety = multilinear_batch(np.stack([f, g]), gammas)
    return values, safety


def gradients(f: FloatArray, g: FloatArray, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
    """d/d gamma[tau, u] of value and safety at ``gamma``, each (N, |U^1|)."""
    grad_f, grad_g = multilinear_grads(np.stack([f, g]), gamma)
    return grad_f, grad_g


def segment_values(f: FloatArray, g: FloatArray, start: FloatArray, end: FloatArray,
                   grid: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Value and safety at (1 - s) start + s end for s in ``grid``, from their polynomials in s
    (of degree N: the forms contracted step by step with the rows start_tau + s d_tau)."""
    coef_f, coef_g = _segment_polynomials(f, g, start, end)
    return _polyval(coef_f, grid), _polyval(coef_g, grid)


def _segment_polynomials(f: FloatArray, g: FloatArray, start: FloatArray,
                         end: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Coefficients c_0..c_N of value and safety along gamma(s) = start + s (end - start)."""
    n = start.shape[0]
    d = end - start
    out = []
    for table in (f, g):
        p = table[..., None]  # trailing axis: the coefficients of the powers of s
        for step in range(n - 1, -1, -1):
            with_start = np.einsum("...uk,u->...k", p, start[step])
            with_d = np.einsum("...uk,u->...k", p, d[step])
            p = np.zeros(with_start.shape[:-1] + (with_start.shape[-1] + 1,))
            p[..., :-1] += with_start
            p[..., 1:] += with_d
        out.append(p)
    return out[0], out[1]


def _polyval(coef: FloatArray, s: FloatArray) -> FloatArray:
    """sum_k coef[k] s^k by Horner's rule."""
    out = np.full_like(s, coef[-1])
    for c in coef[-2::-1]:
        out = out * s + c
    return out


# -- the candidates and the local search -------------------------------------------------
def one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> FloatArray:
    """For each step tau (where one exists), the best rule that mixes gamma_tau only, the other
    steps pure: shape (K, N, |U^1|), K <= N.

    With the other steps fixed to a pure sequence, value and safety are linear in gamma_tau:
    each such slice is an LP on the simplex, solved exactly (a vertex or a two-point mix).
    """
    n, a = f.ndim, f.shape[0]
    rows = a ** (n - 1)
    order = _slices_by_step(a, n)
    value, weights = rowwise_lp(f.ravel()[order], g.ravel()[order], level)
    out = []
    for tau in range(n):
        r = int(np.argmax(value[tau * rows:(tau + 1) * rows]))
        if not np.isfinite(value[tau * rows + r]):
            continue
        rest = np.unravel_index(r, (a,) * (n - 1))
        gamma = pure_gamma((*rest[:tau], 0, *rest[tau:]), a)
        gamma[tau] = weights[tau * rows + r]
        out.append(gamma)
    return np.stack(out) if out else np.zeros((0, n, a))


@lru_cache(maxsize=64)
def _slices_by_step(a: int, n: int) -> np.ndarray:
    """Flat indices into an (a,)*n table, shape (n a^(n-1), a): for each step tau, the rows
    are the pure choices of the other steps and the columns the actions at step tau."""
    flat = np.arange(a**n).reshape((a,) * n)
    return np.concatenate([np.moveaxis(flat, tau, -1).reshape(-1, a) for tau in range(n)])


def is_kkt_point(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float = KKT_TOL) -> bool:
    """First-order optimality (KKT) of ``gamma`` for max f s.t. g >= level on the simplices.

    With the multilinear forms linear in each gamma_tau, KKT means one multiplier mu >= 0
    (mu = 0 when the constraint is slack) makes every action in the support of every gamma_tau
    maximize the partial derivative of f + mu g over U^1.
    """
    lo, hi = 0.0, (np.inf if multilinear(g, gamma) <= level + tol else 0.0)
    grad_f, grad_g = multilinear_grads(np.stack([f, g]), gamma).tolist()
    for tau in range(gamma.shape[0]):
        a, b = grad_f[tau], grad_g[tau]
        for u in np.flatnonzero(gamma[tau] > SUPPORT_TOL).tolist():
            for v in range(len(a)):  # need a[v] - a[u] <= mu (b[u] - b[v])
                da, db = a[v] - a[u], b[u] - b[v]
                if db > SLOPE_TOL:
                    lo = max(lo, da / db)
                elif db < -SLOPE_TOL:
                    hi = min(hi, da / db)
                elif da > tol:
                    return False
    return lo <= hi + tol


def coordinate_ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                      sweeps: int) -> FloatArray:
    """Exact block-coordinate ascent from a feasible gamma; each block is an LP in gamma_tau
    (:func:`block_lp` on the partial derivatives)."""
    gamma = gamma.copy()
    current = multilinear(f, gamma)
    for _ in range(sweeps):
        before = current
        for tau in range(gamma.shape[0]):
            a = multilinear_partial(f, gamma, tau)
            b = multilinear_partial(g, gamma, tau)
            value, weights = block_lp(a, b, level)
            if value > float(a @ gamma[tau]) + ASCENT_GAIN:
                gamma[tau] = weights
        current = multilinear(f, gamma)
        if current <= before + ASCENT_GAIN:
            break
    return gamma


def pair_exchange(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float,
                  steps: int) -> FloatArray:
    """A local search to a KKT point, two blocks at a time (the loops of
    :func:`chmpc.engine.solver.kernels.pair_exchange`, run by the interpreter: slow, but the same steps)."""
    exchange = interpreted(kernels.pair_exchange)
    return exchange(f.ravel(), g.ravel(), np.array(gamma, dtype=np.float64), level, tol, steps)


def two_block_step(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                   tol: float) -> tuple[FloatArray, bool]:
    """The exact two-block step (:mod:`chmpc.engine.solver.two_block`) from a feasible gamma:
    (a strictly better feasible rule changing two actions in each of two blocks, True), or (a copy
    of gamma, False). All squares at once: per pair of blocks, the two-block tables of f and g
    contracted with the ends of every action pair of both blocks give the corners (squares
    whose pairs hold no mass, or whose best corner is no better, are skipped); then the best
    squares in turn, the first whose rule, evaluated directly, is feasible and strictly better."""
    n, a = gamma.shape
    pairs, blocks = action_pairs(a), block_pairs(n)
    if not blocks or not len(pairs):
        return gamma.copy(), False
    first, second = (np.array([blk[i] for blk in blocks]) for i in (0, 1))
    ends = _pair_ends(gamma, pairs).reshape(n, -1, a)                  # rows (pair, end)
    tables = _two_block_tables(f, g, gamma)                            # (B, 2, a, a)
    corners = ends[first][:, None] @ tables @ np.swapaxes(ends[second], 1, 2)[:, None]
    b, k = len(blocks), len(pairs)
    corners = corners.reshape(b, 2, k, 2, k, 2).transpose(1, 0, 2, 4, 3, 5).reshape(2, -1, 2, 2)
    mass = gamma[:, pairs].sum(axis=-1)                               # (N, P)
    held = ((mass[first][:, :, None] > 0.0) & (mass[second][:, None, :] > 0.0)).ravel()
    value0 = float(evaluate_many(f, g, gamma[None])[0][0])
    threshold = value0 + TWO_BLOCK_GAIN * (1.0 + abs(value0))
    # V is bilinear: its largest corner bounds the square, a square no better is skipped
    live = np.flatnonzero(held & (corners[0].reshape(-1, 4).max(axis=1) > threshold))
    values, p, q = np.full(len(held), -np.inf), np.zeros(len(held)), np.zeros(len(held))
    values[live], p[live], q[live] = best_on_squares(corners[0, live], corners[1, live], level, tol)
    for slot in np.argsort(-values, kind="stable")[:CHECKED_SQUARES].tolist():  # ties: the first square
        if not values[slot] > threshold:
            break
        rule = _square_rule(gamma, blocks, pairs, mass, slot, float(p[slot]), float(q[slot]))
        got, safety = (float(x[0]) for x in evaluate_many(f, g, rule[None]))
        if safety >= level - tol and got > threshold:
            return rule, True
    return gamma.copy(), False


def _two_block_tables(f: FloatArray, g: FloatArray, gamma: FloatArray) -> FloatArray:
    """For every pair of blocks tau1 < tau2 (:func:`chmpc.engine.solver.two_block.block_pairs`),
    f and g contracted with every gamma but gamma_tau1 and gamma_tau2: shape (B, 2, |U^1|, |U^1|).
    Each sequence s weighs prod_{j != tau1, tau2} gamma_j(s_j) and adds to cell (s_tau1, s_tau2)."""
    n, a = gamma.shape
    digits, in_pair, cells = _two_block_layout(a, n)
    weights = gamma[np.arange(n), digits]                              # (a^N, N): gamma_j(s_j)
    others = np.where(in_pair[:, None, :], 1.0, weights[None]).prod(axis=2)  # (B, a^N)
    b = len(in_pair)
    sums = [np.bincount(cells, weights=(table.ravel()[None] * others).ravel(), minlength=b * a * a)
            for table in (f, g)]
    return np.stack(sums, axis=1).reshape(b, a, a, 2).transpose(0, 3, 1, 2)


@lru_cache(maxsize=16)
def _two_block_layout(a: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(digits (a^n, n) of every sequence in C order, in_pair (B, n): whether step j is tau1 or
    tau2 of block pair b, cells (B a^n,): the flat index b a^2 + s_tau1 a + s_tau2 of each
    (pair, sequence))."""
    digits = np.indices((a,) * n).reshape(n, -1).T
    blocks = block_pairs(n)
    in_pair = np.zeros((len(blocks), n), dtype=bool)
    cells = np.empty((len(blocks), a**n), dtype=np.int64)
    for b, (t1, t2) in enumerate(blocks):
        in_pair[b, [t1, t2]] = True
        cells[b] = b * a * a + digits[:, t1] * a + digits[:, t2]
    return digits, in_pair, cells.ravel()


def _pair_ends(gamma: FloatArray, pairs: np.ndarray) -> FloatArray:
    """(N, P, 2, |U^1|): block tau's rule with the mass of action pair (a, b) all on a (end 0)
    or all on b (end 1), the square's sides p = 0 and p = 1."""
    n, a = gamma.shape
    ends = np.repeat(np.repeat(gamma[:, None, None, :], len(pairs), axis=1), 2, axis=2)
    rows, cols = np.arange(len(pairs)), pairs
    mass = gamma[:, pairs].sum(axis=-1)
    for end in (0, 1):
        ends[:, rows, end, cols[:, end]] = mass
        ends[:, rows, end, cols[:, 1 - end]] = 0.0
    return ends


def _square_rule(gamma: FloatArray, blocks: tuple[tuple[int, int], ...], pairs: np.ndarray,
                 mass: FloatArray, slot: int, p: float, q: float) -> FloatArray:
    """The rule at (p, q) of square ``slot`` (C order over (block pair, pair of tau1, pair of tau2))."""
    blk, x, y = np.unravel_index(slot, (len(blocks), len(pairs), len(pairs)))
    rule = gamma.copy()
    for tau, pair, t in ((blocks[blk][0], x, p), (blocks[blk][1], y, q)):
        a, b = pairs[pair]
        m = mass[tau, pair]
        rule[tau, b] = m * t
        rule[tau, a] = m - m * t
    return rule


def search(f: FloatArray, g: FloatArray, level: float, tol: float,
           sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
    """DM_3 on the tables up to the SLSQP polish (:func:`chmpc.engine.solver.search.search_by_steps`
    with the steps of this module): (gamma, value, safety, upper, lower, unsettled)."""
    return search_by_steps(sys.modules[__name__], f, g, level, tol, sweeps)  # this module is the backend
