"""The forced-merging scenario of Section V-C.

The ego starts in the right lane, which ends; it must merge into the left lane, where the
human drives, within the section 20 < x <= 100. The paper's reward is

    R^i = s^{i,x} + 10 s^{i,y},

and the safe set is Eq. safety_merge: the pairwise set of Eq. safety_overtake, and
[(s^{1,x} <= 20 and s^{1,y} = w/2) or (20 < s^{1,x} <= 100) or (s^{1,x} > 100 and s^{1,y} = 3w/2)].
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
from chmpc.scenarios.road import MergeSection, MergingRoad
from chmpc.scenarios.vehicle import displacement
from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray

NAME = "merging"


@dataclass(frozen=True)
class MergeSectionConfig:
    """Where the ego may merge: x_start < x <= x_end [m]."""

    x_start: float
    x_end: float


@dataclass(frozen=True)
class MergingConfig:
    """Everything the merging scenario leaves open, validated on construction."""

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    road: HighwayRoadConfig
    merge: MergeSectionConfig
    initial: HighwayStart
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        _require(self.scenario == NAME, "scenario",
                 f"must be {NAME!r} for this file, got {self.scenario!r}")
        road = self.roadway
        _require(self.initial.ego.lane == "right", "initial.ego.lane",
                 "must be 'right': the ego starts in the lane that ends")
        _require(self.initial.human.lane == "left", "initial.human.lane",
                 "must be 'left': the human drives in the lane the ego merges into")
        _require(self.initial.ego.x <= road.section.x_start, "initial.ego.x",
                 f"must be at or before the merge section's start {road.section.x_start}")
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        check_speed(self.initial.human.speed, self.human, "initial.human.speed")
        check_start_on_road(self.initial, road.highway)
        check_mask_vs_temperature(self.reward, self.solver)

    @property
    def roadway(self) -> MergingRoad:
        highway = make_highway_road(self.road)
        try:
            section = MergeSection(self.merge.x_start, self.merge.x_end)
            return MergingRoad(highway, section)
        except ConfigError as err:
            raise ConfigError(f"merge.{err.field}", err.problem) from None


class MergingGame(HighwayGame):
    """R^i = s^{i,x} + 10 s^{i,y}; Eq. safety_merge."""

    def __init__(self, config: MergingConfig) -> None:
        road = config.roadway
        super().__init__(road.highway, config.ego, config.human, config.safety, config.reward,
                         config.level0, config.solver.horizon, config.solver.discount)
        self.road = road
        self.lane_change_at = config.safety.lane_change_at

    def progress(self, player: int, x: FloatArray, y: FloatArray) -> FloatArray:
        """R^i = s^{i,x} + 10 s^{i,y}."""
        return x + 10.0 * y

    def road_safe(self, x1: FloatArray, y1: FloatArray) -> BoolArray:
        """The second bracket of Eq. safety_merge, on the ego's position.

        (x <= x_start and right lane) or (x_start < x <= x_end) or (x > x_end and left lane);
        y is always a lane centre, so "left lane" is y above the centre marking.
        """
        sec = self.road.section
        left = y1 > self.highway.lane_width
        return np.where(x1 <= sec.x_start, ~left, (x1 <= sec.x_end) | left)


@dataclass(frozen=True)
class MergingOutcome:
    """Where and how the ego merged.

    merge_step: the first step index with the ego in the left lane (None if never);
    x_change: the ego's x at the lane-change instant (the fraction lane_change_at of the
    step into merge_step); ahead: the ego ahead of the human (x^1 > x^2) at merge_step;
    inside_section: x_start < x_change <= x_end.
    """

    merged: bool
    merge_step: int | None
    x_change: float | None
    ahead: bool | None
    inside_section: bool
    safe: bool
    safe_at_samples: bool


@dataclass(frozen=True, eq=False)
class MergingTask:
    """Task bookkeeping: the merge is done when the ego is in the left lane."""

    game: MergingGame

    def done(self, state: FloatArray) -> bool:
        """Merged (ego in the left lane) or the ego off the modelled road."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        return bool(self.game.in_lane(s[1], "left") or s[0] > self.game.highway.x_max)

    def outcome(self, states, ego_actions, env_actions) -> MergingOutcome:  # noqa: ANN001
        s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        safe, at_samples = trajectory_safety(self.game, s, ego_actions, env_actions)
        left = np.flatnonzero(self.game.in_lane(s[:, 1], "left"))
        if len(left) == 0 or left[0] == 0:
            return MergingOutcome(False, None, None, None, False, safe, at_samples)
        k = int(left[0])
        prev = s[k - 1]
        a = s[k, 2] - prev[2]  # the acceleration taken (dt = 1)
        x_change = float(prev[0] + displacement(prev[2], a, self.game.lane_change_at))
        ahead = bool(s[k, 0] > s[k, 3])
        inside = self.game.road.section.contains(x_change)
        return MergingOutcome(True, k, x_change, ahead, inside, safe, at_samples)


def make(config: MergingConfig) -> tuple[MergingGame, FloatArray, MergingTask]:
    game = MergingGame(config)
    return game, game.initial_state(config.initial), MergingTask(game)
