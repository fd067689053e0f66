"""The DM_3 solver's steps on the pure-sequence tables F (values) and G (safety).

- the bounds: the best feasible pure sequence (lower) and the LP over all distributions on
  sequences, solved in closed form (upper; an optimum mixes at most two sequences);
- the candidates: the LP optimum when it is a product rule, the rules that mix one step only
  (each an exact LP in that step) and the rules on the segment towards the LP optimum's
  marginals (scored from their value and safety polynomials);
- the local search: exact block-coordinate ascent (each block an LP with one constraint, in
  closed form), pair exchange (two blocks at a time, :func:`chmpc.engine.solver.compiled.pair_exchange`),
  the KKT test that stops it, and SLSQP on exact gradients for what is left.

Every step exists twice: in numpy (:class:`_NumpyOps`, the oracle) and as compiled loops
(:class:`_CompiledOps`, :mod:`chmpc.engine.solver.compiled`, the whole search in one call); the tests
hold the two to each other. :mod:`chmpc.engine.decision` puts them together.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize

from chmpc.engine.solver import compiled as solver_kernels
from chmpc.engine.backend import use_compiled
from chmpc.core.game import FloatArray
from chmpc.engine.solver.multilinear import multilinear, multilinear_batch, multilinear_grads, multilinear_partial, pure_gamma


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
    """The same steps by the compiled kernels of :mod:`chmpc.engine.solver.compiled`; the whole
    search in one call."""

    @classmethod
    def search(cls, f: FloatArray, g: FloatArray, level: float, tol: float,
               sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
        best, value, safety, upper, lower, unsettled = solver_kernels.search(
            f.ravel(), g.ravel(), f.shape[0], f.ndim, level, tol, sweeps, KKT_TOL, SEGMENT_GRID)
        return best, float(value), float(safety), float(upper), float(lower), bool(unsettled)

    #: :meth:`search` as the numpy code's sequence of calls, each a kernel (for the tests)
    search_by_steps = _NumpyOps.__dict__["search"]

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


def ops_for(backend: str) -> type[_NumpyOps]:
    """The solver's steps for ``backend`` ("auto", "numba" or "numpy")."""
    return _CompiledOps if use_compiled(backend) else _NumpyOps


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
