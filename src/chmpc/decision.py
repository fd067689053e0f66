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
4. otherwise takes the best of: the rules that mix one step only (each an exact LP in that
   step) and the rules on the segment towards the LP optimum's marginals; unless it is a KKT
   point already, improves it by exact block-coordinate ascent (with the other gammas fixed,
   the problem in gamma_tau is an LP with one constraint, solved in closed form), then by
   pair exchange (two blocks at a time, where the blocks price safety differently:
   :func:`chmpc.solver_kernels.pair_exchange`), and only then, if still not at a KKT point,
   by SLSQP on exact gradients of the multilinear forms.

The steps on the tables run as compiled loops when numba is installed (``SolverOptions.backend``,
:mod:`chmpc.solver_kernels`), else in numpy; the tests hold the two to each other.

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

from chmpc import solver_kernels
from chmpc.compiled import use_compiled
from chmpc.game import FloatArray
from chmpc.levelk import LevelKModels
from chmpc.prediction import Prediction, predict, sequence_tables


@dataclass(frozen=True)
class SolverOptions:
    """feasibility_tol: slack allowed on safety >= 1 - epsilon (floating point only);
    polish: run SLSQP on exact gradients after the coordinate ascent and pair exchange;
    max_sweeps: bound on the coordinate-ascent sweeps and pair-exchange steps;
    backend: "numba" (the compiled loops of :mod:`chmpc.prediction_kernels` and
    :mod:`chmpc.solver_kernels`, ``pip install 'chmpc[fast]'``), "numpy", or "auto" (numba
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


# -- the multilinear forms ---------------------------------------------------------------
def multilinear(table: FloatArray, gamma: FloatArray) -> float:
    """sum_s table[s] prod_tau gamma[tau, s_tau]."""
    out = table
    for g in gamma[::-1]:
        out = out @ g
    return float(out)


def multilinear_batch(tables: FloatArray, gammas: FloatArray) -> FloatArray:
    """:func:`multilinear` of a stack of tables (T, |U^1|, ..., |U^1|) at a batch of rules
    ``gammas`` (K, N, |U^1|): shape (T, K). Contracted from the last step backwards."""
    t, (k, n, a) = tables.shape[0], gammas.shape
    out = tables.reshape(t, -1, a) @ gammas[:, n - 1, :].T            # (T, a^(N-1), K)
    for tau in range(n - 2, -1, -1):
        out = np.einsum("tpak,ka->tpk", out.reshape(t, -1, a, k), gammas[:, tau, :])
    return out.reshape(t, k)


def multilinear_grad(table: FloatArray, gamma: FloatArray) -> FloatArray:
    """d/d gamma[tau, a] of :func:`multilinear`, shape (N, |U^1|); see :func:`multilinear_grads`."""
    return multilinear_grads(table[None], gamma)[0]


def multilinear_grads(tables: FloatArray, gamma: FloatArray) -> FloatArray:
    """The gradients of a stack of tables (T, |U^1|, ..., |U^1|) at one rule, shape (T, N, |U^1|),
    from shared contractions: each table contracted with gamma_0..gamma_{tau-1} (a prefix)
    times the outer product of gamma_{tau+1}..gamma_{N-1} (a suffix)."""
    t, n, a = tables.shape[0], tables.ndim - 1, tables.shape[1]
    suffixes = [np.ones(1)]
    for tau in range(n - 1, 0, -1):
        suffixes.append((gamma[tau][:, None] * suffixes[-1][None, :]).ravel())
    suffixes.reverse()  # suffixes[tau]: outer product of the gammas after step tau
    grad = np.empty((t, n, a))
    prefix = tables.reshape(t, a, -1)
    for tau in range(n):
        grad[:, tau] = prefix.reshape(t, a, -1) @ suffixes[tau]
        prefix = gamma[tau] @ prefix.reshape(t, a, -1)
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
    for tau, u in enumerate(seq):
        g[tau, u] = 1.0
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


def _slsqp(ops: type[_NumpyOps], f: FloatArray, g: FloatArray, gamma0: FloatArray,
           level: float) -> FloatArray:
    """Local solution of DM_3 by SLSQP on the exact gradients of the multilinear forms."""
    n, a = gamma0.shape
    eq_jac = np.kron(np.eye(n), np.ones((1, a)))
    values = lru_cache(maxsize=8)(lambda key: ops.evaluate(f, g, np.frombuffer(key).reshape(1, n, a)))
    grads = lru_cache(maxsize=8)(lambda key: ops.gradients(f, g, np.frombuffer(key).reshape(n, a)))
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
    return _project(res.x.reshape(n, a))


def solve_tables(f: FloatArray, g: FloatArray, epsilon: float,
                 options: SolverOptions = SolverOptions()) -> Decision:
    """DM_3 on precomputed tables F (values) and G (safety) of all pure sequences."""
    if not float(g.max()) >= 1.0 - epsilon - options.feasibility_tol:
        return _most_safe(f, g, options)
    return _solve_at_level(f, g, 1.0 - epsilon, options)


def _solve_at_level(f: FloatArray, g: FloatArray, level: float, options: SolverOptions) -> Decision:
    """max value s.t. safety >= level - feasibility_tol, for a level some pure sequence reaches."""
    ops = _ops(options)
    best, value, safety, upper, lower, unsettled = ops.search(f, g, level, options.feasibility_tol,
                                                              options.max_sweeps)
    if unsettled and options.polish:
        cand = _slsqp(ops, f, g, best, level)
        cand_value, cand_safety = (float(x[0]) for x in ops.evaluate(f, g, cand[None]))
        if cand_safety >= level - options.feasibility_tol and cand_value > value:
            best, value, safety = cand, cand_value, cand_safety
    return Decision(gamma=best, value=value, safety=safety, upper_bound=upper, lower_bound=lower,
                    feasible=True)


def _search(ops: type[_NumpyOps], f: FloatArray, g: FloatArray, level: float, tol: float,
            sweeps: int) -> tuple[FloatArray, float, float, bool]:
    """The bounds and the search up to the SLSQP polish: (gamma, upper, lower, unsettled).

    The best feasible pure sequence is the lower bound and the start; the LP over
    distributions on sequences the upper bound. Towards the bound, stopping as soon as it is
    attained: the LP optimum when it is a product rule; else the best of the one-step mixes and
    of the rules on the segment towards the LP optimum's marginals (the problem is not concave,
    and those lean towards the better, unsafe sequences the bound mixes in); then coordinate
    ascent from it; then pair exchange. Unsettled: the result is neither at the bound nor a KKT
    point, so SLSQP may still improve it.
    """
    a = f.shape[0]
    fv, gv = f.ravel(), g.ravel()
    feasible = np.flatnonzero(gv >= level - tol)
    first_best = int(feasible[np.argmax(fv[feasible])])  # ties: the first sequence
    lower = float(fv[first_best])
    lp = ops.lp(fv, gv, level - tol)
    upper = lower if lp is None else max(lp.value, lower)
    best = pure_gamma(np.unravel_index(first_best, f.shape), a)
    if not upper > lower:
        return best, upper, lower, False
    goal = upper - 1e-12 * (1.0 + abs(upper))
    lp = ops.lp(fv, gv, level)  # candidates aim at the constraint itself; tol only decides acceptance
    exact = None if lp is None else lp.product_rule(f.shape)
    if exact is not None and ops.evaluate(f, g, exact[None])[1][0] >= level - tol:
        return exact, upper, lower, False
    best, best_value = _best_candidate(ops, f, g, best, None if lp is None else lp.marginals(f.shape),
                                       level, tol)
    # a KKT point is block-optimal too (each gamma_tau maximizes f + mu g), so neither the
    # coordinate ascent nor SLSQP, which seeks a KKT point, has anything to add from one
    steps = [lambda c: ops.ascent(f, g, c, level, sweeps), lambda c: ops.exchange(f, g, c, level, tol, sweeps)]
    for step in steps:
        if best_value >= goal or ops.kkt(f, g, best, level):
            return best, upper, lower, False
        cand = step(best)
        cand_value, cand_safety = (float(x[0]) for x in ops.evaluate(f, g, cand[None]))
        if cand_safety >= level - tol and cand_value > best_value:
            best, best_value = cand, cand_value
    return best, upper, lower, not (best_value >= goal or ops.kkt(f, g, best, level))


def _search_and_evaluate(ops: type[_NumpyOps], f: FloatArray, g: FloatArray, level: float, tol: float,
                         sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
    """(gamma, value, safety, upper, lower, unsettled) of :func:`_search`."""
    best, upper, lower, unsettled = _search(ops, f, g, level, tol, sweeps)
    value, safety = (float(x[0]) for x in ops.evaluate(f, g, best[None]))
    return best, value, safety, upper, lower, unsettled


@dataclass(frozen=True)
class _LPPair:
    """An optimum of the LP over distributions on sequences: theta on flat sequence i, the rest on j."""

    value: float
    i: int
    j: int
    theta: float

    @classmethod
    def from_distribution(cls, p: FloatArray, values: FloatArray) -> _LPPair:
        support = np.flatnonzero(p > 0.0)
        return cls(float(p @ values), int(support[0]), int(support[-1]), float(p[support[0]]))

    def product_rule(self, shape: tuple[int, ...]) -> FloatArray | None:
        """The optimum as a product rule, when it mixes two sequences that differ in one step."""
        if self.i == self.j or not 0.0 < self.theta < 1.0:
            return None
        s0, s1 = np.unravel_index(self.i, shape), np.unravel_index(self.j, shape)
        differ = [tau for tau in range(len(shape)) if s0[tau] != s1[tau]]
        if len(differ) != 1:
            return None
        gamma = pure_gamma(s0, shape[0])
        tau = differ[0]
        gamma[tau, s0[tau]] = self.theta
        gamma[tau, s1[tau]] = 1.0 - self.theta
        return gamma

    def marginals(self, shape: tuple[int, ...]) -> FloatArray:
        """The per-step marginals of the two-point distribution."""
        out = np.zeros((len(shape), shape[0]))
        for tau, (u, v) in enumerate(zip(np.unravel_index(self.i, shape), np.unravel_index(self.j, shape))):
            out[tau, u] += self.theta
            out[tau, v] += 1.0 - self.theta
        return out


class _NumpyOps:
    """The solver's steps on the tables, in numpy (the oracle of :class:`_CompiledOps`)."""

    @classmethod
    def search(cls, f: FloatArray, g: FloatArray, level: float, tol: float,
               sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
        return _search_and_evaluate(cls, f, g, level, tol, sweeps)

    @staticmethod
    def lp(fv: FloatArray, gv: FloatArray, level: float) -> _LPPair | None:
        p = best_on_simplex(fv, gv, level)
        return None if p is None else _LPPair.from_distribution(p, fv)

    @staticmethod
    def segment(f: FloatArray, g: FloatArray, start: FloatArray, end: FloatArray) -> tuple[FloatArray, FloatArray]:
        coef_f, coef_g = segment_polynomials(f, g, start, end)
        return _polyval(coef_f, SEGMENT_GRID), _polyval(coef_g, SEGMENT_GRID)

    @staticmethod
    def one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> FloatArray:
        mixes = _one_step_mixes(f, g, level)
        return np.stack(mixes) if mixes else np.zeros((0, f.ndim, f.shape[0]))

    @staticmethod
    def evaluate(f: FloatArray, g: FloatArray, gammas: FloatArray) -> tuple[FloatArray, FloatArray]:
        values, safety = multilinear_batch(np.stack([f, g]), gammas)
        return values, safety

    @staticmethod
    def gradients(f: FloatArray, g: FloatArray, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
        grad_f, grad_g = multilinear_grads(np.stack([f, g]), gamma)
        return grad_f, grad_g

    @staticmethod
    def kkt(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float) -> bool:
        return is_kkt_point(f, g, gamma, level)

    @staticmethod
    def ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, sweeps: int) -> FloatArray:
        return _coordinate_ascent(f, g, gamma, level, sweeps)

    @staticmethod
    def exchange(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float,
                 steps: int) -> FloatArray:
        # the same loops as compiled, run by the interpreter: slow, but the same steps
        exchange = solver_kernels.interpreted(solver_kernels.pair_exchange)
        return exchange(f.ravel(), g.ravel(), np.array(gamma, dtype=np.float64), level, tol, steps)


class _CompiledOps(_NumpyOps):
    """The same steps by the compiled kernels of :mod:`chmpc.solver_kernels`; the whole
    search in one call."""

    @classmethod
    def search(cls, f: FloatArray, g: FloatArray, level: float, tol: float,
               sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
        best, value, safety, upper, lower, unsettled = solver_kernels.search(
            f.ravel(), g.ravel(), f.shape[0], f.ndim, level, tol, sweeps, KKT_TOL, SEGMENT_GRID)
        return best, float(value), float(safety), float(upper), float(lower), bool(unsettled)

    @classmethod
    def search_by_steps(cls, f: FloatArray, g: FloatArray, level: float, tol: float,
                        sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
        """:meth:`search` as the numpy code's sequence of kernel calls (for the tests)."""
        return _search_and_evaluate(cls, f, g, level, tol, sweeps)

    @staticmethod
    def lp(fv: FloatArray, gv: FloatArray, level: float) -> _LPPair | None:
        value, i, j, theta = solver_kernels.simplex_lp(fv, gv, level)
        return None if i < 0 else _LPPair(float(value), int(i), int(j), float(theta))

    @staticmethod
    def segment(f: FloatArray, g: FloatArray, start: FloatArray, end: FloatArray) -> tuple[FloatArray, FloatArray]:
        return solver_kernels.segment_values(f.ravel(), g.ravel(), np.ascontiguousarray(start),
                                             np.ascontiguousarray(end), SEGMENT_GRID)

    @staticmethod
    def one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> FloatArray:
        gammas, found = solver_kernels.one_step_mixes(f.ravel(), g.ravel(), f.shape[0], f.ndim, level)
        return gammas[found]

    @staticmethod
    def evaluate(f: FloatArray, g: FloatArray, gammas: FloatArray) -> tuple[FloatArray, FloatArray]:
        return solver_kernels.multilinear_many(f.ravel(), g.ravel(), np.ascontiguousarray(gammas))

    @staticmethod
    def gradients(f: FloatArray, g: FloatArray, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
        return solver_kernels.gradients(f.ravel(), g.ravel(), np.ascontiguousarray(gamma))

    @staticmethod
    def kkt(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float) -> bool:
        return bool(solver_kernels.is_kkt_point(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level,
                                                KKT_TOL))

    @staticmethod
    def ascent(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, sweeps: int) -> FloatArray:
        return solver_kernels.coordinate_ascent(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, sweeps)

    @staticmethod
    def exchange(f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float,
                 steps: int) -> FloatArray:
        return solver_kernels.pair_exchange(f.ravel(), g.ravel(), np.ascontiguousarray(gamma), level, tol, steps)


def _ops(options: SolverOptions) -> type[_NumpyOps]:
    return _CompiledOps if use_compiled(options.backend) else _NumpyOps


#: The rules (1 - s) start + s end tried on the segment towards the LP optimum's marginals.
SEGMENT_GRID = np.linspace(0.0, 1.0, 65)[1:]


def _best_candidate(ops: type[_NumpyOps], f: FloatArray, g: FloatArray, best: FloatArray,
                    end: FloatArray | None, level: float, tol: float) -> tuple[FloatArray, float]:
    """The best feasible of: the best pure sequence ``best``, the one-step mixes, and the rules
    (1 - s) best + s end for s in SEGMENT_GRID. Along the segment value and safety are
    polynomials of degree N in s, so the segment is scored from their coefficients; the rule
    picked there is evaluated again directly and kept only if that evaluation is feasible too."""
    direct = np.concatenate([best[None], ops.one_step_mixes(f, g, level)])
    values, safety = ops.evaluate(f, g, direct)
    if end is None:
        seg_values, seg_safety = np.zeros(0), np.zeros(0)
    else:
        seg_values, seg_safety = ops.segment(f, g, best, end)
    scores = np.where(np.concatenate([safety, seg_safety]) >= level - tol,
                      np.concatenate([values, seg_values]), -np.inf)
    pick = int(np.argmax(scores))
    if pick >= len(direct):
        s = SEGMENT_GRID[pick - len(direct)]
        gamma = (1.0 - s) * best + s * end
        value, safety_at = (float(x[0]) for x in ops.evaluate(f, g, gamma[None]))
        if safety_at >= level - tol:
            return gamma, value
        pick = int(np.argmax(scores[:len(direct)]))
    return direct[pick], float(values[pick])


def segment_polynomials(f: FloatArray, g: FloatArray, start: FloatArray,
                        end: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Coefficients c_0..c_N of value and safety along gamma(s) = start + s (end - start):
    the multilinear forms contracted step by step with the rows start_tau + s d_tau."""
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


#: Slack of the KKT test (on the multiplier interval and on first-order gains), both backends.
KKT_TOL = 1e-9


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


def _one_step_mixes(f: FloatArray, g: FloatArray, level: float) -> list[FloatArray]:
    """For each step tau, the best rule that mixes gamma_tau only, the other steps pure.

    With the other steps fixed to a pure sequence, value and safety are linear in gamma_tau:
    each such slice is an LP on the simplex, solved exactly (a vertex or a two-point mix).
    """
    n, a = f.ndim, f.shape[0]
    rows = a ** (n - 1)
    order = _slices_by_step(a, n)
    value, weights = _rowwise_simplex_lp(f.ravel()[order], g.ravel()[order], level)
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


@lru_cache(maxsize=64)
def _slices_by_step(a: int, n: int) -> np.ndarray:
    """Flat indices into an (a,)*n table, shape (n a^(n-1), a): for each step tau, the rows
    are the pure choices of the other steps and the columns the actions at step tau."""
    flat = np.arange(a**n).reshape((a,) * n)
    return np.concatenate([np.moveaxis(flat, tau, -1).reshape(-1, a) for tau in range(n)])


def _small_simplex_lp(a: list[float], b: list[float], level: float) -> tuple[float, FloatArray]:
    """:func:`best_on_simplex` for a handful of actions, in plain Python (no array overhead):
    (value, weights); value -inf when no point is feasible."""
    n = len(a)
    best, bi, bj, theta = solver_kernels.interpreted(solver_kernels.small_simplex_lp)(a, b, level)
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
    (:func:`chmpc.prediction.predict` with ``backend``).

    Returned for comparison; bounds are not computed (None).
    """
    n, a = models.spec.horizon, models.graph.n_actions[0]
    level = 1.0 - models.spec.epsilon

    @lru_cache(maxsize=4 * (n * a + 1))
    def pred_at(key: bytes) -> Prediction:
        z = np.frombuffer(key, dtype=np.float64)
        return predict(models, state, belief, _project(z.reshape(n, a)), t, levels, backend)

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
    out = predict(models, state, belief, gamma, t, levels, backend)
    return Decision(gamma=gamma, value=out.value, safety=out.safety, upper_bound=None, lower_bound=None,
                    feasible=out.safety >= level - SolverOptions().feasibility_tol)
