"""The DM_3 search put together once from the steps of either backend
(:class:`chmpc.engine.solver.backend.SolverBackend`).

- the bounds: the best feasible pure sequence (lower) and the LP over all distributions on
  sequences (upper, :class:`chmpc.engine.solver.lp.LPPair`);
- the candidates: the LP optimum when it is a product rule, the rules that mix one step only
  and the rules on the segment towards the LP optimum's marginals (:func:`best_candidate`);
- the local search: block-coordinate ascent, then pair exchange, each only while the bound is
  not attained and the best rule is not a KKT point (:func:`search_by_steps`);
- :func:`polish`: SLSQP on the exact gradients for what is left.

The numba backend runs :func:`search_by_steps` as one compiled call
(:func:`chmpc.engine.solver.kernels.search`); the tests hold it to this sequence of calls bit for bit.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize

from chmpc.core.game import FloatArray
from chmpc.engine.solver.lp import LPPair
from chmpc.engine.solver.multilinear import clip_to_simplices, pure_gamma
from chmpc.engine.solver.thresholds import BOUND_RTOL, SEGMENT_GRID
from chmpc.engine.solver.two_block import escape_by_two_blocks

if TYPE_CHECKING:  # the backends import this module; the protocol module imports the backends
    from chmpc.engine.solver.backend import SolverBackend


def search_by_steps(backend: SolverBackend, f: FloatArray, g: FloatArray, level: float, tol: float,
                    sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
    """DM_3 on the tables up to the SLSQP polish, each step a call of ``backend``:
    (gamma, value, safety, upper, lower, unsettled). ``level`` must be reached by some pure
    sequence (to ``tol``); unsettled: gamma is neither at the bound nor a KKT point, so
    :func:`polish` may still improve it."""
    best, upper, lower, unsettled = _bounds_and_search(backend, f, g, level, tol, sweeps)
    best, unsettled = escape_by_two_blocks(backend, f, g, best, upper, unsettled, level, tol, sweeps)
    value, safety = (float(x[0]) for x in backend.evaluate_many(f, g, best[None]))
    return best, value, safety, upper, lower, unsettled


def _bounds_and_search(backend: SolverBackend, f: FloatArray, g: FloatArray, level: float, tol: float,
                       sweeps: int) -> tuple[FloatArray, float, float, bool]:
    """(gamma, upper, lower, unsettled).

    The best feasible pure sequence is the lower bound and the start; the LP over
    distributions on sequences the upper bound. Towards the bound, stopping as soon as it is
    attained: the LP optimum when it is a product rule; else the best of the one-step mixes and
    of the rules on the segment towards the LP optimum's marginals (the problem is not concave,
    and those lean towards the better, unsafe sequences the bound mixes in); then coordinate
    ascent from it; then pair exchange.
    """
    a = f.shape[0]
    fv, gv = f.ravel(), g.ravel()
    feasible = np.flatnonzero(gv >= level - tol)
    first_best = int(feasible[np.argmax(fv[feasible])])  # ties: the first sequence
    lower = float(fv[first_best])
    lp = LPPair.of(*backend.lp_on_simplex(fv, gv, level - tol))
    upper = lower if lp is None else max(lp.value, lower)
    best = pure_gamma(np.unravel_index(first_best, f.shape), a)
    if not upper > lower:
        return best, upper, lower, False
    goal = upper - BOUND_RTOL * (1.0 + abs(upper))
    lp = LPPair.of(*backend.lp_on_simplex(fv, gv, level))  # candidates aim at the constraint itself; tol only decides acceptance
    exact = None if lp is None else lp.product_rule(f.shape)
    if exact is not None and backend.evaluate_many(f, g, exact[None])[1][0] >= level - tol:
        return exact, upper, lower, False
    best, best_value = best_candidate(backend, f, g, best, None if lp is None else lp.marginals(f.shape),
                                      level, tol)
    # a KKT point is block-optimal too (each gamma_tau maximizes f + mu g), so neither the
    # coordinate ascent nor SLSQP, which seeks a KKT point, has anything to add from one
    steps = [lambda c: backend.coordinate_ascent(f, g, c, level, sweeps),
             lambda c: backend.pair_exchange(f, g, c, level, tol, sweeps)]
    for step in steps:
        if best_value >= goal or backend.is_kkt_point(f, g, best, level):
            return best, upper, lower, False
        cand = step(best)
        cand_value, cand_safety = (float(x[0]) for x in backend.evaluate_many(f, g, cand[None]))
        if cand_safety >= level - tol and cand_value > best_value:
            best, best_value = cand, cand_value
    return best, upper, lower, not (best_value >= goal or backend.is_kkt_point(f, g, best, level))


def best_candidate(backend: SolverBackend, f: FloatArray, g: FloatArray, best: FloatArray,
                   end: FloatArray | None, level: float, tol: float) -> tuple[FloatArray, float]:
    """The best feasible of: the best pure sequence ``best``, the one-step mixes, and the rules
    (1 - s) best + s end for s in SEGMENT_GRID. Along the segment value and safety are
    polynomials of degree N in s, so the segment is scored from their coefficients; the rule
    picked there is evaluated again directly and kept only if that evaluation is feasible too."""
    direct = np.concatenate([best[None], backend.one_step_mixes(f, g, level)])
    values, safety = backend.evaluate_many(f, g, direct)
    if end is None:
        seg_values, seg_safety = np.zeros(0), np.zeros(0)
    else:
        seg_values, seg_safety = backend.segment_values(f, g, best, end, SEGMENT_GRID)
    scores = np.where(np.concatenate([safety, seg_safety]) >= level - tol,
                      np.concatenate([values, seg_values]), -np.inf)
    pick = int(np.argmax(scores))
    if pick >= len(direct):
        s = SEGMENT_GRID[pick - len(direct)]
        gamma = (1.0 - s) * best + s * end
        value, safety_at = (float(x[0]) for x in backend.evaluate_many(f, g, gamma[None]))
        if safety_at >= level - tol:
            return gamma, value
        pick = int(np.argmax(scores[:len(direct)]))
    return direct[pick], float(values[pick])


def polish(backend: SolverBackend, f: FloatArray, g: FloatArray, gamma0: FloatArray,
           level: float) -> FloatArray:
    """A local solution of DM_3 from ``gamma0`` by SLSQP on the exact gradients of the
    multilinear forms (``backend.evaluate_many`` and ``backend.gradients``)."""
    n, a = gamma0.shape
    eq_jac = np.kron(np.eye(n), np.ones((1, a)))
    values = lru_cache(maxsize=8)(lambda key: backend.evaluate_many(f, g, np.frombuffer(key).reshape(1, n, a)))
    grads = lru_cache(maxsize=8)(lambda key: backend.gradients(f, g, np.frombuffer(key).reshape(n, a)))
    cons = [
        {"type": "eq", "fun": lambda z: z.reshape(n, a).sum(axis=1) - 1.0, "jac": lambda z: eq_jac},
        {"type": "ineq", "fun": lambda z: float(values(z.tobytes())[1][0]) - level,
         "jac": lambda z: grads(z.tobytes())[1].ravel()},
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(lambda z: -float(values(z.tobytes())[0][0]), gamma0.ravel(),
                       jac=lambda z: -grads(z.tobytes())[0].ravel(),
                       bounds=[(0.0, 1.0)] * (n * a), constraints=cons, method="SLSQP",
                       options={"maxiter": 200, "ftol": 1e-12})
    return clip_to_simplices(res.x.reshape(n, a))
