"""Prediction over the augmented state (Props. 1 and 2, Eq. state_prediction).

Three oracles: the paper's literal dense Kronecker formulas (:mod:`chmpc.engine.prediction.dense`, to 1e-10), plain
enumeration of every trajectory (:func:`oracles.enumerate_prediction`, with the oracle's own
level-k policies), and Monte Carlo sampling of trajectories with a seeded Generator.
"""

from __future__ import annotations

import inspect
import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from oracles import (
    LevelKOracle,
    enumerate_prediction,
    hoeffding_halfwidth,
    monte_carlo_prediction,
    safe_set_step,
)
from strategies import (
    TimeVaryingTable,
    beliefs,
    cases,
    dense_of,
    fast,
    gammas,
    library_pi2,
    make_tables,
    models_of,
    scenarios,
)

from chmpc.engine.backend import AVAILABLE as COMPILED
from chmpc.engine.decision import multilinear, pure_gamma
from chmpc.engine.prediction import entries, numba_walk, numpy_walk
from chmpc.engine.prediction.backend import walk_backend
from chmpc.engine.prediction.dense import dense_safety, dense_value, dense_value_next_state
from chmpc.core.game import GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import predict, sequence_tables
from chmpc.core.tabular import TabularGame


@fast(200)
@given(scenarios(), st.integers(0, 5))
def test_fast_equals_dense(sc, t):
    """predict == the literal Prop. 1 / Prop. 2 / Eq. state_prediction matrices, to 1e-10."""
    case, x, b, g = sc
    models = models_of(case)
    model = dense_of(case, library_pi2(models, case))
    out = predict(models, case.game.row(x), b, g, t)
    assert out.value == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
    assert out.safety == pytest.approx(dense_safety(model, x, b, g, t), abs=1e-10)
    assert -1e-12 <= out.safety <= 1.0 + 1e-12


@fast(120)
@given(scenarios())
def test_fast_equals_trajectory_enumeration(sc):
    """predict == enumeration of all trajectories, with the oracle's own level-k policies."""
    case, x, b, g = sc
    oracle = LevelKOracle.from_game(case.game, case.spec)
    pi2 = {k: oracle.policy_table(2, k) for k in case.spec.levels}
    value, safety = enumerate_prediction(case.game.next_state, case.game.reward1,
                                         safe_set_step(case.game.safe), pi2, case.spec.levels, b, g,
                                         case.spec.discount, x)
    out = predict(models_of(case), case.game.row(x), b, g)
    assert out.value == pytest.approx(value, abs=1e-9, rel=1e-9)
    assert out.safety == pytest.approx(safety, abs=1e-9)


# Monte Carlo: n iid trajectories; the discounted return lies in an interval of width
# W = sum_tau lambda^tau (max R^1 - min R^1) and the safety indicator in [0, 1], so by Hoeffding
# P(|sample mean - true mean| >= W sqrt(ln(2/delta) / (2n))) <= delta. With delta = 1e-9 per
# check, the chance that any check of the run fails by bad luck is < 1e-6 (and the seed is fixed
# per example, so a run is reproducible).
MC_SAMPLES = 20_000
MC_DELTA = 1e-9


@fast(60)
@given(scenarios(), st.integers(0, 2**32 - 1))
def test_fast_and_dense_agree_with_monte_carlo(sc, seed):
    case, x, b, g = sc
    models = models_of(case)
    pi2 = library_pi2(models, case)
    model = dense_of(case, pi2)
    lam, n_h = case.spec.discount, case.spec.horizon
    safe_next = np.asarray(case.game.safe)[np.asarray(case.game.next_state)]   # (S, A1, A2)
    ret, ok = monte_carlo_prediction(case.game.next_state, case.game.reward1, lambda tau: safe_next,
                                     pi2, case.spec.levels, b, g, lam, x, MC_SAMPLES,
                                     np.random.default_rng(seed))
    r1 = np.asarray(case.game.reward1)
    width = sum(lam**tau for tau in range(n_h)) * float(r1.max() - r1.min())
    tv = hoeffding_halfwidth(width, MC_SAMPLES, MC_DELTA) + 1e-12
    ts = hoeffding_halfwidth(1.0, MC_SAMPLES, MC_DELTA)
    out = predict(models, case.game.row(x), b, g)
    assert abs(out.value - ret.mean()) <= tv
    assert abs(dense_value(model, x, b, g) - ret.mean()) <= tv
    assert abs(out.safety - ok.mean()) <= ts
    assert abs(dense_safety(model, x, b, g) - ok.mean()) <= ts


