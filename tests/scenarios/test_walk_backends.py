"""The compiled walk of Props. 1-2 on the driving games (state rows, a graph built on demand):
the pure-sequence tables from the scenario's start equal the numpy walk's, from cold models."""

from __future__ import annotations

import numpy as np
import pytest

from chmpc.engine.backend import AVAILABLE
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction import numba_walk
from chmpc.engine.prediction.backend import walk_backend
from chmpc.engine.prediction.sparse import sequence_tables
from chmpc.scenarios import PAPER_SCENARIOS


@pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_compiled_tables_equal_numpy_tables(scenarios, name) -> None:
    sc = scenarios[name]
    belief = np.asarray(sc.spec.prior)
    cold = LevelKModels(sc.game, sc.spec)
    assert walk_backend(cold, "numba") is numba_walk  # the driving games' safe sets do not change with t
    by_numpy = sequence_tables(LevelKModels(sc.game, sc.spec), sc.x0, belief, backend="numpy")
    compiled = sequence_tables(cold, sc.x0, belief, backend="numba")
    np.testing.assert_allclose(compiled.value, by_numpy.value, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(compiled.safety, by_numpy.safety, rtol=1e-12, atol=1e-12)
    assert np.ptp(compiled.safety) > 0.0  # the constraint tells sequences apart here
