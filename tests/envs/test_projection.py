"""The projection of a continuous state onto a driving game's lattice, against brute force, and the
bounds of the observation space (the road boxes hold every start)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scenario_states import SCENARIOS, lattice_states
from strategies import fast

from chmpc.core.errors import ConfigError
from chmpc.gym.bounds import state_bounds
from chmpc.gym.projection import STATE_FIELDS, project_state
from chmpc.scenarios import PAPER_SCENARIOS
from chmpc.scenarios.vehicle import POSITION_LATTICE

def brute_force(name: str, obs: np.ndarray) -> np.ndarray:
    """The projection by enumeration: per car, the nearest point of a window of the position
    lattice along its road, the nearest lane centre (or its packaged lane) across it, and the
    nearest stoppable integer speed (lower one on a tie, even multiple on a position tie)."""
    sc = SCENARIOS[name]
    out = np.empty(6)
    for i, car in enumerate(sc.game.cars):
        axis = 0 if car.heading[0] != 0.0 else 1
        along = obs[3 * i + axis]
        grid = POSITION_LATTICE * np.arange(np.floor(along / POSITION_LATTICE) - 2, np.ceil(along / POSITION_LATTICE) + 3)
        dist = np.abs(grid - along)
        best = grid[dist == dist.min()]
        out[3 * i + axis] = best[np.argmin(np.abs(np.round(best / POSITION_LATTICE) % 2))]  # even multiple on a tie
        lateral = 3 * i + 1 - axis
        lanes = sorted(car.lanes) if car.lanes is not None else [sc.x0[lateral]]
        out[lateral] = min(lanes, key=lambda c: (abs(c - obs[lateral]), c))
        speeds = [v for v in range(int(car.v_min), int(car.v_max) + 1) if car.can_stop(v)]
        out[3 * i + 2] = min(speeds, key=lambda v: (abs(v - obs[3 * i + 2]), v))
    return out


@fast(30)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1), st.integers(0, 6))
def test_a_lattice_state_projects_to_itself_bit_for_bit(name: str, seed: int, steps: int) -> None:
    for x in lattice_states(name, seed, steps):
        p = project_state(SCENARIOS[name], x)
        assert p.state.tobytes() == x.tobytes() and p.exact
        assert p.position_error == 0.0 and p.speed_error == 0.0


@fast(60)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1),
       st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=6, max_size=6))
def test_a_continuous_state_projects_to_the_nearest_lattice_state(name: str, seed: int, noise: list[float]) -> None:
    x = lattice_states(name, seed, 2)[-1]
    obs = x + np.array(noise)
    p = project_state(SCENARIOS[name], obs)
    np.testing.assert_array_equal(p.state, brute_force(name, obs))
    np.testing.assert_array_equal(p.error, np.abs(obs - p.state))
    assert p.position_error == max(p.error[[0, 1, 3, 4]]) and p.speed_error == max(p.error[[2, 5]])
    assert p.exact == (p.error.max() == 0.0)
    # the projection is a state of the game: it projects to itself, its speeds allowed
    again = project_state(SCENARIOS[name], p.state)
    assert again.exact and again.state.tobytes() == p.state.tobytes()


def test_speeds_outside_the_bounds_and_negative_zero_are_brought_in() -> None:
    sc = SCENARIOS["merging"]
    obs = np.array([-0.1, 1.0, 99.0, 0.05, 7.0, -3.0])
    p = project_state(sc, obs)
    assert p.state.tolist() == [0.0, 1.8, 12.0, 0.0, 5.4, 0.0]
    assert p.state.tobytes() == np.array([0.0, 1.8, 12.0, 0.0, 5.4, 0.0]).tobytes()  # no -0.0
    assert p.speed_error == 87.0 and p.position_error == pytest.approx(1.6)


@pytest.mark.parametrize("obs, problem", [([1.0] * 5, "must be 6 numbers"), ([1.0] * 7, "must be 6 numbers"),
                                          ([0.0, 0.0, np.nan, 0.0, 0.0, 1.0], "must be finite numbers"),
                                          ("abc", "must be 6 numbers"), (None, "must be 6 numbers")])
def test_a_malformed_observation_names_the_field(obs: object, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem) as err:
        project_state(SCENARIOS["intersection"], obs)
    assert err.value.field == "obs" and str(STATE_FIELDS) in str(err.value)


@fast(20)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1))
def test_every_state_of_an_episode_lies_within_the_bounds(name: str, seed: int) -> None:
    sc = SCENARIOS[name]
    low, high = state_bounds(sc, sc.steps)
    assert np.all(low < high)  # no coordinate pinned: gymnasium warns on equal bounds
    states = np.concatenate([lattice_states(name, seed, sc.steps), sc.x0[None]])
    assert np.all((states >= low) & (states <= high))
    for i in (1, 2):  # the starts lie on the road boxes themselves
        (x_lo, x_hi), (y_lo, y_hi) = sc.game.road_box(i)
        assert x_lo <= states[0, 3 * i - 3] <= x_hi and y_lo <= states[0, 3 * i - 2] <= y_hi