def test_monte_carlo_tight_on_a_fixed_game():
    """A fixed mid-size case with many samples and a CLT bound of 5 standard errors (the seed is
    fixed, so the check is deterministic; a 5-sigma miss has probability ~6e-7 a priori)."""
    rng = np.random.default_rng(7)
    tables = make_tables(rng, 6, 3, 3, integer_rewards=False, sparse=False, safe_kind="random")
    tables["safe"] = np.array([True, True, False, True, True, True])
    game = TabularGame(**tables)
    spec = GameSpec(horizon=3, discount=0.9, epsilon=0.1, levels=(1, 2), prior=(0.3, 0.7), temperature=0.7)
    models = LevelKModels(game, spec)
    pi2 = {k: models.policy(2, k, game.all_states()) for k in spec.levels}
    g = np.array([[0.2, 0.5, 0.3], [0.6, 0.1, 0.3], [1 / 3, 1 / 3, 1 / 3]])
    b = np.array([0.4, 0.6])
    n = 400_000
    safe_next = tables["safe"][tables["next_state"]]
    ret, ok = monte_carlo_prediction(tables["next_state"], tables["reward1"], lambda tau: safe_next, pi2,
                                     spec.levels, b, g, spec.discount, 2, n, np.random.default_rng(11))
    out = predict(models, game.row(2), b, g)
    assert 0.05 < out.safety < 0.95  # the check is not vacuous
    assert abs(out.value - ret.mean()) <= 5 * ret.std(ddof=1) / np.sqrt(n)
    assert abs(out.safety - ok.mean()) <= 5 * ok.std(ddof=1) / np.sqrt(n)
    # the bound has power: a model without the discount, and a wrong belief, are both rejected
    undiscounted = LevelKModels(game, GameSpec(3, 1.0, 0.1, (1, 2), (0.3, 0.7), temperature=0.7))
    wrong = predict(undiscounted, game.row(2), b, g)
    assert abs(wrong.value - ret.mean()) > 5 * ret.std(ddof=1) / np.sqrt(n)
    wrong = predict(models, game.row(2), np.array([0.0, 1.0]), g)
    assert abs(wrong.safety - ok.mean()) > 5 * ok.std(ddof=1) / np.sqrt(n)


@fast(100)
@given(scenarios(), st.integers(0, 3))
def test_sequence_tables_contract_to_predict(sc, t):
    """The multilinear form of the pure-sequence tables equals predict(Gamma) for any Gamma, and
    each entry is the prediction of that pure sequence."""
    case, x, b, g = sc
    models = models_of(case)
    tables = sequence_tables(models, case.game.row(x), b, t)
    shape = (case.A1,) * case.spec.horizon
    assert tables.value.shape == shape and tables.safety.shape == shape
    out = predict(models, case.game.row(x), b, g, t)
    assert multilinear(tables.value, g) == pytest.approx(out.value, abs=1e-10, rel=1e-10)
    assert multilinear(tables.safety, g) == pytest.approx(out.safety, abs=1e-10)
    for s in itertools.product(range(case.A1), repeat=case.spec.horizon):
        pure = predict(models, case.game.row(x), b, pure_gamma(s, case.A1), t)
        assert tables.value[s] == pytest.approx(pure.value, abs=1e-10, rel=1e-10)
        assert tables.safety[s] == pytest.approx(pure.safety, abs=1e-10)


