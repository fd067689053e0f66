"""The builder's coded reward store (:mod:`chmpc.engine.reward_codes`) against a dense store:
a float array and a known mask written by plain fancy indexing, compared bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from chmpc.engine.reward_codes import RewardCodes

SPECIAL = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, -1.0, 1.0])


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _random_batches(rng: np.random.Generator, size: int, n_batches: int, n_distinct: int):
    """Batches (flat indices, values) drawn from a pool of n_distinct floats with the special
    ones in it; later batches overwrite some earlier entries."""
    pool = np.concatenate([SPECIAL, rng.normal(size=n_distinct) * 10.0 ** rng.integers(-3, 4, n_distinct)])
    for _ in range(n_batches):
        flat = rng.choice(size, int(rng.integers(0, size + 1)), replace=False)
        yield flat, pool[rng.integers(0, len(pool), len(flat))]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_distinct=st.integers(1, 300))
@example(seed=0, n_distinct=1)
def test_codes_give_back_every_float_put_bit_for_bit(seed: int, n_distinct: int) -> None:
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(1, 6, 4))
    size = int(np.prod(shape))
    store = RewardCodes(shape)
    dense, known = np.zeros(size), np.zeros(size, dtype=np.bool_)
    for flat, values in _random_batches(rng, size, int(rng.integers(1, 5)), n_distinct):
        store.put(flat, values)
        dense[flat], known[flat] = values, True
    np.testing.assert_array_equal(store.known().reshape(-1), known)
    np.testing.assert_array_equal(_bits(store.table()).reshape(-1)[known], _bits(dense)[known])
    assert (_bits(store.table()).reshape(-1)[~known] == 0).all()  # +0.0, as a dense store's zeros
    e, h = rng.integers(0, shape[0], 7), rng.integers(0, shape[1], 7)
    np.testing.assert_array_equal(_bits(store.at(e, h)), _bits(store.table()[e, h]))
    # the distinct values are stored once each (code 0 is "unknown", never a value's)
    assert len(store.values) - 1 == len(np.unique(_bits(store.values[1:])))
    assert store.codes.dtype == np.uint16


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_recoded_rectangle_is_the_rectangle_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(1, 6, 4))
    store = RewardCodes(shape)
    pool = np.concatenate([SPECIAL, rng.normal(size=int(rng.integers(1, 400)))])
    store.put(np.arange(int(np.prod(shape))), pool[rng.integers(0, len(pool), int(np.prod(shape)))])
    ne, nh = int(rng.integers(0, shape[0] + 1)), int(rng.integers(0, shape[1] + 1))
    values, codes = store.recoded(ne, nh)
    np.testing.assert_array_equal(_bits(values[codes]), _bits(store.table()[:ne, :nh]))
    assert len(values) == len(np.unique(_bits(store.table()[:ne, :nh])))  # only the values used
    assert codes.dtype == (np.uint8 if len(values) <= 256 else np.uint16)


def test_recoded_refuses_a_rectangle_with_an_entry_not_computed() -> None:
    store = RewardCodes((2, 2, 1, 1))
    store.put(np.array([0, 1, 2]), np.array([1.0, 2.0, 3.0]))
    assert store.recoded(1, 2)[1].shape == (1, 2, 1, 1)
    with pytest.raises(ValueError, match="not computed"):
        store.recoded(2, 2)


def test_codes_widen_past_65535_distinct_values_and_stay_exact() -> None:
    rng = np.random.default_rng(3)
    shape = (40, 50, 6, 7)  # 84 000 entries, all distinct
    size = int(np.prod(shape))
    values = rng.normal(size=size)
    store = RewardCodes(shape)
    half = size // 2
    store.put(np.arange(half), values[:half])
    assert store.codes.dtype == np.uint16
    store.put(np.arange(half, size), values[half:])
    assert store.codes.dtype == np.uint32
    np.testing.assert_array_equal(_bits(store.table()).reshape(-1), _bits(values))
    out_values, codes = store.recoded(*shape[:2])
    assert codes.dtype == np.uint32
    np.testing.assert_array_equal(_bits(out_values[codes]).reshape(-1), _bits(values))
