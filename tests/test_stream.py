"""The merge into a stream (issue 13, part 4): the driving MultiGame of the ego and M humans in the
target lane, its M = 1 case against the two-player merging engine, the decomposition with the
road bracket charged once per pair, the joint safety against Monte Carlo rollouts, the humans'
following rule, the outcome and the level mixes' predicted gap."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_input_error, assert_png, invoke, run_ok
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast
from test_crossing import rollout_safety

from chmpc.core.errors import ConfigError
from chmpc.core.multigame import reward_decomposition_error
from chmpc.engine.decision import SolverOptions, decide
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.multi import PairwiseModels, decide_pairwise, pairwise_tables
from chmpc.engine.solver.multilinear import multilinear
from chmpc.scenarios import load_scenario
from chmpc.scenarios.paired import leader
from chmpc.scenarios.starts import sample_start
from chmpc.scenarios.terminal import stopping_distances
from chmpc.scenarios.stream import (
    follow_action,
    load_stream,
    make,
    mix_claims,
    predicted_ahead,
    stream_outcome,
    stream_spec,
)
from chmpc.studies.crossing import check_mix, run_mix


def humans(*xs: float, speed: int = 8) -> dict:
    return {"initial": {"humans": [{"x": x, "lane": "left", "speed": speed} for x in xs]}}


@pytest.fixture(scope="module")
def two():
    config = load_stream()
    game, x0 = make(config)
    return config, game, x0, PairwiseModels(game, stream_spec(config))


def test_the_ego_reward_decomposes_exactly_with_the_road_charged_once_per_pair(two) -> None:
    """reward_decomposition_error is 0 on every joint action at states near and in the merge
    section, among them steps where the ego breaks the road bracket (right lane past x_end):
    charged with both pairs, C twice, as R^ego defines it."""
    _, game, x0, _ = two
    rng = np.random.default_rng(4)
    a = game.pair.n_actions
    states = [np.array([rng.integers(0, 400) / 4, rng.choice([1.8, 5.4]), rng.choice([6.0, 8.0, 10.0]),
                        rng.integers(0, 400) / 4, 5.4, rng.choice([6.0, 8.0]),
                        rng.integers(-40, 400) / 4, 5.4, rng.choice([6.0, 8.0])]) for _ in range(3)]
    road_broken = np.array([99.0, 1.8, 8.0, 40.0, 5.4, 8.0, 20.0, 5.4, 8.0])  # the lane ends under the ego
    double = 0
    for x in (*states, road_broken):
        own = game.own_return(x, 1, 1.0)
        for u in itertools.product(range(a[0]), range(a[1]), range(a[1])):
            assert reward_decomposition_error(game, x, u) == 0.0
            double += round((own[u[0]] - game.joint_ego_reward(x, u)) / game.pair.collision_penalty) == 2
    assert double > 0


@pytest.mark.parametrize("terminal", [False, True])
def test_one_human_decides_as_the_two_player_merge_bit_for_bit(terminal: bool) -> None:
    merging = load_scenario("merging")
    config = load_stream(overrides=humans(0.0))
    game, x0 = make(config)
    assert np.array_equal(x0, merging.x0)
    theirs = LevelKModels(merging.game, merging.spec)
    ours = PairwiseModels(game, stream_spec(config))
    rng = np.random.default_rng(8)
    options = SolverOptions(terminal=terminal)
    for x in [merging.x0] + [sample_start(merging, rng) for _ in range(2)]:
        for b in (np.array([0.5, 0.5]), np.array([0.2, 0.8])):
            t = decide(theirs, x, b, options=options)
            o = decide_pairwise(ours, x, (b,), options=options).decision
            assert np.array_equal(o.gamma, t.gamma)
            assert (o.value, o.safety, o.feasible, o.fallback) == (t.value, t.safety, t.feasible, t.fallback)


def test_joint_safety_matches_monte_carlo_rollouts(two) -> None:
    """P(safe with both humans, road bracket included, at every step) from the pairwise tables
    equals closed-loop rollouts of the predictions, and so does each human's."""
    _, game, _, models = two
    rng = np.random.default_rng(6)
    n = 4000
    near = np.array([14.0, 1.8, 10.0, 16.0, 5.4, 8.0, 4.0, 5.4, 8.0])  # entering the section between both cars
    checked = 0
    for beliefs in ((np.array([0.5, 0.5]),) * 2, (np.array([0.8, 0.2]), np.array([0.3, 0.7]))):
        tables = pairwise_tables(models, near, beliefs)
        d = decide_pairwise(models, near, beliefs)
        uniform = np.full_like(d.gamma, 1.0 / d.gamma.shape[1])
        for gamma in (d.gamma, uniform):
            joint = multilinear(tables.safety, gamma)
            per = tuple(multilinear(g, gamma) for g in tables.agent_safety)
            mc, mc_per = rollout_safety(models, near, beliefs, gamma, n, rng)
            for exact, est in ((joint, mc), *zip(per, mc_per)):
                assert abs(est - exact) <= 4.5 * np.sqrt(max(exact * (1 - exact), 1e-4) / n), (exact, est)
            checked += joint < 0.999
    assert checked > 0


