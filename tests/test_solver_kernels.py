"""The solver's two backends (chmpc.engine.solver.numba_backend, the compiled loops, and
chmpc.engine.solver.numpy_backend, the oracle), reached through ``solver_backend``.

The fixtures ``solver`` (each backend), ``numpy_solver`` and ``numba_solver`` come from
conftest.py; numba is skipped where it is not installed (the numpy backend still runs the pair
exchange's and the block LP's loops, interpreted). On continuous random tables ties have
probability zero, so the two backends must take the same steps and agree to rounding; on tables
with ties (binary or coarse safety) only the invariants are asserted.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from oracles import bilinear_square_scan
from scipy.optimize import minimize
from strategies import fast, tables_fg

import chmpc.engine.decision as D
from chmpc.engine.backend import AVAILABLE
from chmpc.engine.solver import kernels, numba_backend, numpy_backend
from chmpc.engine.solver.backend import SolverBackend, solver_backend
from chmpc.engine.solver.search import search_by_steps
from chmpc.engine.solver.thresholds import SEGMENT_GRID, TWO_BLOCK_GAIN
from chmpc.engine.solver.two_block import best_on_squares, escape_by_two_blocks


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


def test_the_backends_are_twins():
    """The two modules have the same public names, each with the same signature, and those are
    the protocol's."""
    protocol = {name for name in vars(SolverBackend) if not name.startswith("_")} | {"NAME"}
    assert set(numpy_backend.__all__) == set(numba_backend.__all__) == protocol
    for name in protocol - {"NAME"}:
        assert inspect.signature(getattr(numpy_backend, name)) == inspect.signature(getattr(numba_backend, name))
    assert solver_backend("numpy") is numpy_backend and numpy_backend.NAME == "numpy"
    assert solver_backend("auto") is (numba_backend if AVAILABLE else numpy_backend)


@fast(80)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0))
def test_lp_on_simplex_is_best_on_simplex(solver, fg, level):
    f, g = fg
    fv, gv = f.ravel(), g.ravel()
    p = D.best_on_simplex(fv, gv, level)
    value, i, j, theta = solver.lp_on_simplex(fv, gv, level)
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
def test_one_step_mixes_are_the_numpy_ones(numba_solver, numpy_solver, fg, level):
    f, g = fg
    expected = numpy_solver.one_step_mixes(f, g, level)
    got = numba_solver.one_step_mixes(f, g, level)
    np.testing.assert_allclose(got, expected, atol=1e-12)


