"""The crossing with several human cars as a Gymnasium environment: ``chmpc/Crossing-v0``.

    >>> import gymnasium as gym, chmpc.gym
    >>> env = gym.make("chmpc/Crossing-v0", humans=(1, 2, "idm"), belief=True)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(info["action_mask"].argmax())

The game is :mod:`chmpc.scenarios.crossing` (the ego crossing one road, M = 1..4 human cars
on the other, one lane, front to back): ``config`` a crossing file (the packaged one by
default) with ``overrides``, with as many humans as ``humans`` lists
(:func:`chmpc.scenarios.crossing.config_with_cars`).

- **Start** (``start``, or ``reset(options={"start": ...})``): ``"sample"`` (the default) draws
  the joint start from :class:`~chmpc.scenarios.crossing.CrossingStarts` with the
  environment's generator; ``"default"`` is the file's start; a state row is checked as a start
  is (on the roads, the ego safe with every human, the humans apart).
- **Action**: ``Discrete(|U^ego|)``, the ego's action index (an acceleration).
- **Humans**: one per car, each a level k (the pairwise level-k human of its pair game with the
  ego, the models the CH ego predicts with) or ``"idm"`` (the intersection's IDM human on its
  pair state), given as a sequence or as ``"1,2,idm"``. They act after the ego, in the order
  j = 1..M, the level-k ones drawing from their policies with the environment's generator,
  every action then limited by the rule that keeps the humans apart
  (:func:`~chmpc.scenarios.crossing.follow_action`), as in :func:`chmpc.studies.crossing.run_mix`.
- **Observation**: the joint state row (x, y, v of the ego, then of each human), float64, in a
  box bounding each car as the two-player intersection's environment bounds it (its road, the
  distance it can cover in an episode, its speeds: :func:`chmpc.gym.bounds.car_bounds`).
- **Reward**: the ego's reward of the joint game, R^ego(x, u) = x^0' - P 1[masked] - C (the
  humans the step is unsafe with) (:meth:`~chmpc.scenarios.crossing.CrossingGame.joint_ego_reward`).
- **terminated**: every car past the conflict point, or a car off the modelled road
  (:func:`~chmpc.scenarios.crossing.crossing_done`), or the ego unsafe with some human along
  the step (``terminate_on_collision=False`` drives on). **truncated**: the file's
  ``episode.steps`` steps taken.
- **info** (at reset and every step): ``t``; ``collision`` (the ego with any human, this step);
  ``unsafe_with`` (the humans j it was unsafe with); ``human_collisions`` (the pairs (i, j) of
  humans closer than the separation during the step: counted, never hidden); ``task_done``
  (the ego past the conflict point by the separation); ``action_mask`` (int8, the ego's
  available actions at the new state); ``human_actions`` and ``drawn_actions`` (after and
  before the humans' keeping-apart rule; None at reset); with ``belief=True``, ``belief``
  ((M, |K|): one belief per human, Eq. Bayesian from the file's prior on each human's own
  moves, :func:`chmpc.engine.multi.update_beliefs_pairwise`, what the CH ego holds) and
  ``levels``.
- **render**: ``render_mode="rgb_array"``, every car on the intersection's road drawer, the
  humans in the colours of the crossing's figures.

The same seed and actions give the same episode bit for bit; driven by the CH ego from the
file's start with ``reset(seed=s)``, it is :func:`~chmpc.studies.crossing.run_mix` with seed s
step for step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.validation import is_int
from chmpc.engine.multi import PairwiseModels, prior_beliefs, update_beliefs_pairwise
from chmpc.gym.bounds import car_bounds
from chmpc.gym.loading import parse_start
from chmpc.scenarios.crossing import (
    IDM,
    CrossingConfig,
    CrossingStarts,
    HumanKind,
    check_kinds,
    config_with_cars,
    crossing_done,
    crossing_spec,
    human_actions,
    load_crossing,
    make,
    step_checks,
)



def parse_humans(humans: str | Sequence[HumanKind]) -> tuple[HumanKind, ...]:
    """``"1,2,idm"`` or a sequence as one kind per car (a level >= 0 or ``"idm"``); ConfigError
    naming ``humans``."""
    parts = humans.split(",") if isinstance(humans, str) else list(humans)
    kinds: list[HumanKind] = []
    for part in parts:
        text = str(part).strip()
        if isinstance(part, str) and text.isdigit():
            kinds.append(int(text))
        elif text == IDM or is_int(part):
            kinds.append(IDM if text == IDM else int(part))
        else:
            raise ConfigError("humans", f"each car is a level >= 0 or {IDM!r}, got {part!r} in {humans!r}")
    try:
        return check_kinds(tuple(kinds), len(kinds))
    except ConfigError as err:
        raise ConfigError("humans", err.problem) from None


class CrossingEnv(gymnasium.Env):
    """The crossing with M human cars as a Gymnasium environment (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0}

    def __init__(self, config: str | Path | CrossingConfig | None = None, *,
                 humans: str | Sequence[HumanKind] = (1, 2), start: str | Sequence[float] = "sample",
                 belief: bool = False, terminate_on_collision: bool = True,
                 overrides: Mapping[str, Any] | None = None, models: PairwiseModels | None = None,
                 render_mode: str | None = None) -> None:
        self.kinds = parse_humans(humans)
        if isinstance(config, CrossingConfig):
            if overrides:
                raise ConfigError("overrides", "apply to a crossing file, not to a loaded CrossingConfig")
            base, path = config, None
        else:
            path = config
            base = load_crossing(path, overrides)
        try:
            self.config = config_with_cars(base, len(self.kinds), path, overrides)
        except ConfigError as err:
            raise ConfigError("humans", f"{len(self.kinds)} cars: {err.problem}") from None
        self.game, self.default_start = make(self.config)
        if models is not None and (models.game.n_agents != self.game.n_agents):
            raise ConfigError("models", f"are for {models.game.n_agents} humans, the environment has {self.game.n_agents}")
        self.models = models or PairwiseModels(self.game, crossing_spec(self.config))
        for name, flag in (("belief", belief), ("terminate_on_collision", terminate_on_collision)):
            if not isinstance(flag, bool):
                raise ConfigError(name, f"must be True or False, got {flag!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", f"must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.track_belief, self.stop_on_collision, self.render_mode = belief, terminate_on_collision, render_mode
        self.starts = CrossingStarts()
        self.start = self._start(start)
        if isinstance(self.start, str) and self.start == "sample":
            try:
                self.starts.check_room(self.game)
            except ConfigError as err:
                raise ConfigError("humans", f"{self.game.n_agents} cars do not fit the start distribution's road "
                                            f"(at most {self.starts.max_humans(self.game)} per approach: "
                                            f"{err.problem}); give a start") from None
        self.steps = self.config.episode.steps
        self.levels = tuple(self.config.solver.levels)
        self.observation_space = spaces.Box(*self._bounds(), dtype=np.float64)
        self.action_space = spaces.Discrete(self.game.pair.n_actions[0])
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.game.pair.dt}
        self._states: list[FloatArray] = []
        self._beliefs: tuple[FloatArray, ...] | None = None
        self._over = True
        self._drawer: Any = None

    # -- Gymnasium's API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, Mapping) or set(options) - {"start"}:
            raise ConfigError("options", f"must be a mapping with keys among ['start'], got {options!r}")
        start = self._start(options["start"]) if "start" in options else self.start
        if isinstance(start, str):
            x0 = self.starts.sample(self.np_random, self.game) if start == "sample" else self.default_start
        else:
            x0 = start
        self._states = [np.array(x0, dtype=np.float64)]
        self._beliefs = prior_beliefs(self.models.spec.priors) if self.track_belief else None
        self._over = False
        return self._states[-1].copy(), self._info(collision=(), human_collisions=(), actions=None, drawn=None)

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict]:
        if self._over:
            raise RuntimeError("the episode is over (or was never started): call reset()")
        u0 = self._action(action)
        x = self._states[-1]
        drawn, humans = human_actions(self.game, self.kinds, x, self.models.policy, self.np_random)
        joint = (u0, *humans)
        nxt = self.game.step(x, joint)
        unsafe, apart = step_checks(self.game, x, joint)
        reward = float(self.game.joint_ego_reward(x, joint))
        if self._beliefs is not None:
            self._beliefs = update_beliefs_pairwise(self.models, self._beliefs, x, u0, nxt)
        self._states.append(nxt)
        terminated = crossing_done(self.game, nxt) or (self.stop_on_collision and bool(unsafe))
        truncated = not terminated and len(self._states) - 1 >= self.steps
        self._over = terminated or truncated
        info = self._info(collision=unsafe, human_collisions=apart, actions=humans, drawn=drawn)
        return nxt.copy(), reward, bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        """The current state as an RGB frame (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None or not self._states:
            return None
        from chmpc.viz.crossing import crossing_frame  # matplotlib only once a frame is drawn
        from chmpc.viz.roads import IntersectionDrawer

        if self._drawer is None:
            self._drawer = IntersectionDrawer(self.game.pair.road)
        who = ["ego"] + [f"human {j}" for j in range(1, self.game.n_agents + 1)]
        return crossing_frame(self._states[-1], self._drawer, who, label=f"t = {len(self._states) - 1}",
                              roads=self.game.roads)

    # -- the pieces ---------------------------------------------------------------------
    @property
    def state(self) -> FloatArray:
        """The current state row (a copy)."""
        if not self._states:
            raise RuntimeError("call reset() first")
        return self._states[-1].copy()

    def _bounds(self) -> tuple[FloatArray, FloatArray]:
        """Each car's (x, y, v) bounds over an episode, as the two-player intersection's
        (:func:`chmpc.gym.bounds.car_bounds`: its road, the distance it can cover, its speeds)."""
        ego, human = car_bounds(self.game.pair, 1, self.steps), car_bounds(self.game.pair, 2, self.steps)
        parts = [ego] + [human] * self.game.n_agents
        return np.concatenate([lo for lo, _ in parts]), np.concatenate([hi for _, hi in parts])

    def _start(self, start: Any) -> str | FloatArray:
        return parse_start(start, self._check_row)

    def _check_row(self, row: FloatArray) -> None:
        if row.shape != (self.game.state_dim,):
            raise ConfigError("start", f"must hold {self.game.state_dim} numbers, got {row.size}")
        self.starts.check_on_road(self.game, row)

    def _action(self, action: Any) -> int:
        value = action.item() if isinstance(action, np.ndarray) and action.shape == () else action
        n = self.game.pair.n_actions[0]
        if not (is_int(value) and 0 <= int(value) < n):
            raise ConfigError("action", f"must be an integer in 0..{n - 1}, got {action!r}")
        return int(value)

    def _info(self, *, collision: tuple[int, ...], human_collisions: tuple[tuple[int, int], ...],
              actions: tuple[int, ...] | None, drawn: tuple[int, ...] | None) -> dict[str, Any]:
        s = self._states[-1]
        mask = self.game.pair.available_actions(1, self.game.pair_state(s, 1)[None, :])[0].astype(np.int8)
        info: dict[str, Any] = {"t": len(self._states) - 1, "collision": bool(collision), "unsafe_with": collision,
                                "human_collisions": human_collisions, "task_done": bool(s[0] - max(self.game.lanes) >= self.game.separation),
                                "action_mask": mask, "human_actions": actions, "drawn_actions": drawn}
        if self._beliefs is not None:
            info["belief"], info["levels"] = np.array(self._beliefs), self.levels
        return info
