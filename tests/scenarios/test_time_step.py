"""The sampling period episode.dt: validated against the state lattice, threaded through the
motion, the exact check, level 0, the outcomes and the IDM, checked against the double
integrator s' = s + v dt + a dt^2 / 2, v' = v + a dt in exact rational arithmetic."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_exact import DENSE, dense_checks, dense_distance_sq, random_steps
from test_level0 import brute_force_first_action, random_state

from chmpc import run_scenario
from chmpc.core.errors import ConfigError
from chmpc.eval.humans import snap_action
from chmpc.scenarios import PAPER_SCENARIOS, Scenario, load_scenario, register, unregister
from chmpc.scenarios.base import CarModel, PlanTables
from chmpc.scenarios.exact import MIN_DISTANCE_SQ_BOUND, exact_step_safe, min_distance_sq, step_paths
from chmpc.scenarios.vehicle import (POSITION_LATTICE, ActionSet, advance, braking_distance,
                                     effective_acceleration, time_step_problem)

LATTICE = Fraction(POSITION_LATTICE)
#: Sampling periods that keep the packaged action sets on the lattice (0.5: all are even).
OTHER_DTS = (2.0, 0.5)


def with_dt(name: str, dt: float, **tables: dict) -> Scenario:
    return load_scenario(name, {"episode": {"dt": dt}, **tables})


# -- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("dt", [1.0, 2.0])
def test_whole_seconds_are_accepted_with_integer_accelerations(name: str, dt: float) -> None:
    game = with_dt(name, dt).game
    assert game.dt == dt and all(car.dt == dt for car in game.cars)


@pytest.mark.parametrize("dt, says", [(0.0, "must be a finite number > 0"), (-1.0, "must be a finite number > 0"),
                                      (0.3, "acceleration -4 m/s^2 changes the speed by a dt = -1.2 m/s")])
def test_a_bad_dt_is_refused_naming_episode_dt(dt: float, says: str) -> None:
    with pytest.raises(ConfigError) as err:
        with_dt("intersection", dt)
    assert err.value.field == "episode.dt" and says in err.value.problem


def test_half_a_second_needs_even_accelerations() -> None:
    with pytest.raises(ConfigError) as err:
        with_dt("intersection", 0.5, human={"accelerations": [-4, -2, 0, 1, 2, 4]})
    assert err.value.field == "episode.dt"
    assert "the human" in err.value.problem and "acceleration 1 m/s^2" in err.value.problem
    assert "integer grid" in err.value.problem
    assert with_dt("intersection", 0.5).game.dt == 0.5  # [-4, -2, 0, 2, 4]: 0.5 v + a / 8 on the grid
    assert with_dt("merging", 0.5).game.dt == 0.5        # [-2, 0, 2]


def test_dt_is_a_required_number() -> None:
    with pytest.raises(ConfigError) as err:
        with_dt("merging", "1")  # type: ignore[arg-type]
    assert err.value.field == "episode.dt"
    from chmpc.scenarios import load_table, scenario_from_table
    table = load_table("overtaking")
    del table["episode"]["dt"]
    with pytest.raises(ConfigError) as err:
        scenario_from_table(table)
    assert (err.value.field, err.value.problem) == ("episode.dt", "missing")


def test_a_position_change_off_the_lattice_names_the_speed() -> None:
    # every a dt is an integer (+-6) and every unmasked step 0.75 v +- 2.25 m is on the grid, but a
    # masked one is not: from 1 m/s, -8 is mapped to the bound 0 m/s, moving 0.75 (1 + 0) / 2 = 0.375 m
    problem = time_step_problem(0.75, (-8, 0, 8), 0, 8)
    assert problem is not None
    assert "speed 1 m/s with acceleration -8 m/s^2 (masked, mapped to the bound 0 m/s) moves the car 0.375 m" in problem
    problem = time_step_problem(0.25, (-4, 0, 4), 0, 8)  # a dt = 1, but 0.25 v + a / 32 = 0.125 m
    assert problem is not None and "speed 0 m/s with acceleration 4 m/s^2 moves the car 0.125 m" in problem
    with pytest.raises(ConfigError, match="^episode.dt:"):
        CarModel(ActionSet.build((-4, 0, 4), lane_changes=False), 0, 8, (1.0, 0.0), None, 0.25)


def exact_step(v: int, a: int, dt: Fraction, v_min: int, v_max: int) -> tuple[Fraction, Fraction]:
    """(v', s' - s) of the double integrator in rationals, a masked a mapped to the bound."""
    v_next = min(max(v + a * dt, Fraction(v_min)), Fraction(v_max))
    a_eff = (v_next - v) / dt
    return v_next, v * dt + a_eff * dt * dt / 2


@settings(max_examples=300, deadline=None)
@given(dt=st.sampled_from([k / 8 for k in range(1, 33)] + [0.3, 0.1, 0.7, 1 / 3, 2.2]),
       acc=st.sets(st.integers(-8, 8), max_size=4).map(lambda s: tuple(sorted(s | {0}))),
       v_min=st.integers(0, 4), width=st.integers(1, 12), s4=st.integers(-400, 400))
def test_the_rule_accepts_exactly_the_lattice_keeping_steps(dt: float, acc: tuple[int, ...], v_min: int,
                                                           width: int, s4: int) -> None:
    """Accepted: every step from an integer speed and a lattice position, as the float code
    computes it, is the exact rational step and stays on the lattice. Refused: some a dt is
    not an integer, or some step leaves the lattice; the message names it."""
    v_max = v_min + width
    problem = time_step_problem(dt, acc, v_min, v_max)
    step, s0 = Fraction(dt), Fraction(s4, 4)
    off = []
    for v in range(v_min, v_max + 1):
        for a in acc:
            v_next, ds = exact_step(v, a, step, v_min, v_max)
            a_eff = effective_acceleration(np.array([float(v)]), np.array([float(a)]), v_min, v_max, dt)
            s1, v1 = advance(np.array([float(s0)]), np.array([float(v)]), a_eff, dt)
            on = v_next.denominator == 1 and ((s0 + ds) / LATTICE).denominator == 1
            if problem is None:
                assert Fraction(float(v1[0])) == v_next and Fraction(float(s1[0])) == s0 + ds and on
            elif not on:
                off.append((v, a))
    if problem is not None:
        bad_change = [a for a in acc if (a * step).denominator != 1]
        assert bad_change or off
        if bad_change:
            assert f"acceleration {bad_change[0]:g} m/s^2 changes the speed" in problem
        else:
            assert f"speed {off[0][0]} m/s with acceleration {off[0][1]:g} m/s^2" in problem


# -- the closed loop ---------------------------------------------------------------------------
def assert_double_integrator(sc: Scenario, states: np.ndarray, ego: tuple[int, ...], env: tuple[int, ...]) -> None:
    """Every step taken is s' = s + h (v dt + a dt^2 / 2), v' = v + a dt exactly, with an
    unmasked a; every state on the lattice (positions along the road multiples of 0.25 m,
    integer speeds within the bounds, lane centres)."""
    game = sc.game
    dt = Fraction(game.dt)
    for k, (u1, u2) in enumerate(zip(ego, env)):
        for i, (car, u) in enumerate(zip(game.cars, (u1, u2))):
            x, y, v = (Fraction(float(c)) for c in states[k, 3 * i: 3 * i + 3])
            x1, y1, v1 = (Fraction(float(c)) for c in states[k + 1, 3 * i: 3 * i + 3])
            a = Fraction(car.actions.accelerations[u])
            assert car.v_min <= v + a * dt <= car.v_max  # a masked action is never taken
            ds = v * dt + a * dt * dt / 2
            hx, hy = (Fraction(h) for h in car.heading)
            assert v1 == v + a * dt and v1.denominator == 1
            assert x1 == x + hx * ds
            if car.lanes is not None and car.actions.lane_change[u]:
                assert {float(y), float(y1)} == set(car.lanes)
            else:
                assert y1 == y + hy * ds
            along = x1 if hx else y1
            assert (along / LATTICE).denominator == 1


@pytest.mark.parametrize("name, dt, human", [("merging", 2.0, "idm"), ("overtaking", 2.0, "1"),
                                             ("intersection", 2.0, "idm"), ("intersection", 0.5, "1")])
def test_a_closed_loop_episode_is_the_double_integrator_with_that_dt(name: str, dt: float, human: str) -> None:
    sc = with_dt(name, dt)
    run = run_scenario(sc, ego="ch", human=human, seed=3)
    trace = run.trace
    assert trace.dt == dt and trace.n_steps >= 2
    assert_double_integrator(sc, np.asarray(trace.states), trace.ego_actions, trace.env_actions)


@pytest.mark.parametrize("dt", OTHER_DTS)
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_steps_are_the_double_integrator(dt: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for name in PAPER_SCENARIOS:
        sc = with_dt(name, dt)
        s, _, _ = random_steps(sc.game, rng, 24)
        for _ in range(3):  # only unmasked actions, as the loop takes them
            ok1 = sc.game.available_actions(1, s)
            ok2 = sc.game.available_actions(2, s)
            u1 = np.array([rng.choice(np.flatnonzero(r)) for r in ok1])
            u2 = np.array([rng.choice(np.flatnonzero(r)) for r in ok2])
            nxt = sc.game.step(s, u1, u2)
            for row in range(len(s)):
                assert_double_integrator(sc, np.stack([s[row], nxt[row]]), (int(u1[row]),), (int(u2[row]),))
            s = nxt


# -- the exact check ---------------------------------------------------------------------------
def true_positions(game, s: np.ndarray, u1: np.ndarray, u2: np.ndarray, tau: np.ndarray, new: tuple):  # noqa: ANN001
    """Each car at time tau dt of its step, from the double integrator in seconds (no step units):
    x + h (v (tau dt) + a (tau dt)^2 / 2), y in the old or new lane per ``new`` (exact on the
    lattice at dyadic tau)."""
    out = []
    for i, (car, u) in enumerate(zip(game.cars, (u1, u2))):
        x, y, v = s[:, 3 * i, None], s[:, 3 * i + 1, None], s[:, 3 * i + 2, None]
        a_req = car.actions.accel_array[u][:, None]
        a = (np.clip(v + a_req * game.dt, car.v_min, car.v_max) - v) / game.dt
        t = tau[None, :] * game.dt
        d = v * t + 0.5 * a * t * t
        y_new = y
        if car.lanes is not None:
            other = np.where(np.abs(y - car.lanes[0]) < np.abs(y - car.lanes[1]), car.lanes[1], car.lanes[0])
            y_new = np.where(car.actions.change_array[u][:, None], other, y)
        out.append((x + car.heading[0] * d, np.where(new[i][None, :], y_new, y) + car.heading[1] * d))
    return out


@pytest.mark.parametrize("dt", OTHER_DTS)
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_step_paths_are_the_true_path(name: str, dt: float) -> None:
    game = with_dt(name, dt, safety={"check": "exact"}).game
    s, u1, u2 = random_steps(game, np.random.default_rng(1), 400)
    tau = np.arange(DENSE + 1) / DENSE
    flags = (np.zeros(len(tau), dtype=bool), np.zeros(len(tau), dtype=bool))
    (x1, y1), (x2, y2) = true_positions(game, s, u1, u2, tau, flags)
    p1, p2 = step_paths(game, s, u1, u2)
    t = np.broadcast_to(tau, x1.shape)
    assert np.array_equal(p1.x_at(t), x1) and np.array_equal(p1.y_at(t), y1)
    assert np.array_equal(p2.x_at(t), x2) and np.array_equal(p2.y_at(t), y2)
    nxt = game.step(s, u1, u2)
    # in step units the end speed is v dt + a dt^2 = v' dt
    assert np.array_equal(p1.v + p1.a, nxt[:, 2] * dt) and np.array_equal(p2.v + p2.a, nxt[:, 5] * dt)


@pytest.mark.parametrize("dt", OTHER_DTS)
@pytest.mark.parametrize("name", ["overtaking", "merging"])
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_exact_equals_dense_sampling_of_the_true_path_on_highways(name: str, dt: float, seed: int) -> None:
    game = with_dt(name, dt, safety={"check": "exact"}).game
    s, u1, u2 = random_steps(game, np.random.default_rng(seed), 300)
    pair, road = exact_step_safe(game, s, u1, u2)
    checks = dense_checks(game.safety.lane_change_at)
    (x1, y1), (x2, y2) = true_positions(game, s, u1, u2, checks.tau, (checks.new1, checks.new2))
    assert np.array_equal(pair, game.pair_safe(x1, y1, x2, y2).all(axis=-1))
    assert np.array_equal(road, game.road_safe(x1, y1).all(axis=-1))
    assert 0 < pair.sum() < len(pair)


@pytest.mark.parametrize("dt", OTHER_DTS)
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_exact_intersection_check_against_dense_sampling_of_the_true_path(dt: float, seed: int) -> None:
    game = with_dt("intersection", dt, safety={"check": "exact"}).game
    s, u1, u2 = random_steps(game, np.random.default_rng(seed), 2000)
    pair, _ = exact_step_safe(game, s, u1, u2)
    tau = np.arange(DENSE + 1) / DENSE
    none = np.zeros(len(tau), dtype=bool)
    (x1, y1), (x2, y2) = true_positions(game, s, u1, u2, tau, (none, none))
    dense_ok = game.pair_safe(x1, y1, x2, y2).all(axis=-1)
    assert not np.any(pair & ~dense_ok)  # never more permissive than the dense samples
    p1, p2 = step_paths(game, s, u1, u2)
    d2, t = min_distance_sq(p1, p2)
    flagged = np.flatnonzero(~pair)
    assert len(flagged) and not np.any(game.pair_safe(p1.x_at(t), p1.y_at(t), p2.x_at(t), p2.y_at(t))[flagged])
    # and the closed-form minimum is never above the dense samples' (to the module's bound)
    assert np.all(d2 <= dense_distance_sq(p1, p2).min(axis=1) + MIN_DISTANCE_SQ_BOUND)


@pytest.mark.parametrize("dt", OTHER_DTS)
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_exact_never_more_permissive_than_the_sampled_check(name: str, dt: float) -> None:
    exact = with_dt(name, dt, safety={"check": "exact"}).game
    sampled = with_dt(name, dt, safety={"check": "between_samples"}).game
    s, u1, u2 = random_steps(exact, np.random.default_rng(2), 4000)
    ok = exact.step_is_safe(s, u1, u2, 0)
    assert np.array_equal(ok, np.logical_and(*exact_step_safe(exact, s, u1, u2)))
    assert not np.any(ok & ~sampled.step_is_safe(s, u1, u2, 0))


# -- level 0 -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def at_two_seconds() -> dict[str, Scenario]:
    return {name: with_dt(name, 2.0) for name in PAPER_SCENARIOS}


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("player", [1, 2])
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_level0_matches_brute_force_at_two_seconds(at_two_seconds, name: str, player: int,  # noqa: ANN001
                                                    seed: int) -> None:
    sc = at_two_seconds[name]
    state = random_state(sc, np.random.default_rng(seed))
    pi0 = sc.game.level0_policy(player, state[None, :])[0]
    assert pi0.sum() == 1.0 and np.count_nonzero(pi0) == 1
    assert int(np.argmax(pi0)) == brute_force_first_action(sc, player, state)


def test_level0_plan_tables_are_the_rollouts_at_two_seconds(at_two_seconds) -> None:  # noqa: ANN001
    game = at_two_seconds["merging"].game
    car = game.cars[0]
    tab = PlanTables.build(car, game.spec.horizon, game.checks, 1)
    dt = Fraction(game.dt)
    for vidx, v0 in enumerate(tab.speeds):
        for seq_index in (0, len(tab.effort) // 2, len(tab.effort) - 1):
            d, v = Fraction(0), Fraction(float(v0))
            for tau in range(game.spec.horizon):
                node = tab.node_of_sequence[tau][seq_index]
                u = int(np.unravel_index(seq_index, (car.actions.n,) * game.spec.horizon)[tau])
                v_next, ds = exact_step(int(v), int(car.actions.accelerations[u]), dt, car.v_min, car.v_max)
                assert Fraction(float(tab.start_disp[tau][vidx, node])) == d
                d, v = d + ds, v_next
                assert Fraction(float(tab.disp_end[tau][vidx, node])) == d


# -- outcomes, the IDM ---------------------------------------------------------------------------
@pytest.mark.parametrize("c", [0.5, 1.0])
def test_merging_lane_change_position_at_two_seconds(c: float) -> None:
    sc = with_dt("merging", 2.0, safety={"lane_change_at": c})
    game = sc.game
    acts = game.cars[0].actions
    u1 = next(u for u in range(acts.n) if acts.accelerations[u] == 2.0 and acts.lane_change[u])
    u2 = list(game.cars[1].actions.accelerations).index(0.0)
    s0 = np.array([[18.0, game.highway.right_lane_y, 8.0, -30.0, game.highway.left_lane_y, 8.0]])
    s1 = game.step(s0, np.array([u1]), np.array([u2]))
    out = sc.task.outcome(np.concatenate([s0, s1]), [u1], [u2])
    t = Fraction(c) * 2  # seconds into the step
    assert out.merged and out.merge_step == 1
    assert Fraction(out.x_change) == 18 + 8 * t + Fraction(2) * t * t / 2  # 27 m at c = 0.5, 38 m at c = 1
    assert out.inside_section


@pytest.mark.parametrize("dt", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("v, decel", [(8, 4), (6, 4), (7, 2), (0, 4)])
def test_braking_distance_is_the_rollout_at_full_braking(dt: float, v: int, decel: int) -> None:
    step, d, speed = Fraction(dt), Fraction(0), Fraction(v)
    while speed > 0:
        a = -min(Fraction(decel), speed / step)
        d += speed * step + a * step * step / 2
        speed += a * step
    assert Fraction(braking_distance(float(v), float(decel), dt)) == d


def test_the_idm_snaps_to_what_is_unmasked_within_its_step() -> None:
    # at 7 m/s (v_max 8) +2 m/s^2 is masked at dt = 1 (9 m/s) but available at dt = 0.5 (8 m/s)
    for dt, expected in ((1.0, 0.0), (0.5, 2.0)):
        car = with_dt("intersection", dt).game.cars[1]
        assert car.actions.accelerations[snap_action(car, 7.0, 3.0)] == expected


# -- a scenario whose game ignores episode.dt ------------------------------------------------------
@pytest.fixture()
def following() -> Iterator[ModuleType]:
    path = Path(__file__).parents[1] / "extra_scenario" / "following.py"
    spec = importlib.util.spec_from_file_location("following_scenario_dt", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    register(module.DEFINITION)
    yield module
    unregister(module.DEFINITION.name)
    del sys.modules[spec.name]


def test_a_game_that_ignores_episode_dt_is_refused(following: ModuleType) -> None:
    assert load_scenario("following").game.dt == 1.0  # its cars take the paper's default
    with pytest.raises(ConfigError) as err:
        load_scenario("following", {"episode": {"dt": 2.0}})
    assert err.value.field == "episode.dt" and "must build the cars with episode.dt" in err.value.problem
