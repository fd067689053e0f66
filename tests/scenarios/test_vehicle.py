"""Kinematics: exact on the lattice, masking of the speed bounds, lane changes."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.scenarios import load_scenario
from chmpc.scenarios.vehicle import (ActionSet, action_sequences, advance, effective_acceleration,
                                   feasible, toggle_lane)


@given(s4=st.integers(-400, 400), v=st.integers(0, 14), a=st.sampled_from([-4, -2, -1, 0, 1, 2, 4]),
       dt=st.sampled_from([1.0, 2.0, 0.5]))
def test_advance_is_exact_rational_arithmetic(s4: int, v: int, a: int, dt: float) -> None:
    s = s4 / 4
    s_next, v_next = advance(np.array([s]), np.array([float(v)]), np.array([float(a)]), dt)
    step = Fraction(dt)
    exact = Fraction(s4, 4) + v * step + a * step * step / 2
    assert Fraction(float(s_next[0])) == exact
    assert Fraction(float(v_next[0])) == v + a * step


@given(v=st.integers(0, 8), a=st.sampled_from([-4, -2, 0, 2, 4]), dt=st.sampled_from([1.0, 2.0, 0.5]))
def test_mask_and_equivalent(v: int, a: int, dt: float) -> None:
    ok = feasible(np.array([float(v)]), np.array([float(a)]), 0, 8, dt)[0]
    assert ok == (0 <= v + a * dt <= 8)
    a_eff = effective_acceleration(np.array([float(v)]), np.array([float(a)]), 0, 8, dt)[0]
    assert a_eff == (a if ok else (min(max(v + a * dt, 0), 8) - v) / dt)


def test_toggle_lane_swaps_exactly() -> None:
    y = np.array([1.8, 5.4, 1.8, 5.4])
    out = toggle_lane(y, np.array([True, True, False, False]), 1.8, 5.4)
    assert out.tolist() == [5.4, 1.8, 1.8, 5.4]


def test_action_set_numbering() -> None:
    acts = ActionSet.build((-2, 0, 2), lane_changes=True)
    assert acts.accelerations == (-2.0, -2.0, 0.0, 0.0, 2.0, 2.0)
    assert acts.lane_change == (False, True) * 3
    assert acts.effort.tolist() == [2, 3, 0, 1, 2, 3]
    seqs = action_sequences(3, 2)
    assert seqs.tolist()[:4] == [[0, 0], [0, 1], [0, 2], [1, 0]]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dt=st.sampled_from([1.0, 2.0, 0.5]))
def test_random_rollouts_stay_on_the_lattice(seed: int, dt: float) -> None:
    rng = np.random.default_rng(seed)
    for name in ("intersection", "overtaking", "merging"):
        sc = load_scenario(name, {"episode": {"dt": dt}})
        game = sc.game
        x = np.repeat(sc.x0[None, :], 16, axis=0)
        for _ in range(6):
            u1 = rng.integers(0, game.n_actions[0], len(x))
            u2 = rng.integers(0, game.n_actions[1], len(x))
            x = game.step(x, u1, u2)
            pos = x[:, [0, 3]] if name != "intersection" else x[:, [0, 4]]
            assert np.all((pos * 4) == np.round(pos * 4))
            for i, car in enumerate(game.cars):
                v = x[:, 3 * i + 2]
                assert np.all(v == np.round(v)) and np.all((v >= car.v_min) & (v <= car.v_max))
            if name != "intersection":
                assert set(np.unique(x[:, [1, 4]])) <= {1.8, 5.4}


def test_masked_action_has_level0_probability_zero_and_is_penalized(scenarios) -> None:  # noqa: ANN001
    sc = scenarios["intersection"]
    game = sc.game
    top = sc.x0.copy()  # both at v_max = 8: accelerating is masked
    acc = np.asarray(game.cars[0].actions.accelerations)
    pi0 = game.level0_policy(1, top[None, :])[0]
    assert np.all(pi0[acc > 0] == 0.0)
    u1 = np.arange(game.n_actions[0])
    u2 = np.full_like(u1, list(acc).index(0.0))
    r = game.reward(1, np.repeat(top[None, :], len(u1), axis=0), u1, u2)
    assert np.all(r[acc > 0] <= r[acc == 0] - game.mask_penalty + 1e-6)
