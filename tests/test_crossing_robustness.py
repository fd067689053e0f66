"""The crossing's level mixes over a grid of starts (:mod:`chmpc.studies.crossing_robustness`).

- the grid holds the file's start, and every start is checked on the roads and the safe set;
- each grid run is the closed-loop run from its start, judged by the paper's logic from the
  start's own positions;
- the table counts what the runs say; bad grids and bad CLI input are refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_input_error, invoke, run_ok

from chmpc.core.errors import ConfigError
from chmpc.engine.multi import PairwiseModels
from chmpc.scenarios.crossing import crossing_spec, load_crossing, make, predicted_ego_first
from chmpc.studies.crossing import run_mix
from chmpc.studies.crossing_robustness import CrossingGrid, GridRun, claim_applies, grid_markdown, run_crossing_grid


def test_the_grid_holds_the_files_start_and_checks_every_start() -> None:
    config = load_crossing()
    game, x0 = make(config)
    starts = CrossingGrid().starts(game)
    assert len(starts) == CrossingGrid().n_starts == 3 * 3 * 2 and any(np.array_equal(s, x0) for s in starts)
    assert all(np.all(np.diff(s[4::3]) == -12.0) for s in starts)  # the humans 12 m apart, front to back
    with pytest.raises(ConfigError) as err:
        CrossingGrid(ego_distances=(58.0,), offsets=(-4.0,)).starts(game)  # the first human 62 m out
    assert err.value.field == "start"


def test_each_run_is_the_closed_loop_run_from_its_start_judged_from_its_positions() -> None:
    config = load_crossing()
    game, _ = make(config)
    models = PairwiseModels(game, crossing_spec(config))
    grid = CrossingGrid(ego_distances=(25.0,), offsets=(2.0,), speeds=(6,))
    runs = run_crossing_grid(config, grid, seed=1, models=models)
    assert [r.levels for r in runs] == [(1, 1), (1, 2), (2, 1), (2, 2)]
    for r in runs:
        x0 = np.array(r.start)
        ref = run_mix(config, r.levels, 1, models, x0=x0).outcome
        assert r.ego_first == tuple(ref.ego_first) and r.safe == ref.safe
        assert r.human_collisions == ref.n_human_collisions
        assert r.predicted == predicted_ego_first(r.levels, tuple(x0[4::3]))
        assert r.holds == (r.safe and r.ego_first == r.predicted)


def test_a_claim_applies_where_the_humans_level_alone_changes_the_knowing_egos_order() -> None:
    oracle = {(1, 1): (True, True), (1, 2): (True, False), (2, 1): (False, False), (2, 2): (False, False)}
    assert claim_applies(oracle, (1, 1)) == (True, True)
    assert claim_applies(oracle, (1, 2)) == (True, True)
    assert claim_applies(oracle, (2, 1)) == (True, False)  # behind a level-2 car the order with car 2 is set
    assert claim_applies(oracle, (2, 2)) == (True, False)


def test_with_the_oracle_each_run_says_where_its_claims_apply() -> None:
    config = load_crossing()
    game, _ = make(config)
    models = PairwiseModels(game, crossing_spec(config))
    grid = CrossingGrid(ego_distances=(25.0,), offsets=(0.0,), speeds=(8,))  # the file's start
    runs = run_crossing_grid(config, grid, models=models, applies=True)
    x0 = np.array(runs[0].start)
    oracle = {r.levels: tuple(run_mix(config, r.levels, 0, models, x0=x0, ego="oracle").outcome.ego_first) for r in runs}
    for r in runs:
        assert r.applies == claim_applies(oracle, r.levels) and len(r.applies) == 2
    table = grid_markdown(runs)
    assert "order where it applies" in table.splitlines()[0]


def test_the_table_counts_what_the_runs_say() -> None:
    def run(levels, first, safe, hh):  # noqa: ANN001, ANN202
        return GridRun(levels, (), (True,), first, safe, hh)

    table = grid_markdown([run((1,), (True,), True, 0), run((1,), (False,), True, 1), run((2,), (True,), False, 0)])
    lines = table.splitlines()
    assert lines[2] == "| 1 | 2 | 1/2 | 2/2 | 1/2 | 1 |"
    assert lines[3] == "| 2 | 1 | 1/1 | 0/1 | 0/1 | 0 |"


@pytest.mark.parametrize("kwargs, field", [({"ego_distances": ()}, "ego_distances"), ({"speeds": (np.nan,)}, "speeds"),
                                           ({"ego_distances": (-5.0,)}, "ego_distances"), ({"spacing": 0.0}, "spacing")])
def test_bad_grids_are_refused_by_field(kwargs, field) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError) as err:
        CrossingGrid(**kwargs)
    assert err.value.field == field


def test_the_cli_prints_and_writes_the_table(tmp_path) -> None:  # noqa: ANN001
    out = run_ok("crossing", "robustness", "--cars", 1, "--out", tmp_path / "grid.md")
    text = (tmp_path / "grid.md").read_text()
    assert text.startswith("## crossing, M = 1, seed 0") and "| 1 | 18 |" in text and "| 2 | 18 |" in out
    assert_input_error(invoke("crossing", "robustness", "--cars", 9), "cars")
