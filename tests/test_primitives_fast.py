"""The game graph's shortcuts over the game's primitives held to the plain calls.

- level 0 planned once per key (:meth:`chmpc.core.game.Game.level0_columns`: the driving games'
  level 0 does not read the other car's speed) gives, at every state, the game's own
  ``level0_policy`` of that state, on random reachable states of every registered scenario and
  on states made to share keys; a game without the hook is planned state by state as before;
- both players' rewards from one collision check (:meth:`chmpc.core.game.Game.rewards`) are
  each player's ``reward``, bit for bit, and the graph fills both when either is asked for
  (a game without the override fills only the one asked for);
- the step's check points read off per-(speed, action) tables are :func:`car_points`' bit for
  bit, on and off the speed lattice.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import cases, fast

import helpers
from chmpc.core.game import Game
from chmpc.engine.graph import GameGraph, level0_key_columns
from chmpc.scenarios import load_scenario, scenario_names
from chmpc.scenarios import base
from chmpc.scenarios.base import Motion, car_points

SCENARIOS = {name: load_scenario(name) for name in scenario_names()}


def reachable_states(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """n campaign starts of the scenario, each followed by 0-3 steps of random actions."""
    return helpers.reachable_states(SCENARIOS[name], rng, n, 3)


def sharing_keys(states: np.ndarray, cols: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows equal to ``states`` on ``cols`` and to other rows of ``states`` elsewhere: states a
    keyed level 0 must tell apart exactly when the policy reads more than ``cols``."""
    other = states[rng.integers(0, len(states), len(states))].copy()
    other[:, cols] = states[:, cols]
    return other


class CountedPlans:
    """Wraps a game's level0_policy, counting the rows it is asked to plan."""

    def __init__(self, game: Game) -> None:
        self.game, self.rows = game, 0

    def __enter__(self) -> CountedPlans:
        plain = self.game.level0_policy

        def counted(player, states):  # noqa: ANN001, ANN202
            self.rows += len(states)
            return plain(player, states)

        self.game.level0_policy = counted
        return self

    def __exit__(self, *exc: object) -> None:
        del self.game.level0_policy


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@fast(4)
@given(seed=st.integers(0, 2**32 - 1))
def test_level0_by_key_is_the_games_level0_at_every_state(name, seed):
    sc = SCENARIOS[name]
    game = sc.game
    rng = np.random.default_rng(seed)
    states = reachable_states(name, rng, 10)
    for player in (1, 2):
        cols = level0_key_columns(game, player)
        assert cols is not None and len(cols) < game.state_dim  # the driving games key level 0
        batch = np.concatenate([states, sharing_keys(states, cols, rng), sharing_keys(states, cols, rng)])
        graph = GameGraph(game)
        ids = graph.intern(batch)
        half = len(ids) // 2
        with CountedPlans(game) as plans:  # two calls: keys are remembered across calls
            got = np.concatenate([graph.level0(player, ids[:half]), graph.level0(player, ids[half:])])
        rows = graph.rows(ids)
        np.testing.assert_array_equal(got, game.level0_policy(player, rows))
        keys = {rows[i, cols].tobytes() for i in range(len(rows))}
        assert plans.rows == len(keys)  # one plan per distinct key, none twice


class TwoColumns(Game):
    """A game on pairs (a, b) of {0..3}: level 0 of player 1 reads a only, of player 2 both."""

    n_actions = (3, 2)
    state_dim = 2

    def step(self, states, u1, u2):
        return (states + np.stack([u1, u2], axis=1)) % 4.0

    def reward(self, player, states, u1, u2):
        return states[:, player - 1] - u1

    def level0_policy(self, player, states):
        a = states[:, 0:1]
        if player == 1:
            return np.where(np.arange(3) == a % 3, 1.0, 0.0)
        return np.where(np.arange(2) == (a + states[:, 1:2]) % 2, 0.7, 0.3)

    def level0_columns(self, player):
        return (0,) if player == 1 else (0, 1)

    def is_safe(self, states, t):
        return states[:, 0] != 3.0


@fast(30)
@given(st.integers(0, 2**32 - 1))
def test_a_game_keyed_in_part_and_a_tabular_game_unkeyed(seed):
    rng = np.random.default_rng(seed)
    game = TwoColumns()
    assert level0_key_columns(game, 1).tolist() == [0] and level0_key_columns(game, 2) is None
    graph = GameGraph(game)
    states = rng.integers(0, 4, (int(rng.integers(1, 30)), 2)).astype(np.float64)
    ids = graph.intern(states)
    for player in (1, 2):
        with CountedPlans(game) as plans:
            got = graph.level0(player, ids)
        np.testing.assert_array_equal(got, game.level0_policy(player, states))
        distinct = np.unique(states[:, :1] if player == 1 else states, axis=0)
        assert plans.rows == len(distinct)


@fast(30)
@given(cases(max_states=8), st.integers(0, 2**32 - 1))
def test_a_game_without_the_hook_plans_every_state(case, seed):
    game = case.game
    assert all(level0_key_columns(game, p) is None for p in (1, 2))
    graph = GameGraph(game)
    ids = graph.intern(game.all_states()[np.random.default_rng(seed).integers(0, case.S, 2 * case.S)])
    states = graph.rows(ids)[:, 0].astype(np.int64)
    np.testing.assert_array_equal(graph.level0(1, ids), np.asarray(game.pi1_level0)[states])
    np.testing.assert_array_equal(graph.level0(2, ids), np.asarray(game.pi2_level0)[states])


