"""The terminal set of the horizon's last state (chmpc.scenarios.terminal, SolverOptions.terminal)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc import run_scenario
from chmpc.engine.decision import SolverOptions, decide, terminal_table
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import predict, sequence_tables
from chmpc.engine.solver.multilinear import multilinear
from chmpc.scenarios import load_scenario
from chmpc.scenarios.terminal import ego_final_rows, stopping_distances
from chmpc.scenarios.vehicle import displacement

MERGING = load_scenario("merging")
INTERSECTION = load_scenario("intersection")


def brute_stopping_distance(car, v: float, depth: int = 12) -> float:  # noqa: ANN001
    """The least distance over every acceleration sequence of at most ``depth`` steps that
    ends at v_min within the bounds (inf if none)."""
    best = np.inf
    frontier = [(float(v), 0.0)]
    for _ in range(depth + 1):
        nxt = []
        for speed, dist in frontier:
            if speed == car.v_min:
                best = min(best, dist)
            for a in car.actions.accelerations:
                w = speed + a * car.dt
                if car.v_min <= w <= car.v_max:
                    nxt.append((w, dist + float(displacement(speed, a, 1.0, car.dt))))
        frontier = sorted(set(nxt))
    return best


@pytest.mark.parametrize("name", ["intersection", "overtaking", "merging"])
def test_stopping_distances_are_the_least_over_every_sequence(name: str) -> None:
    for car in load_scenario(name).game.cars:
        dist = stopping_distances(car)
        for v in np.arange(car.v_min, car.v_max + 1):
            expect = brute_stopping_distance(car, float(v))
            assert dist.get(float(v), np.inf) == expect, (name, v)
        assert set(dist) == {float(v) for v in np.arange(car.v_min, car.v_max + 1) if car.can_stop(v)}


def random_merging_state(rng: np.random.Generator) -> np.ndarray:
    s = MERGING.x0.copy()
    s[0] = rng.integers(0, 440) / 4
    s[1] = rng.choice([1.8, 5.4])
    s[2] = float(rng.choice(sorted(stopping_distances(MERGING.game.cars[0]))))
    s[3] = s[0] + rng.integers(-60, 60) / 4
    s[5] = float(rng.integers(0, 13))
    return s


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_merging_terminal_set_by_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    game, state = MERGING.game, random_merging_state(rng)
    n = MERGING.spec.horizon
    ok = game.ego_terminal_ok(state, n)
    stop = stopping_distances(game.cars[0])
    x_end = game.road.section.x_end
    for i, seq in enumerate(itertools.product(range(game.n_actions[0]), repeat=n)):
        row = state[None, :]
        for u in seq:  # the human's actions drawn at random: the ego's part does not depend on them
            row = game.step(row, np.array([u]), rng.integers(0, game.n_actions[1], 1))
        x, y, v = row[0, :3]
        expect = y > game.highway.lane_width or x + stop.get(float(v), np.inf) <= x_end
        assert bool(ok[i]) == expect


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_intersection_terminal_set_by_brute_force(seed: int) -> None:
    """Past the human's road by the separation, or able to stop that far before it, or the
    human already past the ego's road by the separation, checked sequence by sequence (the
    human's actions drawn at random: they do not move the ego)."""
    rng = np.random.default_rng(seed)
    sc = INTERSECTION
    game, n = sc.game, sc.spec.horizon
    stop = stopping_distances(game.cars[0])
    state = sc.x0.copy()
    state[0] = rng.integers(-100, 60) / 2
    state[2] = float(rng.choice(sorted(stop)))
    state[4] = rng.integers(-40, 30) / 2
    ok = game.ego_terminal_ok(state, n)
    sep, lane_x = game.separation, game.road.human_lane_x
    human_past = state[4] - state[1] >= sep
    for i, seq in enumerate(itertools.product(range(game.n_actions[0]), repeat=n)):
        row = state[None, :]
        for u in seq:
            row = game.step(row, np.array([u]), rng.integers(0, game.n_actions[1], 1))
        x, v = row[0, 0] - lane_x, float(row[0, 2])
        assert bool(ok[i]) == (x >= sep or x + stop.get(v, np.inf) <= -sep or human_past)


