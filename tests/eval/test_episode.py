"""Campaign episodes: start distributions, metrics on hand-made traces, run_record, rows."""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from chmpc import ConfigError
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario
from chmpc.eval.egos import UndefinedEgoError
from chmpc.eval.campaign import episode_seeds
from chmpc.eval.episode import (ROW_COLUMNS, EpisodeRecord, ModelCache, completion_step, masked_actions,
                                pair_defined, paper_return, record_from_trace, run_record, simulate_record,
                                step_safety)
from chmpc.scenarios import get_definition
from chmpc.scenarios.intersection import IntersectionStarts
from chmpc.scenarios.overtaking import OvertakingStarts
from chmpc.scenarios.starts import check_start, sample_start
from chmpc.core.trace import StepDecision, Trace


@pytest.fixture(scope="module")
def cache() -> ModelCache:
    return ModelCache()


# -- starts -----------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_starts_are_valid_for_200_draws(scenario: str) -> None:
    sc = load_scenario(scenario)
    game = sc.game
    rng = np.random.default_rng(2024)
    draws = np.array([sample_start(sc, rng) for _ in range(200)])
    along = draws[:, [0, 4]] if scenario == "intersection" else draws[:, [0, 3]]
    assert np.all(np.mod(along, 0.5) == 0.0)  # the 0.5 m lattice, exactly
    for i, car in enumerate(game.cars):
        v = draws[:, 3 * i + 2]
        assert np.all(v == np.round(v)) and np.all((v >= car.v_min) & (v <= car.v_max))
    assert game.is_safe(draws, 0).all()
    assert game.pair_safe(draws[:, 0], draws[:, 1], draws[:, 3], draws[:, 4]).all()
    assert not any(sc.done(s) for s in draws)
    if scenario == "intersection":
        assert np.all(draws[:, [1, 3]] == 0.0) and np.all(np.abs(draws[:, [0, 4]]) <= game.road.approach)
    else:
        hw = game.highway
        assert np.all((draws[:, [0, 3]] >= hw.x_min) & (draws[:, [0, 3]] <= hw.x_max))
        assert np.all(draws[:, 4] == sc.x0[4]) and np.all(draws[:, 1] == sc.x0[1])
    assert len({tuple(s) for s in draws}) > 50  # a distribution, not a point
    again = np.array([sample_start(sc, np.random.default_rng(2024)) for _ in range(3)])
    assert np.array_equal(again[0], draws[0]) and np.array_equal(again[1], draws[0])


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_the_default_start_is_in_the_distribution(scenario: str) -> None:
    x0 = load_scenario(scenario).x0
    d = get_definition(scenario).starts
    if scenario == "intersection":
        assert d.ego_distance[0] <= -x0[0] <= d.ego_distance[1]
        assert d.human_offset[0] <= x0[0] - x0[4] <= d.human_offset[1]
    elif scenario == "overtaking":
        assert d.gap[0] <= x0[3] - x0[0] <= d.gap[1]
    else:
        assert d.ego_x[0] <= x0[0] <= d.ego_x[1] and d.human_offset[0] <= x0[3] - x0[0] <= d.human_offset[1]
    assert d.ego_speed[0] <= x0[2] <= d.ego_speed[1] and d.human_speed[0] <= x0[5] <= d.human_speed[1]
    assert scenario in d.describe()


def test_start_validation() -> None:
    with pytest.raises(ConfigError, match="ego_distance"):
        IntersectionStarts(ego_distance=(30.0, 20.0))
    with pytest.raises(ConfigError, match="grid"):
        OvertakingStarts(gap=(2.25, 12.0))
    with pytest.raises(ConfigError, match="integers"):
        OvertakingStarts(ego_speed=(9.5, 12))  # type: ignore[arg-type]
    sc = load_scenario("intersection")
    with pytest.raises(ConfigError, match="safe set"):
        check_start(sc, np.array([-2.0, 0.0, 8.0, 0.0, -2.0, 8.0]))
    with pytest.raises(ConfigError, match="lattice"):
        check_start(sc, np.array([-20.25, 0.0, 8.0, 0.0, -20.0, 8.0]))
    with pytest.raises(ConfigError, match="speed"):
        check_start(sc, np.array([-20.0, 0.0, 9.0, 0.0, -20.0, 8.0]))
    with pytest.raises(ConfigError, match="over"):  # both already through
        check_start(sc, np.array([10.0, 0.0, 8.0, 0.0, 10.0, 8.0]))
    with pytest.raises(ConfigError):
        sample_start(sc, np.random.default_rng(0), distribution=get_definition("merging").starts)


