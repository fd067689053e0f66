"""The engine with M other agents against plain enumeration of the joint game (issue 13, parts 1-3 and 6)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from multi_oracles import (
    all_states,
    brute_joint_policies,
    brute_maximin,
    enumerate_tables,
    joint_bayes,
    joint_step,
    multi_cases,
    random_multi_game,
    random_state,
)
from strategies import fast

from chmpc.core.errors import ConfigError
from chmpc.core.multigame import MultiGame, MultiSpec, reward_decomposition_error
from chmpc.core.multitabular import MultiTabularGame
from chmpc.core.tabular import TabularGame
from chmpc.engine.decision import SolverOptions, decide, multilinear
from chmpc.engine.baselines import MaximinAgent
from chmpc.engine.multi import (
    JointModels,
    PairwiseModels,
    decide_joint,
    decide_maximin,
    decide_pairwise,
    joint_posterior,
    joint_tables,
    maximin_tables,
    pairwise_tables,
    update_beliefs_joint,
    update_beliefs_pairwise,
)
from chmpc.engine.multi.tables import pairwise_survival

TOL = 1e-9


def pairwise_policy(models: PairwiseModels):
    """agent j's pairwise policy at a joint state (a tuple of block indices)."""
    return lambda j, k, x: models.policy(j, k, np.array(x, dtype=float))


def joint_policy(models: JointModels):
    return lambda j, k, x: models.policy(j, k)[models.joint.index(np.array(x))]


