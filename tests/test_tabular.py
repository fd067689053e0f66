"""Tabular games and the .npz format; GameSpec validation; a non-tabular Game (conformance)."""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from oracles import LevelKOracle, enumerate_prediction, safe_set_step
from strategies import Case, cases, fast, make_tables

from chmpc.engine.agent import CHAgent
from chmpc.engine.belief import update_belief
from chmpc.engine.decision import decide
from chmpc.core.errors import ConfigError
from chmpc.core.game import Game, GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.sparse import predict, sequence_tables
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.core.tabular import (
    REQUIRED,
    TabularGame,
    load_tabular,
    save_tabular,
    tabular_from_arrays,
)


def _base_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    tables = make_tables(rng, 4, 2, 3, integer_rewards=False, sparse=True, safe_kind="random")
    return {**tables, "horizon": np.array(2), "discount": np.array(0.9), "epsilon": np.array(0.1),
            "temperature": np.array(1.0), "levels": np.array([1, 2]), "prior": np.array([0.5, 0.5])}


def _with(field: str, value) -> dict[str, np.ndarray]:
    arrays = _base_arrays()
    arrays[field] = value(arrays[field]) if callable(value) else value
    return arrays


def _set(arr, idx, v):
    arr = np.array(arr, dtype=np.result_type(arr, np.asarray(v)))
    arr[idx] = v
    return arr


BAD_FILES = [
    ("next_state", lambda a: a.astype(float)),
    ("next_state", lambda a: a[:, :, 0]),
    ("next_state", lambda a: _set(a, (0, 0, 0), 4)),
    ("next_state", lambda a: _set(a, (1, 1, 2), -1)),
    ("reward1", lambda a: _set(a, (0, 1, 2), np.nan)),
    ("reward2", lambda a: _set(a, (3, 0, 0), np.inf)),
    ("reward1", lambda a: a[:, :, :2]),
    ("reward2", lambda a: a.astype(str)),
    ("safe", lambda a: a[:3]),
    ("safe", lambda a: a.astype(float)),
    ("safe", lambda a: a.astype(int) * 2),
    ("pi1_level0", lambda a: a * 0.9),
    ("pi2_level0", lambda a: _set(a, (2, 0), -0.5)),
    ("pi2_level0", lambda a: a[:, :2]),
    ("pi1_level0", lambda a: _set(a, (0, 0), np.nan)),
    ("horizon", np.array(0)),
    ("horizon", np.array([2])),
    ("horizon", np.array(2.0)),
    ("discount", np.array(0.0)),
    ("discount", np.array(1.5)),
    ("discount", np.array(np.nan)),
    ("epsilon", np.array(-0.1)),
    ("epsilon", np.array(1.1)),
    ("temperature", np.array(0.0)),
    ("temperature", np.array(-1.0)),
    ("levels", np.array([1.0, 2.0])),
    ("levels", np.array([[1, 2]])),
    ("levels", np.array([-1, 2])),
    ("levels", np.array([2, 2])),
    ("prior", np.array([0.6, 0.6])),
    ("prior", np.array([1.5, -0.5])),
    ("prior", np.array([1.0])),
    ("prior", np.array([np.nan, 0.5])),
]


@pytest.mark.parametrize("field, bad", BAD_FILES)
def test_bad_file_fields_raise_config_error_naming_the_field(field, bad):
    with pytest.raises(ConfigError) as err:
        tabular_from_arrays(_with(field, bad))
    assert err.value.field == field
    assert str(err.value).startswith(f"{field}: ")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("field", REQUIRED)
def test_missing_field(field):
    arrays = _base_arrays()
    del arrays[field]
    with pytest.raises(ConfigError) as err:
        tabular_from_arrays(arrays)
    assert err.value.field == field and "missing" in err.value.problem


def test_unknown_field_and_optional_temperature():
    with pytest.raises(ConfigError) as err:
        tabular_from_arrays({**_base_arrays(), "rewards": np.zeros(3)})
    assert err.value.field == "rewards"
    arrays = _base_arrays()
    del arrays["temperature"]
    _, spec = tabular_from_arrays(arrays)
    assert spec.temperature == 1.0
    # 0/1 integers are accepted for the safe set
    game, _ = tabular_from_arrays(_with("safe", lambda a: a.astype(np.int64)))
    np.testing.assert_array_equal(game.safe, _base_arrays()["safe"])


