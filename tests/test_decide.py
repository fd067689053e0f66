"""The decision DM_3: multilinear forms, LP bound, pure-sequence bound and the solver."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import (
    LevelKOracle,
    best_feasible_pure,
    best_one_step_mix,
    enumerate_prediction,
    grid_optimum_2x2,
    lp_on_simplex,
    lp_on_simplex_by_pairs,
    lp_upper_bound,
    multilinear_enum,
    safe_set_step,
)
from strategies import (
    beliefs,
    cases,
    fast,
    gammas,
    make_tables,
    models_of,
    scenarios,
    tables_fg,
)

from chmpc.engine.decision import (
    Decision,
    SolverOptions,
    best_on_simplex,
    decide,
    decide_paper,
    fallback_inputs,
    lp_bound,
    multilinear,
    multilinear_grad,
    pure_gamma,
    solve_tables,
)
from chmpc.core.game import GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import predict, sequence_tables
from chmpc.engine.solver.two_block import best_on_squares
from chmpc.core.tabular import TabularGame

TOL = 1e-9  # the solver's feasibility slack (SolverOptions.feasibility_tol)


def _random_gamma(rng, n, a):
    g = rng.random((n, a)) ** 3
    return g / g.sum(axis=1, keepdims=True)


# -- the multilinear forms -------------------------------------------------------------------
@fast(60)
@given(tables_fg(min_n=2), st.integers(0, 2**32 - 1))
def test_multilinear_and_gradient(fg, seed):
    """N >= 2 here; N = 1 is test_multilinear_grad_horizon_one below."""
    f, _ = fg
    n, a = f.ndim, f.shape[0]
    rng = np.random.default_rng(seed)
    g = _random_gamma(rng, n, a)
    assert multilinear(f, g) == pytest.approx(multilinear_enum(f, g), rel=1e-12, abs=1e-12)
    grad = multilinear_grad(f, g)
    assert grad.shape == (n, a)
    for tau in range(n):
        for u in range(a):
            # exact: the form is linear in gamma_tau, so the partial is the value at e_u
            e = g.copy()
            e[tau] = np.eye(a)[u]
            assert grad[tau, u] == pytest.approx(multilinear_enum(f, e), rel=1e-10, abs=1e-10)
            # central finite difference (exact up to rounding for a linear function)
            h = 1e-6
            up, dn = g.copy(), g.copy()
            up[tau, u] += h
            dn[tau, u] -= h
            fd = (multilinear(f, up) - multilinear(f, dn)) / (2 * h)
            assert grad[tau, u] == pytest.approx(fd, rel=1e-6, abs=1e-6)
    # Euler's identity for a form of degree 1 in each block: <grad_tau, gamma_tau> = value
    for tau in range(n):
        assert grad[tau] @ g[tau] == pytest.approx(multilinear(f, g), rel=1e-10, abs=1e-10)


# Regression: for a 1-d table (N = 1) the einsum subscripts once read "a,->a" and numpy raised.
def test_multilinear_grad_horizon_one():
    table = np.array([0.0, 1.0, 2.0])
    gamma = np.array([[0.2, 0.3, 0.5]])
    np.testing.assert_allclose(multilinear_grad(table, gamma), [table])


@fast(60)
@given(st.integers(1, 6), st.integers(0, 2**32 - 1), st.floats(-0.2, 1.2))
def test_best_on_simplex_equals_linprog(n, seed, level):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-3, 3, n)
    b = rng.random(n) if rng.random() < 0.7 else rng.integers(0, 3, n) / 2.0
    got = best_on_simplex(a, b, level)
    ref = lp_on_simplex(a, b, level)
    exact = lp_on_simplex_by_pairs(a, b, level)
    assert (ref is None) == (exact is None)
    if ref is None:
        assert got is None
        return
    assert got is not None
    assert np.all(got >= -1e-15) and got.sum() == pytest.approx(1.0, abs=1e-12)
    assert b @ got >= level - 1e-12
    assert a @ got == pytest.approx(exact, abs=1e-12)
    assert a @ got == pytest.approx(ref, abs=1e-7)   # linprog: feasible to its own tolerance


@fast(60)
@given(tables_fg(), st.floats(0.0, 1.0))
def test_lp_bound_equals_linprog(fg, level):
    f, g = fg
    got = lp_bound(f.ravel(), g.ravel(), level)
    ref = lp_upper_bound(f, g, level)
    if ref is None:
        assert got is None
        return
    value, p = got
    assert value == pytest.approx(ref, abs=1e-8)
    assert np.all(p >= -1e-12) and p.sum() == pytest.approx(1.0, abs=1e-9)
    assert p @ g.ravel() >= level - 1e-9


# -- the solver on tables --------------------------------------------------------------------
def _check_decision(d: Decision, f, g, epsilon: float) -> None:
    """Everything DM_3 promises, checked against brute force and our own linprog (the
    infeasible case: for the safest-then-value fallback, or the lexicographic one where the
    horizon's safety is all it knows)."""
    level = 1.0 - epsilon
    n, a = f.ndim, f.shape[0]
    assert d.gamma.shape == (n, a)
    assert np.all(d.gamma >= 0.0)
    np.testing.assert_allclose(d.gamma.sum(axis=1), 1.0, atol=1e-9)
    assert d.value == pytest.approx(multilinear_enum(f, d.gamma), abs=1e-9, rel=1e-9)
    assert d.safety == pytest.approx(multilinear_enum(g, d.gamma), abs=1e-9)
    assert d.action == int(np.argmax(d.gamma[0]))
    lower = best_feasible_pure(f, g, level - TOL)
    if lower is None:
        # nothing feasible: the safest rule, and it says so
        assert d.feasible is False
        assert d.upper_bound is None and d.lower_bound is None and d.gap is None
        # (the solver keeps its feasibility slack TOL here too: safety may be g_max - TOL)
        assert d.safety == pytest.approx(float(g.max()), abs=TOL + 1e-12)
        assert d.value >= best_feasible_pure(f, g, float(g.max()) - TOL) - 1e-9
        return
    assert d.feasible is True
    assert d.safety >= level - TOL - 1e-12   # (1e-12: the rounding of the safety's own evaluation)
    upper = lp_upper_bound(f, g, level - TOL)
    assert upper is not None
    assert lower - 1e-9 <= d.value <= upper + 1e-7
    assert d.lower_bound == pytest.approx(lower, abs=1e-12)
    assert d.upper_bound == pytest.approx(upper, abs=1e-7)
    assert d.gap == pytest.approx(d.upper_bound - d.value, abs=1e-12)
    assert d.gap >= -1e-7


@fast(250)
@given(tables_fg(), st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0)))
def test_solve_tables_between_bounds(fg, epsilon):
    f, g = fg
    _check_decision(solve_tables(f, g, epsilon), f, g, epsilon)