def draw_beliefs(spec: MultiSpec, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """The priors, or random beliefs with some zeros."""
    if rng.random() < 0.5:
        return tuple(np.array(p) for p in spec.priors)
    out = []
    for _ in range(spec.n_agents):
        b = rng.random(len(spec.levels)) * (rng.random(len(spec.levels)) < 0.7)
        b[rng.integers(len(b))] += 0.1
        out.append(b / b.sum())
    return tuple(out)


def sample_next(game: MultiTabularGame, policy, levels, beliefs, x, u0, rng) -> tuple[int, ...]:
    """A successor drawn with every agent at a level drawn from its belief (so it is possible)."""
    ua = [int(rng.choice(game.n_actions[j], p=policy(j, levels[rng.choice(len(levels), p=beliefs[j - 1])], x)))
          for j in range(1, game.n_agents + 1)]
    return joint_step(game, x, (u0, *ua))


# -- part 1: the game and one belief per agent ----------------------------------------------------
def test_tabular_game_refuses_bad_tables():
    rng = np.random.default_rng(0)
    good = random_multi_game(rng, 2, 2, [2, 3], 2, [2, 2], sparse=False, integer_rewards=False,
                             safe_p=0.8, cross=True)
    fields = {name: getattr(good, name) for name in ("ego_next", "ego_reward", "ego_level0", "agent_next",
                                                     "ego_pair_reward", "agent_reward", "agent_level0", "safe")}
    bad = {"ego_next": np.full((2, 2), 5), "agent_next": (good.agent_next[0], good.agent_next[1][:, :, :1]),
           "agent_level0": (good.agent_level0[0], good.agent_level0[1] * 2.0),
           "safe": (good.safe[0],), "ego_reward": np.full((2, 2), np.nan)}
    names = {"ego_next": "ego_next", "agent_next": "agent_next[2]", "agent_level0": "agent_level0[2]",
             "safe": "agent_next", "ego_reward": "ego_reward"}
    for name, value in bad.items():
        with pytest.raises(ConfigError) as err:
            MultiTabularGame(**{**fields, name: value})
        assert err.value.field == names[name], (name, str(err.value))
    with pytest.raises(ConfigError, match="cross_reward"):
        MultiTabularGame(**fields, cross_reward={(1, 1): np.zeros((2, 2, 2, 2))})
    with pytest.raises(ConfigError, match=r"cross_reward\[\(1, 2\)\]"):
        MultiTabularGame(**fields, cross_reward={(1, 2): np.zeros((2, 2, 2, 2))})
    with pytest.raises(ConfigError, match="state"):
        good.pair_state(np.array([0.0, 2.0, 0.0]), 1)  # agent 1 has 2 states


def test_spec_refuses_bad_priors():
    with pytest.raises(ConfigError, match=r"priors\[2\]"):
        MultiSpec(horizon=2, discount=1.0, epsilon=0.1, levels=(1, 2), priors=((0.5, 0.5), (0.5, 0.6)))
    with pytest.raises(ConfigError, match="priors"):
        MultiSpec(horizon=2, discount=1.0, epsilon=0.1, levels=(1, 2), priors=((0.5, 0.5),) * 5)
    with pytest.raises(ConfigError, match="horizon"):
        MultiSpec(horizon=0, discount=1.0, epsilon=0.1, levels=(1,), priors=((1.0,),))
    spec = MultiSpec(horizon=2, discount=1.0, epsilon=0.1, levels=(1, 2), priors=((0.5, 0.5),))
    game = random_multi_game(np.random.default_rng(0), 2, 2, [2, 2], 2, [2, 2], sparse=False,
                             integer_rewards=False, safe_p=1.0, cross=False)
    with pytest.raises(ConfigError, match="priors"):
        PairwiseModels(game, spec)


@fast(40)
@given(multi_cases(m_values=(2, 3), max_states=2, max_actions=2, max_horizon=2, min_levels=2))
def test_product_of_posteriors_is_the_joint_bayes_update(case):
    """Levels independent a priori: the product of the per-agent posteriors equals the Bayes
    update over all |K|^M level tuples with the joint likelihood, over several steps, for both
    behaviour models."""
    game, spec, rng = case
    for models, policy, update in ((PairwiseModels(game, spec), pairwise_policy, update_beliefs_pairwise),
                                   (JointModels(game, spec), joint_policy, update_beliefs_joint)):
        pol = policy(models)
        beliefs = draw_beliefs(spec, rng)
        joint = joint_posterior(beliefs)
        x = random_state(game, rng)
        for _ in range(4):
            u0 = int(rng.integers(game.n_actions[0]))
            y = sample_next(game, pol, spec.levels, beliefs, x, u0, rng)
            lik = joint_bayes(game, pol, spec.levels, [np.ones(len(spec.levels))] * game.n_agents, x, u0, y)
            joint = joint * lik / (joint * lik).sum()  # Bayes over tuples, no product assumed
            beliefs = update(models, beliefs, np.array(x, float), u0, np.array(y, float))
            np.testing.assert_allclose(joint_posterior(beliefs), joint, atol=1e-12)
            x = y


# -- part 2: the behaviour models -----------------------------------------------------------------
@fast(25)
@given(multi_cases(m_values=(2, 3), max_states=2, max_actions=2, max_horizon=2, cross=True))
def test_joint_model_equals_brute_force_best_response(case):
    game, spec, _ = case
    models = JointModels(game, spec)
    brute = brute_joint_policies(game, spec, max_level=2)
    for x in all_states(game):
        xi = models.joint.index(np.array(x))
        for p in range(game.n_agents + 1):
            for k in range(3):
                np.testing.assert_allclose(models.policy(p, k)[xi], brute[(p, k, x)], atol=1e-12, rtol=0)


@fast(25)
@given(multi_cases(m_values=(1,), max_horizon=3))
def test_joint_model_with_one_agent_is_the_two_player_model(case):
    game, spec, _ = case
    pair = PairwiseModels(game, spec)
    joint = JointModels(game, spec)
    states = all_states(game)
    for k in range(3):
        for p, player in ((0, 1), (1, 2)):
            ours = np.stack([pair.pair(1).policy(player, k, game.pair_state(np.array(x, float), 1))[0] for x in states])
            np.testing.assert_allclose(joint.policy(p, k), ours, atol=1e-12, rtol=0)


def test_joint_model_refuses_a_game_too_large_to_enumerate():
    game = random_multi_game(np.random.default_rng(0), 2, 3, [3, 3], 3, [3, 3], sparse=False,
                             integer_rewards=False, safe_p=1.0, cross=False)
    spec = MultiSpec(horizon=2, discount=1.0, epsilon=0.1, levels=(1,), priors=((1.0,), (1.0,)))
    size = 27 * 27 * 4  # joint states x joint actions x (successors and three rewards)
    with pytest.raises(ConfigError, match="pairwise"):
        JointModels(game, spec, max_floats=size - 1)
    JointModels(game, spec, max_floats=size)


def test_pairwise_model_ignores_the_other_agents_and_joint_model_does_not():
    """Documented rule: a pairwise agent's policy reads its own pair only (the other blocks and
    the cross rewards are absent); the joint model's answers the others."""
    rng = np.random.default_rng(3)
    game = random_multi_game(rng, 2, 2, [2, 2], 2, [3, 3], sparse=False, integer_rewards=False,
                             safe_p=1.0, cross=True)
    spec = MultiSpec(horizon=2, discount=1.0, epsilon=0.1, levels=(1,), priors=((1.0,), (1.0,)))
    pair, joint = PairwiseModels(game, spec), JointModels(game, spec)
    a, b = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])  # agent 2's block differs
    np.testing.assert_array_equal(pair.policy(1, 1, a), pair.policy(1, 1, b))
    ia, ib = joint.joint.index(a), joint.joint.index(b)
    assert np.abs(joint.policy(1, 1)[ia] - joint.policy(1, 1)[ib]).max() > 1e-6


