"""CHPolicy: inside the environment it is ``chmpc run``'s CH ego action for action; on continuous,
noisy observations it never raises and reports its projection error; bad arguments name the field."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from helpers import run_ok
from hypothesis import given
from hypothesis import strategies as st
from scenario_states import MODELS, SCENARIOS, lattice_states
from strategies import fast

from chmpc.core.errors import ConfigError
from chmpc.core.trace import Trace
from chmpc.engine.agent import AgentOptions
from chmpc.eval.run import run_scenario
from chmpc.gym import CHPolicy, ObservationNoise, ScenarioEnv
from chmpc.scenarios import PAPER_SCENARIOS


def drive(env: gymnasium.Env, policy: CHPolicy, seed: int, observe=lambda obs, rng: obs):  # noqa: ANN001
    """One episode of ``policy`` in ``env`` from reset(seed): the policy sees observe(obs, rng).
    Returns the states, the actions, the policy's steps, the env's last info and the rewards."""
    rng = np.random.default_rng(seed + 1)
    obs, info = env.reset(seed=seed)
    policy.reset(observe(obs, rng))
    states, actions, steps, rewards = [obs], [], [], []
    while True:
        actions.append(policy.act(observe(obs, rng)))
        steps.append(policy.last)
        obs, reward, terminated, truncated, info = env.step(actions[-1])
        states.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(states), actions, steps, info, rewards


def test_in_the_environment_it_is_chmpc_runs_ch_ego(tmp_path: Path) -> None:
    """``chmpc run intersection --human 2 --seed 3`` and the policy in the environment from the
    config's start and seed 3: the same states, actions and beliefs (fresh models each)."""
    run_ok("run", "intersection", "--human", "2", "--seed", 3, "--no-figures", "--out", tmp_path)
    trace = Trace.load(tmp_path / "intersection-level2.json")
    env = gymnasium.make("chmpc/Intersection-v0", human="2", start="default", belief=True)
    states, actions, steps, info, _ = drive(env, CHPolicy("intersection"), seed=3)
    assert tuple(actions) == trace.ego_actions and len(actions) >= 4
    np.testing.assert_array_equal(states, np.array(trace.states))
    np.testing.assert_allclose([s.belief for s in steps], trace.beliefs[:-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(info["belief"], trace.beliefs[-1], rtol=0, atol=1e-12)
    assert all(s.update is None or s.update.mode == "exact" for s in steps)
    assert all(s.projection.exact and s.projection.position_error == 0.0 for s in steps)


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("human, seed", [("1", 1), ("2", 2), ("idm", 4), ("switch-1to2", 5),
                                         ("lk2-noisy:epsilon=0.5", 6)])
def test_from_a_sampled_start_it_is_run_scenarios_ch_ego(name: str, human: str, seed: int) -> None:
    sc, models = SCENARIOS[name], MODELS[name]
    env = ScenarioEnv(sc, models=models, human=human, reward="paper", terminate_on_collision=False)
    states, actions, steps, info, rewards = drive(env, CHPolicy(sc, models=models), seed=seed)
    run = run_scenario(sc, ego="ch", human=human, start="sample", seed=seed, models=models)
    assert tuple(actions) == run.trace.ego_actions
    np.testing.assert_array_equal(states, np.array(run.trace.states))
    np.testing.assert_allclose([s.belief for s in steps], run.trace.beliefs[:-1], rtol=0, atol=1e-12)
    assert sum(rewards) == pytest.approx(run.record.cumulative_reward, abs=1e-9)
    assert info["task_done"] == (run.record.time_to_complete is not None)


def noisy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A simulator's reading: Gaussian noise, now and then a gross outlier, speeds past the bounds."""
    out = obs + rng.normal(0.0, [0.3, 0.2, 0.4, 0.3, 0.2, 0.4])
    if rng.random() < 0.3:
        out[rng.integers(0, 6)] += rng.choice([-8.0, 8.0])
    return out


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_on_noisy_observations_it_never_raises_and_reports_the_projection_error(name: str) -> None:
    sc, models = SCENARIOS[name], MODELS[name]
    env = ScenarioEnv(sc, models=models, human="1")
    policy = CHPolicy(sc, models=models)
    states, actions, steps, info, _ = drive(env, policy, seed=5, observe=noisy)
    for s in steps:
        np.testing.assert_array_equal(s.projection.error, np.abs(s.projection.observed - s.projection.state))
        assert s.projection.position_error > 0.0 and not s.projection.exact
        assert np.isclose(s.belief.sum(), 1.0) and np.all(s.belief >= 0.0)
        info_row = s.as_info()
        assert info_row["position_error"] == s.projection.position_error and info_row["t"] == s.t
    assert [s.update.mode for s in steps[1:]] == ["noisy"] * (len(steps) - 1)
    assert steps[0].update is None and len(actions) == len(states) - 1


@fast(6)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1),
       st.lists(st.lists(st.floats(-40.0, 40.0, allow_nan=False), min_size=6, max_size=6), min_size=1, max_size=3))
