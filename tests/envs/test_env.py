"""The Gymnasium environments: registered ids, Gymnasium's own checker, determinism, starts,
rewards, termination and truncation, info, frames, and bad arguments."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scenario_states import MODELS, SCENARIOS

import chmpc.gym
from chmpc.core.errors import ConfigError
from chmpc.gym import ENV_IDS, ScenarioEnv, env_id
from chmpc.scenarios import PAPER_SCENARIOS, scenario_names
from chmpc.scenarios.starts import sample_start
from chmpc.viz import drawer_for
from chmpc.viz.frame import FRAME_SIZES
from chmpc.viz.scene import EGO_COLOR, HUMAN_COLOR


def shared(name: str, **kwargs) -> ScenarioEnv:
    """The environment of a paper scenario on the tests' shared models."""
    return ScenarioEnv(SCENARIOS[name], models=MODELS[name], **kwargs)


def run(env: ScenarioEnv, actions, seed: int, options: dict | None = None) -> list[tuple]:
    """(obs, reward, terminated, truncated, info, action) of every step (the first from reset,
    with reward 0 and action None), from reset(seed), with actions(info, rng) choosing each action."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info, None)]
    while True:
        action = actions(out[-1][4], rng)
        out.append((*env.step(action), action))
        if out[-1][2] or out[-1][3]:
            return out


def random_available(info: dict, rng: np.random.Generator) -> int:
    return int(rng.choice(np.flatnonzero(info["action_mask"])))


# -- registration and Gymnasium's checker ---------------------------------------------------
def test_one_id_per_registered_scenario() -> None:
    assert ENV_IDS == tuple(env_id(n) for n in scenario_names())
    assert ENV_IDS[:3] == ("chmpc/Intersection-v0", "chmpc/Overtaking-v0", "chmpc/Merging-v0")
    for name, gid in zip(PAPER_SCENARIOS, ENV_IDS):
        assert gymnasium.spec(gid).kwargs == {"scenario": name}
    assert chmpc.gym.register_envs() == ENV_IDS  # registering again changes nothing
    with pytest.raises(ConfigError, match="unknown scenario"):
        env_id("nope")


@pytest.mark.parametrize("gid", ENV_IDS)
def test_gymnasiums_checker_passes_without_a_warning(gid: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make(gid).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_gymnasiums_checker_passes_with_another_human_and_the_belief() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make("chmpc/Intersection-v0", human="idm", belief=True, reward="paper").unwrapped)
    assert [str(w.message) for w in caught] == []


# -- determinism and starts -----------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_the_same_seed_and_actions_give_the_same_episode(name: str) -> None:
    first = run(gymnasium.make(env_id(name), human="1"), random_available, seed=11)
    second = run(gymnasium.make(env_id(name), human="1"), random_available, seed=11)
    assert len(first) == len(second)
    for a, b in zip(first, second):
        assert gymnasium.utils.env_checker.data_equivalence(a, b, exact=True)
    starts = {tuple(run(shared(name), lambda i, r: 0, seed=s)[0][0]) for s in range(6)}
    assert len(starts) > 1  # other seeds, other starts


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_reset_draws_from_the_campaign_distribution_or_takes_a_start(name: str) -> None:
    sc, env = SCENARIOS[name], shared(name)
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, sample_start(sc, np.random.default_rng(seed)))
        assert obs in env.observation_space and obs.dtype == np.float64
    obs, _ = env.reset(options={"start": "default"})
    np.testing.assert_array_equal(obs, sc.x0)
    row = sample_start(sc, np.random.default_rng(7))
    np.testing.assert_array_equal(shared(name, start=row).reset(seed=0)[0], row)
    np.testing.assert_array_equal(env.reset(options={"start": row})[0], row)


# -- rewards, termination, truncation, info --------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_rewards_and_info_are_the_games_own(name: str) -> None:
    sc = SCENARIOS[name]
    game = sc.game
    steps = {kind: run(shared(name, reward=kind), random_available, seed=3) for kind in ("model", "paper")}
    assert [s[0].tolist() for s in steps["model"]] == [s[0].tolist() for s in steps["paper"]]
    states = np.array([s[0] for s in steps["model"]])
    ego = [s[5] for s in steps["model"][1:]]
    human = [s[4]["human_action"] for s in steps["model"][1:]]
    for t, (model, paper) in enumerate(zip(steps["model"][1:], steps["paper"][1:])):
        obs, r_model, terminated, truncated, info, u = model
        x, u1, u2 = states[t][None], np.array([u]), np.array([info["human_action"]])
        np.testing.assert_array_equal(obs, game.step(x, u1, u2)[0])
        assert r_model == game.reward(1, x, u1, u2)[0]
        assert paper[1] == game.progress(1, obs[None, 0], obs[None, 1])[0]
        pair, road = game.step_safe_parts(x, u1, u2)
        assert (info["collision"], info["safe"]) == (not pair[0], bool(pair[0] and road[0]))
        np.testing.assert_array_equal(info["action_mask"], game.available_actions(1, obs[None])[0].astype(np.int8))
        assert info["t"] == t + 1 and not info["masked_action"]
        done_at = sc.completed_at(states[: t + 2], ego[: t + 1], human[: t + 1])
        assert info["task_done"] == (done_at is not None)
        assert terminated == (sc.done(obs) or info["collision"])
        assert truncated == (not terminated and t + 1 == sc.steps)


def test_a_collision_ends_the_episode_unless_asked_to_drive_on() -> None:
    full_throttle = lambda info, rng: int(np.flatnonzero(info["action_mask"])[-1])  # noqa: E731
    stopped = run(shared("intersection", human="0", start="default"), full_throttle, seed=0)
    *_, (obs, _, terminated, truncated, info, _) = stopped
    assert terminated and not truncated and info["collision"] and not SCENARIOS["intersection"].done(obs)
    on = run(shared("intersection", human="0", start="default", terminate_on_collision=False), full_throttle, seed=0)
    assert len(on) > len(stopped)
    assert [s[0].tolist() for s in on[: len(stopped)]] == [s[0].tolist() for s in stopped]


def test_an_episode_is_truncated_after_the_configured_steps() -> None:
    env = shared("overtaking", human="2")
    brake = env.game.cars[0].actions.accelerations.index(min(env.game.cars[0].actions.accelerations))
    steps = run(env, lambda info, rng: brake, seed=0)
    *_, (obs, _, terminated, truncated, info, _) = steps
    assert truncated and not terminated and info["t"] == SCENARIOS["overtaking"].steps == len(steps) - 1
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(brake)


def test_a_masked_action_is_applied_as_its_equivalent_and_flagged() -> None:
    env = shared("merging", human="2", start="default")
    sc = SCENARIOS["merging"]
    car = sc.game.cars[0]
    x = sc.x0.copy()
    x[2] = car.v_max  # at top speed the strongest acceleration is masked
    env.reset(seed=0, options={"start": x})
    u = car.actions.accelerations.index(max(car.actions.accelerations))
    obs, reward, *_, info = env.step(u)
    assert info["masked_action"] and obs[2] == car.v_max
    assert reward <= sc.game.progress(1, obs[None, 0], obs[None, 1])[0] - sc.config.reward.mask_penalty


# -- frames ---------------------------------------------------------------------------------
def colour_pixels(frame: np.ndarray, hex_colour: str) -> int:
    rgb = np.array([int(hex_colour[i: i + 2], 16) for i in (1, 3, 5)])
    return int(np.count_nonzero(np.abs(frame.astype(int) - rgb).max(axis=2) <= 8))


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_frames_show_both_cars_at_one_size(name: str) -> None:
    env = shared(name, render_mode="rgb_array")
    obs, info = env.reset(seed=2)
    width, height = FRAME_SIZES[drawer_for(SCENARIOS[name]).layout]
    actions = env.game.cars[0].actions
    coast = next(u for u in range(actions.n) if actions.accelerations[u] == 0 and not actions.lane_change[u])
    frames = [env.render()]
    for _ in range(2):
        env.step(coast)
        frames.append(env.render())
    for frame in frames:
        assert frame.dtype == np.uint8 and frame.shape == (height, width, 3)
        assert colour_pixels(frame, EGO_COLOR) > 50 and colour_pixels(frame, HUMAN_COLOR) > 50
    assert not np.array_equal(frames[0], frames[-1])  # the cars moved
    assert shared(name).render() is None  # no render mode, no frame


# -- bad arguments --------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, field", [
    ({"scenario": "nope"}, "scenario"), ({"scenario": 3}, "scenario"), ({"human": "robot"}, "human"),
    ({"human": -1}, "human"), ({"start": "anywhere"}, "start"), ({"start": [0.0, 1.0]}, "start"),
    ({"start": [-25.0, 0.0, 7.0, 0.0, -25.0, 8.0]}, "start.ego.speed"), ({"reward": "fun"}, "reward"),
    ({"render_mode": "human"}, "render_mode"), ({"belief": "yes"}, "belief"),
    ({"terminate_on_collision": 1}, "terminate_on_collision"), ({"overrides": [1]}, "overrides"),
    ({"overrides": {"solver": {"horizon": 0}}}, "solver.horizon"), ({"models": "m"}, "models"),
    ({"frame_size": (10, 200)}, "frame_size"), ({"frame_size": [640, 480]}, "frame_size"),
])
def test_bad_arguments_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        ScenarioEnv(**{"scenario": "intersection", **kwargs})
    assert err.value.field == field


def test_models_of_another_game_are_refused() -> None:
    with pytest.raises(ConfigError, match="LevelKModels") as err:
        ScenarioEnv("merging", models=MODELS["merging"])  # a name loads a new game
    assert err.value.field == "models"


@pytest.mark.parametrize("action", [6, -1, 1.5, "0", True, np.array([1, 2])])
def test_a_bad_action_or_reset_option_names_the_field(action: object) -> None:
    env = shared("merging")
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ConfigError) as err:
        env.step(action)
    assert err.value.field == "action"
    for options in ({"begin": "sample"}, ["start"], {"start": "somewhere"}):
        with pytest.raises(ConfigError) as err:
            env.reset(options=options)
        assert err.value.field in ("options", "start")


def test_a_human_that_counts_steps_starts_again_at_every_reset() -> None:
    """The switching and noisy humans keep state across steps: two episodes of one environment
    from the same seed are the same episode, and a bad parameter names its field."""
    for human in ("switch-1to2", "lk2-noisy:epsilon=0.5"):
        env = shared("overtaking", human=human)
        first = run(env, random_available, seed=9)
        second = run(env, random_available, seed=9)
        assert [s[4]["human_action"] for s in first] == [s[4]["human_action"] for s in second]
        np.testing.assert_array_equal([s[0] for s in first], [s[0] for s in second])
    assert shared("overtaking", human="lk2-noisy:epsilon=0.50").human_name == "lk2-noisy:epsilon=0.5"
    with pytest.raises(ConfigError) as err:
        shared("overtaking", human="lk2-noisy:epsilon=2")
    assert err.value.field == "human.epsilon"
