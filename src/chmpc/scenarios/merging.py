"""The forced-merging scenario of Section V-C.

The ego starts in the right lane, which ends; it must merge into the left lane, where the
human drives, within the section 20 < x <= 100. The paper's reward is

    R^i = s^{i,x} + 10 s^{i,y},

and the safe set is Eq. safety_merge: the pairwise set of Eq. safety_overtake, and
[(s^{1,x} <= 20 and s^{1,y} = w/2) or (20 < s^{1,x} <= 100) or (s^{1,x} > 100 and s^{1,y} = 3w/2)].
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.scenarios.base import trajectory_safety
from chmpc.scenarios.config import DrivingConfig
from chmpc.scenarios.definition import Claim, OutcomeCheck, ScenarioDef
from chmpc.scenarios.exact import StepPath, merging_step_road_safe
from chmpc.scenarios.grid import Start, StartGrid, check_axis, join_values
from chmpc.scenarios.level0_kernels import PROGRESS_X_PLUS_CY, ROAD_MERGING, KernelSpec
from chmpc.scenarios.highway import (HighwayGame, highway_kernel_spec, HighwayRoadConfig, HighwayStart,
                                   check_start_on_highway, check_start_on_road, gap_leader, idm_leader,
                                   make_highway_road, positions_along)
from chmpc.scenarios.terminal import ego_final_rows, stopping_distances
from chmpc.scenarios.starts import StartDistribution, draw_position, draw_speed, position_values, speed_values
from chmpc.scenarios.road import MergeSection, MergingRoad
from chmpc.scenarios.vehicle import displacement
from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.core.validation import require

NAME = "merging"


@dataclass(frozen=True)
class MergeSectionConfig:
    """Where the ego may merge: x_start < x <= x_end [m]."""

    x_start: float
    x_end: float


@dataclass(frozen=True)
class MergingConfig(DrivingConfig):
    """Everything the merging scenario leaves open, validated on construction."""

    NAME: ClassVar[str] = NAME

    initial: HighwayStart
    road: HighwayRoadConfig
    merge: MergeSectionConfig

    def check_scenario(self) -> None:
        road = self.roadway
        require(self.initial.ego.lane == "right", "initial.ego.lane",
                 "must be 'right': the ego starts in the lane that ends")
        require(self.initial.human.lane == "left", "initial.human.lane",
                 "must be 'left': the human drives in the lane the ego merges into")
        require(self.initial.ego.x <= road.section.x_start, "initial.ego.x",
                 f"must be at or before the merge section's start {road.section.x_start}")
        check_start_on_road(self.initial, road.highway)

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
                         config.level0, config.solver.to_spec(), config.episode.dt)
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

    def ego_terminal_ok(self, state: FloatArray, horizon: int) -> BoolArray:
        """The terminal set (chmpc.scenarios.terminal): the ego ends the horizon in the left
        lane, or in the right lane able to stop before its end (x_N + d_stop(v_N) <= x_end,
        d_stop the least stopping distance through unmasked accelerations): the road bracket
        of Eq. safety_merge can then be kept for good, whatever the human does."""
        end = ego_final_rows(self, state, horizon)
        stop = stopping_distances(self.cars[0])
        d_stop = np.array([stop.get(float(v), np.inf) for v in end[:, 2]])
        left = end[:, 1] > self.highway.lane_width
        return left | (end[:, 0] + d_stop <= self.road.section.x_end)

    def exact_road_safe(self, p1: StepPath) -> BoolArray:
        """The road bracket of Eq. safety_merge at every t of the step (closed form)."""
        sec = self.road.section
        return merging_step_road_safe(p1, sec.x_start, sec.x_end, self.highway.lane_width,
                                      self.lane_change_at)

    def kernel_spec(self) -> KernelSpec:
        """progress, road_safe and exact_road_safe above and HighwayGame's pair_safe /
        exact_pair_safe for the compiled level-0 planner."""
        sec = self.road.section
        return replace(highway_kernel_spec(self, (PROGRESS_X_PLUS_CY, PROGRESS_X_PLUS_CY), 10.0), road=ROAD_MERGING,
                       x_start=float(sec.x_start), x_end=float(sec.x_end))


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
        dt = self.game.dt
        a = (s[k, 2] - prev[2]) / dt  # the (effective) acceleration taken: v' = v + a dt
        x_change = float(prev[0] + displacement(prev[2], a, self.game.lane_change_at, dt))
        ahead = bool(s[k, 0] > s[k, 3])
        inside = self.game.road.section.contains(x_change)
        return MergingOutcome(True, k, x_change, ahead, inside, safe, at_samples)

    def completed_at(self, states, ego_actions, env_actions) -> int | None:  # noqa: ANN001
        """The merge step, when the lane change happened inside the section."""
        outcome = self.outcome(states, ego_actions, env_actions)
        return outcome.merge_step if (outcome.merged and outcome.inside_section) else None


def make(config: MergingConfig) -> tuple[MergingGame, FloatArray, MergingTask]:
    game = MergingGame(config)
    return game, game.initial_state(config.initial), MergingTask(game)


# -- the campaign start distribution and the robustness grid --------------------------------
@dataclass(frozen=True)
class MergingStarts(StartDistribution):
    """The ego at ``ego_x`` in [-4, 4] m in the right lane, the human at ``ego_x +
    human_offset`` (offset in [-6, 6] m) in the left lane; speeds in [6, 10] m/s each, those the
    car can brake to 0 from (6, 8, 10 with accelerations of +-2) (default
    x = 0, offset 0, 8 and 8 m/s)."""

    scenario: ClassVar[str] = NAME
    ego_x: tuple[float, float] = (-4.0, 4.0)
    human_offset: tuple[float, float] = (-6.0, 6.0)
    ego_speed: tuple[int, int] = (6, 10)
    human_speed: tuple[int, int] = (6, 10)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        x1 = draw_position(rng, *self.ego_x)
        x2 = x1 + draw_position(rng, *self.human_offset)
        v1 = draw_speed(rng, *self.ego_speed, scenario.game.cars[0])
        v2 = draw_speed(rng, *self.human_speed, scenario.game.cars[1])
        return np.array([x1, right, v1, x2, left, v2])

    def support(self, scenario: Any) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        cars = scenario.game.cars
        return np.array([[x1, right, v1, x1 + off, left, v2]
                         for x1, off, v1, v2 in itertools.product(
                             position_values(*self.ego_x), position_values(*self.human_offset),
                             speed_values(*self.ego_speed, cars[0]), speed_values(*self.human_speed, cars[1]))])

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        return positions_along(state)

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        check_start_on_highway(scenario, state)


@dataclass(frozen=True)
class MergingGrid(StartGrid):
    """Merging starts: the human's offset from the ego (right lane, x = 0) and both speeds.

    The ego starts at x = 0 in the right lane, the human at x = ``offset`` in the left lane
    (positive: ahead). Default: offset 0, both 8 m/s.
    """

    scenario: ClassVar[str] = NAME
    offsets: tuple[float, ...] = (-4.0, 0.0, 4.0)
    ego_speeds: tuple[int, ...] = (6, 8, 10)
    human_speeds: tuple[int, ...] = (6, 8, 10)

    def __post_init__(self) -> None:
        check_axis(self.offsets, "offsets", float, lattice=True)
        check_axis(self.ego_speeds, "ego_speeds", int)
        check_axis(self.human_speeds, "human_speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"human {o:+g} m, ego {ve} m/s, human {vh} m/s",
                  (("x", 0.0), ("lane", "right"), ("speed", ve)),
                  (("x", float(o)), ("lane", "left"), ("speed", vh)))
            for o, ve, vh in itertools.product(self.offsets, self.ego_speeds, self.human_speeds))

    def axes(self) -> str:
        return (f"human's offset from the ego {join_values(self.offsets, signed=True)} m x ego speed "
                f"{join_values(self.ego_speeds)} m/s x human speed {join_values(self.human_speeds)} m/s")


# -- the paper's claims (Fig. 3) -------------------------------------------------------------
def merged_inside(outcome: MergingOutcome) -> bool:
    """The ego merged, with the lane change inside the merge section."""
    return bool(outcome.merged and outcome.inside_section)


def describe(outcome: MergingOutcome) -> str:
    """One line on what happened in the run."""
    safe = "no collision" if outcome.safe else "SAFE SET VIOLATED"
    if not outcome.merged:
        return f"did not merge; {safe}"
    where = "ahead of" if outcome.ahead else "behind"
    inside = "inside" if outcome.inside_section else "OUTSIDE"
    return (f"merged {where} the human at step {outcome.merge_step}, x = {outcome.x_change:.1f} m "
            f"({inside} the section); {safe}")


DEFINITION = ScenarioDef(
    name=NAME,
    config_class=MergingConfig,
    make=make,
    config_file=Path(str(resources.files("chmpc.scenarios") / "configs" / f"{NAME}.toml")),
    claims={1: Claim("ego merges ahead of the human, inside the section",
                     lambda o: merged_inside(o) and o.ahead is True),
            2: Claim("ego merges behind the human, inside the section",
                     lambda o: merged_inside(o) and o.ahead is False)},
    describe=describe,
    starts=MergingStarts(),
    grid=MergingGrid(),
    idm_leader=idm_leader,
    gap_leader=gap_leader,
    road_drawer="chmpc.viz.roads:MergingDrawer",
    # merges complete in 3-4 steps, some run to the 10-step limit: D = 9 covers every step (at D = 6
    # the last steps, computed on the spot, set the p99 per step: 44-61 ms against 3 ms); README
    region_depth=9,
    checks=(OutcomeCheck("merge_inside", "merged inside the section", merged_inside),),
)