def test_the_game_owns_read_only_copies():
    arrays = _base_arrays()
    game, _ = tabular_from_arrays(arrays)
    before = game.reward1.copy()
    arrays["reward1"][0, 0, 0] += 100.0
    np.testing.assert_array_equal(game.reward1, before)
    with pytest.raises(ValueError):
        game.reward1[0, 0, 0] = 1.0


SPEC_OK = {"horizon": 2, "discount": 0.9, "epsilon": 0.1, "levels": (1, 2), "prior": (0.5, 0.5),
           "temperature": 1.0}
BAD_SPECS = [
    ("horizon", 0), ("horizon", -3), ("horizon", 1.5), ("horizon", True),
    ("discount", 0.0), ("discount", 1.01), ("discount", float("nan")),
    ("epsilon", -1e-9), ("epsilon", 1.5), ("epsilon", float("inf")),
    ("temperature", 0.0), ("temperature", -2.0), ("temperature", float("nan")),
    ("levels", ()), ("levels", (1, -1)), ("levels", (1, 1)),
    ("prior", (0.5,)), ("prior", (0.7, 0.7)), ("prior", (1.2, -0.2)), ("prior", (float("nan"), 1.0)),
]


@pytest.mark.parametrize("field, value", BAD_SPECS)
def test_bad_spec_raises_config_error_naming_the_field(field, value):
    kwargs = dict(SPEC_OK)
    kwargs[field] = value
    if field == "levels" and value == ():
        kwargs["prior"] = ()
    with pytest.raises(ConfigError) as err:
        GameSpec(**kwargs)
    assert err.value.field == field


# Regression: a non-integer level was once truncated (1.5 -> 1) instead of rejected.
def test_non_integer_level_is_rejected():
    with pytest.raises(ConfigError) as err:
        GameSpec(**{**SPEC_OK, "levels": (1.5, 2)})
    assert err.value.field == "levels"


# Regression: a non-number setting once raised TypeError instead of naming the field.
@pytest.mark.parametrize("field", ["discount", "epsilon", "temperature"])
def test_non_numeric_setting_names_the_field(field):
    with pytest.raises(ConfigError) as err:
        GameSpec(**{**SPEC_OK, field: None})
    assert err.value.field == field


def test_load_errors(tmp_path):
    with pytest.raises(ConfigError):
        load_tabular(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(ConfigError):
        load_tabular(junk)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **{**_base_arrays(), "prior": np.array([0.5, 0.5], dtype=object)})
    with pytest.raises(ConfigError):
        load_tabular(pickled)


@fast(25)
@given(cases())
def test_save_load_round_trip(case):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "game.npz"
        save_tabular(path, case.game, case.spec)
        with np.load(path) as data:
            assert set(data.files) == set(case.arrays())
        game, spec = load_tabular(path)
    assert spec == case.spec
    for name, arr in case.arrays().items():
        if hasattr(game, name):
            np.testing.assert_array_equal(getattr(game, name), arr)
    # and the file's arrays through tabular_from_arrays give the same game
    game2, spec2 = tabular_from_arrays(case.arrays())
    assert spec2 == spec
    np.testing.assert_array_equal(game2.next_state, game.next_state)


@fast(25)
@given(cases())
def test_tabular_game_interface_matches_its_tables(case):
    g = case.game
    s, a1, a2 = np.meshgrid(np.arange(case.S), np.arange(case.A1), np.arange(case.A2), indexing="ij")
    s, a1, a2 = s.ravel(), a1.ravel(), a2.ravel()
    rows = s.astype(float)[:, None]
    assert g.n_actions == (case.A1, case.A2) and g.state_dim == 1 and g.n_states == case.S
    np.testing.assert_array_equal(g.step(rows, a1, a2)[:, 0], g.next_state[s, a1, a2])
    np.testing.assert_array_equal(g.reward(1, rows, a1, a2), g.reward1[s, a1, a2])
    np.testing.assert_array_equal(g.reward(2, rows, a1, a2), g.reward2[s, a1, a2])
    np.testing.assert_array_equal(g.is_safe(rows, 0), g.safe[s])
    np.testing.assert_array_equal(g.level0_policy(1, g.all_states()), g.pi1_level0)
    np.testing.assert_array_equal(g.level0_policy(2, g.all_states()), g.pi2_level0)
    with pytest.raises(ConfigError):
        g.check_state("--state", case.S)
    with pytest.raises(ConfigError):
        g.check_ego_action("ego_actions", case.A1)
    assert g.check_state("--state", case.S - 1) == case.S - 1