# -- metrics on hand-made traces ----------------------------------------------------------------
def _trace(game, x0, ego_actions, env_actions, beliefs=None, levels=(1, 2)) -> Trace:
    states = [np.asarray(x0, dtype=np.float64)]
    for u1, u2 in zip(ego_actions, env_actions):
        states.append(game.step(states[-1][None, :], np.array([u1]), np.array([u2]))[0])
    n = len(ego_actions)
    beliefs = beliefs or [(0.5, 0.5)] * (n + 1)
    decision = StepDecision(gamma=((1.0,),), value=None, safety=None, upper_bound=None, feasible=None)
    return Trace(levels=levels, true_level=None, seed=0, states=tuple(tuple(s.tolist()) for s in states),
                 ego_actions=tuple(ego_actions), env_actions=tuple(env_actions),
                 beliefs=tuple(tuple(b) for b in beliefs), decisions=(decision,) * n,
                 decision_times=(0.001,) * n)


def _action(car, a: float, change: bool = False) -> int:
    acts = car.actions
    return int(np.flatnonzero((acts.accel_array == a) & (acts.change_array == change))[0])


def test_metrics_detect_a_collision_at_the_intersection() -> None:
    """Both cars 16 m out at 8 m/s, neither brakes: step 0 safe, steps 1 and 2 not."""
    sc = load_scenario("intersection")
    game = sc.game
    keep1, keep2 = _action(game.cars[0], 0.0), _action(game.cars[1], 0.0)
    trace = _trace(game, [-16.0, 0.0, 8.0, 0.0, -16.0, 8.0], [keep1] * 3, [keep2] * 3)
    pair_ok, omega_ok = step_safety(game, trace.states, trace.ego_actions, trace.env_actions)
    assert pair_ok.tolist() == [True, False, False] and omega_ok.tolist() == [True, False, False]
    rec = record_from_trace(sc, "ch", "2", 4, 99, trace, learns=True)
    assert rec.collision and rec.violation_rate == pytest.approx(2 / 3) and rec.steps == 3
    assert rec.time_to_complete == 3 and not rec.success  # crossed (x = 8 >= 6), but collided
    assert rec.cumulative_reward == -8.0 + 0.0 + 8.0  # R^1 = s^{1,x} at x_1..x_3
    assert rec.decision_times_ms == (1.0, 1.0, 1.0) and rec.episode == 4 and rec.seed == 99
    assert rec.infeasible_decisions == 0 and rec.masked_actions == 0  # decisions that do not say


def test_infeasible_decisions_and_masked_actions_are_counted() -> None:
    """At the top speed 8 m/s accelerating is masked: +2 applied there is counted, as are the
    decisions that say they found no feasible rule."""
    sc = load_scenario("intersection")
    game = sc.game
    up, keep, hold = _action(game.cars[0], 2.0), _action(game.cars[0], 0.0), _action(game.cars[1], 0.0)
    plain = _trace(game, [-40.0, 0.0, 8.0, 0.0, -40.0, 6.0], [keep, up, up, keep], [hold] * 4)
    said = [StepDecision(gamma=((1.0,),), value=0.0, safety=s, upper_bound=None, feasible=f)
            for s, f in ((1.0, True), (0.2, False), (0.0, False), (None, None))]
    trace = replace(plain, decisions=tuple(said))
    assert trace.infeasible_decisions == 2 and plain.infeasible_decisions == 0
    rec = record_from_trace(sc, "ch", "1", 0, 0, trace, learns=True)
    assert rec.infeasible_decisions == 2 and rec.masked_actions == 2
    assert masked_actions(game, trace.states, trace.ego_actions) == 2
    assert masked_actions(game, trace.states[:1], ()) == 0
    slow = _trace(game, [-40.0, 0.0, 4.0, 0.0, -40.0, 6.0], [up, up, keep], [hold] * 3)
    assert masked_actions(game, slow.states, slow.ego_actions) == 0  # 4 -> 6 -> 8 m/s: within the bounds


