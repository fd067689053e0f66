"""The pure-sequence tables F, G of DM_3 with M other agents (Props. 1 and 2 generalised).

For the ego's pure sequence s (u^0_tau = s_tau) and the beliefs b^1..b^M (levels independent):

    G(s) = P( (x^0_tau, x^j_tau) in X^j for every j and every tau = 1..N | s )
    F(s) = E[ sum_{tau<N} lambda^tau R^ego(x_tau, u_tau) | s ]          (unconstrained, as Prop. 1)

**Pairwise models** (:func:`pairwise_tables`). Given s the ego's trajectory is fixed; agent j's
block then moves by its own action only, drawn from a policy that reads (x^0, x^j) and its own
level, so the M agents' trajectories are independent. Hence, exactly,

    G(s) = prod_j G_j(s),   G_j(s) = sum_k b^j(k) P(j safe at steps 1..N | s, sigma^j = k),

G_j the safety table of pair game j (:func:`chmpc.engine.prediction.sparse.sequence_tables`); and,
because R^ego = r^own + sum_j r^{ego,j} and pair game j's R^1 is r^own + r^{ego,j},

    F(s) = sum_j V_j(s) - (M - 1) V_own(s),

V_j pair game j's value table and V_own the ego's own return along s
(:meth:`chmpc.core.multigame.MultiGame.own_return`), counted once. With M = 1, F = V_1 and
G = G_1, the two-player tables themselves. The tests check both identities against plain
enumeration of the joint game, which does not assume them.

**Any per-agent policies on a tabular game** (:func:`joint_tables`): the joint game's state
distribution walked forward for every level tuple (weight prod_j b^j(k_j)) and every ego prefix,
with sparse transition matrices over all joint states: the joint model's tables, exponential in M.

Both report G_j beside G; the union bound is 1 - sum_j (1 - G_j) <= G (Boole's inequality).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce

import numpy as np
from scipy import sparse

from chmpc.core.game import FloatArray
from chmpc.core.multitabular import MultiTabularGame
from chmpc.engine.multi.models import PairwiseModels
from chmpc.engine.prediction.sparse import sequence_tables, survival_tables


@dataclass(frozen=True)
class MultiTables:
    """value F and joint safety G of every pure ego sequence, shape (|U^0|,)*N, and the per-agent
    safety tables G_j (``agent_safety[j-1]``)."""

    value: FloatArray
    safety: FloatArray
    agent_safety: tuple[FloatArray, ...]

    @property
    def union_bound(self) -> FloatArray:
        """1 - sum_j (1 - G_j(s)): the union (Boole) bound on G(s), never above it."""
        return 1.0 - sum(1.0 - g for g in self.agent_safety)


def pairwise_tables(models: PairwiseModels, state: FloatArray, beliefs: Sequence[FloatArray], t: int = 0,
                    backend: str = "auto") -> MultiTables:
    """F and G from the per-pair tables (module docstring), agent j's belief over the spec's K."""
    game, spec = models.game, models.spec
    pairs = [sequence_tables(models.pair(j), game.pair_state(state, j), beliefs[j - 1], t, backend=backend)
             for j in range(1, game.n_agents + 1)]
    value = reduce(np.add, (p.value for p in pairs[1:]), pairs[0].value)
    if len(pairs) > 1:  # the own term is in every V_j: keep one copy
        value = value - (len(pairs) - 1) * game.own_return(state, spec.horizon, spec.discount)
    agent_safety = tuple(p.safety for p in pairs)
    return MultiTables(value=value, safety=reduce(np.multiply, agent_safety[1:], agent_safety[0]),
                       agent_safety=agent_safety)


def pairwise_survival(models: PairwiseModels, state: FloatArray, beliefs: Sequence[FloatArray],
                      t: int = 0) -> tuple[FloatArray, ...]:
    """S_1..S_N of the joint constraint: S_k(s) = prod_j S^j_k(s), by the same independence."""
    game = models.game
    per_pair = [survival_tables(models.pair(j), game.pair_state(state, j), beliefs[j - 1], t)
                for j in range(1, game.n_agents + 1)]
    return tuple(reduce(np.multiply, steps[1:], steps[0]) for steps in zip(*per_pair))


@dataclass(frozen=True)
class JointWalk:
    """:func:`joint_tables`' result: the tables and the joint survival S_1..S_N."""

    tables: MultiTables
    survival: tuple[FloatArray, ...]