def test_the_following_rule_keeps_a_car_behind_the_one_ahead(two) -> None:
    _, game, x0, _ = two
    acc = game.pair.cars[1].actions.accel_array
    x = x0.copy()
    x[3], x[5], x[6], x[8] = 30.0, 0.0, 20.0, 10.0  # human 1 standing, human 2 10 m behind at 10 m/s
    assert leader(game, x, 2) == 1 and leader(game, x, 1) is None
    assert all(follow_action(game, x, 1, u) == u for u in range(3))
    assert acc[follow_action(game, x, 2, 2)] == acc.min()
    x1 = game.step(x, (1, 1, 2))  # human 2 ignores the rule: it runs into human 1
    outcome = stream_outcome(game, np.array([x, x1]), np.array([[1, 1, 2]]), 0)
    assert outcome.human_collisions == ((0, 1, 2),)


def test_the_outcome_reads_the_merge_and_the_gap(two) -> None:
    _, game, x0, _ = two
    a = x0.copy()
    a[0], a[2], a[3], a[6] = 26.0, 10.0, 30.0, 8.0
    b = game.step(a, (5, 1, 1))  # accelerate and change lane into the gap between the humans
    outcome = stream_outcome(game, np.array([a, b]), np.array([[5, 1, 1]]), 0)
    assert outcome.merge_step == 1 and outcome.ahead == (False, True)
    assert outcome.inside_section and outcome.merged_inside


def test_the_predicted_gap() -> None:
    assert predicted_ahead((1, 2), (0.0, -12.0), 0.0, 8.0) == (True, True)
    assert predicted_ahead((2, 2), (0.0, -12.0), 0.0, 8.0) == (False, True)  # the second starts the gap behind
    assert predicted_ahead((2, 1), (4.0, -4.0), 0.0, 8.0) == (False, True)  # both alongside: one queue
    assert predicted_ahead((2, 2), (4.0, -4.0), 0.0, 8.0) == (False, False)
    assert predicted_ahead((1, 1), (20.0, 0.0), 0.0, 8.0) == (False, True)  # the first starts the gap ahead


@pytest.mark.parametrize("claim", mix_claims(load_stream()), ids=lambda c: "levels" + "".join(map(str, c.levels)))
def test_level_mixes_hold_on_the_default_start(claim, two) -> None:
    """The first human alongside the ego, the second 12 m behind: ahead of both when the first
    is level 1, between them when it is level 2, safely, inside the section (seed 0)."""
    config, _, _, models = two
    holds, run = check_mix(config, claim, seed=0, models=models)
    assert holds, run.outcome
    assert run.outcome.n_human_collisions == 0


