"""The LP over all distributions on sequences, in closed form (numpy): the solver's upper bound.

    max_p p.values  s.t.  p.safety >= level,  p in the simplex over sequences.

With one constraint besides the simplex an optimum mixes at most two sequences
(:class:`LPPair`); when those differ in one step only, the optimum is itself a product rule
Gamma, and certified optimal for DM_3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.solver.multilinear import pure_gamma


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
    """The indices in ``idx`` not dominated in (a, b) by another index in ``idx``, in the order
    a descending, then b descending."""
    order = idx[np.lexsort((-b[idx], -a[idx]))]
    bs = b[order]
    prev_best = np.concatenate(([-np.inf], np.maximum.accumulate(bs)[:-1]))
    return order[bs > prev_best]


def lp_bound(values: FloatArray, safety: FloatArray, level: float) -> tuple[float, FloatArray] | None:
    """max_p p.values s.t. p.safety >= level over all distributions p on sequences; None if infeasible."""
    p = best_on_simplex(values, safety, level)
    return None if p is None else (float(p @ values), p)


@dataclass(frozen=True)
class LPPair:
    """An optimum of the LP over distributions on sequences: theta on flat sequence i, the rest on j."""

    value: float
    i: int
    j: int
    theta: float

    @classmethod
    def of(cls, value: float, i: int, j: int, theta: float) -> LPPair | None:
        """The pair a backend's ``lp_on_simplex`` returned; None where it found nothing feasible (i < 0)."""
        return None if i < 0 else cls(value, i, j, theta)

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
