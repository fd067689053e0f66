"""Ego controllers the cognitive-hierarchy agent is compared against, on the same engine.

- :func:`oracle_agent`: DM_3 with the environment's true level known (belief fixed on it);
- :func:`levelk_agent`: a fixed level-k ego, DM_3 against a level-(k-1) environment only
  (the "level-k thinking" rule of Section III-A);
- :class:`MaximinAgent`: the worst-case decision of Eq. DM_maximin, the environment an adversary;
- :class:`Level0Agent`: the game's own level-0 policy pi^{1,0} (for driving: the other car as a
  stationary obstacle).

All follow the agent protocol of :class:`chmpc.engine.agent.CHAgent` (reset, decide, act, observe).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.core.game import FloatArray
from chmpc.engine.levelk import LevelKModels


def oracle_agent(models: LevelKModels, true_level: int, options: AgentOptions = AgentOptions()) -> CHAgent:
    """The CH decision with the environment's level known: K = {true_level}, no learning."""
    return CHAgent(models, options, belief=np.array([1.0]), levels=(int(true_level),), learn=False)


def levelk_agent(models: LevelKModels, k: int, options: AgentOptions = AgentOptions()) -> CHAgent:
    """A level-k ego: it answers a level-(k-1) environment, whatever the environment really is."""
    if k < 1:
        raise ValueError(f"a level-k ego needs k >= 1, got {k}")
    return CHAgent(models, options, belief=np.array([1.0]), levels=(int(k) - 1,), learn=False)


@dataclass(frozen=True)
class PlanDecision:
    """A baseline's decision in the fields a trace records; None where the baseline has no such number.

    gamma: (rows, |U^1|); value and safety: the baseline's own assessment (for maximin the
    worst-case value and whether the plan is safe against every environment sequence).
    """

    gamma: FloatArray
    value: float | None
    safety: float | None
    upper_bound: float | None
    feasible: bool | None

    @property
    def action(self) -> int:
        return int(np.argmax(self.gamma[0]))


class _FixedRuleAgent:
    """Shared plumbing: state and time bookkeeping, no belief learning."""

    def __init__(self, models: LevelKModels) -> None:
        self.models = models
        self.levels = models.spec.levels
        self.belief = np.asarray(models.spec.prior, dtype=np.float64)
        self.state: FloatArray | None = None
        self.t = 0
        self.last_decision: PlanDecision | None = None

    def reset(self, state: FloatArray, t: int = 0, belief: FloatArray | None = None) -> None:
        self.state = np.asarray(state, dtype=np.float64).ravel()
        self.t = int(t)
        if belief is not None:
            self.belief = np.asarray(belief, dtype=np.float64)
        self.last_decision = None

    def act(self, rng: np.random.Generator | None = None) -> int:
        return (self.last_decision or self.decide()).action

    def observe(self, ego_action: int, next_state: FloatArray) -> None:
        self.state = np.asarray(next_state, dtype=np.float64).ravel()
        self.t += 1
        self.last_decision = None

    def decide(self) -> PlanDecision:  # pragma: no cover - overridden
        raise NotImplementedError


class Level0Agent(_FixedRuleAgent):
    """Plays the most likely action of the game's level-0 policy pi^{1,0}(x)."""

    def decide(self) -> PlanDecision:
        if self.state is None:
            raise RuntimeError("call reset(state) before decide()")
        ids = self.models.graph.intern(self.state[None, :])
        pi = self.models.graph.level0(1, ids)
        self.last_decision = PlanDecision(gamma=pi.copy(), value=None, safety=None,
                                          upper_bound=None, feasible=None)
        return self.last_decision


class MaximinAgent(_FixedRuleAgent):
    """Eq. DM_maximin: max over ego sequences of the min over environment sequences of
    sum_tau lambda^tau R^1, among the ego sequences that stay safe against every environment
    sequence (the hard constraint, Eq. constraint_1, held robustly). When no ego sequence is
    robustly safe, the one safe against the most environment sequences is chosen (then the
    best worst-case value), and feasible is False. Only the ego's available sequences
    (:meth:`chmpc.core.game.Game.ego_sequences_available`) take part."""

    def decide(self) -> PlanDecision:
        if self.state is None:
            raise RuntimeError("call reset(state) before decide()")
        value, safe = open_loop_tables(self.models, self.state, self.t)
        n, a1 = self.models.spec.horizon, self.models.graph.n_actions[0]
        available = self.models.game.ego_sequences_available(self.state, n)
        ok = np.ones(len(value), dtype=np.bool_) if available is None else np.asarray(available).reshape(-1)
        worst = value.min(axis=1)
        safe_count = safe.sum(axis=1)
        best, robust = maximin_choice(worst, safe_count, safe.shape[1], ok)
        gamma = np.zeros((n, a1))
        gamma[np.arange(n), np.unravel_index(best, (a1,) * n)] = 1.0
        self.last_decision = PlanDecision(gamma=gamma, value=float(worst[best]),
                                          safety=float(robust[best]), upper_bound=None,
                                          feasible=bool(robust.any()))
        return self.last_decision


def maximin_choice(worst: FloatArray, safe_count: np.ndarray, total: int, ok: np.ndarray) -> tuple[int, np.ndarray]:
    """The maximin rule on per-ego-sequence numbers: ``worst`` the worst-case value, ``safe_count``
    the environment sequences (of ``total``) it is safe against, ``ok`` the available ego
    sequences. The robust sequences are the available ones safe against all ``total``; the best
    is the robust one of largest worst case, or, when none is robust, the available one safe
    against the most environment sequences, then of the largest worst case (ties: the first in
    order). Returns (its index, the robust mask)."""
    robust = (safe_count == total) & ok
    if robust.any():
        return int(np.flatnonzero(robust)[np.argmax(worst[robust])]), robust
    candidates = np.flatnonzero(ok)
    return int(candidates[np.lexsort((-worst[candidates], -safe_count[candidates]))[0]]), robust


def open_loop_tables(models: LevelKModels, state: FloatArray, t: int = 0) -> tuple[FloatArray, np.ndarray]:
    """For every pair of open-loop sequences (ego s1, environment s2), the discounted reward
    sum_tau lambda^tau R^1 and whether x_{tau+1} stays safe for all tau: arrays of shape
    (|U^1|^N, |U^2|^N), ego sequences in row-major order of (u_0..u_{N-1})."""
    graph = models.graph
    a1, a2 = graph.n_actions
    n = models.spec.horizon
    lam = models.spec.discount
    ids = graph.intern(np.asarray(state, dtype=np.float64).reshape(1, -1)).reshape(1, 1)
    value = np.zeros((1, 1))
    safe = np.ones((1, 1), dtype=bool)
    for tau in range(n):
        flat = ids.ravel()
        nxt = graph.successors(flat).reshape(*ids.shape, a1, a2)
        rew = graph.rewards(1, flat).reshape(*ids.shape, a1, a2)
        ok = graph.step_safe(flat, t + tau).reshape(*ids.shape, a1, a2)
        # (ego prefix, env prefix, u1, u2) -> (ego prefix * a1 + u1, env prefix * a2 + u2)
        order = (0, 2, 1, 3)
        shape = (ids.shape[0] * a1, ids.shape[1] * a2)
        value = (value[:, :, None, None] + lam**tau * rew).transpose(order).reshape(shape)
        safe = (safe[:, :, None, None] & ok).transpose(order).reshape(shape)
        ids = nxt.transpose(order).reshape(shape)
    return value, safe
