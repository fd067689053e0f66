"""Campaign starts are speeds a car can brake to a stop from (masked accelerations are never
taken, so a speed off the acceleration grid could never reach v_min); each distribution's
``support`` is exactly the starts it draws."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.core.errors import ConfigError
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario, scenario_names
from chmpc.scenarios.base import CarModel
from chmpc.scenarios.starts import check_start, draw_speed, position_values, sample_start, speed_values
from chmpc.scenarios.vehicle import ActionSet


def car(accelerations: tuple[int, ...], v_min: int = 0, v_max: int = 12, dt: float = 1.0) -> CarModel:
    return CarModel(ActionSet.build(accelerations, lane_changes=False), v_min, v_max, (1.0, 0.0), dt=dt)


def braking_reaches_v_min(c: CarModel, v: float) -> bool:
    """Plain search: some sequence of unmasked accelerations takes v to v_min."""
    seen, frontier = {v}, [v]
    while frontier:
        w = frontier.pop()
        if w == c.v_min:
            return True
        for a in c.actions.accelerations:
            nxt = w + a * c.dt
            if c.v_min <= nxt <= c.v_max and nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    return False


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-6, 6), min_size=1, max_size=5, unique=True), st.integers(0, 3), st.integers(0, 12))
def test_can_stop_is_reachability_of_v_min(accs: list[int], v_min: int, v: int) -> None:
    accs = sorted(set(accs) | {0})
    c = car(tuple(accs), v_min=v_min, v_max=v_min + 12)
    v = v_min + v
    assert c.can_stop(v) == braking_reaches_v_min(c, float(v))


@pytest.mark.parametrize("name", scenario_names())
def test_sampled_starts_can_stop(name: str) -> None:
    sc = load_scenario(name)
    rng = np.random.default_rng(3)
    for _ in range(100):
        s = sample_start(sc, rng)
        assert all(c.can_stop(s[3 * i + 2]) for i, c in enumerate(sc.game.cars))


def test_draw_speed_draws_only_stoppable_speeds_and_says_when_none() -> None:
    c = car((-4, -2, 0, 2, 4))
    rng = np.random.default_rng(0)
    assert {draw_speed(rng, 5, 8, c) for _ in range(200)} == {6.0, 8.0}
    assert {draw_speed(rng, 5, 8) for _ in range(200)} == {5.0, 6.0, 7.0, 8.0}
    with pytest.raises(ConfigError, match="no speed in \\[5, 5\\]"):
        draw_speed(rng, 5, 5, c)


def test_a_start_the_ego_cannot_stop_from_is_refused() -> None:
    sc = load_scenario("intersection")
    with pytest.raises(ConfigError, match="7 m/s cannot brake to 0 m/s") as err:
        check_start(sc, np.array([-20.0, 0.0, 7.0, 0.0, -20.0, 8.0]))
    assert err.value.field == "start.ego.speed"


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_support_is_every_start_the_distribution_draws(name: str) -> None:
    """Each row once, as many as the product of the fields' grids, every one a valid start,
    and every sampled start among them."""
    sc = load_scenario(name)
    dist = sc.definition.starts
    support = dist.support(sc)
    keys = {(row + 0.0).tobytes() for row in support}
    assert len(keys) == len(support)
    sizes = 1
    for f in fields(dist):
        lo, hi = getattr(dist, f.name)
        car = sc.game.cars[0 if f.name.startswith("ego") else 1]
        sizes *= len(speed_values(lo, hi, car) if f.name.endswith("speed") else position_values(lo, hi))
    assert len(support) == sizes
    for row in support:
        check_start(sc, row)
    rng = np.random.default_rng(8)
    assert {(sample_start(sc, rng) + 0.0).tobytes() for _ in range(2000)} <= keys
