"""The adapter's action mapping and environments: the per-frame profile realises the model's
step under highway-env's Euler frames, the commanded vehicle does it on a real road, lane
changes cross the marking when the adapter's tables say, the environments are what their
docstrings say (straight through, the IDM writes kept off IDMVehicle, the ego on the ramp)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

pytest.importorskip("highway_env")

from highway_env.road.road import Road, RoadNetwork  # noqa: E402
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402

from chmpc.adapters.highway_env import (OVERRIDES, CommandedVehicle, IntersectionIDMVehicle, make_env,  # noqa: E402
                                        step_profile)
from chmpc.adapters.highway_env.control import euler_period  # noqa: E402
from chmpc.core.errors import ConfigError  # noqa: E402


@fast(60)
@given(frames=st.integers(2, 60), a=st.floats(-5.0, 5.0), v=st.floats(0.0, 30.0), period=st.sampled_from([0.5, 1.0, 2.0]))
def test_the_profile_ends_each_period_at_the_models_speed_and_displacement(frames, a, v, period):
    alpha, beta = step_profile(frames)
    x, v_end = euler_period(v, a * (alpha + beta * np.arange(frames)), period / frames)
    assert x == pytest.approx(v * period + a * period ** 2 / 2, abs=1e-9)
    assert v_end == pytest.approx(v + a * period, abs=1e-9)


def test_a_constant_acceleration_falls_short_as_the_notes_say():
    x, _ = euler_period(0.0, np.full(15, 1.0), 1.0 / 15)
    assert x == pytest.approx(7 / 15)  # the 0.467 a of a 1 s period at 15 Hz: what the profile corrects


def straight_road(speed: float) -> tuple[Road, CommandedVehicle]:
    road = Road(RoadNetwork.straight_road_network(2, speed_limit=30), np_random=np.random.RandomState(0))
    lane = road.network.get_lane(("0", "1", 0))
    car = CommandedVehicle(road, lane.position(100.0, 0.0), lane.heading_at(100.0), speed)
    road.vehicles.append(car)
    return road, car


def period(road: Road, car: CommandedVehicle, a: float, change: bool, frames: int = 15) -> list[float]:
    car.command(a, change, frames, 1.0 / frames)
    ys = [float(car.position[1])]
    for _ in range(frames):
        road.act()
        road.step(1.0 / frames)
        ys.append(float(car.position[1]))
    return ys


@pytest.mark.parametrize("a", [-4.0, -2.0, 0.0, 2.0, 4.0])
def test_the_commanded_vehicle_moves_as_the_model_on_a_highway_env_lane(a):
    road, car = straight_road(10.0)
    x0 = float(car.position[0])
    period(road, car, a, False)
    assert float(car.position[0]) - x0 == pytest.approx(10.0 + a / 2, abs=1e-9)
    assert car.speed == pytest.approx(10.0 + a, abs=1e-12)


def test_the_commanded_vehicle_brakes_to_a_stop_not_backwards():
    road, car = straight_road(1.0)
    x0 = float(car.position[0])
    period(road, car, -4.0, False)
    assert car.speed == pytest.approx(0.0, abs=1e-12)
    assert float(car.position[0]) >= x0


@pytest.mark.parametrize("scenario, speeds", [("overtaking", (21.0, 25.0, 31.0)), ("merging", (6.0, 8.0, 10.0, 12.0))])
def test_the_centre_crosses_the_marking_near_the_tables_lane_change_instant(scenario, speeds):
    """highway-env's lane change is gradual; the adapter's lane_change_at is where the centre
    crosses the marking (at 15 Hz), within 0.15 s, at the speeds the scenario drives."""
    c = OVERRIDES[scenario]["safety"]["lane_change_at"]
    for speed in speeds:
        road, car = straight_road(speed)
        y = np.array(period(road, car, 0.0, True))
        assert car.target_lane_index == ("0", "1", 1)
        k = int(np.argmax(y >= 2.0))  # lanes at y = 0 and 4: the marking at 2
        crossing = (k - 1 + (2.0 - y[k - 1]) / (y[k] - y[k - 1])) / 15
        assert abs(crossing - c) <= 0.15, (speed, crossing)
        assert y[-1] > 2.0  # over the marking at the period's end: the projection puts it in its new lane


def test_the_intersection_keeps_its_idm_writes_off_idmvehicle_and_goes_straight():
    before = (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN)
    env = make_env("intersection", density="default")
    env.reset(seed=0)
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN) == before
    assert (IntersectionIDMVehicle.DISTANCE_WANTED, IntersectionIDMVehicle.COMFORT_ACC_MAX) == (7, 6)
    assert all(isinstance(v, IntersectionIDMVehicle) for v in env.road.vehicles if v is not env.vehicle)
    assert env.vehicle.route[-1][1] == "o2"  # from o0 straight to o2, not highway-env's default left turn to o1
    env.close()


def test_the_merging_ego_starts_on_the_ramp_and_the_human_on_the_main_road():
    for seed in range(5):
        env = make_env("merging")
        env.reset(seed=seed)
        ego, human = env.road.vehicles
        assert env.vehicle is ego and ego.lane_index in (("j", "k", 0), ("k", "b", 0))
        assert human.lane_index == ("a", "b", 1) and isinstance(human, IDMVehicle)
        env.close()


def test_the_idm_ego_is_highway_envs_driver_and_the_same_start():
    for scenario in ("intersection", "overtaking", "merging"):
        starts = []
        for ego in ("commanded", "idm"):
            env = make_env(scenario, ego=ego)
            env.reset(seed=3)
            starts.append([(tuple(v.position), v.speed) for v in env.road.vehicles])
            if ego == "idm":
                assert isinstance(env.vehicle, IDMVehicle)
            env.close()
        assert starts[0] == starts[1]


def test_bad_arguments_name_the_field():
    with pytest.raises(ConfigError, match="scenario"):
        make_env("roundabout")
    with pytest.raises(ConfigError, match="ego"):
        make_env("merging", ego="mdp")
    with pytest.raises(ConfigError, match="density"):
        make_env("merging", density="rush hour")
    with pytest.raises(ConfigError, match="lanes_count"):
        make_env("overtaking", config={"lanes_count": 3})
    env = make_env("merging")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(np.array([7.0, 0.0]))
    with pytest.raises(ConfigError, match="frames"):
        step_profile(0)


@pytest.mark.parametrize("speed", [4.0, 8.0, 12.0])
def test_a_merge_at_the_tables_section_end_misses_the_ramps_obstacle(speed):
    """The latest merge the game allows (the lane change at x_end, half a period after the
    command) clears merge-v0's obstacle at the ramp's end; one whose change would come past
    the obstacle does not (the check can fail)."""
    from chmpc.adapters.highway_env.configs import MERGE_X_OFFSET

    x_end = OVERRIDES["merging"]["merge"]["x_end"] + MERGE_X_OFFSET
    crashed = []
    for late in (False, True):
        env = make_env("merging")
        env.reset(seed=0)
        x_change = float(env.road.objects[0].position[0]) + 5.0 if late else x_end
        ego, index = env.vehicle, ("b", "c", 2)
        lane = env.road.network.get_lane(index)
        s = x_change - 0.5 * speed - lane.start[0]  # the command half a period before the change
        ego.position, ego.heading, ego.speed = lane.position(s, 0.0).astype(float), lane.heading_at(s), speed
        ego.lane_index, ego.lane, ego.target_lane_index, ego.route = index, lane, index, None
        env.road.vehicles = [ego]
        env.step(np.array([0.0, 1.0]))
        for _ in range(2):
            env.step(np.array([0.0, 0.0]))
        crashed.append(ego.crashed)
        env.close()
    assert crashed == [False, True]
