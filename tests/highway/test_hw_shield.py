"""The braking shield in highway-env (:mod:`chmpc.adapters.highway_env.shield`): a driver
that only accelerates crashes without the shield and not with it; the shield's frame must be
the simulation's. The safe distance itself is held to plain Euler frames in
``tests/scenarios/test_rss.py``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("highway_env")

from chmpc.adapters.highway_env.episode import Safeguards, adapter_scenario, drive  # noqa: E402
from chmpc.adapters.highway_env.envs import make_env  # noqa: E402
from chmpc.core.errors import ConfigError  # noqa: E402
from chmpc.scenarios.rss import SafeDistance  # noqa: E402


class Reckless:
    """Accelerates at 2 m/s^2 in its lane whatever it sees."""

    def __init__(self, shield: SafeDistance | None) -> None:
        self.shield = shield

    def start(self, mapped) -> None:
        return None

    def act(self, mapped) -> np.ndarray:
        return np.array([2.0, 0.0])


@pytest.mark.parametrize("scenario, density, seed", [("overtaking", "one", 0), ("overtaking", "traffic", 2),
                                                     ("merging", "traffic", 0)])
def test_in_highway_env_a_reckless_driver_crashes_without_the_shield_and_not_with_it(scenario, density, seed):
    """Behind the slower car (overtaking) or at the ramp's end (merging): without the shield the
    ego hits it; with it, the shield brakes in some frames and the episode ends without a crash."""
    outcomes = {}
    for shield in (None, SafeDistance()):
        env = make_env(scenario, density=density)
        try:
            outcomes[shield is not None] = drive(env, adapter_scenario(scenario), "constant", density, seed, Reckless(shield))
        finally:
            env.close()
    assert outcomes[False].crashed and outcomes[False].shield_frames == 0
    assert not outcomes[True].crashed and outcomes[True].shield_frames > 0
    assert outcomes[True].closest_gap > 0.0


def test_a_shield_of_another_frame_is_refused():
    env = make_env("overtaking")
    try:
        with pytest.raises(ConfigError) as err:
            drive(env, adapter_scenario("overtaking"), "constant", "one", 0, Reckless(SafeDistance(frame_dt=0.1)))
    finally:
        env.close()
    assert err.value.field == "shield"


@pytest.mark.parametrize("kwargs, field", [({"traffic_guard": 1}, "traffic_guard"), ({"shield": 6.0}, "shield"),
                                           ({"traffic_guard": False}, "guard_human"), ({"car_brake": -1.0}, "car_brake"),
                                           ({"car_brake": float("nan")}, "car_brake"), ({"car_brake": True}, "car_brake")])
def test_bad_safeguards_are_refused_by_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        Safeguards(**kwargs)
    assert err.value.field == field


def test_cars_ahead_are_those_heading_the_egos_way_and_obstacles_need_no_standstill_gap():
    """The ego held at its start in the dense intersection of seed 0 for 10 s of frames:
    highway-env's same-lane search returns cars heading across its lane, which the shield
    leaves out, and misses cars past its lane's end heading its way, which the connected-lane
    search adds; each front's gap is its distance to the ego less
    half the two lengths (to within the lanes' curvature). A static obstacle's gap is credited
    the standstill gap (it cannot creep back), a car's is not."""
    from types import SimpleNamespace

    from chmpc.adapters.highway_env.shield import connected_front, fronts_of, heads_along, obstacle_allowance

    env = make_env("intersection", density="default")
    env.reset(seed=0)
    ego = env.vehicle
    ego.speed = 0.0  # commanded at a = 0: it waits where it starts
    left_out = added = 0
    for _ in range(150):
        env.road.act()
        env.road.step(1 / 15)
        assert ego.target_lane_index == ego.lane_index and ego.speed == 0.0
        same, beyond = env.road.neighbour_vehicles(ego, ego.lane_index)[0], connected_front(ego, ego.lane_index)
        fronts = fronts_of(ego)
        kept = [v for v in dict.fromkeys([same, beyond]) if v is not None and heads_along(v, ego)]
        assert len(fronts) == len(kept)
        for (gap, _), v in zip(fronts, kept):
            assert gap == pytest.approx(np.linalg.norm(v.position - ego.position) - (ego.LENGTH + v.LENGTH) / 2, abs=0.5)
        left_out += int(same is not None and not heads_along(same, ego))
        added += int(beyond is not None and beyond is not same and heads_along(beyond, ego))
    assert left_out > 0 and added > 0
    shielded = SimpleNamespace(shield=SafeDistance(standstill=2.0))
    assert obstacle_allowance(SimpleNamespace(), shielded) == 2.0
    assert obstacle_allowance(SimpleNamespace(route=[]), shielded) == 0.0
    assert obstacle_allowance(SimpleNamespace(), SimpleNamespace(shield=None)) == 0.0
    env.close()


def test_behind_the_ramps_end_the_ego_can_still_creep_over_and_merge():
    """Merge seed 116: CH rides beside the human to the section's end and stops before the ramp's
    obstacle; with the standstill gap counted behind the obstacle too the shield held it at rest
    there for good (no lane change at speed 0); without, it creeps over and merges."""
    from chmpc.adapters.highway_env.episode import run_episode

    ep = run_episode("merging", "ch", seed=116)
    assert not ep.crashed and ep.completed
