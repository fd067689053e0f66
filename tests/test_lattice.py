"""The bulk level-k tables over the product lattice of a factored game, held to the memo.

- a per-player lattice is the breadth-first closure of the starts' blocks, with its transitions;
- the W steps over a rectangle (:mod:`chmpc.engine.lattice_kernels`) are the memo's own steps
  (:mod:`chmpc.engine.levelk_kernels`) on the gathered block: compiled bit for bit with the
  compiled step, numpy bit for bit with the numpy step, and the validity the same in both;
- on every packaged scenario, from sampled starts: pi^{i,k} and Q^{i,k} at random valid
  states are :class:`LevelKModels`' numbers, bit for bit on the same backend, and within
  1e-12 across backends (the memo's own numpy and compiled steps differ by that much: numpy's
  einsum associates the sum over the other's actions differently); level 0 read per key is
  the game's level 0; on a lattice cut short the invalid states are exactly those whose
  closure leaves it (a plain recursion over the lattice with the memo's probabilities);
- tables loaded into fresh models are hit by their lookups and give the same decisions;
- a game that is not factored, and bad arguments, are refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

from chmpc import GameSpec, LevelKModels, TabularGame, decide
from chmpc.core.errors import ConfigError
from chmpc.engine import lattice_kernels as lk
from chmpc.engine.reward_codes import RewardCodes
from chmpc.engine import levelk_kernels
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.lattice import LatticeTables, build_lattice, player_lattice
from chmpc.engine.lattice_load import lattice_models
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario

needs_numba = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")
TOL = 1e-12
SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}
BACKENDS = ["numpy"] + (["numba"] if AVAILABLE else [])


def starts_of(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    sc = SCENARIOS[name]
    return np.array([sc.definition.starts.sample(rng, sc) for _ in range(n)])


# -- per-player lattices ----------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_player_lattice_is_the_breadth_first_closure(name):
    sc = SCENARIOS[name]
    starts = starts_of(name, np.random.default_rng(4), 3)
    depth = 3
    for player in (1, 2):
        lat = player_lattice(sc.game, player, starts, depth)
        cols = list(sc.game.player_columns(player))
        a = sc.game.n_actions[player - 1]

        def step(block: np.ndarray, u: int) -> bytes:
            return (sc.game.player_step(player, block[None, :], np.array([u]))[0] + 0.0).tobytes()

        level = {(s + 0.0).tobytes(): 0 for s in starts[:, cols]}
        frontier = list(level)
        for d in range(1, depth + 1):
            frontier = [b for key in frontier for u in range(a)
                        if (b := step(np.frombuffer(key), u)) not in level]
            for b in frontier:
                level.setdefault(b, d)
            frontier = list(dict.fromkeys(frontier))
        keys = [s.tobytes() for s in lat.states]
        assert len(set(keys)) == len(keys) == len(level)
        for d in range(depth + 1):
            assert set(keys[:lat.size(d)]) == {b for b, v in level.items() if v <= d}
        index = {b: i for i, b in enumerate(keys)}
        for i, s in enumerate(lat.states):
            for u in range(a):
                assert lat.next[i, u] == index.get(step(s, u), -1)


# -- the kernels --------------------------------------------------------------------------
def kernel_inputs(seed: int, player: int, a1: int, a2: int, width: int):
    """Random policy (zeros in it, some rows invalid), rewards, transitions (some -1) and a
    W_{m-1} table (some rows invalid) on small rectangles."""
    rng = np.random.default_rng(seed)
    a_own, a_oth = (a1, a2) if player == 1 else (a2, a1)
    ne, nh = int(rng.integers(1, 7)), int(rng.integers(1, 7))
    n_e, n_h = ne + int(rng.integers(0, 4)), nh + int(rng.integers(0, 4))
    pi = rng.random((n_e, n_h, a_oth)) * (rng.random((n_e, n_h, a_oth)) < 0.6)
    pi_ok = rng.random((n_e, n_h)) < 0.9
    rew = rng.normal(size=(n_e, n_h, a1, a2)) * 50
    t1 = rng.integers(-1, n_e, (n_e, a1))
    t2 = rng.integers(-1, n_h, (n_h, a2))
    pe, ph = int(rng.integers(1, n_e + 1)), int(rng.integers(1, n_h + 1))
    prev = rng.normal(size=(pe, ph, width)) * 50
    prev_ok = rng.random((pe, ph)) < 0.9
    return (ne, nh, a_own), pi, pi_ok, rew, t1, t2, prev, prev_ok, float(rng.uniform(0.1, 1.0))


def memo_step(player, pi, pi_ok, rew, t1, t2, prev, prev_ok, lam, ne, nh, a_own, step):  # noqa: ANN001
    """The memo's own step (``step``: levelk_kernels' compiled or numpy one) on the gathered
    block, with validity found by plain loops."""
    e, h = np.divmod(np.arange(ne * nh), nh)
    p = pi[e, h]
    r = rew[e, h] if player == 1 else rew[e, h].transpose(0, 2, 1)
    nxt = np.zeros((ne * nh, a_own, p.shape[1]), dtype=np.int64)
    good = pi_ok[e, h].copy()
    for i in range(ne * nh):
        for a in range(a_own):
            for o in range(p.shape[1]):
                e2, h2 = (t1[e[i], a], t2[h[i], o]) if player == 1 else (t1[e[i], o], t2[h[i], a])
                inside = 0 <= e2 < prev.shape[0] and 0 <= h2 < prev.shape[1]
                if p[i, o] > 0.0 and not (inside and prev_ok[e2, h2]):
                    good[i] = False
                nxt[i, a, o] = e2 * prev.shape[1] + h2 if inside else 0
    rows = step(p, r, nxt, prev.reshape(-1, prev.shape[2]), lam)
    return rows.reshape(ne, nh, -1), good.reshape(ne, nh)


@fast(60)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2]), st.integers(1, 4), st.integers(1, 4), st.integers(1, 6))
def test_lattice_steps_are_the_memos_steps(seed, player, a1, a2, width):
    (ne, nh, a_own), pi, pi_ok, rew, t1, t2, prev, prev_ok, lam = kernel_inputs(seed, player, a1, a2, width)
    coded = RewardCodes(rew.shape)
    coded.put(np.arange(rew.size), rew)
    # what the builder passes: codes into the distinct values (uint16; uint32 past 65 535 values)
    rew_at = (coded.values, coded.codes if seed % 2 else coded.codes.astype(np.uint32))
    steps = [("numpy", levelk_kernels.step_numpy, levelk_kernels.last_step_numpy)]
    if AVAILABLE:
        steps.append(("compiled", levelk_kernels.step_compiled, levelk_kernels.last_step_compiled))
    results = {}
    for kind, step, last in steps:
        expect, good = memo_step(player, pi, pi_ok, rew, t1, t2, prev, prev_ok, lam, ne, nh, a_own, step)
        out, ok = np.empty((ne, nh, a_own * width)), np.empty((ne, nh), dtype=bool)
        getattr(lk, f"step_table_{kind}")(player, pi, pi_ok, *rew_at, t1, t2, prev, prev_ok, lam, out, ok)
        np.testing.assert_array_equal(ok, good)
        np.testing.assert_array_equal(out[ok], expect[good])  # bit for bit with the memo's step
        assert np.isnan(out[~ok]).all()
        q, q_ok = np.empty((ne, nh, a_own)), np.empty((ne, nh), dtype=bool)
        getattr(lk, f"step_q_table_{kind}")(player, pi, pi_ok, *rew_at, t1, t2, prev, prev_ok, lam, q, q_ok)
        np.testing.assert_array_equal(q_ok, good)
        np.testing.assert_array_equal(q[good], expect[good].reshape(-1, a_own, width).max(axis=2))
        e, h = np.divmod(np.arange(ne * nh), nh)
        last_expect = last(pi[e, h], rew[e, h] if player == 1 else rew[e, h].transpose(0, 2, 1)).reshape(ne, nh, -1)
        w1, w1_ok = np.empty((ne, nh, a_own)), np.empty((ne, nh), dtype=bool)
        getattr(lk, f"last_table_{kind}")(player, pi, pi_ok, *rew_at, w1, w1_ok)
        np.testing.assert_array_equal(w1_ok, pi_ok[:ne, :nh])
        np.testing.assert_array_equal(w1[w1_ok], last_expect[w1_ok])
        results[kind] = (out, ok, q, w1)
        # W_N without a stored W_{N-1}: the numbers of a stored one (from W_{N-2} = prev, or for
        # N = 2 from the rewards), on a W_{N-1} rectangle holding the state rectangle
        mid_ne, mid_nh = min(ne + 1, pi.shape[0]), min(nh + 1, pi.shape[1])
        for mid_last in (False, True):
            mid_w = a_own if mid_last else a_own * width
            mid, mid_ok = np.empty((mid_ne, mid_nh, mid_w)), np.empty((mid_ne, mid_nh), dtype=bool)
            if mid_last:
                getattr(lk, f"last_table_{kind}")(player, pi, pi_ok, *rew_at, mid, mid_ok)
            else:
                getattr(lk, f"step_table_{kind}")(player, pi, pi_ok, *rew_at, t1, t2, prev, prev_ok, lam, mid, mid_ok)
            q_mid, q_mid_ok = np.empty((ne, nh, a_own)), np.empty((ne, nh), dtype=bool)
            getattr(lk, f"step_q_table_{kind}")(player, pi, pi_ok, *rew_at, t1, t2, mid, mid_ok, lam, q_mid, q_mid_ok)
            fq, fq_ok = np.empty((ne, nh, a_own)), np.empty((ne, nh), dtype=bool)
            getattr(lk, f"fused_q_table_{kind}")(player, pi, pi_ok, *rew_at, t1, t2, prev, prev_ok, mid_ne, mid_nh,
                                                 mid_w, mid_last, lam, fq, fq_ok)
            np.testing.assert_array_equal(fq_ok, q_mid_ok)
            np.testing.assert_array_equal(fq[fq_ok], q_mid[q_mid_ok])
    if "compiled" in results:  # across backends: the memo's own steps differ by rounding only
        for got, expect in zip(results["compiled"], results["numpy"]):
            np.testing.assert_allclose(got, expect, rtol=TOL, atol=TOL)


# -- the tables against the memo ----------------------------------------------------------
def sample_valid(table, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    e, h = np.nonzero(table.ok)
    pick = rng.choice(len(e), min(n, len(e)), replace=False)
    return e[pick], h[pick]


def compare(tab: LatticeTables, ref: LevelKModels, rng: np.random.Generator, n: int, exact: bool) -> None:
    for (player, k), table in tab.policy.items():
        e, h = sample_valid(table, rng, n)
        rows = tab.rows(e, h)
        for got, expect in ((table.values[e, h], ref.policy(player, k, rows)),
                            (tab.q[(player, k)].values[e, h], ref.q_values(player, k, rows))):
            if exact:
                np.testing.assert_array_equal(got, expect, err_msg=f"({player}, {k})")
            else:
                np.testing.assert_allclose(got, expect, rtol=TOL, atol=TOL, err_msg=f"({player}, {k})")
    for player, table in tab.level0.items():
        e, h = sample_valid(table, rng, n)
        np.testing.assert_array_equal(table.values[e, h], tab.game.level0_policy(player, tab.rows(e, h)))


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("backend", BACKENDS)
@fast(3)
@given(seed=st.integers(0, 2**32 - 1), depth=st.integers(0, 1), n_starts=st.integers(1, 3), keep_w=st.booleans())
def test_tables_are_the_memos_numbers(name, backend, seed, depth, n_starts, keep_w):
    """(With ``keep_w`` every W_m stored; without, W_{N-1} computed where read.)"""
    sc = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    tab = build_lattice(sc.game, sc.spec, starts_of(name, rng, n_starts), depth, backend=backend, keep_w=keep_w)
    assert set(tab.w) == ({(i, k, m) for i, k in tab.policy for m in (1, 2)} if keep_w else set())
    assert set(tab.policy) == {(2, 1), (2, 2), (1, 1)} and set(tab.level0) == {1, 2}
    assert all(t.n_valid == t.ok.size for t in tab.policy.values())  # the default depth holds all
    compare(tab, LevelKModels(sc.game, sc.spec, backend=backend), rng, 8, exact=True)
    if backend == "numba":
        compare(tab, LevelKModels(sc.game, sc.spec, backend="numpy"), rng, 8, exact=False)


@pytest.mark.parametrize("overrides", [{"solver": {"horizon": 2, "levels": [0, 1, 3], "prior": [0.25, 0.25, 0.5]}},
                                       {"solver": {"horizon": 4, "discount": 0.9, "temperature": 2.0}},
                                       {"reward": {"human_comfort_weight": 0.5}}])
def test_other_settings_are_the_memos_numbers(overrides):
    """N = 2 (W_{N-1} computed from the rewards), levels 0 and 3 in K, N = 4 discounted, a
    human whose reward and level 0 weigh its own acceleration."""
    sc = load_scenario("intersection", overrides)
    rng = np.random.default_rng(9)
    starts = np.array([sc.definition.starts.sample(rng, sc)])
    backend = BACKENDS[-1]
    tab = build_lattice(sc.game, sc.spec, starts, 0, backend=backend)
    expect = {(2, k) for k in sc.spec.levels if k > 0} | {(1, k - 1) for k in sc.spec.levels if k > 1} | {(2, 1)}
    assert expect <= set(tab.policy)
    compare(tab, LevelKModels(sc.game, sc.spec, backend=backend), rng, 6, exact=True)
    models = lattice_models(tab, backend=backend)  # pi^{2,k} for every k in K, level 0 included
    e, h = sample_valid(tab.table(2, sc.spec.levels[-1]), rng, 6)
    for k in sc.spec.levels:
        np.testing.assert_array_equal(models.policy(2, k, tab.rows(e, h)), tab.table(2, k).values[e, h])


def closure_valid(tab: LatticeTables, ref: LevelKModels) -> dict[tuple[int, int], np.ndarray]:
    """Per model, whether each state of the (whole) lattice has its closure inside it: the
    recursion written out over state rows (successors by ``game.step``, looked up by their
    bytes), with the memo's probabilities deciding which branches are taken."""
    game, n = tab.game, tab.spec.horizon
    ne, nh = tab.rect(tab.lattice_depth)
    e, h = np.divmod(np.arange(ne * nh), nh)
    rows = tab.rows(e, h)
    index = {(r + 0.0).tobytes(): i for i, r in enumerate(rows)}
    a1, a2 = game.n_actions
    u1, u2 = np.repeat(np.arange(a1), a2), np.tile(np.arange(a2), a1)
    succ = game.step(np.repeat(rows, a1 * a2, axis=0), np.tile(u1, len(rows)), np.tile(u2, len(rows))) + 0.0
    succ_id = np.array([index.get(s.tobytes(), -1) for s in succ]).reshape(len(rows), a1, a2)
    valid: dict[tuple[int, int], np.ndarray] = {(p, 0): np.ones(len(rows), dtype=bool) for p in (1, 2)}
    for player, k in sorted(tab.policy, key=lambda key: key[1]):
        other = valid[(3 - player, k - 1)]
        taken = ref.policy(3 - player, k - 1, rows) > 0.0  # (M, |U^-i|)
        taken = taken[:, None, :] if player == 1 else taken[:, :, None]  # over (u1, u2)
        w = other.copy()  # W_1 needs the other's policy only
        for _ in range(n - 1):  # W_m needs W_{m-1} at every successor of a taken pair
            reads_ok = (succ_id >= 0) & w[np.maximum(succ_id, 0)]
            w = other & (reads_ok | ~taken).all(axis=(1, 2))
        valid[(player, k)] = w
    return valid


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_invalid_states_are_those_whose_closure_leaves_the_lattice(name):
    """Every model on the whole of a short lattice (depth = lattice depth = 4, where pi^{2,2}
    needs 4 steps beyond its state): valid exactly where the recursion written out finds the
    closure inside, and there the memo's numbers."""
    sc = SCENARIOS[name]
    rng = np.random.default_rng(11)
    tab = build_lattice(sc.game, sc.spec, starts_of(name, rng, 1), depth=4, lattice_depth=4, backend=BACKENDS[-1])
    ref = LevelKModels(sc.game, sc.spec, backend=BACKENDS[-1])
    expect = closure_valid(tab, ref)
    for key, table in tab.policy.items():
        assert table.shape == tab.rect(4)
        np.testing.assert_array_equal(table.ok.ravel(), expect[key], err_msg=str(key))
        assert np.isnan(table.values[~table.ok]).all() and not np.isnan(table.values[table.ok]).any()
        assert 0 < table.n_valid < table.ok.size  # both kinds occur
    compare(tab, ref, rng, 30, exact=True)


