"""Lattice tables on disk (:mod:`chmpc.engine.lattice_store`), held to the tables and to cold models.

- what the store answers is the tables' numbers, bit for bit: Q at every valid state, R^1
  decoded from its codes and the packed step-safety bits at every entry of P_t; a state outside
  the region (or a block not in the lattice) is reported as not found;
- models reading the store decide as fresh cold models do (action, value, Gamma equal, bit for
  bit) on starts inside the region and beyond it, and their memo holds the same numbers;
- a store is refused by name when it is missing, of another format, key or game.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_lattice import BACKENDS, SCENARIOS, starts_of

from chmpc import LevelKModels, decide
from chmpc.core.errors import ConfigError
from chmpc.engine.lattice import build_lattice
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.lattice_store import LatticeStore, save_store
from chmpc.engine.warm import warm_up
from chmpc.scenarios import PAPER_SCENARIOS


def _built(name: str, tmp_path, depth: int = 2, scope: str = "ego"):
    sc = SCENARIOS[name]
    starts = starts_of(name, np.random.default_rng(7), 2)
    tab = build_lattice(sc.game, sc.spec, starts, depth=depth, backend=BACKENDS[-1], ego_steps=True)
    info = save_store(tab, tmp_path / "store", "k1", scope)
    return sc, starts, tab, info


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_the_store_answers_the_tables_numbers(name, tmp_path):
    sc, _, tab, info = _built(name, tmp_path, scope="all")
    store = LatticeStore(tmp_path / "store", sc.game, sc.spec, key="k1")
    assert set(store.models) == set(tab.q) and info.nbytes > 0
    rng = np.random.default_rng(1)
    for key, q in tab.q.items():
        e = rng.integers(0, q.ok.shape[0], 60)
        h = rng.integers(0, q.ok.shape[1], 60)
        got, found = store.q_rows(*key, tab.rows(e, h))
        np.testing.assert_array_equal(found, q.ok[e, h])
        np.testing.assert_array_equal(got[found], q.values[e, h][found])
    ne, nh = tab.rect(tab.depth)
    e, h = rng.integers(0, ne, 80), rng.integers(0, nh, 80)
    r1, safe, found = store.ego_step_rows(tab.rows(e, h))
    assert found.all()
    np.testing.assert_array_equal(r1, tab.rewards[1].at(e, h))
    np.testing.assert_array_equal(safe, tab.safe[e, h])
    # beyond P_t (deeper blocks of the lattice) and off the lattice: not found
    far = tab.rows(np.array([len(tab.lattices[0].states) - 1]), np.array([len(tab.lattices[1].states) - 1]))
    off = far.copy()
    off[0, sc.game.player_columns(1)[0]] += 1e6
    assert not store.ego_step_rows(far)[2].any() and not store.ego_step_rows(off)[2].any()
    assert not store.q_rows(2, sc.spec.levels[0], off)[1].any()


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_models_on_the_store_decide_as_cold_models(name, tmp_path):
    sc, starts, tab, _ = _built(name, tmp_path)
    backend = BACKENDS[-1]
    store = LatticeStore(tmp_path / "store", sc.game, sc.spec)
    stored = LevelKModels(sc.game, sc.spec, backend=backend, store=store)
    cold = LevelKModels(sc.game, sc.spec, backend=backend)
    b = np.asarray(sc.spec.prior)
    rng = np.random.default_rng(3)
    ne, nh = tab.rect(0)
    inside = tab.rows(rng.integers(0, ne, 3), rng.integers(0, nh, 3))
    deep = tab.rows(np.array([len(tab.lattices[0].states) - 1]), np.array([len(tab.lattices[1].states) - 1]))
    for x in [*starts, *inside, *deep]:
        d1, d2 = decide(stored, x, b), decide(cold, x, b)
        assert d1.action == d2.action and d1.value == d2.value and np.array_equal(d1.gamma, d2.gamma)
    for k in sc.spec.levels:  # the memo's numbers, at every state either has met
        rows = cold.graph.rows(np.arange(cold.graph.n_states))
        np.testing.assert_array_equal(stored.policy(2, k, rows), cold.policy(2, k, rows))
        np.testing.assert_array_equal(stored.q_values(2, k, rows), cold.q_values(2, k, rows))
    ids = stored.graph.intern(rows)
    np.testing.assert_array_equal(stored.graph.rewards(1, ids), cold.graph.rewards(1, cold.graph.intern(rows)))


def test_a_store_from_a_start_is_read_without_computing(tmp_path):
    """A decision at a start of the region reads every model number from the store: the
    models' W memos stay empty (nothing of the recursion runs)."""
    sc, starts, _, _ = _built("intersection", tmp_path)
    store = LatticeStore(tmp_path / "store", sc.game, sc.spec)
    models = LevelKModels(sc.game, sc.spec, store=store)
    decide(models, starts[0], np.asarray(sc.spec.prior))
    assert not models._w and all(key[0] == 2 for key in models._q)


