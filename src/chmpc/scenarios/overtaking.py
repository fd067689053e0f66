"""The overtaking scenario of Section V-B.

The ego, in the left (passing) lane, overtakes the human in the right lane. The paper's reward

    R^i = 8 s^{i,x} - s^{i,y}

rewards progress and penalizes staying in the passing lane; the safe set is Eq.
safety_overtake. The human's top speed is below the ego's, so an overtake is possible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.scenarios.base import trajectory_safety
from chmpc.scenarios.config import (CarConfig, EpisodeConfig, Level0Config, RewardConfig,
                                  SafetyConfig, SolverConfig, _require, check_mask_vs_temperature,
                                  check_speed)
from chmpc.scenarios.highway import (HighwayGame, HighwayRoadConfig, HighwayStart,
                                   check_start_on_road, make_highway_road)
from chmpc.scenarios.road import Highway
from chmpc.core.game import FloatArray

NAME = "overtaking"


@dataclass(frozen=True)
class OvertakingConfig:
    """Everything the overtaking scenario leaves open, validated on construction."""

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    road: HighwayRoadConfig
    initial: HighwayStart
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        _require(self.scenario == NAME, "scenario",
                 f"must be {NAME!r} for this file, got {self.scenario!r}")
        road = self.roadway
        _require(self.human.v_max < self.ego.v_max, "human.v_max",
                 f"must be below the ego's v_max={self.ego.v_max} (the paper's premise), "
                 f"got {self.human.v_max}")
        _require(self.initial.human.lane == "right", "initial.human.lane",
                 "must be 'right': the human keeps the travelling lane")
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        check_speed(self.initial.human.speed, self.human, "initial.human.speed")
        check_start_on_road(self.initial, road)
        check_mask_vs_temperature(self.reward, self.solver)

    @property
    def roadway(self) -> Highway:
        return make_highway_road(self.road)


class OvertakingGame(HighwayGame):
    """R^i = 8 s^{i,x} - s^{i,y}; Eq. safety_overtake."""

    def __init__(self, config: OvertakingConfig) -> None:
        super().__init__(config.roadway, config.ego, config.human, config.safety, config.reward,
                         config.level0, config.solver.horizon, config.solver.discount)

    def progress(self, player: int, x: FloatArray, y: FloatArray) -> FloatArray:
        """R^i = 8 s^{i,x} - s^{i,y}."""
        return 8.0 * x - y


@dataclass(frozen=True)
class OvertakingOutcome:
    """Whether the ego overtook and came back, and how long it spent in the passing lane.

    return_step: the first step index at which the ego is in the right lane ahead of the
    human (None if never); steps_in_passing_lane: the number of sampled states before that
    (from step 0) with the ego in the left lane. safe / safe_at_samples as for the
    intersection.
    """

    completed: bool
    return_step: int | None
    steps_in_passing_lane: int
    safe: bool
    safe_at_samples: bool


@dataclass(frozen=True, eq=False)
class OvertakingTask:
    """Task bookkeeping: the overtake is done when the ego is back in the right lane, ahead."""

    game: OvertakingGame

    def _returned(self, s: FloatArray) -> np.ndarray:
        return self.game.in_lane(s[:, 1], "right") & (s[:, 0] > s[:, 3])

    def done(self, state: FloatArray) -> bool:
        """Overtake completed (right lane, ahead of the human) or the ego off the road."""
        s = np.asarray(state, dtype=np.float64).reshape(1, 6)
        return bool(self._returned(s)[0] or s[0, 0] > self.game.highway.x_max)

    def outcome(self, states, ego_actions, env_actions) -> OvertakingOutcome:  # noqa: ANN001
        s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        back = np.flatnonzero(self._returned(s))
        ret = int(back[0]) if len(back) else None
        upto = len(s) if ret is None else ret
        passing = int(self.game.in_lane(s[:upto, 1], "left").sum())
        safe, at_samples = trajectory_safety(self.game, s, ego_actions, env_actions)
        return OvertakingOutcome(ret is not None, ret, passing, safe, at_samples)


def make(config: OvertakingConfig) -> tuple[OvertakingGame, FloatArray, OvertakingTask]:
    game = OvertakingGame(config)
    return game, game.initial_state(config.initial), OvertakingTask(game)
