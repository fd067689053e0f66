"""One conformance test for every game: each registered scenario, a tabular game and the
example of a user's own game keep the Game contract (:func:`chmpc.core.check.check_game`), are
interned exactly by the engine, and run a decision and a short closed loop that return
well-formed results. A scenario registered later is covered without a change here."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from helpers import load_example
from hypothesis import given
from hypothesis import strategies as st
from strategies import cases, fast, make_tables

from chmpc.core.check import GameCheckError, all_action_pairs, check_game, interned
from chmpc.core.errors import ConfigError
from chmpc.core.game import Game, GameSpec
from chmpc.core.tabular import TabularGame, tabular_from_arrays
from chmpc.core.trace import StepDecision, Trace
from chmpc.engine.agent import CHAgent
from chmpc.engine.belief import prior_belief
from chmpc.engine.decision import Decision, decide
from chmpc.engine.graph import GameGraph
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.scenarios import load_scenario, scenario_names
from chmpc.scenarios.starts import sample_start

#: Slack on probabilities computed as sums of products (safety, simplex rows): rounding only.
PROB_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class GameCase:
    """A game to check: its settings, the starting states of the check, the closed loop's start."""

    game: Game
    spec: GameSpec
    states: np.ndarray
    x0: np.ndarray
    done: Callable[[np.ndarray], bool] | None = None


def scenario_case(name: str) -> GameCase:
    """A registered scenario: its default start and two starts of its campaign distribution."""
    sc = load_scenario(name)
    rng = np.random.default_rng(0)
    states = np.stack([sc.x0, *(sample_start(sc, rng) for _ in range(2))])
    return GameCase(sc.game, sc.spec, states, sc.x0, sc.done)


def tabular_case() -> GameCase:
    """A random tabular game with zero-probability level-0 branches, built from the file format's arrays."""
    arrays = make_tables(np.random.default_rng(3), 5, 2, 3, integer_rewards=False, sparse=True,
                         safe_kind="random")
    arrays |= {"horizon": np.array(2), "discount": np.array(0.9), "epsilon": np.array(0.2),
               "levels": np.array([0, 1, 2]), "prior": np.array([0.2, 0.3, 0.5])}
    game, spec = tabular_from_arrays(arrays)
    return GameCase(game, spec, game.all_states(), game.row(0))


def custom_game_case() -> GameCase:
    """``examples/custom_game.py``: a user's Game with a path-wise step_is_safe and no is_safe."""
    example = load_example("custom_game")
    spec = GameSpec(horizon=3, discount=0.9, epsilon=0.05, levels=(1, 2), prior=(0.5, 0.5))
    return GameCase(example.Junction(), spec, np.array([[1.0, 1.0], [4.0, 3.0]]), np.array([1.0, 1.0]))


BUILDERS: dict[str, Callable[[], GameCase]] = {
    **{f"scenario-{name}": (lambda name=name: scenario_case(name)) for name in scenario_names()},
    "tabular": tabular_case,
    "custom_game": custom_game_case,
}


@pytest.fixture(scope="module", params=sorted(BUILDERS))
def case(request: pytest.FixtureRequest) -> GameCase:
    return BUILDERS[request.param]()


@pytest.fixture(scope="module")
def models(case: GameCase) -> LevelKModels:
    return LevelKModels(case.game, case.spec)


# -- the contract ----------------------------------------------------------------------------
def test_the_game_keeps_the_contract(case: GameCase) -> None:
    checked = check_game(case.game, case.spec, case.states, rng=np.random.default_rng(1))
    assert checked.shape[1] == case.game.state_dim
    assert len(checked) >= len(np.unique(case.states, axis=0))
    keys = {row.tobytes() for row in interned(checked)}
    assert len(keys) == len(checked)  # distinct rows
    assert all(row.tobytes() in keys for row in interned(case.states))  # the starts are among them


