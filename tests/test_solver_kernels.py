"""The compiled solver kernels (chmpc.engine.solver.compiled) against the numpy steps of chmpc.engine.solver.steps.

Where numba is not installed the kernels are plain Python functions and these tests check the
same loops interpreted. On continuous random tables ties have probability zero, so the two
backends must take the same steps and agree to rounding; on tables with ties (binary or coarse
safety) only the invariants are asserted.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast, tables_fg

import chmpc.engine.decision as D
import chmpc.engine.solver.steps as S
from chmpc.engine.solver import compiled as K


def _random_gamma(rng: np.random.Generator, n: int, a: int, sparse: bool = False) -> np.ndarray:
    g = rng.random((n, a)) ** 3
    if sparse:
        g[rng.random((n, a)) < 0.4] = 0.0
        g[np.arange(n), rng.integers(0, a, n)] += 0.1
    return g / g.sum(axis=1, keepdims=True)


def _continuous(a: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-5, 5, (a,) * n), rng.random((a,) * n)


sizes = st.tuples(st.integers(1, 5), st.integers(1, 4), st.integers(0, 2**32 - 1))


@fast(80)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0))
def test_simplex_lp_is_best_on_simplex(fg, level):
    f, g = fg
    fv, gv = f.ravel(), g.ravel()
    p = D.best_on_simplex(fv, gv, level)
    value, i, j, theta = K.simplex_lp(fv, gv, level)
    if p is None:
        assert i == -1
        return
    kernel_p = np.zeros(len(fv))
    kernel_p[i] += theta
    kernel_p[j] += 1.0 - theta
    np.testing.assert_allclose(kernel_p, p, atol=1e-12)  # the same optimum, ties broken alike
    assert value == pytest.approx(float(p @ fv), abs=1e-12)


@fast(60)
@given(tables_fg(max_a=4, max_n=4), st.floats(0.0, 1.0))
def test_one_step_mixes_are_the_numpy_ones(fg, level):
    f, g = fg
    expected = S._NumpyOps.one_step_mixes(f, g, level)
    got = S._CompiledOps.one_step_mixes(f, g, level)
    np.testing.assert_allclose(got, expected, atol=1e-12)


@fast(60)
@given(sizes, st.integers(1, 70), st.booleans())
def test_multilinear_many_and_gradients_are_the_numpy_forms(size, count, sparse):
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    rng = np.random.default_rng(seed + 1)
    gammas = np.stack([_random_gamma(rng, n, a, sparse) for _ in range(count)])
    values, safety = K.multilinear_many(f.ravel(), g.ravel(), gammas)
    np.testing.assert_allclose(values, D.multilinear_batch(f[None], gammas)[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(safety, [D.multilinear(g, gm) for gm in gammas], rtol=1e-12, atol=1e-12)
    grad_f, grad_g = K.gradients(f.ravel(), g.ravel(), gammas[0])
    np.testing.assert_allclose(grad_f, D.multilinear_grad(f, gammas[0]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(grad_g, D.multilinear_grad(g, gammas[0]), rtol=1e-12, atol=1e-12)


@fast(80)
@given(sizes, st.floats(0.0, 1.0), st.booleans())
def test_kkt_test_and_coordinate_ascent_are_the_numpy_ones(size, level, sparse):
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    gamma = _random_gamma(np.random.default_rng(seed + 2), n, a, sparse)
    assert K.is_kkt_point(f.ravel(), g.ravel(), gamma, level, 1e-9) == D.is_kkt_point(f, g, gamma, level)
    start = D.pure_gamma(np.unravel_index(int(np.argmax(np.where(g >= level, f, -np.inf))), f.shape), a)
    if not (g >= level).any():
        return
    got = K.coordinate_ascent(f.ravel(), g.ravel(), start, level, 50)
    np.testing.assert_allclose(got, S._coordinate_ascent(f, g, start, level, 50), atol=1e-9)


@fast(150)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0), st.integers(0, 2**32 - 1))
def test_pair_exchange_improves_to_a_kkt_point(fg, level, seed):
    """From a feasible rule: stays feasible, never loses value, and ends at a KKT point unless
    it stops on a violation inside one block or gains nothing more (then CA or SLSQP go on)."""
    f, g = fg
    a = f.shape[0]
    feasible = np.flatnonzero(g.ravel() >= level)
    if len(feasible) == 0:
        return
    rng = np.random.default_rng(seed)
    start = D.pure_gamma(np.unravel_index(int(rng.choice(feasible)), f.shape), a)
    start = S._coordinate_ascent(f, g, start, level, 50)
    v0, _ = K.multilinear_many(f.ravel(), g.ravel(), start[None])
    got = K.pair_exchange(f.ravel(), g.ravel(), start, level, 1e-9, 200)
    v1, s1 = K.multilinear_many(f.ravel(), g.ravel(), got[None])
    np.testing.assert_allclose(got.sum(axis=1), 1.0, atol=1e-12)
    assert (got >= 0.0).all()
    assert s1[0] >= level - 1e-9
    assert v1[0] >= v0[0] - 1e-12
    assert v1[0] <= D.lp_bound(f.ravel(), g.ravel(), level - 1e-9)[0] + 1e-9


# Coordinate ascent from the best pure sequence stops at [[0, 1/9, 8/9], [1, 0, 0]]: each
# block is optimal with the other fixed, but the blocks price safety differently, so shifting
# safety between them gains value. The KKT point [[0, 0, 1], [50/51, 0, 1/51]] is worth 1.79137.
STUCK_F = np.array([[-4.02, 2.41, 1.51], [1.07, -4.66, -0.71], [1.85, -3.44, -1.14]])
STUCK_G = np.array([[0.02, 0.08, 0.22], [0.41, 0.46, 0.88], [0.32, 0.02, 0.83]])
STUCK_LEVEL = 0.33


def test_pair_exchange_reaches_the_kkt_point_block_ascent_misses():
    f, g, level = STUCK_F, STUCK_G, STUCK_LEVEL
    start = D.pure_gamma(np.unravel_index(int(np.argmax(np.where(g >= level, f, -np.inf))), f.shape), 3)
    stuck = S._coordinate_ascent(f, g, start, level, 100)
    np.testing.assert_allclose(stuck, [[0, 1 / 9, 8 / 9], [1, 0, 0]], atol=1e-12)
    assert not D.is_kkt_point(f, g, stuck, level)
    got = K.pair_exchange(f.ravel(), g.ravel(), stuck, level, 1e-9, 200)
    np.testing.assert_allclose(got, [[0, 0, 1], [50 / 51, 0, 1 / 51]], atol=1e-12)
    assert D.is_kkt_point(f, g, got, level)
    assert D.multilinear(f, got) == pytest.approx((50 * 1.85 - 1.14) / 51, abs=1e-12)
    assert D.multilinear(g, got) == pytest.approx(level, abs=1e-12)
    for backend in ("numpy", "numba") if K.AVAILABLE else ("numpy",):
        d = D.solve_tables(f, g, 1.0 - level, D.SolverOptions(backend=backend, polish=False))
        assert d.value == pytest.approx((50 * 1.85 - 1.14) / 51, abs=1e-12)


@fast(120)
@given(sizes, st.floats(0.0, 1.0))
def test_backends_decide_alike(size, epsilon):
    """On continuous random tables both backends take the same steps: the same decision to rounding."""
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    by_numpy = D.solve_tables(f, g, epsilon, D.SolverOptions(backend="numpy"))
    compiled = D.solve_tables(f, g, epsilon, D.SolverOptions(backend="numba" if K.AVAILABLE else "numpy"))
    assert compiled.feasible == by_numpy.feasible
    assert compiled.value == pytest.approx(by_numpy.value, abs=1e-9)
    assert compiled.safety == pytest.approx(by_numpy.safety, abs=1e-9)
    np.testing.assert_allclose(compiled.gamma, by_numpy.gamma, atol=1e-6)


def test_backend_option_is_validated():
    with pytest.raises(ValueError, match="backend"):
        D.SolverOptions(backend="fortran")
    if not K.AVAILABLE:
        with pytest.raises(ValueError, match="numba"):
            D.SolverOptions(backend="numba")


@fast(150)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0), st.floats(0.0, 1e-6))
def test_search_in_one_call_is_the_sequence_of_steps(fg, level, tol):
    """The fused search kernel against the same steps called one by one from Python
    (decision._search on the compiled kernels): bit for bit, ties included (binary and
    coarse safety tables), and against the numpy steps' bounds."""
    f, g = fg
    level = min(level, float(g.max()))  # some pure sequence reaches it, as solve_tables ensures
    fused = S._CompiledOps.search(f, g, level, tol, 100)
    steps = S._CompiledOps.search_by_steps(f, g, level, tol, 100)
    assert np.array_equal(fused[0], steps[0])
    assert fused[1:] == steps[1:]
    gamma, value, safety, upper, lower, _ = fused
    by_numpy = S._NumpyOps.search(f, g, level, tol, 100)
    assert upper == pytest.approx(by_numpy[3], abs=1e-12) and lower == by_numpy[4]
    assert value == pytest.approx(D.multilinear(f, gamma), abs=1e-12)
    assert safety == pytest.approx(D.multilinear(g, gamma), abs=1e-12)
    assert safety >= level - tol
    assert lower - 1e-12 <= value <= upper + 1e-12


