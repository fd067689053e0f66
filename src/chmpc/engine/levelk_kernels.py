"""One step of the W recursion of :mod:`chmpc.engine.levelk` (Eq. levelk_policy), for a block of states:

    W_m(x, a r) = sum_o pi^{-i,k-1}(x, o) [ R^i(x, a, o) + lambda W_{m-1}(T(x, a, o), r) ],

with a the own first action, r the own continuation (|U^i|^(m-1) of them) and W_0 = 0. Terms
with pi(x, o) = 0 are skipped: their successors and rewards are never computed (exact, the
terms are 0 x finite). Each step has a numpy form (the reference: a gather and a sum over o)
and a compiled loop (numba) that adds the same terms in the same order (o = 0, 1, ...); the
tests hold the two to each other bit for bit.

The expectation of a constant is the constant: where the bracket B(a, o, r) = R^i(x, a, o) +
lambda W_{m-1}(T(x, a, o), r) does not depend on o, over the o the other takes (pi(x, o) > 0), for
every own (a, r) of the state x, W_m(x, a r) is B itself, not the rounded sum_o pi(x, o) B (which
differs from B by the rounding of pi's sum). The value is the formula's exactly and does not
depend on pi, so a caller that sees B constant over *every* o need not compute pi(x, .) at all
(:class:`chmpc.engine.levelk.LevelKModels` skips the other's model there: most leaves of a
driving tree are too far apart to interact). The rule is per state (all of x's entries, or
none), so the compiled loops test it with an early exit and then either copy B or sum.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.backend import jit


def constant_over_taken(pi_o: FloatArray, bracket: FloatArray) -> tuple[np.ndarray, FloatArray]:
    """Whether each state's bracket (n, A_own, A_oth, R) is the same for every o with
    pi_o(x, o) > 0, for all its (a, r) (n,), and the bracket at the first such o (n, A_own, R)."""
    taken = pi_o > 0.0
    first = np.argmax(taken, axis=1)  # rows with no taken o are never constant (below)
    value = np.take_along_axis(bracket, first[:, None, None, None], axis=2)[:, :, 0, :]
    same = ((bracket == value[:, :, None, :]) | ~taken[:, None, :, None]).all(axis=(1, 2, 3))
    return same & taken.any(axis=1), value


def constant_over_all(bracket: FloatArray) -> np.ndarray:
    """Whether each state's bracket (n, A_own, A_oth, ...) is the same for every o, every own
    action and continuation: then W there needs no policy of the other (see the module)."""
    flat = bracket.reshape(bracket.shape[0], bracket.shape[1], bracket.shape[2], -1)
    return (flat == flat[:, :, :1, :]).all(axis=(1, 2, 3))


def last_step_numpy(pi_o: FloatArray, rew: FloatArray) -> FloatArray:
    """W_1(x, a) = sum_o pi(x, o) R(x, a, o) (R itself where the state's R is one value over
    the o taken): pi_o (n, A_oth), rew (n, A_own, A_oth) -> (n, A_own)."""
    same, value = constant_over_taken(pi_o, rew[..., None])
    return np.where(same[:, None], value[:, :, 0], _expectation(pi_o, rew[..., None])[:, :, 0])


def step_numpy(pi_o: FloatArray, rew: FloatArray, nxt: IntArray, w_rows: FloatArray, lam: float) -> FloatArray:
    """W_m from W_{m-1}: nxt (n, A_own, A_oth) successor ids (read where pi_o > 0), w_rows the
    W_{m-1} memo's rows (by id, width R) -> (n, A_own R); the bracket itself where the state's
    is one value over the o taken."""
    n, a_own, a_oth = nxt.shape
    taken = np.broadcast_to(pi_o[:, None, :] > 0.0, nxt.shape)
    w_next = np.zeros((n, a_own, a_oth, w_rows.shape[1]))
    w_next[taken] = w_rows[nxt[taken]]
    bracket = rew[..., None] + lam * w_next
    same, value = constant_over_taken(pi_o, bracket)
    return np.where(same[:, None, None], value, _expectation(pi_o, bracket)).reshape(n, -1)


def _expectation(pi_o: FloatArray, bracket: FloatArray) -> FloatArray:
    """sum_o pi(x, o) bracket[x, :, o, :] over the o taken, added in the order o = 0, 1, ...
    from 0.0 as the compiled loops add them (so the two agree bit for bit)."""
    out = np.zeros((bracket.shape[0], bracket.shape[1], bracket.shape[3]))
    for o in range(bracket.shape[2]):
        rows = np.flatnonzero(pi_o[:, o] > 0.0)
        out[rows] += pi_o[rows, o, None, None] * bracket[rows, :, o, :]
    return out


@jit
def first_taken(pi_row: np.ndarray) -> int:
    """The first o with pi(x, o) > 0, or -1."""
    for o in range(pi_row.shape[0]):
        if pi_row[o] > 0.0:
            return o
    return -1


@jit
def rewards_flat(pi_row: np.ndarray, rew: np.ndarray, f: int) -> bool:
    """Whether R(x, a, o) (rew (A_own, A_oth)) equals R(x, a, f) for every a and taken o > f."""
    for o in range(f + 1, rew.shape[1]):
        if pi_row[o] > 0.0:
            for a in range(rew.shape[0]):
                if rew[a, o] != rew[a, f]:
                    return False
    return True


@jit
def last_step_compiled(pi_o: np.ndarray, rew: np.ndarray) -> np.ndarray:
    """:func:`last_step_numpy` as a loop."""
    n, a_own, a_oth = rew.shape
    out = np.zeros((n, a_own))
    for i in range(n):
        f = first_taken(pi_o[i])
        if f < 0:
            continue
        if rewards_flat(pi_o[i], rew[i], f):
            for a in range(a_own):
                out[i, a] = rew[i, a, f]
            continue
        for o in range(a_oth):
            p = pi_o[i, o]
            if p > 0.0:
                for a in range(a_own):
                    out[i, a] += p * rew[i, a, o]
    return out


@jit
def _bracket_flat(pi_row: np.ndarray, rew: np.ndarray, nxt: np.ndarray, w_rows: np.ndarray, lam: float,
                  f: int) -> bool:
    """Whether R(x, a, o) + lam W(T(x, a, o), r) equals its value at o = f for every (a, r) and
    taken o > f (rew, nxt (A_own, A_oth) of one state)."""
    for o in range(f + 1, rew.shape[1]):
        if pi_row[o] > 0.0:
            for a in range(rew.shape[0]):
                row, row_f = w_rows[nxt[a, o]], w_rows[nxt[a, f]]
                r, r_f = rew[a, o], rew[a, f]
                for c in range(w_rows.shape[1]):
                    if r + lam * row[c] != r_f + lam * row_f[c]:
                        return False
    return True


@jit
def step_compiled(pi_o: np.ndarray, rew: np.ndarray, nxt: np.ndarray, w_rows: np.ndarray, lam: float) -> np.ndarray:
    """:func:`step_numpy` as a loop (no (n, A_own, A_oth, R) temporary)."""
    n, a_own, a_oth = rew.shape
    width = w_rows.shape[1]
    out = np.zeros((n, a_own * width))
    for i in range(n):
        f = first_taken(pi_o[i])
        if f < 0:
            continue
        if rewards_flat(pi_o[i], rew[i], f) and _bracket_flat(pi_o[i], rew[i], nxt[i], w_rows, lam, f):
            for a in range(a_own):
                r = rew[i, a, f]
                row = w_rows[nxt[i, a, f]]
                for c in range(width):
                    out[i, a * width + c] = r + lam * row[c]
            continue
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
