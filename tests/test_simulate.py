"""The closed loop: agent, environment player, seeded episodes and their JSON traces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from oracles import hoeffding_halfwidth
from strategies import cases, fast, make_tables, models_of

from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.belief import update_belief
from chmpc.engine.decision import decide
from chmpc.core.game import GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.core.tabular import TabularGame
from chmpc.core.trace import StepDecision, Trace


def _episode(case, true_level: int, x0: int, steps: int, seed: int, act: str = "argmax",
             models: LevelKModels | None = None) -> Trace:
    models = models if models is not None else models_of(case)
    agent = CHAgent(models, AgentOptions(act=act))
    human = LevelKHuman(models, true_level)
    return run_episode(case.game, agent, human, case.game.row(x0), steps, np.random.default_rng(seed),
                       seed=seed)


@st.composite
def episodes(draw):
    case = draw(cases(max_horizon=2))
    support = [k for k, p in zip(case.spec.levels, case.spec.prior) if p > 0]
    return (case, draw(st.sampled_from(support)), draw(st.integers(0, case.S - 1)),
            draw(st.integers(0, 5)), draw(st.integers(0, 2**32 - 1)),
            draw(st.sampled_from(["argmax", "sample"])))


@fast(25)
@given(episodes())
def test_same_seed_same_trace_and_json_round_trip(ep):
    case, level, x0, steps, seed, act = ep
    first = _episode(case, level, x0, steps, seed, act)
    second = _episode(case, level, x0, steps, seed, act)
    assert first.without_times() == second.without_times()
    # memoized models reused from another episode: the same episode; the numbers agree to
    # rounding only (the memo's state ids, hence summation orders, depend on what came before)
    shared = models_of(case)
    _episode(case, level, (x0 + 1) % case.S, 2, seed + 1, act, models=shared)
    again = _episode(case, level, x0, steps, seed, act, models=shared)
    assert (again.states, again.ego_actions, again.env_actions) == (first.states, first.ego_actions,
                                                                     first.env_actions)
    np.testing.assert_allclose(again.beliefs, first.beliefs, rtol=1e-12, atol=1e-15)
    for d1, d2 in zip(again.decisions, first.decisions):
        np.testing.assert_allclose(d1.gamma, d2.gamma, atol=1e-6)
        assert d1.value == pytest.approx(d2.value, abs=1e-7) and d1.feasible == d2.feasible
    # JSON round trip: equal field for field, decision times included
    back = Trace.from_json(first.to_json())
    assert back == first
    assert back.to_json() == first.to_json()
    assert all(t >= 0.0 for t in first.decision_times)
    assert all(t == 0.0 for t in first.without_times().decision_times)


@fast(25)
@given(episodes())
def test_trace_is_consistent_with_the_game_belief_and_decisions(ep):
    """Each recorded step is T of the recorded actions, the belief is the Bayesian update, the
    decision is DM_3 at that state and belief, and the applied action is argmax gamma_0 (or in
    the support of gamma_0 when sampling)."""
    case, level, x0, steps, seed, act = ep
    tr = _episode(case, level, x0, steps, seed, act)
    models = models_of(case)
    assert tr.n_steps == steps and tr.true_level == level and tr.seed == seed
    assert tr.levels == case.spec.levels
    assert tr.states[0] == (float(x0),)
    np.testing.assert_array_equal(tr.beliefs[0], case.spec.prior)
    b = np.array(case.spec.prior)
    for i in range(tr.n_steps):
        x, u1, u2 = int(tr.states[i][0]), tr.ego_actions[i], tr.env_actions[i]
        assert tr.states[i + 1] == (float(case.game.next_state[x, u1, u2]),)
        assert models.policy(2, level, case.game.row(x))[0][u2] > 0.0
        d = StepDecision.of(decide(models, case.game.row(x), b, i))
        rec = tr.decisions[i]
        # (equal up to rounding: our models' memo was filled in another order than the episode's)
        np.testing.assert_allclose(rec.gamma, d.gamma, atol=1e-6)
        assert rec.value == pytest.approx(d.value, abs=1e-7) and rec.feasible == d.feasible
        assert rec.safety == pytest.approx(d.safety, abs=1e-7)
        assert (rec.upper_bound is None) == (d.upper_bound is None)
        g0 = np.array(rec.gamma[0])
        if act == "argmax":
            assert u1 == int(np.argmax(g0))
        else:
            assert g0[u1] > 0.0
        b = update_belief(models, b, case.game.row(x), u1, case.game.row(int(tr.states[i + 1][0])))
        np.testing.assert_allclose(tr.beliefs[i + 1], b, rtol=1e-12, atol=1e-15)


def _fixed_case():
    from strategies import Case

    rng = np.random.default_rng(5)
    tables = make_tables(rng, 5, 2, 3, integer_rewards=False, sparse=False, safe_kind="all")
    game = TabularGame(**tables)
    spec = GameSpec(horizon=2, discount=0.9, epsilon=0.2, levels=(1, 2), prior=(0.5, 0.5), temperature=1.5)
    return Case(game=game, spec=spec)


def test_different_seeds_give_different_episodes():
    case = _fixed_case()
    runs = {_episode(case, 1, 0, 8, seed).env_actions for seed in range(8)}
    assert len(runs) > 1


def test_save_load_and_bad_traces(tmp_path):
    case = _fixed_case()
    tr = _episode(case, 2, 1, 4, 3)
    path = tmp_path / "trace.json"
    tr.save(path)
    assert Trace.load(path) == tr
    fields = {f: getattr(tr, f) for f in tr.__dataclass_fields__}
    with pytest.raises(ValueError):
        Trace(**{**fields, "env_actions": fields["env_actions"][:-1]})
    with pytest.raises(ValueError):
        Trace(**{**fields, "beliefs": fields["beliefs"] + fields["beliefs"][:1]})


def test_zero_steps_early_stop_and_bad_arguments():
    case = _fixed_case()
    models = models_of(case)
    agent, human = CHAgent(models), LevelKHuman(models, 1)
    tr = run_episode(case.game, agent, human, case.game.row(2), 0, np.random.default_rng(0))
    assert tr.n_steps == 0 and tr.states == ((2.0,),) and tr.seed is None
    calls = []

    def done(x):
        calls.append(tuple(x))
        return len(calls) > 3   # checked before each step: stop before the 4th

    tr = run_episode(case.game, agent, human, case.game.row(2), 10, np.random.default_rng(0), done=done)
    assert tr.n_steps == 3 and calls[:3] == list(tr.states[:3])
    with pytest.raises(ValueError):
        run_episode(case.game, agent, human, case.game.row(2), -1, np.random.default_rng(0))
    with pytest.raises(ValueError):
        LevelKHuman(models, -1)


def test_human_draws_follow_its_level_k_policy():
    """Empirical frequencies of LevelKHuman.act within a Hoeffding bound (delta = 1e-9 each)."""
    case = _fixed_case()
    models = models_of(case)
    rng = np.random.default_rng(1)
    n = 6000
    for level in (0, 1, 2):
        human = LevelKHuman(models, level)
        p = models.policy(2, level, case.game.row(3))[0]
        counts = np.bincount([human.act(case.game.row(3), rng) for _ in range(n)], minlength=case.A2)
        assert np.all(np.abs(counts / n - p) <= hoeffding_halfwidth(1.0, n, 1e-9))


def test_agent_contract():
    case = _fixed_case()
    models = models_of(case)
    agent = CHAgent(models, AgentOptions(act="sample"))
    with pytest.raises(RuntimeError):
        agent.decide()
    with pytest.raises(RuntimeError):
        agent.observe(0, case.game.row(1))
    agent.reset(case.game.row(0))
    with pytest.raises(ValueError):
        agent.act()            # sampling needs a Generator
    assert 0 <= agent.act(np.random.default_rng(0)) < case.A1
    for bad in ({"act": "greedy"}, {"likelihood_floor": 0.0}, {"likelihood_floor": -1.0}):
        with pytest.raises(ValueError):
            AgentOptions(**bad)
    # observe advances time and applies Eq. Bayesian with the agent's models
    agent = CHAgent(models)
    agent.reset(case.game.row(0), t=4)
    u1 = agent.act()
    y = case.game.row(int(case.game.next_state[0, u1, 0]))
    agent.observe(u1, y)
    assert agent.t == 5 and agent.last_decision is None
    np.testing.assert_allclose(agent.belief, update_belief(models, np.array([0.5, 0.5]), case.game.row(0), u1, y))
    assert math.isclose(agent.belief.sum(), 1.0)


def test_agent_levels_override_and_fixed_belief():
    case = _fixed_case()
    models = models_of(case)
    agent = CHAgent(models, levels=(0, 1, 2))
    np.testing.assert_allclose(agent.belief, [1 / 3, 1 / 3, 1 / 3])
    agent.reset(case.game.row(0))
    u1 = agent.act()
    y = case.game.row(int(case.game.next_state[0, u1, 1]))
    agent.observe(u1, y)
    expected = update_belief(models, np.full(3, 1 / 3), case.game.row(0), u1, y, levels=(0, 1, 2))
    np.testing.assert_allclose(agent.belief, expected)
    fixed = CHAgent(models, belief=np.array([0.9, 0.1]), learn=False)
    fixed.reset(case.game.row(0))
    fixed.observe(fixed.act(), y)
    np.testing.assert_array_equal(fixed.belief, [0.9, 0.1])
    with pytest.raises(ValueError):
        CHAgent(models, belief=np.array([1.0]))