def test_the_closed_loop_runs_the_other_egos_and_refuses_non_levels(two) -> None:
    config, _, _, models = two
    for ego in ("oracle", "level0", "maximin", "ch-terminal"):
        run = run_mix(config, (2, 1), seed=1, models=models, ego=ego)
        assert run.ego == ego and len(run.states) == len(run.actions) + 1
    with pytest.raises(ConfigError, match="levels"):
        run_mix(config, (1, "bold"), models=models)
    with pytest.raises(ConfigError, match="egos"):
        run_mix(config, (1, "idm"), models=models, ego="oracle")  # no level to know


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"initial.humans\[2\].lane"):
        load_stream(overrides={"initial": {"humans": [{"x": 0.0, "lane": "left", "speed": 8},
                                                      {"x": -12.0, "lane": "right", "speed": 8}]}})
    with pytest.raises(ConfigError, match="initial.humans"):
        load_stream(overrides=humans(0.0, -4.0))  # closer than the 8 m gap
    with pytest.raises(ConfigError, match=r"initial.humans\[2\].speed"):
        load_stream(overrides={"initial": {"humans": [{"x": 0.0, "lane": "left", "speed": 8},
                                                      {"x": -12.0, "lane": "left", "speed": 13}]}})
    with pytest.raises(ConfigError, match="scenario"):
        load_stream(overrides={"scenario": "merging"})


def test_stream_reproduce_says_whether_each_mix_holds_and_draws_each(tmp_path) -> None:
    out = tmp_path / "sr"
    text = run_ok("stream", "reproduce", "--out", out)
    assert "stream, M = 2 humans, the file's start, seed 0: 4 of 4 mixes hold" in text
    summary = json.loads((out / "summary.json").read_text())
    assert [r["holds"] for r in summary["mixes"]] == [True] * 4
    for r in summary["mixes"]:
        assert_png(Path(r["figure"]))
    assert_input_error(invoke("stream", "reproduce", "--config", tmp_path / "none.toml", "--out", tmp_path / "x"),
                       "config")
    bad = tmp_path / "bad.toml"
    bad.write_text(load_text().replace('{ x = -12.0, lane = "left"', '{ x = -12.0, lane = "right"'))
    assert_input_error(invoke("stream", "reproduce", "--config", bad, "--out", tmp_path / "y"), "initial.humans[2].lane")


def load_text() -> str:
    from chmpc.scenarios.stream import CONFIG_FILE

    return CONFIG_FILE.read_text()


# -- the starts and the campaign ------------------------------------------------------------------
@fast(30)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 4))
def test_drawn_starts_are_valid_and_lie_in_the_pair_support(seed: int, m: int) -> None:
    from chmpc.scenarios.stream import StreamStarts, config_with_cars

    game, _ = make(config_with_cars(load_stream(), m))
    starts = StreamStarts()
    assert starts.max_humans(game) == 4
    x = starts.sample(np.random.default_rng(seed), game)
    starts.check_on_road(game, x)
    assert np.all(np.diff(x[3::3]) <= -10.0)  # front to back, a spacing apart
    stop = stopping_distances(game.pair.cars[1])
    ends = [x[3 * j] + stop[float(x[3 * j + 2])] for j in range(1, m + 1)]
    assert all(b <= a - game.separation for a, b in zip(ends, ends[1:]))  # each can stop behind the one ahead
    for j in range(1, m + 1):
        assert (starts.pair_support(game, j) == game.pair_state(x, j)).all(axis=1).any()
    assert np.array_equal(x, starts.sample(np.random.default_rng(seed), game))


def test_a_stream_too_long_for_the_road_is_refused() -> None:
    from chmpc.scenarios.stream import StreamStarts, config_with_cars

    game, _ = make(config_with_cars(load_stream(), 4))
    with pytest.raises(ConfigError, match="starts.stream.spacing"):
        StreamStarts(spacing=(16.0, 20.0)).sample(np.random.default_rng(0), game)
    with pytest.raises(ConfigError, match="cars"):
        config_with_cars(load_stream(), 6)