@fast(40)
@given(cases(), st.data())
def test_prop1_next_state_form(case, data):
    """A reward of the next state only, R^1(x, u1, u2) = r(T(x, u1, u2)): Prop. 1 as stated,
    (R^1)^T sum_tau lambda^tau pi_{tau+1}, equals the general form and the fast engine."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    r = rng.uniform(-2, 2, case.S)
    g0 = case.game
    game = TabularGame(next_state=g0.next_state, reward1=r[g0.next_state], reward2=g0.reward2,
                       safe=g0.safe, pi1_level0=g0.pi1_level0, pi2_level0=g0.pi2_level0)
    case2 = type(case)(game=game, spec=case.spec)
    models = models_of(case2)
    model = dense_of(case2, library_pi2(models, case2))
    x = data.draw(st.integers(0, case.S - 1))
    b = data.draw(beliefs(len(case.spec.levels)))
    g = data.draw(gammas(case.spec.horizon, case.A1))
    v_next = dense_value_next_state(model, r, x, b, g)
    assert v_next == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
    assert v_next == pytest.approx(predict(models, game.row(x), b, g).value, abs=1e-10, rel=1e-10)


@fast(40)
@given(scenarios(), st.data())
def test_time_varying_safe_sets(sc, data):
    """X_t changing with t: the fast engine (cached per t) equals Prop. 2 with X_{t+tau+1},
    at several start times t asked in a random order on the same models."""
    case, x, b, g = sc
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    safe_by_t = rng.random((10, case.S)) < 0.7
    game = TimeVaryingTable(case.game, safe_by_t)
    models = LevelKModels(game, case.spec)
    pi2 = {k: models.policy(2, k, case.game.all_states()) for k in case.spec.levels}
    model = dense_of(case, pi2, safe=lambda t: safe_by_t[t])
    for t in data.draw(st.permutations([0, 1, 2, 3])):
        out = predict(models, case.game.row(x), b, g, t)
        assert out.safety == pytest.approx(dense_safety(model, x, b, g, t), abs=1e-10)
        _, safety = enumerate_prediction(case.game.next_state, case.game.reward1,
                                         safe_set_step(lambda tt: safe_by_t[tt]), pi2, case.spec.levels,
                                         b, g, case.spec.discount, x, t)
        assert out.safety == pytest.approx(safety, abs=1e-10)
        assert out.value == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
        tables = sequence_tables(models, case.game.row(x), b, t)
        assert multilinear(tables.safety, g) == pytest.approx(out.safety, abs=1e-10)


class PathSafeTable(TimeVaryingTable):
    """Safety of a step depends on the step itself (step_is_safe overridden), not only x_{t+1}."""

    def __init__(self, base: TabularGame, step_ok: np.ndarray) -> None:
        super().__init__(base, np.ones((1, base.n_states), bool))
        self.step_ok = step_ok          # (T_max, S, A1, A2)

    def step_is_safe(self, states, u1, u2, t):
        return self.step_ok[t][self.base.index(states), u1, u2]


@fast(30)
@given(scenarios(), st.integers(0, 2**32 - 1), st.integers(0, 2))
def test_step_safety_override(sc, seed, t):
    case, x, b, g = sc
    step_ok = np.random.default_rng(seed).random((6, case.S, case.A1, case.A2)) < 0.8
    game = PathSafeTable(case.game, step_ok)
    models = LevelKModels(game, case.spec)
    oracle = LevelKOracle.from_game(case.game, case.spec)
    pi2 = {k: oracle.policy_table(2, k) for k in case.spec.levels}
    value, safety = enumerate_prediction(case.game.next_state, case.game.reward1,
                                         lambda tt, xx, u1, u2, y: bool(step_ok[tt][xx, u1, u2]), pi2,
                                         case.spec.levels, b, g, case.spec.discount, x, t)
    out = predict(models, case.game.row(x), b, g, t)
    assert out.safety == pytest.approx(safety, abs=1e-9)
    assert out.value == pytest.approx(value, abs=1e-9, rel=1e-9)


def test_all_safe_and_nothing_safe():
    rng = np.random.default_rng(3)
    for kind, expected in (("all", 1.0), ("none", 0.0)):
        tables = make_tables(rng, 4, 2, 2, integer_rewards=False, sparse=True, safe_kind=kind)
        game = TabularGame(**tables)
        spec = GameSpec(horizon=2, discount=1.0, epsilon=0.0, levels=(0, 1), prior=(0.5, 0.5))
        models = LevelKModels(game, spec)
        out = predict(models, game.row(0), np.array([0.5, 0.5]), np.full((2, 2), 0.5))
        assert out.safety == pytest.approx(expected, abs=1e-14)


def test_bad_gamma_or_belief_shape_raise():
    rng = np.random.default_rng(0)
    game = TabularGame(**make_tables(rng, 3, 2, 2, integer_rewards=True, sparse=False, safe_kind="random"))
    spec = GameSpec(horizon=2, discount=1.0, epsilon=0.0, levels=(1, 2), prior=(0.5, 0.5))
    models = LevelKModels(game, spec)
    with pytest.raises(ValueError):
        predict(models, game.row(0), np.array([0.5, 0.5]), np.full((3, 2), 0.5))
    with pytest.raises(ValueError):
        predict(models, game.row(0), np.array([1.0]), np.full((2, 2), 0.5))
    with pytest.raises(ValueError):
        sequence_tables(models, game.row(0), np.array([0.2, 0.3, 0.5]))


@fast(40)
@given(scenarios(), st.lists(st.sampled_from([0, 1, 2, 3]), min_size=1, max_size=4, unique=True),
       st.data())
def test_levels_override(sc, levels, data):
    """predict/sequence_tables over another set of levels than the spec's K (belief over those)."""
    case, x, _, g = sc
    b = data.draw(beliefs(len(levels)))
    models = models_of(case)
    pi2 = {k: models.policy(2, k, case.game.all_states()) for k in levels}
    model = dense_of(case, pi2)
    model = type(model)(**{**model.__dict__, "levels": tuple(levels)})
    out = predict(models, case.game.row(x), b, g, 0, tuple(levels))
    assert out.value == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
    assert out.safety == pytest.approx(dense_safety(model, x, b, g), abs=1e-10)
    tables = sequence_tables(models, case.game.row(x), b, 0, tuple(levels))
    assert multilinear(tables.value, g) == pytest.approx(out.value, abs=1e-10, rel=1e-10)


