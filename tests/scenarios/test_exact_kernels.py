"""The compiled step checks (chmpc.scenarios.exact_kernels) held to the numpy paths bit for bit.

Rows are drawn by a seeded Generator from a drawn seed: on the 0.25 m lattice with integer
speeds and the scenarios' accelerations (the states the games meet, where the exact check's
boundary cases sit: touching cars, frozen others, a car on x_start), and as general floats.
The flags of every row must be equal; for the distance check the least D too (bit for bit).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.scenarios import exact_kernels as kernels
from chmpc.scenarios.exact import (StepPath, highway_step_pair_safe, intersection_step_pair_safe,
                                   merging_step_road_safe, min_distance_sq)

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")
PROPS = settings(max_examples=60, deadline=None)
LANES = (1.8, 5.4)


def numpy_path(fn, *args):  # noqa: ANN001, ANN002, ANN201
    """fn(*args) with the compiled kernels switched off (the numpy reference)."""
    before, kernels.ENABLED = kernels.ENABLED, False
    try:
        return fn(*args)
    finally:
        kernels.ENABLED = before


def paths(rng: np.random.Generator, n: int, lattice: bool, headings: tuple, lanes: bool) -> tuple[StepPath, StepPath]:
    out = []
    for h in headings:
        if lattice:
            x = rng.integers(-120, 121, n) * 0.25
            y = rng.choice(LANES, n) if lanes else rng.integers(-120, 121, n) * 0.25
            v = rng.integers(0, 16, n).astype(np.float64)
            a = rng.choice([-4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0], n)
            v = np.where(rng.random(n) < 0.2, 0.0, v)  # frozen cars (the line case)
            a = np.where(v == 0.0, np.where(rng.random(n) < 0.5, 0.0, a), a)
        else:
            x, y = rng.uniform(-40, 40, n), rng.choice(LANES, n) if lanes else rng.uniform(-40, 40, n)
            v, a = rng.uniform(-15, 15, n), rng.uniform(-6, 6, n)
        y_new = np.where(rng.random(n) < 0.3, np.where(y == LANES[0], LANES[1], LANES[0]), y) if lanes else y
        out.append(StepPath(x, y, v, a, y_new, h))
    return out[0], out[1]


def near(rng: np.random.Generator, p1: StepPath, p2: StepPath) -> tuple[StepPath, StepPath]:
    """p2 moved next to p1 for a third of the rows: the rows where no shortcut decides."""
    close = rng.random(p1.n) < 0.35
    x2 = np.where(close, p1.x + rng.integers(-16, 17, p1.n) * 0.25, p2.x)
    y2 = np.where(close & (p2.y == p2.y_new), p1.y + rng.integers(-16, 17, p1.n) * 0.25, p2.y)
    y2n = np.where(p2.y == p2.y_new, y2, p2.y_new)
    return p1, StepPath(x2, y2, p2.v, p2.a, y2n, p2.heading)


@given(seed=st.integers(0, 2**32 - 1), lattice=st.booleans(),
       headings=st.sampled_from([((1.0, 0.0), (0.0, 1.0)), ((1.0, 0.0), (1.0, 0.0)), ((0.6, 0.8), (-1.0, 0.0))]),
       separation=st.sampled_from([0.0, 1.0, 5.4, 6.0]))
@PROPS
def test_distance_check_is_the_numpy_one(seed: int, lattice: bool, headings: tuple,
                                         separation: float) -> None:
    rng = np.random.default_rng(seed)
    p1, p2 = near(rng, *paths(rng, 400, lattice, headings, lanes=False))
    fast = intersection_step_pair_safe(p1, p2, separation)
    ref = numpy_path(intersection_step_pair_safe, p1, p2, separation)
    assert fast.dtype == ref.dtype and np.array_equal(fast, ref)
    d2_ref, _ = numpy_path(min_distance_sq, p1, p2)
    d2 = np.array([kernels._min_d2(p1.x[i], p1.y[i], p1.v[i], p1.a[i], *p1.heading,
                                   p2.x[i], p2.y[i], p2.v[i], p2.a[i], *p2.heading) for i in range(p1.n)])
    assert np.array_equal(d2.view(np.int64), d2_ref.view(np.int64))


@given(seed=st.integers(0, 2**32 - 1), lattice=st.booleans(), c=st.sampled_from([0.0, 0.25, 0.5, 1.0]),
       separation=st.sampled_from([0.0, 4.0, 8.0]))
@PROPS
def test_highway_check_is_the_numpy_one(seed: int, lattice: bool, c: float,
                                        separation: float) -> None:
    rng = np.random.default_rng(seed)
    p1, p2 = near(rng, *paths(rng, 400, lattice, ((1.0, 0.0), (1.0, 0.0)), lanes=True))
    args = (p1, p2, separation, 3.6, 1e-9, c)
    fast = highway_step_pair_safe(*args)
    assert np.array_equal(fast, numpy_path(highway_step_pair_safe, *args))


@given(seed=st.integers(0, 2**32 - 1), lattice=st.booleans(), c=st.sampled_from([0.0, 0.25, 0.5, 1.0]))
@PROPS
def test_merging_road_check_is_the_numpy_one(seed: int, lattice: bool, c: float) -> None:  # noqa: ANN001
    rng = np.random.default_rng(seed)
    p1, _ = paths(rng, 400, lattice, ((1.0, 0.0), (1.0, 0.0)), lanes=True)
    x_start, x_end = -5.0, 12.5
    on_edge = rng.random(p1.n) < 0.2  # starting on x_start or x_end exactly
    x = np.where(on_edge, np.where(rng.random(p1.n) < 0.5, x_start, x_end), p1.x)
    p1 = StepPath(x, p1.y, p1.v, p1.a, p1.y_new, p1.heading)
    args = (p1, x_start, x_end, 3.6, c)
    assert np.array_equal(merging_step_road_safe(*args), numpy_path(merging_step_road_safe, *args))


def test_distance_check_refuses_lane_changes_as_the_numpy_path() -> None:
    p1 = StepPath([0.0], [0.0], [1.0], [0.0], [3.0], (1.0, 0.0))
    p2 = StepPath([1.0], [0.0], [0.0], [0.0], [0.0], (0.0, 1.0))
    from chmpc.core.errors import ConfigError
    with pytest.raises(ConfigError, match="y_new"):
        intersection_step_pair_safe(p1, p2, 5.0)
