"""The state mapping: highway-env's vehicles onto a chmpc state row (x1, y1, v1, x2, y2, v2).

The mapping reads exact states from ``env.road.vehicles`` (not the normalised observation):
``position``, ``speed``, ``lane_index``, ``route``. It chooses which of highway-env's cars is
the game's human (the game has two players; the others are not in the model) and expresses
both cars in the game's frame. The row is continuous; :class:`chmpc.gym.CHPolicy` projects
it onto the game's lattice (:mod:`chmpc.gym.projection`) and reports the error, which here
includes everything the frame does not represent (a lateral offset from a lane centre, a
lane change under way).

- **Intersection** (:class:`IntersectionMapping`): each car's route is a path with arc length
  (:class:`~chmpc.adapters.highway_env.geometry.RoutePath`); where the ego's path and a car's
  path cross is that pair's conflict point, the game's origin. The row is (s1 - s1*, lateral
  offset of the ego, v1, -lateral offset of the human, s2 - s2*, v2): signed arc lengths past
  the conflict point along each route, so the game's right angle stands for highway-env's
  crossing angle (90 degrees for the straight crossings). The human is the crossing car that
  reaches the conflict point first, among those neither it nor the ego has passed by the
  safe distance; it is kept while it has not passed, then the next such car is taken (the
  policy restarts its belief for a new driver: :attr:`MappedState.new_human`). Cars whose
  paths do not cross the ego's (the opposite road going straight, a car in the ego's own
  lane, a car joining the ego's exit lane) are not in the game. With no crossing car the human
  is a phantom parked past the crossing (x2 = 0, y2 = approach, speed 0), so the game sees a
  free road; the ego's origin is then the point of its route nearest the intersection's centre.
  For the traffic guard every other car whose route comes near the ego's also gets its conflict
  set along both routes (:meth:`IntersectionMapping.grid`, highway-env's lanes and rectangles:
  a turn's arc at any angle, corners cut as highway-env cuts them).
- **Overtaking** (:class:`OvertakingMapping`): x is highway-env's x minus the human's x at the
  start (the game is invariant to a shift along the road, but not mid-episode: the belief
  update compares consecutive rows). The human is the nearest car ahead of the ego at the
  start, kept for the episode. Lanes are mapped relative to the human's: its lane is the game's
  right lane (y = w / 2), the other lane the left (y = 3 w / 2), so the game's "back in the right
  lane, ahead" is "in front of the overtaken car, in its lane", on whichever side it drives,
  and follows it if MOBIL moves it.
- **Merge** (:class:`MergeMapping`): x is highway-env's x minus
  :data:`~chmpc.adapters.highway_env.configs.MERGE_X_OFFSET` (the parallel section 230-310 m is
  the game's 20-100 m); y is 10 - y on highway-env's straight lanes (the ramp's section at
  y = 8 is the game's right lane at 2, the main road's right lane at 4 its left lane at 6), and
  on the ramp's curved approach 2 minus the offset from the ramp's centre line. The human is
  the main road's right-lane car nearest the ego at the start, kept for the episode.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any
from weakref import WeakKeyDictionary

import numpy as np

from chmpc.adapters.highway_env.configs import MERGE_X_OFFSET
from chmpc.adapters.highway_env.geometry import RoutePath, crossing, joining
from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.scenarios import Scenario
from chmpc.scenarios.conflicts import PathConflict, conflict_grid


#: Cars farther than this [m] along the road from the ego are left out of the traffic rows.
TRAFFIC_RANGE = 120.0
#: The arc step [m] of the intersection's conflict grids, and the margin [m] each car's
#: rectangle is grown by there (the grid's half step and the path-following error).
CONFLICT_STEP = 0.5
CONFLICT_MARGIN = 0.5


@dataclass(frozen=True, eq=False)
class MappedState:
    """The row (x1, y1, v1, x2, y2, v2) in the game's frame, the highway-env vehicle mapped as
    the human (None: none, a phantom), whether it is another driver than at the last
    mapping (the first mapping of an episode is not), and the ``traffic``: rows (x, y, v, a)
    in the game's frame of the other cars the game does not model, for the traffic guard
    (:func:`chmpc.scenarios.traffic.clear_of_traffic`; empty when there are none);
    ``crossing``: rows (x, y, v, a) of the cars other than the human that cross the ego's path
    (the intersection; :func:`chmpc.scenarios.traffic.clear_of_crossing`), each at its own
    crossing's x in the game's plane; ``human_row``: the human as a row of the guard, a traffic
    row where it drives in the ego's lanes (the highway, the merge), a crossing row at the
    intersection (``human_crosses``; None with no human); ``conflicts``: at the intersection, the
    cars other than the human whose paths come near the ego's, each with its conflict set along
    both paths (:func:`chmpc.scenarios.conflicts.clear_of_conflicts`), and ``human_conflict``
    the human's."""

    row: FloatArray
    human: Any
    new_human: bool
    traffic: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    crossing: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    human_row: FloatArray | None = None
    human_crosses: bool = False
    conflicts: tuple[PathConflict, ...] = ()
    human_conflict: PathConflict | None = None


