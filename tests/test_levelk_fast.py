"""The level-k models' fast paths held to their references.

- :class:`chmpc.engine.intern.StateIndex`: the compiled hash table gives the dict's ids;
- :func:`chmpc.engine.graph.distinct_ids` is ``np.unique``;
- the graph's entries filled in part (only the pairs a policy weighs) equal the game's own
  step and reward, and completing a row later gives the whole row;
- the compiled steps of the W recursion (:mod:`chmpc.engine.levelk_kernels`) equal the numpy
  ones bit for bit, and both the state-by-state rule (a state's bracket constant over the
  other's actions taken is returned as it is); models skip the other's policy where nothing depends
  on it; models built on either (backend "numba" / "numpy") have the same graph, the same
  Q and policies (to 1e-12) and the same decisions, on random tabular games and on states of
  every driving scenario.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from oracles import LevelKOracle
from strategies import cases, fast

from chmpc import LevelKModels, decide
from chmpc.engine import levelk_kernels as kernels
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.graph import GameGraph, distinct_ids
from chmpc.engine.intern import StateIndex
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario
from chmpc.scenarios.starts import sample_start

needs_numba = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")
TOL = 1e-12


@fast(60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 700), st.integers(1, 5), st.integers(1, 6))
def test_distinct_ids_is_np_unique(seed, n, batches, bound_scale):
    rng = np.random.default_rng(seed)
    bound = n * bound_scale
    for _ in range(batches):
        values = rng.integers(0, bound, rng.integers(0, 3 * n))
        np.testing.assert_array_equal(distinct_ids(values, bound), np.unique(values))


@needs_numba
@fast(60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 600), st.integers(1, 8), st.integers(1, 4))
def test_state_index_compiled_gives_the_dicts_ids(seed, pool_size, batches, dim):
    """Rows drawn with repeats from a pool (more than the tables' first sizes, so they grow):
    the same ids and new positions from both indexes, numbered by first appearance."""
    rng = np.random.default_rng(seed)
    pool = rng.integers(-3, 4, (pool_size, dim)) / 2.0
    compiled, reference = StateIndex(dim, "numba"), StateIndex(dim, "numpy")
    seen: dict[bytes, int] = {}
    for _ in range(batches):
        rows = pool[rng.integers(0, pool_size, rng.integers(0, 2 * pool_size))] + 0.0
        ids_c, new_c = compiled.add(rows)
        ids_r, new_r = reference.add(rows)
        np.testing.assert_array_equal(ids_c, ids_r)
        np.testing.assert_array_equal(new_c, new_r)
        for i, row in enumerate(rows):  # the definition: ids in order of first appearance
            expect = seen.setdefault(row.tobytes(), len(seen))
            assert ids_c[i] == expect
        assert compiled.n == reference.n == len(seen)
    for row in pool:
        got = seen.get((row + 0.0).tobytes())
        assert compiled.get_one(row + 0.0) == reference.get_one(row + 0.0) == got


@fast(60)
@given(cases(max_states=8), st.integers(0, 2**32 - 1))
def test_graph_entries_filled_in_part_are_the_games(case, seed):
    """successors / rewards asked for some pairs hold T and R^i there (and -1 / 0 elsewhere
    until asked); the rows asked for whole afterwards are the whole rows."""
    rng = np.random.default_rng(seed)
    game = case.game
    graph = GameGraph(game)
    ids = graph.intern(game.all_states()[rng.integers(0, case.S, rng.integers(1, 2 * case.S))])
    pairs = rng.random((len(ids), case.A1, case.A2)) < 0.4
    nxt = graph.successors(ids, pairs)
    r1, r2 = graph.rewards(1, ids, pairs), graph.rewards(2, ids, pairs)
    states = graph.rows(ids)[:, 0].astype(np.int64)
    true_next = graph.intern(game.all_states())[np.asarray(game.next_state)[states]]
    asked = np.zeros((case.S, case.A1, case.A2), dtype=bool)
    np.logical_or.at(asked, states, pairs)  # an id may repeat in ids
    got = asked[states]
    np.testing.assert_array_equal(nxt[got], true_next[got])
    assert np.all(nxt[~got] == -1)
    for r, table in ((r1, game.reward1), (r2, game.reward2)):
        np.testing.assert_array_equal(r[got], np.asarray(table)[states][got])
        assert np.all(r[~got] == 0.0)
    np.testing.assert_array_equal(graph.successors(ids), true_next)
    np.testing.assert_array_equal(graph.rewards(1, ids), np.asarray(game.reward1)[states])
    np.testing.assert_array_equal(graph.rewards(2, ids), np.asarray(game.reward2)[states])


@needs_numba
@fast(60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 4), st.integers(1, 4), st.integers(1, 9))
def test_compiled_w_steps_equal_the_numpy_steps(seed, n, a_own, a_oth, width):
    rng = np.random.default_rng(seed)
    pi = rng.random((n, a_oth)) * (rng.random((n, a_oth)) < 0.6)
    rew = rng.normal(size=(n, a_own, a_oth)) * 50
    rows = rng.normal(size=(n + 7, width)) * 50
    nxt = rng.integers(0, n + 7, (n, a_own, a_oth))
    nxt[np.broadcast_to(pi[:, None, :] == 0.0, nxt.shape)] = -1  # never read where not taken
    lam = float(rng.uniform(0.1, 1.0))
    if rng.random() < 0.5:  # some brackets constant over the o taken (the rule's case)
        flat = rng.random(n) < 0.5
        rew[flat] = rew[flat][:, :, :1]
        rows[nxt[flat][nxt[flat] >= 0]] = rows[0]
    for got, expect in ((kernels.last_step_compiled(pi, rew), kernels.last_step_numpy(pi, rew)),
                        (kernels.step_compiled(pi, rew, nxt, rows, lam), kernels.step_numpy(pi, rew, nxt, rows, lam))):
        np.testing.assert_array_equal(got, expect)  # the same additions in the same order
    swapped = rew.transpose(0, 2, 1).copy().transpose(0, 2, 1)  # the strided view player 2 passes
    np.testing.assert_array_equal(kernels.last_step_compiled(pi, swapped), kernels.last_step_numpy(pi, rew))


def literal_step(pi: np.ndarray, bracket: np.ndarray) -> np.ndarray:
    """W per (state, own action, continuation), state by state: the bracket at the first o taken
    where the state's bracket has one value over the o taken for every (a, c), else
    sum_o pi(x, o) bracket(o) added from 0.0 for o = 0, 1, ... at every entry."""
    n, a_own, a_oth, width = bracket.shape
    out = np.zeros((n, a_own, width))
    for i in range(n):
        taken = [o for o in range(a_oth) if pi[i, o] > 0.0]
        flat = all(bracket[i, a, o, c] == bracket[i, a, taken[0], c]
                   for a, o, c in itertools.product(range(a_own), taken, range(width)))
        for a, c in itertools.product(range(a_own), range(width)):
            if flat:
                out[i, a, c] = bracket[i, a, taken[0], c]
            else:
                for o in taken:
                    out[i, a, c] += pi[i, o] * bracket[i, a, o, c]
    return out


@fast(60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 3), st.integers(1, 4), st.integers(1, 3))
def test_the_expectation_of_a_constant_is_the_constant(seed, n, a_own, a_oth, width):
    """W_m(x, .) is the bracket R + lambda W_{m-1} itself where the state's takes one value over
    every o the other takes (values that differ at untaken o are not read), and the ordered sum
    elsewhere: both kernels (numpy and compiled) equal the state-by-state rule bit for bit,
    and a constant bracket is returned exactly even where pi's sum rounds away from 1."""
    rng = np.random.default_rng(seed)
    pi = rng.random((n, a_oth)) * (rng.random((n, a_oth)) < 0.7)
    pi[np.arange(n), rng.integers(0, a_oth, n)] += 0.1  # every row takes some o
    pi /= pi.sum(axis=1, keepdims=True)
    rew = np.round(rng.normal(size=(n, a_own, a_oth)) * 3, 1)
    rows = np.round(rng.normal(size=(n + 5, width)) * 3, 1)
    nxt = rng.integers(0, n + 5, (n, a_own, a_oth))
    for i in np.flatnonzero(rng.random(n) < 0.6):  # constant over the taken o only
        taken = pi[i] > 0.0
        rew[i][:, taken] = rew[i][:, taken][:, :1]
        nxt[i][:, taken] = nxt[i][:, taken][:, :1]
    lam = float(rng.choice([1.0, 0.9]))
    last = literal_step(pi, rew[..., None])[:, :, 0]
    w_next = rows[nxt]  # (n, a_own, a_oth, width)
    step = literal_step(pi, rew[..., None] + lam * w_next).reshape(n, -1)
    backends = [(kernels.last_step_numpy, kernels.step_numpy)]
    if AVAILABLE:
        backends.append((kernels.last_step_compiled, kernels.step_compiled))
    for last_fn, step_fn in backends:
        np.testing.assert_array_equal(last_fn(pi, rew), last)
        np.testing.assert_array_equal(step_fn(pi, rew, nxt, rows, lam), step)
    const = rng.uniform(-50, 50)
    third = np.full((1, 1, 3), const)
    p3 = np.array([[0.1, 0.2, 0.7]])  # 0.1 + 0.2 + 0.7 != 1.0 in floats
    assert kernels.last_step_numpy(p3, third)[0, 0] == const


@needs_numba
@fast(30)
@given(cases(levels=[1, 2, 3]))
def test_models_weigh_by_the_other_only_where_it_matters(case):
    """A level-k model computes the other's policy at a state only where some bracket of its
    W recursion there depends on the other's action: on a game where nothing depends on
    player 1's action for player 2, pi^{2,2} and pi^{2,3} are computed without any pi^{1,k}."""
    game = case.game
    r2 = np.broadcast_to(np.asarray(game.reward2)[:, :1, :], np.shape(game.reward2)).copy()
    nxt = np.broadcast_to(np.asarray(game.next_state)[:, :1, :], np.shape(game.next_state)).copy()
    apart = type(game)(next_state=nxt, reward1=game.reward1, reward2=r2, safe=game.safe,
                       pi1_level0=game.pi1_level0, pi2_level0=game.pi2_level0)
    oracle = LevelKOracle.from_game(apart, case.spec)
    for backend in ("numba", "numpy"):
        models = LevelKModels(apart, case.spec, backend=backend)
        states = apart.all_states()
        for k in (2, 3):
            np.testing.assert_allclose(models.q_values(2, k, states), oracle.q_table(2, k), rtol=1e-10, atol=1e-10)
        assert all(not memo.known.view.any() for (p, _), memo in models._policy.items() if p == 1)


def assert_same_models(fast_m: LevelKModels, ref: LevelKModels) -> None:
    """The same graph (states, one-step data, which entries are known) and, for every memo,
    the same known ids with the same rows to 1e-12."""
    mine, theirs = fast_m.state_arrays(), ref.state_arrays()
    assert mine.keys() == theirs.keys()
    for name, value in mine.items():
        if name.startswith("graph/"):
            np.testing.assert_array_equal(value, theirs[name], err_msg=name)
        elif name.endswith("/rows"):
            known = mine[name[: -len("rows")] + "known"]
            np.testing.assert_array_equal(known, theirs[name[: -len("rows")] + "known"], err_msg=name)
            np.testing.assert_allclose(value[known], theirs[name][known], rtol=TOL, atol=TOL, err_msg=name)


def assert_same_decision(d1, d2) -> None:  # noqa: ANN001
    assert d1.action == d2.action and d1.feasible == d2.feasible
    np.testing.assert_allclose(d1.gamma, d2.gamma, rtol=0, atol=TOL)
    assert abs(d1.value - d2.value) <= TOL * max(1.0, abs(d2.value))
    assert abs(d1.safety - d2.safety) <= TOL


@needs_numba
@fast(60)
@given(cases(levels=[0, 1, 2, 3]), st.integers(0, 2**32 - 1))
def test_fast_models_equal_the_numpy_models_on_tabular_games(case, seed):
    fast_m = LevelKModels(case.game, case.spec, backend="numba")
    ref = LevelKModels(case.game, case.spec, backend="numpy")
    states = case.game.all_states()
    for player, k in itertools.product((1, 2), (1, 2, 3)):
        np.testing.assert_allclose(fast_m.q_values(player, k, states), ref.q_values(player, k, states),
                                   rtol=TOL, atol=TOL)
        np.testing.assert_allclose(fast_m.policy(player, k, states), ref.policy(player, k, states),
                                   rtol=TOL, atol=TOL)
    x = int(np.random.default_rng(seed).integers(0, case.S))
    b = np.asarray(case.spec.prior)
    assert_same_decision(decide(fast_m, case.game.row(x), b), decide(ref, case.game.row(x), b))
    assert_same_models(fast_m, ref)


SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}


