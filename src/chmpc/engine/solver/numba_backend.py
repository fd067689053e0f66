"""The DM_3 solver's steps by the compiled loops of :mod:`chmpc.engine.solver.kernels` (numba,
``pip install 'chmpc[fast]'``): the same names and signatures as
:mod:`chmpc.engine.solver.numpy_backend` (the :class:`chmpc.engine.solver.backend.SolverBackend`
protocol), with :func:`search` the whole search up to the SLSQP polish in one call.

Tables f, g have shape (|U^1|,)*N and are handed to the kernels flat; a rule gamma has shape
(N, |U^1|). Without numba the kernels are plain Python: importable, but chosen only on request
through :func:`chmpc.engine.solver.backend.solver_backend`, which needs numba for "numba".
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.solver import kernels
from chmpc.engine.solver.thresholds import KKT_TOL, SEGMENT_GRID

__all__ = ["NAME", "block_lp", "coordinate_ascent", "evaluate_many", "gradients", "is_kkt_point", "lp_on_simplex",
           "one_step_mixes", "pair_exchange", "rowwise_lp", "search", "segment_values", "two_block_step"]

#: The ``backend`` string (``SolverOptions.backend``) that chooses this module.
NAME = "numba"


# -- the LPs -----------------------------------------------------------------------------
def lp_on_simplex(a: FloatArray, b: FloatArray, level: float) -> tuple[float, int, int, float]:
    """argmax_p a.p s.t. b.p >= level on the simplex as (value, i, j, theta),
    p = theta e_i + (1 - theta) e_j, i feasible; i = -1 when nothing is feasible."""
    value, i, j, theta = kernels.lp_on_simplex(a, b, level)
    return float(value), int(i), int(j), float(theta)


def block_lp(a: FloatArray, b: FloatArray, level: float) -> tuple[float, FloatArray]:
    """The LP on the simplex for a handful of actions (one block of the coordinate ascent):
    (value, weights); value -inf and weights 0 when no point is feasible."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    best, bi, bj, theta = kernels.block_lp(a, b, level)
    weights = np.zeros(len(a))
    if bi >= 0:
        weights[bi] += theta
        weights[bj] += 1.0 - theta
    return float(best), weights


def rowwise_lp(a: FloatArray, b: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """The LP on the simplex of every row of (R, A) arrays: (values (R,), weights (R, A));
    value -inf and weights 0 where a row has no feasible point."""
    return kernels.rowwise_lp(np.ascontiguousarray(a), np.ascontiguousarray(b), level)


# -- the multilinear forms -----------------------------------------------------------------
def evaluate_many(f: FloatArray, g: FloatArray, gammas: FloatArray) -> tuple[FloatArray, FloatArray]:
    """value and safety at each rule of ``gammas`` (K, N, |U^1|): two arrays (K,)."""
    return kernels.evaluate_many(f.ravel(), g.ravel(), np.ascontiguousarray(gammas))


def gradients(f: FloatArray, g: FloatArray, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
    """d/d gamma[tau, u] of value and safety at ``gamma``, each (N, |U^1|)."""
    return kernels.gradients(f.ravel(), g.ravel(), np.ascontiguousarray(gamma))


def segment_values(f: FloatArray, g: FloatArray, start: FloatArray, end: FloatArray,
                   grid: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Value and safety at (1 - s) start + s end for s in ``grid``, from their polynomials in s."""
    return kernels.segment_values(f.ravel(), g.ravel(), np.ascontiguousarray(start),
                                  np.ascontiguousarray(end), grid)


# -- the candidates and the local search -------------------------------------------------
def one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> FloatArray:
    """For each step tau (where one exists), the best rule that mixes gamma_tau only, the other
    steps pure: shape (K, N, |U^1|), K <= N."""
    gammas, found = kernels.one_step_mixes(f.ravel(), g.ravel(), f.shape[0], f.ndim, level)
    return gammas[found]


def is_kkt_point(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float = KKT_TOL) -> bool:
    """First-order optimality (KKT) of ``gamma`` for max f s.t. g >= level on the simplices."""
    return bool(kernels.is_kkt_point(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, tol))


def coordinate_ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                      sweeps: int) -> FloatArray:
    """Exact block-coordinate ascent from a feasible gamma; each block is an LP in gamma_tau."""
    return kernels.coordinate_ascent(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, sweeps)


def pair_exchange(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float,
                  steps: int) -> FloatArray:
    """A local search to a KKT point, two blocks at a time (:func:`chmpc.engine.solver.kernels.pair_exchange`)."""
    return kernels.pair_exchange(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, tol, steps)


def two_block_step(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                   tol: float) -> tuple[FloatArray, bool]:
    """The exact two-block step from a feasible gamma (:mod:`chmpc.engine.solver.two_block`):
    (a strictly better feasible rule changing two actions in each of two blocks, True), or (a
    copy of gamma, False)."""
    rule, improved = kernels.two_block_step(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, tol)
    return rule, bool(improved)


def search(f: FloatArray, g: FloatArray, level: float, tol: float,
           sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
    """DM_3 on the tables up to the SLSQP polish in one compiled call: the steps of
    :func:`chmpc.engine.solver.search.search_by_steps` (gamma, value, safety, upper, lower, unsettled)."""
    best, value, safety, upper, lower, unsettled = kernels.search(
        f.ravel(), g.ravel(), f.shape[0], f.ndim, level, tol, sweeps, KKT_TOL, SEGMENT_GRID)
    return best, float(value), float(safety), float(upper), float(lower), bool(unsettled)
