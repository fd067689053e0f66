"""The multilinear forms of DM_3: value(Gamma) = sum_s F[s] prod_tau gamma_tau(s_tau) (likewise
safety with G), for the tables F, G of every pure sequence s (:func:`chmpc.engine.prediction.sparse.sequence_tables`),
and their gradients; and two constructors of rules Gamma. The numpy forms here are the oracle of
the compiled ones (:func:`chmpc.engine.solver.kernels.evaluate_many`, :func:`chmpc.engine.solver.kernels.gradients`).
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray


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


def clip_to_simplices(gamma: FloatArray) -> FloatArray:
    """``gamma`` put back on the simplices: negative weights set to 0, then each row gamma_tau
    divided by its sum (SLSQP's points satisfy the bounds and the row sums only to rounding)."""
    gamma = np.clip(gamma, 0.0, None)
    return gamma / gamma.sum(axis=1, keepdims=True)
