"""The humans outside the model set that differ where it matters: IDM presets, the gap-accepting
driver, the level switcher, the noisy level-2 and the comfort-minded level-2; their names and
parameters; the study of how often they drive unlike every in-model level."""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import numpy as np
import pytest

from chmpc import ConfigError, LevelKHuman
from chmpc.engine.simulate import run_episode
from chmpc.eval import run_scenario
from chmpc.eval.difference import difference_study
from chmpc.eval.egos import make_ego
from chmpc.eval.episode import EpisodeRecord, ModelCache, simulate_record
from chmpc.eval.humans import (HUMAN_NAMES, NoisyLevelKHuman, SwitchingHuman, canonical_human,
                               human_true_level, human_variant, is_campaign_human, load_variant, make_human,
                               parse_human, parse_humans, progress_per_metre)
from chmpc.eval.idm import (IDM_AGGRESSIVE, IDM_DEFAULT, IDM_DEFENSIVE, IDMHuman, IDMParams, gap_human,
                            idm_acceleration)
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario

#: Merging: the ego 2 m ahead of the human, both at 8 m/s; level 1 brakes, level 2 accelerates
#: (each with probability 1 to three decimals), so one action tells the levels apart.
SPLIT = np.array([2.0, 1.8, 8.0, 0.0, 5.4, 8.0])


@pytest.fixture(scope="module")
def cache() -> ModelCache:
    return ModelCache()


def accel_of(sc, u: int) -> float:  # noqa: ANN001
    return float(sc.game.cars[1].actions.accelerations[u])


# -- the IDM presets ----------------------------------------------------------------------------
def equilibrium_gap(params, v: float, v0: float) -> float:  # noqa: ANN001
    """The gap at which the IDM holds speed v behind a leader at v (bisection on a_IDM = 0)."""
    lo, hi = 1e-6, 1e4
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if idm_acceleration(v, v0, params, mid, v) < 0.0 else (lo, mid)
    return hi


def test_aggressive_idm_accelerates_harder_and_follows_closer_than_default() -> None:
    sc = load_scenario("merging")
    default, aggressive, defensive = (IDMHuman(sc, p) for p in (IDM_DEFAULT, IDM_AGGRESSIVE, IDM_DEFENSIVE))
    free = np.array([0.0, 1.8, 4.0, 0.0, 5.4, 4.0])  # the ego in the other lane: a free road
    assert aggressive.acceleration(free) > default.acceleration(free) > defensive.acceleration(free) > 0.0
    behind = np.array([25.0, 5.4, 8.0, 0.0, 5.4, 8.0])  # following the ego at a 20 m gap, same speed
    assert aggressive.acceleration(behind) > default.acceleration(behind) > defensive.acceleration(behind)
    gaps = [equilibrium_gap(p, 8.0, 12.0) for p in (IDM_AGGRESSIVE, IDM_DEFAULT, IDM_DEFENSIVE)]
    assert gaps[0] < gaps[1] < gaps[2]
    # s_e = s*(v) / sqrt(1 - (v / v0)^4) at equal speeds: the closed form of the bisection
    s_e = (2.0 + 8.0 * 1.0) / math.sqrt(1.0 - (8.0 / 12.0) ** 4)
    assert gaps[0] == pytest.approx(s_e, rel=1e-9)
    # snapped to {-2, 0, 2}: the defensive driver holds its speed where the others speed up
    cruise = np.array([0.0, 1.8, 8.0, 0.0, 5.4, 8.0])
    assert [accel_of(sc, h.act(cruise, np.random.default_rng(0))) for h in (aggressive, default, defensive)] \
        == [2.0, 2.0, 0.0]