@settings(max_examples=15, deadline=None)
@given(x=st.integers(-60, 40), v=st.sampled_from([0, 2, 4, 6, 8]), y=st.integers(12, 60),
       w=st.sampled_from([0, 2, 4, 6, 8]))
def test_a_human_past_the_egos_road_stays_clear_whatever_both_do(x: int, v: int, y: int, w: int) -> None:
    """The terminal set's last clause is safe for good: from a human y >= separation past the
    ego's road, every joint sequence of the horizon (both cars' every action, masked ones
    included) keeps the pair safe at every instant (the exact step check)."""
    game, n = INTERSECTION.game, INTERSECTION.spec.horizon
    state = np.array([[x / 2, 0.0, float(v), 0.0, y / 2, float(w)]])
    assert game.ego_terminal_ok(state[0], n).all()
    a1, a2 = game.n_actions
    rows = state
    for _ in range(n):
        rows = np.repeat(rows, a1 * a2, axis=0)
        u1 = np.tile(np.repeat(np.arange(a1), a2), len(rows) // (a1 * a2))
        u2 = np.tile(np.arange(a2), len(rows) // a2)
        assert game.step_is_safe(rows, u1, u2, 0).all()
        rows = game.step(rows, u1, u2)


def test_ego_final_rows_do_not_depend_on_the_human() -> None:
    game = MERGING.game
    rng = np.random.default_rng(1)
    state = random_merging_state(rng)
    rows = ego_final_rows(game, state, 3)
    seqs = np.indices((game.n_actions[0],) * 3).reshape(3, -1)
    other = state[None, :].repeat(seqs.shape[1], axis=0)
    for tau in range(3):
        other = game.step(other, seqs[tau], rng.integers(0, game.n_actions[1], seqs.shape[1]))
    assert np.array_equal(rows[:, :3], other[:, :3])


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_decide_with_the_terminal_set_is_dm3_on_the_masked_safety(seed: int) -> None:
    rng = np.random.default_rng(seed)
    models = LevelKModels(MERGING.game, MERGING.spec)
    state = random_merging_state(rng)
    belief = rng.dirichlet(np.ones(2))
    decision = decide(models, state, belief, options=SolverOptions(terminal=True))
    tables = sequence_tables(models, state, belief)
    mask = terminal_table(models, state, tables.safety.shape)
    # the reported safety is that of the masked tables at the rule found
    assert decision.safety == pytest.approx(float(multilinear(tables.safety * mask, decision.gamma)), abs=1e-12)
    assert decision.value == pytest.approx(predict(models, state, belief, decision.gamma).value, abs=1e-9)
    if decision.feasible:
        assert decision.safety >= MERGING.spec.safety_level - 1e-9


def test_a_game_without_a_terminal_set_decides_as_before() -> None:
    sc = load_scenario("overtaking")
    models = LevelKModels(sc.game, sc.spec)
    belief = np.array([0.5, 0.5])
    plain = decide(models, sc.x0, belief)
    with_terminal = decide(models, sc.x0, belief, options=SolverOptions(terminal=True))
    assert np.array_equal(plain.gamma, with_terminal.gamma) and plain.value == with_terminal.value


def test_the_terminal_set_keeps_the_merge_inside_the_section() -> None:
    """A robustness-grid start where the paper's controller, racing a level-2 human side by
    side, is past the point of no return at N = 3 and merges at x = 103 m, outside the
    section; asking the horizon's end to be able to stop before the lane ends, it drops
    behind inside the section."""
    start = {"ego": {"x": 0.0, "lane": "right", "speed": 10}, "human": {"x": -4.0, "lane": "left", "speed": 8}}
    plain = run_scenario("merging", ego="ch", human=2, start=start)
    terminal = run_scenario("merging", ego="ch-terminal", human=2, start=start)
    assert not plain.outcome.inside_section
    assert terminal.outcome.inside_section and terminal.outcome.safe and not terminal.outcome.ahead
    assert terminal.trace.infeasible_decisions == 0
