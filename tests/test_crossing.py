"""The crossing with several human cars (issue 13, part 4): the driving MultiGame, its M = 1 case
against the two-player intersection, the joint safety against Monte Carlo rollouts, the humans'
following rule and the level mixes' predicted outcomes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

from chmpc.core.errors import ConfigError
from chmpc.core.multigame import reward_decomposition_error
from chmpc.engine.decision import SolverOptions, decide
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.multi import PairwiseModels, decide_pairwise, pairwise_tables
from chmpc.engine.solver.multilinear import multilinear
from chmpc.scenarios import load_scenario
from chmpc.scenarios.crossing import (
    crossing_outcome,
    follow_action,
    load_crossing,
    make,
    mix_claims,
    predicted_ego_first,
)
from chmpc.scenarios.starts import sample_start
from chmpc.studies.crossing import check_mix, crossing_spec


def humans(*starts: tuple[float, int]) -> dict:
    return {"initial": {"humans": [{"position": p, "speed": v} for p, v in starts]}}


@pytest.fixture(scope="module")
def two():
    config = load_crossing()
    game, x0 = make(config)
    return config, game, x0, PairwiseModels(game, crossing_spec(config))


@pytest.fixture(scope="module")
def three():
    config = load_crossing(overrides=humans((-25.0, 8), (-37.0, 8), (-49.0, 8)))
    game, x0 = make(config)
    return config, game, x0, PairwiseModels(game, crossing_spec(config))


# -- the game ------------------------------------------------------------------------------
def test_the_ego_reward_decomposes_exactly_also_where_two_humans_are_charged_at_once() -> None:
    """reward_decomposition_error is 0 on every joint action at random states near the crossing,
    among them steps charged with both humans (the case a charge 'unsafe with any human' would
    count once, so its decomposition would fail there)."""
    game, _ = make(load_crossing())
    rng = np.random.default_rng(3)
    double_charges = 0
    drawn = [np.array([rng.integers(-24, 5) / 2, 0.0, rng.choice([0, 2, 4, 6, 8]),
                       0.0, rng.integers(-20, 8) / 2, rng.choice([0, 2, 4, 6, 8]),
                       0.0, rng.integers(-30, -4) / 2, rng.choice([0, 2, 4, 6, 8])]) for _ in range(4)]
    both_near = np.array([-6.0, 0.0, 8.0, 0.0, -1.0, 4.0, 0.0, -8.0, 8.0])
    for x in (*drawn, both_near):
        own = game.own_return(x, 1, 1.0)
        for u in itertools.product(range(5), repeat=3):
            assert reward_decomposition_error(game, x, u) == 0.0
            charges = round((own[u[0]] - game.joint_ego_reward(x, u)) / game.pair.collision_penalty)
            double_charges += charges == 2
    assert double_charges > 0


@fast(15)
@given(x=st.integers(-60, 20), v=st.sampled_from([0, 2, 4, 6, 8]), n=st.integers(1, 3),
       lam=st.sampled_from([1.0, 0.9, 0.5]))
def test_own_return_is_the_ego_part_of_the_pair_reward_along_sequences(x: int, v: int, n: int, lam: float) -> None:
    """V_own(s) equals the pair game's discounted R^1 along s, summed step by step, with the
    human where it is never charged (standing 59 m before the crossing)."""
    config = load_crossing(overrides={"solver": {"horizon": n}})
    game, x0 = make(config)
    state = x0.copy()
    state[0], state[2] = x / 2, float(v)
    state[4], state[5], state[7], state[8] = -59.0, 0.0, -52.0, 0.0
    own = game.own_return(state, n, lam).reshape(-1)
    for k, seq in enumerate(itertools.product(range(5), repeat=n)):
        row, total = game.pair_state(state, 1)[None, :], 0.0
        for tau, u in enumerate(seq):
            total += lam**tau * float(game.pair.reward(1, row, np.array([u]), np.array([2]))[0])
            row = game.pair.step(row, np.array([u]), np.array([2]))
        assert own[k] == pytest.approx(total, abs=1e-9)


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="initial.humans"):
        load_crossing(overrides=humans((-25.0, 8), (-28.0, 8)))
    with pytest.raises(ConfigError, match=r"initial.humans\[2\].speed"):
        load_crossing(overrides=humans((-25.0, 8), (-37.0, 9)))
    with pytest.raises(ConfigError, match=r"initial.humans\[1\].position"):
        load_crossing(overrides=humans((-70.0, 8)))
    with pytest.raises(ConfigError, match="initial.humans"):
        load_crossing(overrides=humans(*[(-10.0 - 10 * k, 8) for k in range(5)]))
    with pytest.raises(ConfigError, match="scenario"):
        load_crossing(overrides={"scenario": "intersection"})


# -- M = 1 is the two-player intersection ------------------------------------------------------
@pytest.mark.parametrize("terminal", [False, True])
def test_one_human_decides_as_the_two_player_intersection_bit_for_bit(terminal: bool) -> None:
    inter = load_scenario("intersection")
    config = load_crossing(overrides=humans((-25.0, 8)))
    game, x0 = make(config)
    assert np.array_equal(x0, inter.x0)
    theirs_models = LevelKModels(inter.game, inter.spec)
    ours_models = PairwiseModels(game, crossing_spec(config))
    rng = np.random.default_rng(11)
    starts = [inter.x0] + [sample_start(inter, rng) for _ in range(3)]
    options = SolverOptions(terminal=terminal)
    for x in starts:
        prior = np.array(inter.spec.prior)
        for b in (prior, np.array([0.9, 0.1])):
            theirs = decide(theirs_models, x, b, options=options)
            ours = decide_pairwise(ours_models, x, (b,), options=options).decision
            assert np.array_equal(ours.gamma, theirs.gamma)
            assert (ours.value, ours.safety, ours.upper_bound, ours.lower_bound, ours.feasible, ours.fallback) == \
                   (theirs.value, theirs.safety, theirs.upper_bound, theirs.lower_bound, theirs.feasible, theirs.fallback)


# -- the joint safety against Monte Carlo rollouts of the closed-loop predictions --------------
def rollout_safety(models: PairwiseModels, x: np.ndarray, beliefs, gamma: np.ndarray, n: int,
                   rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """P(safe w.r.t. every human at steps 1..N) and per human, by sampling: the ego's actions
    from gamma's rows, each human's level from its belief, then its action at every step from
    pi^{j,k}(x^0, x^j) of the state reached (closed loop), every step checked along its path."""
    game, spec = models.game, models.spec
    m, horizon = game.n_agents, spec.horizon
    ego = np.stack([rng.choice(gamma.shape[1], size=n, p=gamma[t] / gamma[t].sum()) for t in range(horizon)], axis=1)
    levels = np.stack([rng.choice(len(spec.levels), size=n, p=np.asarray(b) / np.sum(b)) for b in beliefs], axis=1)
    rows = np.repeat(np.asarray(x, dtype=np.float64)[None, :], n, axis=0)
    safe = np.ones((n, m), dtype=bool)
    for tau in range(horizon):
        acts = np.zeros((n, m), dtype=np.int64)
        for j in range(1, m + 1):
            pair_rows = np.hstack([rows[:, :3], rows[:, 3 * j: 3 * j + 3]])
            for li, k in enumerate(spec.levels):
                sel = np.flatnonzero(levels[:, j - 1] == li)
                if len(sel):
                    p = models.pair(j).policy(2, k, pair_rows[sel])
                    cum = np.cumsum(p / p.sum(axis=1, keepdims=True), axis=1)
                    acts[sel, j - 1] = np.minimum((rng.random(len(sel))[:, None] > cum).sum(axis=1), p.shape[1] - 1)
            safe[:, j - 1] &= game.pair.step_is_safe(pair_rows, ego[:, tau], acts[:, j - 1], tau)
        nxt = rows.copy()
        nxt[:, :3] = game.pair.player_step(1, rows[:, :3], ego[:, tau])
        for j in range(1, m + 1):
            nxt[:, 3 * j: 3 * j + 3] = game.pair.player_step(2, rows[:, 3 * j: 3 * j + 3], acts[:, j - 1])
        rows = nxt
    return float(safe.all(axis=1).mean()), safe.mean(axis=0)


@pytest.mark.parametrize("case", ["two", "three"])
def test_joint_safety_matches_monte_carlo_rollouts(case: str, request: pytest.FixtureRequest) -> None:
    _, game, x0, models = request.getfixturevalue(case)
    rng = np.random.default_rng(5)
    n = 4000
    near = x0.copy()
    near[0], near[4] = -15.0, -14.0  # closer to the crossing: human 1's behaviour matters more
    # every human near the crossing: each pair's risk matters, the joint safety is far from
    # their product of marginals and from the union bound
    all_near = np.array([-16.0, 0.0, 6.0, 0.0, -9.0, 6.0, 0.0, -17.0, 8.0, 0.0, -24.0, 8.0])[:game.state_dim]
    checked = 0
    for x in (x0, near, all_near):
        for beliefs in (tuple(np.array(p) for p in models.spec.priors),
                        tuple(np.array([0.8, 0.2]) if j % 2 else np.array([0.3, 0.7]) for j in range(game.n_agents))):
            d = decide_pairwise(models, x, beliefs)
            tables = pairwise_tables(models, x, beliefs)
            uniform = np.full_like(d.gamma, 1.0 / d.gamma.shape[1])
            for gamma, joint, per in ((d.gamma, d.safety, d.agent_safety),
                                      (uniform, multilinear(tables.safety, uniform),
                                       tuple(multilinear(g, uniform) for g in tables.agent_safety))):
                mc, mc_per = rollout_safety(models, x, beliefs, gamma, n, rng)
                for exact, est in ((joint, mc), *zip(per, mc_per)):
                    tol = 4.5 * np.sqrt(max(exact * (1 - exact), 1e-4) / n)
                    assert abs(est - exact) <= tol, (x, beliefs, exact, est)
                checked += joint < 0.999
                if x is all_near and gamma is uniform:  # the rollouts tell the exact G from the shortcuts
                    tol = 4.5 * np.sqrt(max(joint * (1 - joint), 1e-4) / n)
                    assert abs(mc - float(np.prod(per))) > tol  # product of the marginal safeties
                    assert abs(mc - multilinear(tables.union_bound, uniform)) > tol  # union bound
    assert checked > 0  # some case has a joint safety away from 1, where a wrong G would show


# -- the humans' rule and the outcome's count ---------------------------------------------------
def test_follow_action_keeps_to_the_drawn_bound_and_brakes_behind_a_slow_car(two) -> None:
    _, game, x0, _ = two
    acc = game.pair.cars[1].actions.accel_array
    x = x0.copy()
    x[4], x[5], x[7], x[8] = 0.0, 0.0, -8.0, 8.0  # human 1 standing, human 2 8 m behind at 8 m/s
    for drawn in range(5):
        assert follow_action(game, x, 1, drawn) == drawn  # nobody ahead of human 1
        u = follow_action(game, x, 2, drawn)
        assert acc[u] <= acc[drawn]
    assert acc[follow_action(game, x, 2, 4)] == acc.min()
    far = x0.copy()
    far[4], far[5], far[7], far[8] = 20.0, 4.0, -40.0, 4.0  # 60 m apart at 4 m/s (every action
    # available): the rule leaves every draw alone
    assert all(follow_action(game, far, 2, u) == u for u in range(5))


def test_human_human_violations_are_counted(two) -> None:
    _, game, x0, _ = two
    x = x0.copy()
    x[4], x[5], x[7], x[8] = -30.0, 0.0, -37.0, 8.0  # human 2 runs into the standing human 1
    x1 = game.step(x, (2, 2, 2))
    outcome = crossing_outcome(game, np.array([x, x1]), np.array([[2, 2, 2]]), rule_applied=0)
    assert outcome.human_collisions == ((0, 1, 2),)
    x[7] = -45.0  # 15 m behind: it ends the step 7 m short of human 1
    x1 = game.step(x, (2, 2, 2))
    assert crossing_outcome(game, np.array([x, x1]), np.array([[2, 2, 2]]), 0).n_human_collisions == 0


# -- the level mixes ---------------------------------------------------------------------------
def test_predicted_order() -> None:
    front_to_back = (-25.0, -37.0, -49.0)
    assert predicted_ego_first((1, 2, 2), front_to_back) == (True, True, True)
    assert predicted_ego_first((2, 1, 2), front_to_back) == (False, True, True)
    assert predicted_ego_first((2, 2, 1), front_to_back) == (False, False, True)
    assert predicted_ego_first((1, 2, 2), (-49.0, -37.0, -25.0)) == (True, False, False)  # human 3 in front


@pytest.mark.parametrize("claim", mix_claims(load_crossing()), ids=lambda c: "levels" + "".join(map(str, c.levels)))
def test_level_mixes_hold_on_the_default_start(claim, two) -> None:
    """The ego goes before the level-1 cars and after the level-2 cars (a level-2 car behind a
    level-1 car it goes before is passed too), safely, with no human-human violation (seed 0,
    the convention of the two-player cases)."""
    config, _, _, models = two
    holds, run = check_mix(config, claim, seed=0, models=models)
    assert holds, run.outcome
    assert run.outcome.n_human_collisions == 0


def test_seeded_starts_are_valid_and_too_many_humans_are_refused(three) -> None:
    from chmpc.scenarios.crossing import CrossingStarts

    _, game, _, _ = three
    rng = np.random.default_rng(2)
    dist = CrossingStarts()
    rows = [dist.sample(rng, game) for _ in range(50)]
    for x in rows:
        dist.check_on_road(game, x)
        ys = x[4::3]
        assert np.all(np.diff(-ys) >= game.separation) and all(game.ego_safe(x))
    assert np.array_equal(rows[0], CrossingStarts().sample(np.random.default_rng(2), game))
    four, _ = make(load_crossing(overrides=humans(*[(-10.0 - 10 * k, 8) for k in range(4)])))
    with pytest.raises(ConfigError, match="starts.crossing.spacing"):
        dist.sample(rng, four)
