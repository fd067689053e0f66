"""The baseline ego controllers against plain enumeration (Eq. DM_maximin) and their definitions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc import CHAgent, GameSpec, LevelKModels, TabularGame, decide
from chmpc.engine.baselines import Level0Agent, MaximinAgent, levelk_agent, open_loop_tables, oracle_agent


def random_game(seed: int, s: int = 5, a1: int = 3, a2: int = 2, n: int = 2) -> tuple[TabularGame, GameSpec]:
    rng = np.random.default_rng(seed)

    def policy(rows: int, cols: int) -> np.ndarray:
        p = rng.random((rows, cols))
        return p / p.sum(axis=1, keepdims=True)

    game = TabularGame(rng.integers(0, s, (s, a1, a2)), rng.normal(size=(s, a1, a2)),
                       rng.normal(size=(s, a1, a2)), rng.random(s) < 0.7, policy(s, a1), policy(s, a2))
    return game, GameSpec(n, 0.9, 0.1, (1, 2), (0.5, 0.5))


def brute_maximin(game: TabularGame, spec: GameSpec, x: int) -> tuple[tuple[int, ...] | None, float]:
    """argmax over robustly safe ego sequences of min over environment sequences, by enumeration."""
    a1, a2 = game.n_actions
    best, best_val = None, -np.inf
    for s1 in itertools.product(range(a1), repeat=spec.horizon):
        worst, robust = np.inf, True
        for s2 in itertools.product(range(a2), repeat=spec.horizon):
            state, total = x, 0.0
            for tau, (u, v) in enumerate(zip(s1, s2)):
                total += spec.discount**tau * game.reward1[state, u, v]
                state = game.next_state[state, u, v]
                robust &= bool(game.safe[state])
            worst = min(worst, total)
        if robust and worst > best_val:
            best, best_val = s1, worst
    return best, best_val


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_open_loop_tables_match_enumeration(seed, horizon):
    game, spec = random_game(seed, n=horizon)
    models = LevelKModels(game, GameSpec(horizon, 0.9, 0.1, (1,), (1.0,)))
    value, safe = open_loop_tables(models, game.row(0))
    a1, a2 = game.n_actions
    for i, s1 in enumerate(itertools.product(range(a1), repeat=horizon)):
        for j, s2 in enumerate(itertools.product(range(a2), repeat=horizon)):
            state, total, ok = 0, 0.0, True
            for tau, (u, v) in enumerate(zip(s1, s2)):
                total += 0.9**tau * game.reward1[state, u, v]
                state = game.next_state[state, u, v]
                ok &= bool(game.safe[state])
            assert value[i, j] == pytest.approx(total, abs=1e-12)
            assert safe[i, j] == ok


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_maximin_is_the_robust_worst_case_optimum(seed):
    game, spec = random_game(seed)
    agent = MaximinAgent(LevelKModels(game, spec))
    agent.reset(game.row(0))
    d = agent.decide()
    seq, val = brute_maximin(game, spec, 0)
    assert d.feasible == (seq is not None)
    if seq is not None:
        assert d.value == pytest.approx(val, abs=1e-12)
        assert d.safety == 1.0
        assert d.action == seq[0]


def test_level0_agent_plays_the_games_level0_policy():
    game, spec = random_game(3)
    agent = Level0Agent(LevelKModels(game, spec))
    for x in range(game.n_states):
        agent.reset(game.row(x))
        assert agent.act() == int(np.argmax(game.pi1_level0[x]))


def test_oracle_and_levelk_fix_the_belief_on_one_level():
    game, spec = random_game(5)
    models = LevelKModels(game, spec)
    oracle, fixed = oracle_agent(models, 2), levelk_agent(models, 2)
    assert oracle.levels == (2,) and fixed.levels == (1,)
    oracle.reset(game.row(0))
    d = oracle.decide()
    direct = decide(models, game.row(0), np.array([1.0]), levels=(2,))
    assert d.value == direct.value and np.array_equal(d.gamma, direct.gamma)
    nxt = game.next_state[0, d.action, 0]
    oracle.observe(d.action, game.row(nxt))
    assert oracle.belief.tolist() == [1.0]  # no learning
    with pytest.raises(ValueError):
        levelk_agent(models, 0)


def test_ch_agent_with_other_levels_defaults_to_a_uniform_prior():
    game, spec = random_game(6)
    agent = CHAgent(LevelKModels(game, spec), levels=(0, 1, 3))
    assert agent.belief.tolist() == pytest.approx([1 / 3] * 3)