def acceleration(vehicle: Any) -> float:
    """The acceleration highway-env last commanded the vehicle (0 before its first action)."""
    action = getattr(vehicle, "action", None) or {}
    return float(action.get("acceleration", 0.0))


def traffic_rows(rows: list[tuple[float, float, float, float]]) -> FloatArray:
    """(k, 4) rows; speeds at least 0 (highway-env's IDM leaves a stopping car at a slightly
    negative speed, -0.01 m/s and the like, where the guard takes only speeds >= 0)."""
    out = np.array(rows, dtype=np.float64).reshape(-1, 4)
    out[:, 2] = np.maximum(out[:, 2], 0.0)
    return out


class Mapping(ABC):
    """highway-env's state onto one chmpc scenario's rows; :meth:`reset` at each episode start."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.human: Any = None

    @abstractmethod
    def reset(self, env: Any) -> MappedState:
        """Choose the human of a new episode and map its start."""

    @abstractmethod
    def map(self, env: Any) -> MappedState:
        """Map the current state."""


def route_lanes(vehicle: Any) -> list:
    """The lanes a vehicle will drive: its current lane, then its route's lanes that chain on."""
    net = vehicle.road.network
    current = vehicle.lane_index
    lanes = [net.get_lane(current)]
    for entry in vehicle.route or []:
        if entry[:2] == current[:2]:
            continue
        if entry[0] == current[1]:
            lanes.append(net.get_lane(entry))
            current = entry
    return lanes