# -- part 3: the tables and the decision ----------------------------------------------------------
@fast(30)
@given(multi_cases(m_values=(2, 3), max_states=2, max_actions=2, max_horizon=3))
def test_pairwise_tables_equal_plain_enumeration(case):
    """F = sum_j V_j - (M-1) V_own and G = prod_j G_j equal the joint game's trajectories
    enumerated over every level tuple and every agent's action, with the same policies."""
    game, spec, rng = case
    models = PairwiseModels(game, spec)
    beliefs, x = draw_beliefs(spec, rng), random_state(game, rng)
    tables = pairwise_tables(models, np.array(x, float), beliefs)
    f, g, gj = enumerate_tables(game, pairwise_policy(models), spec.levels, beliefs, x, spec.horizon, spec.discount)
    np.testing.assert_allclose(tables.value, f, atol=TOL, rtol=0)
    np.testing.assert_allclose(tables.safety, g, atol=TOL, rtol=0)
    for ours, ref in zip(tables.agent_safety, gj):
        np.testing.assert_allclose(ours, ref, atol=TOL, rtol=0)
    assert np.all(tables.safety >= tables.union_bound - 1e-12)


@fast(30)
@given(multi_cases(m_values=(1, 2, 3), max_states=2, max_actions=2, max_horizon=2))
def test_joint_walk_equals_plain_enumeration(case):
    """The joint model's tables (the sparse forward walk) against the same enumeration."""
    game, spec, rng = case
    models = JointModels(game, spec)
    beliefs, x = draw_beliefs(spec, rng), random_state(game, rng)
    walk = joint_tables(game, models.policy, spec.levels, beliefs, np.array(x, float), spec.horizon, spec.discount)
    f, g, gj = enumerate_tables(game, joint_policy(models), spec.levels, beliefs, x, spec.horizon, spec.discount)
    np.testing.assert_allclose(walk.tables.value, f, atol=TOL, rtol=0)
    np.testing.assert_allclose(walk.tables.safety, g, atol=TOL, rtol=0)
    for ours, ref in zip(walk.tables.agent_safety, gj):
        np.testing.assert_allclose(ours, ref, atol=TOL, rtol=0)
    _check_survival(walk.survival, game, joint_policy(models), spec, beliefs, x)


def _check_survival(survival, game, policy, spec, beliefs, x):
    """S_k(s) = P(safe at steps 1..k | s): the enumeration cut at horizon k, constant in s_k.."""
    for k, table in enumerate(survival, start=1):
        _, g_k, _ = enumerate_tables(game, policy, spec.levels, beliefs, x, k, spec.discount)
        np.testing.assert_allclose(table, np.broadcast_to(g_k.reshape(g_k.shape + (1,) * (spec.horizon - k)),
                                                          table.shape), atol=TOL, rtol=0)


