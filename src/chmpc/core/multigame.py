"""The game of the ego with M other agents (the paper's future work, Section VI), and its settings.

The ego and the other agents j = 1..M move simultaneously. A joint state is the ego's block x^0
and one block x^j per agent; the ego's block moves by the ego's action alone, agent j's block by
the ego's block and both their actions:

    x^0' = T^0(x^0, u^0),        x^j' = T^j(x^0, x^j, u^0, u^j)        (Eq. dynamic_1 per block).

The ego is safe with respect to agent j when its pair (x^0, x^j) lies in the pair's safe set
X^j; the chance constraint asks for every pair at every step. The ego's reward decomposes into
its own term and one term per agent (the restriction the pairwise decision relies on):

    R^ego(x, u) = r^own(x^0, u^0) + sum_j r^{ego,j}(x^0, x^j, u^0, u^j).

A game with M agents exposes, for each j, the two-player :class:`~chmpc.core.game.Game` of the
ego (player 1) and agent j (player 2) on pair states (x^0, x^j): its R^1 is the ego's own term
plus its term with j, its R^2 agent j's reward with the other agents absent, its safe set X^j.
Folding a safe set of the ego alone into every X^j is exact: given the ego's pure sequence its
own safety is 0 or 1, and a product of copies of one 0/1 factor is that factor.

Agents are numbered 1..M; inside a pair game the ego is player 1 and the agent player 2, as in
the paper.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from chmpc.core.game import FloatArray, Game, GameSpec, check_distribution
from chmpc.core.validation import is_int, is_real, require

MAX_AGENTS = 4


class MultiGame(ABC):
    """What the pairwise decision reads of a game with M other agents: the pair games, how a
    joint state row splits into pair rows, and the ego's own return (counted once, while
    every pair game's R^1 holds it too).

    The contract the pairwise tables rest on (module docstring): in every pair game the ego's
    block moves by the ego's action alone and identically, agent j's block by (x^0, x^j, u^0,
    u^j), X^j reads the pair only, and the ego's reward decomposes (check it with
    :func:`reward_decomposition_error`)."""

    @property
    @abstractmethod
    def n_agents(self) -> int:
        """M, the number of other agents."""

    @abstractmethod
    def pair_game(self, j: int) -> Game:
        """The two-player game of the ego (player 1) and agent j (player 2), j in 1..M."""

    @abstractmethod
    def pair_state(self, state: FloatArray, j: int) -> FloatArray:
        """The pair game j's state row of the joint state row ``state``."""

    @abstractmethod
    def own_return(self, state: FloatArray, horizon: int, discount: float) -> FloatArray:
        """sum_{tau<N} lambda^tau r^own(x^0_tau, s_tau) for every ego sequence s (shape
        (|U^ego|,)*N, u_0 most significant): the ego's trajectory is fixed by s alone."""

    @abstractmethod
    def joint_ego_reward(self, state: FloatArray, actions: tuple[int, ...]) -> float:
        """R^ego(x, u) of the joint game at one joint state row and joint action (u^0, u^1..u^M),
        computed as the game defines it (not from the pair games): what
        :func:`reward_decomposition_error` holds the decomposition to."""

    def check_agent(self, j: object) -> int:
        """j as an agent number in 1..M, or a ValueError."""
        if not is_int(j) or not 1 <= int(j) <= self.n_agents:
            raise ValueError(f"agent must be in 1..{self.n_agents}, got {j!r}")
        return int(j)


@dataclass(frozen=True)
class MultiSpec:
    """The settings of the decision with M other agents: N, lambda, epsilon, the candidate
    levels K (shared) and one prior P(sigma^j = k) per agent, the softmax temperature. The
    levels are independent a priori: P(sigma^1..sigma^M) = prod_j priors[j-1](sigma^j)."""

    horizon: int
    discount: float
    epsilon: float
    levels: tuple[int, ...]
    priors: tuple[tuple[float, ...], ...]
    temperature: float = 1.0

    def __post_init__(self) -> None:
        require(isinstance(self.priors, (tuple, list)) and len(self.priors) >= 1, "priors",
                f"must hold one prior per agent (at least one), got {self.priors!r}")
        require(len(self.priors) <= MAX_AGENTS, "priors",
                f"at most {MAX_AGENTS} agents are supported, got {len(self.priors)}")
        for j, prior in enumerate(self.priors, start=1):
            require(isinstance(prior, (tuple, list)) and all(is_real(p) for p in prior),
                    f"priors[{j}]", f"must be a sequence of numbers, got {prior!r}")
        object.__setattr__(self, "priors", tuple(tuple(float(p) for p in pr) for pr in self.priors))
        # GameSpec validates the shared fields and prior 1; each other prior is checked here
        first = self.pair_spec(1)
        object.__setattr__(self, "levels", first.levels)
        for name in ("horizon", "discount", "epsilon", "temperature"):
            object.__setattr__(self, name, getattr(first, name))
        for j, prior in enumerate(self.priors, start=1):
            require(len(prior) == len(self.levels), f"priors[{j}]",
                    f"has {len(prior)} entries but levels has {len(self.levels)}")
            check_distribution(f"priors[{j}]", np.asarray(prior))

    @property
    def n_agents(self) -> int:
        return len(self.priors)

    def pair_spec(self, j: int) -> GameSpec:
        """The GameSpec of the pair game of agent j: the shared settings with agent j's prior."""
        return GameSpec(horizon=self.horizon, discount=self.discount, epsilon=self.epsilon,
                        levels=tuple(self.levels), prior=self.priors[j - 1],
                        temperature=self.temperature)

    def for_agents(self, n: int) -> None:
        """Raise ConfigError unless the spec has one prior per agent of a game with n agents."""
        require(self.n_agents == n, "priors", f"has {self.n_agents} priors but the game has {n} agents")


def reward_decomposition_error(game: MultiGame, state: FloatArray, actions: tuple[int, ...]) -> float:
    """|R^ego(x, u) - (sum_j R^1_j((x^0, x^j), u^0, u^j) - (M - 1) r^own(x^0, u^0))|: how far the
    game's ego reward is from the decomposition the pairwise tables rely on, at one joint state
    and joint action (r^own read off :meth:`MultiGame.own_return` with N = 1). Zero up to
    rounding for a game that meets the restriction."""
    m = game.n_agents
    if len(actions) != m + 1:
        raise ValueError(f"actions must hold the ego's and {m} agents' actions, got {actions!r}")
    u0 = np.array([int(actions[0])])
    pairs = sum(float(game.pair_game(j).reward(1, game.pair_state(state, j)[None, :], u0,
                                               np.array([int(actions[j])]))[0]) for j in range(1, m + 1))
    own = float(game.own_return(state, 1, 1.0)[int(actions[0])])
    return abs(game.joint_ego_reward(state, actions) - (pairs - (m - 1) * own))
