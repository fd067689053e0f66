"""The ``chmpc tabular`` command: its JSON output against the library, and every bad input."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_input_error, assert_usage_error, invoke

from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.belief import belief_after
from chmpc.core.jsonio import dumps, json_ready as json_safe
from chmpc.engine.decision import decide
from chmpc.core.game import GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.core.tabular import TabularGame, load_tabular, save_tabular

S, A1, A2 = 7, 2, 3
LEVELS, PRIOR = (1, 2), (0.3, 0.7)
TABLE_KEYS = ("next_state", "reward1", "reward2", "safe", "pi1_level0", "pi2_level0")


# -- building games ------------------------------------------------------------------------
def random_game(seed: int, s: int = S, a1: int = A1, a2: int = A2) -> TabularGame:
    """A random tabular game: random transitions, normal rewards, mostly safe states."""
    rng = np.random.default_rng(seed)
    return TabularGame(next_state=rng.integers(0, s, (s, a1, a2)),
                       reward1=rng.normal(size=(s, a1, a2)), reward2=rng.normal(size=(s, a1, a2)),
                       safe=rng.random(s) < 0.85,
                       pi1_level0=rng.dirichlet(np.ones(a1), size=s),
                       pi2_level0=rng.dirichlet(np.ones(a2), size=s))


def default_spec(**changes: object) -> GameSpec:
    settings: dict[str, object] = dict(horizon=2, discount=0.9, epsilon=0.3, levels=LEVELS,
                                       prior=PRIOR, temperature=0.7)
    settings.update(changes)
    return GameSpec(**settings)  # type: ignore[arg-type]


def game_arrays(game: TabularGame, spec: GameSpec) -> dict[str, np.ndarray]:
    """The arrays of the file format, as :func:`save_tabular` writes them."""
    arrays = {k: np.array(getattr(game, k)) for k in TABLE_KEYS}
    arrays.update(horizon=np.array(spec.horizon), discount=np.array(spec.discount),
                  epsilon=np.array(spec.epsilon), temperature=np.array(spec.temperature),
                  levels=np.array(spec.levels, dtype=np.int64), prior=np.array(spec.prior))
    return arrays


def random_walk(game: TabularGame, length: int, seed: int) -> dict[str, list[int]]:
    """A history consistent with T: random ego and environment actions from state 0."""
    rng = np.random.default_rng(seed)
    states, actions = [0], []
    for _ in range(length):
        u1, u2 = int(rng.integers(A1)), int(rng.integers(A2))
        actions.append(u1)
        states.append(int(game.next_state[states[-1], u1, u2]))
    return {"states": states, "ego_actions": actions}


@pytest.fixture
def game_file(tmp_path: Path) -> Path:
    path = tmp_path / "game.npz"
    save_tabular(path, random_game(0), default_spec())
    return path


@pytest.fixture
def write_json(tmp_path: Path) -> Callable[[object], Path]:
    def write(data: object, name: str = "history.json") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else json.dumps(data))
        return path
    return write


def run_json(*args: object) -> dict:
    result = invoke("tabular", *args, "--json")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    return json.loads(result.stdout, parse_constant=_reject_constant)


def _reject_constant(name: str) -> None:
    raise AssertionError(f"JSON output contains {name}")


# -- JSON output ---------------------------------------------------------------------------
def test_json_keys_shapes_and_rows(game_file: Path) -> None:
    out = run_json(game_file)
    assert set(out) == {"pi2", "pi1", "belief", "decision"}
    assert list(out["pi2"]) == [str(k) for k in LEVELS]
    assert list(out["pi1"]) == [str(k) for k in range(max(LEVELS))]
    for tables, width in ((out["pi2"], A2), (out["pi1"], A1)):
        for table in tables.values():
            arr = np.array(table)
            assert arr.shape == (S, width)
            assert np.all(arr >= 0.0)
            np.testing.assert_allclose(arr.sum(axis=1), 1.0, atol=1e-12)
    assert set(out["decision"]) == {"gamma", "value", "safety", "upper_bound", "feasible", "action"}
    assert np.array(out["decision"]["gamma"]).shape == (default_spec().horizon, A1)


def test_policies_match_library(game_file: Path) -> None:
    out = run_json(game_file)
    game, spec = load_tabular(game_file)
    models = LevelKModels(game, spec)
    for k in LEVELS:
        np.testing.assert_allclose(out["pi2"][str(k)], models.policy(2, k, game.all_states()), rtol=1e-12)
    for k in range(max(LEVELS)):
        np.testing.assert_allclose(out["pi1"][str(k)], models.policy(1, k, game.all_states()), rtol=1e-12)


def test_prior_and_decision_without_history(game_file: Path) -> None:
    out = run_json(game_file, "--state", 3)
    game, spec = load_tabular(game_file)
    assert out["belief"] == pytest.approx(list(PRIOR), abs=1e-15)
    expected = decide(LevelKModels(game, spec), game.row(3), np.array(PRIOR), t=0).to_dict()
    _assert_decision(out["decision"], expected)


def test_default_state_is_zero(game_file: Path) -> None:
    assert run_json(game_file)["decision"] == run_json(game_file, "--state", 0)["decision"]


@pytest.mark.parametrize("length", [1, 4])
def test_belief_and_decision_after_history(game_file: Path, write_json, length: int) -> None:
    game, spec = load_tabular(game_file)
    history = random_walk(game, length, seed=length)
    out = run_json(game_file, "--history", write_json(history))
    models = LevelKModels(game, spec)
    rows = [game.row(x) for x in history["states"]]
    belief = belief_after(models, rows, history["ego_actions"])
    np.testing.assert_allclose(out["belief"], belief, rtol=1e-12, atol=1e-15)
    expected = decide(models, rows[-1], belief, t=length).to_dict()
    _assert_decision(out["decision"], expected)
    # --state equal to the history's last state is accepted and changes nothing
    same = run_json(game_file, "--history", write_json(history), "--state", history["states"][-1])
    assert same["decision"] == out["decision"]


def _assert_decision(got: dict, expected: dict) -> None:
    np.testing.assert_allclose(got["gamma"], expected["gamma"], atol=1e-9)
    assert got["value"] == pytest.approx(expected["value"], abs=1e-9)
    assert got["safety"] == pytest.approx(expected["safety"], abs=1e-9)
    assert got["feasible"] == expected["feasible"]
    assert got["action"] == expected["action"]
    if expected["upper_bound"] is None:
        assert got["upper_bound"] is None
    else:
        assert got["upper_bound"] == pytest.approx(expected["upper_bound"], abs=1e-9)


def test_infeasible_decision_prints_null_bound(tmp_path: Path) -> None:
    game = random_game(1)
    unsafe = TabularGame(**{**{k: getattr(game, k) for k in TABLE_KEYS}, "safe": np.zeros(S, bool)})
    path = tmp_path / "unsafe.npz"
    save_tabular(path, unsafe, default_spec(epsilon=0.0))
    decision = run_json(path)["decision"]
    assert decision["feasible"] is False
    assert decision["upper_bound"] is None


# -- episodes ------------------------------------------------------------------------------
def _without_times(out: dict) -> dict:
    episode = dict(out["episode"])
    assert len(episode.pop("decision_times")) == len(episode["ego_actions"])
    return {**out, "episode": episode}


def test_episode_is_deterministic_per_seed(game_file: Path, write_json) -> None:
    game, spec = load_tabular(game_file)
    history = random_walk(game, 2, seed=7)
    args = (game_file, "--history", write_json(history), "--episode", "--true-level", 2,
            "--steps", 6, "--seed", 11)
    first, second = run_json(*args), run_json(*args)
    assert set(first) == {"pi2", "pi1", "belief", "decision", "episode"}
    assert _without_times(first) == _without_times(second)
    episode = first["episode"]
    assert episode["states"][0] == [float(history["states"][-1])]
    assert episode["beliefs"][0] == pytest.approx(first["belief"], abs=1e-15)
    assert episode["true_level"] == 2 and episode["seed"] == 11
    assert len(episode["ego_actions"]) == 6
    # the same episode from the library, the environment drawing from default_rng(seed)
    models = LevelKModels(game, spec)
    rows = [game.row(x) for x in history["states"]]
    belief = belief_after(models, rows, history["ego_actions"])
    trace = run_episode(game, CHAgent(models, AgentOptions()), LevelKHuman(models, 2), rows[-1], 6,
                        np.random.default_rng(11), t0=2, belief0=belief, seed=11)
    expected = json.loads(json.dumps(trace.to_dict()))
    for key in ("states", "ego_actions", "env_actions", "levels", "true_level", "seed"):
        assert episode[key] == expected[key], key
    np.testing.assert_allclose(episode["beliefs"], expected["beliefs"], rtol=1e-12, atol=1e-15)
    for got, want in zip(episode["decisions"], expected["decisions"]):
        np.testing.assert_allclose(got["gamma"], want["gamma"], atol=1e-9)
        assert got["value"] == pytest.approx(want["value"], abs=1e-9)


def test_episode_true_level_outside_k(game_file: Path) -> None:
    out = run_json(game_file, "--episode", "--true-level", 0, "--steps", 3)
    assert out["episode"]["true_level"] == 0
    assert len(out["episode"]["states"]) == 4


# -- the summary ---------------------------------------------------------------------------
def test_summary_mode(game_file: Path, write_json) -> None:
    game, _ = load_tabular(game_file)
    result = invoke("tabular", game_file, "--history", write_json(random_walk(game, 3, 0)),
                    "--episode", "--true-level", 1, "--steps", 3)
    assert result.exit_code == 0, result.stderr
    text = result.stdout
    for word in ("belief", "pi2, level 1", "pi1, level 0", "decision at state", "episode"):
        assert word in text
    assert "3 transitions" in text


def test_summary_truncates_large_tables(tmp_path: Path) -> None:
    path = tmp_path / "large.npz"
    save_tabular(path, random_game(2, s=40), default_spec(horizon=1))
    result = invoke("tabular", path, "--rows", 5)
    assert result.exit_code == 0, result.stderr
    assert "first 5 of 40 states" in result.stdout


# -- NaN never reaches the JSON ------------------------------------------------------------
def test_json_safe_replaces_non_finite() -> None:
    value = {"a": [1.0, math.nan, (np.float64(math.inf), np.int64(3))], "b": None}
    assert json_safe(value) == {"a": [1.0, None, [None, 3]], "b": None}
    assert "NaN" not in dumps({"x": np.array([np.nan, -np.inf])})


# -- bad game files ------------------------------------------------------------------------
def _set(key: str, value: object) -> Callable[[dict], None]:
    def edit(arrays: dict) -> None:
        arrays[key] = np.asarray(value)
    return edit


def _drop(key: str) -> Callable[[dict], None]:
    return lambda arrays: arrays.pop(key)


def _edit_entry(key: str, index: tuple, value: float) -> Callable[[dict], None]:
    def edit(arrays: dict) -> None:
        arr = arrays[key].copy()
        arr[index] = value
        arrays[key] = arr
    return edit


def _cast(key: str, dtype: type) -> Callable[[dict], None]:
    def edit(arrays: dict) -> None:
        arrays[key] = arrays[key].astype(dtype)
    return edit


BAD_GAMES = {
    "missing key": (_drop("reward2"), "reward2"),
    "missing optional-free key": (_drop("prior"), "prior"),
    "unknown key": (_set("rewards", np.zeros(3)), "rewards"),
    "wrong shape": (_set("reward1", np.zeros((S, A1))), "reward1"),
    "wrong shape safe": (_set("safe", np.ones(S + 1, bool)), "safe"),
    "wrong dtype next_state": (_cast("next_state", np.float64), "next_state"),
    "wrong dtype horizon": (_set("horizon", 2.0), "horizon"),
    "horizon not 0-d": (_set("horizon", [2]), "horizon"),
    "next_state out of range": (_edit_entry("next_state", (0, 0, 0), S), "next_state"),
    "next_state negative": (_edit_entry("next_state", (1, 1, 1), -1), "next_state"),
    "pi1 row sum": (_edit_entry("pi1_level0", (2, 0), 5.0), "pi1_level0"),
    "pi2 row sum": (_edit_entry("pi2_level0", (0, 1), 0.9), "pi2_level0"),
    "nan reward": (_edit_entry("reward1", (0, 0, 0), np.nan), "reward1"),
    "inf reward": (_edit_entry("reward2", (1, 0, 2), np.inf), "reward2"),
    "prior sum": (_set("prior", [0.7, 0.7]), "prior"),
    "prior negative": (_set("prior", [1.5, -0.5]), "prior"),
    "prior length": (_set("prior", [1.0]), "prior"),
    "epsilon above 1": (_set("epsilon", 1.5), "epsilon"),
    "epsilon negative": (_set("epsilon", -0.1), "epsilon"),
    "horizon zero": (_set("horizon", 0), "horizon"),
    "temperature zero": (_set("temperature", 0.0), "temperature"),
    "temperature negative": (_set("temperature", -1.0), "temperature"),
    "discount zero": (_set("discount", 0.0), "discount"),
    "levels negative": (_set("levels", [-1, 2]), "levels"),
}


@pytest.mark.parametrize("case", list(BAD_GAMES))
def test_bad_game_file(tmp_path: Path, case: str) -> None:
    edit, field = BAD_GAMES[case]
    arrays = game_arrays(random_game(0), default_spec())
    edit(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    assert_input_error(invoke("tabular", path, "--json"), field)


def test_unreadable_game_file(tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    assert_input_error(invoke("tabular", missing), str(missing))
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip file")
    assert_input_error(invoke("tabular", junk, "--json"), str(junk))
    npy = tmp_path / "array.npz"
    with npy.open("wb") as f:
        np.save(f, np.zeros(3))
    assert_input_error(invoke("tabular", npy), str(npy))


# -- bad histories and options -------------------------------------------------------------
def _bad_histories(game: TabularGame) -> dict[str, tuple[object, str]]:
    good = random_walk(game, 3, seed=5)
    x0, u0 = good["states"][0], good["ego_actions"][0]
    unreachable = next(x for x in range(S) if x not in game.next_state[x0, u0])
    return {
        "not json": ("{states: [0]", "history"),
        "not an object": ([0, 1], "history"),
        "missing states": ({"ego_actions": []}, "history: states"),
        "missing ego_actions": ({"states": [0]}, "history: ego_actions"),
        "unknown key": ({**good, "env_actions": [0, 0, 0]}, "history: env_actions"),
        "states not a list": ({"states": 0, "ego_actions": []}, "history: states"),
        "empty states": ({"states": [], "ego_actions": []}, "history: states"),
        "lengths": ({"states": good["states"], "ego_actions": good["ego_actions"][:2]},
                    "history: ego_actions"),
        "state not int": ({"states": [0.0], "ego_actions": []}, "history: states[0]"),
        "state bool": ({"states": [True], "ego_actions": []}, "history: states[0]"),
        "state out of range": ({"states": good["states"][:3] + [S], "ego_actions": good["ego_actions"]},
                               "history: states[3]"),
        "action out of range": ({"states": good["states"], "ego_actions": good["ego_actions"][:2] + [A1]},
                                "history: ego_actions[2]"),
        "action negative": ({"states": good["states"], "ego_actions": [-1] + good["ego_actions"][1:]},
                            "history: ego_actions[0]"),
        "inconsistent with T": ({"states": [x0, unreachable], "ego_actions": [u0]}, "history: states[1]"),
    }


@pytest.mark.parametrize("case", list(_bad_histories(random_game(0))))
def test_bad_history(game_file: Path, write_json, case: str) -> None:
    game, _ = load_tabular(game_file)
    data, field = _bad_histories(game)[case]
    assert_input_error(invoke("tabular", game_file, "--history", write_json(data), "--json"), field)


def test_missing_history_file(game_file: Path, tmp_path: Path) -> None:
    assert_input_error(invoke("tabular", game_file, "--history", tmp_path / "none.json"), "history")


@pytest.mark.parametrize("args, field", [
    (("--state", S), "--state"),
    (("--state", -1), "--state"),
    (("--episode", "--true-level", -1), "--true-level"),
])
def test_bad_option_values(game_file: Path, args: tuple, field: str) -> None:
    assert_input_error(invoke("tabular", game_file, *args, "--json"), field)


def test_state_differs_from_history(game_file: Path, write_json) -> None:
    game, _ = load_tabular(game_file)
    history = random_walk(game, 2, seed=3)
    other = (history["states"][-1] + 1) % S
    assert_input_error(invoke("tabular", game_file, "--history", write_json(history), "--state", other),
                       "--state")


@pytest.fixture
def blind_game_file(tmp_path: Path) -> Path:
    """K = {0} and an environment whose level-0 policy always plays u2 = 0; u2 = i leads to state i."""
    s = 3
    next_state = np.broadcast_to(np.arange(s), (s, 1, s)).copy()
    reward2 = np.broadcast_to(np.arange(s, dtype=float), (s, 1, s)).copy()  # favours u2 != 0
    game = TabularGame(next_state=next_state, reward1=np.zeros((s, 1, s)), reward2=reward2,
                       safe=np.ones(s, bool), pi1_level0=np.ones((s, 1)),
                       pi2_level0=np.tile([1.0, 0.0, 0.0], (s, 1)))
    path = tmp_path / "blind.npz"
    save_tabular(path, game, default_spec(levels=(0,), prior=(1.0,)))
    return path


def test_impossible_observation_in_history(blind_game_file: Path, write_json) -> None:
    history = write_json({"states": [0, 0, 2], "ego_actions": [0, 0]})
    assert_input_error(invoke("tabular", blind_game_file, "--history", history, "--json"),
                       "history: states[2]")
    robust = run_json(blind_game_file, "--history", history, "--likelihood-floor", 1e-6)
    assert robust["belief"] == [1.0]
    assert robust["pi1"] == {}


def test_impossible_observation_in_episode(blind_game_file: Path) -> None:
    # a level-1 environment plays u2 != 0 with positive probability, which level 0 rules out
    result = invoke("tabular", blind_game_file, "--episode", "--true-level", 1, "--steps", 30, "--json")
    assert_input_error(result, "episode")


@pytest.mark.parametrize("args", [
    ("--state", "abc"),
    ("--episode",),
    ("--steps", "3"),
    ("--episode", "--true-level", "1", "--steps", "-1"),
    ("--no-such-option",),
])
def test_click_usage_errors(game_file: Path, args: tuple) -> None:
    assert_usage_error(invoke("tabular", game_file, *args))


def test_help() -> None:
    result = invoke("--help")
    assert result.exit_code == 0 and "tabular" in result.stdout
    result = invoke("tabular", "--help")
    assert result.exit_code == 0 and "--history" in result.stdout


# -- the installed console script ----------------------------------------------------------
def _console_script() -> str:
    script = shutil.which("chmpc", path=str(Path(sys.executable).parent)) or shutil.which("chmpc")
    if script is None:
        pytest.skip("the chmpc console script is not installed")
    return script


def test_console_script(game_file: Path, tmp_path: Path) -> None:
    script = _console_script()
    ok = subprocess.run([script, "tabular", str(game_file), "--json"], capture_output=True,
                        text=True, timeout=60, check=False)
    assert ok.returncode == 0, ok.stderr
    assert set(json.loads(ok.stdout)) == {"pi2", "pi1", "belief", "decision"}
    arrays = game_arrays(random_game(0), default_spec())
    arrays["epsilon"] = np.array(2.0)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    err = subprocess.run([script, "tabular", str(bad)], capture_output=True, text=True, timeout=60,
                         check=False)
    assert err.returncode == 2
    assert err.stdout == ""
    assert err.stderr.strip().splitlines() == [err.stderr.strip()]
    assert err.stderr.startswith("error: epsilon: ")
