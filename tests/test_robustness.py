"""The grids of starts around each scenario's default, a few of their runs, and the report."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_input_error, invoke

from chmpc.scenarios import load_scenario
from chmpc.core.errors import ConfigError
from chmpc.scenarios import PAPER_SCENARIOS as SCENARIO_NAMES
from chmpc.scenarios.grid import Start, StartGrid
from chmpc.scenarios.intersection import IntersectionGrid
from chmpc.scenarios.merging import MergingGrid
from chmpc.scenarios.overtaking import OvertakingGrid
from chmpc.studies.robustness import (GridResult, check_keys, default_grid, fractions_markdown, load_start,
                                      run_grid, runs_total, same_game)

#: Small grids, each holding the default start and starts that held in the full grid;
#: the merging one also holds two starts where a check fails (for the failure list).
SMALL = {
    "intersection": IntersectionGrid(distances=(25.0, 30.0), offsets=(0.0,), speeds=(8,)),
    "overtaking": OvertakingGrid(gaps=(6.0, 10.0), ego_speeds=(10,), human_speeds=(8,)),
    "merging": MergingGrid(offsets=(-4.0, 0.0), ego_speeds=(6, 8), human_speeds=(8,)),
}
#: Non-default starts of SMALL where every check held in the full grid (seed 0).
HOLDING = {
    "intersection": ["ego 30 m, human 30 m before the crossing, both 8 m/s"],
    "overtaking": ["gap 10 m, ego 10 m/s, human 8 m/s"],
    "merging": ["human -4 m, ego 6 m/s, human 8 m/s"],
}


@pytest.fixture(scope="module")
def small_results() -> dict[str, GridResult]:
    return {name: run_grid(grid, seed=0) for name, grid in SMALL.items()}


# -- the grids -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_default_grid_is_valid_and_holds_the_default(name: str) -> None:
    grid = default_grid(name)
    assert grid.scenario == name and 12 <= len(grid) <= 30
    base = load_scenario(name)
    loaded = [load_start(grid, start) for start in grid.starts()]  # every override validates
    assert all(same_game(sc, base) for sc in loaded)  # only the start differs
    x0s = {tuple(sc.x0.tolist()) for sc in loaded}
    assert len(x0s) == len(grid)  # distinct starts
    assert tuple(base.x0.tolist()) in x0s
    positions = np.array([sc.x0[[0, 3]] if name != "intersection" else sc.x0[[0, 4]] for sc in loaded])
    assert np.all(positions / 0.25 == np.round(positions / 0.25))  # on the state lattice
    assert len({s.label for s in grid.starts()}) == len(grid)


@pytest.mark.parametrize("grid, field", [
    (lambda: IntersectionGrid(distances=(25.1,)), "distances"),
    (lambda: IntersectionGrid(speeds=(8.0,)), "speeds"),
    (lambda: OvertakingGrid(gaps=()), "gaps"),
    (lambda: MergingGrid(offsets=(0.0, 0.0)), "offsets"),
    (lambda: MergingGrid(ego_speeds=(True,)), "ego_speeds"),
])
def test_bad_grids_are_rejected(grid: Callable[[], StartGrid], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        grid()
    assert err.value.field == field


def test_out_of_bounds_start_names_the_key_and_the_start() -> None:
    grid = IntersectionGrid(distances=(25.0,), offsets=(0.0,), speeds=(9,))  # v_max = 8
    with pytest.raises(ConfigError) as err:
        load_start(grid, grid.starts()[0])
    assert err.value.field == "initial.ego.speed" and "both 9 m/s" in err.value.problem


def test_a_changed_game_is_not_shared() -> None:
    base = load_scenario("merging")
    assert not same_game(load_scenario("merging", {"reward": {"collision_penalty": 50.0}}), base)
    assert same_game(load_scenario("merging", {"initial": {"ego": {"speed": 10}}}), base)


def test_start_overrides() -> None:
    start = Start("s", (("x", -2.0), ("speed", 10)), (("x", 0.0),))
    assert start.overrides == {"initial": {"ego": {"x": -2.0, "speed": 10}, "human": {"x": 0.0}}}
    with pytest.raises(ConfigError):
        Start("s", (("x", 1.0), ("x", 2.0)), ())


# -- runs ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_small_grid_runs_and_the_default_start_holds(small_results: dict[str, GridResult], name: str) -> None:
    result = small_results[name]
    assert result.shared_models and result.levels == (1, 2)
    assert len(result.runs) == runs_total([SMALL[name]])
    for run in result.runs:
        if run.is_default or run.start.label in HOLDING[name]:
            assert run.all_hold, (run.start.label, run.human_level, run.describe())
            assert run.identified_at is not None and run.identified_at <= 3
    assert sum(r.is_default for r in result.runs) == 2  # one per level
    checks = result.runs[0].checks()
    assert list(checks) == list(check_keys([name]))
    assert ("quicker" in checks) is (name == "overtaking")
    if name == "overtaking":
        assert checks["quicker"] is not None  # both levels ran from every start
    assert ("merge_inside" in checks) is (name == "merging")
    assert list(check_keys(SCENARIO_NAMES)) == ["outcome", "quicker", "safe", "merge_inside", "identified"]


def test_runs_are_determined_by_the_seed(small_results: dict[str, GridResult]) -> None:
    again = run_grid(SMALL["intersection"], seed=0, levels=(2,))
    first = small_results["intersection"].for_level(2)
    assert [r.outcome for r in again.runs] == [r.outcome for r in first]


def test_markdown_rows_and_failures(small_results: dict[str, GridResult]) -> None:
    text = fractions_markdown(list(small_results.values()))
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows[0].startswith("| scenario | human | starts | paper's outcome")
    body = [row.split(" | ") for row in rows[1:]]
    assert [(r[0].lstrip("| "), r[1]) for r in body] == [
        (name, f"level-{k}") for name in SMALL for k in (1, 2)]
    by_key = {(r[0].lstrip("| "), r[1]): r for r in body}
    assert by_key[("intersection", "level-1")][2:4] == ["2", "2/2"]
    assert by_key[("intersection", "level-1")][4] == "-"  # the overtaking comparison only
    assert by_key[("overtaking", "level-2")][4] == "2/2"
    assert by_key[("merging", "level-1")][6] == "4/4"  # merged inside the section
    for name, grid in SMALL.items():
        assert f"- {name} ({len(grid)} starts): " in text
    failing = [r for r in small_results["merging"].runs if not r.all_hold]
    assert failing  # the two merging starts next to the default fail a check (seed 0)
    assert text.count("\n- merging vs level-") == len(failing)


def test_markdown_without_failures(small_results: dict[str, GridResult]) -> None:
    text = fractions_markdown([small_results["intersection"]])
    assert "Every check held from every start." in text
    assert "| intersection | level-2 | 2 | 2/2 | 2/2 | 2/2 |" in text  # only its own checks: outcome, safe, identified


# -- the command ---------------------------------------------------------------------------
def test_command_writes_the_report(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    tiny: dict[str, StartGrid] = {
        "intersection": dataclasses.replace(SMALL["intersection"], distances=(25.0,))}
    monkeypatch.setattr("chmpc.cli.robustness.default_grid", tiny.__getitem__)
    out = tmp_path / "robustness.md"
    result = invoke("robustness", "--scenario", "intersection", "--out", out)
    assert result.exit_code == 0, result.stderr
    report = out.read_text()
    assert report in result.stdout
    assert "| intersection | level-1 | 1 | 1/1 |" in report
    assert "2 closed-loop runs in" in result.stdout


@pytest.mark.parametrize("args, field", [
    (("--scenario", "roundabout"), "scenario"),
    (("--seed", "-1"), "seed"),
    (("--out", "."), "out"),
    (("--out", "no/such/dir/report.md"), "out"),
])
def test_command_bad_input(args: tuple[str, ...], field: str) -> None:
    assert_input_error(invoke("robustness", *args), field)


def test_terminal_set_grid(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A start where the paper's controller merges past the section against level-2 (the
    README's limitation); with --terminal the CH ego asks the terminal set and merges inside."""
    grid = MergingGrid(offsets=(-4.0,), ego_speeds=(10,), human_speeds=(8,))
    plain, terminal = (run_grid(grid, seed=0, levels=(2,), terminal=t) for t in (False, True))
    assert [r.checks()["merge_inside"] for r in plain.runs] == [False]
    assert [r.checks()["merge_inside"] for r in terminal.runs] == [True] and terminal.terminal
    monkeypatch.setattr("chmpc.cli.robustness.default_grid", {"merging": grid}.__getitem__)
    out = tmp_path / "r.md"
    result = invoke("robustness", "--scenario", "merging", "--terminal", "--out", out)
    assert result.exit_code == 0, result.stderr
    assert out.read_text().startswith("The ego: ch-terminal")
