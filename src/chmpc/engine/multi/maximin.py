"""The maximin ego with M other agents: Eq. DM_maximin with every agent an adversary, jointly.

The two-player rule (:class:`chmpc.engine.baselines.MaximinAgent`) maximises over the ego's
sequences s the minimum over the environment's open-loop sequences of sum_tau lambda^tau R^1,
among the ego sequences safe against every environment sequence. With M agents the environment
sequence is the joint one (s_1, .., s_M), every agent's every action sequence, and the joint
value and safety are

    W(s; s_1..s_M)    = sum_tau lambda^tau R^ego(x_tau, u_tau) = sum_j V_j(s, s_j) - (M - 1) V_own(s),
    safe(s; s_1..s_M) = AND_j safe_j(s, s_j),

V_j, safe_j pair game j's open-loop tables (:func:`chmpc.engine.baselines.open_loop_tables`),
V_own the ego's own return (:meth:`chmpc.core.multigame.MultiGame.own_return`). Why: given s and
s_j, agent j's block moves by (x^0, x^j, u^0, u^j) alone, so (s, s_j) fixes pair j's trajectory;
R^ego = r^own + sum_j r^{ego,j} with pair game j's R^1 = r^own + r^{ego,j} (the decomposition of
:mod:`chmpc.core.multigame`, checked by ``reward_decomposition_error``); and the joint safe set
is the intersection of the pair safe sets. Over the product set of the agents' sequences then

    min_{s_1..s_M} W(s; .)            = sum_j min_{s_j} V_j(s, s_j) - (M - 1) V_own(s)
                                        (a sum of terms each in one s_j: its minimum is the sum of minima),
    safe for every (s_1..s_M)         <=> for every j, safe_j(s, s_j) for every s_j
                                        (=>: any s_j extends to a joint sequence),
    #{(s_1..s_M) : safe(s; .)}        = prod_j #{s_j : safe_j(s, s_j)},

so the decision needs the M pair tables only (linear in M), not the prod_j |U^j|^N joint
sequences. The choice is the two-player one (:func:`chmpc.engine.baselines.maximin_choice`) on
these numbers: the robust sequence of largest worst case; when no available ego sequence is safe
against every joint sequence, the one safe against the most joint sequences, then of the largest
worst case, reported infeasible. The ego's available sequences are those available in every pair
game. The tests check all three identities against enumeration of the joint sequences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.engine.baselines import maximin_choice, open_loop_tables
from chmpc.engine.multi.decision import ego_available
from chmpc.engine.multi.models import PairwiseModels


@dataclass(frozen=True)
class MaximinTables:
    """Per ego sequence s (flat, u_0 most significant): ``worst`` = min over joint sequences of
    W(s; .), ``safe_count`` = the joint sequences it is safe against (of ``total``), ``available``
    = available in every pair game."""

    worst: FloatArray
    safe_count: np.ndarray
    total: int
    available: np.ndarray


@dataclass(frozen=True)
class MaximinDecision:
    """The maximin ego's choice: the ego sequence (flat index), its first action, its worst-case
    value, how many of the ``total`` joint sequences it is safe against, whether that is all of
    them (``robust``) and whether any available sequence was robust (``feasible``)."""

    sequence: int
    action: int
    value: float
    safe_count: int
    total: int
    robust: bool
    feasible: bool


#: The most joint sequences counted exactly (int64).
MAX_JOINT_SEQUENCES = 2**62


def maximin_tables(models: PairwiseModels, state: FloatArray, t: int = 0) -> MaximinTables:
    """The worst case, the safe counts and the availability of every ego sequence from the pair
    tables (module docstring)."""
    game, spec = models.game, models.spec
    m, n = game.n_agents, spec.horizon
    pairs = [open_loop_tables(models.pair(j), game.pair_state(state, j), t) for j in range(1, m + 1)]
    total = 1
    for value, _ in pairs:
        total *= value.shape[1]
    if total >= MAX_JOINT_SEQUENCES:
        raise ConfigError("horizon", f"{total} joint sequences of the other agents: too many to count exactly")
    worst = reduce(np.add, (v.min(axis=1) for v, _ in pairs))
    if m > 1:  # the own term is in every V_j: keep one copy
        worst = worst - (m - 1) * game.own_return(state, n, spec.discount).reshape(-1)
    safe_count = reduce(np.multiply, (safe.sum(axis=1).astype(np.int64) for _, safe in pairs))
    allowed = ego_available(models, state)
    available = np.ones(len(worst), dtype=np.bool_) if allowed is None else allowed
    return MaximinTables(worst=worst, safe_count=safe_count, total=total, available=available)


def decide_maximin(models: PairwiseModels, state: FloatArray, t: int = 0) -> MaximinDecision:
    """Eq. DM_maximin against every agent jointly at the joint ``state`` (module docstring)."""
    tables = maximin_tables(models, state, t)
    best, robust = maximin_choice(tables.worst, tables.safe_count, tables.total, tables.available)
    a0, n = models.pair(1).graph.n_actions[0], models.spec.horizon
    return MaximinDecision(sequence=best, action=int(best // a0 ** (n - 1)), value=float(tables.worst[best]),
                           safe_count=int(tables.safe_count[best]), total=tables.total,
                           robust=bool(robust[best]), feasible=bool(robust.any()))