def test_idm_presets_accept_gaps_by_their_critical_headway_at_the_intersection() -> None:
    sc = load_scenario("intersection")  # conflict zone from 6 m before the crossing
    default, aggressive, defensive = (IDMHuman(sc, p) for p in (IDM_DEFAULT, IDM_AGGRESSIVE, IDM_DEFENSIVE))
    five_s = np.array([-6.0 - 5 * 5.0, 0.0, 5.0, 0.0, -25.0, 6.0])  # the ego reaches the zone in 5 s
    assert aggressive.acceleration(five_s) > 0.0 > default.acceleration(five_s)  # 4.1 s < 5 s < 6.5 s
    seven_s = np.array([-6.0 - 7 * 5.0, 0.0, 5.0, 0.0, -25.0, 6.0])  # in 7 s
    assert default.acceleration(seven_s) > 0.0 > defensive.acceleration(seven_s)  # 6.5 s < 7 s < 7.1 s


# -- the gap-accepting driver -------------------------------------------------------------------
def test_gap_human_yields_on_the_highway_exactly_when_the_ego_leads_by_its_critical_gap() -> None:
    sc = load_scenario("merging")
    gap, idm = gap_human(sc), IDMHuman(sc)
    rng = np.random.default_rng(0)
    ahead = np.array([3.0, 1.8, 8.0, 0.0, 5.4, 8.0])  # the ego 3 m ahead in the other lane
    assert accel_of(sc, gap.act(ahead, rng)) == -2.0 and accel_of(sc, idm.act(ahead, rng)) == 2.0
    for lead in (-3.0, 0.0):  # behind, or exactly beside: the human goes first
        state = np.array([lead, 1.8, 8.0, 0.0, 5.4, 8.0])
        assert gap.acceleration(state) == idm.acceleration(state) > 0.0
    patient = gap_human(sc, IDMParams(critical_gap=1.0))  # yields only to a lead > 8 m at 8 m/s
    assert patient.acceleration(np.array([6.0, 1.8, 8.0, 0.0, 5.4, 8.0])) > 0.0
    assert patient.acceleration(np.array([9.0, 1.8, 8.0, 0.0, 5.4, 8.0])) < 0.0
    overtaking = load_scenario("overtaking")  # the same rule when the ego cuts in ahead
    assert gap_human(overtaking).acceleration(np.array([4.0, 5.4, 10.0, 0.0, 1.8, 8.0])) < 0.0
    assert gap_human(overtaking).acceleration(np.array([-4.0, 5.4, 10.0, 0.0, 1.8, 8.0])) > 0.0


def test_gap_human_at_the_crossing_yields_to_the_first_to_arrive() -> None:
    sc = load_scenario("intersection")
    gap = gap_human(sc)
    ego_first = np.array([-16.0, 0.0, 8.0, 0.0, -26.0, 8.0])  # the ego 1.25 s from its zone, the human 2.5 s
    human_first = np.array([-26.0, 0.0, 8.0, 0.0, -16.0, 6.0])  # the human 1.7 s, the ego 2.5 s
    assert gap.acceleration(ego_first) < 0.0
    assert gap.acceleration(human_first) > 0.0
    assert IDMHuman(sc).acceleration(human_first) < 0.0  # the default IDM yields there (6.5 s)
    committed = np.array([-8.0, 0.0, 8.0, 0.0, -12.0, 8.0])  # 6 m to its zone, 8 m to stop: goes
    assert gap.acceleration(committed) >= 0.0
    through = np.array([7.0, 0.0, 8.0, 0.0, -26.0, 6.0])  # the ego has left its zone
    assert gap.acceleration(through) > 0.0
    stopped_ego = np.array([-20.0, 0.0, 0.0, 0.0, -26.0, 6.0])  # never arrives: the human goes
    assert gap.acceleration(stopped_ego) > 0.0


def test_gap_human_needs_the_scenarios_rule() -> None:
    bare = SimpleNamespace(name="plain", definition=SimpleNamespace(gap_leader=None))
    with pytest.raises(ConfigError, match="no critical-gap rule") as err:
        gap_human(bare)  # type: ignore[arg-type]
    assert err.value.field == "human"