def test_the_engine_interns_stepped_states_as_the_same_rows(case: GameCase) -> None:
    """graph.successors are the ids of T's rows, bit for bit; interning T's rows again gives
    those ids; a second graph of the same game numbers the same rows alike."""
    states = check_game(case.game, case.spec, case.states, rng=np.random.default_rng(2))
    graph = GameGraph(case.game)
    ids = graph.intern(states)
    assert np.array_equal(graph.rows(ids), interned(states))
    succ = graph.successors(ids)
    rows, u1, u2 = all_action_pairs(states, graph.n_actions)
    stepped = np.asarray(case.game.step(rows, u1, u2))
    assert graph.rows(succ.ravel()).tobytes() == interned(stepped).tobytes()
    assert np.array_equal(graph.intern(stepped), succ.ravel())
    assert np.array_equal(graph.intern(case.game.step(rows, u1, u2)), succ.ravel())  # stepped again
    twin = GameGraph(case.game)
    twin_ids = twin.intern(states)
    assert np.array_equal(twin.rows(twin.successors(twin_ids).ravel()), graph.rows(succ.ravel()))


# -- a decision and a closed loop ----------------------------------------------------------
def assert_well_formed(gamma: np.ndarray, value: float | None, safety: float | None,
                       upper_bound: float | None, case: GameCase) -> None:
    """gamma: N rows on the simplex of U^1; safety in [0, 1]; value finite; upper_bound >= value."""
    a1 = case.game.n_actions[0]
    assert gamma.shape == (case.spec.horizon, a1)
    assert np.all(gamma >= 0.0)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=PROB_TOL)
    assert safety is not None and -PROB_TOL <= safety <= 1.0 + PROB_TOL
    assert value is not None and math.isfinite(value)
    if upper_bound is not None:
        assert upper_bound >= value - 1e-9


def test_a_decision_is_well_formed(case: GameCase, models: LevelKModels) -> None:
    d = decide(models, case.x0, prior_belief(models), 0)
    assert isinstance(d, Decision)
    assert_well_formed(d.gamma, d.value, d.safety, d.upper_bound, case)
    assert d.action == int(np.argmax(d.gamma[0]))
    assert d.feasible == (d.safety >= 1.0 - case.spec.epsilon - 1e-9)
    if d.feasible:
        assert d.lower_bound is not None and d.lower_bound <= d.value + 1e-9
    else:
        assert d.upper_bound is None and d.lower_bound is None


def test_a_two_step_closed_loop_is_well_formed(case: GameCase, models: LevelKModels) -> None:
    level = max(case.spec.levels)
    trace = run_episode(case.game, CHAgent(models), LevelKHuman(models, level), case.x0, 2,
                        np.random.default_rng(5), done=case.done, seed=5)
    assert isinstance(trace, Trace) and trace.true_level == level and trace.levels == case.spec.levels
    n = len(trace.ego_actions)
    assert 1 <= n <= 2 and len(trace.env_actions) == n == len(trace.decisions) == len(trace.decision_times)
    assert len(trace.states) == len(trace.beliefs) == n + 1
    assert trace.states[0] == tuple(case.x0.tolist())
    a1, a2 = case.game.n_actions
    for t in range(n):
        u1, u2 = trace.ego_actions[t], trace.env_actions[t]
        assert 0 <= u1 < a1 and 0 <= u2 < a2
        x = np.array([trace.states[t]])
        nxt = np.asarray(case.game.step(x, np.array([u1]), np.array([u2]))[0], dtype=np.float64)
        assert nxt.tobytes() == np.array(trace.states[t + 1]).tobytes()  # the game's own step, bit for bit
    for b in trace.beliefs:
        assert len(b) == len(case.spec.levels) and min(b) >= 0.0 and sum(b) == pytest.approx(1.0, abs=PROB_TOL)
    for d in trace.decisions:
        assert isinstance(d, StepDecision)
        assert_well_formed(np.array(d.gamma), d.value, d.safety, d.upper_bound, case)
    assert all(t >= 0.0 for t in trace.decision_times)


# -- every tabular game passes, and the checker catches a broken game -------------------------
@fast(60)
@given(cases(), st.integers(0, 2**32 - 1))
def test_every_valid_tabular_game_passes(case, seed: int) -> None:
    checked = check_game(case.game, case.spec, rng=np.random.default_rng(seed))
    assert sorted(checked[:, 0].tolist()) == list(range(case.S))  # all states, by default


class Tiny(Game):
    """A well-behaved game on {0, 1, 2, 3}: x' = (x + u1 + u2) mod 4, unsafe at 3."""

    n_actions = (2, 2)
    state_dim = 1

    def step(self, states, u1, u2):
        return (states + (u1 + u2)[:, None]) % 4.0

    def reward(self, player, states, u1, u2):
        return self.step(states, u1, u2)[:, 0] - (u1 if player == 1 else u2)

    def level0_policy(self, player, states):
        return np.full((len(states), 2), 0.5)

    def is_safe(self, states, t):
        return states[:, 0] != 3.0