# -- loaded into the memo -----------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_loaded_tables_are_hit_and_decide_as_fresh_models(name):
    """Built with the ego's step data to depth N - 1 = 2: a decision at a start reads only
    what was loaded (the graph computes nothing), and decides as fresh models do; a state
    beyond the tables is computed on the spot, exactly."""
    sc = SCENARIOS[name]
    rng = np.random.default_rng(5)
    starts = starts_of(name, rng, 1)
    backend = BACKENDS[-1]
    tab = build_lattice(sc.game, sc.spec, starts, depth=2, backend=backend, ego_steps=True)
    models = lattice_models(tab, backend=backend)
    assert models.graph.n_states == tab.policy[(2, 1)].ok.size  # P_2, all of it valid
    e, h = sample_valid(tab.policy[(2, 1)], rng, 40)
    rows = tab.rows(e, h)
    a1, a2 = sc.game.n_actions
    u1, u2 = np.repeat(np.arange(a1), a2), np.tile(np.arange(a2), a1)
    flat = np.repeat(rows, a1 * a2, axis=0), np.tile(u1, len(rows)), np.tile(u2, len(rows))
    ids = models.graph.intern(rows)
    np.testing.assert_array_equal(models.graph.rewards(1, ids).ravel(), sc.game.reward(1, *flat))
    np.testing.assert_array_equal(models.graph.step_safe(ids, 0).ravel(), sc.game.step_is_safe(*flat, 0))
    for k in sc.spec.levels:
        np.testing.assert_array_equal(models.policy(2, k, rows), tab.policy[(2, k)].values[e, h])
    fresh = LevelKModels(sc.game, sc.spec, backend=backend)
    b = np.asarray(sc.spec.prior)
    before = models.graph.state_arrays()
    for x in starts:
        d1, d2 = decide(models, x, b), decide(fresh, x, b)
        assert d1.action == d2.action and d1.value == d2.value and np.array_equal(d1.gamma, d2.gamma)
    after = models.graph.state_arrays()
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)
    far = tab.rows(np.array([len(tab.lattices[0].states) - 1]), np.array([len(tab.lattices[1].states) - 1]))
    for k in sc.spec.levels:
        np.testing.assert_array_equal(models.policy(2, k, far), fresh.policy(2, k, far))


