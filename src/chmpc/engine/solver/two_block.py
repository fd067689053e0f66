"""The exact two-block step of DM_3, and the escape from a KKT point that it drives.

**The square.** Take two blocks tau1 < tau2, two actions a < b of gamma_tau1 and c < d of
gamma_tau2, and hold every other weight of the rule fixed. With m1 = gamma_tau1(a) + gamma_tau1(b)
and m2 = gamma_tau2(c) + gamma_tau2(d), the rules

    gamma_tau1(a) = m1 (1 - p),  gamma_tau1(b) = m1 p,  gamma_tau2(c) = m2 (1 - q),  gamma_tau2(d) = m2 q

stay on the simplices for (p, q) in [0, 1]^2 and include the current rule. value and safety are
multilinear in the blocks, so on the square they are bilinear:

    V(p, q) = v00 + v1 p + v2 q + v12 p q,    S(p, q) = s00 + s1 p + s2 q + s12 p q,

with v1 = v10 - v00, v2 = v01 - v00, v12 = v11 - v10 - v01 + v00 from the four corners (likewise S).

**max V s.t. S >= level on the square, in closed form** (:func:`best_on_squares`):

- A maximum over the feasible set F = {S >= level} is also attained on F's boundary (through a
  point inside F, V is linear along p up to the boundary), made of pieces of the square's edges
  and of the curve S = level.
- On an edge V and S are linear in one variable (an LP on a segment): the maximum is at a corner
  or where S crosses the level. With k = level - s00 the crossings are q = k / s2 on p = 0,
  q = (k - s1) / (s2 + s12) on p = 1, p = k / s1 on q = 0 and p = (k - s2) / (s1 + s12) on q = 1.
  (An edge lying on the curve is all feasible, and its corners bound it.)
- Where D(p) = s2 + s12 p != 0 the curve is the graph q(p) = (k - s1 p) / D(p), and along it
  V = v00 + v1 p + N(p) / D(p) with N = (v2 + v12 p)(k - s1 p) = n0 + n1 p + n2 p^2
  (n0 = v2 k, n1 = v12 k - v2 s1, n2 = -v12 s1). V' = 0 where v1 D^2 + N' D - N s12 = 0, the
  quadratic

      qa p^2 + qb p + qc = 0,  qa = v1 s12^2 + n2 s12,  qb = 2 s2 (v1 s12 + n2),  qc = v1 s2^2 + n1 s2 - n0 s12,

  solved without cancellation (t = -(qb + sign(qb) sqrt(qb^2 - 4 qa qc)) / 2, roots t / qa and
  qc / t; with qa = 0 the second is the linear root -qc / qb). An arc of the graph inside the
  square ends on the square's edges: at a crossing, or on an edge lying on the curve.
- The curve leaves the graph only as a vertical line p = p* with D(p*) = 0 = k - s1 p* (then
  S - level = (p - p*)(s12 q + s1)), all of it at the level: V is linear along it, so its best
  points are its ends on q = 0 and q = 1, crossings (or on an edge lying on the curve).

So an optimum is among ten candidates: the 4 corners, the 4 crossings and the curve's 2
stationary points; the best one inside the square with S >= level - slack is the answer. The
compiled twin of this closed form is :func:`chmpc.engine.solver.kernels.best_on_square`.

**The step** (``two_block_step`` of either backend) solves the square problem for every
tau1 < tau2 and every a < b, c < d whose pairs hold mass (m1, m2 > 0): N(N-1)/2 C(|U^1|, 2)^2
closed forms (300 for N = 3, |U^1| = 5), less the squares whose best corner is no better than
the current value (V is bilinear, so its corners bound it). Of the best squares (at most
:data:`~chmpc.engine.solver.thresholds.CHECKED_SQUARES`, best first) it takes the first whose
rule, evaluated directly, is feasible (to the feasibility tolerance) and strictly better, by
more than :data:`~chmpc.engine.solver.thresholds.TWO_BLOCK_GAIN` (1 + |value|). A KKT point is
left where some square holds a better feasible point; for N = 2, |U^1| = 2 the square is the
whole problem, so its answer is the global optimum.

**The escape** (:func:`escape_by_two_blocks`) runs only when the search's result is not
certified optimal: the step, then coordinate ascent and pair exchange from its rule, again
while the step improves.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations
from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.solver.thresholds import BOUND_RTOL

if TYPE_CHECKING:  # the backends import this module
    from chmpc.engine.solver.backend import SolverBackend


def best_on_squares(vc: FloatArray, sc: FloatArray, level: float,
                    slack: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """max V s.t. S >= level - slack over [0, 1]^2 for bilinear V, S given by their corners
    ``vc[..., i, j]`` = V(i, j), ``sc`` likewise (the closed form of the module docstring):
    (value, p, q), each of shape vc.shape[:-2]; value -inf where no candidate is feasible.
    Ties: the first candidate in the order corners, crossings, stationary points."""
    shape = vc.shape[:-2]
    vc, sc = vc.reshape(-1, 4), sc.reshape(-1, 4)  # columns V(0, 0), V(0, 1), V(1, 0), V(1, 1)
    cv, cs = _coefficients(vc), _coefficients(sc)
    p, q = _candidates(cv, cs, level)
    with np.errstate(invalid="ignore"):
        value = cv[0] + cv[1] * p + cv[2] * q + cv[3] * p * q
        safety = cs[0] + cs[1] * p + cs[2] * q + cs[3] * p * q
    value[:, :4], safety[:, :4] = vc[:, [0, 2, 1, 3]], sc[:, [0, 2, 1, 3]]  # exact at the corners
    ok = (p >= 0.0) & (p <= 1.0) & (q >= 0.0) & (q <= 1.0) & (safety >= level - slack)
    score = np.where(ok, value, -np.inf)
    rows, pick = np.arange(len(score)), np.argmax(score, axis=1)
    return score[rows, pick].reshape(shape), p[rows, pick].reshape(shape), q[rows, pick].reshape(shape)


def _coefficients(corners: FloatArray) -> FloatArray:
    """(c00, c1, c2, c12) of c00 + c1 p + c2 q + c12 p q from the corner columns of ``corners``
    (M, 4) in the order (0, 0), (0, 1), (1, 0), (1, 1): shape (4, M, 1), broadcasting on candidates."""
    c00, c01, c10, c11 = corners.T
    return np.stack([c00, c10 - c00, c01 - c00, c11 - c10 - c01 + c00])[:, :, None]


def _candidates(cv: FloatArray, cs: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """The ten candidate points (p, q), each (M, 10): the corners (0, 0), (1, 0), (0, 1), (1, 1);
    the crossings on p = 0, p = 1, q = 0, q = 1; the curve's stationary points. Undefined ones
    (a zero denominator) come out inf or nan and are rejected by the range test."""
    _, v1, v2, v12 = cv
    s00, s1, s2, s12 = cs
    k = level - s00
    zero, one = np.zeros_like(k), np.ones_like(k)
    n0, n1, n2 = v2 * k, v12 * k - v2 * s1, -v12 * s1
    qa = v1 * s12 * s12 + n2 * s12
    qb = 2.0 * s2 * (v1 * s12 + n2)
    qc = v1 * s2 * s2 + n1 * s2 - n0 * s12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -0.5 * (qb + np.copysign(np.sqrt(qb * qb - 4.0 * qa * qc), qb))
        r1, r2 = t / qa, qc / t
        p = np.concatenate([zero, one, zero, one, zero, one, k / s1, (k - s2) / (s1 + s12), r1, r2], axis=1)
        q = np.concatenate([zero, zero, one, one, k / s2, (k - s1) / (s2 + s12), zero, one,
                            (k - s1 * r1) / (s2 + s12 * r1), (k - s1 * r2) / (s2 + s12 * r2)], axis=1)
    return p, q


@lru_cache(maxsize=16)
def action_pairs(a: int) -> np.ndarray:
    """The pairs a < b of U^1 in lexicographic order, shape (C(a, 2), 2)."""
    return np.array(list(combinations(range(a), 2)), dtype=np.int64).reshape(-1, 2)


@lru_cache(maxsize=16)
def block_pairs(n: int) -> tuple[tuple[int, int], ...]:
    """The pairs of blocks tau1 < tau2 in lexicographic order."""
    return tuple(combinations(range(n), 2))


def escape_by_two_blocks(backend: SolverBackend, f: FloatArray, g: FloatArray, gamma: FloatArray,
                         upper: float, unsettled: bool, level: float, tol: float,
                         sweeps: int) -> tuple[FloatArray, bool]:
    """From the search's result ``gamma`` (feasible, with ``upper`` its bound and ``unsettled``
    its flag): (gamma, unsettled) after at most ``sweeps`` rounds of the two-block step, each
    followed by coordinate ascent and pair exchange, while the step strictly improves.

    Nothing runs, and ``gamma`` itself is returned, when the result is certified optimal: its
    value reaches the bound, or the LP over distributions on sequences at ``level`` itself (then
    it is optimal at the level, and only the feasibility slack could still be traded)."""
    value = float(backend.evaluate_many(f, g, gamma[None])[0][0])
    goal = upper - BOUND_RTOL * (1.0 + abs(upper))
    at_level = backend.lp_on_simplex(f.ravel(), g.ravel(), level)[0]
    if value >= goal or (at_level > -np.inf and value >= at_level - BOUND_RTOL * (1.0 + abs(at_level))):
        return gamma, unsettled
    moved = False
    for _ in range(sweeps):
        cand, improved = backend.two_block_step(f, g, gamma, level, tol)
        if not improved:
            break
        gamma, moved = cand, True
        value = float(backend.evaluate_many(f, g, gamma[None])[0][0])
        for step in (lambda c: backend.coordinate_ascent(f, g, c, level, sweeps),
                     lambda c: backend.pair_exchange(f, g, c, level, tol, sweeps)):
            cand = step(gamma)
            cand_value, cand_safety = (float(x[0]) for x in backend.evaluate_many(f, g, cand[None]))
            if cand_safety >= level - tol and cand_value > value:
                gamma, value = cand, cand_value
        if value >= goal:
            break
    if not moved:
        return gamma, unsettled
    return gamma, not (value >= goal or backend.is_kkt_point(f, g, gamma, level))
