"""The crossing with several human cars as a Gymnasium environment (:mod:`chmpc.gym.crossing`).

- it passes Gymnasium's own checker, with beliefs and frames, level-k and IDM humans;
- driven by the CH ego from the file's start it is the closed-loop run of the campaigns
  (:func:`chmpc.studies.crossing.run_mix`) step for step: states, joint actions, beliefs;
- the same seed and actions give the same episode; sampled starts and every state after lie
  in the observation space;
- bad input is refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from chmpc.core.errors import ConfigError  # noqa: E402
from chmpc.engine.multi import PairwiseModels  # noqa: E402
from chmpc.gym import CROSSING_ENV_ID, CrossingEnv  # noqa: E402
from chmpc.scenarios.crossing import crossing_spec  # noqa: E402
from chmpc.studies.crossing import run_mix  # noqa: E402
from chmpc.studies.crossing_egos import make_crossing_ego  # noqa: E402


@pytest.mark.parametrize("humans", [(1, 2), "2,idm", (2,)])
def test_gymnasiums_checker_passes(humans) -> None:  # noqa: ANN001
    env = gymnasium.make(CROSSING_ENV_ID, humans=humans, belief=True, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3
    assert info["belief"].shape == (len(env.unwrapped.kinds), 2)
    env.close()


@pytest.mark.parametrize("levels, seed", [((1, 2), 0), ((2, 2), 3), ((1, "idm"), 5)])
def test_driven_by_the_ch_ego_it_is_the_campaigns_closed_loop_run(levels, seed) -> None:  # noqa: ANN001
    env = CrossingEnv(humans=levels, start="default", belief=True, terminate_on_collision=False)
    run = run_mix(env.config, levels, seed, env.models)
    driver = make_crossing_ego("ch", env.models, env.kinds)
    obs, info = env.reset(seed=seed)
    states, actions, beliefs = [tuple(obs)], [], [tuple(map(tuple, info["belief"]))]
    done, t = False, 0
    while not done:
        d = driver.decide(obs, t)
        nxt, _, terminated, truncated, info = env.step(d.action)
        driver.observe(obs, d.action, nxt)
        states.append(tuple(nxt))
        actions.append((d.action, *info["human_actions"]))
        beliefs.append(tuple(map(tuple, info["belief"])))
        np.testing.assert_allclose(info["belief"], np.array(driver.beliefs), rtol=0, atol=1e-15)
        obs, done, t = nxt, terminated or truncated, t + 1
    assert states == list(run.states) and actions == list(run.actions) and len(actions) >= 3
    np.testing.assert_allclose(np.array(beliefs), np.array(run.beliefs), rtol=0, atol=1e-15)


def test_the_same_seed_and_actions_give_the_same_episode_inside_the_observation_space() -> None:
    env_a, env_b = CrossingEnv(humans=(1, 2, "idm")), CrossingEnv(humans=(1, 2, "idm"))
    rng = np.random.default_rng(0)
    for seed in range(4):
        (oa, ia), (ob, ib) = env_a.reset(seed=seed), env_b.reset(seed=seed)
        assert np.array_equal(oa, ob) and env_a.observation_space.contains(oa)
        done = False
        while not done:
            u = int(rng.choice(np.flatnonzero(ia["action_mask"])))
            oa, ra, ta, tra, ia = env_a.step(u)
            ob, rb, tb, trb, ib = env_b.step(u)
            assert np.array_equal(oa, ob) and ra == rb and (ta, tra) == (tb, trb)
            assert ia["human_actions"] == ib["human_actions"] and env_a.observation_space.contains(oa)
            done = ta or tra


def test_bad_input_is_refused_by_name() -> None:
    for kwargs, field in [({"humans": "1,x"}, "humans"), ({"humans": (1,) * 5}, "humans"), ({"humans": (True,)}, "humans"),
                          ({"start": "nowhere"}, "start"), ({"start": [0.0, 1.0]}, "start"),
                          ({"belief": 1}, "belief"), ({"render_mode": "human"}, "render_mode")]:
        with pytest.raises(ConfigError) as err:
            CrossingEnv(**kwargs)
        assert err.value.field == field, kwargs
    env = CrossingEnv(humans=(1, 2))
    with pytest.raises(ConfigError) as err:
        env.reset(seed=0, options={"where": 1})
    assert err.value.field == "options"
    env.reset(seed=0)
    with pytest.raises(ConfigError) as err:
        env.step(99)
    assert err.value.field == "action"
    other = PairwiseModels(CrossingEnv(humans=(1,)).game, crossing_spec(CrossingEnv(humans=(1,)).config))
    with pytest.raises(ConfigError) as err:
        CrossingEnv(humans=(1, 2), models=other)
    assert err.value.field == "models"
