"""The bulk builder's shortcuts held to the plain computation.

Level 0 planned on demand, held to level 0 planned on every state.

Without ``keep_w`` the builder plans pi^{i,0} on the whole rectangle the model against it
reads in full (P_d0) and, deeper, only at the successors its W_{N-1}, ..., W_1 read (the other
player's every action, level 0's actions of positive probability); ``keep_w`` plans every
state of the rectangle (all W_m kept in full). Both must give the same pi^{i,k} and Q^{i,k}
bit for bit at every state, the same level 0 wherever it was planned, the same reward
entries where both computed them, and the on-demand build must plan fewer keys. A level 0
that is not one-hot (a driving game whose level 0 splits its weight over two actions)
exercises the several-successor case.

The reward entries still needed (a compiled pass) are the numpy masks' np.nonzero, in order
(as flat indices); level 0's rows read per key (a compiled pass) are the numpy gathers.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

from chmpc import LevelKModels
from chmpc.engine import lattice_kernels as lk
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.lattice import build_lattice
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario
from chmpc.scenarios.intersection import IntersectionGame

SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}
BACKEND = "numba" if AVAILABLE else "numpy"


class SplitLevel0(IntersectionGame):
    """The intersection with a level 0 that puts 0.75 on its plan's first action and 0.25 on
    the next action (cyclically): still a function of level0_columns, no longer one-hot."""

    def level0_policy(self, player: int, states: np.ndarray) -> np.ndarray:
        one_hot = super().level0_policy(player, states)
        return 0.75 * one_hot + 0.25 * np.roll(one_hot, 1, axis=1)


def starts_of(sc, rng: np.random.Generator, n: int) -> np.ndarray:  # noqa: ANN001
    return np.array([sc.definition.starts.sample(rng, sc) for _ in range(n)])


def assert_same_tables(game, spec, starts: np.ndarray, depth: int) -> None:  # noqa: ANN001
    lazy = build_lattice(game, spec, starts, depth, backend=BACKEND, ego_steps=True)
    full = build_lattice(game, spec, starts, depth, backend=BACKEND, ego_steps=True, keep_w=True)
    assert set(lazy.policy) == set(full.policy) and set(lazy.level0) == set(full.level0)
    for key in lazy.policy:
        for a, b in ((lazy.policy[key], full.policy[key]), (lazy.q[key], full.q[key])):
            np.testing.assert_array_equal(a.ok, b.ok, err_msg=str(key))
            np.testing.assert_array_equal(a.values, b.values, err_msg=str(key))
    for player, table in lazy.level0.items():
        assert full.level0[player].ok.all()
        np.testing.assert_array_equal(table.values[table.ok], full.level0[player].values[table.ok])
        assert np.isnan(table.values[~table.ok]).all()
    for player, store in lazy.rewards.items():
        both = store.known() & full.rewards[player].known()
        np.testing.assert_array_equal(store.table()[both], full.rewards[player].table()[both])
    np.testing.assert_array_equal(lazy.safe, full.safe)
    assert lazy.entries["level0"] < full.entries["level0"]


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@fast(2)
@given(seed=st.integers(0, 2**32 - 1), depth=st.integers(0, 1), n_starts=st.integers(1, 2))
def test_level0_on_demand_gives_the_same_tables(name, seed, depth, n_starts):  # noqa: ANN001
    sc = SCENARIOS[name]
    assert_same_tables(sc.game, sc.spec, starts_of(sc, np.random.default_rng(seed), n_starts), depth)


def test_level0_on_demand_follows_every_action_of_a_mixed_level0():
    sc = SCENARIOS["intersection"]
    game = SplitLevel0(sc.config)
    starts = starts_of(sc, np.random.default_rng(3), 2)
    assert_same_tables(game, sc.spec, starts, 1)
    tab = build_lattice(game, sc.spec, starts, 1, backend=BACKEND)  # and the memo's numbers
    ref = LevelKModels(game, sc.spec, backend=BACKEND)
    rng = np.random.default_rng(4)
    for (player, k), table in tab.policy.items():
        e, h = np.nonzero(table.ok)
        pick = rng.choice(len(e), 10, replace=False)
        np.testing.assert_array_equal(table.values[e[pick], h[pick]], ref.policy(player, k, tab.rows(e[pick], h[pick])))


@pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")
@fast(30)
@given(seed=st.integers(0, 2**32 - 1), player=st.integers(1, 2), every=st.booleans(),
       a1=st.integers(1, 4), a2=st.integers(1, 4))
def test_needed_entries_are_the_masks_nonzero(seed, player, every, a1, a2):  # noqa: ANN001
    rng = np.random.default_rng(seed)
    ne, nh = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    a_other = a2 if player == 1 else a1
    pi = np.where(rng.random((ne, nh, a_other)) < 0.5, 0.0, rng.random((ne, nh, a_other)))
    pi[rng.random((ne, nh)) < 0.2] = np.nan
    pi_ok = ~np.isnan(pi).any(axis=2)
    codes = (rng.random((ne + 2, nh + 3, a1, a2)) < 0.3) * rng.integers(1, 70_000, (ne + 2, nh + 3, a1, a2))
    e0 = int(rng.integers(0, ne))
    e1, n_h = int(rng.integers(e0, ne + 1)), int(rng.integers(0, nh + 1))
    for dtype in (np.uint16, np.uint32):  # code 0: not known; the codes widen past 65 535 values
        known = codes.astype(dtype)
        got = lk.needed_entries_compiled(player, pi, pi_ok, known, e0, e1, n_h, every)
        expect = lk.needed_entries_numpy(player, pi, pi_ok, known, e0, e1, n_h, every)
        np.testing.assert_array_equal(got, expect)
        assert np.all(np.diff(got) > 0) and not known.reshape(-1)[got].any()


class StricterSafety(IntersectionGame):
    """The intersection with a step safety of its own (unsafe also whenever the ego brakes
    hardest): the builder must report this game's flags, not the ones its rewards read."""

    def step_is_safe(self, states, u1, u2, t):  # noqa: ANN001, ANN201
        return super().step_is_safe(states, u1, u2, t) & (np.asarray(u1) != 0)