@pytest.mark.parametrize("backend", ["numpy", "auto"])
@fast(60)
@given(scenarios(max_horizon=4), st.integers(0, 3))
def test_merging_duplicates_changes_nothing(backend, sc, t):
    """The merge of duplicate entries (used only on large trees) against no merge at all and
    against the dense formulas: the same value, safety and tables, whichever layers merge."""
    case, x, b, g = sc
    models = models_of(case)
    row = case.game.row(x)
    model = dense_of(case, library_pi2(models, case))
    saved = entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE
    results = []
    try:
        for above in ((10**9, 10**9), (0, 10**9), (0, 0)):  # never / before the last step / always
            entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE = above
            results.append((predict(models, row, b, g, t, backend=backend),
                            sequence_tables(models, row, b, t, backend=backend)))
    finally:
        entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE = saved
    for out, tables in results:
        assert out.value == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
        assert out.safety == pytest.approx(dense_safety(model, x, b, g, t), abs=1e-10)
        np.testing.assert_allclose(tables.value, results[0][1].value, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tables.safety, results[0][1].safety, rtol=1e-12, atol=1e-12)


BACKENDS = ("numpy", "numba") if COMPILED else ("numpy",)


@fast(100)
@given(scenarios(max_horizon=4), st.integers(0, 3), st.booleans())
def test_compiled_walk_equals_numpy_walk(sc, t, merge):
    """The compiled walk (numba_walk) against the numpy walk, on cold models (the walk
    reports the missing one-step data and is run again) and warm ones, with and without merges:
    the same value, safety and tables, and a warm walk repeats a cold one bit for bit."""
    if not COMPILED:
        pytest.skip("numba is not installed")
    case, x, b, g = sc
    row = case.game.row(x)
    assert walk_backend(models_of(case), "numba") is numba_walk  # the two walks are compared
    saved = entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE
    try:
        if merge:
            entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE = 0, 0
        by_numpy = models_of(case)
        expected = predict(by_numpy, row, b, g, t, backend="numpy")
        expected_tables = sequence_tables(by_numpy, row, b, t, backend="numpy")
        cold, cold_tables = models_of(case), models_of(case)
        got = predict(cold, row, b, g, t, backend="numba")
        got_tables = sequence_tables(cold_tables, row, b, t, backend="numba")
        warm = predict(cold, row, b, g, t, backend="numba")
        warm_tables = sequence_tables(cold_tables, row, b, t, backend="numba")
    finally:
        entries.MERGE_ABOVE, entries.MERGE_BEFORE_LAST_ABOVE = saved
    assert got.value == pytest.approx(expected.value, abs=1e-12, rel=1e-12)
    assert got.safety == pytest.approx(expected.safety, abs=1e-12)
    np.testing.assert_allclose(got_tables.value, expected_tables.value, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_tables.safety, expected_tables.safety, rtol=1e-12, atol=1e-12)
    assert (warm.value, warm.safety) == (got.value, got.safety)
    assert np.array_equal(warm_tables.value, got_tables.value)
    assert np.array_equal(warm_tables.safety, got_tables.safety)


