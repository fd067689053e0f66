"""One step of the W recursion of :mod:`chmpc.engine.levelk` (Eq. levelk_policy), for a block of states:

    W_m(x, a r) = sum_o pi^{-i,k-1}(x, o) [ R^i(x, a, o) + lambda W_{m-1}(T(x, a, o), r) ],

with a the own first action, r the own continuation (|U^i|^(m-1) of them) and W_0 = 0. Terms
with pi(x, o) = 0 are skipped: their successors and rewards are never computed (exact, the
terms are 0 x finite). Each step has a numpy form (the reference: a gather and an einsum) and a
compiled loop (numba) that sums the same terms in the same order (o = 0, 1, ...); the tests
hold the two to each other.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.backend import jit


def last_step_numpy(pi_o: FloatArray, rew: FloatArray) -> FloatArray:
    """W_1(x, a) = sum_o pi(x, o) R(x, a, o): pi_o (n, A_oth), rew (n, A_own, A_oth) -> (n, A_own)."""
    return np.einsum("no,nao->na", pi_o, rew)


def step_numpy(pi_o: FloatArray, rew: FloatArray, nxt: IntArray, w_rows: FloatArray, lam: float) -> FloatArray:
    """W_m from W_{m-1}: nxt (n, A_own, A_oth) successor ids (read where pi_o > 0), w_rows the
    W_{m-1} memo's rows (by id, width R) -> (n, A_own R)."""
    n, a_own, a_oth = nxt.shape
    taken = np.broadcast_to(pi_o[:, None, :] > 0.0, nxt.shape)
    w_next = np.zeros((n, a_own, a_oth, w_rows.shape[1]))
    w_next[taken] = w_rows[nxt[taken]]
    return np.einsum("no,naor->nar", pi_o, rew[..., None] + lam * w_next).reshape(n, -1)


@jit
def last_step_compiled(pi_o: np.ndarray, rew: np.ndarray) -> np.ndarray:
    """:func:`last_step_numpy` as a loop."""
    n, a_own, a_oth = rew.shape
    out = np.zeros((n, a_own))
    for i in range(n):
        for o in range(a_oth):
            p = pi_o[i, o]
            if p > 0.0:
                for a in range(a_own):
                    out[i, a] += p * rew[i, a, o]
    return out


@jit
def step_compiled(pi_o: np.ndarray, rew: np.ndarray, nxt: np.ndarray, w_rows: np.ndarray, lam: float) -> np.ndarray:
    """:func:`step_numpy` as a loop (no (n, A_own, A_oth, R) temporary)."""
    n, a_own, a_oth = rew.shape
    width = w_rows.shape[1]
    out = np.zeros((n, a_own * width))
    for i in range(n):
        for o in range(a_oth):
            p = pi_o[i, o]
            if p > 0.0:
                for a in range(a_own):
                    r = rew[i, a, o]
                    row = w_rows[nxt[i, a, o]]
                    base = a * width
                    for c in range(width):
                        out[i, base + c] += p * (r + lam * row[c])
    return out
