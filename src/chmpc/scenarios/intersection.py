"""The intersection scenario of Section V-A.

The ego drives east along y = 0, the human north along x = 0 (see
:class:`chmpc.scenarios.road.Intersection`); both go straight through. The paper's reward is

    R^1 = s^{1,x},    R^2 = s^{2,y},

and the safe set is Omega = {(s^1, s^2) : ||s^1 - s^2||_2 >= 1.2 l_car}, imposed through the
chance constraint Eq. AV_chance with probability 0.99 over N = 3 steps.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.scenarios.base import CarModel, DrivingGame, RoadBox, trajectory_safety
from chmpc.scenarios.config import DrivingConfig, RoadStart
from chmpc.scenarios.level0_kernels import PAIR_DISTANCE, PROGRESS_X, PROGRESS_Y, KernelSpec
from chmpc.scenarios.definition import Claim, ScenarioDef
from chmpc.scenarios.exact import StepPath, intersection_step_pair_safe
from chmpc.scenarios.grid import Start, StartGrid, check_axis, join_values
from chmpc.scenarios.road import Intersection
from chmpc.scenarios.starts import StartDistribution, draw_position, draw_speed, position_values, speed_values
from chmpc.scenarios.terminal import ego_final_rows, stopping_distances
from chmpc.scenarios.vehicle import ActionSet, braking_distance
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
class IntersectionConfig(DrivingConfig):
    """Everything the intersection scenario leaves open, validated on construction."""

    NAME: ClassVar[str] = NAME

    initial: IntersectionStart
    road: IntersectionRoadConfig

    def check_scenario(self) -> None:
        road = self.roadway  # validates the geometry
        for who in ("ego", "human"):
            pos = getattr(self.initial, who).position
            if not -road.approach <= pos <= road.approach:
                raise ConfigError(f"initial.{who}.position",
                                  f"must lie on the road, within +-{road.approach} m, got {pos}")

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
        dt = config.episode.dt
        ego = CarModel(ActionSet.build(config.ego.accelerations, lane_changes=False),
                       config.ego.v_min, config.ego.v_max, road.ego_heading, dt=dt)
        human = CarModel(ActionSet.build(config.human.accelerations, lane_changes=False),
                         config.human.v_min, config.human.v_max, road.human_heading, dt=dt)
        super().__init__(ego, human, config.safety, config.reward, config.level0,
                         config.solver.to_spec())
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

    def exact_pair_safe(self, p1: StepPath, p2: StepPath) -> BoolArray:
        """||s^1(t) - s^2(t)|| >= separation at every t of the step (closed form)."""
        return intersection_step_pair_safe(p1, p2, self.separation)

    def kernel_spec(self) -> KernelSpec:
        """progress, pair_safe and exact_pair_safe above for the compiled level-0 planner."""
        return KernelSpec(PAIR_DISTANCE, float(self.separation), (PROGRESS_X, PROGRESS_Y))

    def ego_terminal_ok(self, state: FloatArray, horizon: int) -> BoolArray:
        """The terminal set (chmpc.scenarios.terminal): the ego ends the horizon past the
        human's road x = x^2 (the human's lane, constant along its road) by the safe distance
        (x_N - x^2 >= separation: moving on, it only gets farther from every point of that
        road), or able to stop at least the safe distance before it (x_N - x^2 + d_stop(v_N) <=
        -separation, d_stop the least stopping distance through unmasked accelerations); or the
        human is already past the ego's road y = y^1 by the safe distance (y^2 - y^1 >=
        separation) and cannot reverse (v_min >= 0), so whatever either car does it stays that
        far from every point of the ego's road. The ego on its road at x is |x - x^2| from
        every point of the human's, so either way ||s^1 - s^2|| >= separation can be kept for
        good, whatever the human does."""
        end = ego_final_rows(self, state, horizon)
        stop = stopping_distances(self.cars[0])
        d_stop = np.array([stop.get(float(v), np.inf) for v in end[:, 2]])
        x = end[:, 0] - end[:, 3]
        row = np.asarray(state, dtype=np.float64).reshape(-1)
        human_past = self.cars[1].v_min >= 0.0 and row[4] - row[1] >= self.separation
        return (x >= self.separation) | (x + d_stop <= -self.separation) | human_past

    def road_box(self, player: int) -> RoadBox:
        """Each car's two-lane road up to ``approach`` m from the conflict point (see
        :class:`chmpc.scenarios.road.Intersection`): the ego's east-west, the human's north-south."""
        (cx, cy), hw, a = self.road.centre, self.road.road_half_width, self.road.approach
        if player == 1:
            return (-a, a), (cy - hw, cy + hw)
        return (cx - hw, cx + hw), (-a, a)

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

    def completed_at(self, states, ego_actions, env_actions) -> int | None:  # noqa: ANN001
        """The first step with the ego past the conflict point by the safe distance."""
        s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        return _first(s[:, 0] >= self.game.separation)


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


def make(config: IntersectionConfig) -> tuple[IntersectionGame, FloatArray, IntersectionTask]:
    game = IntersectionGame(config)
    return game, game.initial_state(config.initial), IntersectionTask(game)


# -- the campaign start distribution and the robustness grid --------------------------------
@dataclass(frozen=True)
class IntersectionStarts(StartDistribution):
    """The ego ``ego_distance`` in [18, 32] m before the conflict point, the human
    ``ego_distance + human_offset`` (offset in [-4, 4] m), speeds in [5, 8] m/s each, those
    the car can brake to 0 from (6 and 8 with accelerations of +-2 and +-4) (default
    25 m, offset 0, 8 and 8 m/s): every start a genuine conflict (both reach the crossing
    together within a few seconds) from which the ego can still brake to a stop (4 m/s^2 from
    8 m/s takes 8 m), spanning the robustness grid with some room."""

    scenario: ClassVar[str] = NAME
    ego_distance: tuple[float, float] = (18.0, 32.0)
    human_offset: tuple[float, float] = (-4.0, 4.0)
    ego_speed: tuple[int, int] = (5, 8)
    human_speed: tuple[int, int] = (5, 8)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        d1 = draw_position(rng, *self.ego_distance)
        d2 = d1 + draw_position(rng, *self.human_offset)
        v1 = draw_speed(rng, *self.ego_speed, scenario.game.cars[0])
        v2 = draw_speed(rng, *self.human_speed, scenario.game.cars[1])
        return np.array([-d1, 0.0, v1, 0.0, -d2, v2])

    def support(self, scenario: Any) -> FloatArray:
        cars = scenario.game.cars
        return np.array([[-d1, 0.0, v1, 0.0, -(d1 + off), v2]
                         for d1, off, v1, v2 in itertools.product(
                             position_values(*self.ego_distance), position_values(*self.human_offset),
                             speed_values(*self.ego_speed, cars[0]), speed_values(*self.human_speed, cars[1]))])

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        return (float(state[0]), float(state[4]))

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        approach = scenario.game.road.approach
        s = state
        if not (s[1] == 0.0 and s[3] == 0.0 and abs(s[0]) <= approach and abs(s[4]) <= approach):
            raise ConfigError("start", f"{s.tolist()} is not on the two roads (within +-{approach} m)")


@dataclass(frozen=True)
class IntersectionGrid(StartGrid):
    """Intersection starts: distance to the conflict point, offset between the cars, speed.

    The ego starts ``distance`` m before the conflict point, the human ``distance + offset``
    m before it (a positive offset: the human is further away); both at ``speed`` m/s.
    Default 25 m, offset 0, 8 m/s.
    """

    scenario: ClassVar[str] = NAME
    distances: tuple[float, ...] = (20.0, 25.0, 30.0)
    offsets: tuple[float, ...] = (-2.0, 0.0, 2.0)
    speeds: tuple[int, ...] = (6, 8)

    def __post_init__(self) -> None:
        check_axis(self.distances, "distances", float, lattice=True)
        check_axis(self.offsets, "offsets", float, lattice=True)
        check_axis(self.speeds, "speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"ego {d:g} m, human {d + o:g} m before the crossing, both {v} m/s",
                  (("position", -float(d)), ("speed", v)), (("position", -float(d + o)), ("speed", v)))
            for d, o, v in itertools.product(self.distances, self.offsets, self.speeds))

    def axes(self) -> str:
        return (f"ego's distance to the conflict point {join_values(self.distances)} m x human's extra "
                f"distance {join_values(self.offsets, signed=True)} m x speed (both) {join_values(self.speeds)} m/s")


# -- the Intelligent Driver Model's leader: gap acceptance -----------------------------------
def idm_leader(game: IntersectionGame, state: FloatArray, params: Any) -> tuple[float | None, float]:
    """Gap acceptance at the crossing: the human's conflict zone begins ``separation`` before
    the conflict point (y^2 = -separation). The human yields, i.e. follows a virtual stopped
    car at the zone's edge (gap -separation - y^2, leader speed 0), when the ego is in its own
    conflict zone (|x^1| <= separation) or would reach it within ``params.critical_gap``
    seconds at its current speed, and the human can still stop before the zone (its braking
    distance at full braking |min A| does not exceed the gap). Otherwise the road is free."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    sep = float(game.separation)
    x1, v1, y2, v2 = float(s[0]), float(s[2]), float(s[4]), float(s[5])
    gap = -sep - y2
    decel = -float(game.cars[1].actions.accel_array.min())
    can_stop = gap > 0.0 and braking_distance(v2, decel, game.dt) <= gap
    if not can_stop:
        return None, 0.0
    ego_in_zone = -sep <= x1 <= sep
    ego_soon = x1 < -sep and v1 > 0.0 and (-sep - x1) / v1 < params.critical_gap
    if ego_in_zone or ego_soon:
        return gap, 0.0
    return None, 0.0


