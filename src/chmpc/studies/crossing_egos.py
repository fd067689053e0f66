"""The ego controllers of the crossing with several human cars, beside the paper's CH ego.

Every ego but ``maximin`` and ``level0`` decides by Eq. DM_3 with the chance constraint over all
humans jointly (:func:`chmpc.engine.multi.decide_pairwise`) on pairwise models, one belief b^j per
human; they differ only in those beliefs (:data:`CROSSING_EGOS`):

- ``ch``: the paper's controller: b^j starts at the file's prior over K and follows Eq. Bayesian
  from human j's own moves (:func:`chmpc.engine.multi.update_beliefs_pairwise`);
- ``oracle``: every human's true level known: b^j one-hot on sigma^j, never updated. A car
  outside the model set (``idm``, :func:`chmpc.scenarios.crossing.idm_action`) has no level to
  know, so the oracle is undefined against any mix that can hold one: it is refused
  (ConfigError naming ``egos``), not replaced by CH for that car, which would report a learning
  ego under the oracle's name;
- ``levelk-1``, ``levelk-2`` (any ``levelk-k``, k >= 1): the level-k rule of Section III-A
  applied to every human: the ego assumes each human is level k-1, b^j one-hot on k-1 for
  every j, never updated (it answers level-(k-1) pair models of every human at once, under
  the joint constraint: not a level-k policy of the joint game);
- ``maximin``: Eq. DM_maximin with every human an adversary jointly: the ego sequence of largest
  worst case over every human's every open-loop sequence, safe against all of them (the hard
  constraint held robustly; when no sequence is, the one safe against the most joint sequences,
  then the best worst case, counted as an infeasible decision), no belief: the two-player
  :class:`~chmpc.engine.baselines.MaximinAgent`'s rule, computed exactly from the pair tables
  (:func:`chmpc.engine.multi.decide_maximin`);
- ``level0``: the ego's level-0 policy with every human frozen (below);
- ``ch-terminal``, ``oracle-terminal``: ``ch`` and ``oracle`` with the terminal set on the
  horizon's last state (``SolverOptions(terminal=True)``: the two-player ``ch-terminal``'s
  condition held with respect to every human at once, the product of the pairs' terminal
  tables; at the crossing: past every human's road by the separation, or able to stop the
  separation before the nearest one).

**The models a fixed-belief ego decides on.** The beliefs are over the K of a
:class:`~chmpc.engine.multi.PairwiseModels`. When every level the ego needs is in the K of the
models it is given (the humans' and CH's: the file's K = {1, 2}), it decides on those very
models with its one-hot beliefs; otherwise (``levelk-1``: level 0 is outside {1, 2}) on
pairwise models of the same game over K' = K united with the needed levels, the same
horizon, discount, epsilon and temperature (their spec's prior, uniform over K', is not read:
the beliefs are passed to every decision). A one-hot belief over a larger K is the point mass
itself: the prediction drops every level of zero belief
(:func:`chmpc.engine.prediction.entries.initial_entries`), so the tables are those of K = {k}.

**Level 0 composes with several humans.** A pair game's level-0 ego (:mod:`chmpc.scenarios.base`)
plays the first action of the best own sequence s against the human frozen at its position
(speed 0), with value V^0_j(s) = sum_tau lambda^tau (x^0_{tau+1} - P 1[masked] - C 1[charged with
frozen j]). Against every human frozen the crossing's ego reward charges C once per human
(:mod:`chmpc.scenarios.crossing`), so the joint level-0 value is exactly

    V^0(s) = sum_j V^0_j(s) - (M - 1) V_own(s),        V_own(s) = sum_tau lambda^tau (x^0_{tau+1} - P 1[masked]),

the same decomposition as the pairwise tables' F. The ego plays the first action of the best s,
ties broken by the pair game's level-0 rule. With M = 1 it is the pair game's pi^{1,0}.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.multigame import MultiSpec
from chmpc.engine.decision import SolverOptions
from chmpc.engine.multi import (
    MaximinDecision,
    MultiDecision,
    PairwiseModels,
    decide_maximin,
    decide_pairwise,
    update_beliefs_pairwise,
)
from chmpc.scenarios.crossing import IDM, HumanKind
from chmpc.scenarios.paired import PairedGame

#: The crossing's egos: name -> what it is (module docstring). ``levelk-k`` for any k >= 1 is accepted.
CROSSING_EGOS: dict[str, str] = {
    "ch": "the paper's controller, one Bayesian belief per human",
    "oracle": "every human's true level known (beliefs one-hot on them, fixed)",
    "levelk-1": "every human assumed level 0 (beliefs one-hot on 0, fixed)",
    "levelk-2": "every human assumed level 1 (beliefs one-hot on 1, fixed)",
    "maximin": "the worst case over every human's sequences jointly (Eq. DM_maximin), no belief",
    "level0": "the level-0 policy with every human frozen",
    "ch-terminal": "ch with the terminal set with respect to every human on the horizon's last state",
    "oracle-terminal": "the oracle with the terminal set with respect to every human",
}

#: The suffix of an ego that decides with the terminal set (``SolverOptions.terminal``).
TERMINAL_SUFFIX = "-terminal"


@dataclass(frozen=True)
class Level0Decision:
    """The level-0 ego's choice: the first action of the best sequence and its value V^0."""

    action: int
    value: float


