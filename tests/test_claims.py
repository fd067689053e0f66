"""When the paper's claims apply (the human's level changes the knowing ego's outcome), and the
sampled report: hand-built starts with obvious answers, the classes of miss, the counts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_input_error, invoke
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.core.errors import ConfigError
from chmpc.engine.levelk import LevelKModels
from chmpc.eval.campaign import episode_seeds
from chmpc.eval.run import run_scenario
from chmpc.scenarios import Scenario, get_definition, load_scenario
from chmpc.scenarios.intersection import IntersectionOutcome
from chmpc.scenarios.merging import MergingOutcome
from chmpc.scenarios.overtaking import OvertakingOutcome
from chmpc.studies.claims import (MISS_CLASSES, ClaimRow, ModalHuman, SampledStart, claim_applies, claim_keys,
                                  claim_levels,
                                  claim_rows, level_matters, miss_class, run_sampled, sampled_json,
                                  sampled_json_text, sampled_markdown, start_seeds)

#: Starts where one car is clearly ahead or faster (both levels of human behave alike: the
#: claims do not apply), and the paper's default start (they do). State rows
#: (x, y, v) of the ego then of the human.
CLEAR = {
    "intersection": [[-32.0, 0.0, 6.0, 0.0, -18.0, 8.0],   # the human 14 m nearer and faster
                     [-18.0, 0.0, 8.0, 0.0, -22.0, 6.0]],  # the ego nearer and faster
    "overtaking": [[-2.0, 5.4, 12.0, 0.0, 1.8, 6.0]],      # 2 m behind at twice the speed
    "merging": [[-4.0, 1.8, 6.0, 2.0, 5.4, 10.0],          # the human 6 m ahead, 4 m/s faster
                [4.0, 1.8, 10.0, -2.0, 5.4, 6.0]],         # the ego 6 m ahead, 4 m/s faster
}
NAMES = tuple(CLEAR)


@pytest.fixture(scope="module")
def loaded() -> dict[str, tuple[Scenario, LevelKModels]]:
    out = {}
    for name in NAMES:
        sc = load_scenario(name)
        out[name] = (sc, LevelKModels(sc.game, sc.spec))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_the_default_start_applies(loaded: dict, name: str) -> None:
    sc, models = loaded[name]
    assert all(claim_applies(sc, sc.x0, k, models) for k in (1, 2))


@pytest.mark.parametrize("name, start", [(n, s) for n, starts in CLEAR.items() for s in starts])
def test_a_clearly_ahead_car_makes_no_conflict(loaded: dict, name: str, start: list[float]) -> None:
    sc, models = loaded[name]
    assert not claim_applies(sc, np.array(start), 1, models)
    assert not claim_applies(sc, np.array(start), 2, models)


def test_claim_applies_checks_its_input(loaded: dict) -> None:
    sc, models = loaded["merging"]
    with pytest.raises(ConfigError) as err:
        claim_applies(sc, sc.x0, 3, models)
    assert err.value.field == "level"
    with pytest.raises(ConfigError) as err:
        claim_applies(sc, sc.x0 + np.array([0.1, 0, 0, 0, 0, 0]), 1, models)  # off the start lattice
    assert err.value.field == "start"


def test_the_modal_human_takes_the_most_likely_action(loaded: dict) -> None:
    sc, models = loaded["intersection"]
    for k in (1, 2):
        p = models.policy(2, k, sc.x0[None, :])[0]
        assert ModalHuman(models, k).act(sc.x0, np.random.default_rng(0)) == int(np.argmax(p))


# -- the predicate and the classes on hand-built outcomes ------------------------------------
def crossing(first: str, safe: bool = True) -> IntersectionOutcome:
    return IntersectionOutcome(first, 4 if first == "ego" else 5, 5 if first == "ego" else 4, safe, safe, 6.0)


def overtake(steps: int) -> OvertakingOutcome:
    return OvertakingOutcome(True, steps, steps, True, True)


def test_level_matters_reads_the_claims() -> None:
    inter, over = get_definition("intersection"), get_definition("overtaking")
    assert level_matters(inter, {1: crossing("ego"), 2: crossing("human")})
    assert level_matters(inter, {1: crossing("human"), 2: crossing("ego")})  # reversed still matters
    assert not level_matters(inter, {1: crossing("ego"), 2: crossing("ego")})
    assert level_matters(over, {1: overtake(2), 2: overtake(3)})  # only the comparison tells them apart
    assert not level_matters(over, {1: overtake(3), 2: overtake(3)})


OUTCOMES = {
    "intersection": st.builds(crossing, st.sampled_from(["ego", "human"]), st.booleans()),
    "overtaking": st.builds(OvertakingOutcome, st.booleans(), st.none(), st.integers(0, 6), st.booleans(),
                            st.booleans()),
    "merging": st.builds(MergingOutcome, st.just(True), st.just(3), st.floats(15.0, 110.0),
                         st.booleans(), st.booleans(), st.booleans(), st.booleans()),
}


@settings(max_examples=60, deadline=None)
@given(data=st.data(), name=st.sampled_from(NAMES))
def test_level_matters_is_symmetric_and_false_on_equal_outcomes(data: st.DataObject, name: str) -> None:
    d = get_definition(name)
    a, b = data.draw(OUTCOMES[name]), data.draw(OUTCOMES[name])
    assert level_matters(d, {1: a, 2: b}) == level_matters(d, {1: b, 2: a})
    assert not level_matters(d, {1: a, 2: a})
    slow = any(c.holds(a) != c.holds(b) for c in d.claims.values()) or any(
        q.holds(a, b) != q.holds(b, a) for q in d.comparisons)  # the definition, read directly
    assert level_matters(d, {1: a, 2: b}) == slow


def runs(nominal: tuple, oracle: tuple, judged: tuple) -> SampledStart:
    return SampledStart(0, 1, (0.0,) * 6, (1, 2), nominal, oracle, judged, (None, None), True)


def test_miss_classes_in_order() -> None:
    d = get_definition("intersection")
    good = (crossing("ego"), crossing("human"))
    assert miss_class(d, "level-1", runs(good, good, good)) is None
    assert miss_class(d, "level-1", runs(good, good, (crossing("ego", safe=False), good))) == "collision"
    bad = (crossing("human"), crossing("human"))
    assert miss_class(d, "level-1", runs(bad, good, bad)) == "reversed"
    assert miss_class(d, "level-1", runs(good, bad, bad)) == "human's draw"
    assert miss_class(d, "level-1", runs(good, good, bad)) == "inference"
    assert miss_class(d, "level-2", runs(good, good, bad)) is None


def test_claim_row_counts_are_checked() -> None:
    misses = tuple((c, 0) for c in MISS_CLASSES)
    ClaimRow("merging", "ch", "level-1", "t", 5, 3, 3, 4, 3, misses)
    with pytest.raises(ConfigError, match="applies"):
        ClaimRow("merging", "ch", "level-1", "t", 5, 3, 4, 4, 3, misses)
    with pytest.raises(ConfigError, match="misses"):
        ClaimRow("merging", "ch", "level-1", "t", 5, 3, 2, 4, 3, misses)


# -- the sampled report ------------------------------------------------------------------------
def test_start_seeds_are_the_campaign_episode_seeds() -> None:
    assert start_seeds(7, 5) == episode_seeds(7, 5)


@pytest.fixture(scope="module")
def small(loaded: dict):
    sc, models = loaded["merging"]
    return run_sampled(sc, 4, seed=3, models=models)


def test_sampled_counts_are_consistent_and_determined_by_the_seed(small, loaded: dict) -> None:
    rows = claim_rows(small)
    assert [r.key for r in rows] == list(claim_keys(get_definition("merging")))
    for row in rows:
        assert row.drawn == 4 and row.held <= row.applies <= row.drawn
        assert row.applies == sum(r.applies for r in small.starts)
    sc = load_scenario("merging")
    again = run_sampled(sc, 4, seed=3, models=LevelKModels(sc.game, sc.spec))  # fresh models
    assert [(r.state, r.judged, r.oracle, r.nominal, r.applies) for r in again.starts] == \
           [(r.state, r.judged, r.oracle, r.nominal, r.applies) for r in small.starts]


def test_the_judged_run_is_the_campaign_episode(small, loaded: dict) -> None:
    sc, models = loaded["merging"]
    first = small.starts[0]
    for k, outcome in first.judged_outcomes.items():
        run = run_scenario(sc, ego="ch", human=str(k), start="sample", seed=first.seed, models=models)
        assert tuple(run.start.tolist()) == first.state and run.outcome == outcome


def test_sampled_markdown_and_json(small) -> None:
    text = sampled_markdown([small])
    assert text.count("| merging | ch |") == 2
    data = json.loads(sampled_json_text([small]))
    assert data == json.loads(json.dumps(sampled_json([small])))
    assert len(data["starts"]) == 4 and len(data["rows"]) == 2
    allowed = {"held", "n/a", *MISS_CLASSES}
    assert all(set(s["claims"].values()) <= allowed for s in data["starts"])
    assert all((s["claims"]["level-1"] == "n/a") == (not s["applies"]) for s in data["starts"])


def test_run_sampled_bad_input(loaded: dict) -> None:
    sc, models = loaded["merging"]
    for kwargs, field in (({"starts": 0}, "sampled"), ({"starts": 2, "seed": -1}, "seed")):
        with pytest.raises(ConfigError) as err:
            run_sampled(sc, models=models, **kwargs)
        assert err.value.field == field
    other = load_scenario("merging")
    with pytest.raises(ConfigError) as err:
        run_sampled(other, 1, models=models)
    assert err.value.field == "models"


# -- the command line --------------------------------------------------------------------------
def test_command_sampled_writes_markdown_and_json(tmp_path: Path) -> None:
    out = tmp_path / "claims.md"
    result = invoke("robustness", "--scenario", "merging", "--sampled", "2", "--no-tables", "--terminal",
                    "--out", out)
    assert result.exit_code == 0, result.stderr
    text = out.read_text()
    assert text in result.stdout
    assert text.count("| merging | ch | level-") == 2 and text.count("| merging | ch-terminal | level-") == 2
    data = json.loads((tmp_path / "claims.json").read_text())
    assert [s["ego"] for s in data["starts"]] == ["ch", "ch", "ch-terminal", "ch-terminal"]


def test_command_sampled_judges_the_overridden_game_and_says_so(tmp_path: Path) -> None:
    from chmpc.cli.robustness import sampled_models

    args = ("robustness", "--scenario", "overtaking", "--sampled", "1", "--no-tables")
    result = invoke(*args, "--set", "solver.horizon=2")
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith("With solver.horizon=2 (every model")
    scenario, models = sampled_models("overtaking", None, False, overrides={"solver": {"horizon": 2}})
    assert scenario.spec.horizon == models.spec.horizon == 2
    plain = invoke(*args)
    assert plain.exit_code == 0 and not plain.stdout.startswith("With")


@pytest.mark.parametrize("args, field", [
    (("--sampled", "0"), "sampled"),
    (("--sampled", "2", "--table-depth", "-1"), "table_depth"),
    (("--sampled", "2", "--set", "solver.nothing=1"), "solver.nothing"),
    (("--set", "solver.horizon=4"), "tables"),
    (("--sampled", "-3"), "sampled"),
    (("--sampled", "2", "--out", "report.json"), "out"),
    (("--tables-dir", "somewhere"), "tables"),
    (("--no-tables",), "tables"),
    (("--scenario", "nowhere", "--sampled", "2"), "scenario"),
])
def test_command_sampled_bad_input(args: tuple[str, ...], field: str) -> None:
    assert_input_error(invoke("robustness", *args), field)


def test_an_unknown_claim_names_the_claims() -> None:
    d = get_definition("overtaking")
    assert claim_levels(d, "quicker") == (1, 2) and claim_levels(d, "level-2") == (2,)
    for key in ("level-3", "level-x", "faster"):
        with pytest.raises(ConfigError) as err:
            claim_levels(d, key)
        assert err.value.field == "claim" and "quicker" in err.value.problem