@fast(20)
@given(multi_cases(m_values=(2, 3), max_states=2, max_actions=2, max_horizon=3))
def test_pairwise_survival_equals_plain_enumeration(case):
    """The lexicographic fallback's S_1..S_N with several agents: prod_j S^j_k."""
    game, spec, rng = case
    models = PairwiseModels(game, spec)
    beliefs, x = draw_beliefs(spec, rng), random_state(game, rng)
    _check_survival(pairwise_survival(models, np.array(x, float), beliefs), game, pairwise_policy(models),
                    spec, beliefs, x)


@fast(40)
@given(multi_cases(m_values=(1,), max_states=4, max_actions=3, max_horizon=3))
def test_one_agent_is_the_two_player_decision_bit_for_bit(case):
    game, spec, rng = case
    models = PairwiseModels(game, spec)
    beliefs, x = draw_beliefs(spec, rng), np.array(random_state(game, rng), float)
    ours = decide_pairwise(models, x, beliefs)
    theirs = decide(models.pair(1), game.pair_state(x, 1), beliefs[0])
    np.testing.assert_array_equal(ours.gamma, theirs.gamma)
    assert (ours.value, ours.safety, ours.decision.upper_bound, ours.decision.feasible) == \
        (theirs.value, theirs.safety, theirs.upper_bound, theirs.feasible)
    assert ours.agent_safety[0] == pytest.approx(ours.safety, abs=1e-12)


@fast(30)
@given(multi_cases(m_values=(2, 3, 4), max_states=2, max_actions=3, max_horizon=2))
def test_decisions_meet_the_joint_constraint_and_never_fall_below_the_union_bound(case):
    game, spec, rng = case
    beliefs, x = draw_beliefs(spec, rng), np.array(random_state(game, rng), float)
    for d in (decide_pairwise(PairwiseModels(game, spec), x, beliefs),
              decide_joint(JointModels(game, spec), x, beliefs)):
        assert d.safety >= d.union_bound - 1e-12
        assert d.union_bound == pytest.approx(1.0 - sum(1.0 - p for p in d.agent_safety), abs=1e-12)
        if d.decision.feasible:
            assert d.safety >= 1.0 - spec.epsilon - 1e-9
            assert d.decision.upper_bound >= d.value - 1e-9


