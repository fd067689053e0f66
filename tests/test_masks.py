"""Masked actions in DM_3: the decision's support holds allowed sequences only, exactly.

On random tables with random masks (each action at step 0 used by some allowed sequence), with
each solver backend: the support of the returned rule (the product of the gamma_tau's supports)
holds allowed sequences only, its value lies between the best allowed feasible pure sequence
and the LP bound over the allowed sequences, and the reported bounds are those. The pieces of
the exclusion (the penalized tables, the trimming, the ascent inside the allowed set, the
repair) are tested on their own, and an all-True mask is no mask, bit for bit.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from oracles import multilinear_enum
from strategies import cases, fast, tables_fg

from chmpc.core.errors import ConfigError
from chmpc.core.game import GameSpec
from chmpc.core.tabular import TabularGame
from chmpc.engine.baselines import MaximinAgent, levelk_agent, open_loop_tables, oracle_agent
from chmpc.engine.decision import SolverOptions, decide, lp_bound, solve_tables
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import sequence_tables
from chmpc.engine.solver.masks import (allowed_table, best_allowed_pure, box_actions, box_coordinate_ascent,
                                       penalized_tables, repair, support_is_allowed, support_table,
                                       trim_to_allowed)

TOL = 1e-9  # SolverOptions.feasibility_tol


def random_mask(rng: np.random.Generator, shape: tuple[int, ...], kind: str) -> np.ndarray:
    """A mask over sequences in which every action starts some allowed sequence.

    "random": independent entries; "speed": as the driving games mask, an action changes a
    speed by its step and a sequence is allowed while the speed stays within bounds."""
    a, n = shape[0], len(shape)
    if kind == "speed":
        steps = rng.integers(-2, 3, a)
        lo, hi = 0, int(rng.integers(1, 5))
        v0 = int(rng.integers(lo, hi + 1))
        allowed = np.zeros(shape, dtype=bool)
        for s in itertools.product(range(a), repeat=n):
            v = v0 + np.cumsum(steps[list(s)])
            allowed[s] = bool(np.all((v >= lo) & (v <= hi)))
    else:
        allowed = rng.random(shape) < rng.uniform(0.2, 0.9)
    for u in range(a):  # the brief's draw: every action at step 0 available somewhere
        if not allowed[u].any():
            allowed[(u, *(int(i) for i in rng.integers(0, a, n - 1)))] = True
    return allowed


masks = st.tuples(st.integers(0, 2**32 - 1), st.sampled_from(["random", "speed"]))


def lp_over_allowed(f: np.ndarray, g: np.ndarray, allowed: np.ndarray, level: float) -> float | None:
    got = lp_bound(f[allowed], g[allowed], level)
    return None if got is None else got[0]


def best_allowed_feasible(f: np.ndarray, g: np.ndarray, allowed: np.ndarray, level: float) -> float | None:
    ok = allowed & (g >= level)
    return float(f[ok].max()) if ok.any() else None


def support_sequences(gamma: np.ndarray) -> list[tuple[int, ...]]:
    """The support of the product rule, enumerated one sequence at a time."""
    rows = [np.flatnonzero(r > 0.0).tolist() for r in gamma]
    return list(itertools.product(*rows))


# -- the decision on tables --------------------------------------------------------------------
@fast(250)
@given(tables_fg(max_a=4, max_n=3), masks, st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0)),
       st.sampled_from(["lexicographic", "safest_then_value"]))
def test_masked_decision_support_and_bounds(solver, fg, mask, epsilon, fallback):
    f, g = fg
    seed, kind = mask
    allowed = random_mask(np.random.default_rng(seed), f.shape, kind)
    d = solve_tables(f, g, epsilon, SolverOptions(backend=solver.NAME, fallback=fallback), allowed)
    for s in support_sequences(d.gamma):  # no sequence the product rule can play is masked
        assert allowed[s], f"masked sequence {s} in the support of {d.gamma}"
    assert np.all(d.gamma >= 0.0) and np.allclose(d.gamma.sum(axis=1), 1.0)
    assert d.value == pytest.approx(multilinear_enum(f, d.gamma), abs=1e-9, rel=1e-9)
    assert d.safety == pytest.approx(multilinear_enum(g, d.gamma), abs=1e-9)
    level = 1.0 - epsilon
    lower = best_allowed_feasible(f, g, allowed, level - TOL)
    if lower is None:
        assert not d.feasible and d.fallback == fallback
        return
    upper = lp_over_allowed(f, g, allowed, level - TOL)
    assert d.feasible and d.fallback is None
    assert d.safety >= level - TOL - 1e-12
    assert lower - 1e-9 <= d.value <= upper + 1e-7
    assert d.lower_bound == pytest.approx(lower, abs=1e-12)
    assert d.upper_bound == pytest.approx(upper, abs=1e-7)


@fast(100)
@given(tables_fg(max_a=4, max_n=3), st.floats(0.0, 1.0))
def test_an_all_true_mask_is_no_mask(solver, fg, epsilon):
    """Bit for bit: every sequence allowed is the unmasked problem (flat or shaped)."""
    f, g = fg
    options = SolverOptions(backend=solver.NAME)
    free = solve_tables(f, g, epsilon, options)
    for allowed in (np.ones(f.shape, dtype=bool), np.ones(f.size, dtype=bool)):
        d = solve_tables(f, g, epsilon, options, allowed)
        assert np.array_equal(d.gamma, free.gamma)
        assert (d.value, d.safety, d.upper_bound, d.lower_bound, d.feasible, d.fallback) == (
            free.value, free.safety, free.upper_bound, free.lower_bound, free.feasible, free.fallback)


def test_the_documented_mix_on_a_masked_sequence_is_excluded():
    """The issue's pattern: the only feasible way to the best value mixes in a masked sequence
    (here the LP mixes sequence 1, safe, with the masked 2); with it excluded the decision
    may mix only 0 and 1, and it says which bound is left."""
    f = np.array([0.0, 1.0, 50.0])
    g = np.array([0.0, 1.0, 0.98])
    free = solve_tables(f, g, 0.01)
    assert free.gamma[0, 2] > 0.0  # unmasked, the masked action would carry mass
    d = solve_tables(f, g, 0.01, allowed=np.array([True, True, False]))
    assert d.gamma[0, 2] == 0.0 and d.feasible
    assert d.value == pytest.approx(1.0) and d.upper_bound == pytest.approx(1.0)


def test_allowed_is_validated():
    f = g = np.zeros((2, 2))
    for bad, problem in ((np.zeros((2, 2), dtype=bool), "allows no sequence"),
                         (np.ones((3,), dtype=bool), "shape"), (np.ones((2, 2)), "boolean")):
        with pytest.raises(ConfigError, match=problem) as err:
            solve_tables(f, g, 0.1, allowed=bad)
        assert err.value.field == "allowed"
    assert allowed_table(None, (2, 2)) is None
    assert allowed_table(np.ones(4, dtype=bool), (2, 2)) is None


# -- the pieces ----------------------------------------------------------------------------------
@fast(100)
@given(tables_fg(max_a=4, max_n=3), masks, st.floats(0.0, 1.0))
def test_penalized_tables_give_the_lp_and_the_pure_bound_over_allowed(solver, fg, mask, level):
    """The exact LPs of the search see only allowed sequences in the penalized tables."""
    f, g = fg
    allowed = random_mask(np.random.default_rng(mask[0]), f.shape, mask[1])
    f_pen, g_pen = penalized_tables(f, g, allowed)
    assert np.all(f_pen[~allowed] < f[allowed].min()) and np.all(g_pen[~allowed] < 0.0)
    assert np.array_equal(f_pen[allowed], f[allowed]) and np.array_equal(g_pen[allowed], g[allowed])
    value, i, j, theta = solver.lp_on_simplex(f_pen.ravel(), g_pen.ravel(), level)
    expected = lp_over_allowed(f, g, allowed, level)
    if expected is None:
        assert i == -1
        return
    assert allowed.ravel()[i] and allowed.ravel()[j]
    assert value == pytest.approx(expected, abs=1e-12)
    for mix in solver.one_step_mixes(f_pen, g_pen, level):  # each an exact LP: never a masked mass
        assert support_is_allowed(mix, allowed)
    best = best_allowed_pure(f, g, allowed, level) if (allowed & (g >= level)).any() else None
    if best is not None:
        assert multilinear_enum(f, best) == best_allowed_feasible(f, g, allowed, level)


def _random_rule(rng: np.random.Generator, n: int, a: int) -> np.ndarray:
    gamma = rng.random((n, a)) ** 2
    gamma[rng.random((n, a)) < 0.3] = 0.0
    gamma[np.arange(n), rng.integers(0, a, n)] += 0.05
    return gamma / gamma.sum(axis=1, keepdims=True)


@fast(150)
@given(st.integers(1, 4), st.integers(1, 3), masks)
def test_support_trim_and_box(a, n, mask):
    rng = np.random.default_rng(mask[0])
    allowed = random_mask(rng, (a,) * n, mask[1])
    gamma = _random_rule(rng, n, a)
    support = support_table(gamma)
    assert sorted(map(tuple, np.argwhere(support).tolist())) == sorted(support_sequences(gamma))
    assert support_is_allowed(gamma, allowed) == all(allowed[s] for s in support_sequences(gamma))
    trimmed = trim_to_allowed(gamma, allowed)
    if trimmed is None:  # only a masked pure sequence was left
        assert not support_is_allowed(gamma, allowed)
    else:
        assert support_is_allowed(trimmed, allowed)
        assert np.all((trimmed > 0) <= (gamma > 0)) and np.allclose(trimmed.sum(axis=1), 1.0)
        if support_is_allowed(gamma, allowed):
            assert np.array_equal(trimmed, gamma)
        for tau in range(n):  # the box: the actions that keep the support allowed
            box = box_actions(trimmed, allowed, tau)
            for u in range(a):
                widened = trimmed.copy()
                widened[tau, u] += 0.5
                widened[tau] /= widened[tau].sum()
                assert box[u] == support_is_allowed(widened, allowed)


@fast(150)
@given(tables_fg(max_a=4, max_n=3), masks, st.floats(0.0, 1.0), st.integers(0, 2**32 - 1))
def test_repair_and_box_ascent_stay_inside_the_allowed_set(fg, mask, level, seed):
    """From any rule (its support masked or not) the repair returns a feasible rule with an
    allowed support, at least as good as the best allowed feasible pure sequence; the ascent
    inside the allowed set keeps the support allowed and never loses value or feasibility."""
    f, g = fg
    allowed = random_mask(np.random.default_rng(mask[0]), f.shape, mask[1])
    lower = best_allowed_feasible(f, g, allowed, level - TOL)
    assume(lower is not None)
    gamma = _random_rule(np.random.default_rng(seed), f.ndim, f.shape[0])
    fixed = repair(f, g, allowed, gamma, level, TOL, 50)
    assert support_is_allowed(fixed, allowed)
    assert multilinear_enum(g, fixed) >= level - TOL - 1e-12
    assert multilinear_enum(f, fixed) >= lower - 1e-9
    start = best_allowed_pure(f, g, allowed, level - TOL)
    climbed = box_coordinate_ascent(f, g, start, allowed, level, 50)
    assert support_is_allowed(climbed, allowed)
    assert multilinear_enum(f, climbed) >= multilinear_enum(f, start) - 1e-12
    assert multilinear_enum(g, climbed) >= min(level, multilinear_enum(g, start)) - 1e-12


# Regression: a table on which the search itself (on the penalized tables, either backend)
# ends with mass 0.008 on u_0 = 0 while gamma_1 keeps 0.93 on u_1 = 0 and 0.07 on u_1 = 2: the
# support then holds the masked sequence (0, 2). The decision repairs it: an allowed support,
# within the bounds over the allowed sequences.
REPAIR_F = np.array([[4.831327088829283, -2.666952551712188, -1.555142512475832],
                     [-1.888070655615365, 0.5651161935561947, -2.819861378388885],
                     [1.7278516985431853, 0.33073187378002156, -2.1737397528268176]])
REPAIR_G = np.array([[0.4286279920331912, 0.3683574863881164, 0.6566412402398953],
                     [0.8971138750539316, 0.46115287249376147, 0.9820986816256563],
                     [0.5178427444679096, 0.7837996037686588, 0.9482296433915522]])
REPAIR_ALLOWED = np.array([[True, False, False], [False, False, True], [True, False, True]])
REPAIR_EPS = 0.4538606498169003


def test_a_search_that_mixes_into_a_masked_sequence_is_repaired(solver):
    level = 1.0 - REPAIR_EPS
    f_pen, g_pen = penalized_tables(REPAIR_F, REPAIR_G, REPAIR_ALLOWED)
    found = solver.search(f_pen, g_pen, level, TOL, 100)[0]
    assert not support_is_allowed(found, REPAIR_ALLOWED)  # what the verification catches
    d = solve_tables(REPAIR_F, REPAIR_G, REPAIR_EPS, SolverOptions(backend=solver.NAME), REPAIR_ALLOWED)
    assert support_is_allowed(d.gamma, REPAIR_ALLOWED) and d.feasible
    assert d.safety >= level - TOL
    assert best_allowed_feasible(REPAIR_F, REPAIR_G, REPAIR_ALLOWED, level) <= d.value <= d.upper_bound
    assert d.upper_bound == pytest.approx(lp_over_allowed(REPAIR_F, REPAIR_G, REPAIR_ALLOWED, level - TOL))


# -- games that mask the ego's sequences -------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MaskedTable(TabularGame):
    """A tabular game whose ego may use, from state x, only the sequences ``masks[x]`` (flat, C
    order); an action is available at x when some allowed sequence starts with it."""

    masks: np.ndarray | None = None

    def ego_sequences_available(self, state, horizon):
        return self.masks[int(np.asarray(state).reshape(-1)[0])].copy()

    def available_actions(self, player, states):
        rows = self.index(np.asarray(states, dtype=np.float64).reshape(-1, 1))
        a1 = self.n_actions[0]
        if player == 2:
            return np.ones((len(rows), self.n_actions[1]), dtype=bool)
        return self.masks[rows].reshape(len(rows), a1, -1).any(axis=2)


def masked_game(case, seed: int, kind: str) -> MaskedTable:
    g, n = case.game, case.spec.horizon
    rng = np.random.default_rng(seed)
    masks = np.stack([random_mask(rng, (case.A1,) * n, kind).ravel() for _ in range(case.S)])
    return MaskedTable(g.next_state, g.reward1, g.reward2, g.safe, g.pi1_level0, g.pi2_level0, masks=masks)


@fast(60)
@given(cases(), masks, st.data())
def test_decide_on_masked_games(solver, case, mask, data):
    """decide takes the game's mask: the support is allowed, between the bounds over the
    allowed sequences of the game's own tables; and gamma_0 gives no masked action mass."""
    game = masked_game(case, *mask)
    models = LevelKModels(game, case.spec)
    x = data.draw(st.integers(0, case.S - 1))
    b = np.asarray(case.spec.prior)
    d = decide(models, game.row(x), b, options=SolverOptions(backend=solver.NAME))
    tab = sequence_tables(models, game.row(x), b)
    allowed = game.masks[x].reshape(tab.value.shape)
    assert support_is_allowed(d.gamma, allowed)
    assert not np.any(d.gamma[0][~game.available_actions(1, game.row(x))[0]] > 0.0)
    level = case.spec.safety_level
    lower = best_allowed_feasible(tab.value, tab.safety, allowed, level - TOL)
    if lower is None:
        assert not d.feasible
        return
    upper = lp_over_allowed(tab.value, tab.safety, allowed, level - TOL)
    assert lower - 1e-9 <= d.value <= upper + 1e-7
    assert d.lower_bound == pytest.approx(lower, abs=1e-12)


