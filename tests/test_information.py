"""The information bounds (:mod:`chmpc.engine.information`) against the paper's literal dense
formulas (Props. 1-2 written as matrices, one pure sequence at a time) and plain loops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from strategies import beliefs, cases, dense_of, fast, library_pi2, models_of

from chmpc.engine.decision import SolverOptions
from chmpc.engine.information import information_bounds, level_tables
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.dense import dense_safety, dense_value
from chmpc.engine.prediction.sparse import sequence_tables
from chmpc.scenarios import load_scenario


def _reference(case, x: int, b: np.ndarray) -> tuple[list, float | None, float | None, float]:
    """(per level, informed, blind, evpi) by enumerating every pure sequence through the dense
    model, with plain loops for the maxima."""
    models = models_of(case)
    dense = dense_of(case, library_pi2(models, case))
    n, a1 = case.spec.horizon, case.A1
    floor = 1.0 - case.spec.epsilon - SolverOptions().feasibility_tol
    levels = tuple(case.spec.levels)
    seqs = list(itertools.product(range(a1), repeat=n))
    v = np.zeros((len(levels), len(seqs)))
    s = np.zeros((len(levels), len(seqs)))
    for i in range(len(levels)):
        onehot = np.eye(len(levels))[i]
        for j, seq in enumerate(seqs):
            gamma = np.eye(a1)[list(seq)]
            v[i, j] = dense_value(dense, x, onehot, gamma)
            s[i, j] = dense_safety(dense, x, onehot, gamma)
    per_level = []
    for i in range(len(levels)):
        best = None
        for j in range(len(seqs)):
            if s[i, j] >= floor and (best is None or v[i, j] > best):
                best = v[i, j]
        per_level.append(best)
    informed = None if any(p is None for bk, p in zip(b, per_level) if bk > 0) else \
        sum(bk * p for bk, p in zip(b, per_level) if bk > 0)
    blind = None
    for j in range(len(seqs)):
        mv, ms = float(b @ v[:, j]), float(b @ s[:, j])
        if ms >= floor and (blind is None or mv > blind):
            blind = mv
    evpi = sum(bk * v[i].max() for i, bk in enumerate(b)) - max(float(b @ v[:, j]) for j in range(len(seqs)))
    return per_level, informed, blind, evpi


def _close(got: float | None, want: float | None) -> bool:
    return (got is None and want is None) or (got is not None and want is not None
                                              and abs(got - want) <= 1e-9 * max(1.0, abs(want)))


@fast(40)
@given(case=cases(max_states=5, max_a1=3, max_a2=3, max_horizon=3), data=beliefs(2))
def test_the_bounds_are_the_literal_formulas_maximized_by_enumeration(case, data) -> None:
    b = data if len(case.spec.levels) == 2 else np.full(len(case.spec.levels), 1.0 / len(case.spec.levels))
    x = 0
    got = information_bounds(models_of(case), case.game.row(x), b)
    per_level, informed, blind, evpi = _reference(case, x, b)
    assert all(_close(g, w) for g, w in zip(got.per_level, per_level)), (got.per_level, per_level)
    assert _close(got.informed, informed) and _close(got.blind, blind)
    assert abs(got.evpi - evpi) <= 1e-9 * max(1.0, abs(evpi)) and got.evpi >= -1e-9


@fast(20)
@given(case=cases(max_states=5, max_a1=3, max_a2=3, max_horizon=3))
def test_a_known_level_is_worth_nothing(case) -> None:
    for i in range(len(case.spec.levels)):
        got = information_bounds(models_of(case), case.game.row(0), np.eye(len(case.spec.levels))[i])
        assert got.evpi == 0.0
        assert got.informed == got.blind == got.per_level[i] and (got.gap is None or got.gap == 0.0)


@pytest.mark.parametrize("name", ["intersection", "merging"])
def test_a_beliefs_tables_are_the_mixture_of_the_levels_tables(name: str) -> None:
    sc = load_scenario(name)
    models = LevelKModels(sc.game, sc.spec)
    per = level_tables(models, sc.x0)
    for b in (np.array([0.5, 0.5]), np.array([0.2, 0.8])):
        mixed = sequence_tables(models, sc.x0, b)
        np.testing.assert_allclose(mixed.value, b[0] * per[1].value + b[1] * per[2].value, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(mixed.safety, b[0] * per[1].safety + b[1] * per[2].safety, rtol=0, atol=1e-12)
    bounds = information_bounds(models, sc.x0, np.array([0.5, 0.5]))
    assert bounds.evpi >= 0.0 and bounds.levels == (1, 2)


def test_a_belief_of_the_wrong_length_is_refused() -> None:
    sc = load_scenario("intersection")
    with pytest.raises(ValueError, match="belief"):
        information_bounds(LevelKModels(sc.game, sc.spec), sc.x0, np.array([1.0]))
