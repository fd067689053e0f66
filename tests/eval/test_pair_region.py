"""Region tables for the crossing's pair games (:mod:`chmpc.eval.pair_region`).

- the pair starts cover every pair a start draw can hold, and one key serves every human and
  every M (the pair configs differ only in their start), another setting is another key;
- decisions of ``decide_pairwise`` on the tables equal the cold ones (no tables): the same
  action, gamma and value within 1e-12, safety too, at every step of closed-loop episodes from
  starts inside the region and beyond it, M = 1..3;
- pairs sharing one memo (the default) decide as pairs with one memo each.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.core.errors import ConfigError
from chmpc.engine.lattice import player_lattice
from chmpc.engine.multi import PairwiseModels, decide_pairwise
from chmpc.eval.pair_region import (
    block_product,
    build_pair_regions,
    pair_region_keys,
    pair_region_models,
    pair_starts,
)
from chmpc.scenarios.crossing import CrossingStarts, load_crossing, make
from chmpc.studies.crossing import crossing_spec, run_mix

#: A narrow start distribution, so the tables build in seconds: the region of the tests.
SMALL = CrossingStarts(ego_distance=(24.0, 26.0), human_offset=(-1.0, 1.0), spacing=(12.0, 13.0),
                       ego_speed=(8, 8), human_speed=(6, 8))
DEPTH = 1


def crossing(m: int, position: float = -25.0):
    config = load_crossing(overrides={"initial": {"humans": [{"position": position - 8.0 * j, "speed": 8}
                                                             for j in range(m)]}})
    game, _ = make(config)
    return config, game, crossing_spec(config)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pair-tables")
    _, game, spec = crossing(3)
    built = build_pair_regions(game, spec, SMALL, directory, DEPTH)
    assert len(built) == 1 and all(b.built and b.info.nbytes > 0 for b in built.values())
    again = build_pair_regions(game, spec, SMALL, directory, DEPTH)
    assert not any(b.built for b in again.values())
    return directory


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 3))
def test_the_pair_starts_hold_every_drawn_pair(seed, m):
    _, game, _ = crossing(m)
    starts = CrossingStarts()
    x = starts.sample(np.random.default_rng(seed), game)
    support = pair_starts(game, starts)
    for j in range(1, m + 1):
        row = game.pair_state(x, j)
        assert (support[j] == row).all(axis=1).any()


def test_the_pair_starts_are_the_pairs_of_every_placeable_human():
    _, game, _ = crossing(3)
    starts = CrossingStarts()
    assert starts.max_humans(game) == 3
    _, game4, _ = crossing(4, position=-20.0)
    with pytest.raises(ConfigError, match="spacing"):
        starts.sample(np.random.default_rng(0), game4)
    assert CrossingStarts(spacing=(6.0, 8.0)).max_humans(game4) == 4
    one = starts.pair_support(game, 1)
    assert len(np.unique(one, axis=0)) == len(one) == 29 * 17 * 2 * 2  # d, offset, two speeds each
    for j, (lo, hi) in ((1, (-4.0, 4.0)), (3, (12.0, 28.0))):  # how much farther back human j starts: offset + spacings
        behind = -starts.pair_support(game, j)[:, 4] + starts.pair_support(game, j)[:, 0]
        assert behind.min() == lo and behind.max() == hi
        assert set(behind * 2) == set(np.arange(2 * lo, 2 * hi + 1))


def test_the_block_product_holds_the_rows_and_all_their_combinations():
    _, game, _ = crossing(1)
    rows = CrossingStarts().pair_support(game, 1)[::37]
    product = block_product(game.pair_game(1), rows)
    e, h = np.unique(rows[:, :3], axis=0), np.unique(rows[:, 3:], axis=0)
    assert len(product) == len(e) * len(h) == len(np.unique(product, axis=0))
    assert all((product == r).all(axis=1).any() for r in rows)
    assert np.array_equal(block_product(game.pair_game(1), product), product)
    for player in (1, 2):  # the lattice of the rows is the lattice of their product
        a, b = (player_lattice(game.pair_game(1), player, r, 3) for r in (rows, product))
        assert np.array_equal(a.counts, b.counts)
        assert set(map(tuple, a.states)) == set(map(tuple, b.states))


def test_one_region_serves_every_human_and_every_m():
    keys = {k for m in (1, 2, 3) for k in pair_region_keys(*crossing(m)[1:], CrossingStarts(), 4)}
    _, game4, spec4 = crossing(4, position=-20.0)
    keys |= set(pair_region_keys(game4, spec4, CrossingStarts(spacing=(6.0, 8.0)), 4))
    assert len(keys) == 1  # the same pair blocks: the same product of starts
    _, game, spec = crossing(2)
    (key,) = set(pair_region_keys(game, spec, CrossingStarts(), 4))
    assert pair_region_keys(game, spec, CrossingStarts(), 5)[0] != key
    assert pair_region_keys(game, spec, SMALL, 4)[0] != key
    hot = load_crossing(overrides={"reward": {"collision_penalty": 50.0}})
    hot_game, _ = make(hot)
    assert pair_region_keys(hot_game, crossing_spec(hot), CrossingStarts(), 4)[0] != key
    with pytest.raises(ConfigError, match="4 humans on one approach"):
        pair_region_keys(game4, spec4, CrossingStarts(), 4)


def _same(a, b) -> None:
    assert a.action == b.action
    assert np.array_equal(a.gamma, b.gamma)
    assert abs(a.value - b.value) <= 1e-12 and abs(a.safety - b.safety) <= 1e-12
    assert a.decision.feasible == b.decision.feasible and a.decision.fallback == b.decision.fallback


@pytest.mark.parametrize("m", [1, 2, 3])
def test_decisions_on_the_tables_equal_the_cold_ones(cache_dir, m):
    """Whole closed-loop episodes: the first DEPTH steps inside the region (SMALL's starts),
    then beyond it; and from starts of the full distribution, mostly outside it."""
    config, game, spec = crossing(m)
    rng = np.random.default_rng(100 + m)
    inside = [SMALL.sample(rng, game) for _ in range(2)]
    beyond = [CrossingStarts().sample(rng, game)]
    for e, x in enumerate(inside + beyond):
        levels = tuple(int(k) for k in rng.integers(1, 3, size=m))
        tabled = run_mix(config, levels, seed=e, x0=x,
                         models=pair_region_models(game, spec, SMALL, cache_dir, DEPTH))
        cold = run_mix(config, levels, seed=e, x0=x, models=PairwiseModels(game, spec))
        assert tabled.states == cold.states and tabled.actions == cold.actions
        for a, b in zip(tabled.decisions, cold.decisions, strict=True):
            _same(a, b)
    models = pair_region_models(game, spec, SMALL, cache_dir, DEPTH)
    store = models.pairs[0].graph.store
    assert len({id(p) for p in models.pairs}) == 1 and store is not None
    rows = np.array([game.pair_state(x, j) for x in inside for j in range(1, m + 1)])
    assert (np.stack(store.locate(rows)) >= 0).all()  # the inside starts are read from the tables


@pytest.mark.parametrize("m", [2, 3])
def test_pairs_sharing_one_memo_decide_as_separate_memos(m):
    _, game, spec = crossing(m)
    rng = np.random.default_rng(7 + m)
    shared, apart = PairwiseModels(game, spec), PairwiseModels(game, spec, share=False)
    assert len({id(p) for p in shared.pairs}) == 1 and len({id(p) for p in apart.pairs}) == m
    for _ in range(3):
        x = CrossingStarts().sample(rng, game)
        beliefs = [np.array(b) for b in rng.dirichlet(np.ones(2), size=m)]
        _same(decide_pairwise(shared, x, beliefs), decide_pairwise(apart, x, beliefs))
    with pytest.raises(ConfigError, match="stores"):
        PairwiseModels(game, spec, stores=[None])


def test_the_tables_command_builds_the_crossing_pair_region(tmp_path):
    from click.testing import CliRunner

    from chmpc.cli import main

    args = ["tables", "crossing", "--table-depth", "0", "--tables-dir", str(tmp_path)]
    first = CliRunner().invoke(main, args)
    assert first.exit_code == 0, first.output
    assert "pair region tables for D = 0 from 10788 pair starts, built in" in first.output
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 0 and "found in the cache" in again.output


def test_a_four_way_region_holds_both_lanes_and_decides_as_cold(tmp_path):
    """Humans from both approaches: the region's pair starts hold the north lane's rows too, the
    drawn pairs lie in them, and closed-loop decisions on its tables equal the cold ones."""
    from chmpc.scenarios.crossing import config_with_roads

    config = config_with_roads(load_crossing(), ("south", "north", "north"))
    game, _ = make(config)
    spec = crossing_spec(config)
    (key,) = set(pair_region_keys(game, spec, SMALL, DEPTH))
    assert key not in set(pair_region_keys(*crossing(3)[1:], SMALL, DEPTH))  # another lane, another region
    rng = np.random.default_rng(4)
    x = SMALL.sample(rng, game)
    models = pair_region_models(game, spec, SMALL, tmp_path, DEPTH)
    store = models.pairs[0].graph.store
    rows = np.array([game.pair_state(x, j) for j in (1, 2, 3)])
    assert (np.stack(store.locate(rows)) >= 0).all()
    for e, levels in enumerate(((2, 1, 2), (1, 2, 1))):
        tabled = run_mix(config, levels, seed=e, x0=x, models=models)
        cold = run_mix(config, levels, seed=e, x0=x, models=PairwiseModels(game, spec))
        assert tabled.states == cold.states and tabled.actions == cold.actions
        for a, b in zip(tabled.decisions, cold.decisions, strict=True):
            _same(a, b)
