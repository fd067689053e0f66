"""Offline tables: exact memo of the level-k models, saved and restored bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import cases, fast

from chmpc import CHAgent, GameSpec, LevelKHuman, LevelKModels, TabularGame, decide, run_episode
from chmpc.engine.tables import cached_models, load_tables, reachable, save_tables, tabulate
from chmpc.scenarios import load_scenario
from chmpc.scenarios.starts import sample_start


def small_game(seed: int = 0, s: int = 12) -> tuple[TabularGame, GameSpec]:
    rng = np.random.default_rng(seed)

    def policy(rows: int, cols: int) -> np.ndarray:
        p = rng.random((rows, cols))
        return p / p.sum(axis=1, keepdims=True)

    game = TabularGame(rng.integers(0, s, (s, 3, 2)), rng.normal(size=(s, 3, 2)), rng.normal(size=(s, 3, 2)),
                       rng.random(s) < 0.8, policy(s, 3), policy(s, 2))
    return game, GameSpec(3, 0.9, 0.2, (1, 2), (0.5, 0.5))


def test_reachable_is_the_breadth_first_closure():
    game, spec = small_game()
    models = LevelKModels(game, spec)
    ids = reachable(models, game.row(0), 2)
    states = {int(r[0]) for r in models.graph.rows(ids)}
    expect = {0}
    frontier = {0}
    for _ in range(2):
        frontier = {int(game.next_state[x, u, v]) for x in frontier for u in range(3) for v in range(2)}
        expect |= frontier
    assert states == expect


def reachable_by_set_operations(models, starts, depth, stop=None):  # noqa: ANN001, ANN201
    """The reference: np.unique / union1d / setdiff1d over the ids, frontier by frontier."""
    graph = models.graph
    frontier = np.unique(graph.intern(np.atleast_2d(np.asarray(starts, dtype=np.float64))))
    seen = frontier.copy()
    for _ in range(depth):
        if stop is not None and len(frontier):
            frontier = frontier[~np.array([stop(r) for r in graph.rows(frontier)], dtype=bool)]
        if not len(frontier):
            break
        frontier = np.setdiff1d(np.unique(graph.successors(frontier)), seen, assume_unique=True)
        seen = np.union1d(seen, frontier)
    return seen


@fast(40)
@given(cases(max_states=8), st.integers(0, 2**32 - 1), st.integers(0, 5), st.booleans())
def test_reachable_equals_the_set_operations(case, seed, depth, stopping):
    """On a graph that already holds other states (ids not in id order of reach), with and without stop."""
    rng = np.random.default_rng(seed)
    game = case.game
    stop = (lambda row: int(row[0]) % 3 == 0) if stopping else None
    starts = game.all_states()[rng.integers(0, case.S, int(rng.integers(1, 4)))]
    models, ref = LevelKModels(game, case.spec), LevelKModels(game, case.spec)
    earlier = game.all_states()[rng.permutation(case.S)[: int(rng.integers(0, case.S + 1))]]
    for m in (models, ref):
        m.graph.intern(earlier)
    got = reachable(models, starts, depth, stop)
    np.testing.assert_array_equal(got, reachable_by_set_operations(ref, starts, depth, stop))
    assert got.dtype == np.int64


def test_reachable_from_scenario_starts_equals_the_set_operations():
    sc = load_scenario("merging")
    rng = np.random.default_rng(5)
    starts = np.array([sample_start(sc, rng) for _ in range(3)])
    got = reachable(LevelKModels(sc.game, sc.spec), starts, 3, sc.done)
    np.testing.assert_array_equal(got, reachable_by_set_operations(LevelKModels(sc.game, sc.spec), starts, 3, sc.done))
    assert len(got) > 100


def test_tabulated_episode_meets_no_new_state_and_matches_a_cold_one():
    game, spec = small_game(1)
    warm = LevelKModels(game, spec)
    tabulate(warm, game.row(0), depth=6)
    before = warm.graph.n_states
    known = {k: len(v) for k, v in warm.state_arrays().items() if k.startswith("policy/")}
    trace = run_episode(game, CHAgent(warm), LevelKHuman(warm, 2), game.row(0), 6, np.random.default_rng(3))
    after = {k: len(v) for k, v in warm.state_arrays().items() if k.startswith("policy/")}
    assert warm.graph.n_states == before and after == known  # every lookup was in the tables
    cold = LevelKModels(game, spec)
    again = run_episode(game, CHAgent(cold), LevelKHuman(cold, 2), game.row(0), 6, np.random.default_rng(3))
    assert trace.ego_actions == again.ego_actions and trace.states == again.states
    assert np.allclose([d.value for d in trace.decisions], [d.value for d in again.decisions], atol=1e-12)


def test_saved_tables_restore_exactly(tmp_path):
    game, spec = small_game(2)
    models = LevelKModels(game, spec)
    tabulate(models, game.row(0), depth=3)
    path = save_tables(models, tmp_path / "t.npz", key="k1")
    restored = load_tables(game, spec, path, key="k1")
    assert restored is not None and restored.graph.n_states == models.graph.n_states
    states = models.graph.rows(np.arange(models.graph.n_states))
    for k in (1, 2):
        assert np.array_equal(restored.policy(2, k, states), models.policy(2, k, states))
    b = np.array([0.5, 0.5])
    d1, d2 = decide(models, game.row(0), b), decide(restored, game.row(0), b)
    assert d1.value == d2.value and np.array_equal(d1.gamma, d2.gamma)
    assert load_tables(game, spec, path, key="other") is None  # another game or setting: not used
    assert load_tables(game, spec, tmp_path / "missing.npz", key="k1") is None


def test_cached_models_build_once_then_load(tmp_path):
    game, spec = small_game(3)
    first, build = cached_models(game, spec, "config-a", tmp_path, game.row(0), 2, name="g")
    assert build is not None and build.roots > 0
    second, again = cached_models(game, spec, "config-a", tmp_path, game.row(0), 2, name="g")
    assert again is None and second.graph.n_states == first.graph.n_states
    _, other = cached_models(game, spec, "config-b", tmp_path, game.row(0), 2, name="g")
    assert other is not None  # a changed configuration never reads the old tables


def test_restore_needs_an_empty_graph():
    game, spec = small_game(4)
    models = LevelKModels(game, spec)
    tabulate(models, game.row(0), depth=1)
    with pytest.raises(ValueError):
        models.restore(models.state_arrays())