class RowsNotSummingToOne(Tiny):
    def level0_policy(self, player, states):
        return np.full((len(states), 2), 0.45)


class NegativeProbability(Tiny):
    def level0_policy(self, player, states):
        return np.tile([1.5, -0.5], (len(states), 1))


class Level0OfWrongWidth(Tiny):
    def level0_policy(self, player, states):
        return np.full((len(states), 4), 0.25)


class Level0Raises(Tiny):
    def level0_policy(self, player, states):
        if player == 2:
            raise IndexError("no such table")
        return super().level0_policy(player, states)


class FlatStep(Tiny):
    def step(self, states, u1, u2):
        return super().step(states, u1, u2)[:, 0]


class Float32Step(Tiny):
    def step(self, states, u1, u2):
        return super().step(states, u1, u2).astype(np.float32)


class ListStep(Tiny):
    def step(self, states, u1, u2):
        return super().step(states, u1, u2).tolist()


class NonFiniteStep(Tiny):
    def step(self, states, u1, u2):
        out = super().step(states, u1, u2)
        out[out == 2.0] = np.nan
        return out


class DriftingStep(Tiny):
    """Each call moves the lattice a little: stepping the same state twice differs."""

    calls = 0

    def step(self, states, u1, u2):
        DriftingStep.calls += 1
        return super().step(states, u1, u2) + 1e-3 * DriftingStep.calls


class PositionDependentStep(Tiny):
    """The first row of a batch is treated differently: shuffling changes the rows."""

    def step(self, states, u1, u2):
        out = super().step(states, u1, u2)
        out[0] = (out[0] + 1.0) % 4.0
        return out


class BatchSizeDependentStep(Tiny):
    def step(self, states, u1, u2):
        return (super().step(states, u1, u2) + (len(states) == 1)) % 4.0


class SignOfZeroStep(Tiny):
    """Tells -0.0 from 0.0, which the engine takes for the same state."""

    def step(self, states, u1, u2):
        out = super().step(states, u1, u2)
        out[np.signbit(states[:, 0]) & (states[:, 0] == 0.0)] = 1.0
        return np.where(out == 0.0, -0.0, out)


class WritesIntoStates(Tiny):
    def step(self, states, u1, u2):
        out = super().step(states, u1, u2)
        states[:] = 0.0
        return out


class RewardOfWrongShape(Tiny):
    def reward(self, player, states, u1, u2):
        return super().reward(player, states, u1, u2)[:, None]


class InfiniteReward(Tiny):
    def reward(self, player, states, u1, u2):
        r = super().reward(player, states, u1, u2)
        return np.where(states[:, 0] == 1.0, np.inf, r) if player == 2 else r


class IntegerSafety(Tiny):
    def is_safe(self, states, t):
        return (states[:, 0] != 3.0).astype(np.int64)


class UnsafeEndReportedSafe(Tiny):
    def step_is_safe(self, states, u1, u2, t):
        return np.ones(len(states), dtype=bool)


class SafetyChangesWithTime(Tiny):
    def is_safe(self, states, t):
        return states[:, 0] != float(t % 4)


class Level0ColumnsOutOfRange(Tiny):
    def level0_columns(self, player):
        return (1,)


class Level0ColumnsUnsorted(Tiny):
    state_dim = 2

    def level0_columns(self, player):
        return (1, 0)


class JointRewardsOff(Tiny):
    def rewards(self, states, u1, u2):
        return self.reward(1, states, u1, u2), self.reward(2, states, u1, u2) + 1e-9


class NoSafeSet(Game):
    n_actions = (2, 2)
    state_dim = 1
    step, reward, level0_policy = Tiny.step, Tiny.reward, Tiny.level0_policy


class NoActions(Tiny):
    n_actions = (2, 0)


