"""``chmpc run`` and ``chmpc reproduce``: the files they write and their input errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from helpers import assert_input_error, assert_png, invoke

from chmpc.scenarios import config_path, get_definition, register
from chmpc.scenarios import PAPER_SCENARIOS as SCENARIO_NAMES
from chmpc.studies.reproduce import HUMAN_LEVELS
from chmpc.core.trace import Trace


def with_line(name: str, after: str | None, line: str, path: Path) -> Path:
    """The packaged TOML of ``name`` with ``line`` inserted after the line ``after``
    (at the top when None), written to ``path``."""
    lines = config_path(name).read_text().splitlines()
    at = 0 if after is None else lines.index(after) + 1
    path.write_text("\n".join([*lines[:at], line, *lines[at:]]) + "\n")
    return path


# -- chmpc run -----------------------------------------------------------------------------
def test_run_writes_trace_pictures_and_gif(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = invoke("run", "intersection", "--human-level", 1, "--out", out)
    assert result.exit_code == 0, result.stderr
    trace = Trace.load(out / "intersection-level1.json")
    assert trace.true_level == 1 and trace.seed == 0 and trace.n_steps > 0
    assert Trace.from_json(trace.to_json()) == trace
    for name in ("intersection-level1-scene.png", "intersection-level1-belief.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "intersection-level1.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert result.stdout.startswith("intersection: ch vs level-1: ego crossed first")
    for kind, name in (("trace", "level1.json"), ("scene", "level1-scene.png"), ("belief", "level1-belief.png"),
                       ("gif", "level1.gif")):
        assert f"{kind}: {out / f'intersection-{name}'}" in result.stdout


def test_run_draws_any_ego_and_human_under_their_names(tmp_path: Path) -> None:
    result = invoke("run", "merging", "--ego", "level0", "--human", "idm", "--out", tmp_path)
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "merging-level0-idm-belief.png", "merging-level0-idm-scene.png", "merging-level0-idm.gif",
        "merging-level0-idm.json"]
    assert Trace.load(tmp_path / "merging-level0-idm.json").true_level is None


def test_run_rejects_a_config_of_another_scenario(tmp_path: Path) -> None:
    other = tmp_path / "overtaking.toml"
    other.write_text(config_path("overtaking").read_text())
    result = invoke("run", "merging", "--human-level", 1, "--config", other, "--out", tmp_path / "o")
    line = assert_input_error(result, "config")
    assert "overtaking" in line and "merging" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("after, line, key", [
    ("[solver]", "horizn = 3", "solver.horizn"),
    (None, "colour = \"blue\"", "colour"),
])
def test_run_names_an_unknown_key(tmp_path: Path, after: str | None, line: str, key: str) -> None:
    path = with_line("merging", after, line, tmp_path / "typo.toml")
    result = invoke("run", "merging", "--human-level", 1, "--config", path, "--out", tmp_path / "o")
    assert "unknown key" in assert_input_error(result, key)


def test_run_reports_a_road_drawer_that_cannot_be_resolved(tmp_path: Path) -> None:
    """A registered scenario naming a missing drawer fails before anything runs or is written."""
    merging = get_definition("merging")
    register(replace(merging, road_drawer="chmpc_no_such_module:Drawer"), replace=True)
    try:
        result = invoke("run", "merging", "--human-level", 1, "--out", tmp_path / "o")
    finally:
        register(merging, replace=True)
    assert "chmpc_no_such_module" in assert_input_error(result, "scenario.road_drawer")
    assert not (tmp_path / "o").exists()


def test_run_reports_a_missing_config_file(tmp_path: Path) -> None:
    result = invoke("run", "merging", "--human-level", 1, "--config", tmp_path / "none.toml")
    assert_input_error(result, "config")


# -- chmpc reproduce -----------------------------------------------------------------------
def test_reproduce_writes_every_case_and_a_summary_of_six_holding_rows(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    result = invoke("reproduce", "--out", out)
    assert result.exit_code == 0, result.stderr
    rows = [line for line in (out / "summary.md").read_text().splitlines()[2:] if line.startswith("|")]
    assert len(rows) == len(SCENARIO_NAMES) * len(HUMAN_LEVELS) == 6
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in rows]
    assert [(c[0], c[1]) for c in cells] == [(n, f"level-{k}") for n in SCENARIO_NAMES for k in HUMAN_LEVELS]
    assert all(c[4] == "yes" for c in cells), rows
    header = [c.strip() for c in (out / "summary.md").read_text().splitlines()[0].strip("|").split("|")]
    infeasible = header.index("infeasible decisions")
    for name in SCENARIO_NAMES:
        assert_png(out / f"{name}-figure.png")
        for k in HUMAN_LEVELS:
            trace = Trace.load(out / f"{name}-level{k}.json")
            assert trace.true_level == k
            row = cells[[(c[0], c[1]) for c in cells].index((name, f"level-{k}"))]
            assert row[infeasible] == str(trace.infeasible_decisions)
    assert "note:" not in result.stderr
