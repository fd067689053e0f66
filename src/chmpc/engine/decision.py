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

Masked actions (:meth:`chmpc.core.game.Game.ego_sequences_available`) are excluded from the
problem, not priced: the rules searched are those whose support holds allowed sequences only
(:mod:`chmpc.engine.solver.masks`; the bounds are those over the allowed sequences).

Where nothing is feasible (max_s G[s] < 1 - epsilon over the allowed s, which is also the
largest safety any Gamma reaches), the result says feasible=False and is the fallback of
``SolverOptions.fallback``: "lexicographic" (the default; :mod:`chmpc.engine.solver.fallback`)
maximizes P(safe through step 1), then through step 2, ..., through step N, then takes the
game's least risky sequence (:meth:`chmpc.core.game.Game.risk_order`), then the best value;
"safest_then_value" maximizes safety, then value.
:func:`decide_paper` is the paper's own method: SLSQP with finite-difference derivatives from a
uniform start, each evaluation a forward prediction (Props. 1 and 2).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize

from chmpc.engine.backend import use_compiled
from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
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
from chmpc.engine.prediction.sparse import Prediction, predict, sequence_tables, survival_tables
from chmpc.engine.solver.backend import solver_backend
from chmpc.engine.solver.fallback import FALLBACKS, FallbackInputs, lexicographic_sequence
from chmpc.engine.solver.masks import allowed_table, penalized_tables, repair, support_is_allowed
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
    bits of sums. (Games whose safe sets change with t are walked in numpy either way.)
    fallback: the rule where none is feasible: "lexicographic" (max P(safe through step 1),
    then through step 2, ..., N, then the game's risk order, then value:
    :mod:`chmpc.engine.solver.fallback`) or "safest_then_value" (max safety, then value).
    terminal: also ask the horizon's last state to lie in the game's terminal set
    (:meth:`chmpc.core.game.Game.ego_terminal_ok`; none by default): a sequence ending outside
    it counts as unsafe, P(x_1..x_N in Omega, x_N in T). Not the paper's (False: DM_3 as written)."""

    feasibility_tol: float = 1e-9
    polish: bool = True
    max_sweeps: int = 100
    backend: str = "auto"
    fallback: str = "lexicographic"
    terminal: bool = False

    def __post_init__(self) -> None:
        use_compiled(self.backend)  # validates it
        if self.fallback not in FALLBACKS:
            raise ConfigError("fallback", f"must be one of {list(FALLBACKS)}, got {self.fallback!r}")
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
    feasible: safety >= 1 - epsilon (to feasibility_tol); fallback: the ``SolverOptions.fallback``
    that chose gamma where nothing is feasible (None when feasible); action: the most likely
    action of gamma_0.
    """

    gamma: FloatArray
    value: float
    safety: float
    upper_bound: float | None
    lower_bound: float | None
    feasible: bool
    fallback: str | None = None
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
                "feasible": self.feasible, "fallback": self.fallback, "action": self.action}


def solve_tables(f: FloatArray, g: FloatArray, epsilon: float, options: SolverOptions = SolverOptions(),
                 allowed: BoolArray | None = None,
                 fallback_inputs: Callable[[], FallbackInputs] | None = None) -> Decision:
    """DM_3 on precomputed tables F (values) and G (safety) of all pure sequences.

    ``allowed``: which sequences the rule's support may hold (F's shape, or flat in C order;
    None: all), as :meth:`chmpc.core.game.Game.ego_sequences_available`. ``fallback_inputs``:
    called only where nothing is feasible and the fallback is "lexicographic", for the
    per-step survival tables and the risk order; None: only G is known, so the chain is
    P_N alone (then value decides)."""
    level = 1.0 - epsilon  # as GameSpec.safety_level
    mask = allowed_table(allowed, f.shape)
    reach = float(g.max() if mask is None else g[mask].max())
    if not reach >= level - options.feasibility_tol:
        return _fallback(f, g, mask, reach, options, fallback_inputs)
    if mask is None:
        return _solve_at_level(f, g, level, options)
    return _solve_allowed(f, g, mask, level, options)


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


def _solve_allowed(f: FloatArray, g: FloatArray, allowed: BoolArray, level: float,
                   options: SolverOptions) -> Decision:
    """:func:`_solve_at_level` over the rules whose support holds allowed sequences only: the
    search on the penalized tables (whose LP bound and best pure sequence are those of the
    allowed sequences), its rule verified and, if its support holds a disallowed sequence,
    repaired (:mod:`chmpc.engine.solver.masks`)."""
    f_pen, g_pen = penalized_tables(f, g, allowed)
    found = _solve_at_level(f_pen, g_pen, level, options)
    gamma = found.gamma
    if not support_is_allowed(gamma, allowed):
        gamma = repair(f, g, allowed, gamma, level, options.feasibility_tol, options.max_sweeps)
    if not support_is_allowed(gamma, allowed):
        raise AssertionError("the decision's support holds a masked sequence")
    value, safety = (float(x[0]) for x in solver_backend(options.backend).evaluate_many(f, g, gamma[None]))
    return Decision(gamma=gamma, value=value, safety=safety, upper_bound=found.upper_bound,
                    lower_bound=found.lower_bound, feasible=True)


def _fallback(f: FloatArray, g: FloatArray, allowed: BoolArray | None, reach: float, options: SolverOptions,
              inputs: Callable[[], FallbackInputs] | None) -> Decision:
    """Nothing is feasible (``reach``: the largest safety of an allowed sequence, also the
    largest any allowed Gamma reaches): the rule of ``options.fallback``, feasible=False."""
    if options.fallback == "safest_then_value":
        # the level keeps feasibility_tol's slack: sequences whose safety ties with ``reach`` up
        # to rounding take part, as the lexicographic fallback's ties do
        inner = (_solve_at_level(f, g, reach, options) if allowed is None
                 else _solve_allowed(f, g, allowed, reach, options))
        gamma, value, safety = inner.gamma, inner.value, inner.safety
    else:
        known = FallbackInputs(survival=(g,)) if inputs is None else inputs()
        best = lexicographic_sequence(f, known, allowed, options.feasibility_tol)
        gamma = pure_gamma(np.unravel_index(best, f.shape), f.shape[0])
        value, safety = float(f.ravel()[best]), float(g.ravel()[best])
    return Decision(gamma=gamma, value=value, safety=safety, upper_bound=None, lower_bound=None,
                    feasible=False, fallback=options.fallback)


def fallback_inputs(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                    levels: tuple[int, ...] | None = None) -> FallbackInputs:
    """The lexicographic fallback's inputs at ``state``: the survival tables S_1..S_N
    (:func:`chmpc.engine.prediction.sparse.survival_tables`) and the game's risk order of every
    ego sequence (:meth:`chmpc.core.game.Game.risk_order`)."""
    a1, n = models.graph.n_actions[0], models.spec.horizon
    sequences = np.indices((a1,) * n).reshape(n, -1).T  # C order: u_0 most significant
    row = np.asarray(state, dtype=np.float64).reshape(-1)
    risk = models.game.risk_order(row, np.ascontiguousarray(sequences, dtype=np.int64))
    return FallbackInputs(survival=survival_tables(models, state, belief, t, levels),
                          risk=None if risk is None else np.asarray(risk, dtype=np.float64))


def decide(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
           options: SolverOptions = SolverOptions(), levels: tuple[int, ...] | None = None,
           clear: BoolArray | None = None) -> Decision:
    """Solve DM_3 at ``state`` at time t with ``belief`` over ``levels`` (the spec's K by default),
    over the rules that use the ego's available sequences only
    (:meth:`chmpc.core.game.Game.ego_sequences_available`). ``clear``: (N, |U^1|^N), whether
    each ego sequence keeps clear of deterministic agents outside the game through step k
    (:func:`chmpc.scenarios.traffic.clear_of_traffic`); the safety through step k is then
    S_k times it, exactly, as for the terminal condition."""
    tables = sequence_tables(models, state, belief, t, levels, backend=options.backend)
    row = np.asarray(state, dtype=np.float64).reshape(-1)
    allowed = models.game.ego_sequences_available(row, models.spec.horizon)
    terminal = terminal_table(models, row, tables.safety.shape) if options.terminal else None
    through = step_factors(clear, terminal, models.spec.horizon, tables.safety.shape)

    def inputs() -> FallbackInputs:
        known = fallback_inputs(models, state, belief, t, levels)
        if through is None:
            return known
        return FallbackInputs(survival=tuple(s * f for s, f in zip(known.survival, through)), risk=known.risk)

    safety = tables.safety if through is None else tables.safety * through[-1]
    return solve_tables(tables.value, safety, models.spec.epsilon, options, allowed, inputs)


def step_factors(clear: BoolArray | None, terminal: FloatArray | None, horizon: int,
                 shape: tuple[int, ...]) -> list[FloatArray] | None:
    """The 0/1 factors of the survival through steps 1..N from the ego's own sequence: the
    ``clear`` table's rows, the terminal condition at the last step (None: none)."""
    if clear is None and terminal is None:
        return None
    factors = [np.ones(shape) for _ in range(horizon)]
    if clear is not None:
        table = np.asarray(clear)
        if table.dtype != np.bool_ or table.shape != (horizon, int(np.prod(shape))):
            raise ValueError(f"clear must be a bool array of shape {(horizon, int(np.prod(shape)))}, "
                             f"got {table.shape} {table.dtype}")
        factors = [f * table[k].reshape(shape) for k, f in enumerate(factors)]
    if terminal is not None:
        factors[-1] = factors[-1] * terminal
    return factors


def terminal_table(models: LevelKModels, state: FloatArray, shape: tuple[int, ...]) -> FloatArray | None:
    """1.0 where the ego's sequence ends in the game's terminal set, 0.0 elsewhere, in the
    tables' shape (:meth:`chmpc.core.game.Game.ego_terminal_ok`); None: the game states none.
    The ego's own end state follows from its sequence alone, so the safety with the terminal
    condition is the table's safety times this, exactly."""
    ok = models.game.ego_terminal_ok(np.asarray(state, dtype=np.float64).reshape(-1), models.spec.horizon)
    if ok is None:
        return None
    ok = np.asarray(ok)
    if ok.dtype != np.bool_ or ok.size != int(np.prod(shape)):
        raise ValueError(f"ego_terminal_ok must give one bool per sequence ({int(np.prod(shape))}), got {ok.shape} {ok.dtype}")
    return ok.reshape(shape).astype(np.float64)


def decide_paper(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                 maxiter: int = 100, levels: tuple[int, ...] | None = None, backend: str = "auto") -> Decision:
    """The paper's method: SLSQP, finite-difference derivatives, uniform start, Props. 1-2 per evaluation
    (:func:`chmpc.engine.prediction.sparse.predict` with ``backend``).

    Returned for comparison (no controller uses it); bounds are not computed (None). It is the
    paper's method as written: masked sequences (``Game.ego_sequences_available``) are not
    excluded, so a masked action may get mass; :func:`decide` excludes them exactly.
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