# -- the level switcher -------------------------------------------------------------------------
def test_switcher_is_level_1_before_its_step_and_level_2_after(cache: ModelCache) -> None:
    sc, models = cache.get("merging")
    p1, p2 = (models.policy(2, k, SPLIT[None, :])[0] for k in (1, 2))
    assert np.argmax(p1) != np.argmax(p2) and p1.max() > 0.999 and p2.max() > 0.999
    for step in (1, 2, 4):
        human = SwitchingHuman(models, 1, 2, step)
        rng = np.random.default_rng(step)
        for t in range(6):
            twin = copy.deepcopy(rng)
            expected = LevelKHuman(models, 1 if t < step else 2).act(SPLIT, twin)
            assert human.act(SPLIT, rng) == expected
            assert rng.bit_generator.state == twin.bit_generator.state  # the same draws, no more
        assert [accel_of(sc, u) for u in (np.argmax(p1), np.argmax(p2))] == [-2.0, 2.0]
        human.reset()
        assert human.level_at(0) == 1 and human.level_at(step) == 2 and human.t == 0


def test_switcher_episode_is_level_1_until_the_switch(cache: ModelCache) -> None:
    """Closed loop, same seed: with the switch past the episode's end the switcher's episode is
    level 1's exactly, and a switcher reused for another episode is reset by the loop."""
    sc, models = cache.get("overtaking")
    rng_seed = 11
    runs = []
    switcher = SwitchingHuman(models, 1, 2, step=50)
    for human in (LevelKHuman(models, 1), switcher, switcher):
        runs.append(run_episode(sc.game, make_ego("ch", models, None), human, sc.x0, sc.steps,
                                np.random.default_rng(rng_seed), done=sc.done))
    assert runs[0].env_actions == runs[1].env_actions == runs[2].env_actions
    assert switcher.t == len(runs[2].env_actions)
    with pytest.raises(ConfigError) as err:
        SwitchingHuman(models, 1, 2, step=0)
    assert err.value.field == "human.step"


# -- the noisy level-2 --------------------------------------------------------------------------
def test_noisy_human_is_reproducible_and_its_noise_rate_is_epsilon(cache: ModelCache) -> None:
    sc, models = cache.get("merging")
    eps, n = 0.3, 4000
    runs = []
    for _ in range(2):
        human = NoisyLevelKHuman(models, 2, eps)
        rng = np.random.default_rng(2024)
        runs.append(([human.act(SPLIT, rng) for _ in range(n)], list(human.noise_steps)))
    assert runs[0] == runs[1]  # the same seed, the same actions and noise steps
    actions, noise_steps = runs[0]
    k = len(noise_steps)
    assert abs(k / n - eps) <= 4.0 * math.sqrt(eps * (1 - eps) / n)  # 4 binomial standard deviations
    # level 2 accelerates here with probability > 0.999: off its action only by the noise, which
    # picks among the three admissible actions uniformly (two of three leave level 2's action)
    off = sum(accel_of(sc, u) != 2.0 for u in actions)
    p_off = eps * 2 / 3
    assert abs(off / n - p_off) <= 4.0 * math.sqrt(p_off * (1 - p_off) / n) + 0.001
    assert all(accel_of(sc, actions[t]) == 2.0 for t in set(range(n)) - set(noise_steps))


def test_noisy_human_never_picks_a_masked_action(cache: ModelCache) -> None:
    sc, models = cache.get("merging")
    top = np.array([2.0, 1.8, 8.0, 0.0, 5.4, 12.0])  # the human at v_max: +2 is masked
    human = NoisyLevelKHuman(models, 2, 1.0)  # noise at every step
    rng = np.random.default_rng(5)
    seen = {accel_of(sc, human.act(top, rng)) for _ in range(300)}
    assert seen == {-2.0, 0.0} and len(human.noise_steps) == 300


