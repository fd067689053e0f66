"""The loops of the DM_3 solver, compiled by numba when it is installed (``pip install 'chmpc[fast]'``):
the work of :mod:`chmpc.engine.solver.numba_backend`.

The solver's work on the tables F and G of the pure sequences is many small steps (LPs on a
simplex, multilinear forms and their gradients at a few dozen rules, a KKT test), each a handful
of numpy calls on arrays of |U^1|^N numbers, where the calls' own overhead dominates. Each kernel
here computes what the step of the same name in :mod:`chmpc.engine.solver.numpy_backend` computes,
with the same tie-breaking (first index wins) and the thresholds of
:mod:`chmpc.engine.solver.thresholds`; the tests hold the two to each other on random tables.
They can differ in the last bits of sums taken in another order. The numpy backend runs two of
these loops itself, interpreted (:func:`block_lp` and :func:`pair_exchange`).

Tables are passed flat (C order of shape (a,)*n: the first step is the most significant digit).
"""

from __future__ import annotations

import numpy as np

from chmpc.engine.backend import jit
from chmpc.engine.solver.thresholds import (
    ASCENT_GAIN,
    BOUND_RTOL,
    CHECKED_SQUARES,
    SLOPE_TOL,
    SUPPORT_TOL,
    TWO_BLOCK_GAIN,
)

#: |denominator| at most this: the pair step's line or quadratic is degenerate there.
TINY_DENOMINATOR = 1e-300