@fast(60)
@given(tables_fg(max_n=1), st.floats(0.0, 1.0))
def test_single_step_is_exactly_the_lp(fg, epsilon):
    """N = 1: product distributions are all distributions, so the optimum is the LP bound."""
    f, g = fg
    d = solve_tables(f, g, epsilon)
    _check_decision(d, f, g, epsilon)
    if d.feasible:
        assert d.value == pytest.approx(lp_upper_bound(f, g, 1.0 - epsilon - TOL), abs=1e-7)


@fast(60)
@given(tables_fg())
def test_unconstrained_optimum_is_the_best_pure_sequence(fg):
    """epsilon = 1: the max of a multilinear form over a product of simplices is at a vertex."""
    f, g = fg
    d = solve_tables(f, g, 1.0)
    assert d.feasible
    assert d.value == pytest.approx(float(f.max()), abs=1e-9)
    assert d.upper_bound == pytest.approx(float(f.max()), abs=1e-7)


@fast(60)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["uniform", "binary", "coarse"]), st.floats(0.0, 1.0))
def test_two_by_two_is_globally_optimal(seed, kind, epsilon):
    """N = 2, |U^1| = 2: the solver's value is at least a dense grid search over both gammas."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(-5, 5, (2, 2))
    g = {"uniform": rng.random((2, 2)), "binary": (rng.random((2, 2)) < 0.5) * 1.0,
         "coarse": rng.integers(0, 5, (2, 2)) / 4.0}[kind]
    d = solve_tables(f, g, epsilon)
    grid = grid_optimum_2x2(f, g, 1.0 - epsilon)
    if grid is not None:
        assert d.feasible and d.value >= grid - 1e-9
    if d.feasible:
        # the square (p, q) = (gamma_0(1), gamma_1(1)) is the whole problem, so its closed form
        # is the optimum: at the level itself (below) and with the feasibility slack (above)
        at_level, _, _ = best_on_squares(f[None], g[None], 1.0 - epsilon, 0.0)
        with_slack, _, _ = best_on_squares(f[None], g[None], 1.0 - epsilon - TOL, 1e-12)
        assert at_level[0] - 2e-12 * (1.0 + abs(d.value)) <= d.value <= with_slack[0] + 1e-12


# Regression: coordinate ascent and pair exchange stop at the pure (0, 1), a KKT point worth
# -1.58659 (no single-block or pair move leaves it); the optimum is interior with the constraint
# active, p = P(u_0 = 1) = 0.419237, q = P(u_1 = 1) = 0.383683, worth -1.3193873 (a scan of the
# curve safety = level at 2e6 points and SLSQP from 20 starts agree to 1e-11). The two-block step
# finds it from (0, 1), without SLSQP.
STUCK_SEED, STUCK_EPS = 22656140, 0.3125


def test_two_block_step_escapes_the_kkt_point_of_the_pure_sequences(solver):
    rng = np.random.default_rng(STUCK_SEED)
    f, g = rng.uniform(-5, 5, (2, 2)), rng.random((2, 2))
    level = 1.0 - STUCK_EPS
    assert solver.is_kkt_point(f, g, pure_gamma((0, 1), 2), level)
    d = solve_tables(f, g, STUCK_EPS, SolverOptions(backend=solver.NAME, polish=False))
    assert d.value >= grid_optimum_2x2(f, g, level) - 1e-9
    assert d.value == pytest.approx(-1.3193873328610, abs=1e-9)
    assert d.safety == pytest.approx(level, abs=1e-12)
    np.testing.assert_allclose(d.gamma[:, 1], [0.4192371357, 0.3836830098], atol=1e-9)


# Regression: a product rule that mixes ONE step between a feasible and an infeasible pure
# sequence can be far better than every pure sequence and than the local searches from them.
# Here the pure optimum (0, 0, 1) is worth 1.216, while gamma = [(0, 1), (0, 1), (0.762, 0.238)]
# is feasible (safety 0.619) and worth 2.20; the solver must find it (the paper's
# SLSQP-from-uniform stops at 1.216).
MIX_F = np.array([[[1.19460908, 1.21585992], [-4.47507262, -4.32426968]],
                  [[-1.97811691, -0.52179003], [4.29205516, -4.48027283]]])
MIX_G = np.array([[[0.75, 0.75], [0.75, 0.75]], [[0.25, 0.25], [0.5, 1.0]]])
MIX_EPS = 0.3808779113966473


def test_solver_finds_a_one_step_mix():
    d = solve_tables(MIX_F, MIX_G, MIX_EPS)
    mix = best_one_step_mix(MIX_F, MIX_G, 1.0 - MIX_EPS)
    assert mix == pytest.approx(2.2021, abs=1e-3)
    assert d.value >= mix - 1e-9, f"solver {d.value} < one-step mix {mix}"


@settings(fast(150), derandomize=True)
@given(tables_fg(min_n=2, max_a=3), st.floats(0.0, 1.0))
def test_solver_at_least_the_best_one_step_mix(fg, epsilon):
    """Rules pure at all steps but one are feasible product rules: the solver must do as well."""
    f, g = fg
    d = solve_tables(f, g, epsilon)
    mix = best_one_step_mix(f, g, 1.0 - epsilon)
    if mix is not None:
        assert d.feasible and d.value >= mix - 1e-7


@pytest.mark.parametrize("fallback", ["lexicographic", "safest_then_value"])
def test_infeasible_returns_the_safest_rule(fallback):
    """Tables alone (no per-step survival): both fallbacks take the safest, then the best value."""
    f = np.array([[5.0, 1.0], [2.0, 0.0]])
    g = np.array([[0.1, 0.6], [0.6, 0.3]])
    d = solve_tables(f, g, 0.2, SolverOptions(fallback=fallback))   # needs safety >= 0.8; the best any Gamma reaches is 0.6
    assert d.feasible is False and d.upper_bound is None and d.lower_bound is None
    assert d.fallback == fallback
    assert d.safety == pytest.approx(0.6, abs=TOL + 1e-12)
    assert d.value == pytest.approx(2.0, abs=1e-7)   # the better of the two safest sequences
    np.testing.assert_allclose(d.gamma, [[0.0, 1.0], [1.0, 0.0]], atol=1e-7)
    assert set(d.to_dict()) == {"gamma", "value", "safety", "upper_bound", "lower_bound", "feasible",
                                "fallback", "action"}
    assert d.to_dict()["fallback"] == fallback


def test_randomization_beats_every_pure_sequence():
    """N = 1, safety is 1 for action 0 (value 0) and 0 for action 1 (value 1), epsilon = 0.3:
    no pure action is both feasible and good; the optimum mixes 0.7/0.3 for value 0.3."""
    d = solve_tables(np.array([0.0, 1.0]), np.array([1.0, 0.0]), 0.3)
    assert d.feasible
    assert d.value == pytest.approx(0.3, abs=1e-8)
    np.testing.assert_allclose(d.gamma, [[0.7, 0.3]], atol=1e-8)
    assert d.lower_bound == pytest.approx(0.0) and d.upper_bound == pytest.approx(0.3, abs=1e-8)


def test_solver_options_are_validated():
    for bad in ({"feasibility_tol": -1.0}, {"feasibility_tol": 0.1}, {"max_sweeps": -1}, {"fallback": "pray"}):
        with pytest.raises(ValueError):
            SolverOptions(**bad)


# -- the solver on games ---------------------------------------------------------------------
def _enumerated_tables(case, x, b):
    """F and G of every pure sequence by trajectory enumeration with the oracle's policies."""
    oracle = LevelKOracle.from_game(case.game, case.spec)
    pi2 = {k: oracle.policy_table(2, k) for k in case.spec.levels}
    shape = (case.A1,) * case.spec.horizon
    f, g = np.zeros(shape), np.zeros(shape)
    for s in itertools.product(range(case.A1), repeat=case.spec.horizon):
        f[s], g[s] = enumerate_prediction(case.game.next_state, case.game.reward1,
                                          safe_set_step(case.game.safe), pi2, case.spec.levels, b,
                                          pure_gamma(s, case.A1), case.spec.discount, x)
    return f, g