def test_the_stream_campaign_is_deterministic_and_named(tmp_path) -> None:
    from chmpc.studies.crossing_campaign import CrossingCampaignSpec, campaign_head, resume_records, run_records

    spec = CrossingCampaignSpec(egos=("ch", "oracle"), humans="1,2", episodes=3, scenario="stream", out=tmp_path / "a")
    first, again = run_records(spec), run_records(spec)
    strip = [{k: v for k, v in r.to_dict().items() if k != "decision_times_ms"} for r in first]
    assert strip == [{k: v for k, v in r.to_dict().items() if k != "decision_times_ms"} for r in again]
    for r in first:
        assert r.success == (r.ego_cross_step is not None and not r.ego_collision)
        assert r.order_held == (r.ego_first == r.predicted)
    assert campaign_head(spec)["scenario"] == "stream" and "roads" not in campaign_head(spec)
    with pytest.raises(ConfigError, match="egos"):
        CrossingCampaignSpec(egos=("oracle",), humans="1,idm", episodes=1, scenario="stream", out=tmp_path)
    with pytest.raises(ConfigError, match="roads"):
        CrossingCampaignSpec(egos=("ch",), humans="1", episodes=1, scenario="stream", roads=("south",), out=tmp_path)
    with pytest.raises(ConfigError, match="scenario"):
        CrossingCampaignSpec(egos=("ch",), humans="1", episodes=1, scenario="roundabout", out=tmp_path)
    out = tmp_path / "run"
    run_ok("stream", "eval", "--egos", "ch", "--humans", "1,2", "--episodes", 2, "--out", out)
    crossing = CrossingCampaignSpec(egos=("ch",), humans="1,2", episodes=2, out=out)
    with pytest.raises(ConfigError, match="another campaign"):
        resume_records(crossing)
    assert_input_error(invoke("stream", "eval", "--egos", "oracle", "--humans", "1,idm", "--episodes", 1,
                              "--out", tmp_path / "b"), "egos")


def test_the_gif_frames_end_each_step_where_the_game_puts_every_car(two, tmp_path) -> None:
    from PIL import Image

    from chmpc.viz.stream import interpolated_rows, save_stream_gif

    config, game, _, models = two
    run = run_mix(config, (2, 1), seed=0, models=models)
    states = np.asarray(run.states)
    rows = interpolated_rows(states, game.pair.dt, 4, game.pair.lane_change_at)
    assert len(rows) == 4 * (len(states) - 1) + 1
    assert np.array_equal(rows[::4], states)  # every step's end is the game's state
    k = run.outcome.merge_step
    assert np.all(rows[4 * (k - 1) + 1: 4 * k, 1] == states[k - 1, 1])  # the lane changes at the step's end (1.0)
    path = save_stream_gif(run, game.pair.road, game.pair.dt, game.pair.lane_change_at, tmp_path / "m.gif")
    with Image.open(path) as gif:
        assert gif.n_frames == len(rows)


def test_the_stream_grid_holds_the_file_start_and_judges_each_mix(two) -> None:
    from chmpc.studies.crossing_robustness import StreamGrid, grid_markdown, run_crossing_grid

    config, game, x0, models = two
    starts = StreamGrid().starts(game)
    assert len(starts) == StreamGrid().n_starts == 9 and any(np.array_equal(s, x0) for s in starts)
    runs = run_crossing_grid(config, StreamGrid(offsets=(0.0,), speeds=(8,)), models=models, applies=True)
    assert len(runs) == 4 and all(r.holds and r.done for r in runs)  # the file's start: 4 of 4, as reproduce says
    assert "| 2-1 | 1 | 1/1 | 1/1 | 1/1 | 0 |" in grid_markdown(runs)
    with pytest.raises(ConfigError, match="start"):
        StreamGrid(offsets=(-50.0,)).starts(game)  # the second human behind the road's x_min


def test_an_idm_car_is_the_merges_idm_human_on_its_pair_state(two) -> None:
    """idm_action is the two-player merge's IDM human (chmpc.eval.idm.IDMHuman, the merging
    scenario's leader rule) on human j's pair state, then the following rule applies; CH keeps
    its belief over K for the IDM car and the paper's logic predicts nothing for the episode."""
    from chmpc.eval.idm import IDMHuman
    from chmpc.scenarios.stream import DEFINITION, idm_action

    config, game, x0, models = two
    merging = load_scenario("merging")
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = x0.copy()
        x[0], x[1], x[2] = rng.integers(0, 200) / 4, rng.choice([1.8, 5.4]), float(rng.choice([6, 8, 10]))
        x[3], x[5] = rng.integers(0, 200) / 4, float(rng.choice([6, 8, 10]))
        for j in (1, 2):
            assert idm_action(game, x, j) == IDMHuman(merging).act(game.pair_state(x, j), rng)
    run = run_mix(config, ("idm", 2), seed=0, models=models)
    assert run.beliefs[-1] and len(run.beliefs[-1]) == 2
    assert DEFINITION.predicted(game, ("idm", 2), x0) is None