def test_any_finite_observations_give_actions(name: str, seed: int, offsets: list[list[float]]) -> None:
    """Observations anywhere near the road, far off the model's predictions: an action each step."""
    sc, models = SCENARIOS[name], MODELS[name]
    policy = CHPolicy(sc, models=models)
    x = lattice_states(name, seed, 0)[0]
    policy.reset(x)
    n1 = sc.game.n_actions[0]
    for obs in [x, *(x + np.array(o) for o in offsets)]:
        action = policy.act(obs)
        assert 0 <= action < n1 and np.isclose(policy.belief.sum(), 1.0)


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_a_memo_limit_changes_no_number(name: str) -> None:
    """On the same noisy episode, a policy whose models start afresh whenever they hold more
    than 50 states and one that keeps them all: the same actions, beliefs and decisions."""
    sc = SCENARIOS[name]
    runs = {}
    for limit in (None, 50):
        env = ScenarioEnv(sc, models=MODELS[name], human="2")
        policy = CHPolicy(sc, memo_limit=limit)
        rng = np.random.default_rng(8)
        obs, _ = env.reset(seed=7)
        policy.reset(noisy(obs, rng))
        steps, models, done = [], [], False
        while not done:
            action = policy.act(noisy(obs, rng))
            steps.append(policy.last)
            models.append(policy.models)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        runs[limit] = steps, len({id(m) for m in models}), max(m.graph.n_states for m in models)
    (kept, kept_models, kept_n), (bounded, n_models, n) = runs[None], runs[50]
    assert [s.action for s in kept] == [s.action for s in bounded] and len(kept) >= 2
    np.testing.assert_array_equal([s.belief for s in kept], [s.belief for s in bounded])
    np.testing.assert_array_equal([s.decision.value for s in kept], [s.decision.value for s in bounded])
    np.testing.assert_array_equal([s.decision.gamma for s in kept], [s.decision.gamma for s in bounded])
    assert kept_models == 1 and n_models == len(bounded)  # fresh models before every decision but the first
    assert kept_n > n


def test_warm_up_loads_once_per_kind_of_game() -> None:
    sc = SCENARIOS["overtaking"]
    first = CHPolicy(sc, models=MODELS["overtaking"])
    assert first.warm_up_seconds >= 0.0
    assert CHPolicy(sc, models=MODELS["overtaking"]).warm_up_seconds == 0.0
    assert CHPolicy(sc, models=MODELS["overtaking"], warm_up=False).warm_up_seconds == 0.0


def test_the_robust_floor_and_the_levels_are_the_agents() -> None:
    sc, models = SCENARIOS["merging"], MODELS["merging"]
    policy = CHPolicy(sc, models=models, options=AgentOptions(likelihood_floor=0.05), levels=(1, 2))
    policy.reset(sc.x0)
    policy.act(sc.x0)
    y = sc.game.step(sc.x0[None], np.array([policy.last.action]), np.array([0]))[0] + 0.1
    policy.act(y)
    assert policy.last.update.mode == "noisy" and policy.last.update.likelihoods.min() >= 0.05
    assert policy.levels == (1, 2)
    actions = sc.game.cars[0].actions
    assert [policy.command(u) for u in range(actions.n)] == list(zip(actions.accelerations, actions.lane_change))
    assert policy.command(np.int64(3)) == (0.0, True)  # merging: a in (-2, 0, 2) x {keep, change}
    with pytest.raises(ConfigError) as err:
        policy.command(actions.n)
    assert err.value.field == "action"


def test_bad_arguments_name_the_field() -> None:
    sc, models = SCENARIOS["intersection"], MODELS["intersection"]
    for kwargs, field in (({"scenario": "nope"}, "scenario"), ({"scenario": sc, "models": MODELS["merging"]}, "models"),
                          ({"scenario": "intersection", "models": models}, "models"),
                          ({"scenario": sc, "overrides": "x"}, "overrides"),
                          ({"scenario": sc, "models": models, "memo_limit": 10}, "memo_limit"),
                          ({"scenario": sc, "memo_limit": 0}, "memo_limit"),
                          ({"scenario": sc, "memo_limit": 2.5}, "memo_limit")):
        with pytest.raises(ConfigError) as err:
            CHPolicy(**kwargs)
        assert err.value.field == field
    with pytest.raises(TypeError, match="AgentOptions"):
        CHPolicy(sc, models=models, options={"act": "argmax"})
    with pytest.raises(TypeError, match="ObservationNoise"):
        CHPolicy(sc, models=models, noise=0.5)
    policy = CHPolicy(sc, models=models, noise=ObservationNoise(1.0, 1.0))
    with pytest.raises(RuntimeError, match="reset"):
        policy.act(sc.x0)
    for obs in ([1.0, 2.0], [np.inf] * 6, "x"):
        with pytest.raises(ConfigError) as err:
            policy.reset(obs)
        assert err.value.field == "obs"


def test_the_policy_imports_without_gymnasium() -> None:
    """Only the environments need gymnasium; asking for one without it says what to install."""
    code = ("import sys; sys.modules['gymnasium'] = None\n"
            "import chmpc.gym\n"
            "assert not chmpc.gym.HAVE_GYMNASIUM and chmpc.gym.CHPolicy\n"
            "try:\n    chmpc.gym.ScenarioEnv\nexcept ImportError as err:\n    print(err)\n")
    src = Path(__file__).resolve().parents[2] / "src"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**os.environ, "PYTHONPATH": str(src)})
    assert "pip install 'chmpc[gym]'" in done.stdout
