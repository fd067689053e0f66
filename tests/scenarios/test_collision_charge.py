"""The collision charge C of the models' reward under the exact check (chmpc.scenarios.base).

Step k is charged iff x_k is unsafe (the paper's count at a sample instant) or x_{k-1} is safe
and the step leaves Omega somewhere in between. The reference here reads the violation off a
dense time series of the step (2048 sub-steps, the lane-change instant's lane combinations
merged), literally: charged iff the end sample is unsafe or the series enters the unsafe set
from a safe instant. The two agree except where a step starts in violation, leaves it and
dips back in before a safe end: the definition charges such a step nothing (its violation
was charged at its start), the literal count once more; those rows are checked apart.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.scenarios import CheckPoints, load_scenario
from chmpc.scenarios.base import Motion, car_points

from test_exact import random_steps

DENSE = 2048
GAMES = {name: load_scenario(name).game for name in ("intersection", "overtaking", "merging")}


def charged_by_reward(game, player: int, s: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """Whether game.reward subtracted C: reward = progress(x') - C charged - P masked."""
    nxt = game.step(s, u1, u2)
    i = 3 * (player - 1)
    own = u1 if player == 1 else u2
    masked = ~game.available_actions(player, s)[np.arange(len(s)), own]
    charge = game.progress(player, nxt[:, i], nxt[:, i + 1]) - game.mask_penalty * masked - game.reward(player, s, u1, u2)
    charged = np.isclose(charge, game.collision_penalty, rtol=0.0, atol=1e-6)  # progress rounds
    assert np.all(charged | np.isclose(charge, 0.0, rtol=0.0, atol=1e-6))
    return charged


def omega(game, player: int, x1, y1, x2, y2) -> np.ndarray:  # noqa: ANN001
    """Omega as player ``player`` is charged for it: the ego all of it, the human the pair part."""
    ok = game.pair_safe(x1, y1, x2, y2)
    return ok & game.road_safe(x1, y1) if player == 1 else ok


def dense_series(game, player: int, s, u1, u2) -> np.ndarray:  # noqa: ANN001
    """Safe-or-not at t = 0 and at DENSE instants of (0, 1], in time order: (n, instants)."""
    checks = CheckPoints.from_config(SimpleNamespace(check="between_samples", substeps=DENSE,
                                                     lane_change_at=game.safety.lane_change_at), lane_changes=True)
    m1 = Motion.of(game.cars[0], s[:, 1], s[:, 2], u1)
    m2 = Motion.of(game.cars[1], s[:, 4], s[:, 5], u2)
    x1, y1 = car_points(game.cars[0], s[:, 0], s[:, 1], s[:, 2], m1, checks, checks.new1)
    x2, y2 = car_points(game.cars[1], s[:, 3], s[:, 4], s[:, 5], m2, checks, checks.new2)
    ok = omega(game, player, x1, y1, x2, y2)
    instants = [ok[:, checks.tau == t].all(axis=1) for t in np.unique(checks.tau)]
    start = omega(game, player, s[:, 0], s[:, 1], s[:, 3], s[:, 4])
    return np.stack([start, *instants], axis=1)


@pytest.mark.parametrize("name", sorted(GAMES))
@pytest.mark.parametrize("player", [1, 2])
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_charge_counts_each_violation_as_defined(name: str, player: int, seed: int) -> None:
    game = GAMES[name]
    s, u1, u2 = random_steps(game, np.random.default_rng(seed), 3000)
    charged = charged_by_reward(game, player, s, u1, u2)
    series = dense_series(game, player, s, u1, u2)
    nxt = game.step(s, u1, u2)
    end_ok = omega(game, player, nxt[:, 0], nxt[:, 1], nxt[:, 3], nxt[:, 4])
    enters = (series[:, :-1] & ~series[:, 1:]).any(axis=1)
    literal = ~end_ok | enters
    runs_on = ~series[:, 0] & end_ok  # starts in violation, ends safe
    # a dip the dense series misses is still charged (the check is exact): charged >= literal
    assert np.all(charged[~runs_on] >= literal[~runs_on])
    if name != "intersection":  # on the highway's lattice the dense instants see every dip
        assert np.array_equal(charged[~runs_on], literal[~runs_on])
    assert not charged[runs_on].any()


@pytest.mark.parametrize("name", sorted(GAMES))
def test_a_persistent_violation_is_charged_at_every_sample(name: str) -> None:
    game = GAMES[name]
    s, u1, u2 = random_steps(game, np.random.default_rng(3), 5000)
    nxt = game.step(s, u1, u2)
    unsafe_end = ~omega(game, 1, nxt[:, 0], nxt[:, 1], nxt[:, 3], nxt[:, 4])
    assert unsafe_end.any()
    assert charged_by_reward(game, 1, s, u1, u2)[unsafe_end].all()


def test_a_cut_in_straddling_a_sample_is_charged_once() -> None:
    """The ego cuts in 6 m ahead of the human (unsafe at the sample), then pulls away: the
    exact check finds both steps unsafe, the charge counts the violation once."""
    game = GAMES["overtaking"]
    keep, change = 4, 5  # (-2, -2, 0, 0, 2, 2) x (keep, change, ...): +2 and keep, +2 and change lane
    still = 1
    x0 = np.array([[3.0, 5.4, 10.0, 0.0, 1.8, 8.0]])
    x1 = game.step(x0, np.array([change]), np.array([still]))
    assert not omega(game, 1, *x1[0, [0, 1, 3, 4]])  # 6 m ahead in the human's lane
    u_a, u_b = np.array([keep]), np.array([still])
    assert not game.step_is_safe(x0, np.array([change]), u_b, 0)[0]
    assert not game.step_is_safe(x1, u_a, u_b, 0)[0]  # the violation runs on past the sample
    x2 = game.step(x1, u_a, u_b)
    assert omega(game, 1, *x2[0, [0, 1, 3, 4]])
    assert charged_by_reward(game, 1, x0, np.array([change]), u_b)[0]
    assert not charged_by_reward(game, 1, x1, u_a, u_b)[0]