def test_pair_exchange_takes_a_free_move_at_an_active_constraint():
    """Active constraint, no move buys safety, but one move gains value at no first-order cost
    in safety (step 0: action 0 -> 1 while step 1 plays 0): not a KKT point, and the exchange
    takes that move alone."""
    f = np.array([[0.0, 0.1], [1.0, 0.3]])
    g = np.array([[0.5, 0.2], [0.5, 0.2]])
    level = 0.5
    start = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert D.multilinear(g, start) == level
    assert not D.is_kkt_point(f, g, start, level)
    got = K.pair_exchange(f.ravel(), g.ravel(), start, level, 1e-9, 10)
    np.testing.assert_allclose(got, [[0.0, 1.0], [1.0, 0.0]], atol=1e-12)
    assert D.multilinear(f, got) == pytest.approx(1.0, abs=1e-12)
    assert D.is_kkt_point(f, g, got, level)


def _dense_contraction(table: np.ndarray, gamma: np.ndarray) -> float:
    """The multilinear form by plain loops over every row and action, the last step first."""
    n, a = gamma.shape
    src = [float(v) for v in table.ravel()]
    for step in range(n - 1, -1, -1):
        src = [sum((src[r * a + u] * float(gamma[step, u]) for u in range(a)), 0.0)
               for r in range(len(src) // a)]
    return src[0]


@fast(80)
@given(sizes, st.integers(1, 8), st.sampled_from([0.0, 0.4, 0.8]))
def test_multilinear_many_is_the_plain_loops(size, count, zeros):
    """The compiled contraction sums in the plain loops' order: the same numbers bit for bit."""
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    rng = np.random.default_rng(seed + 2)
    gammas = rng.random((count, n, a))
    gammas[rng.random((count, n, a)) < zeros] = 0.0
    values, safety = K.multilinear_many(f.ravel(), g.ravel(), gammas)
    for k in range(count):
        assert values[k] == _dense_contraction(f, gammas[k])
        assert safety[k] == _dense_contraction(g, gammas[k])


@fast(80)
@given(sizes, st.integers(0, 2**32 - 1))
def test_segment_polynomials_are_the_rules_on_the_segment(size, seed):
    """Value and safety along (1 - s) start + s end from the polynomials' coefficients, both
    backends, against the multilinear forms evaluated at each rule."""
    a, n, table_seed = size
    f, g = _continuous(a, n, table_seed)
    rng = np.random.default_rng(seed)
    start, end = _random_gamma(rng, n, a, sparse=True), _random_gamma(rng, n, a)
    rules = (1.0 - S.SEGMENT_GRID[:, None, None]) * start + S.SEGMENT_GRID[:, None, None] * end
    expected_f = [D.multilinear(f, r) for r in rules]
    expected_g = [D.multilinear(g, r) for r in rules]
    for ops in (S._NumpyOps, S._CompiledOps):
        got_f, got_g = ops.segment(f, g, start, end)
        np.testing.assert_allclose(got_f, expected_f, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got_g, expected_g, rtol=1e-12, atol=1e-12)
