"""A scenario is one module plus one TOML file: registered from the tests, it runs through every
command (reproduce, robustness, a 2-episode campaign, run with its pictures) with no edit
anywhere else in chmpc."""

from __future__ import annotations

import csv
import importlib.util
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from helpers import assert_png, run_ok

from chmpc.core.check import check_game
from chmpc.core.trace import Trace
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario, register, scenario_names, unregister
from chmpc.studies.reproduce import reproduce, summary_markdown

HERE = Path(__file__).parent


def load_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("following_scenario", HERE / "following.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def following() -> Iterator[ModuleType]:
    module = load_module()
    register(module.DEFINITION)
    yield module
    unregister(module.DEFINITION.name)


def test_it_is_registered_and_loads(following: ModuleType) -> None:
    assert scenario_names() == (*PAPER_SCENARIOS, "following")
    sc = load_scenario("following")
    assert sc.definition is following.DEFINITION and isinstance(sc.game, following.FollowingGame)
    assert sc.x0.tolist() == [-12.0, 1.8, 8.0, 0.0, 1.8, 8.0]
    # a TOML path names the scenario too, and overrides validate like the file
    assert load_scenario(HERE / "following.toml", {"initial": {"ego": {"speed": 6}}}).x0[2] == 6.0


def test_it_keeps_the_game_contract(following: ModuleType) -> None:
    sc = load_scenario("following")
    rng = np.random.default_rng(0)
    starts = np.stack([sc.x0, *(sc.definition.starts.sample(rng, sc) for _ in range(2))])
    checked = check_game(sc.game, sc.spec, starts, rng=rng)
    assert len(checked) > len(starts) and checked.shape[1] == sc.game.state_dim


def test_reproduce(following: ModuleType) -> None:
    results = reproduce(["following"])
    assert [(r.scenario, r.human_level) for r in results] == [("following", 1), ("following", 2)]
    assert all(r.holds and r.outcome.safe and r.outcome.min_gap >= 8.0 for r in results)
    table = summary_markdown(results)
    assert "| following | level-1 | the ego follows without collision |" in table


def test_reproduce_command(following: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "repro"
    stdout = run_ok("reproduce", "--scenario", "following", "--out", out)
    summary = (out / "summary.md").read_text()
    assert summary in stdout
    assert [line.split("|")[1:3] for line in summary.splitlines()[2:]] == [
        [" following ", " level-1 "], [" following ", " level-2 "]]
    assert_png(out / "following-figure.png")
    assert Trace.load(out / "following-level2.json").true_level == 2
    assert not list(out.glob("intersection*"))


def test_robustness_command(following: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "robustness.md"
    stdout = run_ok("robustness", "--scenario", "following", "--out", out)
    report = out.read_text()
    assert report in stdout
    assert "| following | level-1 | 4 | 4/4 | 4/4 |" in report  # outcome, no collision
    assert "gap 10/14 m x speed (both) 6/8 m/s" in report


def test_eval_command(following: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    run_ok("eval", "following", "--egos", "ch,levelk-2", "--humans", "1,2", "--episodes", 2,
           "--workers", 1, "--no-tables", "--out", out)
    with open(out / "episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {r["scenario"] for r in rows} == {"following"}
    assert {(r["ego"], r["human"]) for r in rows} == {(e, h) for e in ("ch", "levelk-2") for h in ("1", "2")}
    assert_png(out / "success_vs_collision.png")
    assert "| ch | 1 | 2 |" in (out / "summary.md").read_text()


def test_run_command_draws_its_pictures(following: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "run"
    stdout = run_ok("run", "following", "--human-level", 2, "--out", out)
    trace = Trace.load(out / "following-level2.json")
    assert trace.n_steps == 8 and trace.true_level == 2
    for name in ("following-level2-scene.png", "following-level2-belief.png"):
        assert_png(out / name)
    assert (out / "following-level2.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert "reached the goal" in stdout


def test_it_has_a_gymnasium_environment(following: ModuleType) -> None:
    """One more ``register_envs()`` gives the new scenario its id; its game states no road box,
    so its positions are unbounded (the one thing Gymnasium's checker warns about)."""
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from chmpc.gym import register_envs

    assert register_envs()[-1] == "chmpc/Following-v0"
    try:
        env = gymnasium.make("chmpc/Following-v0", human="2")
        assert np.isinf(env.observation_space.low[[0, 1, 3, 4]]).all()
        assert env.observation_space.low[[2, 5]].tolist() == [0.0, 0.0]  # the speeds stay bounded
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert caught and all("infinity" in str(w.message) for w in caught)
    finally:
        del gymnasium.registry["chmpc/Following-v0"]
