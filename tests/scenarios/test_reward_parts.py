"""The driving games' rewards held to the penalised reward written out from the primitives.

``DrivingGame.reward`` / ``rewards`` reuse the step's motions for x' and share the samples'
safety between both players; here R^i_model is written out plainly (module docstring of
chmpc.scenarios.base): x' by ``game.step``, the step's check by ``step_safe_parts``, the
exact check's charge from ``is_safe``-style sample checks at x and x', and the penalties.
Bit for bit on random reachable states (a third with the human moved next to the ego) and
actions of every scenario, with the compiled step checks and rewards and with the numpy ones;
the step safety given with the rewards is step_is_safe's (numpy).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import reachable_states
from chmpc.scenarios import PAPER_SCENARIOS, exact_kernels, load_scenario

SCENARIOS = {name: load_scenario(name, {"reward": {"human_comfort_weight": 0.25}} if name == "merging" else None)
             for name in PAPER_SCENARIOS}
PROPS = settings(max_examples=15, deadline=None)


def reference(game, player: int, s: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:  # noqa: ANN001
    nxt = game.step(s, u1, u2)
    pair_ok, road_ok = game.step_safe_parts(s, u1, u2)
    ok = pair_ok & road_ok if player == 1 else pair_ok
    if game.exact:
        def omega(r: np.ndarray) -> np.ndarray:
            safe = game.pair_safe(r[:, 0], r[:, 1], r[:, 3], r[:, 4])
            return safe & game.road_safe(r[:, 0], r[:, 1]) if player == 1 else safe
        ok = omega(nxt) & (ok | ~omega(s))
    car = game.cars[player - 1]
    v = s[:, 3 * (player - 1) + 2]
    a_req = car.actions.accel_array[u1 if player == 1 else u2]
    avail = (v + a_req * car.dt >= car.v_min) & (v + a_req * car.dt <= car.v_max)
    accel = (np.clip(v + a_req * car.dt, car.v_min, car.v_max) - v) / car.dt
    i = 3 * (player - 1)
    comfort = game.human_comfort_weight * np.square(accel) if player == 2 and game.human_comfort_weight else 0.0
    return (game.progress(player, nxt[:, i], nxt[:, i + 1]) - game.collision_penalty * (~ok)
            - game.mask_penalty * (~avail) - comfort)


def steps(name: str, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n reachable states (campaign starts and 0-4 random steps) with random action pairs."""
    sc = SCENARIOS[name]
    a1, a2 = sc.game.n_actions
    s = reachable_states(sc, rng, n, 4)
    near = rng.random(n) < 0.35  # the human put next to the ego: steps the checks decide
    s[near, 3] = s[near, 0] + rng.integers(-16, 17, near.sum()) * 0.5
    if name != "intersection":
        s[near, 4] = np.where(rng.random(near.sum()) < 0.5, s[near, 1], s[near, 4])
    return s, rng.integers(0, a1, n), rng.integers(0, a2, n)


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("compiled", [True, False])
@PROPS
@given(seed=st.integers(0, 2**32 - 1))
def test_rewards_are_the_written_out_reward(name: str, compiled: bool, seed: int) -> None:
    if compiled and not exact_kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    game = SCENARIOS[name].game
    s, u1, u2 = steps(name, np.random.default_rng(seed), 200)
    before, exact_kernels.ENABLED = exact_kernels.ENABLED, compiled
    try:
        both = game.rewards(s, u1, u2)
        r1, r2, safe = game.rewards_and_step_safety(s, u1, u2)
        for player in (1, 2):
            expect = reference(game, player, s, u1, u2)
            np.testing.assert_array_equal(game.reward(player, s, u1, u2), expect)
            np.testing.assert_array_equal(both[player - 1], expect)
            np.testing.assert_array_equal((r1, r2)[player - 1], expect)
        exact_kernels.ENABLED = False
        np.testing.assert_array_equal(safe, game.step_is_safe(s, u1, u2, 0))
    finally:
        exact_kernels.ENABLED = before
