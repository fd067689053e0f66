"""The paper's Section V outcomes in closed loop, six cases (3 scenarios x human level 1, 2).

The human samples its actions from pi^{2,sigma} with a seeded Generator; the ego is the
cognitive-hierarchy agent with the prior 0.5 / 0.5. Each case runs from the packaged default
start with two seeds and from one other start; in all of them the outcome held for every seed
tried (the sampled actions differ, the outcome does not).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from chmpc.engine.agent import CHAgent
from chmpc.scenarios import Scenario, load_scenario
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode

OTHER_START = {
    "intersection": {"initial": {"ego": {"position": -30.0}, "human": {"position": -30.0}}},
    "overtaking": {"initial": {"ego": {"x": -4.0}}},
    "merging": {"initial": {"ego": {"x": -4.0}, "human": {"x": -4.0}}},
}
CASES = [(name, level, start, seed)
         for name in ("intersection", "overtaking", "merging")
         for level in (1, 2)
         for start, seed in (("default", 0), ("default", 1), ("other", 0))]


@pytest.fixture(scope="module")
def models() -> dict[str, tuple[Scenario, LevelKModels]]:
    out = {}
    for name in ("intersection", "overtaking", "merging"):
        sc = load_scenario(name)
        out[name] = (sc, LevelKModels(sc.game, sc.spec))
    return out


def play(models, name: str, level: int, start: str, seed: int) -> tuple[Scenario, Any, Any]:  # noqa: ANN001
    sc, m = models[name]
    x0 = sc.x0 if start == "default" else load_scenario(name, OTHER_START[name]).x0
    trace = run_episode(sc.game, CHAgent(m), LevelKHuman(m, level), x0, sc.steps,
                        np.random.default_rng(seed), done=sc.done)
    return sc, trace, sc.outcome(trace.states, trace.ego_actions, trace.env_actions)


def belief_step(trace, level: int) -> int | None:  # noqa: ANN001
    b = np.asarray(trace.beliefs)[:, list(trace.levels).index(level)]
    hits = np.flatnonzero(b > 0.9)
    return int(hits[0]) if len(hits) else None


@pytest.mark.parametrize("name, level, start, seed", CASES)
def test_paper_outcome(models, name, level, start, seed) -> None:  # noqa: ANN001
    sc, trace, out = play(models, name, level, start, seed)
    assert sc.done(np.asarray(trace.states[-1])), "the task did not finish within the episode"
    assert out.safe and out.safe_at_samples  # no collision, between samples or at them
    k = belief_step(trace, level)
    assert k is not None and k <= 3, f"belief in the true level exceeded 0.9 only at step {k}"
    if name == "intersection":
        assert out.first == ("ego" if level == 1 else "human")
    elif name == "merging":
        assert out.merged and out.inside_section
        assert out.ahead is (level == 1)
    else:
        assert out.completed


@pytest.mark.parametrize("start", ["default", "other"])
def test_overtake_is_quicker_against_level1(models, start) -> None:  # noqa: ANN001
    counts = [play(models, "overtaking", level, start, 0)[2].steps_in_passing_lane for level in (1, 2)]
    assert counts[0] < counts[1]