def test_a_collision_between_samples_is_detected() -> None:
    """The ego passes 5.5 m from a stopped human: safe at both samples, unsafe in between."""
    sc = load_scenario("intersection")
    game = sc.game
    trace = _trace(game, [-4.0, 0.0, 8.0, 0.0, -5.5, 0.0], [_action(game.cars[0], 0.0)],
                   [_action(game.cars[1], 0.0)])
    assert game.is_safe(np.array(trace.states), 0).all()
    rec = record_from_trace(sc, "maximin", "idm", 0, 0, trace, learns=False)
    assert rec.collision and rec.violation_rate == 1.0 and not rec.success


def test_a_road_violation_is_not_a_collision() -> None:
    """Merging: the ego changes lane at x = 8 (before the section), the human far behind."""
    sc = load_scenario("merging")
    game = sc.game
    change, keep = _action(game.cars[0], 0.0, True), _action(game.cars[0], 0.0)
    hold = _action(game.cars[1], 0.0)
    trace = _trace(game, [0.0, 1.8, 8.0, -40.0, 5.4, 8.0], [change, keep], [hold, hold])
    rec = record_from_trace(sc, "level0", "1", 0, 0, trace, learns=False)
    assert not rec.collision and rec.violation_rate == 1.0
    assert rec.time_to_complete is None and not rec.success  # merged, but outside the section
    assert rec.cumulative_reward == pytest.approx(8.0 + 54.0 + 16.0 + 54.0)  # s^x + 10 s^y


def test_task_completion_and_identification() -> None:
    sc = load_scenario("overtaking")
    game = sc.game
    back, keep, hold = _action(game.cars[0], 0.0, True), _action(game.cars[0], 0.0), _action(game.cars[1], 0.0)
    beliefs = [(0.5, 0.5), (0.2, 0.8), (0.05, 0.95), (0.01, 0.99), (0.01, 0.99)]
    trace = _trace(game, [-6.0, 5.4, 12.0, 0.0, 1.8, 8.0], [keep] * 3 + [back], [hold] * 4, beliefs)
    assert completion_step(sc, trace) == 4  # back in the right lane at x1 = 42, 10 m ahead of x2 = 32
    rec = record_from_trace(sc, "ch", "2", 0, 0, trace, learns=True)
    assert rec.success and rec.time_to_complete == 4 and rec.identify_step == 2 and not rec.collision
    early = _trace(game, [-6.0, 5.4, 12.0, 0.0, 1.8, 8.0], [keep, keep, back], [hold] * 3, beliefs[:4])
    cut_in = record_from_trace(sc, "ch", "2", 0, 0, early, learns=True)  # back 6 m ahead: too close
    assert cut_in.collision and cut_in.time_to_complete == 3 and not cut_in.success
    assert record_from_trace(sc, "ch", "1", 0, 0, trace, learns=True).identify_step is None
    assert record_from_trace(sc, "oracle", "2", 0, 0, trace, learns=False).identify_step is None
    assert record_from_trace(sc, "ch", "idm", 0, 0, trace, learns=True).identify_step is None
    assert paper_return(game, trace.states) == pytest.approx(sum(8 * s[0] - s[1] for s in trace.states[1:]))


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_step_safety_matches_the_game(scenario: str) -> None:
    sc = load_scenario(scenario)
    game = sc.game
    rng = np.random.default_rng(5)
    x0 = np.asarray(sample_start(sc, rng))
    a1, a2 = game.n_actions
    trace = _trace(game, x0, rng.integers(0, a1, 12).tolist(), rng.integers(0, a2, 12).tolist())
    s = np.array(trace.states)
    pair, omega = step_safety(game, s, trace.ego_actions, trace.env_actions)
    assert pair.shape == omega.shape == (12,)
    assert not np.any(omega & ~pair)  # Omega holds only where its pairwise part does
    if scenario != "merging":  # no road constraint: Omega is the pairwise set
        assert np.array_equal(pair, omega)