def _masked_random_game(seed: int, n: int) -> tuple[MaskedTable, GameSpec]:
    rng = np.random.default_rng(seed)
    s, a1, a2 = 5, 3, 2

    def policy(rows: int, cols: int) -> np.ndarray:
        p = rng.random((rows, cols))
        return p / p.sum(axis=1, keepdims=True)

    masks = np.stack([random_mask(rng, (a1,) * n, "random").ravel() for _ in range(s)])
    game = MaskedTable(rng.integers(0, s, (s, a1, a2)), rng.normal(size=(s, a1, a2)),
                       rng.normal(size=(s, a1, a2)), rng.random(s) < 0.7, policy(s, a1), policy(s, a2),
                       masks=masks)
    return game, GameSpec(n, 0.9, 0.1, (1, 2), (0.5, 0.5))


@fast(40)
@given(st.integers(0, 10_000), st.integers(1, 3), st.integers(0, 4))
def test_the_deciding_baselines_use_allowed_sequences_only(seed, horizon, x):
    """The oracle and the fixed level-k ego (both DM_3 through CHAgent) and maximin: their
    plans' supports hold allowed sequences only; maximin is the enumeration over those."""
    game, spec = _masked_random_game(seed, horizon)
    models = LevelKModels(game, spec)
    allowed = game.masks[x].reshape((game.n_actions[0],) * horizon)
    for agent in (oracle_agent(models, 2), levelk_agent(models, 2), MaximinAgent(models)):
        agent.reset(game.row(x))
        plan = agent.decide()
        assert support_is_allowed(np.asarray(plan.gamma), allowed), type(agent).__name__
    value, safe = open_loop_tables(models, game.row(x))
    worst, robust = value.min(axis=1), safe.all(axis=1) & allowed.ravel()
    plan = MaximinAgent(models)
    plan.reset(game.row(x))
    chosen = int(np.ravel_multi_index(tuple(np.argmax(plan.decide().gamma, axis=1)), allowed.shape))
    if robust.any():
        assert worst[chosen] == worst[robust].max() and robust[chosen]
    else:
        counts = np.where(allowed.ravel(), safe.sum(axis=1), -1)
        assert counts[chosen] == counts.max()