# -- a game whose states are 2-float rows (conformance) --------------------------------------
class LaneChase(Game):
    """Two cars on a short lane: positions p (ego) and q (other) on the lattice {0, .5, 1, 1.5}.

    Ego: stay / forward / back by 0.5; other: stay / forward. Positions clip to [0, 1.5].
    Rewards: progress, with a penalty for sharing a cell; the safe set is p != q.
    """

    STEP1 = np.array([0.0, 0.5, -0.5])
    STEP2 = np.array([0.0, 0.5])

    @property
    def n_actions(self):
        return 3, 2

    @property
    def state_dim(self):
        return 2

    def step(self, states, u1, u2):
        p = np.clip(states[:, 0] + self.STEP1[u1], 0.0, 1.5)
        q = np.clip(states[:, 1] + self.STEP2[u2], 0.0, 1.5)
        return np.stack([p, q], axis=1)

    def reward(self, player, states, u1, u2):
        nxt = self.step(states, u1, u2)
        crash = (nxt[:, 0] == nxt[:, 1]).astype(float)
        if player == 1:
            return nxt[:, 0] - 2.0 * crash - 0.1 * (u1 == 2)
        return nxt[:, 1] - 1.0 * crash + 0.2 * (states[:, 1] < states[:, 0])

    def level0_policy(self, player, states):
        m = len(states)
        if player == 1:
            return np.tile([0.5, 0.3, 0.2], (m, 1))
        behind = states[:, 1] < states[:, 0]
        return np.where(behind[:, None], [0.2, 0.8], [0.6, 0.4])

    def is_safe(self, states, t):
        return states[:, 0] != states[:, 1]


LANE = np.array([0.0, 0.5, 1.0, 1.5])


def _lane_rows() -> np.ndarray:
    return np.array([[p, q] for p in LANE for q in LANE])


def _lane_index(row) -> int:
    p, q = (round(2 * float(v)) for v in np.ravel(row))
    return 4 * p + q


def _tabulate(game: Game) -> TabularGame:
    """The same game as tables, built only through the Game interface."""
    rows = _lane_rows()
    n = len(rows)
    a1, a2 = game.n_actions
    ns = np.zeros((n, a1, a2), dtype=np.int64)
    r1, r2 = np.zeros((n, a1, a2)), np.zeros((n, a1, a2))
    for u1, u2 in itertools.product(range(a1), range(a2)):
        uu1, uu2 = np.full(n, u1), np.full(n, u2)
        ns[:, u1, u2] = [_lane_index(r) for r in game.step(rows, uu1, uu2)]
        r1[:, u1, u2] = game.reward(1, rows, uu1, uu2)
        r2[:, u1, u2] = game.reward(2, rows, uu1, uu2)
    return TabularGame(next_state=ns, reward1=r1, reward2=r2, safe=game.is_safe(rows, 0),
                       pi1_level0=game.level0_policy(1, rows), pi2_level0=game.level0_policy(2, rows))


LANE_SPEC = GameSpec(horizon=3, discount=0.9, epsilon=0.15, levels=(0, 1, 2), prior=(0.2, 0.4, 0.4),
                     temperature=0.8)