def joint_tables(game: MultiTabularGame, policy: Callable[[int, int], FloatArray], levels: Sequence[int],
                 beliefs: Sequence[FloatArray], state: FloatArray, horizon: int, discount: float) -> JointWalk:
    """F, G, G_j and S_1..S_N by walking the joint game, agent j at level k acting by
    ``policy(j, k)`` (shape (n joint states, |U^j|), joint index of :attr:`MultiTabularGame.joint`)."""
    joint, m = game.joint, game.n_agents
    n, a0 = joint.n_states, game.n_actions[0]
    x0 = joint.index(np.array(game.check_state("state", state)))
    safe_cols = np.vstack([joint.safe.all(axis=0), joint.safe]).T.astype(np.float64)  # (n, 1 + M)
    shape = (a0,) * horizon
    value, cols = np.zeros(a0**horizon), np.zeros((a0**horizon, 1 + m))
    survival = [np.zeros(a0**k) for k in range(1, horizon + 1)]
    for tup in itertools.product(range(len(levels)), repeat=m):
        weight = float(np.prod([beliefs[j][tup[j]] for j in range(m)]))
        if weight == 0.0:
            continue
        prob = np.ones((n,) + tuple(game.n_actions[1:]))
        for j in range(1, m + 1):
            pj = policy(j, levels[tup[j - 1]])
            prob = prob * pj.reshape([n] + [pj.shape[1] if a == j else 1 for a in range(1, m + 1)])
        # E[R^ego(x, a, u^agents)] over the agents' joint action
        rbar = (joint.reward[0].reshape(n, a0, -1) * prob.reshape(n, 1, -1)).sum(axis=2)
        kernels = [_kernel(joint.next[:, a], prob, n) for a in range(a0)]
        # columns: the unconstrained distribution, then the still-safe mass w.r.t. all agents and each
        dist = np.zeros((n, 1, 2 + m))
        dist[x0, 0, :] = 1.0
        val = np.zeros(1)
        for tau in range(horizon):
            p = dist.shape[1]
            val = (val[:, None] + discount**tau * (rbar.T @ dist[:, :, 0]).T).reshape(-1)
            nxt = np.stack([(kern @ dist.reshape(n, -1)).reshape(n, p, 2 + m) for kern in kernels], axis=2)
            dist = nxt.reshape(n, p * a0, 2 + m)
            dist[:, :, 1:] *= safe_cols[:, None, :]
            survival[tau] += weight * dist[:, :, 1].sum(axis=0)
        value += weight * val
        cols += weight * dist[:, :, 1:].sum(axis=0)
    tables = MultiTables(value=value.reshape(shape), safety=cols[:, 0].reshape(shape),
                         agent_safety=tuple(cols[:, j].reshape(shape) for j in range(1, m + 1)))
    steps = tuple(np.broadcast_to(s.reshape((a0,) * k + (1,) * (horizon - k)), shape).copy()
                  for k, s in enumerate(survival, start=1))
    return JointWalk(tables=tables, survival=steps)


def _kernel(nxt: np.ndarray, prob: FloatArray, n: int) -> sparse.csr_matrix:
    """P(x' | x) under one ego action: nxt and prob of shape (n, A1..AM)."""
    rows = nxt.reshape(n, -1)
    cols = np.broadcast_to(np.arange(n)[:, None], rows.shape)
    return sparse.csr_matrix((prob.reshape(n, -1).ravel(), (rows.ravel(), cols.ravel())), shape=(n, n))
