"""The scenario and the level-k models an environment or a policy runs on, from what the user gives."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from chmpc.core.errors import ConfigError
from chmpc.engine.levelk import LevelKModels
from chmpc.eval.run import with_tables
from chmpc.scenarios import Scenario, get_definition, load_scenario, scenario_names

#: What ``scenario`` takes: a registered name, a TOML path, or a loaded Scenario.
ScenarioLike = str | Path | Scenario


def load(scenario: ScenarioLike, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """The Scenario of a registered name, a TOML path or a Scenario, ``overrides`` merged over
    its tables (ConfigError naming the scenarios for a name that is neither)."""
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ConfigError("overrides", f"must be a mapping of tables, got {type(overrides).__name__}")
    if isinstance(scenario, Scenario):
        return with_tables(scenario, overrides) if overrides else scenario
    if not isinstance(scenario, (str, Path)):
        raise ConfigError("scenario", f"must be a name, a TOML path or a Scenario, got {type(scenario).__name__}")
    text = str(scenario)
    if text not in scenario_names() and Path(text).suffix != ".toml" and not Path(text).exists():
        get_definition(text)  # neither a scenario nor a file: ConfigError naming the scenarios
    return load_scenario(scenario, overrides)


def models_for(scenario: Scenario, models: LevelKModels | None) -> LevelKModels:
    """``models`` checked to be built on ``scenario``'s game and spec, or new ones."""
    if models is None:
        return LevelKModels(scenario.game, scenario.spec)
    if not isinstance(models, LevelKModels):
        raise ConfigError("models", f"must be LevelKModels, got {type(models).__name__}")
    if models.game is not scenario.game or models.spec != scenario.spec:
        raise ConfigError("models", "must be LevelKModels(sc.game, sc.spec) of the Scenario passed as "
                                    "scenario (a name or a path loads a new game)")
    return models
