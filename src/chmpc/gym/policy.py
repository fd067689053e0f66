"""The paper's cognitive-hierarchy controller as a policy for any loop: observation in, action out.

    >>> policy = CHPolicy("merging")
    >>> policy.reset(obs)                 # x_0: the prior over K
    >>> action = policy.act(obs)          # each step: update the belief, solve DM_3, act
    >>> policy.last.projection.position_error, policy.belief
    >>> policy.command(action)            # (acceleration [m/s^2], change lane) for a simulator

An observation is a state row (x1, y1, v1, x2, y2, v2) (ego first), exact or continuous. Each
``act(obs)`` after the first takes in the transition from the previous observation under the
previous action: Eq. Bayesian when it is a model transition, the Gaussian noise model of
:mod:`chmpc.gym.inference` otherwise (never an exception on a finite observation); then it
projects the observation onto the game's lattice (:mod:`chmpc.gym.projection`), solves
Eq. DM_3 there with the receding-horizon agent :class:`chmpc.engine.agent.CHAgent` and
returns the first action. :attr:`CHPolicy.last` says what happened: the projection and its
error, the update and its likelihoods, the belief, the decision.

On a chmpc episode (every observation a model transition) the policy is the campaigns' CH ego
(:class:`chmpc.eval.egos.CHEgo`) step for step: the same belief, the same decisions.

Time and memory, never the numbers: the level-k memo the policy makes keeps every state it has
met, which pays off where states repeat (a chmpc episode stays on the lattice) and not where a
simulator's continuous states rarely do (each projection is a new state): there the memo only
grows, and a decision's bookkeeping with it. ``memo_limit`` starts the policy's own models
afresh once they hold more states (checked before each decision; every number is the same with
any limit, tested). The first decision of a process also loads numba's compiled kernels (about
a second); ``warm_up=True`` pays that in the constructor, once per process and kind of game
(:func:`chmpc.engine.warm.warm_up_once`), instead of in the first timed ``act``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.core.validation import is_int
from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.decision import Decision
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.warm import warm_up_once
from chmpc.gym.inference import BeliefUpdate, ObservationNoise, tolerant_update
from chmpc.gym.loading import ScenarioLike, load, models_for
from chmpc.gym.projection import Projection, project_state
from chmpc.scenarios import Scenario
from chmpc.scenarios.rss import SafeDistance
from chmpc.scenarios.conflicts import PathConflict, clear_of_conflicts
from chmpc.scenarios.traffic import clear_of_crossing, clear_of_traffic


@dataclass(frozen=True, eq=False)
class PolicyStep:
    """One step of the policy: ``t``; the ``projection`` of the observation (the state decided
    at, and the error); the belief ``update`` that took the observation in (None at the
    first step after ``reset``); the ``belief`` decided with; the ``decision`` (Eq. DM_3) and
    the ``action`` applied; ``clear``: with traffic given, which ego sequences kept clear of
    it through the horizon (None: no traffic given)."""

    t: int
    projection: Projection
    update: BeliefUpdate | None
    belief: FloatArray
    decision: Decision
    action: int
    clear: BoolArray | None = None

    def as_info(self) -> dict[str, Any]:
        """Plain values for a log: t, action, belief, update mode, position / speed error,
        whether the decision met the chance constraint."""
        return {"t": self.t, "action": self.action, "belief": self.belief.copy(),
                "update": None if self.update is None else self.update.mode,
                "position_error": self.projection.position_error, "speed_error": self.projection.speed_error,
                "feasible": bool(self.decision.feasible),
                "clear_sequences": None if self.clear is None else int(self.clear.sum())}


class CHPolicy:
    """The CH controller of a scenario (module docstring).

    ``scenario``: a registered name, a TOML path or a loaded Scenario (``overrides`` merged
    over its tables); ``models``: level-k models to share (``LevelKModels(sc.game, sc.spec)``
    of the Scenario passed); ``options``: the agent's (argmax or a draw from gamma_0, the
    likelihood floor, the solver's); ``noise``: the observation noise model; ``levels``: the
    candidate levels K (the scenario's by default, with its prior; uniform over others);
    ``memo_limit``: the most states the policy's own models keep before it starts them afresh
    (None: no limit; not with ``models``, which are the caller's to share); ``warm_up``: load
    the compiled kernels now (module docstring).
    """

    def __init__(self, scenario: ScenarioLike, *, overrides: Mapping[str, Any] | None = None,
                 models: LevelKModels | None = None, options: AgentOptions = AgentOptions(),
                 noise: ObservationNoise = ObservationNoise(), levels: tuple[int, ...] | None = None,
                 memo_limit: int | None = None, warm_up: bool = True) -> None:
        self.scenario: Scenario = load(scenario, overrides)
        if memo_limit is not None:
            if models is not None:
                raise ConfigError("memo_limit", "applies to the models the policy makes; with models= given, "
                                                "pass memo_limit=None")
            if not (is_int(memo_limit) and memo_limit >= 1):
                raise ConfigError("memo_limit", f"must be a positive integer or None, got {memo_limit!r}")
        self.memo_limit = None if memo_limit is None else int(memo_limit)
        self.models = models_for(self.scenario, models)
        if not isinstance(options, AgentOptions):
            raise TypeError(f"options must be AgentOptions, got {type(options).__name__}")
        if not isinstance(noise, ObservationNoise):
            raise TypeError(f"noise must be ObservationNoise, got {type(noise).__name__}")
        self.noise = noise
        self.agent = CHAgent(self.models, options, levels=levels)
        self.last: PolicyStep | None = None
        self._started = False
        #: Wall seconds the constructor spent loading compiled kernels (0.0: none to load).
        self.warm_up_seconds = warm_up_once(self.scenario.game, self.scenario.spec, self.scenario.x0) if warm_up else 0.0

    @property
    def levels(self) -> tuple[int, ...]:
        return self.agent.levels

    @property
    def belief(self) -> FloatArray:
        """The current belief over :attr:`levels` (a copy)."""
        return self.agent.belief.copy()

    def command(self, action: int) -> tuple[float, bool]:
        """What an action means for a simulator: (the ego's acceleration [m/s^2], whether it
        changes lane), held for one step of ``dt`` s (:class:`chmpc.scenarios.vehicle.ActionSet`)."""
        actions = self.scenario.game.cars[0].actions
        if not (is_int(action) and 0 <= int(action) < actions.n):
            raise ConfigError("action", f"must be an integer in 0..{actions.n - 1}, got {action!r}")
        return actions.accelerations[int(action)], actions.lane_change[int(action)]

    def reset(self, obs: object, belief: FloatArray | None = None) -> Projection:
        """Start an episode at ``obs`` with the prior (or ``belief``); returns its projection."""
        projection = project_state(self.scenario, obs)
        self.agent.reset(projection.state, 0, belief)
        self.last = None
        self._started = True
        return projection

    def act(self, obs: object, rng: np.random.Generator | None = None, traffic: object = None,
            keep: SafeDistance | None = None, crossing: object = None,
            conflicts: list[PathConflict] | tuple[PathConflict, ...] | None = None) -> int:
        """The action at ``obs``; call once per step (``rng``: for ``options.act == "sample"``).
        ``traffic``: rows (x, y, v, a) of cars outside the game, in its frame, kept clear of
        as predicted by :func:`chmpc.scenarios.traffic.clear_of_traffic` (driving games);
        ``keep``: with them, RSS's safe distance behind each car ahead as well; ``crossing``:
        rows of cars crossing the ego's path, kept clear of by
        :func:`chmpc.scenarios.traffic.clear_of_crossing`; ``conflicts``: cars on paths of their
        own with their conflict sets along the ego's route, kept clear of by
        :func:`chmpc.scenarios.conflicts.clear_of_conflicts`."""
        if not self._started:
            raise RuntimeError("call reset(obs) before act(obs)")
        projection = project_state(self.scenario, obs)
        update = None
        belief = self.agent.belief
        if self.last is not None:
            update = tolerant_update(self.models, self.agent.belief, self.last.projection.state, self.last.action,
                                     projection.observed, self.noise, self.agent.options.likelihood_floor,
                                     self.levels)
            belief = update.belief
        t = 0 if self.last is None else self.last.t + 1
        self._bound_memo()
        self.agent.reset(projection.state, t, belief)
        clear = self._clear(projection.state, traffic, keep, crossing, conflicts)
        action = self.agent.act(rng, clear)
        decision = self.agent.last_decision
        assert decision is not None  # act() decided
        self.last = PolicyStep(t, projection, update, self.agent.belief.copy(), decision, action,
                               None if clear is None else clear[-1])
        return action

    def _clear(self, state: FloatArray, traffic: object, keep: SafeDistance | None, crossing: object,
               conflicts: list[PathConflict] | tuple[PathConflict, ...] | None) -> BoolArray | None:
        """The guard's table (N, |U^1|^N): clear of the traffic, the crossing cars and the
        conflicts (None: none given)."""
        game, n = self.scenario.game, self.models.spec.horizon
        tables = ([] if traffic is None else [clear_of_traffic(game, state, n, traffic, keep=keep)]) + \
                 ([] if crossing is None else [clear_of_crossing(game, state, n, crossing)]) + \
                 ([] if conflicts is None else [clear_of_conflicts(game, state, n, list(conflicts))])
        return None if not tables else np.logical_and.reduce(tables)

    def _bound_memo(self) -> None:
        """Fresh models once the policy's own hold more than ``memo_limit`` states."""
        if self.memo_limit is not None and self.models.graph.n_states > self.memo_limit:
            self.models = self.agent.models = LevelKModels(self.scenario.game, self.scenario.spec)
