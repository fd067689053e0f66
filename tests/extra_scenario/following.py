"""A fourth scenario, defined outside the library: the ego follows the human in one lane.

It exists to show that a scenario is one module plus one TOML file: nothing else in chmpc
knows about it. Both cars drive east in the right lane of a highway; each is rewarded by its
own progress R^i = s^{i,x}; the safe set is |s^{1,x} - s^{2,x}| >= 1.6 l_car. The ego starts
behind and must keep its distance from a human who may slow down.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.core.game import BoolArray, FloatArray
from chmpc.core.validation import require
from chmpc.scenarios import Claim, ScenarioDef
from chmpc.scenarios.base import CarModel, DrivingGame, trajectory_safety
from chmpc.scenarios.config import DrivingConfig
from chmpc.scenarios.grid import Start, StartGrid, check_axis, join_values
from chmpc.scenarios.highway import HighwayRoadConfig, HighwayStart, check_start_on_highway, idm_leader, positions_along
from chmpc.scenarios.road import Highway
from chmpc.scenarios.starts import StartDistribution, draw_position, draw_speed
from chmpc.scenarios.vehicle import ActionSet

NAME = "following"


@dataclass(frozen=True)
class FollowingConfig(DrivingConfig):
    NAME: ClassVar[str] = NAME

    initial: HighwayStart
    road: HighwayRoadConfig

    def check_scenario(self) -> None:
        require(self.initial.ego.lane == self.initial.human.lane == "right", "initial", "both cars start in the right lane")
        require(self.initial.ego.x < self.initial.human.x, "initial.ego.x", "the ego starts behind the human")

    @property
    def roadway(self) -> Highway:
        return self.road.highway()


class FollowingGame(DrivingGame):
    """R^i = s^{i,x}; |dx| >= 1.6 l_car; nobody changes lanes."""

    def __init__(self, config: FollowingConfig) -> None:
        cars = [CarModel(ActionSet.build(c.accelerations, lane_changes=False), c.v_min, c.v_max, (1.0, 0.0))
                for c in (config.ego, config.human)]
        super().__init__(cars[0], cars[1], config.safety, config.reward, config.level0, config.solver.to_spec())
        self.highway = config.roadway

    def progress(self, player: int, x: FloatArray, y: FloatArray) -> FloatArray:
        return np.asarray(x, dtype=np.float64)

    def pair_safe(self, x1: FloatArray, y1: FloatArray, x2: FloatArray, y2: FloatArray) -> BoolArray:
        return np.abs(x1 - x2) >= self.safety.separation


@dataclass(frozen=True)
class FollowingOutcome:
    reached: bool
    reach_step: int | None
    min_gap: float
    safe: bool
    safe_at_samples: bool


@dataclass(frozen=True, eq=False)
class FollowingTask:
    game: FollowingGame
    goal: float

    def done(self, state: FloatArray) -> bool:
        return bool(np.asarray(state).reshape(-1)[0] >= self.goal)

    def completed_at(self, states, ego_actions, env_actions) -> int | None:  # noqa: ANN001
        hits = np.flatnonzero(np.asarray(states, dtype=np.float64).reshape(-1, 6)[:, 0] >= self.goal)
        return int(hits[0]) if len(hits) else None

    def outcome(self, states, ego_actions, env_actions) -> FollowingOutcome:  # noqa: ANN001
        s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        at = self.completed_at(s, ego_actions, env_actions)
        safe, at_samples = trajectory_safety(self.game, s, ego_actions, env_actions)
        return FollowingOutcome(at is not None, at, float(np.min(s[:, 3] - s[:, 0])), safe, at_samples)


def make(config: FollowingConfig) -> tuple[FollowingGame, FloatArray, FollowingTask]:
    game = FollowingGame(config)
    y = game.highway.right_lane_y
    x0 = np.array([config.initial.ego.x, y, float(config.initial.ego.speed),
                   config.initial.human.x, y, float(config.initial.human.speed)])
    return game, x0, FollowingTask(game, goal=0.5 * config.road.x_max)


@dataclass(frozen=True)
class FollowingStarts(StartDistribution):
    scenario: ClassVar[str] = NAME
    gap: tuple[float, float] = (10.0, 16.0)
    ego_speed: tuple[int, int] = (6, 8)
    human_speed: tuple[int, int] = (6, 8)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        y = scenario.game.highway.right_lane_y
        g = draw_position(rng, *self.gap)
        ego, human = scenario.game.cars
        return np.array([-g, y, draw_speed(rng, *self.ego_speed, ego), 0.0, y, draw_speed(rng, *self.human_speed, human)])

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        return positions_along(state)

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        check_start_on_highway(scenario, state)


@dataclass(frozen=True)
class FollowingGrid(StartGrid):
    scenario: ClassVar[str] = NAME
    gaps: tuple[float, ...] = (10.0, 14.0)
    speeds: tuple[int, ...] = (6, 8)

    def __post_init__(self) -> None:
        check_axis(self.gaps, "gaps", float, lattice=True)
        check_axis(self.speeds, "speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(Start(f"gap {g:g} m, both {v} m/s", (("x", -float(g)), ("lane", "right"), ("speed", v)),
                           (("x", 0.0), ("lane", "right"), ("speed", v)))
                     for g, v in itertools.product(self.gaps, self.speeds))

    def axes(self) -> str:
        return f"gap {join_values(self.gaps)} m x speed (both) {join_values(self.speeds)} m/s"


def describe(outcome: FollowingOutcome) -> str:
    where = f"reached the goal at step {outcome.reach_step}" if outcome.reached else "did not reach the goal"
    return f"{where}, closest gap {outcome.min_gap:.1f} m; {'no collision' if outcome.safe else 'SAFE SET VIOLATED'}"


DEFINITION = ScenarioDef(
    name=NAME,
    config_class=FollowingConfig,
    make=make,
    config_file=Path(__file__).with_name(f"{NAME}.toml"),
    claims={1: Claim("the ego follows without collision", lambda o: True),
            2: Claim("the ego follows without collision", lambda o: True)},
    describe=describe,
    starts=FollowingStarts(),
    grid=FollowingGrid(),
    idm_leader=idm_leader,
    road_drawer="chmpc.viz.roads:HighwayDrawer",
)