@pytest.mark.parametrize("backend", BACKENDS)
@fast(60)
@given(scenarios(), st.integers(0, 3))
def test_each_backend_equals_dense(backend, sc, t):
    """Either walk, chosen explicitly, against the literal Prop. 1 / Prop. 2 matrices."""
    case, x, b, g = sc
    models = models_of(case)
    model = dense_of(case, library_pi2(models, case))
    out = predict(models, case.game.row(x), b, g, t, backend=backend)
    assert out.value == pytest.approx(dense_value(model, x, b, g), abs=1e-10, rel=1e-10)
    assert out.safety == pytest.approx(dense_safety(model, x, b, g, t), abs=1e-10)
    tables = sequence_tables(models, case.game.row(x), b, t, backend=backend)
    assert multilinear(tables.value, g) == pytest.approx(out.value, abs=1e-10, rel=1e-10)
    assert multilinear(tables.safety, g) == pytest.approx(out.safety, abs=1e-10)


def test_backend_is_validated():
    rng = np.random.default_rng(0)
    game = TabularGame(**make_tables(rng, 3, 2, 2, integer_rewards=True, sparse=False, safe_kind="random"))
    spec = GameSpec(horizon=2, discount=1.0, epsilon=0.0, levels=(1, 2), prior=(0.5, 0.5))
    models = LevelKModels(game, spec)
    with pytest.raises(ValueError, match="backend"):
        predict(models, game.row(0), np.array([0.5, 0.5]), np.full((2, 2), 0.5), backend="gpu")
    with pytest.raises(ValueError, match="backend"):
        sequence_tables(models, game.row(0), np.array([0.5, 0.5]), backend="gpu")


def test_the_walks_are_twins():
    """Both walks have the one entry ``walk`` with the same signature; the choice takes the
    compiled one only where numba is chosen and the safe sets do not change with t."""
    assert inspect.signature(numpy_walk.walk) == inspect.signature(numba_walk.walk)
    tables = make_tables(np.random.default_rng(3), 4, 2, 2, integer_rewards=False, sparse=False, safe_kind="random")
    game = TabularGame(**tables)
    spec = GameSpec(horizon=2, discount=0.9, epsilon=0.1, levels=(0, 1), prior=(0.5, 0.5), temperature=1.0)
    tabular = LevelKModels(game, spec)
    assert walk_backend(tabular, "numpy") is numpy_walk
    assert walk_backend(tabular, "auto") is (numba_walk if COMPILED else numpy_walk)
    varying = LevelKModels(TimeVaryingTable(game, np.ones((4, 4), dtype=bool)), spec)
    assert walk_backend(varying, "auto") is numpy_walk
    with pytest.raises(ValueError, match="backend"):
        walk_backend(tabular, "fortran")