# -- run_record ----------------------------------------------------------------------------------
def test_the_documented_episode_applies_no_masked_action(cache: ModelCache) -> None:
    """The intersection episode 54 of a campaign of root seed 0, CH vs level-1, once took
    +4 m/s^2 at 5 m/s (masked by the speed bound) to meet the chance constraint. Every
    applied action is available now, and the record counts no masked action."""
    seed = episode_seeds(0, 55)[54]
    rec, trace = simulate_record("intersection", "ch", "1", 54, seed, cache)
    game = load_scenario("intersection").game
    states = np.asarray(trace.states)
    for x, u in zip(states, trace.ego_actions):
        assert game.available_actions(1, x[None])[0, u], (x, u)
    for x, d in zip(states, trace.decisions):
        assert np.all(np.asarray(d.gamma)[0][~game.available_actions(1, x[None])[0]] == 0.0)
    assert rec.masked_actions == 0 and rec.infeasible_decisions == trace.infeasible_decisions



def test_run_record_is_a_function_of_its_arguments(cache: ModelCache) -> None:
    first = run_record("intersection", "ch", "2", 3, 1234, cache)
    again = run_record("intersection", "ch", "2", 3, 1234, cache)
    assert first.without_times() == again.without_times()
    assert first.steps == len(first.decision_times_ms) > 0
    numpy_ints = run_record("intersection", "ch", "2", np.int64(3), np.uint64(1234), cache)
    assert numpy_ints.without_times() == first.without_times() and type(numpy_ints.seed) is int
    rec, trace = simulate_record("intersection", "ch", "2", 3, 1234, cache)
    assert rec.without_times() == first.without_times()
    assert np.array_equal(trace.states[0], sample_start(load_scenario("intersection"), np.random.default_rng(1234)))


@pytest.mark.parametrize("scenario, ego, human", [("intersection", "ch", "2"), ("merging", "maximin", "lk2-cold"),
                                                  ("overtaking", "levelk-2", "idm")])
def test_a_fresh_cache_gives_the_warm_cache_record(cache: ModelCache, scenario: str, ego: str, human: str) -> None:
    run_record(scenario, ego, human, 0, 11, cache)  # warm the shared cache with another episode first
    warm = run_record(scenario, ego, human, 7, 1, cache).to_row()
    fresh = run_record(scenario, ego, human, 7, 1, ModelCache()).to_row()
    assert abs(warm.pop("cumulative_reward") - fresh.pop("cumulative_reward")) <= 1e-9
    assert len(json.loads(warm.pop("decision_times_ms"))) == len(json.loads(fresh.pop("decision_times_ms")))
    assert warm == fresh


def test_run_record_rejects_bad_arguments(cache: ModelCache) -> None:
    with pytest.raises(UndefinedEgoError):
        run_record("merging", "oracle", "idm", 0, 0, cache)
    assert not pair_defined("oracle", "lk2-cold") and pair_defined("oracle", "3")
    for args in [("highway", "ch", "2"), ("merging", "robot", "2"), ("merging", "ch", "9")]:
        with pytest.raises(ConfigError):
            run_record(*args, 0, 0, cache)
    with pytest.raises(ConfigError, match="seed"):
        run_record("merging", "ch", "2", 0, -1, cache)


def test_model_cache_shares_and_trims() -> None:
    cache = ModelCache(max_states=10)
    sc, models = cache.get("merging")
    assert cache.get("merging")[1] is models and cache.scenario("merging") is sc
    cold = cache.models("merging", "cold")
    assert cold is not models and cache.scenario("merging", "cold").spec.temperature == 0.25
    models.graph.intern(np.asarray(sc.x0)[None, :] + np.arange(12.0)[:, None])
    cache.trim()  # the largest goes first, until at most 10 states are held in all
    assert cache.states() == {("merging", "cold"): 0} and cache.get("merging")[1] is not models
    with pytest.raises(ConfigError):
        cache.get("merging", "warm")
    with pytest.raises(ConfigError):
        ModelCache(max_states=0)


