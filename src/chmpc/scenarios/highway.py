"""What the two highway scenarios (overtaking, merging) share.

Both cars drive east (+x) on a two-lane highway (:class:`chmpc.scenarios.road.Highway`). The ego
chooses an acceleration and whether to change lane (U^1 = A x {keep, change}); the human only
accelerates (U^2 = A), as in the paper's figures where the human keeps its lane. The pairwise
safe set is that of Eq. safety_overtake (also the first bracket of Eq. safety_merge):

    |s^{1,x} - s^{2,x}| >= 1.6 l_car   or   |s^{1,y} - s^{2,y}| >= w_lane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from chmpc.scenarios.base import GEOMETRY_TOL, CarModel, DrivingGame, RoadBox
from chmpc.scenarios.config import (CarConfig, Level0Config, LaneStart, RewardConfig, SafetyConfig)
from chmpc.scenarios.exact import StepPath, highway_step_pair_safe
from chmpc.scenarios.level0_kernels import PAIR_HIGHWAY, KernelSpec
from chmpc.scenarios.road import Highway
from chmpc.scenarios.vehicle import ActionSet
from chmpc.core.errors import ConfigError
from chmpc.core.validation import require
from chmpc.core.game import BoolArray, FloatArray, GameSpec


@dataclass(frozen=True)
class HighwayRoadConfig:
    """Lane width [m] and the modelled x extent [m]."""

    lane_width: float
    x_min: float
    x_max: float

    def highway(self) -> Highway:
        return Highway(self.lane_width, self.x_min, self.x_max)


@dataclass(frozen=True)
class HighwayStart:
    """Both cars' initial x, lane and speed."""

    ego: LaneStart
    human: LaneStart


def check_start_on_road(start: HighwayStart, road: Highway) -> None:
    for who in ("ego", "human"):
        x = getattr(start, who).x
        require(road.x_min <= x <= road.x_max, f"initial.{who}.x",
                 f"must lie within [{road.x_min}, {road.x_max}], got {x}")


def make_highway_road(road: HighwayRoadConfig) -> Highway:
    try:
        return road.highway()
    except ConfigError as err:
        raise ConfigError(f"road.{err.field}", err.problem) from None


class HighwayGame(DrivingGame):
    """Two cars on a highway; the pairwise safe set of Eq. safety_overtake."""

    def __init__(self, road: Highway, ego: CarConfig, human: CarConfig, safety: SafetyConfig,
                 reward: RewardConfig, level0: Level0Config, spec: GameSpec, dt: float) -> None:
        lanes = road.lane_centres
        ego_car = CarModel(ActionSet.build(ego.accelerations, lane_changes=True),
                           ego.v_min, ego.v_max, (1.0, 0.0), lanes, dt)
        human_car = CarModel(ActionSet.build(human.accelerations, lane_changes=False),
                             human.v_min, human.v_max, (1.0, 0.0), None, dt)
        super().__init__(ego_car, human_car, safety, reward, level0, spec)
        self.highway = road
        self.separation = safety.separation

    def pair_safe(self, x1: FloatArray, y1: FloatArray, x2: FloatArray, y2: FloatArray) -> BoolArray:
        """|dx| >= 1.6 l_car or |dy| >= w_lane (Eq. safety_overtake), lane offsets to 1e-9 m."""
        far = np.abs(x1 - x2) >= self.separation
        apart = np.abs(y1 - y2) >= self.highway.lane_width - GEOMETRY_TOL
        return far | apart

    def exact_pair_safe(self, p1: StepPath, p2: StepPath) -> BoolArray:
        """Eq. safety_overtake at every t of the step, lane changes at lane_change_at (closed form)."""
        return highway_step_pair_safe(p1, p2, self.separation, self.highway.lane_width,
                                      GEOMETRY_TOL, self.safety.lane_change_at)

    def in_lane(self, y: FloatArray, lane: str) -> BoolArray:
        """Whether y is the centre of the named lane ("right" or "left")."""
        centre = self.highway.right_lane_y if lane == "right" else self.highway.left_lane_y
        return np.abs(np.asarray(y) - centre) <= GEOMETRY_TOL

    def road_box(self, player: int) -> RoadBox:
        """The modelled highway, x_min <= x <= x_max and both lanes 0 <= y <= 2 w_lane, for
        either car."""
        return (self.highway.x_min, self.highway.x_max), (0.0, 2.0 * self.highway.lane_width)

    def initial_state(self, start: HighwayStart) -> FloatArray:
        lane_y = {"right": self.highway.right_lane_y, "left": self.highway.left_lane_y}
        return np.array([start.ego.x, lane_y[start.ego.lane], float(start.ego.speed),
                         start.human.x, lane_y[start.human.lane], float(start.human.speed)])