def scenario_state(name: str, seed: int) -> np.ndarray:
    """A campaign start of the scenario, then 0-3 steps of random actions of both cars."""
    sc = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    x = sample_start(sc, rng)[None, :]
    a1, a2 = sc.game.n_actions
    for _ in range(int(rng.integers(0, 4))):
        x = sc.game.step(x, rng.integers(0, a1, 1), rng.integers(0, a2, 1))
    return x[0]


@needs_numba
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@fast(3)
@given(seed=st.integers(0, 2**32 - 1))
def test_fast_models_equal_the_numpy_models_on_scenario_states(name, seed):
    """A decision from a random state of each scenario: same graph, memos and decision; and
    every entry the graph filled (in part) is the game's step and reward."""
    sc = SCENARIOS[name]
    state = scenario_state(name, seed)
    assume(bool(sc.game.is_safe(state[None, :], 0)[0]))
    b = np.asarray(sc.spec.prior)
    fast_m = LevelKModels(sc.game, sc.spec, backend="numba")
    ref = LevelKModels(sc.game, sc.spec, backend="numpy")
    assert_same_decision(decide(fast_m, state, b), decide(ref, state, b))
    assert_same_models(fast_m, ref)
    arrays = fast_m.graph.state_arrays()
    rows, nxt = arrays["rows"], arrays["next"]
    i, u1, u2 = np.nonzero(nxt >= 0)
    np.testing.assert_array_equal(rows[nxt[i, u1, u2]], sc.game.step(rows[i], u1, u2) + 0.0)
    for player in (1, 2):
        i, u1, u2 = np.nonzero(arrays[f"known_r{player}"])
        np.testing.assert_array_equal(arrays[f"r{player}"][i, u1, u2], sc.game.reward(player, rows[i], u1, u2))


def test_caches_growing_in_lockstep_do_not_all_double_at_once():
    """25 GrowingRows filled id by id in lockstep (as a graph's and a memo's caches are): past
    the first few thousand rows no extend reallocates more than a few of them (they double at
    different sizes), and every one keeps exactly its rows."""
    from chmpc.engine.graph import GrowingRows

    caches = [GrowingRows((3,), np.float64) for _ in range(25)]
    rng = np.random.default_rng(0)
    worst = 0
    for i in range(400):
        rows = rng.normal(size=(int(rng.integers(1, 200 if i % 50 else 3000)), 3))  # a large block now and then
        before = [c._data.shape[0] for c in caches]
        for c in caches:
            c.extend(rows)
        if caches[0].n > 4096:
            worst = max(worst, sum(c._data.shape[0] != b for c, b in zip(caches, before)))
        assert all(np.array_equal(c.view[-len(rows):], rows) for c in caches)
    assert all(c.n == caches[0].n for c in caches) and caches[0].n > 20_000
    assert worst <= 8, worst