def test_noisy_human_without_noise_is_level_2_draw_for_draw(cache: ModelCache) -> None:
    """epsilon = 0: the episode of level 2 on the same seed; epsilon > 0 draws its noise from a
    child stream, so the main stream (the start, the level-2 draws) is level 2's."""
    sc, models = cache.get("merging")
    x0 = np.asarray(sc.x0)
    level2 = run_episode(sc.game, make_ego("ch", models, 2), LevelKHuman(models, 2), x0, sc.steps,
                         np.random.default_rng(3), done=sc.done)
    quiet = run_episode(sc.game, make_ego("ch", models, None), NoisyLevelKHuman(models, 2, 0.0), x0, sc.steps,
                        np.random.default_rng(3), done=sc.done)
    assert quiet.env_actions == level2.env_actions and quiet.ego_actions == level2.ego_actions
    rng = np.random.default_rng(3)
    noisy = NoisyLevelKHuman(models, 2, 0.5)
    for _ in range(5):
        noisy.act(SPLIT, rng)
    twin = np.random.default_rng(3)
    for _ in range(5):
        LevelKHuman(models, 2).act(SPLIT, twin)
    assert rng.bit_generator.state == twin.bit_generator.state
    with pytest.raises(ConfigError) as err:
        NoisyLevelKHuman(models, 2, 1.5)
    assert err.value.field == "human.epsilon"


# -- the comfort-minded level-2 -----------------------------------------------------------------
@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_comfort_game_is_the_scenarios_reward_minus_the_comfort_term(scenario: str) -> None:
    base = load_scenario(scenario)
    comfort = load_variant(scenario, "comfort", base)
    w = comfort.game.human_comfort_weight
    assert w == 4.0 * progress_per_metre(base) == (32.0 if scenario == "overtaking" else 4.0)
    rng = np.random.default_rng(1)
    states = np.array([base.x0] * 64, dtype=np.float64)
    for i, car in enumerate(base.game.cars):  # random speeds within the bounds
        states[:, 3 * i + 2] = rng.integers(car.v_min, car.v_max + 1, size=64)
    u1 = rng.integers(0, base.game.n_actions[0], size=64)
    u2 = rng.integers(0, base.game.n_actions[1], size=64)
    v2 = states[:, 5]
    human = base.game.cars[1]
    a2 = np.clip(human.actions.accel_array[u2], (human.v_min - v2) / human.dt, (human.v_max - v2) / human.dt)
    np.testing.assert_array_equal(comfort.game.reward(1, states, u1, u2), base.game.reward(1, states, u1, u2))
    np.testing.assert_allclose(comfort.game.reward(2, states, u1, u2),
                               base.game.reward(2, states, u1, u2) - w * a2**2, rtol=0, atol=1e-9)


def test_comfort_human_holds_its_speed_where_level_2_accelerates(cache: ModelCache) -> None:
    sc, models = cache.get("merging")
    human = make_human("lk2-comfort", sc, models, source=cache)
    _, comfort_models = cache.get("merging", "comfort")
    for state in (np.asarray(sc.x0), SPLIT):
        p2 = models.policy(2, 2, state[None, :])[0]
        pc = comfort_models.policy(2, 2, state[None, :])[0]
        assert accel_of(sc, int(np.argmax(p2))) == 2.0 and accel_of(sc, int(np.argmax(pc))) == 0.0
        assert accel_of(sc, human.act(state, np.random.default_rng(0))) == 0.0
    light = load_variant("merging", human_variant("lk2-comfort:weight=1"))
    assert light.game.human_comfort_weight == 1.0