@fast(60)
@given(sizes, st.integers(1, 70), st.booleans())
def test_evaluate_many_and_gradients_are_the_multilinear_forms(solver, size, count, sparse):
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    rng = np.random.default_rng(seed + 1)
    gammas = np.stack([_random_gamma(rng, n, a, sparse) for _ in range(count)])
    values, safety = solver.evaluate_many(f, g, gammas)
    np.testing.assert_allclose(values, D.multilinear_batch(f[None], gammas)[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(safety, [D.multilinear(g, gm) for gm in gammas], rtol=1e-12, atol=1e-12)
    grad_f, grad_g = solver.gradients(f, g, gammas[0])
    np.testing.assert_allclose(grad_f, D.multilinear_grad(f, gammas[0]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(grad_g, D.multilinear_grad(g, gammas[0]), rtol=1e-12, atol=1e-12)


@fast(80)
@given(sizes, st.floats(0.0, 1.0), st.booleans())
def test_kkt_test_and_coordinate_ascent_are_the_numpy_ones(numba_solver, numpy_solver, size, level, sparse):
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    gamma = _random_gamma(np.random.default_rng(seed + 2), n, a, sparse)
    assert numba_solver.is_kkt_point(f, g, gamma, level, 1e-9) == numpy_solver.is_kkt_point(f, g, gamma, level)
    start = D.pure_gamma(np.unravel_index(int(np.argmax(np.where(g >= level, f, -np.inf))), f.shape), a)
    if not (g >= level).any():
        return
    got = numba_solver.coordinate_ascent(f, g, start, level, 50)
    np.testing.assert_allclose(got, numpy_solver.coordinate_ascent(f, g, start, level, 50), atol=1e-9)


@fast(150)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0), st.integers(0, 2**32 - 1))
def test_pair_exchange_improves_to_a_kkt_point(solver, numpy_solver, fg, level, seed):
    """From a feasible rule: stays feasible, never loses value, and ends at a KKT point unless
    it stops on a violation inside one block or gains nothing more (then CA or SLSQP go on)."""
    f, g = fg
    a = f.shape[0]
    feasible = np.flatnonzero(g.ravel() >= level)
    assume(len(feasible) > 0)  # a feasible start exists; otherwise draw again
    rng = np.random.default_rng(seed)
    start = D.pure_gamma(np.unravel_index(int(rng.choice(feasible)), f.shape), a)
    start = numpy_solver.coordinate_ascent(f, g, start, level, 50)
    v0, _ = solver.evaluate_many(f, g, start[None])
    got = solver.pair_exchange(f, g, start, level, 1e-9, 200)
    v1, s1 = solver.evaluate_many(f, g, got[None])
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


def test_pair_exchange_reaches_the_kkt_point_block_ascent_misses(solver):
    f, g, level = STUCK_F, STUCK_G, STUCK_LEVEL
    start = D.pure_gamma(np.unravel_index(int(np.argmax(np.where(g >= level, f, -np.inf))), f.shape), 3)
    stuck = solver.coordinate_ascent(f, g, start, level, 100)
    np.testing.assert_allclose(stuck, [[0, 1 / 9, 8 / 9], [1, 0, 0]], atol=1e-12)
    assert not solver.is_kkt_point(f, g, stuck, level)
    got = solver.pair_exchange(f, g, stuck, level, 1e-9, 200)
    np.testing.assert_allclose(got, [[0, 0, 1], [50 / 51, 0, 1 / 51]], atol=1e-12)
    assert solver.is_kkt_point(f, g, got, level)
    assert D.multilinear(f, got) == pytest.approx((50 * 1.85 - 1.14) / 51, abs=1e-12)
    assert D.multilinear(g, got) == pytest.approx(level, abs=1e-12)
    d = D.solve_tables(f, g, 1.0 - level, D.SolverOptions(backend=solver.NAME, polish=False))
    assert d.value == pytest.approx((50 * 1.85 - 1.14) / 51, abs=1e-12)


@fast(120)
@given(sizes, st.floats(0.0, 1.0))
def test_backends_decide_alike(numba_solver, numpy_solver, size, epsilon):
    """On continuous random tables both backends take the same steps: the same decision to rounding."""
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    by_numpy = D.solve_tables(f, g, epsilon, D.SolverOptions(backend=numpy_solver.NAME))
    compiled = D.solve_tables(f, g, epsilon, D.SolverOptions(backend=numba_solver.NAME))
    assert compiled.feasible == by_numpy.feasible
    assert compiled.value == pytest.approx(by_numpy.value, abs=1e-9)
    assert compiled.safety == pytest.approx(by_numpy.safety, abs=1e-9)
    np.testing.assert_allclose(compiled.gamma, by_numpy.gamma, atol=1e-6)


def test_backend_option_is_validated():
    with pytest.raises(ValueError, match="backend"):
        D.SolverOptions(backend="fortran")
    with pytest.raises(ValueError, match="backend"):
        solver_backend("fortran")
    if not AVAILABLE:
        with pytest.raises(ValueError, match="numba"):
            D.SolverOptions(backend="numba")
        with pytest.raises(ValueError, match="numba"):
            solver_backend("numba")


@fast(150)
@given(tables_fg(max_a=5, max_n=4), st.floats(0.0, 1.0), st.floats(0.0, 1e-6))
def test_search_in_one_call_is_the_sequence_of_steps(numba_solver, numpy_solver, fg, level, tol):
    """The fused search kernel against the same steps called one by one from Python
    (search_by_steps on the numba backend's steps): bit for bit, ties included (binary and
    coarse safety tables), and against the numpy steps' bounds."""
    f, g = fg
    level = min(level, float(g.max()))  # some pure sequence reaches it, as solve_tables ensures
    fused = numba_solver.search(f, g, level, tol, 100)
    steps = search_by_steps(numba_solver, f, g, level, tol, 100)
    assert np.array_equal(fused[0], steps[0])
    assert fused[1:] == steps[1:]
    gamma, value, safety, upper, lower, _ = fused
    by_numpy = numpy_solver.search(f, g, level, tol, 100)
    assert upper == pytest.approx(by_numpy[3], abs=1e-12) and lower == by_numpy[4]
    assert value == pytest.approx(D.multilinear(f, gamma), abs=1e-12)
    assert safety == pytest.approx(D.multilinear(g, gamma), abs=1e-12)
    assert safety >= level - tol
    assert lower - 1e-12 <= value <= upper + 1e-12


def test_pair_exchange_takes_a_free_move_at_an_active_constraint(solver):
    """Active constraint, no move buys safety, but one move gains value at no first-order cost
    in safety (step 0: action 0 -> 1 while step 1 plays 0): not a KKT point, and the exchange
    takes that move alone."""
    f = np.array([[0.0, 0.1], [1.0, 0.3]])
    g = np.array([[0.5, 0.2], [0.5, 0.2]])
    level = 0.5
    start = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert D.multilinear(g, start) == level
    assert not solver.is_kkt_point(f, g, start, level)
    got = solver.pair_exchange(f, g, start, level, 1e-9, 10)
    np.testing.assert_allclose(got, [[0.0, 1.0], [1.0, 0.0]], atol=1e-12)
    assert D.multilinear(f, got) == pytest.approx(1.0, abs=1e-12)
    assert solver.is_kkt_point(f, g, got, level)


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
def test_compiled_evaluate_many_is_the_plain_loops(numba_solver, size, count, zeros):
    """The compiled contraction sums in the plain loops' order: the same numbers bit for bit."""
    a, n, seed = size
    f, g = _continuous(a, n, seed)
    rng = np.random.default_rng(seed + 2)
    gammas = rng.random((count, n, a))
    gammas[rng.random((count, n, a)) < zeros] = 0.0
    values, safety = numba_solver.evaluate_many(f, g, gammas)
    for k in range(count):
        assert values[k] == _dense_contraction(f, gammas[k])
        assert safety[k] == _dense_contraction(g, gammas[k])


@fast(80)
@given(sizes, st.integers(0, 2**32 - 1))
def test_segment_values_are_the_rules_on_the_segment(solver, size, seed):
    """Value and safety along (1 - s) start + s end from the polynomials' coefficients, each
    backend, against the multilinear forms evaluated at each rule."""
    a, n, table_seed = size
    f, g = _continuous(a, n, table_seed)
    rng = np.random.default_rng(seed)
    start, end = _random_gamma(rng, n, a, sparse=True), _random_gamma(rng, n, a)
    rules = (1.0 - SEGMENT_GRID[:, None, None]) * start + SEGMENT_GRID[:, None, None] * end
    expected_f = [D.multilinear(f, r) for r in rules]
    expected_g = [D.multilinear(g, r) for r in rules]
    got_f, got_g = solver.segment_values(f, g, start, end, SEGMENT_GRID)
    np.testing.assert_allclose(got_f, expected_f, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_g, expected_g, rtol=1e-12, atol=1e-12)


# -- the two-block step ----------------------------------------------------------------------
def _bilinear(corners: np.ndarray, p: float, q: float) -> float:
    """The bilinear form with corners[i, j] at (p, q) = (i, j)."""
    return float(corners[0, 0] * (1 - p) * (1 - q) + corners[1, 0] * p * (1 - q)
                 + corners[0, 1] * (1 - p) * q + corners[1, 1] * p * q)


def _random_square(seed: int, kind: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Corners of V and S and a level; "coarse" corners (quarters, a level among them) make the
    degenerate squares: S constant along an edge, linear S, the curve as two lines."""
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.uniform(-5, 5, (2, 2)), rng.random((2, 2)), float(rng.random())
    return rng.integers(-4, 5, (2, 2)) / 2.0, rng.integers(0, 5, (2, 2)) / 4.0, float(rng.integers(0, 5)) / 4.0


@fast(300)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["uniform", "coarse"]))
def test_two_block_closed_form_is_the_optimum_of_the_square(seed, kind):
    """max V s.t. S >= level on [0, 1]^2 (V, S bilinear): the closed form's point is feasible and
    worth what it says, at least the dense grid and curve scan, and at least every feasible
    SLSQP solution from several starts; the compiled closed form is the numpy one bit for bit
    (the same arithmetic on the same corners)."""
    vc, sc, level = _random_square(seed, kind)
    slack = 1e-12
    value, p, q = (float(x[0]) for x in best_on_squares(vc[None], sc[None], level, slack))
    assert kernels.best_on_square(vc, sc, level, slack) == (value, p, q)
    scan = bilinear_square_scan(vc, sc, level)
    if value == -np.inf:
        assert scan is None and sc.max() < level - slack  # no corner, so no point, is feasible
        return
    assert 0.0 <= p <= 1.0 and 0.0 <= q <= 1.0
    assert _bilinear(sc, p, q) >= level - slack - 1e-12
    assert _bilinear(vc, p, q) == pytest.approx(value, abs=1e-12)
    assert scan is not None and value >= scan - 1e-12
    rng = np.random.default_rng(seed + 1)
    cons = [{"type": "ineq", "fun": lambda z: _bilinear(sc, *z) - level}]
    for start in [(0.5, 0.5), *rng.random((5, 2))]:
        res = minimize(lambda z: -_bilinear(vc, *z), np.array(start), bounds=[(0.0, 1.0)] * 2,
                       constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 300})
        if _bilinear(sc, *res.x) >= level - 1e-12:
            assert value >= _bilinear(vc, *res.x) - 1e-9


def _feasible_start(f: np.ndarray, g: np.ndarray, seed: int, kind: str) -> tuple[np.ndarray, float]:
    """A rule and a level it meets: a random sparse mixed rule below its own safety, or a
    feasible pure sequence refined by coordinate ascent (a point the block LPs cannot leave)."""
    n, a = f.ndim, f.shape[0]
    rng = np.random.default_rng(seed)
    gamma = _random_gamma(rng, n, a, sparse=True)
    if kind == "mixed":
        return gamma, float(D.multilinear(g, gamma)) * float(rng.uniform(0.5, 1.0))
    level = float(rng.uniform(0.0, g.max()))
    feasible = np.flatnonzero(g.ravel() >= level)
    start = D.pure_gamma(np.unravel_index(int(rng.choice(feasible)), f.shape), a)
    return numpy_backend.coordinate_ascent(f, g, start, level, 50), level


@fast(120)
@given(sizes, st.integers(0, 2**32 - 1), st.sampled_from(["mixed", "ascent"]))
def test_two_block_step_never_loses_value_or_feasibility(solver, size, seed, kind):
    """Each backend: the step's rule is on the simplices, feasible (to tol), and strictly better
    by more than the gain threshold when it says it improved; otherwise it is the start itself."""
    a, n, table_seed = size
    f, g = _continuous(a, n, table_seed)
    gamma, level = _feasible_start(f, g, seed, kind)
    tol = 1e-9
    v0, s0 = (float(x[0]) for x in solver.evaluate_many(f, g, gamma[None]))
    assume(s0 >= level - tol)
    rule, improved = solver.two_block_step(f, g, gamma, level, tol)
    v1, s1 = (float(x[0]) for x in solver.evaluate_many(f, g, rule[None]))
    assert (rule >= 0.0).all()
    np.testing.assert_allclose(rule.sum(axis=1), 1.0, atol=1e-12)
    assert s1 >= level - tol
    if improved:
        assert v1 > v0 + TWO_BLOCK_GAIN * (1.0 + abs(v0))
        assert v1 <= D.lp_bound(f.ravel(), g.ravel(), level - tol)[0] + 1e-9
    else:
        assert np.array_equal(rule, gamma) and rule is not gamma


@fast(120)
@given(sizes, st.integers(0, 2**32 - 1), st.sampled_from(["mixed", "ascent"]))
def test_two_block_step_twins_agree(numba_solver, numpy_solver, size, seed, kind):
    """The compiled step against the numpy one: the same decision to improve and the same value
    to 1e-12 (not bit for bit: the two-block tables and corners are sums taken in another order,
    though the closed form on equal corners is the same bit for bit); the rules to 1e-6 (a
    stationary point near a double root of the quadratic is fixed only to sqrt(eps) where the
    value is flat)."""
    a, n, table_seed = size
    f, g = _continuous(a, n, table_seed)
    gamma, level = _feasible_start(f, g, seed, kind)
    compiled, compiled_improved = numba_solver.two_block_step(f, g, gamma, level, 1e-9)
    by_numpy, numpy_improved = numpy_solver.two_block_step(f, g, gamma, level, 1e-9)
    assert compiled_improved == numpy_improved
    assert D.multilinear(f, compiled) == pytest.approx(D.multilinear(f, by_numpy), abs=1e-12, rel=1e-12)
    np.testing.assert_allclose(compiled, by_numpy, atol=1e-6)


def test_the_escape_leaves_a_certified_result_alone(solver):
    """The LP optimum mixes (0, 0) and (0, 1), which differ in step 1 only: a product rule,
    optimal at the level itself although below the bound at level - tol. The search returns it
    and the escape returns that very array, running nothing; from a worse feasible rule it moves."""
    f, g, level, tol = np.array([[0.0, 1.0], [-5.0, -5.0]]), np.array([[1.0, 0.0], [0.0, 0.0]]), 0.7, 1e-9
    gamma, value, _, upper, _, unsettled = solver.search(f, g, level, tol, 100)
    np.testing.assert_allclose(gamma, [[1.0, 0.0], [0.7, 0.3]], atol=1e-12)
    assert upper - value > 1e-12 * (1.0 + abs(upper))  # not at the bound: the slack is worth 1e-9
    assert escape_by_two_blocks(solver, f, g, gamma, upper, unsettled, level, tol, 100)[0] is gamma
    start = D.pure_gamma((0, 0), 2)
    moved, _ = escape_by_two_blocks(solver, f, g, start, upper, False, level, tol, 100)
    assert D.multilinear(f, moved) == pytest.approx(value, abs=1e-12)