# -- rows -------------------------------------------------------------------------------------
def _record(**changes) -> EpisodeRecord:
    base = dict(scenario="merging", ego="ch", human="lk2-cold", episode=17, seed=2**40 + 3, steps=3,
                collision=False, violation_rate=1 / 3, success=True, time_to_complete=3,
                cumulative_reward=160.1 + 1e-13, identify_step=None, infeasible_decisions=1, masked_actions=0,
                decision_times_ms=(12.345678901234567, 0.1, 3e-5))
    return EpisodeRecord(**{**base, **changes})


def test_row_round_trip() -> None:
    for rec in (_record(), _record(success=False, time_to_complete=None, identify_step=2, collision=True),
                _record(steps=0, decision_times_ms=(), time_to_complete=0, violation_rate=0.0,
                        infeasible_decisions=0)):
        row = rec.to_row()
        assert tuple(row) == ROW_COLUMNS
        assert all(v is None or isinstance(v, (str, int, float, bool)) for v in row.values())
        assert isinstance(row["decision_times_ms"], str) and json.loads(row["decision_times_ms"]) == list(
            rec.decision_times_ms)
        assert EpisodeRecord.from_row(row) == rec
        buf = io.StringIO()  # through a CSV file: every value comes back a string
        writer = csv.DictWriter(buf, fieldnames=ROW_COLUMNS)
        writer.writeheader()
        writer.writerow(row)
        read = next(csv.DictReader(io.StringIO(buf.getvalue())))
        assert EpisodeRecord.from_row(read) == rec
        framed = {k: (math.nan if v is None else float(v) if k in ("episode", "steps", "masked_actions") else v)
                  for k, v in row.items()}  # as a data frame gives it back
        assert EpisodeRecord.from_row(framed) == rec


def test_a_row_of_the_older_format_names_the_missing_column() -> None:
    """A CSV written before the infeasible and masked counts existed is refused clearly."""
    row = _record().to_row()
    for gone in (("infeasible_decisions",), ("masked_actions",), ("infeasible_decisions", "masked_actions")):
        old = {k: v for k, v in row.items() if k not in gone}
        with pytest.raises(ConfigError, match="missing column") as err:
            EpisodeRecord.from_row(old)
        assert err.value.field == f"record.{gone[0]}" and all(g in err.value.problem for g in gone)


def test_record_validation() -> None:
    with pytest.raises(ConfigError, match="success"):
        _record(collision=True)
    with pytest.raises(ConfigError, match="decision_times_ms"):
        _record(decision_times_ms=(1.0,))
    with pytest.raises(ConfigError, match="violation_rate"):
        _record(violation_rate=1.5)
    with pytest.raises(ConfigError, match="identify_step"):
        _record(identify_step=4)
    with pytest.raises(ConfigError, match="ego"):
        _record(ego="nobody")
    with pytest.raises(ConfigError, match="missing"):
        EpisodeRecord.from_row({"scenario": "merging"})
    for name in ("infeasible_decisions", "masked_actions"):
        with pytest.raises(ConfigError, match=name):
            _record(**{name: 4})  # more than the 3 steps
        with pytest.raises(ConfigError, match=name):
            _record(**{name: -1})
    coerced = _record(seed=np.uint64(2**63 + 5), steps=np.int64(3), violation_rate=0, cumulative_reward=np.float32(2.5),
                      decision_times_ms=[1, 2.0, np.float64(3.0)])
    assert coerced.seed == 2**63 + 5 and type(coerced.seed) is int and type(coerced.steps) is int
    assert coerced.violation_rate == 0.0 and type(coerced.cumulative_reward) is float
    assert coerced.decision_times_ms == (1.0, 2.0, 3.0)
    with pytest.raises(ConfigError, match="collision"):
        EpisodeRecord.from_row({**_record().to_row(), "collision": "maybe"})
