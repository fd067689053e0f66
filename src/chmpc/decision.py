"""The ego's decision (Eq. DM_3): a chance-constrained choice of a randomized open-loop rule.

    maximize_Gamma  value(Gamma)   s.t.  safety(Gamma) >= 1 - epsilon,   gamma_tau in the simplex.

Both functions are multilinear in (gamma_0..gamma_{N-1}): value(Gamma) = sum_s F[s] prod_tau
gamma_tau(s_tau), with F the value of pure sequence s (likewise safety with G). So the solver

1. tabulates F and G once (:func:`chmpc.prediction.sequence_tables`);
2. takes the best feasible pure sequence: a lower bound on the optimum;
3. solves the LP over arbitrary distributions on sequences, in closed form (an optimum mixes at
   most two sequences): an upper bound, since product distributions are a subset of all;
   when the LP optimum is itself a product rule (one sequence, or two differing in one step)
   it is returned as certified optimal;
4. otherwise takes the best rules that mix one step only (each an exact LP in that step), improves
   them and the best pure sequences by exact block-coordinate ascent (with the other gammas
   fixed, the problem in gamma_tau is an LP with one constraint, solved in closed form), and
   polishes the best with SLSQP on exact gradients of the multilinear forms.

Where nothing is feasible (max_s G[s] < 1 - epsilon, which is also the largest safety any Gamma
reaches), the result maximizes safety (and then value) and says feasible=False.
:func:`decide_paper` is the paper's own method: SLSQP with finite-difference derivatives from a
uniform start, each evaluation a forward prediction (Props. 1 and 2).
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from chmpc.game import FloatArray
from chmpc.levelk import LevelKModels
from chmpc.prediction import Prediction, predict, sequence_tables


@dataclass(frozen=True)
class SolverOptions:
    """feasibility_tol: slack allowed on safety >= 1 - epsilon (floating point only);
    polish: run SLSQP on exact gradients after the coordinate ascent;
    max_sweeps: bound on the coordinate-ascent sweeps."""

    feasibility_tol: float = 1e-9
    polish: bool = True
    max_sweeps: int = 100

    def __post_init__(self) -> None:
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


# -- the multilinear forms ---------------------------------------------------------------
def multilinear(table: FloatArray, gamma: FloatArray) -> float:
    """sum_s table[s] prod_tau gamma[tau, s_tau]."""
    out = table
    for g in gamma[::-1]:
        out = out @ g
    return float(out)


def multilinear_batch(tables: FloatArray, gammas: FloatArray) -> FloatArray:
    """:func:`multilinear` of a stack of tables (T, |U^1|, ..., |U^1|) at a batch of rules
    ``gammas`` (K, N, |U^1|): shape (T, K)."""
    n = gammas.shape[1]
    axes = "abcdefghijklmnop"[:n]
    spec = ",".join(["t" + axes, *(f"z{c}" for c in axes)]) + "->tz"
    return np.einsum(spec, tables, *(gammas[:, tau, :] for tau in range(n)))


def multilinear_grad(table: FloatArray, gamma: FloatArray) -> FloatArray:
    """d/d gamma[tau, a] of :func:`multilinear`, shape (N, |U^1|), from shared contractions:
    the table contracted with gamma_0..gamma_{tau-1} (a prefix) times the outer product of
    gamma_{tau+1}..gamma_{N-1} (a suffix)."""
    n, a = table.ndim, table.shape[0]
    suffixes = [np.ones(1)]
    for tau in range(n - 1, 0, -1):
        suffixes.append((gamma[tau][:, None] * suffixes[-1][None, :]).ravel())
    suffixes.reverse()  # suffixes[tau]: outer product of the gammas after step tau
    grad = np.empty((n, a))
    prefix = table.reshape(a, -1)
    for tau in range(n):
        grad[tau] = prefix.reshape(a, -1) @ suffixes[tau]
        prefix = gamma[tau] @ prefix.reshape(a, -1)
    return grad


def multilinear_partial(table: FloatArray, gamma: FloatArray, tau: int) -> FloatArray:
    """d/d gamma[tau, .] of :func:`multilinear`: the table contracted with every other gamma."""
    others = np.ones(1)
    for j in range(table.ndim):
        if j != tau:  # the outer product of the other gammas, in the table's axis order
            others = (others[:, None] * gamma[j][None, :]).ravel()
    return np.moveaxis(table, tau, 0).reshape(table.shape[0], -1) @ others


def pure_gamma(seq: tuple[int, ...] | np.ndarray, n_actions: int) -> FloatArray:
    """The degenerate rule that plays sequence ``seq`` with probability 1."""
    g = np.zeros((len(seq), n_actions))
    g[np.arange(len(seq)), np.asarray(seq)] = 1.0
    return g


# -- the LPs -----------------------------------------------------------------------------
def best_on_simplex(a: FloatArray, b: FloatArray, level: float) -> FloatArray | None:
    """Exact argmax_p a.p s.t. b.p >= level over the simplex; None if no p is feasible.

    With one constraint besides the simplex an optimum has at most two support points: a
    feasible vertex i, or a mix of a feasible i and an infeasible j of higher value with the
    constraint tight. A point dominated in (a, b) by another on its side of the constraint is
    never needed, so pairs are formed among the Pareto-maximal points only.
    """
    ok = b >= level
    if not ok.any():
        return None
    feas = np.flatnonzero(ok)
    i0 = int(feas[np.argmax(a[feas])])
    p = np.zeros(len(a))
    p[i0] = 1.0
    better = np.flatnonzero(~ok & (a > a[i0]))
    if len(better) == 0:
        return p
    right, left = _pareto_maximal(feas, a, b), _pareto_maximal(better, a, b)
    theta = (level - b[left][None, :]) / (b[right][:, None] - b[left][None, :])  # weight on right
    val = theta * a[right][:, None] + (1.0 - theta) * a[left][None, :]
    r, c = np.unravel_index(int(np.argmax(val)), val.shape)
    if val[r, c] <= a[i0]:
        return p
    p[i0] = 0.0
    p[right[r]] += theta[r, c]
    p[left[c]] += 1.0 - theta[r, c]
    return p


def _pareto_maximal(idx: np.ndarray, a: FloatArray, b: FloatArray) -> np.ndarray:
    """The indices in ``idx`` not dominated in (a, b) by another index in ``idx``."""
    order = idx[np.lexsort((-b[idx], -a[idx]))]  # a descending, then b descending
    bs = b[order]
    prev_best = np.concatenate(([-np.inf], np.maximum.accumulate(bs)[:-1]))
    return order[bs > prev_best]


def lp_bound(values: FloatArray, safety: FloatArray, level: float) -> tuple[float, FloatArray] | None:
    """max_p p.values s.t. p.safety >= level over all distributions p on sequences; None if infeasible."""
    p = best_on_simplex(values, safety, level)
    return None if p is None else (float(p @ values), p)


# -- local search ------------------------------------------------------------------------
def _coordinate_ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                       sweeps: int) -> FloatArray:
    """Exact block-coordinate ascent from a feasible gamma; each block is an LP in gamma_tau."""
    gamma = gamma.copy()
    current = multilinear(f, gamma)
    for _ in range(sweeps):
        before = current
        for tau in range(gamma.shape[0]):
            a = multilinear_partial(f, gamma, tau)
            b = multilinear_partial(g, gamma, tau)
            value, weights = _small_simplex_lp(a.tolist(), b.tolist(), level)
            if value > float(a @ gamma[tau]) + 1e-13:
                gamma[tau] = weights
        current = multilinear(f, gamma)
        if current <= before + 1e-13:
            break
    return gamma


def _project(gamma: FloatArray) -> FloatArray:
    gamma = np.clip(gamma, 0.0, None)
    return gamma / gamma.sum(axis=1, keepdims=True)


def _slsqp(f: FloatArray, g: FloatArray, gamma0: FloatArray, level: float) -> FloatArray:
    """Local solution of DM_3 by SLSQP on the exact gradients of the multilinear forms."""
    n, a = gamma0.shape
    eq_jac = np.kron(np.eye(n), np.ones((1, a)))
    cons = [
        {"type": "eq", "fun": lambda z: z.reshape(n, a).sum(axis=1) - 1.0, "jac": lambda z: eq_jac},
        {"type": "ineq", "fun": lambda z: multilinear(g, z.reshape(n, a)) - level,
         "jac": lambda z: multilinear_grad(g, z.reshape(n, a)).ravel()},
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(lambda z: -multilinear(f, z.reshape(n, a)), gamma0.ravel(),
                       jac=lambda z: -multilinear_grad(f, z.reshape(n, a)).ravel(),
                       bounds=[(0.0, 1.0)] * (n * a), constraints=cons, method="SLSQP",
                       options={"maxiter": 200, "ftol": 1e-12})
    return _project(res.x.reshape(n, a))


def solve_tables(f: FloatArray, g: FloatArray, epsilon: float,
                 options: SolverOptions = SolverOptions()) -> Decision:
    """DM_3 on precomputed tables F (values) and G (safety) of all pure sequences."""
    if not float(g.max()) >= 1.0 - epsilon - options.feasibility_tol:
        return _most_safe(f, g, options)
    return _solve_at_level(f, g, 1.0 - epsilon, options)


def _solve_at_level(f: FloatArray, g: FloatArray, level: float, options: SolverOptions) -> Decision:
    """max value s.t. safety >= level - feasibility_tol, for a level some pure sequence reaches."""
    a = f.shape[0]
    fv, gv = f.ravel(), g.ravel()
    tol = options.feasibility_tol
    feasible = np.flatnonzero(gv >= level - tol)
    first_best = int(feasible[np.argmax(fv[feasible])])  # ties: the first sequence
    lower = float(fv[first_best])
    lp = lp_bound(fv, gv, level - tol)
    upper = lower if lp is None else max(lp[0], lower)
    # candidates aim at the constraint itself; the tolerance only decides acceptance
    best = pure_gamma(np.unravel_index(first_best, f.shape), a)
    if upper > lower:
        best = _improve(f, g, best, lp_bound(fv, gv, level), level, upper, tol, options)
    return Decision(gamma=best, value=multilinear(f, best), safety=multilinear(g, best),
                    upper_bound=upper, lower_bound=lower, feasible=True)


def _improve(f: FloatArray, g: FloatArray, best: FloatArray, lp: tuple[float, FloatArray] | None,
             level: float, upper: float, tol: float, options: SolverOptions) -> FloatArray:
    """From the best pure sequence towards the bound, stopping as soon as the bound is attained:
    the LP optimum when it is a product rule; else the best of the one-step mixes and of the
    rules on the segment towards the LP optimum's marginals (the problem is not concave, and
    those lean towards the better, unsafe sequences the bound mixes in); then coordinate ascent
    from it; then SLSQP, unless that point is already a KKT point."""
    goal = upper - 1e-12 * (1.0 + abs(upper))
    exact = _exact_product(lp, f.shape)
    if exact is not None and multilinear(g, exact) >= level - tol:
        return exact
    candidates = np.stack([best, *_one_step_mixes(f, g, level)])
    if lp is not None:
        candidates = np.concatenate([candidates, _segment(best, _marginals(lp[1], f.shape))])
    values, safety = multilinear_batch(np.stack([f, g]), candidates)
    feasible = safety >= level - tol
    pick = int(np.argmax(np.where(feasible, values, -np.inf)))
    best, best_value = candidates[pick], float(values[pick])
    # a KKT point is block-optimal too (each gamma_tau maximizes f + mu g), so neither the
    # coordinate ascent nor SLSQP, which seeks a KKT point, has anything to add from one
    steps = [lambda c: _coordinate_ascent(f, g, c, level, options.max_sweeps)]
    if options.polish:
        steps.append(lambda c: _slsqp(f, g, c, level))
    for step in steps:
        if best_value >= goal or is_kkt_point(f, g, best, level):
            break
        cand = step(best)
        if multilinear(g, cand) >= level - tol and multilinear(f, cand) > best_value:
            best, best_value = cand, multilinear(f, cand)
    return best


def _segment(start: FloatArray, end: FloatArray, points: int = 64) -> FloatArray:
    """The rules (1 - s) start + s end for s on a grid of (0, 1], shape (points, N, |U^1|)."""
    s = np.linspace(0.0, 1.0, points + 1)[1:, None, None]
    return (1.0 - s) * start[None] + s * end[None]


def _marginals(p: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """The per-step marginals of a distribution p over sequences."""
    p = np.clip(p, 0.0, None).reshape(shape)
    n = len(shape)
    return _project(np.stack([p.sum(axis=tuple(j for j in range(n) if j != tau)) for tau in range(n)]))


def is_kkt_point(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float = 1e-9) -> bool:
    """First-order optimality (KKT) of ``gamma`` for max f s.t. g >= level on the simplices.

    With the multilinear forms linear in each gamma_tau, KKT means one multiplier mu >= 0
    (mu = 0 when the constraint is slack) makes every action in the support of every gamma_tau
    maximize the partial derivative of f + mu g over U^1.
    """
    lo, hi = 0.0, (np.inf if multilinear(g, gamma) <= level + tol else 0.0)
    grad_f, grad_g = multilinear_grad(f, gamma).tolist(), multilinear_grad(g, gamma).tolist()
    for tau in range(gamma.shape[0]):
        a, b = grad_f[tau], grad_g[tau]
        for u in np.flatnonzero(gamma[tau] > 1e-12).tolist():
            for v in range(len(a)):  # need a[v] - a[u] <= mu (b[u] - b[v])
                da, db = a[v] - a[u], b[u] - b[v]
                if db > 1e-15:
                    lo = max(lo, da / db)
                elif db < -1e-15:
                    hi = min(hi, da / db)
                elif da > tol:
                    return False
    return lo <= hi + tol


def _exact_product(lp: tuple[float, FloatArray] | None, shape: tuple[int, ...]) -> FloatArray | None:
    """The LP optimum as a product rule, when its support is two sequences differing in one step."""
    if lp is None:
        return None
    support = np.flatnonzero(lp[1] > 0.0)
    if len(support) != 2:
        return None
    s0, s1 = (np.array(np.unravel_index(i, shape)) for i in support)
    differ = np.flatnonzero(s0 != s1)
    if len(differ) != 1:
        return None
    gamma = pure_gamma(s0, shape[0])
    tau = int(differ[0])
    gamma[tau] = 0.0
    gamma[tau, s0[tau]] = lp[1][support[0]]
    gamma[tau, s1[tau]] = lp[1][support[1]]
    return gamma


def _one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> list[FloatArray]:
    """For each step tau, the best rule that mixes gamma_tau only, the other steps pure.

    With the other steps fixed to a pure sequence, value and safety are linear in gamma_tau:
    each such slice is an LP on the simplex, solved exactly (a vertex or a two-point mix).
    """
    n, a = f.ndim, f.shape[0]
    rows = a ** (n - 1)
    fa = np.concatenate([np.moveaxis(f, tau, -1).reshape(rows, a) for tau in range(n)])
    ga = np.concatenate([np.moveaxis(g, tau, -1).reshape(rows, a) for tau in range(n)])
    value, weights = _rowwise_simplex_lp(fa, ga, level)
    out = []
    for tau in range(n):
        r = int(np.argmax(value[tau * rows:(tau + 1) * rows]))
        if not np.isfinite(value[tau * rows + r]):
            continue
        rest = np.unravel_index(r, (a,) * (n - 1))
        gamma = pure_gamma((*rest[:tau], 0, *rest[tau:]), a)
        gamma[tau] = weights[tau * rows + r]
        out.append(gamma)
    return out


def _small_simplex_lp(a: list[float], b: list[float], level: float) -> tuple[float, FloatArray]:
    """:func:`best_on_simplex` for a handful of actions, in plain Python (no array overhead):
    (value, weights); value -inf when no point is feasible."""
    n = len(a)
    best, bi, bj, theta = -np.inf, -1, -1, 1.0
    for i in range(n):
        if b[i] < level:
            continue
        if a[i] > best:
            best, bi, bj, theta = a[i], i, i, 1.0
        for j in range(n):
            if b[j] < level and a[j] > a[i]:
                t = (level - b[j]) / (b[i] - b[j])
                v = t * a[i] + (1.0 - t) * a[j]
                if v > best:
                    best, bi, bj, theta = v, i, j, t
    weights = np.zeros(n)
    if bi >= 0:
        weights[bi] += theta
        weights[bj] += 1.0 - theta
    return best, weights


def _rowwise_simplex_lp(a: FloatArray, b: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """:func:`best_on_simplex` for every row of (R, A) arrays at once: (values (R,), weights (R, A));
    value -inf where a row has no feasible point."""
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
    weights[np.arange(rows), best_pure] = 1.0
    use_mix = mix_value > value
    i, j = np.divmod(flat, n)
    r = np.flatnonzero(use_mix)
    weights[r] = 0.0
    weights[r, i[r]] = theta[r, i[r], j[r]]
    weights[r, j[r]] += 1.0 - theta[r, i[r], j[r]]
    return np.maximum(value, mix_value), weights


def _most_safe(f: FloatArray, g: FloatArray, options: SolverOptions) -> Decision:
    """Nothing is feasible: the safest rule (max_s G[s] is the best any Gamma reaches), best value among those."""
    exact = SolverOptions(feasibility_tol=0.0, polish=options.polish,
                          max_sweeps=options.max_sweeps)
    inner = _solve_at_level(f, g, float(g.max()), exact)
    return Decision(gamma=inner.gamma, value=inner.value, safety=inner.safety,
                    upper_bound=None, lower_bound=None, feasible=False)


def decide(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
           options: SolverOptions = SolverOptions(), levels: tuple[int, ...] | None = None) -> Decision:
    """Solve DM_3 at ``state`` at time t with ``belief`` over ``levels`` (the spec's K by default)."""
    tables = sequence_tables(models, state, belief, t, levels)
    return solve_tables(tables.value, tables.safety, models.spec.epsilon, options)


def decide_paper(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                 maxiter: int = 100, levels: tuple[int, ...] | None = None) -> Decision:
    """The paper's method: SLSQP, finite-difference derivatives, uniform start, Props. 1-2 per evaluation.

    Returned for comparison; bounds are not computed (None).
    """
    n, a = models.spec.horizon, models.graph.n_actions[0]
    level = 1.0 - models.spec.epsilon

    @lru_cache(maxsize=4 * (n * a + 1))
    def pred_at(key: bytes) -> Prediction:
        z = np.frombuffer(key, dtype=np.float64)
        return predict(models, state, belief, _project(z.reshape(n, a)), t, levels)

    def pred(z: FloatArray) -> Prediction:
        # value and safety share one forward pass per point (SLSQP differentiates both there)
        return pred_at(np.ascontiguousarray(z, dtype=np.float64).tobytes())

    cons = [{"type": "eq", "fun": lambda z: z.reshape(n, a).sum(axis=1) - 1.0},
            {"type": "ineq", "fun": lambda z: pred(z).safety - level}]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(lambda z: -pred(z).value, np.full(n * a, 1.0 / a), bounds=[(0.0, 1.0)] * (n * a),
                       constraints=cons, method="SLSQP", options={"maxiter": maxiter})
    gamma = _project(res.x.reshape(n, a))
    out = predict(models, state, belief, gamma, t, levels)
    return Decision(gamma=gamma, value=out.value, safety=out.safety, upper_bound=None, lower_bound=None,
                    feasible=out.safety >= level - SolverOptions().feasibility_tol)
