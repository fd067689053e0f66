"""The closed loop: the ego agent against an environment player, one seeded episode.

``run_episode`` has no I/O and no pictures; every random draw comes from the Generator passed in,
so the same seed gives the same trace bit for bit (decision times aside).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from chmpc.core.game import FloatArray, Game
from chmpc.engine.levelk import LevelKModels
from chmpc.core.trace import DEFAULT_DT, StepDecision, Trace


class EnvironmentPlayer(Protocol):
    """Player 2 in the loop: picks u^2 at a state with the caller's Generator.

    A player that keeps state across the steps of an episode (a step count, say) may also
    define ``reset()``; :func:`run_episode` calls it before the first step.
    """

    def act(self, state: FloatArray, rng: np.random.Generator) -> int: ...


class LevelKHuman:
    """A level-sigma environment player: u^2 ~ pi^{2,sigma}(x) (Eq. disturbance)."""

    def __init__(self, models: LevelKModels, level: int) -> None:
        if level < 0:
            raise ValueError(f"level must be >= 0, got {level}")
        self.models = models
        self.level = int(level)

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        p = self.models.policy(2, self.level, np.asarray(state, float).reshape(1, -1))[0]
        return int(rng.choice(len(p), p=p / p.sum()))


class EgoAgent(Protocol):
    """Player 1 in the loop (:class:`chmpc.engine.agent.CHAgent` and the baselines)."""

    levels: tuple[int, ...]
    belief: FloatArray

    def reset(self, state: FloatArray, t: int = 0, belief: FloatArray | None = None) -> None: ...
    def decide(self) -> object: ...
    def act(self, rng: np.random.Generator | None = None) -> int: ...
    def observe(self, ego_action: int, next_state: FloatArray) -> None: ...


def run_episode(game: Game, agent: EgoAgent, human: EnvironmentPlayer, x0: FloatArray, steps: int,
                rng: np.random.Generator, t0: int = 0, belief0: FloatArray | None = None,
                done: Callable[[FloatArray], bool] | None = None, seed: int | None = None) -> Trace:
    """Run up to ``steps`` steps from x0 (stopping early once ``done(state)``) and record them
    (the human's ``reset()``, where it has one, is called first).

    The trace records the game's sampling period ``game.dt`` when it has one (the driving
    games), else the trace's default of 1 s per step."""
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    agent.reset(x0, t0, belief0)
    reset_human = getattr(human, "reset", None)
    if callable(reset_human):
        reset_human()
    x = np.asarray(x0, dtype=np.float64).ravel()
    states, beliefs = [tuple(x.tolist())], [tuple(agent.belief.tolist())]
    ego, env, decisions, times = [], [], [], []
    for _ in range(steps):
        if done is not None and done(x):
            break
        start = time.perf_counter()
        d = agent.decide()
        times.append(time.perf_counter() - start)
        u1 = agent.act(rng)
        u2 = human.act(x, rng)
        x = np.asarray(game.step(x[None, :], np.array([u1]), np.array([u2])), float)[0]
        agent.observe(u1, x)
        ego.append(u1)
        env.append(u2)
        states.append(tuple(x.tolist()))
        beliefs.append(tuple(agent.belief.tolist()))
        decisions.append(StepDecision.of(d))
    true_level = getattr(human, "level", None)
    return Trace(levels=agent.levels, true_level=true_level, seed=seed,
                 states=tuple(states), ego_actions=tuple(ego), env_actions=tuple(env),
                 beliefs=tuple(beliefs), decisions=tuple(decisions), decision_times=tuple(times),
                 dt=float(getattr(game, "dt", DEFAULT_DT)))