class IntersectionMapping(Mapping):
    """Conflict-point coordinates along both routes (module docstring)."""

    def reset(self, env: Any) -> MappedState:
        self.ego = env.vehicle
        self.ego_path = RoutePath.from_lanes(route_lanes(self.ego))
        # Per car, at first sight: its route, crossing, join and conflict grid. Keyed by the car
        # itself, held weakly: highway-env removes cars that arrive and spawns new ones, which
        # may take a removed car's id().
        self.paths: WeakKeyDictionary[Any, RoutePath] = WeakKeyDictionary()
        self.crossings: WeakKeyDictionary[Any, tuple[float, float] | None] = WeakKeyDictionary()
        self.joins: WeakKeyDictionary[Any, tuple[float, float] | None] = WeakKeyDictionary()
        self.grids: WeakKeyDictionary[Any, BoolArray] = WeakKeyDictionary()
        self.ego_samples = self.ego_path.sample(CONFLICT_STEP)
        self.centre_s = self.ego_path.locate(np.zeros(2))[0]  # the phantom's crossing: nearest the centre
        self.human = None
        self.human = self.choose(env)
        return self.mapped(env, False)

    def conflict(self, vehicle: Any) -> tuple[float, float] | None:
        key = vehicle
        if key not in self.crossings:
            self.paths[key] = RoutePath.from_lanes(route_lanes(vehicle))
            self.crossings[key] = crossing(self.ego_path, self.paths[key])
        return self.crossings[key]

    def offsets(self, vehicle: Any) -> tuple[float, float, float, float]:
        """(ego's arc past the conflict, ego's lateral, car's arc past it, car's lateral)."""
        s_e_star, s_h_star = self.crossings[vehicle]
        s_e, lat_e = self.ego_path.locate(self.ego.position)
        s_h, lat_h = self.paths[vehicle].locate(vehicle.position)
        return s_e - s_e_star, lat_e, s_h - s_h_star, lat_h

    def choose(self, env: Any) -> Any:
        sep = self.scenario.game.separation
        if self.human is not None and self.human in env.road.vehicles:
            _, _, past, _ = self.offsets(self.human)
            if past < sep:
                return self.human  # still before or in the conflict zone: the same driver
        best, best_time = None, np.inf
        for v in env.road.vehicles:
            if v is self.ego or self.conflict(v) is None:
                continue
            ego_past, _, past, _ = self.offsets(v)
            if past >= sep or ego_past >= sep:
                continue
            arrival = max(-past, 0.0) / max(float(v.speed), 0.1)
            if arrival < best_time:
                best, best_time = v, arrival
        if best is None and self.human is not None and self.human in env.road.vehicles:
            return self.human  # nobody new: keep the one passed (its row is still the truth)
        return best

    def row(self) -> FloatArray:
        if self.human is None:
            s_e, lat_e = self.ego_path.locate(self.ego.position)
            approach = self.scenario.game.road.approach
            return np.array([s_e - self.centre_s, lat_e, self.ego.speed, 0.0, approach, 0.0])
        ego_past, lat_e, past, lat_h = self.offsets(self.human)
        return np.array([ego_past, lat_e, self.ego.speed, -lat_h, past, self.human.speed])

    def traffic(self, env: Any, row: FloatArray) -> FloatArray:
        """The cars on the ego's path (within half a lane of it, heading its way) other than the
        human: x = the ego's x plus the arc length between them along the ego's path; and the
        cars turning into it (:func:`~chmpc.adapters.highway_env.geometry.joining`) before they
        join, each where it would be on the ego's path at the same distance from the join
        (a virtual car, the usual projection of a merging car)."""
        s_e, _ = self.ego_path.locate(self.ego.position)
        half = self.scenario.game.road.lane_width / 2
        rows = []
        for v in env.road.vehicles:
            if v is self.ego or v is self.human:
                continue
            join = self.join(v)
            s_car = None if join is None else self.paths[v].locate(v.position)[0]
            if s_car is not None and s_car < join[1]:
                ahead = (join[0] - s_e) - (join[1] - s_car)  # along the ego's path, virtually
                if abs(ahead) < TRAFFIC_RANGE:
                    rows.append((row[0] + ahead, row[1], float(v.speed), acceleration(v)))
                continue
            s, lat = self.ego_path.locate(v.position)
            heading = np.array([np.cos(v.heading), np.sin(v.heading)])
            if (abs(lat) < half and abs(s - s_e) < TRAFFIC_RANGE and 0.0 <= s <= self.ego_path.length
                    and float(heading @ self.ego_path.heading_at(s)) > np.cos(np.pi / 4)):
                rows.append((row[0] + s - s_e, row[1], float(v.speed), acceleration(v)))
        return traffic_rows(rows)

    def join(self, vehicle: Any) -> tuple[float, float] | None:
        """Where the car's route joins the ego's path (arc lengths along both), cached per car."""
        key = vehicle
        if key not in self.joins:
            self.conflict(vehicle)  # its path
            self.joins[key] = joining(self.ego_path, self.paths[key])
        return self.joins[key]

    def crossing_rows(self, env: Any, row: FloatArray) -> FloatArray:
        """The cars other than the human whose routes cross the ego's path ahead of both, each at
        (its crossing's x in the game's frame less its lateral offset, its arc past the crossing,
        speed, acceleration): the game's plane, where the human drives along y."""
        sep = self.scenario.game.separation
        rows = []
        for v in env.road.vehicles:
            if v is self.ego or v is self.human or self.conflict(v) is None:
                continue
            ego_past, _, past, lat = self.offsets(v)
            if past < sep and ego_past < sep and -past < TRAFFIC_RANGE:
                rows.append((row[0] - ego_past - lat, past, float(v.speed), acceleration(v)))
        return traffic_rows(rows)

    def grid(self, vehicle: Any) -> BoolArray:
        """The car's conflict set with the ego along both paths (the ego's samples x the car's,
        :data:`CONFLICT_STEP` apart), cached per car; the car's samples on the ego's path and
        heading its way are left free (there it is a car ahead or behind on the ego's path,
        the traffic rows' case)."""
        key = vehicle
        if key not in self.grids:
            self.conflict(vehicle)  # its path
            points, headings = self.paths[key].sample(CONFLICT_STEP)
            size = (float(vehicle.LENGTH), float(vehicle.WIDTH))
            blocked = conflict_grid(*self.ego_samples, points, headings, size, CONFLICT_MARGIN)
            half = self.scenario.game.road.lane_width / 2
            for j, p in enumerate(points):
                s, lat = self.ego_path.locate(p)
                if abs(lat) < half and 0.0 <= s <= self.ego_path.length and \
                        float(headings[j] @ self.ego_path.heading_at(s)) > np.cos(np.pi / 4):
                    blocked[:, j] = False
            self.grids[key] = blocked
        return self.grids[key]

    def path_conflict(self, vehicle: Any, row: FloatArray, s_e: float) -> PathConflict | None:
        """The car's conflict set in the game's x and its own arc from where it is, its
        acceleration anywhere between 0 and its current one (one braking now, IDM yielding to
        another car, may drive on; one accelerating may hold its speed; how hard it may brake
        is the guard's assumption, ``Safeguards.car_brake``); None: no conflict left ahead of
        both. ``s_e``: the ego's arc along its path now."""
        blocked = self.grid(vehicle)
        s_c = self.paths[vehicle].locate(vehicle.position)[0]
        i0, j0 = max(int(np.floor(s_e / CONFLICT_STEP)), 0), max(int(np.floor(s_c / CONFLICT_STEP)), 0)
        if not blocked[i0:, j0:].any():
            return None
        a = acceleration(vehicle)
        return PathConflict(row[0] - s_e, -s_c, CONFLICT_STEP, blocked, max(float(vehicle.speed), 0.0), min(a, 0.0),
                            max(a, 0.0))

    def path_conflicts(self, env: Any, row: FloatArray, s_e: float) -> tuple[PathConflict, ...]:
        """Every car's but the ego's and the human's, within :data:`TRAFFIC_RANGE` of the ego."""
        out = []
        for v in env.road.vehicles:
            if v is self.ego or v is self.human or np.linalg.norm(v.position - self.ego.position) > TRAFFIC_RANGE:
                continue
            conflict = self.path_conflict(v, row, s_e)
            if conflict is not None:
                out.append(conflict)
        return tuple(out)

    def mapped(self, env: Any, new_human: bool) -> MappedState:
        row = self.row()
        human = None if self.human is None else traffic_rows([(row[3], row[4], row[5], acceleration(self.human))])[0]
        s_e = self.ego_path.locate(self.ego.position)[0]  # once for every car's conflict
        human_conflict = None if self.human is None else self.path_conflict(self.human, row, s_e)
        return MappedState(row, self.human, new_human, self.traffic(env, row), self.crossing_rows(env, row), human, True,
                           self.path_conflicts(env, row, s_e), human_conflict)

    def map(self, env: Any) -> MappedState:
        previous = self.human
        self.human = self.choose(env)
        return self.mapped(env, self.human is not previous)


