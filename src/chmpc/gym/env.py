"""A scenario as a Gymnasium environment: the ego's discrete action in, the next state out.

    >>> import gymnasium as gym, chmpc.gym
    >>> env = gym.make("chmpc/Merging-v0", human="idm", render_mode="rgb_array")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(info["action_mask"].argmax())

- **Start** (``start``, or ``reset(options={"start": ...})``): ``"sample"`` (the default) draws
  x_0 from the scenario's campaign distribution (``ScenarioDef.starts``) with the
  environment's generator; ``"default"`` is the config's start; a state row is checked as a
  campaign start is (:func:`chmpc.scenarios.starts.check_start`).
- **Action**: ``Discrete(|U^1|)``, the ego's action index (:class:`chmpc.scenarios.vehicle.ActionSet`:
  an acceleration, and on the highway whether to change lane, u = 2 a_index + change). A
  masked action (an acceleration leaving the speed bounds) is applied as its documented
  equivalent, the acceleration reaching the bound, and flagged.
- **Human**: ``human`` is a level-k driver of the ego's hierarchy (``"0"``, ``"1"``, ``"2"``,
  ... or an int), ``"idm"`` or another campaign human with its parameters
  (``"lk2-noisy:epsilon=0.3"``, :mod:`chmpc.eval.humans`); it acts with the environment's
  generator, after the ego's action, as in ``chmpc run``, and ``reset`` starts it afresh.
- **Observation**: the state row (x1, y1, v1, x2, y2, v2), float64: each car's position [m]
  and its speed [m/s] along its road, ego first; a ``Box`` with the bounds of
  :mod:`chmpc.gym.bounds`.
- **Reward** (``reward``): ``"model"`` (default) is what the level-k models and the CH ego
  weigh, R^1(x_{t+1}) - C 1[the step leaves Omega] - P 1[the action is masked] (the scenario's
  paper reward R^1, its collision penalty C and mask penalty P:
  :meth:`chmpc.scenarios.base.DrivingGame.reward`); ``"paper"`` is R^1(x_{t+1}) alone, the
  paper's Section V reward (intersection s^{1,x}; overtaking 8 s^{1,x} - s^{1,y}; merging
  s^{1,x} + 10 s^{1,y}), whose sum is the campaigns' ``cumulative_reward``.
- **terminated**: the scenario's task is over (``Scenario.done``: completed, or a car off the
  modelled road) or the cars collided (the pairwise safe set violated along the step, checked
  as the campaigns do; ``terminate_on_collision=False`` drives on). **truncated**: the
  config's ``episode.steps`` steps taken.
- **info** (at reset and every step): ``t``; ``collision`` (this step); ``safe`` (the whole
  Omega held along the step, the ego's road constraint included); ``task_done`` (the task
  completed by now, the scenario's rule on the history); ``action_mask`` (int8, 1 where the
  ego's action is available at the new state, for ``action_space.sample(mask=...)``);
  ``masked_action`` (the applied action was masked); ``human_action`` (None at reset); with
  ``belief=True``, ``belief`` over ``levels``: the belief the built-in CH agent would hold
  after observing the episode (Eq. Bayesian from the scenario's prior).
- **render**: ``render_mode="rgb_array"`` draws the current state with the scenario's road
  drawer (:func:`chmpc.viz.frame.state_frame`), a fixed-size uint8 frame.

The same seed and actions give the same episode bit for bit; ``run_scenario(name, ego="ch",
human=h, start="sample", seed=s)`` is the episode of ``reset(seed=s)`` driven by
:class:`chmpc.gym.policy.CHPolicy`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.validation import is_int
from chmpc.engine.belief import prior_belief
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman
from chmpc.eval.humans import canonical_human, make_human
from chmpc.eval.run import ScenarioVariants, human_level
from chmpc.gym.bounds import state_bounds
from chmpc.gym.inference import tolerant_update
from chmpc.gym.loading import STARTS as STARTS  # re-exported: the named starts
from chmpc.gym.loading import ScenarioLike, load, models_for, parse_start
from chmpc.scenarios.starts import check_start, sample_start

#: The rewards ``reward`` names (module docstring).
REWARDS: tuple[str, ...] = ("model", "paper")
#: The keys ``reset(options=...)`` reads.
RESET_OPTIONS: tuple[str, ...] = ("start",)


class ScenarioEnv(gymnasium.Env):
    """One registered scenario as a Gymnasium environment (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0}

    def __init__(self, scenario: ScenarioLike = "intersection", *, human: str | int = "2",
                 start: str | Sequence[float] = "sample", reward: str = "model", belief: bool = False,
                 terminate_on_collision: bool = True, overrides: Mapping[str, Any] | None = None,
                 models: LevelKModels | None = None, render_mode: str | None = None,
                 frame_size: tuple[int, int] | None = None) -> None:
        self.scenario = load(scenario, overrides)
        self.models = models_for(self.scenario, models)
        self.game = self.scenario.game
        if reward not in REWARDS:
            raise ConfigError("reward", f"must be one of {list(REWARDS)}, got {reward!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", f"must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        for name, flag in (("belief", belief), ("terminate_on_collision", terminate_on_collision)):
            if not isinstance(flag, bool):
                raise ConfigError(name, f"must be True or False, got {flag!r}")
        self.reward_kind, self.track_belief, self.stop_on_collision = reward, belief, terminate_on_collision
        if frame_size is not None and not (isinstance(frame_size, tuple) and len(frame_size) == 2
                                           and all(is_int(n) and n >= 16 for n in frame_size)):
            raise ConfigError("frame_size", f"must be None or (width, height) in pixels, each >= 16, got {frame_size!r}")
        self.render_mode, self.frame_size = render_mode, frame_size
        self.human_name, self.human = self._human(human)
        self.start = self._start(start)
        self.steps = self.scenario.steps
        low, high = state_bounds(self.scenario, self.steps)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Discrete(self.game.n_actions[0])
        self.levels = self.scenario.spec.levels
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.game.dt}  # one frame per step of dt
        self._drawer: Any = None
        self._states: list[FloatArray] = []
        self._ego: list[int] = []
        self._env: list[int] = []
        self._belief: FloatArray | None = None
        self._over = True

    # -- Gymnasium's API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = sorted(set(options) - set(RESET_OPTIONS)) if isinstance(options, Mapping) else None
        if unknown is None or unknown:
            raise ConfigError("options", f"must be a mapping with keys among {list(RESET_OPTIONS)}, got {options!r}")
        start = self._start(options["start"]) if "start" in options else self.start
        if isinstance(start, str):  # a draw from the environment's generator comes first, as in a campaign
            x0 = sample_start(self.scenario, self.np_random) if start == "sample" else self.scenario.x0
        else:
            x0 = start
        reset_human = getattr(self.human, "reset", None)  # a human that counts steps starts again
        if callable(reset_human):
            reset_human()
        self._states, self._ego, self._env = [np.array(x0, dtype=np.float64)], [], []
        self._belief = prior_belief(self.models) if self.track_belief else None
        self._over = False
        return self._states[-1].copy(), self._info(collision=False, safe=True, masked=False, human_action=None)

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict]:
        if self._over:
            raise RuntimeError("the episode is over (or was never started): call reset()")
        u1 = self._action(action)
        x = self._states[-1]
        u2 = int(self.human.act(x, self.np_random))
        rows, a1, a2 = x[None, :], np.array([u1]), np.array([u2])
        nxt = np.asarray(self.game.step(rows, a1, a2), dtype=np.float64)[0]
        pair_ok, road_ok = (bool(v[0]) for v in self.game.step_safe_parts(rows, a1, a2))
        masked = not bool(self.game.available_actions(1, rows)[0, u1])
        if self.reward_kind == "model":
            reward = float(self.game.reward(1, rows, a1, a2)[0])
        else:
            reward = float(self.game.progress(1, nxt[None, 0], nxt[None, 1])[0])
        if self._belief is not None:
            self._belief = tolerant_update(self.models, self._belief, x, u1, nxt).belief
        self._states.append(nxt)
        self._ego.append(u1)
        self._env.append(u2)
        terminated = self.scenario.done(nxt) or (self.stop_on_collision and not pair_ok)
        truncated = not terminated and len(self._ego) >= self.steps
        self._over = terminated or truncated
        info = self._info(collision=not pair_ok, safe=pair_ok and road_ok, masked=masked, human_action=u2)
        return nxt.copy(), reward, bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        """The current state as an RGB frame (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None or not self._states:
            return None
        from chmpc.viz import drawer_for, state_frame  # matplotlib only once a frame is drawn

        if self._drawer is None:
            self._drawer = drawer_for(self.scenario)
        return state_frame(self._states[-1], self._drawer, label=f"t = {len(self._ego)}", size=self.frame_size)

    # -- the pieces ---------------------------------------------------------------------
    @property
    def state(self) -> FloatArray:
        """The current state row (a copy)."""
        if not self._states:
            raise RuntimeError("call reset() first")
        return self._states[-1].copy()

    def _human(self, human: str | int) -> tuple[str, Any]:
        level = human_level(human)  # ConfigError("human", ...) for an unknown name
        if level is not None:
            return str(level), LevelKHuman(self.models, level)
        name = canonical_human(str(human))  # ConfigError naming a bad parameter (human.epsilon)
        return name, make_human(name, self.scenario, self.models, source=ScenarioVariants(self.scenario))

    def _start(self, start: Any) -> str | FloatArray:
        return parse_start(start, lambda row: check_start(self.scenario, row))

    def _action(self, action: Any) -> int:
        value = action.item() if isinstance(action, np.ndarray) and action.shape == () else action
        n = self.game.n_actions[0]
        if not (is_int(value) and 0 <= int(value) < n):
            raise ConfigError("action", f"must be an integer in 0..{n - 1}, got {action!r}")
        return int(value)

    def _info(self, *, collision: bool, safe: bool, masked: bool, human_action: int | None) -> dict[str, Any]:
        states = np.array(self._states)
        done_at = self.scenario.completed_at(states, list(self._ego), list(self._env))
        mask = self.game.available_actions(1, states[-1:])[0].astype(np.int8)
        info: dict[str, Any] = {"t": len(self._ego), "collision": collision, "safe": safe,
                                "task_done": done_at is not None, "action_mask": mask,
                                "masked_action": masked, "human_action": human_action}
        if self._belief is not None:
            info["belief"], info["levels"] = self._belief.copy(), self.levels
        return info
