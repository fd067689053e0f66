"""Scenario files: validation errors name the field; the packaged files are documented."""

from __future__ import annotations

import re

import pytest

from chmpc.scenarios import PAPER_SCENARIOS, config_path, load_scenario, load_table, scenario_from_table
from chmpc.core.errors import ConfigError


@pytest.mark.parametrize("overrides, field", [
    ({"reward": {"colision_penalty": 5.0}}, "reward.colision_penalty"),
    ({"extra": {"a": 1}}, "extra"),
    ({"reward": {"collision_penalty": -1.0}}, "reward.collision_penalty"),
    ({"solver": {"horizon": 0}}, "solver.horizon"),
    ({"solver": {"prior": [0.7, 0.7]}}, "solver.prior"),
    ({"ego": {"accelerations": [-2, 2]}}, "ego.accelerations"),
    ({"ego": {"v_max": "fast"}}, "ego.v_max"),
    ({"safety": {"check": "sometimes"}}, "safety.check"),
    ({"safety": {"substeps": 0}}, "safety.substeps"),
    ({"initial": {"ego": {"position": -25.1}}}, "initial.ego.position"),
    ({"initial": {"human": {"speed": 9}}}, "initial.human.speed"),
    ({"level0": {"tie_rule": "random"}}, "level0.tie_rule"),
    ({"road": {"approach": 1.0}}, "road.approach"),
])
def test_bad_intersection_values_name_the_field(overrides, field) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError) as err:
        load_scenario("intersection", overrides)
    assert err.value.field == field


def test_missing_key_is_named() -> None:
    table = load_table("merging")
    del table["merge"]["x_end"]
    with pytest.raises(ConfigError) as err:
        scenario_from_table(table)
    assert err.value.field == "merge.x_end"


@pytest.mark.parametrize("name, overrides, field", [
    ("overtaking", {"human": {"v_max": 14}}, "human.v_max"),
    ("overtaking", {"initial": {"human": {"lane": "left"}}}, "initial.human.lane"),
    ("merging", {"merge": {"x_end": 10.0}}, "merge.x_end"),
    ("merging", {"initial": {"ego": {"lane": "left"}}}, "initial.ego.lane"),
    ("merging", {"initial": {"ego": {"x": 0.3}}}, "initial.ego.x"),
    ("merging", {"scenario": "overtaking"}, "merge"),
])
def test_bad_highway_values_name_the_field(name, overrides, field) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError) as err:
        load_scenario(name, overrides)
    assert err.value.field == field


def test_unknown_scenario_and_missing_file() -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario("roundabout")
    assert err.value.field == "config"
    with pytest.raises(ConfigError):
        scenario_from_table({"scenario": "roundabout"})


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_every_value_in_the_packaged_files_has_a_reason(name) -> None:  # noqa: ANN001
    for line in config_path(name).read_text().splitlines():
        if re.match(r"^\s*[A-Za-z_]+\s*=", line):
            assert "#" in line and len(line.split("#", 1)[1].strip()) > 10, line


def test_user_file_round_trip(tmp_path) -> None:  # noqa: ANN001
    text = config_path("overtaking").read_text().replace("steps = 20", "steps = 7")
    path = tmp_path / "variant.toml"
    path.write_text(text)
    sc = load_scenario(path)
    assert sc.steps == 7 and sc.name == "overtaking"
