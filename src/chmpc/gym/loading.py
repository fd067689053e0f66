"""The scenario and the level-k models an environment or a policy runs on, from what the user gives."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.engine.levelk import LevelKModels
from chmpc.eval.run import load_run_scenario
from chmpc.scenarios import Scenario

#: What ``scenario`` takes: a registered name, a TOML path, or a loaded Scenario.
ScenarioLike = str | Path | Scenario


def load(scenario: ScenarioLike, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """The Scenario of a registered name, a TOML path or a Scenario, ``overrides`` merged over
    its tables: :func:`chmpc.eval.run.load_run_scenario`, the loading ``run_scenario`` does."""
    return load_run_scenario(scenario, overrides)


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


#: The named starts of an environment; a state row is the third kind.
STARTS: tuple[str, ...] = ("sample", "default")


def parse_start(start: Any, check_row: Callable[[FloatArray], None]) -> str | FloatArray:
    """``start`` as one of :data:`STARTS` or a float row that ``check_row`` accepts (it raises
    a ConfigError naming what is wrong); ConfigError naming ``start`` otherwise."""
    if isinstance(start, str):
        if start not in STARTS:
            raise ConfigError("start", f"must be one of {list(STARTS)} or a state row, got {start!r}")
        return start
    try:
        row = np.array(start, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError("start", f"must be one of {list(STARTS)} or a state row, got {start!r}") from None
    check_row(row)
    return row