class LaneMapping(Mapping):
    """A straight road: x is highway-env's x less :attr:`x_origin`, y is :meth:`y`, for the ego,
    the human and the traffic alike."""

    x_origin: float

    @abstractmethod
    def y(self, vehicle: Any) -> float:
        """The game's y of a car."""

    def row(self) -> FloatArray:
        e, h = self.ego, self.human
        return np.array([e.position[0] - self.x_origin, self.y(e), e.speed,
                         h.position[0] - self.x_origin, self.y(h), h.speed])

    def traffic(self, env: Any) -> FloatArray:
        """Every other car within range, in the game's frame."""
        return traffic_rows([(float(v.position[0]) - self.x_origin, self.y(v), float(v.speed), acceleration(v))
                             for v in env.road.vehicles if v is not self.ego and v is not self.human
                             and abs(float(v.position[0] - self.ego.position[0])) < TRAFFIC_RANGE])

    def map(self, env: Any) -> MappedState:
        row = self.row()
        return MappedState(row, self.human, False, self.traffic(env), human_row=traffic_rows(
            [(row[3], row[4], row[5], acceleration(self.human))])[0])


class OvertakingMapping(LaneMapping):
    """Lanes relative to the overtaken car's, x from its start (module docstring)."""

    def reset(self, env: Any) -> MappedState:
        self.ego = env.vehicle
        others = [v for v in env.road.vehicles if v is not self.ego]
        if not others:
            raise ConfigError("density", "the overtaking mapping needs a car to overtake")
        ahead = [v for v in others if v.position[0] > self.ego.position[0]]
        pool = ahead or others
        self.human = min(pool, key=lambda v: abs(v.position[0] - self.ego.position[0]))
        self.anchor = float(self.human.position[0])
        self.lane_width = float(self.scenario.game.highway.lane_width)
        return self.map(env)

    @property
    def x_origin(self) -> float:
        return self.anchor

    def y(self, vehicle: Any) -> float:
        """The game's y of a car: lanes relative to the human's (module docstring)."""
        w = self.lane_width
        lane_h = float(np.clip(np.round(self.human.position[1] / w), 0, 1)) * w  # its lane's centre
        side = 1.0 if lane_h == 0.0 else -1.0  # towards the other lane, in highway-env's y
        return w / 2 + side * (float(vehicle.position[1]) - lane_h)