@jit
def _pareto_order(idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The indices in ``idx`` (ascending) not dominated in (a, b), in the order a desc, b desc,
    index asc (the Pareto-maximal points of :func:`chmpc.engine.solver.lp.best_on_simplex`)."""
    order = idx[np.argsort(-a[idx], kind="mergesort")]  # stable: ties in a keep index order
    start = 0
    while start < len(order):  # within a run of equal a: b desc, then index asc (insertion sort)
        end = start + 1
        while end < len(order) and a[order[end]] == a[order[start]]:
            end += 1
        for p in range(start + 1, end):
            q = p
            while q > start and (b[order[q]] > b[order[q - 1]]
                                 or (b[order[q]] == b[order[q - 1]] and order[q] < order[q - 1])):
                order[q], order[q - 1] = order[q - 1], order[q]
                q -= 1
        start = end
    out = np.empty(len(order), dtype=np.int64)
    m, best_b = 0, -np.inf
    for i in order:
        if b[i] > best_b:
            out[m] = i
            m += 1
            best_b = b[i]
    return out[:m]


@jit
def _select(mask: np.ndarray) -> np.ndarray:
    """np.flatnonzero(mask)."""
    out = np.empty(mask.sum(), dtype=np.int64)
    m = 0
    for i in range(len(mask)):
        if mask[i]:
            out[m] = i
            m += 1
    return out


@jit
def lp_on_simplex(a: np.ndarray, b: np.ndarray, level: float) -> tuple[float, int, int, float]:
    """argmax_p a.p s.t. b.p >= level on the simplex (:func:`chmpc.engine.solver.lp.best_on_simplex`):
    (value, i, j, theta) with p = theta e_i + (1 - theta) e_j; i = -1 when nothing is feasible."""
    n = len(a)
    i0 = -1
    for i in range(n):
        if b[i] >= level and (i0 < 0 or a[i] > a[i0]):
            i0 = i
    if i0 < 0:
        return -np.inf, -1, -1, 1.0
    ok = b >= level
    better = _select(~ok & (a > a[i0]))
    if len(better) == 0:
        return a[i0], i0, i0, 1.0
    right, left = _pareto_order(_select(ok), a, b), _pareto_order(better, a, b)
    best_v, best_r, best_l, best_t = -np.inf, -1, -1, 1.0
    for r in right:
        for c in left:
            theta = (level - b[c]) / (b[r] - b[c])
            v = theta * a[r] + (1.0 - theta) * a[c]
            if v > best_v:
                best_v, best_r, best_l, best_t = v, r, c, theta
    if best_v <= a[i0]:
        return a[i0], i0, i0, 1.0
    return best_v, best_r, best_l, best_t


@jit
def _row_lp(a: np.ndarray, b: np.ndarray, level: float) -> tuple[float, int, int, float]:
    """One row of :func:`rowwise_lp`: (value, i, j, theta), i = -1 if no point is feasible; the
    pure optimum unless a mix of a feasible i and an infeasible j (the first best pair) is
    strictly better."""
    n = len(a)
    pure_v, pure_i = -np.inf, 0
    for i in range(n):
        v = a[i] if b[i] >= level else -np.inf
        if v > pure_v:
            pure_v, pure_i = v, i
    mix_v, mix_i, mix_j, mix_t = -np.inf, 0, 0, 1.0
    for i in range(n):
        if b[i] < level:
            continue
        for j in range(n):
            if b[j] >= level:
                continue
            theta = (level - b[j]) / (b[i] - b[j])
            v = theta * a[i] + (1.0 - theta) * a[j]
            if v > mix_v:
                mix_v, mix_i, mix_j, mix_t = v, i, j, theta
    if mix_v > pure_v:
        return mix_v, mix_i, mix_j, mix_t
    if pure_v == -np.inf:
        return -np.inf, -1, -1, 1.0
    return pure_v, pure_i, pure_i, 1.0


@jit
def rowwise_lp(a: np.ndarray, b: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """The LP on the simplex of every row of (R, A) arrays: (values (R,), weights (R, A)); value
    -inf and weights 0 where a row has no feasible point."""
    rows, n = a.shape
    values, weights = np.empty(rows), np.zeros((rows, n))
    for r in range(rows):
        v, i, j, t = _row_lp(a[r], b[r], level)
        values[r] = v
        if i >= 0:
            weights[r, i] += t
            weights[r, j] += 1.0 - t
    return values, weights


@jit
def one_step_mixes(fv: np.ndarray, gv: np.ndarray, a: int, n: int,
                   level: float) -> tuple[np.ndarray, np.ndarray]:
    """(gammas (n, n, a), found (n,)): for each step tau the best rule mixing gamma_tau only, the
    other steps pure (each row an LP of :func:`rowwise_lp`); found[tau] False when no row has a
    feasible point."""
    gammas = np.zeros((n, n, a))
    found = np.zeros(n, dtype=np.bool_)
    rows = a ** (n - 1)
    ra, rb = np.empty(a), np.empty(a)
    for tau in range(n):
        stride = a ** (n - 1 - tau)
        best_v, best_row, best_i, best_j, best_t = -np.inf, -1, 0, 0, 1.0
        for r in range(rows):  # r enumerates the other steps' actions in C order
            hi, lo = r // stride, r % stride
            base = hi * stride * a + lo
            for u in range(a):
                ra[u] = fv[base + u * stride]
                rb[u] = gv[base + u * stride]
            v, i, j, t = _row_lp(ra, rb, level)
            if i >= 0 and v > best_v:
                best_v, best_row, best_i, best_j, best_t = v, r, i, j, t
        if best_row < 0:
            continue
        found[tau] = True
        rest = best_row
        for step in range(n - 1, -1, -1):
            if step == tau:
                continue
            gammas[tau, step, rest % a] = 1.0
            rest //= a
        gammas[tau, tau, best_i] += best_t
        gammas[tau, tau, best_j] += 1.0 - best_t
    return gammas, found


@jit
def evaluate_many(fv: np.ndarray, gv: np.ndarray, gammas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """value and safety (:func:`chmpc.engine.solver.multilinear.multilinear`) at each rule of ``gammas`` (K, n, a),
    each table contracted with gamma_{n-1}, then gamma_{n-2}, ... (the last step is the fastest
    index)."""
    k_count, n, a = gammas.shape
    vals, safs = np.zeros(k_count), np.zeros(k_count)
    buf_f, buf_g = np.empty(len(fv) // a), np.empty(len(fv) // a)
    for k in range(k_count):
        src_f, src_g, length = fv, gv, len(fv)
        for step in range(n - 1, -1, -1):
            length //= a
            for r in range(length):
                acc_f, acc_g = 0.0, 0.0
                for u in range(a):
                    w = gammas[k, step, u]
                    acc_f += src_f[r * a + u] * w
                    acc_g += src_g[r * a + u] * w
                buf_f[r], buf_g[r] = acc_f, acc_g
            src_f, src_g = buf_f, buf_g
        vals[k], safs[k] = buf_f[0], buf_g[0]
    return vals, safs


@jit
def _values_at(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray) -> tuple[float, float]:
    """value and safety at one rule (:func:`evaluate_many` of one)."""
    n, a = gamma.shape
    vals, safs = evaluate_many(fv, gv, gamma.reshape(1, n, a))
    return vals[0], safs[0]


@jit
def gradients(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d/d gamma[tau, u] of value and safety (:func:`chmpc.engine.solver.multilinear.multilinear_grad`), each (n, a)."""
    n, a = gamma.shape
    grad_f, grad_g = np.zeros((n, a)), np.zeros((n, a))
    digits = np.zeros(n, dtype=np.int64)
    prefix, suffix = np.ones(n + 1), np.ones(n + 1)
    for s in range(len(fv)):
        if s > 0:
            step = n - 1
            digits[step] += 1
            while digits[step] == a:
                digits[step] = 0
                step -= 1
                digits[step] += 1
        for step in range(n):
            prefix[step + 1] = prefix[step] * gamma[step, digits[step]]
        for step in range(n - 1, -1, -1):
            suffix[step] = suffix[step + 1] * gamma[step, digits[step]]
        for tau in range(n):
            w = prefix[tau] * suffix[tau + 1]
            if w != 0.0:
                grad_f[tau, digits[tau]] += fv[s] * w
                grad_g[tau, digits[tau]] += gv[s] * w
    return grad_f, grad_g


@jit
def is_kkt_point(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, level: float, tol: float) -> bool:
    """First-order optimality of ``gamma`` (:func:`chmpc.engine.solver.numpy_backend.is_kkt_point`)."""
    n, a = gamma.shape
    _, safety = _values_at(fv, gv, gamma)
    lo, hi = 0.0, (np.inf if safety <= level + tol else 0.0)
    grad_f, grad_g = gradients(fv, gv, gamma)
    for tau in range(n):
        for u in range(a):
            if not gamma[tau, u] > SUPPORT_TOL:
                continue
            for v in range(a):  # need grad_f[v] - grad_f[u] <= mu (grad_g[u] - grad_g[v])
                da = grad_f[tau, v] - grad_f[tau, u]
                db = grad_g[tau, u] - grad_g[tau, v]
                if db > SLOPE_TOL:
                    lo = max(lo, da / db)
                elif db < -SLOPE_TOL:
                    hi = min(hi, da / db)
                elif da > tol:
                    return False
    return lo <= hi + tol


@jit
def coordinate_ascent(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, level: float,
                      sweeps: int) -> np.ndarray:
    """Exact block-coordinate ascent from a feasible gamma (:func:`chmpc.engine.solver.numpy_backend.coordinate_ascent`)."""
    n, a = gamma.shape
    gamma = gamma.copy()
    current, _ = _values_at(fv, gv, gamma)
    for _ in range(sweeps):
        before = current
        for tau in range(n):
            grad_f, grad_g = gradients(fv, gv, gamma)  # row tau: the LP in gamma_tau
            v, i, j, t = block_lp(grad_f[tau], grad_g[tau], level)
            here = 0.0
            for u in range(a):
                here += grad_f[tau, u] * gamma[tau, u]
            if v > here + ASCENT_GAIN:
                gamma[tau, :] = 0.0
                gamma[tau, i] += t
                gamma[tau, j] += 1.0 - t
        current, _ = _values_at(fv, gv, gamma)
        if current <= before + ASCENT_GAIN:
            break
    return gamma


@jit
def block_lp(a: np.ndarray, b: np.ndarray, level: float) -> tuple[float, int, int, float]:
    """argmax_p a.p s.t. b.p >= level on the simplex for a handful of actions (one block of the
    coordinate ascent): (value, i, j, theta), p = theta e_i + (1 - theta) e_j; value -inf (i = -1)
    if infeasible."""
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
    return best, bi, bj, theta


@jit
def _most_violating_pair(grad_f: np.ndarray, grad_g: np.ndarray, gamma: np.ndarray, slack: bool,
                         tol: float) -> tuple[int, int, int, int, int, int]:
    """The moves (mass shifted u -> v inside a block tau) that break the KKT conditions of
    :func:`is_kkt_point` most, or tau1 = -1 at a KKT point.

    With rate = value gained per unit of safety lost (moves that lose safety) and cost = value
    given up per unit of safety bought (moves that gain safety), KKT holds when
    max(0, max rate) <= min cost (and min cost >= 0 when the constraint is slack). Returned:
    one move that gains both value and safety (cost < 0), or the best-rate move alone where
    the constraint is slack or the move costs no safety to first order, or the best-rate move
    with the cheapest safety-buying move (tau2 = -1 when only one move is taken).
    """
    n, a = gamma.shape
    best1, t1, u1, v1 = -np.inf, -1, -1, -1
    best2, t2, u2, v2 = np.inf, -1, -1, -1
    for tau in range(n):
        for u in range(a):
            if not gamma[tau, u] > SUPPORT_TOL:
                continue
            for v in range(a):
                if v == u:
                    continue
                da = grad_f[tau, v] - grad_f[tau, u]
                db = grad_g[tau, u] - grad_g[tau, v]  # safety lost by the move
                if db < -SLOPE_TOL:
                    if da / db < best2:
                        best2, t2, u2, v2 = da / db, tau, u, v
                    continue
                rate = da / db if db > SLOPE_TOL else (np.inf if da > tol else -np.inf)
                if rate > best1:
                    best1, t1, u1, v1 = rate, tau, u, v
    if best2 < -tol:
        return t2, u2, v2, -1, -1, -1
    if best1 == np.inf:  # value at no first-order cost in safety: worth taking, slack or not
        return t1, u1, v1, -1, -1, -1
    if slack:
        return (t1, u1, v1, -1, -1, -1) if best1 > tol else (-1, -1, -1, -1, -1, -1)
    if max(best1, 0.0) > best2 + tol:
        return t1, u1, v1, t2, u2, v2
    return -1, -1, -1, -1, -1, -1


@jit
def pair_exchange(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, level: float, tol: float,
                  max_iter: int) -> np.ndarray:
    """A local search to a KKT point of max value s.t. safety >= level from a feasible gamma.

    Each step takes the pair of moves that violates the KKT conditions most (as SMO does):
    mass t1 shifted u1 -> v1 in block tau1 (gaining value, maybe losing safety) and t2 shifted
    u2 -> v2 in another block tau2 (buying safety back more cheaply); with the other blocks
    fixed, value and safety are bilinear in (t1, t2), and the step solves that two-variable
    problem exactly. Stops at a KKT point, or when a step gains nothing.
    """
    n, a = gamma.shape
    gamma = gamma.copy()
    value, safety = _values_at(fv, gv, gamma)
    for _ in range(max_iter):
        grad_f, grad_g = gradients(fv, gv, gamma)
        t1, u1, v1, t2, u2, v2 = _most_violating_pair(grad_f, grad_g, gamma, safety > level + tol, tol)
        if t1 < 0 or t2 == t1:
            break  # KKT, or a violation inside one block (the block LPs settle those)
        d1, d2 = np.zeros((n, a)), np.zeros((n, a))
        d1[t1, u1], d1[t1, v1] = -1.0, 1.0
        cap1, cap2 = gamma[t1, u1], 0.0
        if t2 >= 0:
            d2[t2, u2], d2[t2, v2] = -1.0, 1.0
            cap2 = gamma[t2, u2]
        trial = _best_pair_step(fv, gv, gamma, d1, d2, cap1, cap2, level, tol)
        new_value, new_safety = _values_at(fv, gv, trial)
        if not (new_value > value and new_safety >= level - tol):
            break
        gamma, value, safety = trial, new_value, new_safety
    return gamma


@jit
def _best_pair_step(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, d1: np.ndarray,
                    d2: np.ndarray, cap1: float, cap2: float, level: float, tol: float) -> np.ndarray:
    """The best gamma + t1 d1 + t2 d2 over the box [0, cap1] x [0, cap2] with safety >= level
    (the moves in different blocks, so value and safety are bilinear in (t1, t2)): among the
    box's corners, the points of its edges where safety = level, and the stationary points of
    the value along the curve safety = level."""
    f00, g00 = _values_at(fv, gv, gamma)
    f10, g10 = _values_at(fv, gv, gamma + cap1 * d1)
    f01, g01 = _values_at(fv, gv, gamma + cap2 * d2)
    f11, g11 = _values_at(fv, gv, gamma + cap1 * d1 + cap2 * d2)
    # in (s1, s2) = (t1 / cap1, t2 / cap2) on the unit square: q = q00 + q1 s1 + q2 s2 + q12 s1 s2
    f1, f2, f12 = f10 - f00, f01 - f00, f11 - f10 - f01 + f00
    g1, g2, g12 = g10 - g00, g01 - g00, g11 - g10 - g01 + g00
    if cap2 == 0.0:
        f2 = f12 = g2 = g12 = 0.0
    cands = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
    k = level - g00
    for s1 in (0.0, 1.0):  # edges: safety = level along s2
        den = g2 + g12 * s1
        if abs(den) > TINY_DENOMINATOR:
            cands.append((s1, (k - g1 * s1) / den))
    for s2 in (0.0, 1.0):  # and along s1
        den = g1 + g12 * s2
        if abs(den) > TINY_DENOMINATOR:
            cands.append(((k - g2 * s2) / den, s2))
    # on the curve s2 = (k - g1 s1) / D, D = g2 + g12 s1, the value is f00 + f1 s1 + N / D with
    # N = (f2 + f12 s1)(k - g1 s1) = n0 + n1 s1 + n2 s1^2; it is stationary where
    # f1 D^2 + N' D - N g12 = qa s1^2 + qb s1 + qc = 0
    n0, n1, n2 = f2 * k, f12 * k - f2 * g1, -f12 * g1
    qa = f1 * g12 * g12 + n2 * g12
    qb = 2.0 * g2 * (f1 * g12 + n2)
    qc = f1 * g2 * g2 + n1 * g2 - n0 * g12
    roots = []
    if abs(qa) > TINY_DENOMINATOR:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            r = np.sqrt(disc)
            roots.append((-qb - r) / (2.0 * qa))
            roots.append((-qb + r) / (2.0 * qa))
    elif abs(qb) > TINY_DENOMINATOR:
        roots.append(-qc / qb)
    for s1 in roots:
        den = g2 + g12 * s1
        if abs(den) > TINY_DENOMINATOR:
            cands.append((s1, (k - g1 * s1) / den))
    best = gamma.copy()
    best_f = f00
    n = gamma.shape[0]
    for c in cands:
        s1, s2 = c
        if not (0.0 <= s1 <= 1.0 and 0.0 <= s2 <= 1.0):
            continue
        trial = np.maximum(gamma + (s1 * cap1) * d1 + (s2 * cap2) * d2, 0.0)
        for tau in range(n):
            trial[tau, :] /= trial[tau, :].sum()
        ft, gt = _values_at(fv, gv, trial)
        if gt >= level - tol and ft > best_f:
            best, best_f = trial, ft
    return best


@jit
def _segment_polynomial(tv: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Coefficients c_0..c_N of the form of one flat table along start + s (end - start)
    (as :func:`chmpc.engine.solver.numpy_backend.segment_values` computes them)."""
    n, a = start.shape
    p = np.zeros((len(tv), n + 1))
    p[:, 0] = tv
    new = np.empty(n + 1)
    length = len(tv)
    for step in range(n - 1, -1, -1):
        length //= a
        deg = n - 1 - step  # of the entries before this contraction
        for r in range(length):
            new[: deg + 2] = 0.0
            for u in range(a):
                lo, d = start[step, u], end[step, u] - start[step, u]
                row = r * a + u
                for k in range(deg + 1):
                    new[k] += p[row, k] * lo
                    new[k + 1] += p[row, k] * d
            p[r, : deg + 2] = new[: deg + 2]  # row r < r a + u: read before it is written
    return p[0].copy()


@jit
def _polyval(coef: np.ndarray, s: np.ndarray) -> np.ndarray:
    out = np.empty(len(s))
    for i in range(len(s)):
        v = coef[-1]
        for k in range(len(coef) - 2, -1, -1):
            v = v * s[i] + coef[k]
        out[i] = v
    return out


@jit
def segment_values(fv: np.ndarray, gv: np.ndarray, start: np.ndarray, end: np.ndarray,
                   grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value and safety at (1 - s) start + s end for s in ``grid``, from their polynomials in s."""
    return (_polyval(_segment_polynomial(fv, start, end), grid),
            _polyval(_segment_polynomial(gv, start, end), grid))


@jit
def _pure(s: int, a: int, n: int) -> np.ndarray:
    """The pure rule of flat sequence index ``s`` (C order: the first step most significant)."""
    gamma = np.zeros((n, a))
    for tau in range(n - 1, -1, -1):
        gamma[tau, s % a] = 1.0
        s //= a
    return gamma


@jit
def _lp_rules(i: int, j: int, theta: float, a: int, n: int) -> tuple[np.ndarray, bool, np.ndarray]:
    """For the LP optimum theta e_i + (1 - theta) e_j: (the product rule, whether it is one:
    the two sequences differ in one step and 0 < theta < 1; the per-step marginals)."""
    product = _pure(i, a, n)
    marginals = np.zeros((n, a))
    differ, where = 0, -1
    si, sj = i, j
    for tau in range(n - 1, -1, -1):
        u, v = si % a, sj % a
        si //= a
        sj //= a
        marginals[tau, u] += theta
        marginals[tau, v] += 1.0 - theta
        if u != v:
            differ += 1
            where = tau
    exact = i != j and 0.0 < theta < 1.0 and differ == 1
    if exact:
        product[where, i // a ** (n - 1 - where) % a] = theta
        product[where, j // a ** (n - 1 - where) % a] = 1.0 - theta
    return product, exact, marginals


@jit
def search(fv: np.ndarray, gv: np.ndarray, a: int, n: int, level: float, tol: float, sweeps: int,
           kkt_tol: float, grid: np.ndarray) -> tuple[np.ndarray, float, float, float, float, bool]:
    """DM_3 on the tables up to the SLSQP polish, in one call (the steps of
    :func:`chmpc.engine.solver.search.search_by_steps`): (gamma, value, safety, upper bound, lower bound,
    unsettled), unsettled when gamma is neither at the bound nor a KKT point (SLSQP may still
    improve it). ``level`` must be reached by some pure sequence (to ``tol``)."""
    best, value, safety, upper, lower, unsettled = _search_steps(fv, gv, a, n, level, tol, sweeps, kkt_tol, grid)
    best, unsettled, moved = escape_by_two_blocks(fv, gv, best, upper, unsettled, level, tol, sweeps, kkt_tol)
    if moved:
        value, safety = _values_at(fv, gv, best)
    return best, value, safety, upper, lower, unsettled


@jit
def _search_steps(fv: np.ndarray, gv: np.ndarray, a: int, n: int, level: float, tol: float, sweeps: int,
                  kkt_tol: float, grid: np.ndarray) -> tuple[np.ndarray, float, float, float, float, bool]:
    """:func:`search` before the escape by two blocks (:func:`chmpc.engine.solver.search.search_by_steps`
    before :func:`chmpc.engine.solver.two_block.escape_by_two_blocks`)."""
    first = -1
    for s in range(len(fv)):  # the best feasible pure sequence (ties: the first)
        if gv[s] >= level - tol and (first < 0 or fv[s] > fv[first]):
            first = s
    lower = fv[first]
    value_lp, i_lp, _, _ = lp_on_simplex(fv, gv, level - tol)
    upper = lower if i_lp < 0 else max(value_lp, lower)
    best = _pure(first, a, n)
    if not upper > lower:
        return best, fv[first], gv[first], upper, lower, False
    goal = upper - BOUND_RTOL * (1.0 + abs(upper))
    _, i, j, theta = lp_on_simplex(fv, gv, level)  # candidates aim at the constraint itself
    end = np.zeros((0, 0))
    if i >= 0:
        product, exact, end = _lp_rules(i, j, theta, a, n)
        if exact:
            value, safety = _values_at(fv, gv, product)
            if safety >= level - tol:
                return product, value, safety, upper, lower, False
    best, best_value = _best_candidate(fv, gv, best, end, i >= 0, a, n, level, tol, grid)
    for step in range(2):  # coordinate ascent, then pair exchange
        if best_value >= goal or is_kkt_point(fv, gv, best, level, kkt_tol):
            value, safety = _values_at(fv, gv, best)
            return best, value, safety, upper, lower, False
        if step == 0:
            cand = coordinate_ascent(fv, gv, best, level, sweeps)
        else:
            cand = pair_exchange(fv, gv, best, level, tol, sweeps)
        cand_value, cand_safety = _values_at(fv, gv, cand)
        if cand_safety >= level - tol and cand_value > best_value:
            best, best_value = cand, cand_value
    unsettled = not (best_value >= goal or is_kkt_point(fv, gv, best, level, kkt_tol))
    value, safety = _values_at(fv, gv, best)
    return best, value, safety, upper, lower, unsettled


@jit
def _best_candidate(fv: np.ndarray, gv: np.ndarray, best: np.ndarray, end: np.ndarray, has_end: bool,
                    a: int, n: int, level: float, tol: float, grid: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`chmpc.engine.solver.search.best_candidate`: the best feasible of the best pure sequence, the
    one-step mixes and the rules on the segment towards ``end``."""
    mixes, found = one_step_mixes(fv, gv, a, n, level)
    direct = np.empty((1 + found.sum(), n, a))
    direct[0] = best
    k = 1
    for tau in range(n):
        if found[tau]:
            direct[k] = mixes[tau]
            k += 1
    values, safety = evaluate_many(fv, gv, direct)
    pick, pick_value = -1, -np.inf
    for c in range(len(direct)):
        if safety[c] >= level - tol and (pick < 0 or values[c] > pick_value):
            pick, pick_value = c, values[c]
    if has_end:
        seg_values, seg_safety = segment_values(fv, gv, best, end, grid)
        seg = -1
        for c in range(len(grid)):
            if seg_safety[c] >= level - tol and seg_values[c] > pick_value:
                seg, pick_value = c, seg_values[c]
        if seg >= 0:
            gamma = (1.0 - grid[seg]) * best + grid[seg] * end
            value, safety_at = _values_at(fv, gv, gamma)
            if safety_at >= level - tol:
                return gamma, value
    return direct[pick].copy(), values[pick]


# -- the two-block step (chmpc.engine.solver.two_block) --------------------------------------
@jit
def best_on_square(vc: np.ndarray, sc: np.ndarray, level: float, slack: float) -> tuple[float, float, float]:
    """max V s.t. S >= level - slack over [0, 1]^2 for bilinear V, S with corners vc[i, j] = V(i, j)
    (sc likewise): (value, p, q), value -inf if no candidate is feasible. One square of
    :func:`chmpc.engine.solver.two_block.best_on_squares`: the same ten candidates in the same
    order and arithmetic (a zero denominator skips the candidate that numpy rejects as inf/nan)."""
    v00, v1, v2, v12 = vc[0, 0], vc[1, 0] - vc[0, 0], vc[0, 1] - vc[0, 0], vc[1, 1] - vc[1, 0] - vc[0, 1] + vc[0, 0]
    s00, s1, s2, s12 = sc[0, 0], sc[1, 0] - sc[0, 0], sc[0, 1] - sc[0, 0], sc[1, 1] - sc[1, 0] - sc[0, 1] + sc[0, 0]
    k, floor = level - s00, level - slack
    best_v, best_p, best_q = -np.inf, 0.0, 0.0
    for j in range(2):  # the corners (0, 0), (1, 0), (0, 1), (1, 1): exact, their own values
        for i in range(2):
            if sc[i, j] >= floor and vc[i, j] > best_v:
                best_v, best_p, best_q = vc[i, j], float(i), float(j)
    t, qa, qc, real = _curve_quadratic(v1, v2, v12, k, s1, s2, s12)
    for c in range(6):  # the crossings on p = 0, p = 1, q = 0, q = 1, then the stationary points
        if c == 0:
            ok, p, q = s2 != 0.0, 0.0, k / s2 if s2 != 0.0 else 0.0
        elif c == 1:
            ok, p, q = s2 + s12 != 0.0, 1.0, (k - s1) / (s2 + s12) if s2 + s12 != 0.0 else 0.0
        elif c == 2:
            ok, p, q = s1 != 0.0, k / s1 if s1 != 0.0 else 0.0, 0.0
        elif c == 3:
            ok, p, q = s1 + s12 != 0.0, (k - s2) / (s1 + s12) if s1 + s12 != 0.0 else 0.0, 1.0
        else:  # the roots t / qa and qc / t, mapped to the curve q(p) = (k - s1 p) / (s2 + s12 p)
            num, den = (t, qa) if c == 4 else (qc, t)
            ok, p = real and den != 0.0, num / den if real and den != 0.0 else 0.0
            ok = ok and s2 + s12 * p != 0.0
            q = (k - s1 * p) / (s2 + s12 * p) if ok else 0.0
        if not (ok and 0.0 <= p <= 1.0 and 0.0 <= q <= 1.0):
            continue
        v = v00 + v1 * p + v2 * q + v12 * p * q
        s = s00 + s1 * p + s2 * q + s12 * p * q
        if s >= floor and v > best_v:
            best_v, best_p, best_q = v, p, q
    return best_v, best_p, best_q


@jit
def _curve_quadratic(v1: float, v2: float, v12: float, k: float, s1: float, s2: float,
                     s12: float) -> tuple[float, float, float, bool]:
    """(t, qa, qc, real) of the quadratic qa p^2 + qb p + qc whose roots t / qa and qc / t are the
    stationary points of V on the curve S = level (:mod:`chmpc.engine.solver.two_block`);
    real: its discriminant is >= 0."""
    n0, n1, n2 = v2 * k, v12 * k - v2 * s1, -v12 * s1
    qa = v1 * s12 * s12 + n2 * s12
    qb = 2.0 * s2 * (v1 * s12 + n2)
    qc = v1 * s2 * s2 + n1 * s2 - n0 * s12
    disc = qb * qb - 4.0 * qa * qc
    if not disc >= 0.0:
        return 0.0, qa, qc, False
    return -0.5 * (qb + np.copysign(np.sqrt(disc), qb)), qa, qc, True


@jit
def _two_block_tables(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, tau1: int, tau2: int,
                      fm: np.ndarray, gm: np.ndarray, digits: np.ndarray) -> None:
    """fm, gm (a, a) := the flat tables contracted with every gamma but gamma_tau1 and gamma_tau2
    (``digits``: a buffer of n)."""
    n, a = gamma.shape
    fm[:, :] = 0.0
    gm[:, :] = 0.0
    digits[:] = 0
    for s in range(len(fv)):
        if s > 0:  # the next sequence in C order
            step = n - 1
            digits[step] += 1
            while digits[step] == a:
                digits[step] = 0
                step -= 1
                digits[step] += 1
        w = 1.0
        for step in range(n):
            if step != tau1 and step != tau2:
                w *= gamma[step, digits[step]]
        if w != 0.0:
            fm[digits[tau1], digits[tau2]] += fv[s] * w
            gm[digits[tau1], digits[tau2]] += gv[s] * w


@jit
def _pair_ends(row: np.ndarray, first: np.ndarray, second: np.ndarray, ends: np.ndarray) -> None:
    """ends (P, 2, a) := ``row`` with the mass of each action pair (first, second) all on first
    (end 0) or all on second (end 1)."""
    for x in range(len(first)):
        mass = row[first[x]] + row[second[x]]
        for end in range(2):
            ends[x, end] = row
            ends[x, end, first[x]] = mass if end == 0 else 0.0
            ends[x, end, second[x]] = 0.0 if end == 0 else mass


@jit
def _ends_through(table: np.ndarray, ends: np.ndarray, out: np.ndarray) -> None:
    """out (P, 2, a) := table . ends[y, j] for every pair y and end j."""
    n_pairs, _, a = ends.shape
    for y in range(n_pairs):
        for j in range(2):
            for u in range(a):
                acc = 0.0
                for v in range(a):
                    acc += table[u, v] * ends[y, j, v]
                out[y, j, u] = acc


@jit
def _corners_into(out: np.ndarray, x_ends: np.ndarray, x: int, through: np.ndarray, y: int) -> None:
    """out[i, j] = x_ends[x, i] . through[y, j]: the form at the square's four corners."""
    for i in range(2):
        for j in range(2):
            acc = 0.0
            for u in range(x_ends.shape[2]):
                acc += x_ends[x, i, u] * through[y, j, u]
            out[i, j] = acc


@jit
def two_block_step(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, level: float,
                   tol: float) -> tuple[np.ndarray, bool]:
    """The exact two-block step from a feasible gamma (:func:`chmpc.engine.solver.numpy_backend.two_block_step`,
    the squares in the same order: pairs of blocks, then the action pairs a < b of tau1, then c < d of tau2):
    (the rule of the first of the best squares that is, evaluated directly, feasible and strictly
    better, True) or (a copy of gamma, False)."""
    n, a = gamma.shape
    n_pairs = a * (a - 1) // 2
    first, second = np.empty(n_pairs, dtype=np.int64), np.empty(n_pairs, dtype=np.int64)
    m = 0
    for u in range(a):
        for v in range(u + 1, a):
            first[m], second[m] = u, v
            m += 1
    count = n * (n - 1) // 2 * n_pairs * n_pairs
    values, ps, qs = np.full(count, -np.inf), np.zeros(count), np.zeros(count)
    taus = np.empty((count, 2), dtype=np.int64)
    vc, sc, fm, gm = np.empty((2, 2)), np.empty((2, 2)), np.empty((a, a)), np.empty((a, a))
    digits = np.empty(n, dtype=np.int64)
    x_ends, y_ends = np.empty((n_pairs, 2, a)), np.empty((n_pairs, 2, a))
    f_through, g_through = np.empty((n_pairs, 2, a)), np.empty((n_pairs, 2, a))
    value0, _ = _values_at(fv, gv, gamma)
    threshold = value0 + TWO_BLOCK_GAIN * (1.0 + abs(value0))
    slot = 0
    for tau1 in range(n):
        for tau2 in range(tau1 + 1, n):
            _two_block_tables(fv, gv, gamma, tau1, tau2, fm, gm, digits)
            _pair_ends(gamma[tau1], first, second, x_ends)
            _pair_ends(gamma[tau2], first, second, y_ends)
            _ends_through(fm, y_ends, f_through)
            _ends_through(gm, y_ends, g_through)
            for x in range(n_pairs):
                held_x = gamma[tau1, first[x]] + gamma[tau1, second[x]] > 0.0
                for y in range(n_pairs):
                    taus[slot, 0], taus[slot, 1] = tau1, tau2
                    if held_x and gamma[tau2, first[y]] + gamma[tau2, second[y]] > 0.0:
                        _corners_into(vc, x_ends, x, f_through, y)
                        # V is bilinear: its largest corner bounds the square, a square no better is skipped
                        if max(vc[0, 0], vc[1, 0], vc[0, 1], vc[1, 1]) > threshold:
                            _corners_into(sc, x_ends, x, g_through, y)
                            values[slot], ps[slot], qs[slot] = best_on_square(vc, sc, level, tol)
                    slot += 1
    for _ in range(min(CHECKED_SQUARES, count)):  # the best squares in turn (ties: the first)
        slot = int(np.argmax(values))
        if not values[slot] > threshold:
            break
        values[slot] = -np.inf
        rule = gamma.copy()
        x, y = slot // n_pairs % n_pairs, slot % n_pairs
        for tau, pair, t in ((taus[slot, 0], x, ps[slot]), (taus[slot, 1], y, qs[slot])):
            mass = gamma[tau, first[pair]] + gamma[tau, second[pair]]
            rule[tau, second[pair]] = mass * t
            rule[tau, first[pair]] = mass - mass * t
        v, s = _values_at(fv, gv, rule)
        if s >= level - tol and v > threshold:
            return rule, True
    return gamma.copy(), False


@jit
def escape_by_two_blocks(fv: np.ndarray, gv: np.ndarray, gamma: np.ndarray, upper: float, unsettled: bool,
                         level: float, tol: float, sweeps: int, kkt_tol: float) -> tuple[np.ndarray, bool, bool]:
    """:func:`chmpc.engine.solver.two_block.escape_by_two_blocks` on these kernels' steps, the same
    calls in the same order: (gamma, unsettled, moved); nothing runs when the result is certified."""
    value, _ = _values_at(fv, gv, gamma)
    goal = upper - BOUND_RTOL * (1.0 + abs(upper))
    at_level = lp_on_simplex(fv, gv, level)[0]
    if value >= goal or (at_level > -np.inf and value >= at_level - BOUND_RTOL * (1.0 + abs(at_level))):
        return gamma, unsettled, False
    moved = False
    for _ in range(sweeps):
        cand, improved = two_block_step(fv, gv, gamma, level, tol)
        if not improved:
            break
        gamma, moved = cand, True
        value, _ = _values_at(fv, gv, gamma)
        for step in range(2):  # coordinate ascent, then pair exchange
            if step == 0:
                cand = coordinate_ascent(fv, gv, gamma, level, sweeps)
            else:
                cand = pair_exchange(fv, gv, gamma, level, tol, sweeps)
            cand_value, cand_safety = _values_at(fv, gv, cand)
            if cand_safety >= level - tol and cand_value > value:
                gamma, value = cand, cand_value
        if value >= goal:
            break
    if not moved:
        return gamma, unsettled, False
    return gamma, not (value >= goal or is_kkt_point(fv, gv, gamma, level, kkt_tol)), True