def gap_leader(game: IntersectionGame, state: FloatArray, params: Any) -> tuple[float | None, float]:
    """Critical-gap acceptance by arrival times: first come, first served.

    Each car's time to reach its conflict zone (the ``separation`` before the conflict
    point) at its current speed, T^i = (-separation - s^i) / v^i (0 inside the zone, infinite
    when stopped before it). The human yields, i.e. follows a virtual stopped car at its
    zone's edge as in :func:`idm_leader`, when the ego leads it by more than the critical gap
    t_c = ``params.critical_gap`` [s] (T^2 - T^1 > t_c; t_c = 0: whoever arrives first goes
    first), the ego has not yet left its own zone, and the human can still stop before the
    zone. Otherwise the road is free."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    sep = float(game.separation)
    x1, v1, y2, v2 = float(s[0]), float(s[2]), float(s[4]), float(s[5])
    gap = -sep - y2
    decel = -float(game.cars[1].actions.accel_array.min())
    if x1 > sep or not (gap > 0.0 and braking_distance(v2, decel, game.dt) <= gap):
        return None, 0.0
    t1 = _arrival_time(-sep - x1, v1)
    t2 = _arrival_time(gap, v2)
    ego_leads = math.isfinite(t1) and (not math.isfinite(t2) or t2 - t1 > params.critical_gap)
    return (gap, 0.0) if ego_leads else (None, 0.0)


def _arrival_time(distance: float, speed: float) -> float:
    """Seconds to cover ``distance`` [m] at ``speed`` (0 when already there, inf when stopped)."""
    if distance <= 0.0:
        return 0.0
    return distance / speed if speed > 0.0 else math.inf


# -- the paper's claims (Fig. 1) -------------------------------------------------------------
def describe(outcome: IntersectionOutcome) -> str:
    """One line on what happened in the run."""
    safe = "no collision" if outcome.safe else "SAFE SET VIOLATED"
    who = {"ego": "ego crossed first", "human": "human crossed first", None: "nobody crossed"}
    return (f"{who[outcome.first]} (ego at step {outcome.ego_cross_step}, human at step "
            f"{outcome.human_cross_step}); {safe}")


DEFINITION = ScenarioDef(
    name=NAME,
    config_class=IntersectionConfig,
    make=make,
    config_file=Path(str(resources.files("chmpc.scenarios") / "configs" / f"{NAME}.toml")),
    claims={1: Claim("ego crosses first", lambda o: o.first == "ego"),
            2: Claim("ego yields: human crosses first", lambda o: o.first == "human")},
    describe=describe,
    starts=IntersectionStarts(),
    grid=IntersectionGrid(),
    idm_leader=idm_leader,
    gap_leader=gap_leader,
    road_drawer="chmpc.viz.roads:IntersectionDrawer",
    region_depth=10,  # episodes complete in 5-8 steps (README findings); the tables build in about 22 s to 160 MB
)
