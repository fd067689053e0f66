"""Humans built from level-k models that are not one level of the ego's hierarchy.

- :class:`VariantLevelKHuman`: a level-k human of another hierarchy (another game or
  temperature), u^2 ~ pi^{2,k}_variant(x);
- :class:`SwitchingHuman`: level k1 for the first s steps, then level k2;
- :class:`NoisyLevelKHuman`: level k with probability 1 - epsilon, a uniformly random
  admissible action with probability epsilon.

Each draws its level-k action exactly as :class:`chmpc.engine.simulate.LevelKHuman` does, one
``rng.choice`` per step from the episode's Generator, so its episode and the level-k human's
episode of the same seed use the same draws and part only where its behaviour does. The noisy
human's coin and random actions come from a child of that Generator
(``Generator.spawn``, which leaves the parent's stream untouched), made on the first step.
The switching and noisy humans count steps: ``reset`` starts an episode (the closed loop calls
it, :func:`chmpc.engine.simulate.run_episode`).
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.validation import is_finite_number, is_int
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman


class VariantLevelKHuman:
    """A level-k human of another hierarchy (model variant) on the same game.

    u^2 ~ pi^{2,k}_variant(x), with pi_variant the level-k models of the variant's game and
    spec. ``level`` is None: the human is outside the ego's model set; ``nominal_level`` is
    its level in its own hierarchy.
    """

    level = None

    def __init__(self, models: LevelKModels, nominal_level: int, variant: str) -> None:
        self._inner = LevelKHuman(models, nominal_level)
        self.nominal_level = int(nominal_level)
        self.variant = variant

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        return self._inner.act(state, rng)


class SwitchingHuman:
    """Level ``before`` until step ``step``, then level ``after``:

        u^2_t ~ pi^{2,before}(x_t) for t < s,   u^2_t ~ pi^{2,after}(x_t) for t >= s,

    t counted from the episode's first step (``reset``). ``level`` is None: no single level of
    the hierarchy is its true level.
    """

    level = None

    def __init__(self, models: LevelKModels, before: int, after: int, step: int) -> None:
        for name, value in (("before", before), ("after", after)):
            if not (is_int(value) and value >= 0):
                raise ConfigError(f"human.{name}", f"must be a level >= 0, got {value!r}")
        if not (is_int(step) and step >= 1):
            raise ConfigError("human.step", f"must be an integer >= 1, got {step!r}")
        self._levels = (LevelKHuman(models, before), LevelKHuman(models, after))
        self.before, self.after, self.step = int(before), int(after), int(step)
        self.t = 0

    def reset(self) -> None:
        """A new episode: back to level ``before`` at step 0."""
        self.t = 0

    def level_at(self, t: int) -> int:
        """The level it drives at step t."""
        return self.before if t < self.step else self.after

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        human = self._levels[0 if self.t < self.step else 1]
        self.t += 1
        return human.act(state, rng)


class NoisyLevelKHuman:
    """Level k with action noise (epsilon-greedy around the level's policy):

        u^2_t = a uniformly random admissible action      with probability epsilon,
        u^2_t ~ pi^{2,k}(x_t)                             otherwise.

    Admissible: not masked (``game.available_actions(2, x)``). The level-k draw is made at
    every step from the episode's Generator (as :class:`LevelKHuman` does); the coin and the
    random action from a child Generator spawned from it on the first step (module
    docstring), so with epsilon = 0 the human is the level-k human draw for draw.
    ``noise_steps``: the steps of the episode where the noise chose.
    """

    level = None

    def __init__(self, models: LevelKModels, level: int, epsilon: float) -> None:
        if not (is_int(level) and level >= 0):
            raise ConfigError("human.level", f"must be a level >= 0, got {level!r}")
        if not (is_finite_number(epsilon) and 0.0 <= epsilon <= 1.0):
            raise ConfigError("human.epsilon", f"must be a number in [0, 1], got {epsilon!r}")
        self._inner = LevelKHuman(models, level)
        self.game = models.game
        self.nominal_level = int(level)
        self.epsilon = float(epsilon)
        self.reset()

    def reset(self) -> None:
        """A new episode: a new noise stream on the first step, no noise steps yet."""
        self._noise: np.random.Generator | None = None
        self._t = 0
        self.noise_steps: list[int] = []

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        u = self._inner.act(state, rng)  # always drawn: the main stream stays the level-k human's
        t, self._t = self._t, self._t + 1
        if self.epsilon == 0.0:
            return u
        if self._noise is None:
            self._noise = rng.spawn(1)[0]
        if self._noise.random() >= self.epsilon:
            return u
        self.noise_steps.append(t)
        allowed = np.flatnonzero(self.game.available_actions(2, np.asarray(state, float).reshape(1, -1))[0])
        return int(allowed[self._noise.integers(len(allowed))])


__all__ = ["NoisyLevelKHuman", "SwitchingHuman", "VariantLevelKHuman"]
