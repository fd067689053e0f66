"""The compiled level-0 planner (chmpc.scenarios.level0_kernels) held to the numpy planner.

On random reachable states of every scenario (and states with the other car moved next to
the own car, where the frozen check decides), the sequence totals are the numpy path's floats
bit for bit and level 0 the same one-hot rows; also with the human's comfort weight, N = 2
and N = 4, and other |U|. A scenario subclass that changes a method the spec mirrors is
planned by numpy; non-finite positions are refused as by the numpy path.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import reachable_states
from chmpc.core.errors import ConfigError
from chmpc.scenarios import PAPER_SCENARIOS, exact_kernels, load_scenario
from chmpc.scenarios.intersection import IntersectionGame

pytestmark = pytest.mark.skipif(not exact_kernels.AVAILABLE, reason="numba is not installed")
PROPS = settings(max_examples=12, deadline=None)
VARIANTS = {
    "packaged": None,
    "comfort": {"reward": {"human_comfort_weight": 0.5}},
    "N2": {"solver": {"horizon": 2}},
    "N4": {"solver": {"horizon": 4, "discount": 0.9}},
}
GAMES = {(name, v): load_scenario(name, o).game for name in PAPER_SCENARIOS for v, o in VARIANTS.items()}
SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}


def numpy_path(fn, *args):  # noqa: ANN001, ANN002, ANN201
    before, exact_kernels.ENABLED = exact_kernels.ENABLED, False
    try:
        return fn(*args)
    finally:
        exact_kernels.ENABLED = before


def states(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """Campaign starts and 0-4 random steps; a third with the other car put near the own."""
    s = reachable_states(SCENARIOS[name], rng, n, 4)
    near = rng.random(n) < 0.35
    own = rng.integers(0, 2, n) * 3
    s[near, 3 - own[near]] = s[near, own[near]] + rng.integers(-24, 25, near.sum()) * 0.5
    s[near, 4 - own[near]] = np.where(name == "intersection", s[near, 4 - own[near]], s[near, own[near] + 1])
    return s


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@PROPS
@given(seed=st.integers(0, 2**32 - 1), player=st.integers(1, 2))
def test_level0_totals_are_the_numpy_ones(name: str, variant: str, seed: int, player: int) -> None:
    game = GAMES[(name, variant)]
    assert game._compiled_level0(player) is not None
    s = states(name, np.random.default_rng(seed), 40)
    got = game._level0_values(player, s)
    expect = numpy_path(game._level0_values, player, s)
    assert np.array_equal(got.view(np.int64), expect.view(np.int64))
    np.testing.assert_array_equal(game.level0_policy(player, s), numpy_path(game.level0_policy, player, s))


class OtherReward(IntersectionGame):
    """A subclass with its own reward: the packaged spec does not describe it."""

    def progress(self, player: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 2.0 * super().progress(player, x, y)


def test_a_subclass_that_changes_the_reward_is_planned_by_numpy() -> None:
    game = OtherReward(load_scenario("intersection").config)
    assert game._compiled_level0(1) is None and game._compiled_level0(2) is None
    s = states("intersection", np.random.default_rng(1), 20)
    np.testing.assert_array_equal(game.level0_policy(2, s), numpy_path(game.level0_policy, 2, s))


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("column", [0, 1, 3, 4])
def test_non_finite_positions_are_refused_as_by_numpy(name: str, column: int) -> None:
    game = SCENARIOS[name].game
    s = states(name, np.random.default_rng(2), 4)
    s[2, column] = np.nan
    for player in (1, 2):
        outcome = []
        for fn in (game.level0_policy, lambda p, x: numpy_path(game.level0_policy, p, x)):
            try:
                fn(player, s)
                outcome.append(None)
            except ConfigError as err:
                outcome.append(str(err))
        assert outcome[0] == outcome[1]