@fast(100)
@given(scenarios())
def test_decide_on_games_against_brute_force(sc):
    case, x, b, _ = sc
    models = models_of(case)
    d = decide(models, case.game.row(x), b, options=SolverOptions(fallback="safest_then_value"))
    f, g = _enumerated_tables(case, x, b)
    _check_decision(d, f, g, case.spec.epsilon)
    # and the reported numbers are the prediction of the returned Gamma
    out = predict(models, case.game.row(x), b, d.gamma)
    assert d.value == pytest.approx(out.value, abs=1e-9, rel=1e-9)
    assert d.safety == pytest.approx(out.safety, abs=1e-9)


@fast(30)
@given(scenarios(), st.integers(0, 4))
def test_decide_is_solve_tables_on_sequence_tables(sc, t):
    case, x, b, _ = sc
    models = models_of(case)
    d = decide(models, case.game.row(x), b, t)
    tab = sequence_tables(models, case.game.row(x), b, t)
    ref = solve_tables(tab.value, tab.safety, case.spec.epsilon,
                       fallback_inputs=lambda: fallback_inputs(models, case.game.row(x), b, t))
    np.testing.assert_allclose(d.gamma, ref.gamma, atol=1e-12)
    assert d.value == pytest.approx(ref.value, abs=1e-12) and d.feasible == ref.feasible


