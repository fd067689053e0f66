"""The ego's decision with M other agents (Eq. DM_3 with the chance constraint over all agents jointly):

    maximize_Gamma value(Gamma)  s.t.  P( safe w.r.t. every agent at every step 1..N | Gamma ) >= 1 - epsilon.

value and safety are the multilinear forms of the tables F, G of :mod:`chmpc.engine.multi.tables`
(G the exact joint safety, not a sum or union bound of per-agent risks), so the problem is DM_3
on those tables, solved by :func:`chmpc.engine.decision.solve_tables` unchanged: the LP upper
bound, the gap, the masks and the fallbacks carry over. The ego's masked sequences are those
masked in any pair game; the lexicographic fallback reads the joint survival S_1..S_N, and a
game's risk order only with M = 1 (with several agents there is none: value breaks ties).

The result reports, beside the joint safety of Gamma, each agent's P(safe w.r.t. j | Gamma) and
the union bound 1 - sum_j (1 - P_j) built from them, which is never above the joint safety.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import reduce

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.engine.decision import Decision, SolverOptions, fallback_inputs, solve_tables, terminal_table
from chmpc.engine.multi.models import JointModels, PairwiseModels
from chmpc.engine.multi.tables import MultiTables, joint_tables, pairwise_survival, pairwise_tables
from chmpc.engine.solver.fallback import FallbackInputs
from chmpc.engine.solver.multilinear import multilinear


@dataclass(frozen=True)
class MultiDecision:
    """DM_3's solution with M agents: ``decision`` (gamma, value, joint safety, bounds, feasible,
    fallback), ``agent_safety[j-1]`` = P(safe w.r.t. agent j at steps 1..N | gamma), and
    ``union_bound`` = 1 - sum_j (1 - agent_safety[j-1]) <= decision.safety."""

    decision: Decision
    agent_safety: tuple[float, ...]
    union_bound: float

    @property
    def gamma(self) -> FloatArray:
        return self.decision.gamma

    @property
    def action(self) -> int:
        return self.decision.action

    @property
    def value(self) -> float:
        return self.decision.value

    @property
    def safety(self) -> float:
        return self.decision.safety

    def to_dict(self) -> dict:
        return {**self.decision.to_dict(), "agent_safety": list(self.agent_safety),
                "union_bound": self.union_bound}


def ego_available(models: PairwiseModels, state: FloatArray) -> BoolArray | None:
    """The ego sequences available in every pair game at the joint ``state`` (the AND of their
    ``ego_sequences_available`` masks, flat; None: no game masks any); ConfigError when
    together they allow none."""
    n = models.spec.horizon
    masks = [models.pair(j).game.ego_sequences_available(models.game.pair_state(state, j).reshape(-1), n)
             for j in range(1, models.game.n_agents + 1)]
    known = [np.asarray(mk, dtype=bool).reshape(-1) for mk in masks if mk is not None]
    allowed = reduce(np.logical_and, known[1:], known[0]) if known else None
    if allowed is not None and not allowed.any():
        raise ConfigError("allowed", "the pair games' ego_sequences_available masks together allow no "
                                     "ego sequence")
    return allowed


def decide_pairwise(models: PairwiseModels, state: FloatArray, beliefs: Sequence[FloatArray], t: int = 0,
                    options: SolverOptions = SolverOptions()) -> MultiDecision:
    """DM_3 at the joint ``state`` with the pairwise models and one belief per agent over the spec's K."""
    game, spec = models.game, models.spec
    _check_beliefs(beliefs, game.n_agents, len(spec.levels))
    tables = pairwise_tables(models, state, beliefs, t, options.backend)
    pair_rows = [game.pair_state(state, j) for j in range(1, game.n_agents + 1)]
    allowed = ego_available(models, state)
    terminal = None
    if options.terminal:
        ends = [terminal_table(models.pair(j), row, tables.safety.shape) for j, row in enumerate(pair_rows, start=1)]
        ends = [e for e in ends if e is not None]
        terminal = reduce(np.multiply, ends[1:], ends[0]) if ends else None
    if terminal is not None:
        tables = MultiTables(value=tables.value, safety=tables.safety * terminal,
                             agent_safety=tuple(g * terminal for g in tables.agent_safety))

    def inputs() -> FallbackInputs:
        if game.n_agents == 1:  # the two-player engine's inputs, risk order included
            known_inputs = fallback_inputs(models.pair(1), pair_rows[0], beliefs[0], t)
            survival = known_inputs.survival
            risk = known_inputs.risk
        else:
            survival, risk = pairwise_survival(models, state, beliefs, t), None
        if terminal is not None:
            survival = (*survival[:-1], survival[-1] * terminal)
        return FallbackInputs(survival=survival, risk=risk)

    found = solve_tables(tables.value, tables.safety, spec.epsilon, options, allowed, inputs)
    return _with_bounds(found, tables)


def decide_joint(models: JointModels, state: FloatArray, beliefs: Sequence[FloatArray], t: int = 0,
                 options: SolverOptions = SolverOptions()) -> MultiDecision:
    """DM_3 at the joint ``state`` with the joint model (tabular games; time-invariant safe sets)."""
    game, spec = models.game, models.spec
    _check_beliefs(beliefs, game.n_agents, len(spec.levels))
    if options.terminal:
        raise ConfigError("terminal", "a tabular game with several agents states no terminal set")
    walk = joint_tables(game, models.policy, spec.levels, beliefs, state, spec.horizon, spec.discount)
    found = solve_tables(walk.tables.value, walk.tables.safety, spec.epsilon, options, None,
                         lambda: FallbackInputs(survival=walk.survival))
    return _with_bounds(found, walk.tables)


def _with_bounds(found: Decision, tables: MultiTables) -> MultiDecision:
    agent = tuple(multilinear(g, found.gamma) for g in tables.agent_safety)
    return MultiDecision(decision=found, agent_safety=agent, union_bound=1.0 - sum(1.0 - p for p in agent))


def _check_beliefs(beliefs: Sequence[FloatArray], m: int, n_levels: int) -> None:
    if len(beliefs) != m:
        raise ConfigError("beliefs", f"must hold one belief per agent ({m}), got {len(beliefs)}")
    for j, b in enumerate(beliefs, start=1):
        if np.shape(b) != (n_levels,):
            raise ConfigError(f"beliefs[{j}]", f"must have one entry per level ({n_levels}), got shape {np.shape(b)}")