BROKEN = [
    (RowsNotSummingToOne, "level0_policy(player 1)", "sums to 0.9"),
    (NegativeProbability, "level0_policy(player 1)", "negative probability"),
    (Level0OfWrongWidth, "level0_policy(player 1)", ", 4), expected ("),
    (Level0Raises, "level0_policy(player 2)", "raised IndexError: no such table"),
    (FlatStep, "step", "returned shape"),
    (Float32Step, "step", "float64"),
    (ListStep, "step", "must return a numpy array"),
    (NonFiniteStep, "step", "NaN or inf"),
    (DriftingStep, "step", "not the same bit for bit on calling it again"),
    (PositionDependentStep, "step", "shuffling the batch"),
    (BatchSizeDependentStep, "step", "a batch of one"),
    (SignOfZeroStep, "step", "re-interned"),
    (WritesIntoStates, "step", "writes into the arrays"),
    (RewardOfWrongShape, "reward(player 1)", "returned shape"),
    (InfiniteReward, "reward(player 2)", "NaN or inf"),
    (IntegerSafety, "is_safe", "dtype int64, expected bool"),
    (UnsafeEndReportedSafe, "step_is_safe", "is_safe is False at its end state"),
    (SafetyChangesWithTime, "is_safe", "time_invariant_safety is True"),
    (Level0ColumnsOutOfRange, "level0_columns(player 1)", "at least one column in [0, 1)"),
    (JointRewardsOff, "rewards", "player 2's reward"),
    (NoSafeSet, "is_safe", "defines neither is_safe nor step_is_safe"),
    (NoActions, "n_actions", "two integers >= 1"),
]
TINY_SPEC = GameSpec(horizon=2, discount=0.9, epsilon=0.1, levels=(1,), prior=(1.0,))
TINY_STATES = np.array([[0.0], [1.0]])


def test_the_tiny_game_passes() -> None:
    checked = check_game(Tiny(), TINY_SPEC, TINY_STATES, rng=np.random.default_rng(0))
    assert set(checked[:, 0].tolist()) <= {0.0, 1.0, 2.0, 3.0} and {0.0, 1.0} <= set(checked[:, 0].tolist())


@pytest.mark.parametrize("broken, field, words", BROKEN, ids=[b[0].__name__ for b in BROKEN])
def test_a_broken_game_fails_naming_the_problem(broken: type[Game], field: str, words: str) -> None:
    with pytest.raises(GameCheckError) as err:
        check_game(broken(), TINY_SPEC, TINY_STATES, rng=np.random.default_rng(0))
    assert err.value.field == field
    assert words in str(err.value) and str(err.value).startswith(f"{field}: ")


@pytest.mark.parametrize("states, words", [
    (np.zeros((2, 3)), "rows of 1 numbers"),
    (np.zeros((0, 1)), "rows of 1 numbers"),
    (None, "has no all_states()"),
])
def test_bad_arguments_are_config_errors(states: np.ndarray | None, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        check_game(Tiny(), TINY_SPEC, states, rng=np.random.default_rng(0))
    assert err.value.field == "states" and words in err.value.problem
    assert not isinstance(err.value, GameCheckError)  # the caller's mistake, not the game's
    with pytest.raises(ConfigError, match="spec: must be a GameSpec"):
        check_game(Tiny(), {"horizon": 2}, TINY_STATES, rng=np.random.default_rng(0))  # type: ignore[arg-type]


class Level0ReadsAColumnItDisowns(Tiny):
    """Two columns moving together; level 0 reads column 1 but claims to read column 0 only."""

    state_dim = 2

    def level0_policy(self, player, states):
        return np.where(states[:, 1:] >= 2.0, [1.0, 0.0], [0.0, 1.0])

    def level0_columns(self, player):
        return (0,)


def test_level0_columns_are_checked_against_the_policy() -> None:
    states = np.array([[0.0, 0.0], [0.0, 2.0]])  # equal on column 0, different level 0
    with pytest.raises(GameCheckError) as err:
        check_game(Level0ReadsAColumnItDisowns(), TINY_SPEC, states, rng=np.random.default_rng(0))
    assert err.value.field == "level0_columns(player 1)" and "agree on columns [0]" in str(err.value)
    honest = type("Honest", (Level0ReadsAColumnItDisowns,), {"level0_columns": lambda self, p: (1,)})
    check_game(honest(), TINY_SPEC, states, rng=np.random.default_rng(0))
    with pytest.raises(GameCheckError, match="sorted and distinct"):
        check_game(Level0ColumnsUnsorted(), TINY_SPEC, states, rng=np.random.default_rng(0))


def test_a_tabular_game_is_checked_on_all_its_states_by_default() -> None:
    game = tabular_case().game
    assert isinstance(game, TabularGame)
    checked = check_game(game, tabular_case().spec, rng=np.random.default_rng(0))
    assert checked.tobytes() == game.all_states().tobytes()