def test_the_readme_example_runs_as_written():
    import contextlib
    import io
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text[text.index("## Several other agents (the finite-game core)"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(code, "README.md", "exec"), scope)  # noqa: S102  (the README's own code)
    d, dj, spec = scope["d"], scope["dj"], scope["spec"]
    for decision in (d, dj):
        assert decision.decision.feasible and decision.safety >= 1.0 - spec.epsilon - 1e-9
        assert decision.union_bound <= decision.safety + 1e-12
    assert all(abs(b.sum() - 1.0) < 1e-12 for b in scope["beliefs"])


# -- masks and terminal sets of the pair games carry over ------------------------------------------
@dataclass(frozen=True, eq=False)
class MaskedPair(TabularGame):
    """A pair game whose ego sequences are masked and whose terminal set is given as tables."""

    mask: np.ndarray | None = None
    ends: np.ndarray | None = None

    def ego_sequences_available(self, state, horizon):
        return self.mask

    def ego_terminal_ok(self, state, horizon):
        return self.ends


class MaskedMulti(MultiGame):
    """A tabular game with M agents whose pair games mask the ego's sequences and state terminal sets."""

    def __init__(self, base: MultiTabularGame, masks, ends) -> None:
        self.base = base
        self.pairs = [MaskedPair(**{f: getattr(base.pair_game(j), f) for f in
                                    ("next_state", "reward1", "reward2", "safe", "pi1_level0", "pi2_level0")},
                                 mask=masks[j - 1], ends=ends[j - 1]) for j in range(1, base.n_agents + 1)]

    @property
    def n_agents(self):
        return self.base.n_agents

    def pair_game(self, j):
        return self.pairs[self.check_agent(j) - 1]

    def pair_state(self, state, j):
        return self.base.pair_state(state, j)

    def own_return(self, state, horizon, discount):
        return self.base.own_return(state, horizon, discount)

    def joint_ego_reward(self, state, actions):
        return self.base.joint_ego_reward(state, actions)


def _masked(game: MultiTabularGame, spec: MultiSpec, rng: np.random.Generator) -> MaskedMulti:
    n_seq = game.n_actions[0] ** spec.horizon
    masks, ends = [], []
    for _ in range(game.n_agents):
        mask = rng.random(n_seq) < 0.7
        masks.append(mask if rng.random() < 0.8 else None)
        ends.append(rng.random(n_seq) < 0.8 if rng.random() < 0.5 else None)
    keep = int(rng.integers(n_seq))  # one sequence every pair allows, so the problem has one
    for mk in masks:
        if mk is not None:
            mk[keep] = True
    return MaskedMulti(game, masks, ends)


@fast(30)
@given(multi_cases(m_values=(1,), max_states=3, max_actions=3, max_horizon=3))
def test_one_agent_with_masks_and_terminal_set_is_the_two_player_decision_bit_for_bit(case):
    game, spec, rng = case
    masked = _masked(game, spec, rng)
    models = PairwiseModels(masked, spec)
    beliefs, x = draw_beliefs(spec, rng), np.array(random_state(game, rng), float)
    for options in (SolverOptions(), SolverOptions(terminal=True), SolverOptions(fallback="safest_then_value")):
        ours = decide_pairwise(models, x, beliefs, options=options)
        theirs = decide(models.pair(1), masked.pair_state(x, 1), beliefs[0], options=options)
        np.testing.assert_array_equal(ours.gamma, theirs.gamma)
        assert (ours.value, ours.safety, ours.decision.upper_bound, ours.decision.fallback) == \
            (theirs.value, theirs.safety, theirs.upper_bound, theirs.fallback)


@fast(30)
@given(multi_cases(m_values=(2, 3), max_states=2, max_actions=3, max_horizon=2))
def test_masks_of_every_pair_bind_and_terminal_sets_join_the_joint_constraint(case):
    """The support holds only sequences every pair allows; with terminal=True the safety is that
    of the enumerated tables times every pair's terminal indicator."""
    game, spec, rng = case
    masked = _masked(game, spec, rng)
    models = PairwiseModels(masked, spec)
    beliefs, x = draw_beliefs(spec, rng), random_state(game, rng)
    _, g, _ = enumerate_tables(game, pairwise_policy(PairwiseModels(game, spec)), spec.levels, beliefs, x,
                               spec.horizon, spec.discount)
    allowed = np.ones(g.size, dtype=bool)
    ends = np.ones(g.size)
    for pair in masked.pairs:
        allowed &= True if pair.mask is None else pair.mask
        ends *= 1.0 if pair.ends is None else pair.ends
    d = decide_pairwise(models, np.array(x, float), beliefs, options=SolverOptions(terminal=True))
    support = np.ones(())
    for row in d.gamma:
        support = np.multiply.outer(support, row > 0)
    support = support.ravel() > 0
    assert not (support & ~allowed).any()
    assert d.safety == pytest.approx(multilinear(g * ends.reshape(g.shape), d.gamma), abs=TOL)


class ForgetsOwnTerm(MaskedMulti):
    """A game whose own_return forgets that every pair game holds the own term: it breaks the
    decomposition, and the check says so."""

    def own_return(self, state, horizon, discount):
        return 0.0 * self.base.own_return(state, horizon, discount)


@fast(20)
@given(multi_cases(m_values=(1, 2, 3), max_states=2, max_actions=3, max_horizon=1))
def test_reward_decomposition_is_checked_on_every_joint_state_and_action(case):
    """The ego's joint reward, read off the raw tables, equals the pair games' R^1 summed less
    the own term counted M - 1 times; a game that gets the own term wrong is caught."""
    game, spec, rng = case
    wrong = ForgetsOwnTerm(game, [None] * game.n_agents, [None] * game.n_agents)
    caught = False
    for x in all_states(game):
        for u in itertools.product(*(range(a) for a in game.n_actions)):
            assert reward_decomposition_error(game, np.array(x, float), u) <= 1e-12
            own = abs(float(game.ego_reward[x[0], u[0]]))
            caught |= game.n_agents > 1 and own > 1e-9 and reward_decomposition_error(wrong, np.array(x, float), u) > 1e-9
    if game.n_agents > 1 and np.abs(game.ego_reward).max() > 1e-9:
        assert caught


def test_masks_that_exclude_each_other_are_a_clear_error():
    game = random_multi_game(np.random.default_rng(1), 2, 2, [2, 2], 2, [2, 2], sparse=False,
                             integer_rewards=False, safe_p=1.0, cross=False)
    spec = MultiSpec(horizon=1, discount=1.0, epsilon=0.1, levels=(1,), priors=((1.0,), (1.0,)))
    masked = MaskedMulti(game, [np.array([True, False]), np.array([False, True])], [None, None])
    with pytest.raises(ConfigError, match="together allow no ego sequence"):
        decide_pairwise(PairwiseModels(masked, spec), np.zeros(3), (np.ones(1), np.ones(1)))


# -- the maximin ego against every agent jointly -------------------------------------------------
@fast(40)
@given(multi_cases(m_values=(1, 2, 3), max_states=3, max_actions=2, max_horizon=3))
def test_maximin_from_pair_tables_equals_enumerating_joint_sequences(case):
    """Worst case = sum of per-pair worst cases (less the own return counted M - 1 times too
    often), safe against every joint sequence = safe against each agent's every sequence, the
    safe count = the product of the per-pair counts: against plain enumeration of the joint
    sequences; and the choice is the two-player rule's on those numbers."""
    game, spec, rng = case
    models = PairwiseModels(game, spec)
    x = random_state(game, rng)
    tables = maximin_tables(models, np.array(x, dtype=float))
    worst, count, total = brute_maximin(game, x, spec.horizon, spec.discount)
    np.testing.assert_allclose(tables.worst, worst, rtol=0, atol=1e-9)
    assert tables.safe_count.tolist() == count.tolist() and tables.total == total
    d = decide_maximin(models, np.array(x, dtype=float))
    robust = count == total
    assert d.feasible == bool(robust.any()) and d.robust == bool(robust[d.sequence])
    if robust.any():
        assert worst[d.sequence] == pytest.approx(worst[robust].max(), abs=1e-9)
    else:
        assert count[d.sequence] == count.max()
        assert worst[d.sequence] == pytest.approx(worst[count == count.max()].max(), abs=1e-9)
    assert d.action == d.sequence // game.n_actions[0] ** (spec.horizon - 1)
    assert d.safe_count == count[d.sequence] and d.value == pytest.approx(worst[d.sequence], abs=1e-9)


@fast(20)
@given(multi_cases(m_values=(2,), max_states=2, max_actions=3, max_horizon=2, cross=True))
def test_maximin_ignores_the_agents_cross_rewards_and_still_equals_enumeration(case):
    """Three actions per agent; the agents' own rewards (cross terms included) play no part."""
    game, spec, rng = case
    x = random_state(game, rng)
    worst, count, _ = brute_maximin(game, x, spec.horizon, spec.discount)
    tables = maximin_tables(PairwiseModels(game, spec), np.array(x, dtype=float))
    np.testing.assert_allclose(tables.worst, worst, rtol=0, atol=1e-9)
    assert tables.safe_count.tolist() == count.tolist()


@fast(30)
@given(multi_cases(m_values=(1,), max_states=4, max_actions=3, max_horizon=3))
def test_maximin_with_one_agent_is_the_two_player_maximin_agent(case):
    game, spec, rng = case
    models = PairwiseModels(game, spec)
    x = np.array(random_state(game, rng), dtype=float)
    agent = MaximinAgent(models.pair(1))
    agent.reset(game.pair_state(x, 1))
    two = agent.decide()
    d = decide_maximin(models, x)
    assert (d.action, d.value, d.feasible, float(d.robust)) == (two.action, two.value, two.feasible, two.safety)