class CrossingEgo(Protocol):
    """What the closed loop asks of an ego: its name, its beliefs (one per human; () for an
    ego without any), a decision at (x, t) and the observation of a step."""

    name: str

    @property
    def beliefs(self) -> tuple[FloatArray, ...]: ...

    def decide(self, state: FloatArray, t: int) -> MultiDecision | MaximinDecision | Level0Decision: ...

    def observe(self, state: FloatArray, ego_action: int, next_state: FloatArray) -> None: ...


class BeliefEgo:
    """DM_3 on pairwise models with one belief per human, updated by Eq. Bayesian if ``learn``."""

    def __init__(self, name: str, models: PairwiseModels, beliefs: tuple[FloatArray, ...], learn: bool,
                 options: SolverOptions = SolverOptions()) -> None:
        self.name = name
        self.models = models
        self._beliefs = tuple(np.asarray(b, dtype=np.float64) for b in beliefs)
        self.learn = learn
        self.options = options

    @property
    def beliefs(self) -> tuple[FloatArray, ...]:
        return self._beliefs

    def decide(self, state: FloatArray, t: int) -> MultiDecision:
        return decide_pairwise(self.models, state, self._beliefs, t, self.options)

    def observe(self, state: FloatArray, ego_action: int, next_state: FloatArray) -> None:
        if self.learn:
            self._beliefs = update_beliefs_pairwise(self.models, self._beliefs, state, ego_action, next_state)


class Level0Ego:
    """The ego's level-0 policy with every human frozen (module docstring)."""

    name = "level0"

    def __init__(self, game: PairedGame, spec: MultiSpec) -> None:
        self.game = game
        self.spec = spec

    @property
    def beliefs(self) -> tuple[FloatArray, ...]:
        return ()

    def values(self, state: FloatArray) -> FloatArray:
        """V^0(s) of every ego sequence s (lexicographic, u_0 most significant), shape (|U^0|^N,)."""
        game, m = self.game, self.game.n_agents
        pairs = np.stack([game.pair_state(state, j) for j in range(1, m + 1)])
        total = game.pair.level0_sequence_values(1, pairs).sum(axis=0)
        if m > 1:
            total = total - (m - 1) * game.own_return(state, self.spec.horizon, self.spec.discount).reshape(-1)
        return total

    def decide(self, state: FloatArray, t: int) -> Level0Decision:
        total = self.values(state)
        best = int(self.game.pair.level0_pick(1, total)[0])
        return Level0Decision(int(self.game.pair.first_actions(1, best)), float(total[best]))

    def observe(self, state: FloatArray, ego_action: int, next_state: FloatArray) -> None:
        pass


class MaximinEgo:
    """Eq. DM_maximin against every human jointly (module docstring); keeps no belief."""

    name = "maximin"

    def __init__(self, models: PairwiseModels) -> None:
        self.models = models

    @property
    def beliefs(self) -> tuple[FloatArray, ...]:
        return ()

    def decide(self, state: FloatArray, t: int) -> MaximinDecision:
        return decide_maximin(self.models, state, t)

    def observe(self, state: FloatArray, ego_action: int, next_state: FloatArray) -> None:
        pass