def _paper_cases():
    """A handful of small games on which the paper's SLSQP from a uniform start succeeds."""
    out = []
    for seed, (s, a1, a2, n, eps) in enumerate([(4, 2, 2, 2, 0.3), (5, 3, 2, 2, 0.2), (3, 2, 3, 3, 0.5),
                                                (6, 3, 3, 2, 0.4), (4, 2, 2, 3, 1.0), (5, 2, 2, 1, 0.1)]):
        rng = np.random.default_rng(100 + seed)
        game = TabularGame(**make_tables(rng, s, a1, a2, integer_rewards=False, sparse=False,
                                         safe_kind="random"))
        spec = GameSpec(horizon=n, discount=0.9, epsilon=eps, levels=(1, 2), prior=(0.5, 0.5))
        out.append((game, spec, int(rng.integers(s))))
    return out


@pytest.mark.parametrize("game, spec, x", _paper_cases())
def test_decide_at_least_as_good_as_the_papers_method(game, spec, x):
    models = LevelKModels(game, spec)
    b = np.array(spec.prior)
    ours = decide(models, game.row(x), b)
    paper = decide_paper(models, game.row(x), b)
    assert np.all(paper.gamma >= 0) and np.allclose(paper.gamma.sum(axis=1), 1.0)
    if paper.feasible:
        assert ours.feasible
        assert ours.value >= paper.value - 1e-6
    if ours.feasible:
        assert ours.safety >= 1.0 - spec.epsilon - TOL - 1e-12
        assert ours.value <= ours.upper_bound + 1e-9