def test_row_state_game_equals_its_tabulation():
    """LevelKModels, predict, decide and Eq. Bayesian give the same numbers on the 2-float-row game
    as on its tabulation, and the same as the plain oracles."""
    game = LaneChase()
    table = _tabulate(game)
    rows = _lane_rows()
    m_rows, m_tab = LevelKModels(game, LANE_SPEC), LevelKModels(table, LANE_SPEC)
    oracle = LevelKOracle.from_game(table, LANE_SPEC)
    for player, k in itertools.product((1, 2), (0, 1, 2, 3)):
        got = m_rows.policy(player, k, rows)
        np.testing.assert_allclose(got, m_tab.policy(player, k, table.all_states()), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got, oracle.policy_table(player, k), rtol=1e-10, atol=1e-13)
    b = np.array([0.1, 0.3, 0.6])
    pi2 = {k: oracle.policy_table(2, k) for k in LANE_SPEC.levels}
    rng = np.random.default_rng(0)
    for i in (1, 4, 7, 12):
        gamma = rng.dirichlet(np.ones(3), size=3)
        out = predict(m_rows, rows[i], b, gamma)
        ref = predict(m_tab, table.row(i), b, gamma)
        value, safety = enumerate_prediction(table.next_state, table.reward1, safe_set_step(table.safe), pi2,
                                             LANE_SPEC.levels, b, gamma, LANE_SPEC.discount, i)
        assert out.value == pytest.approx(ref.value, abs=1e-12) == pytest.approx(value, abs=1e-10)
        assert out.safety == pytest.approx(ref.safety, abs=1e-12) == pytest.approx(safety, abs=1e-10)
        t_rows, t_tab = sequence_tables(m_rows, rows[i], b), sequence_tables(m_tab, table.row(i), b)
        np.testing.assert_allclose(t_rows.value, t_tab.value, atol=1e-12)
        np.testing.assert_allclose(t_rows.safety, t_tab.safety, atol=1e-12)
        d_rows, d_tab = decide(m_rows, rows[i], b), decide(m_tab, table.row(i), b)
        # (tables agree to rounding only, so the solver's path may differ in the last digits)
        np.testing.assert_allclose(d_rows.gamma, d_tab.gamma, atol=1e-6)
        assert d_rows.value == pytest.approx(d_tab.value, abs=1e-7) and d_rows.feasible == d_tab.feasible
        assert d_rows.upper_bound == pytest.approx(d_tab.upper_bound, abs=1e-12)
        assert d_rows.safety >= 1 - LANE_SPEC.epsilon - 1e-9 - 1e-12 or not d_rows.feasible
        for u1, u2 in itertools.product(range(3), range(2)):
            y = game.step(rows[i][None], np.array([u1]), np.array([u2]))[0]
            np.testing.assert_allclose(update_belief(m_rows, b, rows[i], u1, y),
                                       update_belief(m_tab, b, table.row(i), u1, table.row(_lane_index(y))),
                                       rtol=1e-12)


def test_row_state_episode_equals_the_tabular_episode():
    game = LaneChase()
    table = _tabulate(game)
    x0 = np.array([0.0, 0.5])
    traces = []
    for g, start in ((game, x0), (table, table.row(_lane_index(x0)))):
        models = LevelKModels(g, LANE_SPEC)
        traces.append(run_episode(g, CHAgent(models), LevelKHuman(models, 2), start, 6,
                                  np.random.default_rng(42)))
    rows_tr, tab_tr = traces
    assert rows_tr.ego_actions == tab_tr.ego_actions and rows_tr.env_actions == tab_tr.env_actions
    assert [_lane_index(s) for s in rows_tr.states] == [int(s[0]) for s in tab_tr.states]
    np.testing.assert_allclose(rows_tr.beliefs, tab_tr.beliefs, rtol=1e-12)
    assert all(len(s) == 2 for s in rows_tr.states)


def test_negative_zero_is_the_same_state():
    models = LevelKModels(LaneChase(), LANE_SPEC)
    a = models.policy(2, 2, np.array([[0.0, 0.5]]))
    n = models.graph.n_states
    b = models.policy(2, 2, np.array([[-0.0, 0.5]]))
    np.testing.assert_array_equal(a, b)
    assert models.graph.n_states == n


def test_case_helper_round_trips():
    """The strategies' Case.arrays() is a valid file (guards the test helpers themselves)."""
    rng = np.random.default_rng(1)
    game = TabularGame(**make_tables(rng, 3, 2, 2, integer_rewards=True, sparse=True, safe_kind="none"))
    case = Case(game=game, spec=GameSpec(**SPEC_OK))
    g2, s2 = tabular_from_arrays(case.arrays())
    assert s2 == case.spec and not g2.safe.any()