@pytest.mark.parametrize("name, stricter", [(name, False) for name in PAPER_SCENARIOS] + [("intersection", True)])
def test_step_safety_from_the_reward_passes_is_step_is_safe(name, stricter):  # noqa: ANN001
    """The ego's step safety on P_depth, filled by the reward passes, is game.step_is_safe at
    every entry."""
    sc = SCENARIOS[name]
    game = StricterSafety(sc.config) if stricter else sc.game
    tab = build_lattice(game, sc.spec, starts_of(sc, np.random.default_rng(8), 2), 1, backend=BACKEND, ego_steps=True)
    ne, nh = tab.rect(1)
    a1, a2 = game.n_actions
    e, h, u1, u2 = (g.ravel() for g in np.indices((ne, nh, a1, a2)))
    expect = game.step_is_safe(tab.rows(e, h), u1, u2, 0)
    assert tab.safe.shape == (ne, nh, a1, a2)
    np.testing.assert_array_equal(tab.safe.ravel(), expect.astype(np.int8))
    assert 0 < expect.sum() < expect.size


@pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")
@fast(20)
@given(seed=st.integers(0, 2**32 - 1))
def test_keyed_rows_are_the_gathers(seed):  # noqa: ANN001
    rng = np.random.default_rng(seed)
    ke, kh, a = (int(rng.integers(1, 6)) for _ in range(3))
    ne, nh = int(rng.integers(0, 9)), int(rng.integers(0, 9))
    grid = rng.random((ke, kh, a))
    key_e, key_h = rng.integers(0, ke, ne), rng.integers(0, kh, nh)
    ok = rng.random((ne, nh)) < 0.6
    got, expect = np.empty((ne, nh, a)), np.empty((ne, nh, a))
    lk.keyed_rows_compiled(grid, key_e, key_h, ok, got)
    lk.keyed_rows_numpy(grid, key_e, key_h, ok, expect)
    np.testing.assert_array_equal(got, expect)