def test_bad_stores_are_refused_by_name(tmp_path):
    sc, _, tab, _ = _built("intersection", tmp_path)
    with pytest.raises(ConfigError, match="tables"):
        LatticeStore(tmp_path / "nowhere", sc.game, sc.spec)
    with pytest.raises(ConfigError, match="another configuration"):
        LatticeStore(tmp_path / "store", sc.game, sc.spec, key="other")
    with pytest.raises(ConfigError, match="other actions"):
        LatticeStore(tmp_path / "store", SCENARIOS["merging"].game, sc.spec)
    meta = tmp_path / "store" / "meta.json"
    meta.write_text(json.dumps(json.loads(meta.read_text()) | {"format": 0}))
    with pytest.raises(ConfigError, match="format"):
        LatticeStore(tmp_path / "store", sc.game, sc.spec)
    with pytest.raises(ConfigError, match="scope"):
        save_store(tab, tmp_path / "s2", "k", scope="some")
    save_store(tab, tmp_path / "s3", "k")
    store = LatticeStore(tmp_path / "s3", sc.game, sc.spec)
    other = SCENARIOS["overtaking"]
    with pytest.raises(ValueError, match="another game"):
        LevelKModels(other.game, other.spec, store=store)


def test_the_build_reports_its_progress_part_by_part():
    sc = SCENARIOS["overtaking"]
    calls = []
    tab = build_lattice(sc.game, sc.spec, starts_of("overtaking", np.random.default_rng(2), 1), depth=1,
                        ego_steps=True, progress=lambda what, done, total: calls.append((what, done, total)))
    models = [key for key in tab.demands]
    assert [c[1] for c in calls] == list(range(len(models) + 1))  # each model, then the ego's steps
    assert {c[2] for c in calls} == {len(models) + 1} and calls[-1][0] == "ego steps"
    assert {c[0] for c in calls[:-1]} == {f"pi^{{{p},{k}}}" for p, k in models}


def test_a_warm_up_changes_no_later_number(tmp_path):
    """warm_up decides on throwaway models: decisions made after it, on the same store and on
    the spot, equal those of models that never saw it, bit for bit, and it reports its time
    (0.0 without numba, where there is nothing to load)."""
    sc, starts, _, _ = _built("intersection", tmp_path)
    store = LatticeStore(tmp_path / "store", sc.game, sc.spec)
    b = np.asarray(sc.spec.prior)
    before = [decide(LevelKModels(sc.game, sc.spec, store=s), starts[1], b) for s in (store, None)]
    seconds = warm_up(sc.game, sc.spec, starts[0], store)
    after = [decide(LevelKModels(sc.game, sc.spec, store=s), starts[1], b) for s in (store, None)]
    assert (seconds > 0.0) == AVAILABLE and seconds >= 0.0
    for d1, d2 in zip(before, after):
        assert d1.action == d2.action and d1.value == d2.value and np.array_equal(d1.gamma, d2.gamma)
