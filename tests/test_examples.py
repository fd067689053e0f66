"""The example of a user-defined game runs and behaves as its docstring says."""

from __future__ import annotations

import numpy as np
from helpers import load_example

from chmpc import CHAgent, GameSpec, LevelKHuman, LevelKModels, run_episode


def first_past(states: np.ndarray, column: int, cell: int) -> int:
    return int(np.flatnonzero(states[:, column] > cell)[0])


def test_junction_example_yields_to_level2_and_goes_first_against_level1():
    ex = load_example("custom_game")
    game = ex.Junction()
    models = LevelKModels(game, GameSpec(3, 0.9, 0.05, (1, 2), (0.5, 0.5)))
    outcome = {}
    for level in (1, 2):
        trace = run_episode(game, CHAgent(models), LevelKHuman(models, level), np.array([1.0, 1.0]), 6,
                            np.random.default_rng(0))
        s = np.asarray(trace.states)
        safe = game.step_is_safe(s[:-1], np.array(trace.ego_actions), np.array(trace.env_actions), 0)
        assert safe.all()
        assert trace.beliefs[-1][level - 1] > 0.9
        outcome[level] = first_past(s, 0, ex.JUNCTION) < first_past(s, 1, ex.JUNCTION)
    assert outcome == {1: True, 2: False}  # the ego goes first against level-1, yields to level-2


def test_policy_loop_example_merges_inside_the_section_and_stays_safe():
    """CHPolicy in a plain loop on noisy Euler-integrated states: it merges within the section,
    every state in Omega, the projection error reported at each step."""
    from chmpc.gym import CHPolicy

    log = load_example("policy_loop").main()
    game = CHPolicy("merging").scenario.game
    states = np.array([entry["state"] for entry in log])
    assert game.in_lane(states[-1, 1], "left") and game.road.section.contains(float(states[-1, 0]))
    assert game.is_safe(states, 0).all()
    errors = np.array([entry["position_error"] for entry in log])
    assert np.all(np.isfinite(errors)) and errors.max() > 0.0  # noisy states are off the lattice: reported


def test_highway_env_example_merges_the_ramp_car_without_a_crash():
    import pytest

    pytest.importorskip("highway_env")
    result = load_example("highway_env_merge").main()
    assert result == {"crashed": False, "merged": True, "x": result["x"]}
    assert 230.0 < result["x"] < 310.0  # merged in the ramp's parallel section, before its end


def test_crossing_env_example_crosses_three_cars_safely_and_tells_the_level1_car_apart():
    """The CH ego in chmpc/Crossing-v0 against a level-1, a level-2 and an IDM car: it crosses,
    safe with every car at every step, and its belief puts the level-1 car at level 1."""
    import pytest

    pytest.importorskip("gymnasium")
    log = load_example("crossing_env").main()
    assert not any(entry["collision"] for entry in log) and log[-1]["task_done"]
    assert log[-1]["beliefs"].shape == (3, 2) and log[-1]["beliefs"][0, 0] > 0.9
