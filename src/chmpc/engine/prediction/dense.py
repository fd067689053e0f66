"""The paper's literal matrix formulas over the augmented state space X x K.

Eqs. state_prediction and Bayesian and Propositions 1 and 2, written as the paper writes them:
Kronecker products, a block-diagonal matrix of the P(x_i) blocks, and the five steps of
Prop. 2. They cost O(|X x K|^3 |U^1|) memory and time and exist as the slow, obviously correct
oracle that the fast engine (:mod:`chmpc.engine.prediction.sparse`, :mod:`chmpc.engine.belief`) is tested against on
small tabular games. Augmented state i is (x, k) with i = x * |K| + (index of k in K).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from chmpc.core.game import BoolArray, FloatArray, IntArray


@dataclass(frozen=True)
class DenseModel:
    """A finite game with its environment models, enumerated over X x K."""

    next_state: IntArray                # T as indices, (S, A1, A2)
    reward1: FloatArray                 # R^1(x, u1, u2), (S, A1, A2)
    pi2: Mapping[int, FloatArray]       # pi^{2,k}, (S, A2), for k in levels
    levels: Sequence[int]
    discount: float
    horizon: int
    safe: Callable[[int], BoolArray]    # t -> membership of each x in X_t, (S,)

    @property
    def n_aug(self) -> int:
        return self.next_state.shape[0] * len(self.levels)

    def kernel(self, u: int) -> FloatArray:
        """[P(xbar_i | xbar_j, u)]_{ij}, the augmented transition kernel under ego action u."""
        s_count, _, a2 = self.next_state.shape
        n_k = len(self.levels)
        m = np.zeros((self.n_aug, self.n_aug))
        for xj in range(s_count):
            for jk, k in enumerate(self.levels):
                for u2 in range(a2):
                    xi = self.next_state[xj, u, u2]
                    m[xi * n_k + jk, xj * n_k + jk] += self.pi2[k][xj, u2]
        return m

    def block_diagonal(self) -> FloatArray:
        """diag(P(xbar_1), ..., P(xbar_n)) with P(xbar_i) the |U^1| x n matrix of rows P(xbar_i|u_l)^T."""
        kernels = [self.kernel(u) for u in range(self.next_state.shape[1])]
        blocks = [np.stack([kern[i, :] for kern in kernels]) for i in range(self.n_aug)]
        return block_diag(*blocks)

    def augment(self, x: int, belief: FloatArray) -> FloatArray:
        """pi_{0|t}: mass belief(k) on (x, k)."""
        pi0 = np.zeros(self.n_aug)
        pi0[x * len(self.levels): (x + 1) * len(self.levels)] = belief
        return pi0

    def expected_reward_matrix(self) -> FloatArray:
        """Rbar[i, l] = sum_{u2} pi^{2,k_i}(x_i, u2) R^1(x_i, u_l, u2), (n, A1)."""
        s_count, a1, _ = self.next_state.shape
        rbar = np.zeros((self.n_aug, a1))
        for x in range(s_count):
            for jk, k in enumerate(self.levels):
                rbar[x * len(self.levels) + jk] = self.reward1[x] @ self.pi2[k][x]
        return rbar

    def unsafe_mask(self, t: int) -> BoolArray:
        """The augmented states not in X_t x K."""
        return np.repeat(~np.asarray(self.safe(t), dtype=bool), len(self.levels))


def propagate(model: DenseModel, diag_p: FloatArray, pi: FloatArray, gamma_tau: FloatArray) -> FloatArray:
    """Eq. state_prediction: pi_{tau+1} = (I (x) gamma_tau^T) diag(P(xbar_1..n)) (1 (x) pi_tau)."""
    n = model.n_aug
    left = np.kron(np.eye(n), gamma_tau[None, :])
    return left @ diag_p @ np.kron(np.ones(n), pi)


def dense_value(model: DenseModel, x: int, belief: FloatArray, gamma: FloatArray) -> float:
    """sum_tau lambda^tau E[R^1(x_tau, u^1_tau, u^2_tau)] over the unconstrained pi_tau (Prop. 1)."""
    diag_p = model.block_diagonal()
    rbar = model.expected_reward_matrix()
    pi = model.augment(x, belief)
    total = 0.0
    for tau in range(model.horizon):
        total += model.discount**tau * float(pi @ rbar @ gamma[tau])
        pi = propagate(model, diag_p, pi, gamma[tau])
    return total


def dense_value_next_state(model: DenseModel, reward_vec: FloatArray, x: int, belief: FloatArray,
                           gamma: FloatArray) -> float:
    """Prop. 1 as stated, for R^1 = R^1(x_{tau+1}): (R^1)^T sum_tau lambda^tau pi_{tau+1}.

    ``reward_vec`` is R^1 over X; it is repeated over K as the paper's bold R^1.
    """
    diag_p = model.block_diagonal()
    big_r = np.repeat(np.asarray(reward_vec, dtype=float), len(model.levels))
    pi = model.augment(x, belief)
    acc = np.zeros(model.n_aug)
    for tau in range(model.horizon):
        pi = propagate(model, diag_p, pi, gamma[tau])
        acc += model.discount**tau * pi
    return float(big_r @ acc)


def dense_safety(model: DenseModel, x: int, belief: FloatArray, gamma: FloatArray, t: int = 0) -> float:
    """Prop. 2, steps 1-5: P(x_{tau+1|t} in X_{t+tau+1} for all tau = 0..N-1)."""
    diag_p = model.block_diagonal()
    pi_v = model.augment(x, belief)                                   # step 1
    p_v = 0.0
    for tau in range(model.horizon):
        pi_v = propagate(model, diag_p, pi_v, gamma[tau])             # step 2
        unsafe = model.unsafe_mask(t + tau + 1)
        p_v += float(pi_v[unsafe].sum())                             # step 3
        if tau == model.horizon - 1:
            break
        pi_v = np.where(unsafe, 0.0, pi_v)                           # step 4
    return 1.0 - p_v                                                  # step 5


def dense_bayes(model: DenseModel, pi_prev: FloatArray, u_prev: int, y: int) -> FloatArray:
    """Eq. Bayesian on the augmented state: the posterior pi_{0|t} given y_t and u^1_{t-1}."""
    kern = model.kernel(u_prev)
    indicator = np.zeros(model.n_aug)
    indicator[y * len(model.levels): (y + 1) * len(model.levels)] = 1.0
    numer = indicator * (kern @ pi_prev)      # entry i: I(xbar_i) P(xbar_i | u)^T pi_prev
    return numer / numer.sum()