def idm_leader(game: HighwayGame, state: FloatArray, params: Any) -> tuple[float | None, float]:
    """The human keeps its lane (U^2 = A); its leader is the ego when the ego is in the
    human's lane and ahead (x^1 > x^2), at the gap x^1 - x^2 - l_car; else a free road."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    same_lane = abs(s[1] - s[4]) < game.highway.lane_width - GEOMETRY_TOL
    if same_lane and s[0] > s[3]:
        return float(s[0] - s[3] - game.safety.car_length), float(s[2])
    return None, 0.0


def gap_leader(game: HighwayGame, state: FloatArray, params: Any) -> tuple[float | None, float]:
    """Critical-gap acceptance of the ego's lane change into the human's lane.

    The human sees the ego's lead in time, tau = (x^1 - x^2) / v^2: how long it would take to
    reach the ego's place. It concedes the lane when the ego leads by more than the critical
    gap t_c = ``params.critical_gap`` [s] (x^1 - x^2 > t_c v^2; t_c = 0: whoever is ahead goes
    first, the zipper rule), and then follows the ego as its leader as if the ego had already
    changed lane (gap x^1 - x^2 - l_car, the ego's speed), opening the gap; otherwise it drives
    on as on a free road and the ego has to go behind. A leader in its own lane is followed as
    in :func:`idm_leader`."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    lead = float(s[0] - s[3])
    same_lane = abs(s[1] - s[4]) < game.highway.lane_width - GEOMETRY_TOL
    if lead > 0.0 and (same_lane or lead > params.critical_gap * float(s[5])):
        return lead - game.safety.car_length, float(s[2])
    return None, 0.0


def positions_along(state: FloatArray) -> tuple[float, ...]:
    """Both cars' x (the coordinates on the start lattice)."""
    return (float(state[0]), float(state[3]))


def check_start_on_highway(scenario: Any, s: FloatArray) -> None:
    """Both cars within the modelled x extent on a lane centre, the human in its packaged lane."""
    highway = scenario.game.highway
    for i, who in ((0, "ego"), (3, "human")):
        if not highway.x_min <= s[i] <= highway.x_max:
            raise ConfigError(f"start.{who}.x", f"must lie in [{highway.x_min}, {highway.x_max}], got {s[i]}")
        if min(abs(s[i + 1] - c) for c in highway.lane_centres) > GEOMETRY_TOL:
            raise ConfigError(f"start.{who}.y", f"must be a lane centre {highway.lane_centres}, got {s[i + 1]}")
    if s[4] != scenario.x0[4]:
        raise ConfigError("start.human.y", f"the human starts in its packaged lane (y = {scenario.x0[4]}), got {s[4]}")


def highway_kernel_spec(game: HighwayGame, progress: tuple[int, int], coef: float) -> KernelSpec:
    """HighwayGame's pair_safe / exact_pair_safe (Eq. safety_overtake) in the compiled level-0
    planner's terms, with a subclass's reward (``progress``, ``coef``: KernelSpec's)."""
    return KernelSpec(PAIR_HIGHWAY, float(game.separation), progress, float(coef),
                      lane_width=float(game.highway.lane_width), lane_tol=GEOMETRY_TOL,
                      lane_change_at=float(game.safety.lane_change_at))
