"""The state mapping: routes as paths (against dense sampling), crossings, rectangle gaps, and
the rows of each scenario against coordinates worked out by hand from highway-env's roads."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

pytest.importorskip("highway_env")

from highway_env.road.lane import CircularLane, StraightLane  # noqa: E402

from chmpc.adapters.highway_env import MAPPINGS, make_env  # noqa: E402
from chmpc.adapters.highway_env.configs import MERGE_X_OFFSET  # noqa: E402
from chmpc.adapters.highway_env.episode import adapter_scenario  # noqa: E402
from chmpc.adapters.highway_env.geometry import RoutePath, crossing, joining, rectangles_gap  # noqa: E402

TURN = [StraightLane([0.0, 0.0], [20.0, 0.0]), CircularLane([20.0, 10.0], 10.0, -np.pi / 2, 0.0),
        StraightLane([30.0, 10.0], [30.0, 40.0])]


@fast(25)
@given(x=st.floats(-5.0, 35.0), y=st.floats(-4.0, 45.0))
def test_locate_is_the_nearest_point_of_a_densely_sampled_route(x, y):
    path = RoutePath.from_lanes(TURN)
    dense = RoutePath.from_lanes(TURN, step=0.01)
    s, lateral = path.locate(np.array([x, y]))
    d = np.linalg.norm(dense.points - np.array([x, y]), axis=1)
    i = int(np.argmin(d))
    if 0.5 < dense.arc[i] < dense.length - 0.5:  # inside the route (outside, s extends the end segments)
        assert abs(lateral) == pytest.approx(d[i], abs=0.02)
        assert s == pytest.approx(dense.arc[i], abs=0.05 + 0.2 * abs(lateral))


def test_arc_length_of_a_turn_is_its_geometry():
    assert RoutePath.from_lanes(TURN).length == pytest.approx(20.0 + np.pi * 10.0 / 2 + 30.0, abs=0.01)


def test_crossings_are_found_where_they_are_and_joins_are_not_crossings():
    north = RoutePath.from_lanes([StraightLane([2.0, -50.0], [2.0, 50.0])])
    east = RoutePath.from_lanes([StraightLane([-50.0, 3.0], [50.0, 3.0])])
    assert crossing(east, north) == pytest.approx((52.0, 53.0))
    joining = RoutePath.from_lanes([StraightLane([-50.0, 3.5], [0.0, 3.0]), StraightLane([0.0, 3.0], [50.0, 3.0])])
    assert crossing(east, joining) is None  # meets at 0.6 degrees and runs on in the same lane
    parallel = RoutePath.from_lanes([StraightLane([-50.0, 7.0], [50.0, 7.0])])
    assert crossing(east, parallel) is None


def test_a_turn_into_the_same_lane_joins_where_it_runs_on_and_a_crossing_or_the_same_road_does_not():
    east = RoutePath.from_lanes([StraightLane([-50.0, 0.0], [50.0, 0.0])])
    turn_in = RoutePath.from_lanes([StraightLane([10.0, -40.0], [10.0, -10.0]),
                                    CircularLane([20.0, -10.0], 10.0, np.pi, np.pi / 2, clockwise=False),
                                    StraightLane([20.0, 0.0], [50.0, 0.0])])
    s_east, s_turn = joining(east, turn_in)
    theta = np.arccos(1.0 - 0.25 / 10.0)  # the arc's last 0.25 m off the road: the join begins there
    assert s_east == pytest.approx(70.0 - 10.0 * np.sin(theta), abs=0.5)
    assert s_turn == pytest.approx(30.0 + 10.0 * (np.pi / 2 - theta), abs=0.5)
    assert joining(east, RoutePath.from_lanes([StraightLane([-20.0, 0.0], [50.0, 0.0])])) is None  # the same road
    assert joining(east, RoutePath.from_lanes([StraightLane([2.0, -50.0], [2.0, 50.0])])) is None  # it crosses
    assert joining(east, RoutePath.from_lanes([StraightLane([50.0, 0.5], [-50.0, 0.5])])) is None  # the other way


def test_rectangle_gaps():
    box = np.array([[0, 0], [0, 2], [5, 2], [5, 0]], dtype=float)
    assert rectangles_gap(box, box + [8.0, 0.0]) == pytest.approx(3.0)
    assert rectangles_gap(box, box + [0.0, 4.0]) == pytest.approx(2.0)
    assert rectangles_gap(box, box + [8.0, 6.0]) == pytest.approx(5.0)
    assert rectangles_gap(box, box + [2.0, 1.0]) == 0.0


def place(vehicle, lane_index, s: float, speed: float) -> None:  # noqa: ANN001
    lane = vehicle.road.network.get_lane(lane_index)
    vehicle.position = lane.position(s, 0.0).astype(float)
    vehicle.heading, vehicle.speed = lane.heading_at(s), speed
    vehicle.lane_index, vehicle.lane = lane_index, lane


def test_intersection_row_is_the_arc_past_the_conflict_point_along_each_route():
    """intersection-v0's ego comes down x = 2 (from y = 111), a car from the west along y = 2:
    their straight routes cross at (2, 2)."""
    sc = adapter_scenario("intersection")
    for seed in range(30):  # a seed whose challenger comes from the west and is kept
        env = make_env("intersection")
        env.reset(seed=seed)
        others = [v for v in env.road.vehicles if v is not env.vehicle]
        if others and others[0].lane_index[0] == "o1":
            break
        env.close()
    else:
        pytest.fail("no challenger from the west in 30 seeds")
    human = others[0]
    mapping = MAPPINGS["intersection"](sc)
    mapping.reset(env)
    ego_y, human_x = float(env.vehicle.position[1]), float(human.position[0])
    row = mapping.map(env).row
    assert row[0] == pytest.approx(-(ego_y - 2.0), abs=1e-6)  # the ego 'x' is metres past (2, 2) along its road
    assert row[4] == pytest.approx(human_x - 2.0, abs=1e-6)
    assert row[1] == pytest.approx(0.0, abs=1e-6) and row[3] == pytest.approx(0.0, abs=1e-6)
    assert (row[2], row[5]) == (env.vehicle.speed, human.speed)
    assert mapping.human is human


def test_intersection_without_a_crossing_car_maps_a_phantom_past_the_crossing():
    sc = adapter_scenario("intersection")
    env = make_env("intersection")
    env.reset(seed=0)
    env.road.vehicles = [env.vehicle]
    mapped = MAPPINGS["intersection"](sc).reset(env)
    assert mapped.human is None
    assert mapped.row[3:].tolist() == [0.0, sc.game.road.approach, 0.0]
    assert mapped.row[0] == pytest.approx(-float(env.vehicle.position[1]), abs=0.01)  # from the point nearest (0, 0)


@pytest.mark.parametrize("human_lane", [0, 1])
def test_overtaking_lanes_are_relative_to_the_overtaken_cars(human_lane):
    sc = adapter_scenario("overtaking")
    right, left = sc.game.highway.lane_centres
    env = make_env("overtaking")
    env.reset(seed=0)
    ego, human = env.vehicle, [v for v in env.road.vehicles if v is not env.vehicle][0]
    place(human, ("0", "1", human_lane), 300.0, 22.0)
    place(ego, ("0", "1", 1 - human_lane), 280.0, 25.0)
    mapping = MAPPINGS["overtaking"](sc)
    row = mapping.reset(env).row
    assert row.tolist() == pytest.approx([-20.0, left, 25.0, 0.0, right, 22.0])
    ego.position[0] += 40.0
    ego.position[1] = human.position[1]
    row = mapping.map(env).row
    assert row.tolist() == pytest.approx([20.0, right, 25.0, 0.0, right, 22.0])  # ahead, in its lane: the task done


def test_merge_rows_shift_x_and_mirror_y():
    sc = adapter_scenario("merging")
    right, left = sc.game.highway.lane_centres
    env = make_env("merging")
    env.reset(seed=0)
    ego, human = env.road.vehicles
    mapping = MAPPINGS["merging"](sc)
    place(ego, ("b", "c", 2), 10.0, 9.0)     # in the parallel section, x = 240
    place(human, ("a", "b", 1), 235.0, 8.0)  # the main road's right lane, x = 235
    mapping.reset(env)
    row = mapping.map(env).row
    assert row.tolist() == pytest.approx([240.0 - MERGE_X_OFFSET, right, 9.0, 235.0 - MERGE_X_OFFSET, left, 8.0])
    place(ego, ("k", "b", 0), 40.0, 9.0)     # on the ramp's curve: its lane's centre is the right lane
    assert mapping.map(env).row[1] == pytest.approx(right, abs=1e-9)


def test_traffic_rows_are_the_other_cars_in_the_games_frame():
    """The cars the game does not model, as the traffic guard reads them: on the highway every
    other car in range (lanes relative to the human's), at the merge x shifted (the main road's
    left lane beyond the game's lanes), at the intersection only the cars on the ego's path."""
    sc = adapter_scenario("overtaking")
    right, left = sc.game.highway.lane_centres
    env = make_env("overtaking", density="traffic")
    env.reset(seed=0)
    mapping = MAPPINGS["overtaking"](sc)
    mapped = mapping.reset(env)
    others = [v for v in env.road.vehicles if v is not env.vehicle and v is not mapping.human
              and abs(v.position[0] - env.vehicle.position[0]) < 120.0]
    assert len(others) >= 1 and mapped.traffic.shape == (len(others), 4)
    for v, (x, y, speed, _) in zip(others, mapped.traffic):
        assert x == pytest.approx(v.position[0] - mapping.anchor) and speed == v.speed
        same = round(v.position[1] / 4.0) == round(mapping.human.position[1] / 4.0)
        assert y == pytest.approx(right if same else left, abs=1.0)

    sc = adapter_scenario("merging")
    env = make_env("merging", density="traffic")
    env.reset(seed=1)
    mapping = MAPPINGS["merging"](sc)
    mapping.reset(env)
    car = next(v for v in env.road.vehicles if v is not env.vehicle and v is not mapping.human)
    place(car, ("a", "b", 0), float(env.vehicle.position[0]) + 15.0, 9.0)  # the main road's left lane
    row = next(r for r in mapping.map(env).traffic if r[0] == pytest.approx(car.position[0] - MERGE_X_OFFSET))
    assert row[1] > sc.game.highway.lane_centres[1] + 2.0  # beyond the game's left lane

    sc = adapter_scenario("intersection")
    env = make_env("intersection")
    env.reset(seed=0)
    ego = env.vehicle
    mapping = MAPPINGS["intersection"](sc)
    mapped = mapping.reset(env)
    assert mapped.traffic.shape == (0, 4)
    idm = type(next(iter([v for v in env.road.vehicles if v is not ego]), ego))
    ahead = idm(env.road, ego.lane.position(ego.lane.local_coordinates(ego.position)[0] + 20.0, 0.0), ego.heading, 3.0)
    opposite = idm(env.road, ego.position + np.array([-4.0, -20.0]), ego.heading + np.pi, 8.0)
    env.road.vehicles += [ahead, opposite]
    traffic = mapping.map(env).traffic
    row = mapping.map(env).row
    assert traffic.shape == (1, 4) and traffic[0, 0] == pytest.approx(row[0] + 20.0, abs=1e-6)
    assert traffic[0, 1] == row[1] and traffic[0, 2] == 3.0


def test_at_the_intersection_turning_cars_are_virtual_traffic_and_crossing_cars_crossing_rows():
    """Seed 0 of the default traffic: a car turning into the ego's exit lane is, before it
    joins, a traffic row where it would be on the ego's path at its distance from the join; the
    cars whose routes cross the ego's are crossing rows at their crossing's x (never the human,
    which is the game's own car, and whose row the mapping gives apart)."""
    sc = adapter_scenario("intersection")
    env = make_env("intersection", density="default")
    env.reset(seed=0)
    mapping = MAPPINGS["intersection"](sc)
    mapped = mapping.reset(env)
    ego = env.vehicle
    s_e, _ = mapping.ego_path.locate(ego.position)
    joiners = [v for v in env.road.vehicles if v is not ego and mapping.join(v) is not None]
    assert len(joiners) == 1
    for v in joiners:
        s_join_ego, s_join_car = mapping.join(v)
        s_car, _ = mapping.paths[v].locate(v.position)
        assert s_car < s_join_car  # not yet joined
        x = mapped.row[0] + (s_join_ego - s_e) - (s_join_car - s_car)
        assert any(r[0] == pytest.approx(x) and r[2] == pytest.approx(v.speed) for r in mapped.traffic)
    crossers = [v for v in env.road.vehicles if v is not ego and v is not mapping.human and mapping.conflict(v) is not None
                and mapping.offsets(v)[2] < sc.game.separation and mapping.offsets(v)[0] < sc.game.separation]
    assert len(mapped.crossing) == len(crossers) == 3
    for v, (x, y, speed, _) in zip(crossers, mapped.crossing):
        ego_past, _, past, lat = mapping.offsets(v)
        assert x == pytest.approx(mapped.row[0] - ego_past - lat) and y == pytest.approx(past) and speed == v.speed
    assert mapped.human_crosses and mapped.human_row.tolist()[:3] == pytest.approx(mapped.row[3:6].tolist())


def test_traffic_rows_take_highway_envs_slightly_negative_stopping_speeds_as_zero():
    from chmpc.adapters.highway_env.mapping import traffic_rows
    rows = traffic_rows([(10.0, 2.0, -0.01, -3.0), (20.0, 6.0, 5.0, 0.0)])
    assert rows[:, 2].tolist() == [0.0, 5.0] and rows[:, 3].tolist() == [-3.0, 0.0]
    assert traffic_rows([]).shape == (0, 4)


def test_at_the_intersection_each_cars_conflict_set_is_highway_envs_overlap_along_both_paths():
    """Seed 0 of the default traffic: the conflict grid of each car near the ego's path is
    highway-env's own polygon overlap test (its rectangles grown by the margin) at the two
    paths' poses, on a sample of grid pairs; the grid is placed at the ego's game x and the
    car's arc from where it is; a car on the ego's own path leaves its samples there free."""
    from highway_env.utils import are_polygons_intersecting

    from chmpc.adapters.highway_env.mapping import CONFLICT_MARGIN, CONFLICT_STEP

    sc = adapter_scenario("intersection")
    env = make_env("intersection", density="default")
    env.reset(seed=0)
    mapping = MAPPINGS["intersection"](sc)
    mapped = mapping.reset(env)
    assert mapped.human_conflict is not None and len(mapped.conflicts) >= 1
    ego_points, ego_headings = mapping.ego_samples
    rng = np.random.default_rng(0)

    def polygon(c, u, v):  # noqa: ANN001, ANN202
        half = np.array([v.LENGTH / 2 + CONFLICT_MARGIN, v.WIDTH / 2 + CONFLICT_MARGIN])
        n = np.array([-u[1], u[0]])
        pts = [c + sx * half[0] * u + sy * half[1] * n for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        return np.array(pts + pts[:1])

    s_e = mapping.ego_path.locate(env.vehicle.position)[0]
    checked = overlaps = 0
    for v in [mapping.human] + [w for w in env.road.vehicles if w is not env.vehicle and w is not mapping.human]:
        grid = mapping.grid(v)
        points, headings = mapping.paths[v].sample(CONFLICT_STEP)
        free = np.array([abs(lat) < sc.game.road.lane_width / 2 and 0 <= s <= mapping.ego_path.length
                         and headings[j] @ mapping.ego_path.heading_at(s) > np.cos(np.pi / 4)
                         for j, (s, lat) in enumerate(mapping.ego_path.locate(p) for p in points)])
        assert not grid[:, free].any()
        pairs = list(zip(*np.nonzero(grid)))
        pairs = [pairs[k] for k in rng.permutation(len(pairs))[:40]] + \
            [(int(rng.integers(len(ego_points))), int(rng.integers(len(points)))) for _ in range(40)]
        for i, j in pairs:
            if free[j]:
                continue
            hit = are_polygons_intersecting(polygon(ego_points[i], ego_headings[i], env.vehicle),
                                            polygon(points[j], headings[j], v), np.zeros(2), np.zeros(2))[0]
            assert bool(grid[i, j]) == bool(hit)
            checked += 1
            overlaps += int(hit)
        conflict = mapping.path_conflict(v, mapped.row, s_e)
        if conflict is not None:
            s_c = mapping.paths[v].locate(v.position)[0]
            assert conflict.x0 == pytest.approx(mapped.row[0] - s_e) and conflict.s0 == pytest.approx(-s_c)
            assert conflict.speed == pytest.approx(max(v.speed, 0.0))
    assert checked > 100 and overlaps > 20
