"""Level-k models (Section IV-A, Eq. levelk_policy) against the plain-enumeration oracle."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from oracles import LevelKOracle
from strategies import cases, fast, models_of

from chmpc.core.game import GameSpec
from chmpc.engine.levelk import LevelKModels, softmax
from chmpc.core.tabular import TabularGame


@fast(120)
@given(cases(levels=[0, 1, 2, 3]))
def test_q_and_policy_match_the_enumeration_oracle(case):
    """Q^{i,k} and pi^{i,k}, k = 1..3, both players, equal the recursive plain enumeration."""
    models = models_of(case)
    oracle = LevelKOracle.from_game(case.game, case.spec)
    states = case.game.all_states()
    for player, k in itertools.product((1, 2), (1, 2, 3)):
        q = models.q_values(player, k, states)
        pi = models.policy(player, k, states)
        np.testing.assert_allclose(q, oracle.q_table(player, k), rtol=1e-10, atol=1e-10,
                                   err_msg=f"Q^{{{player},{k}}}")
        np.testing.assert_allclose(pi, oracle.policy_table(player, k), rtol=1e-10, atol=1e-12,
                                   err_msg=f"pi^{{{player},{k}}}")


@fast(40)
@given(cases())
def test_policy_rows_are_distributions_and_softmax_of_q(case):
    models = models_of(case)
    states = case.game.all_states()
    temp = case.spec.temperature
    for player in (1, 2):
        for k in range(4):
            pi = models.policy(player, k, states)
            assert pi.shape == (case.S, case.A1 if player == 1 else case.A2)
            assert np.all(pi >= 0.0)
            np.testing.assert_allclose(pi.sum(axis=1), 1.0, atol=1e-12)
            if k == 0:
                table = case.game.pi1_level0 if player == 1 else case.game.pi2_level0
                np.testing.assert_array_equal(pi, table)
            else:
                q = models.q_values(player, k, states)
                expected = np.exp(q / temp) / np.exp(q / temp).sum(axis=1, keepdims=True)
                np.testing.assert_allclose(pi, expected, rtol=1e-9, atol=1e-12)
                # softmax keeps strict order: a larger Q never gets a smaller probability
                for row_q, row_pi in zip(q, pi):
                    order = np.argsort(row_q, kind="stable")
                    assert np.all(np.diff(row_pi[order]) >= -1e-15)


@fast(40)
@given(cases(max_horizon=3), st.integers(1, 3), st.sampled_from([1, 2]))
def test_q_is_the_max_over_open_loop_continuations(case, k, player):
    """Q^{i,k}(x, u) >= the expected return of every continuation, with equality for one."""
    models = models_of(case)
    oracle = LevelKOracle.from_game(case.game, case.spec)
    own = case.A1 if player == 1 else case.A2
    q = models.q_values(player, k, case.game.all_states())
    for x in range(case.S):
        for u in range(own):
            returns = [oracle.expected_return(player, k, x, (u, *c))
                       for c in itertools.product(range(own), repeat=case.spec.horizon - 1)]
            assert q[x, u] >= max(returns) - 1e-10
            assert min(abs(q[x, u] - r) for r in returns) <= 1e-10


def _two_branch_game(horizon: int) -> tuple[TabularGame, GameSpec]:
    """Player 1 (level 0, uniform) picks which absorbing state follows 0; player 2 is paid for
    matching the state (action 0 in state 1, action 1 in state 2) and cannot see it in advance
    under the open-loop max of Eq. levelk_policy."""
    ns = np.zeros((3, 2, 2), dtype=np.int64)
    ns[0, 0, :], ns[0, 1, :] = 1, 2
    ns[1], ns[2] = 1, 2
    r2 = np.zeros((3, 2, 2))
    r2[1, :, 0] = 1.0
    r2[2, :, 1] = 1.0
    game = TabularGame(next_state=ns, reward1=np.zeros((3, 2, 2)), reward2=r2, safe=np.ones(3, bool),
                       pi1_level0=np.full((3, 2), 0.5), pi2_level0=np.full((3, 2), 0.5))
    spec = GameSpec(horizon=horizon, discount=1.0, epsilon=0.0, levels=(1,), prior=(1.0,))
    return game, spec


@pytest.mark.parametrize("horizon, q_start", [(1, 0.0), (2, 0.5), (3, 1.0)])
def test_max_is_outside_the_expectation(horizon, q_start):
    """Hand computation: with the max outside E, Q^{2,1}(0, u) = 0.5 (N-1); a closed-loop max
    inside the expectation would give N-1."""
    game, spec = _two_branch_game(horizon)
    models = LevelKModels(game, spec)
    q = models.q_values(2, 1, game.all_states())
    np.testing.assert_allclose(q[0], [q_start, q_start], atol=1e-14)
    np.testing.assert_allclose(q[1], [float(horizon), float(horizon - 1)], atol=1e-14)
    np.testing.assert_allclose(models.policy(2, 1, game.all_states())[0], [0.5, 0.5], atol=1e-14)


def test_temperature_scales_the_softmax():
    game, _ = _two_branch_game(2)
    hot = LevelKModels(game, GameSpec(2, 1.0, 0.0, (1,), (1.0,), temperature=0.5))
    p = hot.policy(2, 1, game.all_states())[1]
    np.testing.assert_allclose(p, [np.exp(2.0) / (np.exp(2.0) + 1.0), 1.0 / (np.exp(2.0) + 1.0)])
    cold = LevelKModels(game, GameSpec(2, 1.0, 0.0, (1,), (1.0,), temperature=1e-3))
    np.testing.assert_allclose(cold.policy(2, 1, game.all_states())[1], [1.0, 0.0], atol=1e-12)


@fast(25)
@given(cases(), st.randoms(use_true_random=False))
def test_memoization_does_not_depend_on_query_order(case, rnd):
    """Asking state by state, in a random order and interleaving levels, gives the same tables."""
    whole = models_of(case)
    states = case.game.all_states()
    expected = {(p, k): whole.policy(p, k, states) for p in (1, 2) for k in (1, 2, 3)}
    piecewise = models_of(case)
    queries = [(p, k, x) for p in (1, 2) for k in (1, 2, 3) for x in range(case.S)]
    rnd.shuffle(queries)
    for p, k, x in queries:
        got = piecewise.policy(p, k, states[[x, x]])  # a duplicated batch on purpose
        np.testing.assert_allclose(got, np.vstack([expected[(p, k)][x]] * 2), rtol=1e-12, atol=1e-15)


def test_softmax_is_stable_and_shift_invariant():
    q = np.array([[1e4, 1e4 - 1.0, -1e4], [0.0, 0.0, 0.0], [-1e308, 0.0, 1.0]])
    p = softmax(q, 1.0)
    assert np.all(np.isfinite(p))
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_allclose(p[0, :2], [1 / (1 + np.exp(-1)), np.exp(-1) / (1 + np.exp(-1))])
    np.testing.assert_allclose(p[1], 1 / 3)
    np.testing.assert_allclose(softmax(q[:2] + 123.0, 2.0), softmax(q[:2], 2.0), rtol=1e-12)


def test_bad_player_or_level_raise():
    game, spec = _two_branch_game(2)
    models = LevelKModels(game, spec)
    with pytest.raises(ValueError):
        models.policy(3, 1, game.all_states())
    with pytest.raises(ValueError):
        models.policy(2, -1, game.all_states())
    with pytest.raises(ValueError):
        models.q_values(2, 0, game.all_states())


@fast(60)
@given(cases(levels=[0, 1, 2]), st.integers(0, 3))
def test_step_terms_are_the_literal_sums(case, t):
    """[reward | survival | pi^{2,k}] with reward[x, a] = sum_b pi^{2,k}(x, b) R^1(x, a, b) and
    survival[x, a] = sum_b pi^{2,k}(x, b) 1[T(x, a, b) safe], at every (state, level), in any
    query order, the same when read back from the memo."""
    models = models_of(case)
    game = case.game
    levels = tuple(case.spec.levels)
    safe_next = np.asarray(game.safe, bool)[np.asarray(game.next_state)]
    order = np.repeat(np.arange(case.S)[::-1], len(levels))  # not the states' own order
    lev = np.tile(np.arange(len(levels)), case.S)
    ids = models.graph.intern(game.all_states()[order])
    terms = models.step_terms_ids(levels, ids, lev, t)
    expected = []
    for x, j in zip(order, lev):
        pi2 = models.policy(2, levels[j], game.row(x)[None])[0]
        expected.append(np.concatenate([game.reward1[x] @ pi2, safe_next[x] @ pi2, pi2]))
    np.testing.assert_allclose(terms, np.array(expected), rtol=1e-12, atol=1e-12)
    again = models.step_terms_ids(levels, ids[::-1], lev[::-1], t)
    np.testing.assert_array_equal(again, terms[::-1])
