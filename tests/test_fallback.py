"""Where no rule meets the chance constraint: the per-step survival tables, the lexicographic
fallback (pure, and unbeaten by any rule), the driving games' risk order, and a driving state
where every sequence is unsafe at once: the lexicographic fallback brakes, the
safest-then-value one accelerates."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from oracles import multilinear_enum
from strategies import TimeVaryingTable, dense_of, fast, library_pi2, models_of, scenarios

from chmpc.engine.decision import SolverOptions, decide, fallback_inputs, pure_gamma, solve_tables
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.dense import dense_safety
from chmpc.engine.prediction.sparse import sequence_tables, survival_tables
from chmpc.engine.solver.fallback import FallbackInputs, lexicographic_sequence
from chmpc.scenarios import load_scenario

TOL = 1e-9


# -- the survival tables -------------------------------------------------------------------------
def _check_survival(models, case, dense, x, b, t):
    shape = (case.A1,) * case.spec.horizon
    survival = survival_tables(models, case.game.row(x), b, t)
    assert len(survival) == case.spec.horizon and all(s.shape == shape for s in survival)
    for s in itertools.product(range(case.A1), repeat=case.spec.horizon):
        gamma = pure_gamma(s, case.A1)
        for k in range(1, case.spec.horizon + 1):  # Prop. 2 with the horizon cut at k
            expected = dense_safety(replace(dense, horizon=k), x, b, gamma[:k], t)
            assert survival[k - 1][s] == pytest.approx(expected, abs=1e-10)
    for k in range(1, case.spec.horizon):
        assert np.all(survival[k] <= survival[k - 1] + 1e-12)  # surviving longer is rarer
    return survival


@fast(80)
@given(scenarios(), st.integers(0, 3))
def test_survival_tables_are_prop2_cut_at_each_step(sc, t):
    case, x, b, _ = sc
    models = models_of(case)
    survival = _check_survival(models, case, dense_of(case, library_pi2(models, case)), x, b, t)
    numpy_tables = sequence_tables(models, case.game.row(x), b, t, backend="numpy")
    assert np.array_equal(survival[-1], numpy_tables.safety)  # the same walk, bit for bit
    np.testing.assert_allclose(survival[-1], sequence_tables(models, case.game.row(x), b, t).safety,
                               atol=1e-12)


@fast(30)
@given(scenarios(), st.integers(0, 2**32 - 1), st.integers(0, 3))
def test_survival_tables_with_safe_sets_changing_in_time(sc, seed, t):
    case, x, b, _ = sc
    safe_by_t = np.random.default_rng(seed).random((8, case.S)) < 0.7
    models = LevelKModels(TimeVaryingTable(case.game, safe_by_t), case.spec)
    pi2 = {k: models.policy(2, k, case.game.all_states()) for k in case.spec.levels}
    _check_survival(models, case, dense_of(case, pi2, safe=lambda tt: safe_by_t[tt]), x, b, t)


# -- the lexicographic choice ----------------------------------------------------------------------
@st.composite
def fallback_problems(draw):
    """(F, survival tables on a coarse grid (exact ties), risk keys or None, allowed or None)."""
    a, n = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (a,) * n
    f = rng.integers(-3, 4, shape).astype(float) if draw(st.booleans()) else rng.uniform(-5, 5, shape)
    survival, prev = [], np.ones(shape)
    for k in range(1, n + 1):  # S_k depends on the first k actions and never exceeds S_{k-1}
        cut = rng.integers(0, 5, (a,) * k) / 4.0
        s_k = np.minimum(prev, np.broadcast_to(cut.reshape((a,) * k + (1,) * (n - k)), shape))
        survival.append(s_k)
        prev = s_k
    risk = rng.integers(0, 3, (a**n, 2)).astype(float) if draw(st.booleans()) else None
    allowed = None
    if draw(st.booleans()):
        allowed = rng.random(shape) < 0.6
        allowed.flat[int(rng.integers(a**n))] = True
    return f, tuple(survival), risk, allowed


@fast(300)
@given(fallback_problems())
def test_lexicographic_sequence_is_the_maximum_of_the_key_tuples(problem):
    """Against enumeration with exact ties: the maximum over allowed sequences of
    (S_1, ..., S_N, -risk keys, F, -index)."""
    f, survival, risk, allowed = problem
    got = lexicographic_sequence(f, FallbackInputs(survival, risk), allowed, tol=0.0)

    def key(i: int) -> tuple:
        s = np.unravel_index(i, f.shape)
        keys = () if risk is None else tuple(-risk[i])
        return (*(float(t[s]) for t in survival), *keys, float(f[s]), -i)

    pool = [i for i in range(f.size) if allowed is None or allowed.flat[i]]
    assert got == max(pool, key=key)


@fast(150)
@given(fallback_problems(), st.integers(0, 2**32 - 1))
def test_no_rule_beats_the_lexicographic_sequence(problem, seed):
    """P_k(Gamma) is multilinear in Gamma, so no rule (random, or mixing the optimal
    sequences) is lexicographically better in (P_1, ..., P_N) than the fallback's pure
    sequence, and one that ties it has no more value (without a risk order)."""
    f, survival, _, _ = problem
    best = lexicographic_sequence(f, FallbackInputs(survival), None, tol=TOL)
    target = [float(t.flat[best]) for t in survival]
    rng = np.random.default_rng(seed)
    n, a = f.ndim, f.shape[0]
    top = [i for i in range(f.size) if all(abs(float(t.flat[i]) - v) <= TOL for t, v in zip(survival, target))]
    rules = [rng.dirichlet(np.full(a, 0.5), size=n) for _ in range(20)]
    for _ in range(10):  # rules inside the product of the optimal sequences' steps
        picks = [np.unravel_index(int(rng.choice(top)), f.shape) for _ in range(2)]
        w = rng.random()
        rules.append(w * pure_gamma(picks[0], a) + (1 - w) * pure_gamma(picks[1], a))
    for gamma in rules:
        vector = [multilinear_enum(t, gamma) for t in survival]
        for mine, theirs in zip(target, vector):
            if abs(theirs - mine) > 1e-9:
                assert theirs < mine, (gamma, vector, target)
                break
        else:
            assert multilinear_enum(f, gamma) <= float(f.flat[best]) + 1e-9


def test_solve_tables_takes_the_fallback_inputs_only_where_nothing_is_feasible():
    f = np.array([[0.0, 3.0], [1.0, 2.0]])
    g = np.array([[0.5, 0.0], [0.4, 0.0]])
    survival = (np.array([[1.0, 1.0], [0.5, 0.5]]), g)

    def inputs() -> FallbackInputs:
        calls.append(1)
        return FallbackInputs(survival)

    calls: list[int] = []
    feasible = solve_tables(f, g, 0.6, fallback_inputs=inputs)
    assert feasible.feasible and feasible.fallback is None and not calls
    d = solve_tables(f, g, 0.1, fallback_inputs=inputs)  # needs 0.9: nothing reaches it
    assert calls == [1] and not d.feasible and d.fallback == "lexicographic"
    np.testing.assert_array_equal(d.gamma, [[1.0, 0.0], [1.0, 0.0]])  # S_1 = 1 first, then S_2 = 0.5
    assert (d.value, d.safety) == (0.0, 0.5)
    safest = solve_tables(f, g, 0.1, SolverOptions(fallback="safest_then_value"), fallback_inputs=inputs)
    assert safest.fallback == "safest_then_value" and safest.safety == pytest.approx(0.5)
    with pytest.raises(ValueError, match="risk"):
        FallbackInputs(survival, risk=np.zeros((3, 1)))


@fast(40)
@given(scenarios())
def test_decide_falls_back_to_the_lexicographic_sequence_of_the_game(sc):
    case, x, b, _ = sc
    models = models_of(case)
    d = decide(models, case.game.row(x), b)
    tab = sequence_tables(models, case.game.row(x), b)
    assume(not d.feasible)
    inputs = fallback_inputs(models, case.game.row(x), b)
    assert inputs.risk is None  # a tabular game has no risk order: value decides
    best = lexicographic_sequence(tab.value, inputs, None, TOL)
    np.testing.assert_array_equal(d.gamma, pure_gamma(np.unravel_index(best, tab.value.shape), case.A1))
    assert d.fallback == "lexicographic" and d.safety == float(tab.safety.flat[best])


# -- the driving games ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["intersection", "overtaking", "merging"])
def test_risk_order_is_the_total_speed(name):
    """Against the game's own step: the ego's speeds summed along each sequence (the human
    frozen at its first action)."""
    sc = load_scenario(name)
    game, n = sc.game, sc.spec.horizon
    a1 = game.n_actions[0]
    sequences = np.array(list(itertools.product(range(a1), repeat=n)))
    keys = game.risk_order(sc.x0, sequences)
    for seq, key in zip(sequences, keys):
        x, total = sc.x0[None].copy(), 0.0
        for u in seq:
            x = game.step(x, np.array([u]), np.array([0]))
            total += float(x[0, 2])
        assert tuple(key) == (total,)


def _unsafe_everywhere(name: str) -> np.ndarray:
    """A state where the two cars are already too close: every sequence is unsafe at step 1."""
    sc = load_scenario(name)
    x = np.array(sc.x0, dtype=np.float64)
    if name == "intersection":  # both within the safe distance of the conflict point
        x[[0, 1, 2, 3, 4, 5]] = [-2.0, 0.0, 4.0, 0.0, -2.0, 4.0]
    else:  # highway: the ego on top of the human, same lane
        x[[0, 1, 2]] = [x[3], x[4], 6.0]
    return x


@pytest.mark.parametrize("name", ["intersection", "overtaking", "merging"])
def test_with_every_sequence_unsafe_the_fallback_brakes(solver, name):
    sc = load_scenario(name)
    models = LevelKModels(sc.game, sc.spec)
    x, b = _unsafe_everywhere(name), np.asarray(sc.spec.prior)
    allowed = sc.game.ego_sequences_available(x, sc.spec.horizon)
    survival = survival_tables(models, x, b)
    assert np.all(survival[0].ravel()[allowed] == 0.0)  # the premise: nothing survives step 1
    actions = sc.game.cars[0].actions
    acc = actions.accel_array
    available = sc.game.available_actions(1, x[None])[0]
    lex = decide(models, x, b, options=SolverOptions(backend=solver.NAME))
    assert not lex.feasible and lex.fallback == "lexicographic"
    assert acc[lex.action] == acc[available].min()  # the hardest braking (a lane change is the value's call)
    brake = np.argmax(lex.gamma, axis=1)
    keys = sc.game.risk_order(x, brake[None])[0]
    all_keys = sc.game.risk_order(x, np.argwhere(np.ones((len(acc),) * sc.spec.horizon)))[allowed]
    assert tuple(keys) == min(map(tuple, all_keys))
    value_first = decide(models, x, b, options=SolverOptions(backend=solver.NAME, fallback="safest_then_value"))
    assert not value_first.feasible and value_first.fallback == "safest_then_value"
    assert acc[value_first.action] > 0.0  # the paper-literal fallback speeds on


def test_an_ego_stopped_past_the_end_of_its_lane_still_merges(solver):
    """Past x = 100 in the ending lane every sequence violates Eq. safety_merge in step 1, so
    survival cannot choose; braking hardest then leaves the lane change to the value, and the
    ego merges behind the human instead of waiting there for good."""
    sc = load_scenario("merging")
    models = LevelKModels(sc.game, sc.spec)
    right, left = sc.game.highway.lane_centres
    x = np.array([116.0, right, 0.0, 146.0, left, 12.0])  # stopped; the human 30 m ahead
    d = decide(models, x, np.asarray(sc.spec.prior), options=SolverOptions(backend=solver.NAME))
    actions = sc.game.cars[0].actions
    assert not d.feasible and d.fallback == "lexicographic"
    assert actions.accel_array[d.action] == 0.0 and actions.change_array[d.action]
