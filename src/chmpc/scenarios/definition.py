"""What a scenario is: one :class:`ScenarioDef` holding everything the rest of chmpc asks of it.

A scenario module (``intersection``, ``overtaking``, ``merging``, or a user's own) builds one
``ScenarioDef`` and registers it (:func:`chmpc.scenarios.registry.register`); its parameters
live in one TOML file. Every other module asks the registry for the definition and never tests
a scenario's name or type. A definition holds:

- the config class and the factory ``make(config) -> (game, x0, task)``, and the packaged TOML;
- the paper's claims: per human level, the outcome it reports and a check of it
  (:class:`Claim`), a one-line description of an outcome, and optional comparisons across
  levels (overtaking: quicker against level-1) and extra checks (merging: inside the section);
- the campaign start distribution (:class:`chmpc.scenarios.starts.StartDistribution`);
- the robustness grid of starts (:class:`chmpc.scenarios.grid.StartGrid`);
- the Intelligent Driver Model's leader rule (whom an IDM human follows, and at what gap),
  and optionally a critical-gap rule of the same form (when the gap-accepting human yields);
- the road drawer for pictures, as a ``"module:attribute"`` path resolved by :mod:`chmpc.viz`
  only when a picture is drawn (so the scenarios never import matplotlib).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, Game


class Task(Protocol):
    """A scenario's task bookkeeping, built by its factory with the game."""

    def done(self, state: FloatArray) -> bool:
        """The episode is over at ``state`` (task completed, or a car off the modelled road)."""

    def outcome(self, states: Any, ego_actions: Any, env_actions: Any) -> Any:
        """What happened in a closed-loop run (a frozen dataclass with at least ``safe``)."""

    def completed_at(self, states: Any, ego_actions: Any, env_actions: Any) -> int | None:
        """The first step at which the task was completed (None if never)."""


#: (game, state row, IDM parameters) -> (bumper-to-bumper gap to the leader or None for a
#: free road, the leader's speed).
LeaderRule = Callable[[Any, FloatArray, Any], tuple[float | None, float]]


@dataclass(frozen=True)
class Claim:
    """What the paper reports against a human of one level, and a check of it on an outcome
    (collision-freedom is checked apart, for every claim)."""

    text: str
    holds: Callable[[Any], bool]


@dataclass(frozen=True)
class LevelComparison:
    """A claim comparing two runs from the same start, against ``levels[0]`` and ``levels[1]``."""

    key: str
    heading: str
    levels: tuple[int, int]
    holds: Callable[[Any, Any], bool]


@dataclass(frozen=True)
class OutcomeCheck:
    """An extra per-run check a report shows as its own column."""

    key: str
    heading: str
    holds: Callable[[Any], bool]


@dataclass(frozen=True, eq=False)
class ScenarioDef:
    """Everything about one scenario (module docstring)."""

    name: str
    config_class: type
    make: Callable[[Any], tuple[Game, FloatArray, Task]]
    config_file: Path
    claims: Mapping[int, Claim]
    describe: Callable[[Any], str]
    starts: Any
    grid: Any
    idm_leader: LeaderRule
    road_drawer: str
    comparisons: tuple[LevelComparison, ...] = ()
    checks: tuple[OutcomeCheck, ...] = ()
    gap_leader: LeaderRule | None = None
    #: The episode steps D the campaign's region tables cover (:mod:`chmpc.eval.region`):
    #: pi^{2,k} on every state D + N - 1 steps from a start of ``starts``; a decision past
    #: them is computed on the spot.
    region_depth: int = 6

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("-", "").replace("_", "").isalnum():
            raise ConfigError("scenario.name", f"must be a non-empty word, got {self.name!r}")
        if not (isinstance(self.region_depth, int) and self.region_depth >= 0):
            raise ConfigError("scenario.region_depth", f"must be an integer >= 0, got {self.region_depth!r}")
        if ":" not in self.road_drawer:
            raise ConfigError("scenario.road_drawer", f"must be 'module:attribute', got {self.road_drawer!r}")
        for level in self.claims:
            if not isinstance(level, int) or level < 0:
                raise ConfigError("scenario.claims", f"levels must be integers >= 0, got {level!r}")
        for comparison in self.comparisons:
            missing = [k for k in comparison.levels if k not in self.claims]
            if missing:
                raise ConfigError("scenario.comparisons", f"{comparison.key}: no claim for level {missing[0]}")

    @property
    def levels(self) -> tuple[int, ...]:
        """The human levels the paper's claims are about (the cases ``reproduce`` runs)."""
        return tuple(sorted(self.claims))

    def expected(self, level: int) -> str:
        """The paper's outcome against a level-``level`` human ("-" where it states none)."""
        claim = self.claims.get(level)
        return "-" if claim is None else claim.text

    def outcome_holds(self, level: int, outcome: Any) -> bool:
        """The paper's outcome for this level (comparisons aside) and no collision."""
        claim = self.claims.get(level)
        return bool(outcome.safe) and claim is not None and bool(claim.holds(outcome))