def infeasible(decision: MultiDecision | MaximinDecision | Level0Decision) -> bool:
    """Whether a decision met its constraint by no rule: DM_3's chance constraint (CH and the
    fixed-belief egos) or the maximin's robust safety; the level-0 ego states none."""
    if isinstance(decision, MultiDecision):
        return not decision.decision.feasible
    return isinstance(decision, MaximinDecision) and not decision.feasible


def levelk_of(name: str) -> int | None:
    """k of a ``levelk-k`` name (k >= 1), else None."""
    if not name.startswith("levelk-"):
        return None
    tail = name[len("levelk-"):]
    if not tail.isdigit() or int(tail) < 1:
        raise ConfigError("egos", f"a fixed level-k ego is levelk-K with K >= 1, got {name!r}")
    return int(tail)


def check_ego(name: str) -> str:
    """``name`` if it is a crossing ego (ConfigError naming ``egos`` otherwise)."""
    if name in CROSSING_EGOS or levelk_of(name) is not None:
        return name
    raise ConfigError("egos", f"unknown crossing ego {name!r}; expected one of {list(CROSSING_EGOS)} "
                              "(or levelk-K, K >= 1)")


def models_over(models: PairwiseModels, levels: set[int], cache: dict[tuple[int, ...], PairwiseModels]
                ) -> PairwiseModels:
    """``models`` if its K holds ``levels``; else pairwise models of its game over K united with
    ``levels`` (module docstring), made once per K' in ``cache``."""
    spec = models.spec
    if levels <= set(spec.levels):
        return models
    k = tuple(sorted(set(spec.levels) | levels))
    if k not in cache:
        uniform = tuple(1.0 / len(k) for _ in k)
        wider = MultiSpec(horizon=spec.horizon, discount=spec.discount, epsilon=spec.epsilon, levels=k,
                          priors=(uniform,) * spec.n_agents, temperature=spec.temperature)
        cache[k] = PairwiseModels(models.game, wider)
    return cache[k]


def one_hot(levels: tuple[int, ...], level: int) -> FloatArray:
    """The point mass on ``level`` over ``levels``."""
    out = np.zeros(len(levels))
    out[levels.index(int(level))] = 1.0
    return out


def make_crossing_ego(name: str, models: PairwiseModels, true_levels: tuple[HumanKind, ...],
                      options: SolverOptions = SolverOptions(),
                      cache: dict[tuple[int, ...], PairwiseModels] | None = None) -> CrossingEgo:
    """The named ego on ``models`` (the humans' and CH's pairwise models, the file's K and prior).

    ``true_levels``: every human's level or ``"idm"`` (only the oracle reads them, and refuses
    ``"idm"``: ConfigError naming ``egos``); ``cache``: the wider
    models of fixed-belief egos by K', kept across episodes by the caller (a fresh dict if None).
    """
    check_ego(name)
    label = name
    if name.endswith(TERMINAL_SUFFIX):
        name, options = name[: -len(TERMINAL_SUFFIX)], replace(options, terminal=True)
    game = models.game
    if len(true_levels) != game.n_agents:
        raise ConfigError("levels", f"must hold one level per human ({game.n_agents}), got {true_levels!r}")
    if name == "ch":
        return BeliefEgo(label, models, tuple(np.asarray(p) for p in models.spec.priors), True, options)
    if name == "level0":
        if not isinstance(game, PairedGame):
            raise ConfigError("egos", "the level0 ego is stated for the driving games with several humans only")
        return Level0Ego(game, models.spec)
    if name == "maximin":
        return MaximinEgo(models)
    k = levelk_of(name)
    if k is None and IDM in true_levels:
        raise ConfigError("egos", f"the oracle is undefined against a human outside the model set "
                                  f"({IDM!r} in {'-'.join(map(str, true_levels))}): it has no level to know")
    assumed = tuple(int(v) for v in true_levels) if k is None else (k - 1,) * game.n_agents
    used = models_over(models, set(assumed), {} if cache is None else cache)
    beliefs = tuple(one_hot(used.spec.levels, level) for level in assumed)
    return BeliefEgo(label, used, beliefs, False, options)
