"""The intersection scenario of Section V-A.

The ego drives east along y = 0, the human north along x = 0 (see
:class:`chmpc.scenarios.road.Intersection`); both go straight through. The paper's reward is

    R^1 = s^{1,x},    R^2 = s^{2,y},

and the safe set is Omega = {(s^1, s^2) : ||s^1 - s^2||_2 >= 1.2 l_car}, imposed through the
chance constraint Eq. AV_chance with probability 0.99 over N = 3 steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.scenarios.base import CarModel, DrivingGame, trajectory_safety
from chmpc.scenarios.config import (CarConfig, EpisodeConfig, Level0Config, RewardConfig, RoadStart,
                                  SafetyConfig, SolverConfig, check_mask_vs_temperature,
                                  check_speed)
from chmpc.scenarios.road import Intersection
from chmpc.scenarios.vehicle import ActionSet
from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray

NAME = "intersection"


@dataclass(frozen=True)
class IntersectionRoadConfig:
    """Lane width [m] and how far each road is modelled from the centre [m]."""

    lane_width: float
    approach: float


@dataclass(frozen=True)
class IntersectionStart:
    """Initial position along each car's own road (signed distance past the conflict point)."""

    ego: RoadStart
    human: RoadStart


@dataclass(frozen=True)
class IntersectionConfig:
    """Everything the intersection scenario leaves open, validated on construction."""

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    road: IntersectionRoadConfig
    initial: IntersectionStart
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        if self.scenario != NAME:
            raise ConfigError("scenario", f"must be {NAME!r} for this file, got {self.scenario!r}")
        road = self.roadway  # validates the geometry
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        check_speed(self.initial.human.speed, self.human, "initial.human.speed")
        for who in ("ego", "human"):
            pos = getattr(self.initial, who).position
            if not -road.approach <= pos <= road.approach:
                raise ConfigError(f"initial.{who}.position",
                                  f"must lie on the road, within +-{road.approach} m, got {pos}")
        check_mask_vs_temperature(self.reward, self.solver)

    @property
    def roadway(self) -> Intersection:
        try:
            return Intersection(self.road.lane_width, self.road.approach)
        except ConfigError as err:
            raise ConfigError(f"road.{err.field}", err.problem) from None


class IntersectionGame(DrivingGame):
    """The intersection game: R^1 = s^{1,x}, R^2 = s^{2,y}, ||s^1 - s^2|| >= 1.2 l_car."""

    def __init__(self, config: IntersectionConfig) -> None:
        road = config.roadway
        ego = CarModel(ActionSet.build(config.ego.accelerations, lane_changes=False),
                       config.ego.v_min, config.ego.v_max, road.ego_heading)
        human = CarModel(ActionSet.build(config.human.accelerations, lane_changes=False),
                         config.human.v_min, config.human.v_max, road.human_heading)
        super().__init__(ego, human, config.safety, config.reward, config.level0,
                         config.solver.horizon, config.solver.discount)
        self.road = road
        self.separation = config.safety.separation

    def progress(self, player: int, x: FloatArray, y: FloatArray) -> FloatArray:
        """R^1 = s^{1,x} (ego), R^2 = s^{2,y} (human)."""
        return np.asarray(x if player == 1 else y, dtype=np.float64)

    def pair_safe(self, x1: FloatArray, y1: FloatArray, x2: FloatArray, y2: FloatArray) -> BoolArray:
        """||s^1 - s^2||_2 >= separation (= 1.2 l_car in the paper)."""
        dx = x1 - x2
        dy = y1 - y2
        return dx * dx + dy * dy >= self.separation * self.separation

    def initial_state(self, start: IntersectionStart) -> FloatArray:
        return np.array([start.ego.position, self.road.ego_lane_y, float(start.ego.speed),
                         self.road.human_lane_x, start.human.position, float(start.human.speed)])


@dataclass(frozen=True)
class IntersectionOutcome:
    """Who passed the conflict point first and whether the safe set held throughout.

    ego_cross_step / human_cross_step: the first step index at which the car is past the
    conflict point (None if never); first: "ego", "human" or None (neither crossed; on the
    same step, the car further past the point). safe: the configured check (between samples
    by default) held on every step taken; safe_at_samples: the paper's sample-instant check.
    """

    first: str | None
    ego_cross_step: int | None
    human_cross_step: int | None
    safe: bool
    safe_at_samples: bool
    min_distance: float


@dataclass(frozen=True, eq=False)
class IntersectionTask:
    """Task bookkeeping: when the episode is over and what happened."""

    game: IntersectionGame

    def done(self, state: FloatArray) -> bool:
        """Both cars past the conflict point by the safe distance, or a car off the road."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        clear = self.game.separation
        both_through = s[0] >= clear and s[4] >= clear
        off_road = s[0] > self.game.road.approach or s[4] > self.game.road.approach
        return bool(both_through or off_road)

    def outcome(self, states, ego_actions, env_actions) -> IntersectionOutcome:  # noqa: ANN001
        s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        ego_k = _first(s[:, 0] > 0.0)
        hum_k = _first(s[:, 4] > 0.0)
        if ego_k is None and hum_k is None:
            first = None
        elif hum_k is None or (ego_k is not None and ego_k < hum_k):
            first = "ego"
        elif ego_k is None or hum_k < ego_k:
            first = "human"
        else:
            first = "ego" if s[ego_k, 0] >= s[hum_k, 4] else "human"
        safe, at_samples = trajectory_safety(self.game, s, ego_actions, env_actions)
        dist = np.hypot(s[:, 0] - s[:, 3], s[:, 1] - s[:, 4])
        return IntersectionOutcome(first, ego_k, hum_k, safe, at_samples, float(dist.min()))


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


def make(config: IntersectionConfig) -> tuple[IntersectionGame, FloatArray, IntersectionTask]:
    game = IntersectionGame(config)
    return game, game.initial_state(config.initial), IntersectionTask(game)
