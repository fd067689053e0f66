"""The overtaking scenario of Section V-B.

The ego, in the left (passing) lane, overtakes the human in the right lane. The paper's reward

    R^i = 8 s^{i,x} - s^{i,y}

rewards progress and penalizes staying in the passing lane; the safe set is Eq.
safety_overtake. The human's top speed is below the ego's, so an overtake is possible.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.scenarios.base import trajectory_safety
from chmpc.scenarios.config import DrivingConfig
from chmpc.scenarios.definition import Claim, LevelComparison, ScenarioDef
from chmpc.scenarios.grid import Start, StartGrid, check_axis, join_values
from chmpc.scenarios.level0_kernels import PROGRESS_CX_MINUS_Y, KernelSpec
from chmpc.scenarios.highway import (HighwayGame, highway_kernel_spec, HighwayRoadConfig, HighwayStart,
                                   check_start_on_highway, check_start_on_road, gap_leader, idm_leader,
                                   make_highway_road, positions_along)
from chmpc.scenarios.starts import StartDistribution, draw_position, draw_speed, position_values, speed_values
from chmpc.scenarios.road import Highway
from chmpc.core.game import FloatArray
from chmpc.core.validation import require

NAME = "overtaking"


@dataclass(frozen=True)
class OvertakingConfig(DrivingConfig):
    """Everything the overtaking scenario leaves open, validated on construction."""

    NAME: ClassVar[str] = NAME

    initial: HighwayStart
    road: HighwayRoadConfig

    def check_scenario(self) -> None:
        road = self.roadway
        require(self.human.v_max < self.ego.v_max, "human.v_max",
                 f"must be below the ego's v_max={self.ego.v_max} (the paper's premise), "
                 f"got {self.human.v_max}")
        require(self.initial.human.lane == "right", "initial.human.lane",
                 "must be 'right': the human keeps the travelling lane")
        check_start_on_road(self.initial, road)

    @property
    def roadway(self) -> Highway:
        return make_highway_road(self.road)


class OvertakingGame(HighwayGame):
    """R^i = 8 s^{i,x} - s^{i,y}; Eq. safety_overtake."""

    def __init__(self, config: OvertakingConfig) -> None:
        super().__init__(config.roadway, config.ego, config.human, config.safety, config.reward,
                         config.level0, config.solver.to_spec(), config.episode.dt)

    def progress(self, player: int, x: FloatArray, y: FloatArray) -> FloatArray:
        """R^i = 8 s^{i,x} - s^{i,y}."""
        return 8.0 * x - y

    def kernel_spec(self) -> KernelSpec:
        """progress above and HighwayGame's pair_safe / exact_pair_safe for the compiled level-0 planner."""
        return highway_kernel_spec(self, (PROGRESS_CX_MINUS_Y, PROGRESS_CX_MINUS_Y), 8.0)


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

    def completed_at(self, states, ego_actions, env_actions) -> int | None:  # noqa: ANN001
        """The first step with the ego back in the right lane, ahead of the human."""
        back = np.flatnonzero(self._returned(np.asarray(states, dtype=np.float64).reshape(-1, 6)))
        return int(back[0]) if len(back) else None


def make(config: OvertakingConfig) -> tuple[OvertakingGame, FloatArray, OvertakingTask]:
    game = OvertakingGame(config)
    return game, game.initial_state(config.initial), OvertakingTask(game)


