"""Loading a scenario: a TOML file -> validated config -> Game, GameSpec, start, task.

    >>> from chmpc.scenarios import load_scenario
    >>> sc = load_scenario("merging")           # the packaged configs/merging.toml
    >>> sc.game, sc.spec, sc.x0, sc.done(sc.x0)

``load_scenario`` also takes a path to a user's TOML file; its top-level key ``scenario``
names which of the three it is. Every parameter the paper leaves open is in that file.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.scenarios import intersection, merging, overtaking
from chmpc.scenarios.base import DrivingGame
from chmpc.scenarios.config import build
from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, GameSpec

#: name -> (config dataclass, factory returning (game, x0, task)).
_REGISTRY: dict[str, tuple[type, Callable[[Any], tuple[DrivingGame, FloatArray, Any]]]] = {
    intersection.NAME: (intersection.IntersectionConfig, intersection.make),
    overtaking.NAME: (overtaking.OvertakingConfig, overtaking.make),
    merging.NAME: (merging.MergingConfig, merging.make),
}

SCENARIOS: tuple[str, ...] = tuple(_REGISTRY)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A ready-to-run scenario: the game, the solver settings, the start and the task.

    ``done(state)`` says the task is over (completed, or a car left the modelled road);
    ``outcome(states, ego_actions, env_actions)`` summarises a closed-loop run (who crossed
    first; overtake completed and steps in the passing lane; merge step, place, ahead or
    behind, inside the section), with whether the safe set held on every step.
    """

    name: str
    config: Any
    game: DrivingGame
    spec: GameSpec
    x0: FloatArray
    task: Any
    steps: int

    def done(self, state: FloatArray) -> bool:
        return self.task.done(state)

    def outcome(self, states: Any, ego_actions: Any, env_actions: Any) -> Any:
        return self.task.outcome(states, ego_actions, env_actions)

    @property
    def road(self) -> Any:
        """The road geometry (Intersection, Highway or MergingRoad) for pictures."""
        return self.config.roadway


def config_path(name: str) -> Path:
    """The packaged TOML file of a named scenario."""
    if name not in _REGISTRY:
        raise ConfigError("scenario", f"unknown scenario {name!r}; expected one of {list(SCENARIOS)}")
    return Path(str(resources.files("chmpc.scenarios") / "configs" / f"{name}.toml"))


def load_table(name_or_path: str | Path) -> dict[str, Any]:
    """The raw TOML table of a named scenario or a file."""
    path = config_path(str(name_or_path)) if str(name_or_path) in _REGISTRY else Path(name_or_path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("config", f"no such file: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("config", f"{path}: not valid TOML: {err}") from None


def scenario_from_table(table: Mapping[str, Any]) -> Scenario:
    """Validate a TOML table (as loaded) and build the scenario."""
    name = table.get("scenario") if isinstance(table, Mapping) else None
    if name not in _REGISTRY:
        raise ConfigError("scenario", f"must be one of {list(SCENARIOS)}, got {name!r}")
    cls, factory = _REGISTRY[name]
    config = build(cls, table, "")
    game, x0, task = factory(config)
    x0 = np.asarray(x0, dtype=np.float64)
    x0.setflags(write=False)
    return Scenario(name, config, game, config.solver.to_spec(), x0, task, config.episode.steps)


def load_scenario(name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load a scenario by name ("intersection", "overtaking", "merging") or TOML path.

    ``overrides`` is a nested mapping merged over the file's tables before validation, e.g.
    ``{"initial": {"ego": {"speed": 6}}}``; it is validated like the file itself.
    """
    table = load_table(name_or_path)
    if overrides:
        table = _merge(table, overrides)
    return scenario_from_table(table)


def _merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out
