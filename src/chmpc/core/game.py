"""The two-player dynamic game <P, X, U, T, R, C> of Section II, and its solution settings.

A game is written once, vectorized over a batch of M states. A state is a row of
``state_dim`` float64 numbers (a tabular game uses one number, the state's index; a driving
scenario uses positions and speeds on an exact lattice). The engine interns rows by their
bytes, so two states are the same exactly when their rows are equal bit for bit: keep the
dynamics exact (lattice values that floats represent exactly) and caching is exact too.

Players are numbered as in the paper: 1 is the ego agent, 2 the environment.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from chmpc.core.validation import is_int, is_real, require

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

PLAYERS = (1, 2)


class Game(ABC):
    """The game's primitives: U^1, U^2, T (Eq. dynamic_1), R^1, R^2, the safe sets X_t and
    the level-0 policies pi^{1,0}, pi^{2,0}.

    Every method takes a batch: ``states`` of shape (M, state_dim) and integer action arrays
    ``u1``, ``u2`` of shape (M,). Implement :meth:`is_safe` for a safe set on states (the
    paper's X_t), or override :meth:`step_is_safe` when safety depends on the path between
    samples too.
    """

    #: True when X_t does not depend on t, so the engine may cache safety per transition.
    time_invariant_safety: bool = True

    @property
    @abstractmethod
    def n_actions(self) -> tuple[int, int]:
        """(|U^1|, |U^2|)."""

    @property
    @abstractmethod
    def state_dim(self) -> int:
        """Number of floats in one state row."""

    @abstractmethod
    def step(self, states: FloatArray, u1: IntArray, u2: IntArray) -> FloatArray:
        """T(x, u^1, u^2): the next states, shape (M, state_dim) (Eq. dynamic_1)."""

    @abstractmethod
    def reward(self, player: int, states: FloatArray, u1: IntArray, u2: IntArray) -> FloatArray:
        """R^player(x, u^1, u^2), shape (M,)."""

    def rewards(self, states: FloatArray, u1: IntArray, u2: IntArray) -> tuple[FloatArray, FloatArray]:
        """(R^1(x, u^1, u^2), R^2(x, u^1, u^2)), each of shape (M,): :meth:`reward` of each player.

        Override this when the two share work (the driving games' collision check of the
        step): the engine then fills both players' rewards from one call whenever either is
        asked for. The numbers must be :meth:`reward`'s, bit for bit.
        """
        return self.reward(1, states, u1, u2), self.reward(2, states, u1, u2)

    @abstractmethod
    def level0_policy(self, player: int, states: FloatArray) -> FloatArray:
        """pi^{player,0}(x, .), shape (M, |U^player|), rows summing to 1."""

    def level0_columns(self, player: int) -> tuple[int, ...]:
        """The state columns pi^{player,0} reads: two states equal on them (bit for bit) have
        the same level-0 policy, so the engine plans once per distinct key. Sorted, distinct
        indices into a state row; every column by default.

        A game whose level 0 ignores part of the state says so here (the driving games: a
        level-0 car plans against the other frozen at speed 0, so the other's speed is not
        read); claiming too few columns changes the answers, and :func:`chmpc.core.check.check_game`
        looks for states that agree on them but not in their level-0 rows.
        """
        return tuple(range(self.state_dim))

    def is_safe(self, states: FloatArray, t: int) -> BoolArray:
        """Membership of ``states`` in the safe set X_t, shape (M,)."""
        raise NotImplementedError(f"{type(self).__name__} defines neither is_safe nor step_is_safe")

    def step_is_safe(self, states: FloatArray, u1: IntArray, u2: IntArray, t: int) -> BoolArray:
        """Whether the step taken at time t keeps the system safe: x_{t+1} in X_{t+1}.

        Override this when the safe set must also hold between sampling instants.
        """
        return self.is_safe(self.step(states, u1, u2), t + 1)

    def available_actions(self, player: int, states: FloatArray) -> BoolArray:
        """Which of player's actions may be taken at each state, shape (M, |U^player|).

        Every action by default. A game that masks actions (the driving games: an
        acceleration that would leave the speed bounds) returns False for those; a decision
        never puts probability on them.
        """
        s = np.asarray(states, dtype=np.float64).reshape(-1, self.state_dim)
        return np.ones((len(s), self.n_actions[player - 1]), dtype=np.bool_)

    def ego_sequences_available(self, state: FloatArray, horizon: int) -> BoolArray | None:
        """Which of the ego's |U^1|^N open-loop sequences (lexicographic, u_0 most
        significant) avoid a masked action at every step from ``state`` whatever the other
        player does; None when every sequence does (the default).

        A game whose masks depend on the other player's actions too must return the
        sequences that are available in every branch.
        """
        return None

    def ego_terminal_ok(self, state: FloatArray, horizon: int) -> BoolArray | None:
        """Which of the ego's |U^1|^N open-loop sequences (lexicographic, u_0 most significant)
        end in the game's terminal set from ``state``: a state from which the ego alone can
        keep, forever, the part of the safe set that binds it alone (e.g. stop before its
        lane ends). None (the default): the game states no terminal set. Used by DM_3 with
        ``SolverOptions.terminal`` (a condition the paper does not have); a game whose own
        motion depends on the other player's actions must not state one.
        """
        return None

    def risk_order(self, state: FloatArray, sequences: IntArray) -> FloatArray | None:
        """Keys ranking the ego's open-loop ``sequences`` (shape (S, N), one row of actions
        each) from least to most risky at ``state``: shape (S, K), compared lexicographically,
        smaller first. Where no decision rule meets the chance constraint, the decision's
        fallback breaks ties in predicted safety with it (then by value). None (the
        default): no order, the value decides.
        """
        return None


@dataclass(frozen=True)
class GameSpec:
    """The settings of the decision problem (Eqs. levelk_policy and DM_3).

    horizon: N >= 1; discount: lambda in (0, 1]; epsilon: the chance-constraint level in
    [0, 1]; levels: the candidate levels K of the environment; prior: P(sigma = k) over K;
    temperature: the softmax uses exp(Q / temperature).
    """

    horizon: int
    discount: float
    epsilon: float
    levels: tuple[int, ...]
    prior: tuple[float, ...]
    temperature: float = 1.0

    def __post_init__(self) -> None:
        require(all(is_int(k) for k in self.levels), "levels",
               f"must be integers, got {list(self.levels)!r}")
        object.__setattr__(self, "levels", tuple(int(k) for k in self.levels))
        require(all(is_real(p) for p in self.prior), "prior", f"must be numbers, got {list(self.prior)!r}")
        object.__setattr__(self, "prior", tuple(float(p) for p in self.prior))
        require(is_int(self.horizon), "horizon", f"must be an integer, got {self.horizon!r}")
        object.__setattr__(self, "horizon", int(self.horizon))
        for name in ("discount", "epsilon", "temperature"):
            value = getattr(self, name)
            require(is_real(value), name, f"must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        require(self.horizon >= 1, "horizon", f"must be >= 1, got {self.horizon}")
        require(math.isfinite(self.discount) and 0.0 < self.discount <= 1.0,
               "discount", f"must lie in (0, 1], got {self.discount}")
        require(math.isfinite(self.epsilon) and 0.0 <= self.epsilon <= 1.0,
               "epsilon", f"must lie in [0, 1], got {self.epsilon}")
        require(math.isfinite(self.temperature) and self.temperature > 0.0,
               "temperature", f"must be > 0, got {self.temperature}")
        require(len(self.levels) >= 1, "levels", "must name at least one level")
        require(all(k >= 0 for k in self.levels), "levels", f"must be >= 0, got {list(self.levels)}")
        require(len(set(self.levels)) == len(self.levels), "levels",
               f"must not repeat, got {list(self.levels)}")
        require(len(self.prior) == len(self.levels), "prior",
               f"has {len(self.prior)} entries but levels has {len(self.levels)}")
        check_distribution("prior", np.asarray(self.prior))

    @property
    def max_level(self) -> int:
        return max(self.levels)

    @property
    def safety_level(self) -> float:
        """1 - epsilon: the probability of staying safe the chance constraint asks for
        (Eq. DM_3's constraint; 0.99 in the paper's Eq. AV_chance)."""
        return 1.0 - self.epsilon








def level0_columns_problem(columns: object, state_dim: int) -> str | None:
    """What is wrong with ``columns`` as :meth:`Game.level0_columns` (None: nothing): they
    must be sorted, distinct integer indices into a row of ``state_dim`` numbers, at least one."""
    cols = tuple(columns) if isinstance(columns, (tuple, list)) else None
    if cols is None:
        return f"must be a tuple of column indices, got {columns!r}"
    if not all(is_int(c) for c in cols):
        return f"must be integers, got {cols!r}"
    if not cols or not all(0 <= c < state_dim for c in cols):
        return f"must name at least one column in [0, {state_dim}), got {cols!r}"
    if any(a >= b for a, b in zip(cols, cols[1:])):
        return f"must be sorted and distinct, got {cols!r}"
    return None


def check_distribution(field: str, p: FloatArray, atol: float = 1e-9) -> None:
    """Raise ConfigError unless ``p`` is a finite, non-negative vector summing to 1."""
    require(bool(np.all(np.isfinite(p))), field, "contains NaN or inf")
    require(bool(np.all(p >= 0.0)), field, "has negative entries")
    require(abs(float(p.sum()) - 1.0) <= atol, field, f"must sum to 1, sums to {float(p.sum())!r}")