# -- the campaign start distribution and the robustness grid --------------------------------
@dataclass(frozen=True)
class OvertakingStarts(StartDistribution):
    """The human at x = 0 in the right lane, the ego ``gap`` in [2, 12] m behind it in the
    passing lane; ego speed in [9, 12] m/s, human speed in [6, 9] m/s, those the car can brake
    to 0 from (10, 12 and 6, 8 with accelerations of +-2) (default gap 6 m, 10 and
    8 m/s)."""

    scenario: ClassVar[str] = NAME
    gap: tuple[float, float] = (2.0, 12.0)
    ego_speed: tuple[int, int] = (9, 12)
    human_speed: tuple[int, int] = (6, 9)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        g = draw_position(rng, *self.gap)
        v1 = draw_speed(rng, *self.ego_speed, scenario.game.cars[0])
        v2 = draw_speed(rng, *self.human_speed, scenario.game.cars[1])
        return np.array([-g, left, v1, 0.0, right, v2])

    def support(self, scenario: Any) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        cars = scenario.game.cars
        return np.array([[-g, left, v1, 0.0, right, v2]
                         for g, v1, v2 in itertools.product(position_values(*self.gap),
                                                            speed_values(*self.ego_speed, cars[0]),
                                                            speed_values(*self.human_speed, cars[1]))])

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        return positions_along(state)

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        check_start_on_highway(scenario, state)


@dataclass(frozen=True)
class OvertakingGrid(StartGrid):
    """Overtaking starts: the gap the ego (left lane) is behind the human (right lane, x = 0).

    The ego starts at x = -gap in the passing lane at ``ego speed``, the human at x = 0 in
    the right lane at ``human speed``. Default: gap 6 m, 10 m/s vs 8 m/s.
    """

    scenario: ClassVar[str] = NAME
    gaps: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0, 10.0)
    ego_speeds: tuple[int, ...] = (10, 12)
    human_speeds: tuple[int, ...] = (6, 8)

    def __post_init__(self) -> None:
        check_axis(self.gaps, "gaps", float, lattice=True)
        check_axis(self.ego_speeds, "ego_speeds", int)
        check_axis(self.human_speeds, "human_speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"gap {g:g} m, ego {ve} m/s, human {vh} m/s",
                  (("x", -float(g)), ("lane", "left"), ("speed", ve)),
                  (("x", 0.0), ("lane", "right"), ("speed", vh)))
            for g, ve, vh in itertools.product(self.gaps, self.ego_speeds, self.human_speeds))

    def axes(self) -> str:
        return (f"gap behind the human {join_values(self.gaps)} m x ego speed {join_values(self.ego_speeds)} m/s"
                f" x human speed {join_values(self.human_speeds)} m/s")


# -- the paper's claims (Fig. 2) -------------------------------------------------------------
def overtake_quicker(against_level1: OvertakingOutcome, against_level2: OvertakingOutcome) -> bool:
    """Fewer steps in the passing lane against level-1 than against level-2 (both completed)."""
    return bool(against_level1.completed and against_level2.completed
                and against_level1.steps_in_passing_lane < against_level2.steps_in_passing_lane)


def describe(outcome: OvertakingOutcome) -> str:
    """One line on what happened in the run."""
    safe = "no collision" if outcome.safe else "SAFE SET VIOLATED"
    if not outcome.completed:
        return f"overtake not completed; {safe}"
    return (f"overtook, back in the right lane at step {outcome.return_step} after "
            f"{outcome.steps_in_passing_lane} steps in the passing lane; {safe}")


DEFINITION = ScenarioDef(
    name=NAME,
    config_class=OvertakingConfig,
    make=make,
    config_file=Path(str(resources.files("chmpc.scenarios") / "configs" / f"{NAME}.toml")),
    claims={1: Claim("ego overtakes and returns to the right lane (sooner than against level-2)",
                     lambda o: bool(o.completed)),
            2: Claim("ego overtakes and returns to the right lane (later than against level-1)",
                     lambda o: bool(o.completed))},
    describe=describe,
    starts=OvertakingStarts(),
    grid=OvertakingGrid(),
    idm_leader=idm_leader,
    gap_leader=gap_leader,
    road_drawer="chmpc.viz.roads:HighwayDrawer",
    region_depth=8,  # overtakes complete in 3-5 steps; about 27 s, 157 MB
    comparisons=(LevelComparison("quicker", "quicker vs level-1 than vs level-2", (1, 2), overtake_quicker),),
)
