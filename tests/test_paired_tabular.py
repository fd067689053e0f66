"""The driving game with several humans tabulated from a start (chmpc.scenarios.paired_tabular):
its lattices, its pairwise decisions against the driving engine's, its joint model at M = 1
against the pairwise one, and its joint ego level 0 against the crossing's level-0 ego."""

from __future__ import annotations

import numpy as np
import pytest

from chmpc.core.errors import ConfigError
from chmpc.engine.multi import JointModels, PairwiseModels, decide_joint, decide_pairwise
from chmpc.scenarios.base import car_step
from chmpc.scenarios.crossing import CrossingStarts, crossing_spec, load_crossing, make
from chmpc.scenarios.paired_tabular import car_lattice, tabulate
from chmpc.studies.crossing_egos import Level0Ego

SAMPLED = {"safety": {"check": "sample_instants"}, "solver": {"horizon": 2}}


def crossing(m: int):
    humans = [{"position": -25.0 - 12.0 * j, "speed": 8} for j in range(m)]
    config = load_crossing(overrides={**SAMPLED, "initial": {"humans": humans}})
    game, x0 = make(config)
    return game, x0, crossing_spec(config)


def test_a_car_lattice_holds_what_its_actions_reach_and_absorbs_at_depth() -> None:
    game, x0, _ = crossing(1)
    car = game.pair.cars[0]
    rows, nxt = car_lattice(car, x0[:3], 3)
    assert np.array_equal(rows[0], x0[:3]) and len(np.unique(rows, axis=0)) == len(rows)
    depth = {0: 0}
    for i in range(len(rows)):  # breadth first: a row's successors come later, one step deeper
        succ = car_step(car, np.repeat(rows[i:i + 1], car.actions.n, axis=0), np.arange(car.actions.n))
        if i in depth and depth[i] < 3:
            assert np.array_equal(rows[nxt[i]], succ)
            for k in nxt[i]:
                depth.setdefault(int(k), depth[i] + 1)
        else:
            assert np.all(nxt[i] == i)  # first reached at depth 3: absorbing
    assert set(depth) == set(range(len(rows)))


@pytest.mark.parametrize("m", [1, 2])
def test_pairwise_decisions_on_the_tables_are_the_driving_engines(m: int) -> None:
    game, x0, spec = crossing(m)
    driving = PairwiseModels(game, spec)
    rng = np.random.default_rng(m)
    for x in [x0] + [CrossingStarts().sample(rng, game) for _ in range(2)]:
        tab = tabulate(game, x, 3)
        root = tab.index_of(x)
        for b in (np.array([0.5, 0.5]), np.array([0.9, 0.1])):
            beliefs = (b,) * m
            d = decide_pairwise(driving, x, beliefs).decision
            t = decide_pairwise(PairwiseModels(tab, spec), root, beliefs).decision
            assert np.array_equal(t.gamma, d.gamma)
            assert abs(t.value - d.value) <= 1e-12 and abs(t.safety - d.safety) <= 1e-12


def test_with_one_human_the_joint_model_is_the_pairwise_one() -> None:
    game, x0, spec = crossing(1)
    rng = np.random.default_rng(5)
    for x in [x0] + [CrossingStarts().sample(rng, game) for _ in range(2)]:
        tab = tabulate(game, x, 3)
        root = tab.index_of(x)
        for b in (np.array([0.5, 0.5]), np.array([0.2, 0.8])):
            p = decide_pairwise(PairwiseModels(tab, spec), root, (b,)).decision
            j = decide_joint(JointModels(tab, spec), root, (b,))
            j = getattr(j, "decision", j)
            assert np.allclose(j.gamma, p.gamma, atol=1e-12) and abs(j.value - p.value) <= 1e-9


def test_the_joint_ego_level0_is_the_level0_ego_of_the_whole_state() -> None:
    game, x0, spec = crossing(2)
    tab = tabulate(game, x0, 2)
    ego = Level0Ego(game, spec)
    rng = np.random.default_rng(0)
    shape = tab.n_states
    for flat in rng.choice(int(np.prod(shape)), size=40, replace=False):
        idx = np.unravel_index(int(flat), shape)
        state = np.concatenate([tab.blocks[p][idx[p]] for p in range(3)])
        level0 = tab.joint.level0[0][int(flat)]
        assert level0.sum() == 1.0 and int(np.argmax(level0)) == ego.decide(state, 0).action


def test_tabulating_asks_the_sample_instant_check_and_known_states() -> None:
    game, x0 = make(load_crossing())  # the exact check between samples
    with pytest.raises(ConfigError, match="safety.check"):
        tabulate(game, x0, 2)
    game, x0, _ = crossing(1)
    tab = tabulate(game, x0, 1)
    far = x0.copy()
    far[0] += 100.0
    with pytest.raises(ConfigError, match="state"):
        tab.index_of(far)
