"""The safe sets against direct scalar formulas; the between-samples check."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.scenarios import load_scenario

coord = st.integers(-200, 600).map(lambda k: k / 4)


def omega_intersection(x1: float, y1: float, x2: float, y2: float) -> bool:
    return math.hypot(x1 - x2, y1 - y2) >= 1.2 * 5.0


def omega_overtake(x1: float, y1: float, x2: float, y2: float) -> bool:
    return abs(x1 - x2) >= 1.6 * 5.0 or abs(y1 - y2) >= 3.6 - 1e-9


def omega_merge(x1: float, y1: float, x2: float, y2: float) -> bool:
    right, left = 3.6 / 2, 3 * 3.6 / 2
    road = ((x1 <= 20 and math.isclose(y1, right)) or 20 < x1 <= 100
            or (x1 > 100 and math.isclose(y1, left)))
    return omega_overtake(x1, y1, x2, y2) and road


@settings(max_examples=300)
@given(x1=coord, y1=coord, x2=coord, y2=coord)
def test_intersection_safe_set(scenarios, x1, y1, x2, y2) -> None:  # noqa: ANN001
    state = np.array([[x1, y1, 0.0, x2, y2, 0.0]])
    assert bool(scenarios["intersection"].game.is_safe(state, 0)[0]) == omega_intersection(x1, y1, x2, y2)


@settings(max_examples=300)
@given(x1=coord, x2=coord, l1=st.sampled_from([1.8, 5.4]), l2=st.sampled_from([1.8, 5.4]))
def test_highway_safe_sets(scenarios, x1, x2, l1, l2) -> None:  # noqa: ANN001
    state = np.array([[x1, l1, 0.0, x2, l2, 0.0]])
    assert bool(scenarios["overtaking"].game.is_safe(state, 0)[0]) == omega_overtake(x1, l1, x2, l2)
    assert bool(scenarios["merging"].game.is_safe(state, 0)[0]) == omega_merge(x1, l1, x2, l2)


def test_substeps_catch_a_pass_through_the_end_check_misses() -> None:
    fast = {"ego": {"v_max": 12}, "human": {"v_max": 12},
            "initial": {"ego": {"speed": 12}, "human": {"speed": 12}}}
    honest = load_scenario("intersection", fast)
    paper = load_scenario("intersection", {**fast, "safety": {"check": "sample_instants"}})
    # both 6 m before the conflict point at 12 m/s, coasting: 6 m past it after one step
    x = np.array([[-6.0, 0.0, 12.0, 0.0, -6.0, 12.0]])
    zero = np.array([list(honest.game.cars[0].actions.accelerations).index(0.0)])
    end = honest.game.step(x, zero, zero)
    assert end[0].tolist() == [6.0, 0.0, 12.0, 0.0, 6.0, 12.0]
    assert honest.game.is_safe(x, 0)[0] and honest.game.is_safe(end, 1)[0]  # both samples safe
    assert paper.game.step_is_safe(x, zero, zero, 0)[0]  # the paper's check sees nothing
    assert not honest.game.step_is_safe(x, zero, zero, 0)[0]  # at tau = 1/2 both are at (0, 0)
    assert honest.game.reward(1, x, zero, zero)[0] == 6.0 - honest.game.collision_penalty
    assert paper.game.reward(1, x, zero, zero)[0] == 6.0


def test_lane_change_instant_is_checked_in_both_lanes(scenarios) -> None:  # noqa: ANN001
    game = scenarios["overtaking"].game
    keep_change = [u for u in range(game.n_actions[0])
                   if game.cars[0].actions.accelerations[u] == 0.0 and game.cars[0].actions.lane_change[u]]
    zero2 = [u for u in range(game.n_actions[1]) if game.cars[1].actions.accelerations[u] == 0.0]
    u1, u2 = np.array(keep_change), np.array(zero2)
    # cutting in 7 m ahead of the human (both 10 m/s): the new lane is too close at the jump
    close = np.array([[7.0, 5.4, 10.0, 0.0, 1.8, 10.0]])
    assert not game.step_is_safe(close, u1, u2, 0)[0]
    far = np.array([[9.0, 5.4, 10.0, 0.0, 1.8, 10.0]])
    assert game.step_is_safe(far, u1, u2, 0)[0]


def test_merge_before_the_section_is_unsafe(scenarios) -> None:  # noqa: ANN001
    game = scenarios["merging"].game
    acts = game.cars[0].actions
    change = np.array([u for u in range(acts.n) if acts.accelerations[u] == 0.0 and acts.lane_change[u]])
    zero2 = np.array([1])
    early = np.array([[4.0, 1.8, 8.0, 60.0, 5.4, 8.0]])  # ends at x = 12 <= 20 in the left lane
    ok = np.array([[14.0, 1.8, 8.0, 60.0, 5.4, 8.0]])  # ends at x = 22
    assert not game.step_is_safe(early, change, zero2, 0)[0]
    assert game.step_is_safe(ok, change, zero2, 0)[0]
    late = np.array([[96.0, 1.8, 8.0, 0.0, 5.4, 8.0]])  # stays right past x = 100
    keep = np.array([u for u in range(acts.n) if acts.accelerations[u] == 0.0 and not acts.lane_change[u]])
    assert not game.step_is_safe(late, keep, zero2, 0)[0]
