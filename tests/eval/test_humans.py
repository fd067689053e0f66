"""The campaigns' humans: names, level-k and variant humans, the Intelligent Driver Model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chmpc import ConfigError, LevelKHuman
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario
from chmpc.eval.episode import ModelCache, step_safety
from chmpc.scenarios.vehicle import braking_distance
from chmpc.eval.humans import (HUMAN_NAMES, IDMHuman, IDMParams, VariantLevelKHuman, 
                               check_compatible, human_true_level, human_variant, idm_acceleration,
                               load_variant, make_human, parse_humans, snap_action)


@pytest.fixture(scope="module")
def cache() -> ModelCache:
    return ModelCache()


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_every_human_is_constructible_for_every_scenario(cache: ModelCache, scenario: str) -> None:
    sc, models = cache.get(scenario)
    for name in HUMAN_NAMES:
        human = make_human(name, sc, models, source=cache)
        assert callable(human.act)
        if name in ("0", "1", "2", "3"):
            assert isinstance(human, LevelKHuman) and human.level == int(name) == human_true_level(name)
        else:
            assert human_true_level(name) is None and getattr(human, "level", None) is None
    idm = make_human("idm", sc, models)
    u = idm.act(np.asarray(sc.x0), np.random.default_rng(0))
    assert 0 <= u < sc.game.n_actions[1]


def test_variant_human_acts_from_its_own_models(cache: ModelCache) -> None:
    sc, models = cache.get("intersection")
    human = make_human("lk2-cold", sc, models, source=cache)
    assert isinstance(human, VariantLevelKHuman) and human.nominal_level == 2 and human.variant == "cold"
    cold_sc, cold_models = cache.get("intersection", "cold")
    assert cold_models is not models and cold_sc.spec.temperature == 0.25
    u = human.act(np.asarray(sc.x0), np.random.default_rng(0))
    assert 0 <= u < sc.game.n_actions[1]
    p_cold = cold_models.policy(2, 2, np.asarray(sc.x0)[None, :])[0]
    p_ego = models.policy(2, 2, np.asarray(sc.x0)[None, :])[0]
    assert not np.allclose(p_cold, p_ego)  # another model, not the ego's level-2
    assert human_variant("lk2-bold") == "bold" and human_variant("2") == "default"
    fresh = make_human("lk2-bold", sc, models)  # without a source: its own fresh models
    assert isinstance(fresh, VariantLevelKHuman)


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_variants_are_compatible_games(scenario: str) -> None:
    base = load_scenario(scenario)
    for variant in ("cold", "bold"):
        other = load_variant(scenario, variant, base)
        check_compatible(base, other)
        assert other.game.cars == base.game.cars and other.game.n_actions == base.game.n_actions
    bold = load_variant(scenario, "bold", base)
    assert bold.config.reward.collision_penalty == 0.5 * base.config.reward.collision_penalty
    faster = load_scenario(scenario, {"human": {"v_max": 9 if scenario != "merging" else 11}})
    with pytest.raises(ConfigError, match="not compatible"):
        check_compatible(base, faster)
    with pytest.raises(ConfigError, match="not compatible"):
        check_compatible(base, load_scenario("merging" if scenario != "merging" else "overtaking"))


def test_parse_humans() -> None:
    assert parse_humans("1,2,idm") == ("1", "2", "idm")
    assert parse_humans(",".join(HUMAN_NAMES)) == HUMAN_NAMES
    with pytest.raises(ConfigError, match="'4'") as err:
        parse_humans("1,4")
    assert err.value.field == "humans"
    with pytest.raises(ConfigError):
        human_true_level("robot")


# -- the Intelligent Driver Model ---------------------------------------------------------------
def test_idm_formula() -> None:
    p = IDMParams()
    assert idm_acceleration(0.0, 10.0, p) == pytest.approx(3.0)  # a (1 - 0)
    assert idm_acceleration(10.0, 10.0, p) == pytest.approx(0.0)  # at the desired speed
    # s* = 5 + 8 * 1.5 + 8 * 2 / (2 sqrt(15)); a = 3 (1 - 0.8^4 - (s* / 20)^2)
    s_star = 5.0 + 12.0 + 16.0 / (2.0 * math.sqrt(15.0))
    assert idm_acceleration(8.0, 10.0, p, gap=20.0, v_leader=6.0) == pytest.approx(
        3.0 * (1.0 - 0.8**4 - (s_star / 20.0) ** 2))
    assert idm_acceleration(8.0, 10.0, p, gap=0.0) == -math.inf
    with pytest.raises(ConfigError):
        IDMParams(time_headway=0.0)


def test_snap_respects_the_mask_and_picks_the_nearest() -> None:
    game = load_scenario("overtaking").game  # human A = (-2, 0, 2), speeds 0..10
    car = game.cars[1]
    acc = car.actions.accel_array
    assert acc[snap_action(car, 5.0, 1.4)] == 2.0
    assert acc[snap_action(car, 5.0, -0.7)] == 0.0
    assert acc[snap_action(car, 5.0, 1.0)] == 0.0  # a tie goes to the smaller acceleration
    assert acc[snap_action(car, 10.0, 3.0)] == 0.0  # +2 is masked at v_max
    assert acc[snap_action(car, 0.0, -math.inf)] == 0.0  # -2 is masked at standstill
    assert acc[snap_action(car, 1.0, -5.0)] == 0.0  # -2 would leave [0, 10]: masked
    assert acc[snap_action(car, 6.0, -math.inf)] == -2.0


def test_idm_follows_a_braking_leader_without_collision() -> None:
    """Overtaking game: the ego drives in the human's lane 20 m ahead and brakes to a stop;
    the IDM human (8 m/s, desired 10 m/s) follows without violating the pairwise safe set,
    every action admissible, and ends stopped behind it."""
    sc = load_scenario("overtaking")
    game = sc.game
    human = IDMHuman(sc)
    state = np.array([20.0, 1.8, 8.0, 0.0, 1.8, 8.0])
    states, u1s, u2s = [state], [], []
    rng = np.random.default_rng(0)
    ego_acc = game.cars[0].actions.accel_array
    for t in range(25):
        a1 = 0.0 if t < 3 else -2.0
        a1 = max(a1, -state[2])
        u1 = int(np.flatnonzero((ego_acc == a1) & ~game.cars[0].actions.change_array)[0])
        u2 = human.act(state, rng)
        v2 = state[5]
        a2 = game.cars[1].actions.accelerations[u2]
        assert game.cars[1].v_min <= v2 + a2 <= game.cars[1].v_max
        state = game.step(state[None, :], np.array([u1]), np.array([u2]))[0]
        states.append(state)
        u1s.append(u1)
        u2s.append(u2)
    pair_ok, _ = step_safety(game, np.array(states), u1s, u2s)
    assert pair_ok.all()
    assert state[5] == 0.0 and state[2] == 0.0 and state[0] - state[3] >= game.separation
    positions = np.array(states)[:, 3]
    assert np.all(np.diff(positions) >= 0.0) and float(positions[-1] / 0.5).is_integer()


def test_idm_free_road_and_lane_keeping() -> None:
    sc = load_scenario("merging")
    game = sc.game
    human = IDMHuman(sc)
    beside = np.array([0.0, 1.8, 8.0, 0.0, 5.4, 8.0])  # the ego in the other lane: free road
    assert human.acceleration(beside) == pytest.approx(3.0 * (1.0 - (8.0 / 12.0) ** 4))
    assert game.cars[1].actions.accelerations[human.act(beside, np.random.default_rng(0))] == 2.0
    ahead_in_lane = np.array([12.0, 5.4, 8.0, 0.0, 5.4, 8.0])
    assert human.acceleration(ahead_in_lane) < -2.0  # a 7 m gap at 8 m/s: brake


def test_idm_gap_acceptance_at_the_intersection() -> None:
    sc = load_scenario("intersection")  # separation 6 m, human A = (-4..4), v_max 8
    game = sc.game
    human = IDMHuman(sc)
    acc = game.cars[1].actions.accel_array
    rng = np.random.default_rng(0)
    approaching = np.array([-20.0, 0.0, 8.0, 0.0, -25.0, 8.0])  # the ego reaches the zone in 1.75 s
    assert acc[human.act(approaching, rng)] == -4.0
    cleared = np.array([7.0, 0.0, 8.0, 0.0, -25.0, 8.0])  # the ego is through: free road
    assert acc[human.act(cleared, rng)] == 0.0  # at its desired speed
    waiting = np.array([-8.0, 0.0, 0.0, 0.0, -25.0, 8.0])  # the ego stopped before the zone
    assert human.acceleration(waiting) == pytest.approx(0.0)
    committed = np.array([-20.0, 0.0, 8.0, 0.0, -10.0, 8.0])  # 4 m to the zone, 8 m to stop
    assert human.acceleration(committed) == pytest.approx(0.0)
    far = np.array([-70.0, 0.0, 8.0, 0.0, -25.0, 4.0])  # 8 s away: gap accepted
    assert human.acceleration(far) > 0.0
    assert braking_distance(8.0, 4.0, 1.0) == 8.0 and braking_distance(6.0, 4.0, 1.0) == 5.0


def test_idm_human_stops_before_the_conflict_zone() -> None:
    """The ego waits in its conflict zone; the IDM human stops short of it, safely."""
    sc = load_scenario("intersection")
    game = sc.game
    human = IDMHuman(sc)
    state = np.array([-3.0, 0.0, 0.0, 0.0, -30.0, 8.0])
    rng = np.random.default_rng(0)
    hold = int(np.flatnonzero(game.cars[0].actions.accel_array == 0.0)[0])
    for _ in range(12):
        u2 = human.act(state, rng)
        nxt = game.step(state[None, :], np.array([hold]), np.array([u2]))[0]
        assert step_safety(game, np.stack([state, nxt]), [hold], [u2])[0].all()
        state = nxt
    assert state[5] == 0.0 and state[4] <= -game.separation
