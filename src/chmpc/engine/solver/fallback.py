"""When no rule meets the chance constraint of DM_3: the lexicographic fallback.

With P_k(Gamma) = P(safe at steps 1..k | Gamma), the fallback "lexicographic" maximizes P_1,
then among the maximizers P_2, ..., then P_N (= the safety of DM_3); among what is left it
takes the least risky sequence of the game's order (:meth:`chmpc.core.game.Game.risk_order`;
the driving games brake hardest first), then the best value. Only allowed sequences
(:mod:`chmpc.engine.solver.masks`) take part.

The optimum is a pure sequence. Each P_k(Gamma) = sum_s S_k[s] prod_tau gamma_tau(s_tau) is
multilinear: the mean of S_k (the survival table of the pure sequences) under the product
distribution of Gamma. So P_1(Gamma) <= max_s S_1[s], with equality exactly when every
sequence in the support of Gamma attains the max. By induction, the rules best in
(P_1, ..., P_k) are exactly those with support in A_k = {s in A_{k-1} : S_k[s] = max_{A_{k-1}} S_k}
(A_0: the allowed sequences), and each pure sequence of A_N is one. The risk order ranks
sequences, and the value, linear in the distribution over A_N, is maximal at a vertex: a
pure sequence. Ties in P_k are taken to ``tol`` (rounding only): A_k keeps the sequences
within ``tol`` of the max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.game import BoolArray, FloatArray

#: The fallbacks of :class:`chmpc.engine.decision.SolverOptions`: "lexicographic" (this module)
#: and "safest_then_value" (the safest rule, then the best value among those: the paper's
#: DM_3 with the level lowered to the largest safety reached).
FALLBACKS = ("lexicographic", "safest_then_value")


@dataclass(frozen=True)
class FallbackInputs:
    """What the lexicographic fallback reads besides F and G.

    survival: S_1..S_N, S_k[s] = P(safe at steps 1..k | pure sequence s), each of the tables'
    shape (|U^1|,)*N (S_k depends on s_0..s_{k-1} only; S_N = G); risk: None (value decides),
    or keys of shape (|U^1|^N, K), one row per sequence in C order, compared lexicographically,
    smaller = less risky.
    """

    survival: tuple[FloatArray, ...]
    risk: FloatArray | None = None

    def __post_init__(self) -> None:
        if not self.survival:
            raise ValueError("survival must hold at least one table")
        shape = np.shape(self.survival[0])
        if any(np.shape(s) != shape for s in self.survival):
            raise ValueError("the survival tables must share one shape")
        rows = int(np.prod(shape))
        if self.risk is not None and not (np.ndim(self.risk) == 2 and np.shape(self.risk)[0] == rows
                                          and np.shape(self.risk)[1] >= 1):
            raise ValueError(f"risk must have one row of keys per sequence ({rows}), got {np.shape(self.risk)}")


def lexicographic_sequence(f: FloatArray, inputs: FallbackInputs, allowed: BoolArray | None,
                           tol: float) -> int:
    """The flat index (C order) of the lexicographic fallback's pure sequence (module docstring):
    max S_1, ..., max S_N (each to ``tol``), then the least risk key, then the best value
    (ties: the first index)."""
    keep = np.arange(f.size) if allowed is None else np.flatnonzero(np.ravel(allowed))
    for table in inputs.survival:
        s = np.ravel(table)[keep]
        keep = keep[s >= s.max() - tol]
    if inputs.risk is not None:
        keys = np.asarray(inputs.risk, dtype=np.float64)[keep]
        least = keys[np.lexsort(keys.T[::-1])[0]]
        keep = keep[np.all(keys == least, axis=1)]
    return int(keep[np.argmax(np.ravel(f)[keep])])
