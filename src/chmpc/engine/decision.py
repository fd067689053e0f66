"""The ego's decision (Eq. DM_3): a chance-constrained choice of a randomized open-loop rule.

    maximize_Gamma  value(Gamma)   s.t.  safety(Gamma) >= 1 - epsilon,   gamma_tau in the simplex.

Both functions are multilinear in (gamma_0..gamma_{N-1}): value(Gamma) = sum_s F[s] prod_tau
gamma_tau(s_tau), with F the value of pure sequence s (likewise safety with G). So the solver

1. tabulates F and G once (:func:`chmpc.engine.prediction.sparse.sequence_tables`);
2. takes the best feasible pure sequence: a lower bound on the optimum;
3. solves the LP over arbitrary distributions on sequences, in closed form (an optimum mixes at
   most two sequences): an upper bound, since product distributions are a subset of all;
   when the LP optimum is itself a product rule (one sequence, or two differing in one step)
   it is returned as certified optimal;
4. otherwise takes the best of: the rules that mix one step only (each an exact LP in that
   step) and the rules on the segment towards the LP optimum's marginals; unless it is a KKT
   point already, improves it by exact block-coordinate ascent (with the other gammas fixed,
   the problem in gamma_tau is an LP with one constraint, solved in closed form), then by
   pair exchange (two blocks at a time, where the blocks price safety differently:
   :func:`chmpc.engine.solver.kernels.pair_exchange`), and only then, if still not at a KKT point,
   by SLSQP on exact gradients of the multilinear forms.

Steps 2-4 are put together in :mod:`chmpc.engine.solver.search` from the steps of a backend
(:func:`chmpc.engine.solver.backend.solver_backend` of ``SolverOptions.backend``): compiled loops
when numba is installed (:mod:`chmpc.engine.solver.numba_backend`), else numpy
(:mod:`chmpc.engine.solver.numpy_backend`); the tests hold the two to each other. The
multilinear forms are in :mod:`chmpc.engine.solver.multilinear`, the LP in :mod:`chmpc.engine.solver.lp`.

Where nothing is feasible (max_s G[s] < 1 - epsilon, which is also the largest safety any Gamma
reaches), the result maximizes safety (and then value) and says feasible=False.
:func:`decide_paper` is the paper's own method: SLSQP with finite-difference derivatives from a
uniform start, each evaluation a forward prediction (Props. 1 and 2).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize

from chmpc.engine.backend import use_compiled
from chmpc.core.game import FloatArray
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.solver.multilinear import (  # noqa: F401  (re-exported: the forms belong to DM_3)
    clip_to_simplices,
    multilinear,
    multilinear_batch,
    multilinear_grad,
    multilinear_grads,
    multilinear_partial,
    pure_gamma,
)
from chmpc.engine.prediction.sparse import Prediction, predict, sequence_tables
from chmpc.engine.solver.backend import solver_backend
from chmpc.engine.solver.lp import best_on_simplex, lp_bound  # noqa: F401  (re-exported: the bound belongs to DM_3)
from chmpc.engine.solver.search import polish


@dataclass(frozen=True)
class SolverOptions:
    """feasibility_tol: slack allowed on safety >= 1 - epsilon (floating point only);
    polish: run SLSQP on exact gradients after the coordinate ascent and pair exchange;
    max_sweeps: bound on the coordinate-ascent sweeps and pair-exchange steps;
    backend: "numba" (the compiled loops of :mod:`chmpc.engine.prediction.numba_walk` and
    :mod:`chmpc.engine.solver.numba_backend`, ``pip install 'chmpc[fast]'``), "numpy", or "auto" (numba
    when it is installed). Both compute the same steps; their results can differ in the last
    bits of sums. (Games whose safe sets change with t are walked in numpy either way.)"""

    feasibility_tol: float = 1e-9
    polish: bool = True
    max_sweeps: int = 100
    backend: str = "auto"

    def __post_init__(self) -> None:
        use_compiled(self.backend)  # validates it
        if not 0.0 <= self.feasibility_tol < 1e-3:
            raise ValueError(f"feasibility_tol must be in [0, 1e-3), got {self.feasibility_tol}")
        if self.max_sweeps < 0:
            raise ValueError(f"max_sweeps must be >= 0, got {self.max_sweeps}")


@dataclass(frozen=True)
class Decision:
    """The solution of DM_3 at one state.

    gamma: (N, |U^1|) rows in the simplex; value and safety: of gamma (Props. 1 and 2);
    upper_bound: the LP bound over all distributions on sequences (None when infeasible);
    lower_bound: the best feasible pure sequence's value (None when infeasible);
    feasible: safety >= 1 - epsilon (to feasibility_tol); action: the most likely action of gamma_0.
    """

    gamma: FloatArray
    value: float
    safety: float
    upper_bound: float | None
    lower_bound: float | None
    feasible: bool
    action: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "action", int(np.argmax(self.gamma[0])))

    @property
    def gap(self) -> float | None:
        """upper_bound - value: how far from optimal the value can be at most."""
        return None if self.upper_bound is None else self.upper_bound - self.value

    def to_dict(self) -> dict:
        return {"gamma": self.gamma.tolist(), "value": self.value, "safety": self.safety,
                "upper_bound": self.upper_bound, "lower_bound": self.lower_bound,
                "feasible": self.feasible, "action": self.action}


def solve_tables(f: FloatArray, g: FloatArray, epsilon: float,
                 options: SolverOptions = SolverOptions()) -> Decision:
    """DM_3 on precomputed tables F (values) and G (safety) of all pure sequences."""
    level = 1.0 - epsilon  # as GameSpec.safety_level
    if not float(g.max()) >= level - options.feasibility_tol:
        return _most_safe(f, g, options)
    return _solve_at_level(f, g, level, options)


def _solve_at_level(f: FloatArray, g: FloatArray, level: float, options: SolverOptions) -> Decision:
    """max value s.t. safety >= level - feasibility_tol, for a level some pure sequence reaches."""
    backend = solver_backend(options.backend)
    best, value, safety, upper, lower, unsettled = backend.search(f, g, level, options.feasibility_tol,
                                                                  options.max_sweeps)
    if unsettled and options.polish:
        cand = polish(backend, f, g, best, level)
        cand_value, cand_safety = (float(x[0]) for x in backend.evaluate_many(f, g, cand[None]))
        if cand_safety >= level - options.feasibility_tol and cand_value > value:
            best, value, safety = cand, cand_value, cand_safety
    return Decision(gamma=best, value=value, safety=safety, upper_bound=upper, lower_bound=lower,
                    feasible=True)


def _most_safe(f: FloatArray, g: FloatArray, options: SolverOptions) -> Decision:
    """Nothing is feasible: the safest rule (max_s G[s] is the best any Gamma reaches), best value among those."""
    exact = SolverOptions(feasibility_tol=0.0, polish=options.polish,
                          max_sweeps=options.max_sweeps, backend=options.backend)
    inner = _solve_at_level(f, g, float(g.max()), exact)
    return Decision(gamma=inner.gamma, value=inner.value, safety=inner.safety,
                    upper_bound=None, lower_bound=None, feasible=False)


def decide(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
           options: SolverOptions = SolverOptions(), levels: tuple[int, ...] | None = None) -> Decision:
    """Solve DM_3 at ``state`` at time t with ``belief`` over ``levels`` (the spec's K by default)."""
    tables = sequence_tables(models, state, belief, t, levels, backend=options.backend)
    return solve_tables(tables.value, tables.safety, models.spec.epsilon, options)


def decide_paper(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                 maxiter: int = 100, levels: tuple[int, ...] | None = None, backend: str = "auto") -> Decision:
    """The paper's method: SLSQP, finite-difference derivatives, uniform start, Props. 1-2 per evaluation
    (:func:`chmpc.engine.prediction.sparse.predict` with ``backend``).

    Returned for comparison; bounds are not computed (None).
    """
    n, a = models.spec.horizon, models.graph.n_actions[0]
    level = models.spec.safety_level

    @lru_cache(maxsize=4 * (n * a + 1))
    def pred_at(key: bytes) -> Prediction:
        z = np.frombuffer(key, dtype=np.float64)
        return predict(models, state, belief, clip_to_simplices(z.reshape(n, a)), t, levels, backend)

    def pred(z: FloatArray) -> Prediction:
        # value and safety share one forward pass per point (SLSQP differentiates both there)
        return pred_at(np.ascontiguousarray(z, dtype=np.float64).tobytes())

    cons = [{"type": "eq", "fun": lambda z: z.reshape(n, a).sum(axis=1) - 1.0},
            {"type": "ineq", "fun": lambda z: pred(z).safety - level}]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(lambda z: -pred(z).value, np.full(n * a, 1.0 / a), bounds=[(0.0, 1.0)] * (n * a),
                       constraints=cons, method="SLSQP", options={"maxiter": maxiter})
    gamma = clip_to_simplices(res.x.reshape(n, a))
    out = predict(models, state, belief, gamma, t, levels, backend)
    return Decision(gamma=gamma, value=out.value, safety=out.safety, upper_bound=None, lower_bound=None,
                    feasible=out.safety >= level - SolverOptions().feasibility_tol)