@fast(20)
@given(cases(), st.data())
def test_decision_respects_the_chance_constraint_on_the_fast_prediction(case, data):
    """Whatever the belief, a feasible decision's Gamma meets safety >= 1 - epsilon under predict,
    and an infeasible one reaches the largest safety of any pure sequence."""
    models = models_of(case)
    x = data.draw(st.integers(0, case.S - 1))
    b = data.draw(beliefs(len(case.spec.levels)))
    fallback = data.draw(st.sampled_from(["lexicographic", "safest_then_value"]))
    d = decide(models, case.game.row(x), b, options=SolverOptions(fallback=fallback))
    out = predict(models, case.game.row(x), b, d.gamma)
    tab = sequence_tables(models, case.game.row(x), b)
    if d.feasible:
        assert out.safety >= 1.0 - case.spec.epsilon - TOL - 1e-12
        assert d.fallback is None
    else:
        assert d.fallback == fallback
        assert float(tab.safety.max()) < 1.0 - case.spec.epsilon - TOL
        if fallback == "safest_then_value":
            assert out.safety == pytest.approx(float(tab.safety.max()), abs=TOL + 1e-12)
        else:  # the lexicographic fallback is pure, and its safety is that of its sequence
            seq = tuple(int(u) for u in np.argmax(d.gamma, axis=1))
            assert np.all(d.gamma.max(axis=1) == 1.0)
            assert out.safety == pytest.approx(float(tab.safety[seq]), abs=1e-12)
    # no rule in a random sample does better than the decision while meeting the constraint
    for _ in range(5):
        g = data.draw(gammas(case.spec.horizon, case.A1))
        o = predict(models, case.game.row(x), b, g)
        if d.feasible and o.safety >= 1.0 - case.spec.epsilon:
            assert o.value <= d.upper_bound + 1e-9


@fast(100)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.floats(0.0, 1.0))
def test_block_and_rowwise_simplex_lps_agree_with_the_vector_one(solver, seed, n, level):
    """Each backend's LP of one block (a handful of actions) and row-wise LP give best_on_simplex's
    optimum; where nothing is feasible, value -inf and no weights."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=n), np.round(rng.random(n), 1)
    p = best_on_simplex(a, b, level)
    small_value, small_w = solver.block_lp(a, b, level)
    row_value, row_w = solver.rowwise_lp(a[None, :], b[None, :], level)
    if p is None:
        assert small_value == -np.inf and row_value[0] == -np.inf
        assert not small_w.any() and not row_w.any()
        return
    for value, w in ((small_value, small_w), (row_value[0], row_w[0])):
        assert value == pytest.approx(a @ p, abs=1e-12)
        assert w.sum() == pytest.approx(1.0) and w @ b >= level - 1e-12 and w @ a == pytest.approx(value, abs=1e-12)