@pytest.mark.parametrize("cols, words", [((2,), "at least one column in [0, 2)"), ((), "at least one column"),
                                         ((1, 0), "sorted and distinct"), ((0, 0), "sorted and distinct"),
                                         ((0.0,), "must be integers"), (0, "must be a tuple")])
def test_bad_level0_columns_are_refused_naming_the_method(cols, words):
    bad = type("Bad", (TwoColumns,), {"level0_columns": lambda self, player: cols})
    with pytest.raises(ValueError, match=r"Bad\.level0_columns\(1\) .*" + words.replace("[", r"\[").replace(")", r"\)")):
        GameGraph(bad())


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@fast(4)
@given(seed=st.integers(0, 2**32 - 1))
def test_both_rewards_from_one_check_are_each_players_reward(name, seed):
    game = SCENARIOS[name].game
    rng = np.random.default_rng(seed)
    states = np.unique(reachable_states(name, rng, 12), axis=0)  # one graph row each
    a1, a2 = game.n_actions
    rows = np.repeat(states, a1 * a2, axis=0)
    u1, u2 = np.tile(np.repeat(np.arange(a1), a2), len(states)), np.tile(np.arange(a2), len(states) * a1)
    r1, r2 = game.rewards(rows, u1, u2)
    np.testing.assert_array_equal(r1, game.reward(1, rows, u1, u2))
    np.testing.assert_array_equal(r2, game.reward(2, rows, u1, u2))
    assert r1.tobytes() == game.reward(1, rows, u1, u2).tobytes()  # -0.0 and NaN bits too
    assert r2.tobytes() == game.reward(2, rows, u1, u2).tobytes()
    with pytest.MonkeyPatch.context() as mp:  # the same in blocks of a few entries
        mp.setattr(base, "_CHECK_BLOCK", game.checks.n * int(rng.integers(1, 20)))
        b1, b2 = game.rewards(rows, u1, u2)
    assert b1.tobytes() == r1.tobytes() and b2.tobytes() == r2.tobytes()
    # the graph: asking either player's rewards at some pairs fills both players' there
    graph = GameGraph(game)
    ids = graph.intern(states)
    pairs = rng.random((len(ids), a1, a2)) < 0.5
    first = int(rng.integers(1, 3))
    graph.rewards(first, ids, pairs)
    arrays = graph.state_arrays()
    for player in (1, 2):
        known = arrays[f"known_r{player}"]
        np.testing.assert_array_equal(known, pairs)
        i, b1, b2 = np.nonzero(known)
        np.testing.assert_array_equal(arrays[f"r{player}"][i, b1, b2], game.reward(player, graph.rows(i), b1, b2))
    np.testing.assert_array_equal(graph.rewards(3 - first, ids, pairs)[pairs], arrays[f"r{3 - first}"][pairs])


@fast(30)
@given(cases(max_states=8), st.integers(0, 2**32 - 1))
def test_a_game_without_joint_rewards_fills_the_player_asked_for(case, seed):
    game = case.game
    graph = GameGraph(game)
    ids = graph.intern(game.all_states())
    pairs = np.random.default_rng(seed).random((case.S, case.A1, case.A2)) < 0.5
    r1 = graph.rewards(1, ids, pairs)
    np.testing.assert_array_equal(r1[pairs], np.asarray(game.reward1)[pairs])
    assert not graph.state_arrays()["known_r2"].any()
    r1a, r2a = game.rewards(game.all_states(), np.zeros(case.S, dtype=np.int64), np.zeros(case.S, dtype=np.int64))
    np.testing.assert_array_equal(r1a, np.asarray(game.reward1)[:, 0, 0])  # the default: reward twice
    np.testing.assert_array_equal(r2a, np.asarray(game.reward2)[:, 0, 0])


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@fast(4)
@given(seed=st.integers(0, 2**32 - 1))
def test_tabulated_check_points_are_car_points(name, seed):
    game = SCENARIOS[name].game
    rng = np.random.default_rng(seed)
    states = reachable_states(name, rng, 12)
    off = states.copy()  # speeds off the lattice, and -0.0: the formula's path
    off[:, [2, 5]] += rng.choice([0.5, -0.25, 0.0], (len(off), 2))
    off[off == 0.0] = -0.0
    for batch in (states, off):
        for player in (1, 2):
            car = game.cars[player - 1]
            i = 3 * (player - 1)
            rows = np.repeat(batch, car.actions.n, axis=0)
            u = np.tile(np.arange(car.actions.n), len(batch))
            x, y, v = rows[:, i], rows[:, i + 1], rows[:, i + 2]
            m = Motion.of(car, y, v, u)
            new = game.checks.new1 if player == 1 else game.checks.new2
            got = game._points[player].points(x, y, v, u, m)
            expect = car_points(car, x, y, v, m, game.checks, new)
            for g, e in zip(got, expect):
                assert g.shape == e.shape and g.tobytes() == e.tobytes()
