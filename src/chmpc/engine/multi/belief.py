"""Bayesian inference of every other agent's level, one belief per agent (Eq. Bayesian per agent).

After the ego applies u^0 in the joint state x and observes x', agent j's belief becomes

    b^j'(k)  proportional to  b^j(k) L_j(k),    L_j(k) = sum_{u^j : T^j(x^0, x^j, u^0, u^j) = x^j'} pi^{j,k}(x, u^j).

Why one belief per agent is exact: given x and the levels, the agents draw their actions
independently and x^j' depends on u^j alone, so the likelihood of the whole observation under a
level tuple (k_1..k_M) is prod_j L_j(k_j). With levels independent a priori
(P(k_1..k_M) = prod_j b^j(k_j)), the joint posterior over the |K|^M tuples is therefore
prod_j b^j'(k_j): the product of the per-agent posteriors, and stays so at every step
(:func:`joint_posterior`; tested against the joint Bayes update over all tuples).

With pairwise models L_j reads the pair game only, and is :func:`chmpc.engine.belief.update_belief`
of that pair's models (robust mode included); with the joint model it reads pi^{j,k} on joint states.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from chmpc.core.errors import ConfigError, ImpossibleObservationError, UnexplainedObservationError
from chmpc.core.game import FloatArray
from chmpc.engine.belief import update_belief
from chmpc.engine.multi.models import JointModels, PairwiseModels


def prior_beliefs(priors: Sequence[Sequence[float]]) -> tuple[FloatArray, ...]:
    """One belief per agent from the spec's priors."""
    return tuple(np.asarray(p, dtype=np.float64) for p in priors)


def joint_posterior(beliefs: Sequence[FloatArray]) -> FloatArray:
    """P(sigma^1 = k_1, .., sigma^M = k_M) = prod_j b^j(k_j), shape (|K|,)*M."""
    out = np.ones(())
    for b in beliefs:
        out = np.multiply.outer(out, np.asarray(b, dtype=np.float64))
    return out


def update_beliefs_pairwise(models: PairwiseModels, beliefs: Sequence[FloatArray], state: FloatArray,
                            ego_action: int, next_state: FloatArray,
                            likelihood_floor: float | None = None) -> tuple[FloatArray, ...]:
    """Every agent's Eq. Bayesian step with its pairwise model, from its own pair's transition."""
    game = models.game
    _check_beliefs(beliefs, game.n_agents)
    return tuple(update_belief(models.pair(j), beliefs[j - 1], game.pair_state(state, j), ego_action,
                               game.pair_state(next_state, j), likelihood_floor)
                 for j in range(1, game.n_agents + 1))


def joint_likelihoods(models: JointModels, state: FloatArray, ego_action: int,
                      next_state: FloatArray) -> tuple[FloatArray, ...]:
    """L_j(k) for every agent j and level k in K under the joint model."""
    game = models.game
    x = game.check_state("state", state)
    x_next = game.check_state("next_state", next_state)
    if not 0 <= int(ego_action) < game.n_actions[0]:
        raise ConfigError("ego_action", f"must be in 0..{game.n_actions[0] - 1}, got {ego_action!r}")
    if game.ego_next[x[0], ego_action] != x_next[0]:
        raise ImpossibleObservationError(f"the ego's action {ego_action} does not take its block "
                                         f"{x[0]} to {x_next[0]}")
    xi = models.joint.index(np.array(x))
    out = []
    for j in range(1, game.n_agents + 1):
        matches = game.agent_next[j - 1][x[0], x[j], ego_action] == x_next[j]
        if not matches.any():
            raise ImpossibleObservationError(f"no action of agent {j} takes its block {x[j]} to {x_next[j]}")
        out.append(np.array([models.policy(j, k)[xi][matches].sum() for k in models.spec.levels]))
    return tuple(out)


def update_beliefs_joint(models: JointModels, beliefs: Sequence[FloatArray], state: FloatArray,
                         ego_action: int, next_state: FloatArray) -> tuple[FloatArray, ...]:
    """Every agent's Eq. Bayesian step with the joint model."""
    _check_beliefs(beliefs, models.game.n_agents)
    out = []
    for j, (b, lik) in enumerate(zip(beliefs, joint_likelihoods(models, state, ego_action, next_state)), start=1):
        post = np.asarray(b, dtype=np.float64) * lik
        if not post.sum() > 0.0:
            raise UnexplainedObservationError(f"agent {j}'s observed move has probability zero under "
                                              "every level with positive belief")
        out.append(post / post.sum())
    return tuple(out)


def _check_beliefs(beliefs: Sequence[FloatArray], m: int) -> None:
    if len(beliefs) != m:
        raise ConfigError("beliefs", f"must hold one belief per agent ({m}), got {len(beliefs)}")