# -- names and parameters -----------------------------------------------------------------------
def test_names_with_parameters_are_parsed_validated_and_canonical() -> None:
    assert canonical_human("lk2-noisy:epsilon=0.2") == "lk2-noisy"  # the default: no parameter
    assert canonical_human(" gap : critical_gap = 1 ") == "gap:critical_gap=1.0"
    assert canonical_human("idm-aggressive:min_gap=3:time_headway=0.8") == \
        "idm-aggressive:time_headway=0.8:min_gap=3.0"  # field order
    assert parse_human("switch-1to2:step=3").params.step == 3
    assert parse_humans("1,gap,lk2-noisy:epsilon=0.5") == ("1", "gap", "lk2-noisy:epsilon=0.5")
    assert human_true_level("lk2-noisy:epsilon=0.5") is None and human_true_level("2") == 2
    assert human_variant("lk2-comfort:weight=1") == "comfort:weight=1.0" and human_variant("gap") == "default"
    assert is_campaign_human("gap:critical_gap=1.0") and not is_campaign_human("gap:critical_gap=1")
    for bad, field in (("lk2-noisy:epsilon=2", "human.epsilon"), ("lk2-noisy:eps=0.1", "human.eps"),
                       ("switch-1to2:step=0", "human.step"), ("switch-1to2:step=1.5", "human.step"),
                       ("idm:time_headway=-1", "human.time_headway"), ("gap:critical_gap=nan", "human.critical_gap"),
                       ("lk2-comfort:weight=0", "human.weight"), ("lk2-cold:x=1", "human"),
                       ("lk2-noisy:epsilon", "human"), ("robot", "human")):
        with pytest.raises(ConfigError) as err:
            parse_human(bad)
        assert err.value.field == field, bad
    with pytest.raises(ConfigError) as err:
        parse_humans("gap,gap:critical_gap=0")  # the same human twice
    assert err.value.field == "humans"


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_every_new_human_runs_a_recorded_episode(cache: ModelCache, scenario: str) -> None:
    for name in ("idm-aggressive", "idm-defensive", "gap", "switch-1to2", "lk2-noisy:epsilon=0.5", "lk2-comfort"):
        record, trace = simulate_record(scenario, "levelk-1", name, 0, 7, cache)
        assert record.human == name and len(trace.env_actions) == record.steps >= 1
        assert EpisodeRecord.from_row(record.to_row()) == record
    with pytest.raises(ConfigError):
        simulate_record(scenario, "ch", "gap:critical_gap=0", 0, 7, cache)  # not canonical


def test_run_scenario_takes_a_human_with_parameters() -> None:
    run = run_scenario("overtaking", ego="levelk-1", human="lk2-noisy:epsilon=1", seed=4)
    assert run.human == "lk2-noisy:epsilon=1.0" and run.record is not None
    assert run.stem == "overtaking-levelk-1-lk2-noisy-epsilon-1.0"
    assert set(HUMAN_NAMES) >= {"idm-aggressive", "idm-defensive", "gap", "switch-1to2", "lk2-noisy", "lk2-comfort"}


# -- the difference study -----------------------------------------------------------------------
def test_difference_study_counts_episodes_unlike_every_level(cache: ModelCache) -> None:
    humans = ("2", "lk2-noisy:epsilon=0", "gap", "lk2-noisy:epsilon=1")
    study = difference_study("overtaking", humans, episodes=4, ego="levelk-1", seed=3, cache=cache)
    assert study.references == (1, 2) and [r.human for r in study.rows] == ["2", "lk2-noisy:epsilon=0.0",
                                                                            "gap", "lk2-noisy:epsilon=1.0"]
    assert study.row("2").differs == 0 and study.row("2").same_as[1] == 4
    assert study.row("lk2-noisy:epsilon=0").differs == 0  # level 2, draw for draw
    # the reference: each episode run directly, compared by hand
    from chmpc.eval.campaign import episode_seeds
    seeds = episode_seeds(3, 4)
    for name in ("gap", "lk2-noisy:epsilon=1.0"):
        expected = contested = differs_contested = 0
        for i, s in enumerate(seeds):
            own = simulate_record("overtaking", "levelk-1", name, i, s, cache)[1].env_actions
            levels = [simulate_record("overtaking", "levelk-1", k, i, s, cache)[1].env_actions for k in ("1", "2")]
            expected += own not in levels
            contested += levels[0] != levels[1]
            differs_contested += levels[0] != levels[1] and own not in levels
        row = study.row(name)
        assert row.differs == expected and row.fraction.value == expected / 4
        assert (row.contested, row.differs_contested) == (contested, differs_contested)
    assert "differs from every level" in study.markdown()
    with pytest.raises(ConfigError) as err:
        difference_study("overtaking", ("gap",), episodes=0)
    assert err.value.field == "episodes"