# -- refusals -----------------------------------------------------------------------------
def test_a_game_that_is_not_factored_is_refused():
    game = TabularGame(np.zeros((2, 1, 1), dtype=int), np.zeros((2, 1, 1)), np.zeros((2, 1, 1)),
                       np.ones(2, dtype=bool), np.ones((2, 1)), np.ones((2, 1)))
    spec = GameSpec(2, 1.0, 0.1, (1,), (1.0,))
    with pytest.raises(ConfigError, match="TabularGame is not a factored game"):
        build_lattice(game, spec, game.row(0), 1)


def test_bad_arguments_are_named():
    sc = SCENARIOS["intersection"]
    with pytest.raises(ConfigError, match="^depth"):
        build_lattice(sc.game, sc.spec, sc.x0, -1)
    with pytest.raises(ConfigError, match="^lattice_depth"):
        build_lattice(sc.game, sc.spec, sc.x0, 1, lattice_depth=1.5)
    with pytest.raises(ConfigError, match="^starts"):
        build_lattice(sc.game, sc.spec, np.zeros((2, 5)), 1)
    with pytest.raises(ConfigError, match="^spec"):
        build_lattice(sc.game, "spec", sc.x0, 1)

    class TimeVarying(type(sc.game)):
        time_invariant_safety = False

    with pytest.raises(ConfigError, match="^ego_steps"):
        build_lattice(TimeVarying(sc.config), sc.spec, sc.x0, 1, ego_steps=True)
