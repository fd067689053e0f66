"""The factored-game protocol: the driving games' per-car step is their step on each car's
columns, bit for bit, anywhere near the road; the conformance check catches one that is not;
blocks that do not partition the row are refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

from chmpc.core.check import GameCheckError, check_player_steps
from chmpc.core.errors import ConfigError
from chmpc.core.factored import factored_step_problem, require_factored
from chmpc.engine.graph import GameGraph
from chmpc.scenarios import PAPER_SCENARIOS, IntersectionGame, load_scenario

SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}


def starts_of(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    sc = SCENARIOS[name]
    return np.array([sc.definition.starts.sample(rng, sc) for _ in range(n)])


def random_states(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """Campaign starts walked 0-4 random steps, then anything near the road: positions on a
    fine grid or arbitrary floats, any speed in the bounds (the boundary speeds mask some
    accelerations), lane centres or not."""
    sc = SCENARIOS[name]
    rows = starts_of(name, rng, n)
    a1, a2 = sc.game.n_actions
    for _ in range(int(rng.integers(0, 5))):
        rows = sc.game.step(rows, rng.integers(0, a1, n), rng.integers(0, a2, n))
    jitter = rng.choice([0.0, 0.25, 1e-3 * rng.normal()], size=(n, 6))
    jitter[:, [2, 5]] = 0.0
    rows = rows + jitter
    for i, car in enumerate(sc.game.cars):
        rows[:, 3 * i + 2] = rng.integers(int(car.v_min), int(car.v_max) + 1, n)
    return rows


# -- the factored protocol --------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@fast(10)
@given(seed=st.integers(0, 2**32 - 1))
def test_player_step_is_step_on_each_car(name, seed):
    sc = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    rows = random_states(name, rng, 40)
    a1, a2 = sc.game.n_actions
    rows, u1, u2 = np.repeat(rows, a1 * a2, axis=0), np.tile(np.repeat(np.arange(a1), a2), 40), np.tile(np.arange(a2), 40 * a1)
    assert factored_step_problem(sc.game, rows, u1, u2) is None
    check_player_steps(sc.game, rows, u1, u2)


class _WrongHuman(IntersectionGame):
    """The human's block steps half a metre too far: no longer ``step`` on its columns."""

    def player_step(self, player, sub_states, u):  # noqa: ANN001
        out = super().player_step(player, sub_states, u)
        if player == 2:
            out[:, 1] += 0.5
        return out


def test_check_catches_a_player_step_that_is_not_step():
    sc = SCENARIOS["intersection"]
    game = _WrongHuman(sc.config)
    rows = starts_of("intersection", np.random.default_rng(0), 3)
    u = np.zeros(3, dtype=np.int64)
    assert "player_step(2)" in factored_step_problem(game, rows, u, u)
    with pytest.raises(GameCheckError, match="player_step"):
        check_player_steps(game, rows, u, u)


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_the_graph_steps_blocks_as_step_does(name):
    """The graph steps a factored game's rows whole by each player's block once per own action:
    the successors it interns are ``step``'s rows (the same ids as stepping every pair)."""
    sc = SCENARIOS[name]
    rows = starts_of(name, np.random.default_rng(1), 6)
    graph = GameGraph(sc.game)
    ids = graph.intern(rows)
    nxt = graph.successors(ids)
    a1, a2 = sc.game.n_actions
    stepped = sc.game.step(np.repeat(rows, a1 * a2, axis=0), np.tile(np.repeat(np.arange(a1), a2), 6),
                           np.tile(np.arange(a2), 6 * a1)) + 0.0
    np.testing.assert_array_equal(graph.rows(nxt.reshape(-1)), stepped)


def test_the_graph_checks_player_step_once():
    """The check against ``step`` runs on the first rows a graph steps whole, not on every batch."""
    sc = SCENARIOS["merging"]
    calls = []

    class Counting(type(sc.game)):
        def step(self, states, u1, u2):  # noqa: ANN001
            calls.append(len(states))
            return super().step(states, u1, u2)

    game = Counting(sc.config)
    graph = GameGraph(game)
    rows = starts_of("merging", np.random.default_rng(2), 6)
    graph.successors(graph.intern(rows[:3]))
    assert len(calls) == 1  # the check's own step
    graph.successors(graph.intern(rows[3:]))
    assert len(calls) == 1


def test_the_graph_steps_whole_rows_when_player_step_is_not_step():
    """A factored game whose player_step disagrees with step: the graph checks the first rows it
    steps, finds it out and steps every row with ``step`` (the reference) from then on."""
    sc = SCENARIOS["intersection"]
    game = _WrongHuman(sc.config)
    rows = starts_of("intersection", np.random.default_rng(0), 4)
    graph = GameGraph(game)
    a1, a2 = game.n_actions
    for part in (rows[:2], rows[2:]):
        nxt = graph.successors(graph.intern(part))
        stepped = game.step(np.repeat(part, a1 * a2, axis=0), np.tile(np.repeat(np.arange(a1), a2), 2),
                            np.tile(np.arange(a2), 2 * a1)) + 0.0
        np.testing.assert_array_equal(graph.rows(nxt.reshape(-1)), stepped)


def test_blocks_must_partition_the_row():
    class Overlapping(IntersectionGame):
        def player_columns(self, player):  # noqa: ANN001
            return (0, 1, 2) if player == 1 else (2, 3, 4)

    with pytest.raises(ConfigError, match="partition"):
        require_factored(Overlapping(SCENARIOS["intersection"].config))