class MergeMapping(LaneMapping):
    """The ramp as the game's right lane, the main road's right lane as its left (module
    docstring; the main road's left lane is beyond the game's lanes, so the traffic guard
    leaves its cars alone)."""

    x_origin = MERGE_X_OFFSET

    RAMP = (("j", "k", 0), ("k", "b", 0))
    MAIN_RIGHT = 1      # highway-env's id of the main road's right lane

    def reset(self, env: Any) -> MappedState:
        self.ego = env.vehicle
        highway = self.scenario.game.highway
        self.right = float(highway.right_lane_y)
        main_y = float(env.road.network.get_lane(("a", "b", self.MAIN_RIGHT)).position(0.0, 0.0)[1])
        self.mirror = float(highway.left_lane_y) + main_y  # y_game = mirror - y_highway on straight lanes
        main = [v for v in env.road.vehicles if v is not self.ego and v.lane_index[2] == self.MAIN_RIGHT
                and v.lane_index[:2] in (("a", "b"), ("b", "c"), ("c", "d"))]
        if not main:
            raise ConfigError("start", "the merge mapping needs a car on the main road's right lane")
        self.human = min(main, key=lambda v: abs(v.position[0] - self.ego.position[0]))
        return self.map(env)

    def y(self, vehicle: Any) -> float:
        if tuple(vehicle.lane_index) in self.RAMP:
            lateral = vehicle.lane.local_coordinates(vehicle.position)[1]
            return self.right - float(lateral)
        return self.mirror - float(vehicle.position[1])


MAPPINGS: dict[str, type[Mapping]] = {"intersection": IntersectionMapping, "overtaking": OvertakingMapping,
                                      "merging": MergeMapping}