# -- the command line ---------------------------------------------------------------------------
def test_cli_runs_a_human_with_parameters(tmp_path) -> None:  # noqa: ANN001
    from chmpc.core.trace import Trace
    from helpers import invoke

    result = invoke("run", "overtaking", "--ego", "levelk-1", "--human", "lk2-noisy:epsilon=1", "--seed", 4,
                    "--no-figures", "--out", tmp_path)
    assert result.exit_code == 0, result.stderr
    trace = Trace.load(tmp_path / "overtaking-levelk-1-lk2-noisy-epsilon-1.0.json")
    expected = run_scenario("overtaking", ego="levelk-1", human="lk2-noisy:epsilon=1", seed=4).trace
    assert trace.without_times() == expected.without_times()


@pytest.mark.parametrize("command, field", [
    (("run", "merging", "--human", "lk2-noisy:epsilon=2", "--no-figures"), "human.epsilon"),
    (("run", "merging", "--human", "switch-1to2:steps=2", "--no-figures"), "human.steps"),
    (("eval", "merging", "--egos", "ch", "--humans", "1,gap:critical_gap=-1", "--episodes", 1), "human.critical_gap"),
    (("eval", "merging", "--egos", "ch", "--humans", "1,idm-aggressive:delta=x", "--episodes", 1), "human.delta"),
    (("difference", "merging", "--humans", "lk2-comfort:weight=-1", "--episodes", 1), "human.weight"),
    (("difference", "merging", "--humans", "gap", "--episodes", 0), "episodes"),
    (("difference", "merging", "--humans", "gap", "--episodes", 1, "--ego", "oracle"), "ego"),
])
def test_cli_bad_human_parameters_are_one_line_and_exit_2(tmp_path, command, field) -> None:  # noqa: ANN001
    from helpers import assert_input_error, invoke

    assert_input_error(invoke(*command, *(("--out", tmp_path / "never") if command[0] != "difference" else ())),
                       field)
    assert not (tmp_path / "never").exists()


def test_cli_difference_prints_the_table() -> None:
    from helpers import invoke

    result = invoke("difference", "overtaking", "--humans", "gap,2", "--episodes", 2, "--ego", "levelk-1")
    assert result.exit_code == 0, result.stderr
    assert "| gap | 2 |" in result.stdout and "| 2 | 2 | 0.0 [0.0, 65.8] | 0 | 2 |" in result.stdout


def test_a_campaign_with_parameterized_humans_runs_and_resumes(tmp_path) -> None:  # noqa: ANN001
    from chmpc.eval.campaign import CampaignSpec, run_campaign

    spec = CampaignSpec(scenario="overtaking", egos=("levelk-1",), humans=("lk2-noisy:epsilon=0.50", "gap"),
                        episodes=2, out=tmp_path / "camp")
    assert spec.humans == ("lk2-noisy:epsilon=0.5", "gap")  # stored canonical
    first = run_campaign(spec)
    assert first.ran == 4 and {c.human for c in first.summary.cells} == {"lk2-noisy:epsilon=0.5", "gap"}
    again = run_campaign(spec)  # the rows read back from episodes.csv, names and all
    assert again.ran == 0 and again.resumed == 4
    assert [r.without_times() for r in again.records] == [r.without_times() for r in first.records]
