"""The Section V outcomes over a grid of starts around each scenario's default.

The paper shows each scenario from one start. Here every scenario is run from a documented
grid of initial gaps and speeds around its packaged default (the default is one of the grid's
points), against a level-1 and a level-2 human, and each run is checked for:

- the paper's outcome (:func:`chmpc.scenarios.paper.outcome_holds`, no collision included);
- overtaking only: fewer steps in the passing lane against level-1 than against level-2 from
  the same start (:func:`chmpc.scenarios.paper.overtake_quicker`);
- no collision: the configured safe-set check held on every step;
- merging only: the ego merged, inside the merge section;
- the belief in the human's true level exceeded 0.9, and at which step.

A grid is a frozen dataclass per scenario (:class:`IntersectionGrid`, :class:`OvertakingGrid`,
:class:`MergingGrid`); its starts are ``overrides`` of the ``initial`` table for
:func:`chmpc.scenarios.load_scenario`, so every start is validated like a user's config file
(speed bounds, road extent, the 0.25 m position lattice). Only the start changes, so the
level-k models are built once per scenario and shared by all its starts (this is checked:
a start whose config differs from the default in anything but ``initial`` gets its own).

    >>> results = [run_grid(default_grid(name)) for name in SCENARIO_NAMES]
    >>> print(fractions_markdown(results))
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from chmpc.scenarios import Scenario, load_scenario
from chmpc.scenarios.paper import describe, overtake_quicker
from chmpc.core.errors import ConfigError
from chmpc.engine.levelk import LevelKModels
from chmpc.studies.reproduce import HUMAN_LEVELS, SCENARIO_NAMES, run_case

#: Positions of the configs' state lattice [m] (see chmpc.scenarios.config.RoadStart).
LATTICE = 0.25

#: The checks of one run, in table order: key -> column heading.
CHECKS: dict[str, str] = {
    "outcome": "paper's outcome",
    "quicker": "quicker vs level-1 than vs level-2",
    "safe": "no collision",
    "merge_inside": "merged inside the section",
    "identified": "belief > 0.9",
}


# -- starts and grids ----------------------------------------------------------------------
Pairs = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Start:
    """One start of a grid: a label and the ``initial`` values of both cars.

    ``ego`` / ``human`` are (key, value) pairs of the scenario's ``initial.ego`` /
    ``initial.human`` tables (keys the TOML file uses: position or x, lane, speed).
    """

    label: str
    ego: Pairs
    human: Pairs

    def __post_init__(self) -> None:
        if not self.label:
            raise ConfigError("start.label", "must not be empty")
        for who, pairs in (("ego", self.ego), ("human", self.human)):
            keys = [k for k, _ in pairs]
            if len(set(keys)) != len(keys):
                raise ConfigError(f"start.{who}", f"repeated key in {keys}")

    @property
    def overrides(self) -> dict[str, Any]:
        """The nested overrides for :func:`chmpc.scenarios.load_scenario`."""
        return {"initial": {"ego": dict(self.ego), "human": dict(self.human)}}


def _check_axis(values: tuple[Any, ...], field: str, kind: type, lattice: bool = False) -> None:
    """A grid axis: non-empty, no repeats, values of ``kind``, positions on the lattice."""
    if not isinstance(values, tuple) or not values:
        raise ConfigError(field, f"must be a non-empty tuple, got {values!r}")
    if len(set(values)) != len(values):
        raise ConfigError(field, f"must not repeat a value, got {list(values)}")
    for v in values:
        number = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if kind is int and not (number and isinstance(v, int)):
            raise ConfigError(field, f"must hold integers, got {v!r}")
        if not number:
            raise ConfigError(field, f"must hold finite numbers, got {v!r}")
        if lattice and not float(v / LATTICE).is_integer():
            raise ConfigError(field, f"must hold multiples of {LATTICE} m (the state lattice), got {v!r}")


class StartGrid(ABC):
    """A scenario's grid of starts around its default (the Cartesian product of its axes)."""

    scenario: ClassVar[str]

    @abstractmethod
    def starts(self) -> tuple[Start, ...]:
        """Every start of the grid, the default among them."""

    @abstractmethod
    def axes(self) -> str:
        """One line naming the axes and their values, for the report."""

    def __len__(self) -> int:
        return len(self.starts())


def _signed(v: float) -> str:
    return f"{v:+g}"


@dataclass(frozen=True)
class IntersectionGrid(StartGrid):
    """Intersection starts: distance to the conflict point, offset between the cars, speed.

    The ego starts ``distance`` m before the conflict point, the human ``distance + offset``
    m before it (a positive offset: the human is further away); both at ``speed`` m/s.
    Default 25 m, offset 0, 8 m/s.
    """

    scenario: ClassVar[str] = "intersection"
    distances: tuple[float, ...] = (20.0, 25.0, 30.0)
    offsets: tuple[float, ...] = (-2.0, 0.0, 2.0)
    speeds: tuple[int, ...] = (6, 8)

    def __post_init__(self) -> None:
        _check_axis(self.distances, "distances", float, lattice=True)
        _check_axis(self.offsets, "offsets", float, lattice=True)
        _check_axis(self.speeds, "speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"ego {d:g} m, human {d + o:g} m before the crossing, both {v} m/s",
                  (("position", -float(d)), ("speed", v)), (("position", -float(d + o)), ("speed", v)))
            for d, o, v in itertools.product(self.distances, self.offsets, self.speeds))

    def axes(self) -> str:
        return (f"ego's distance to the conflict point {_join(self.distances)} m x human's extra "
                f"distance {_join(self.offsets, signed=True)} m x speed (both) {_join(self.speeds)} m/s")


@dataclass(frozen=True)
class OvertakingGrid(StartGrid):
    """Overtaking starts: the gap the ego (left lane) is behind the human (right lane, x = 0).

    The ego starts at x = -gap in the passing lane at ``ego speed``, the human at x = 0 in
    the right lane at ``human speed``. Default: gap 6 m, 10 m/s vs 8 m/s.
    """

    scenario: ClassVar[str] = "overtaking"
    gaps: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0, 10.0)
    ego_speeds: tuple[int, ...] = (10, 12)
    human_speeds: tuple[int, ...] = (6, 8)

    def __post_init__(self) -> None:
        _check_axis(self.gaps, "gaps", float, lattice=True)
        _check_axis(self.ego_speeds, "ego_speeds", int)
        _check_axis(self.human_speeds, "human_speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"gap {g:g} m, ego {ve} m/s, human {vh} m/s",
                  (("x", -float(g)), ("lane", "left"), ("speed", ve)),
                  (("x", 0.0), ("lane", "right"), ("speed", vh)))
            for g, ve, vh in itertools.product(self.gaps, self.ego_speeds, self.human_speeds))

    def axes(self) -> str:
        return (f"gap behind the human {_join(self.gaps)} m x ego speed {_join(self.ego_speeds)} m/s"
                f" x human speed {_join(self.human_speeds)} m/s")


@dataclass(frozen=True)
class MergingGrid(StartGrid):
    """Merging starts: the human's offset from the ego (right lane, x = 0) and both speeds.

    The ego starts at x = 0 in the right lane, the human at x = ``offset`` in the left lane
    (positive: ahead). Default: offset 0, both 8 m/s.
    """

    scenario: ClassVar[str] = "merging"
    offsets: tuple[float, ...] = (-4.0, 0.0, 4.0)
    ego_speeds: tuple[int, ...] = (6, 8, 10)
    human_speeds: tuple[int, ...] = (6, 8, 10)

    def __post_init__(self) -> None:
        _check_axis(self.offsets, "offsets", float, lattice=True)
        _check_axis(self.ego_speeds, "ego_speeds", int)
        _check_axis(self.human_speeds, "human_speeds", int)

    def starts(self) -> tuple[Start, ...]:
        return tuple(
            Start(f"human {o:+g} m, ego {ve} m/s, human {vh} m/s",
                  (("x", 0.0), ("lane", "right"), ("speed", ve)),
                  (("x", float(o)), ("lane", "left"), ("speed", vh)))
            for o, ve, vh in itertools.product(self.offsets, self.ego_speeds, self.human_speeds))

    def axes(self) -> str:
        return (f"human's offset from the ego {_join(self.offsets, signed=True)} m x ego speed "
                f"{_join(self.ego_speeds)} m/s x human speed {_join(self.human_speeds)} m/s")


def _join(values: Sequence[float], signed: bool = False) -> str:
    return "/".join(_signed(v) if signed else f"{v:g}" for v in values)


def default_grid(name: str) -> StartGrid:
    """The documented grid of a scenario (the one the README reports)."""
    grids: dict[str, Callable[[], StartGrid]] = {
        "intersection": IntersectionGrid, "overtaking": OvertakingGrid, "merging": MergingGrid}
    if name not in grids:
        raise ConfigError("scenario", f"unknown scenario {name!r}; expected one of {list(grids)}")
    return grids[name]()


def load_start(grid: StartGrid, start: Start) -> Scenario:
    """The scenario from one start (validated like a config file; errors name the start)."""
    try:
        return load_scenario(grid.scenario, start.overrides)
    except ConfigError as err:
        raise ConfigError(err.field, f"{err.problem} (start: {start.label})") from None


def same_game(a: Scenario, b: Scenario) -> bool:
    """Whether two scenarios differ at most in their start (so they may share level-k models)."""
    return (a.name == b.name and type(a.config) is type(b.config)
            and dataclasses.replace(a.config, initial=b.config.initial) == b.config)


# -- results -------------------------------------------------------------------------------
@dataclass(frozen=True)
class StartRun:
    """One closed-loop run: a start against a human of ``human_level``, and its checks.

    ``quicker`` is the overtaking comparison at this start (None for other scenarios, or
    when the start was not run against both levels 1 and 2);
    ``identified_at`` the first step with belief > 0.9 in the true level (None if never).
    """

    scenario: str
    human_level: int
    start: Start
    is_default: bool
    outcome: Any
    holds: bool
    quicker: bool | None
    identified_at: int | None
    steps: int

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIO_NAMES:
            raise ConfigError("scenario", f"must be one of {list(SCENARIO_NAMES)}, got {self.scenario!r}")
        if self.quicker is not None and self.scenario != "overtaking":
            raise ConfigError("quicker", "applies to overtaking runs only")
        if self.steps < 0 or (self.identified_at is not None and not 0 <= self.identified_at <= self.steps):
            raise ConfigError("identified_at", f"must lie in [0, {self.steps}], got {self.identified_at}")

    def checks(self) -> dict[str, bool | None]:
        """Each check of :data:`CHECKS`: True / False, or None where it does not apply."""
        merging = self.scenario == "merging"
        return {
            "outcome": self.holds,
            "quicker": self.quicker,
            "safe": bool(self.outcome.safe),
            "merge_inside": bool(self.outcome.merged and self.outcome.inside_section) if merging else None,
            "identified": self.identified_at is not None,
        }

    @property
    def all_hold(self) -> bool:
        return all(v is not False for v in self.checks().values())

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(CHECKS[k] for k, v in self.checks().items() if v is False)

    def describe(self) -> str:
        ident = "never" if self.identified_at is None else f"at step {self.identified_at}"
        return f"{describe(self.scenario, self.outcome)}; belief > 0.9 {ident}"


@dataclass(frozen=True)
class GridResult:
    """Every run of one scenario's grid: each start against each human level.

    ``shared_models``: all starts shared the default's level-k models (the starts change only
    the initial state); ``seconds``: wall-clock time of the whole grid.
    """

    scenario: str
    grid: StartGrid
    seed: int
    levels: tuple[int, ...]
    runs: tuple[StartRun, ...]
    shared_models: bool
    seconds: float

    def __post_init__(self) -> None:
        if self.grid.scenario != self.scenario:
            raise ConfigError("grid", f"is a {self.grid.scenario!r} grid, not {self.scenario!r}")
        if len(self.runs) != len(self.grid) * len(self.levels):
            raise ConfigError("runs", f"expected {len(self.grid) * len(self.levels)}, got {len(self.runs)}")
        if any(r.scenario != self.scenario or r.human_level not in self.levels for r in self.runs):
            raise ConfigError("runs", "every run must be of this scenario and one of its levels")

    def for_level(self, level: int) -> tuple[StartRun, ...]:
        return tuple(r for r in self.runs if r.human_level == level)


# -- running -------------------------------------------------------------------------------
def run_grid(grid: StartGrid, seed: int = 0, levels: Sequence[int] = HUMAN_LEVELS,
             on_run: Callable[[StartRun], None] | None = None) -> GridResult:
    """Run every start of ``grid`` against every human level (the human's Generator seeded
    with ``seed`` in every run); ``on_run`` is called after each run."""
    if seed < 0:
        raise ConfigError("seed", f"must be >= 0, got {seed}")
    levels = tuple(int(k) for k in levels)
    if not levels or len(set(levels)) != len(levels):
        raise ConfigError("levels", f"must be distinct and non-empty, got {list(levels)}")
    began = time.perf_counter()
    base = load_scenario(grid.scenario)
    models = LevelKModels(base.game, base.spec)
    runs: list[StartRun] = []
    shared = True
    for start in grid.starts():
        scenario = load_start(grid, start)
        if same_game(scenario, base):
            scenario, start_models = dataclasses.replace(base, config=scenario.config, x0=scenario.x0), models
        else:
            shared, start_models = False, LevelKModels(scenario.game, scenario.spec)
        is_default = bool((scenario.x0 == base.x0).all())
        runs += _run_start(scenario, start, is_default, levels, seed, start_models, on_run)
    return GridResult(grid.scenario, grid, seed, levels, tuple(runs), shared, time.perf_counter() - began)


def _run_start(scenario: Scenario, start: Start, is_default: bool, levels: tuple[int, ...], seed: int,
               models: LevelKModels, on_run: Callable[[StartRun], None] | None) -> list[StartRun]:
    """The runs of one start, one per level, with the overtaking comparison filled in."""
    cases = {level: run_case(scenario, level, seed, models) for level in levels}
    quicker = None
    if scenario.name == "overtaking" and 1 in cases and 2 in cases:
        quicker = overtake_quicker(cases[1].outcome, cases[2].outcome)
    runs = []
    for level, case in cases.items():
        run = StartRun(scenario.name, level, start, is_default, case.outcome, case.holds, quicker,
                       case.identified_at, case.trace.n_steps)
        runs.append(run)
        if on_run is not None:
            on_run(run)
    return runs


# -- the report ----------------------------------------------------------------------------
def _fraction(runs: Sequence[StartRun], key: str) -> str:
    values = [r.checks()[key] for r in runs]
    if all(v is None for v in values):
        return "-"
    return f"{sum(v is True for v in values)}/{len(values)}"


def _steps(runs: Sequence[StartRun]) -> tuple[str, str]:
    found = [r.identified_at for r in runs if r.identified_at is not None]
    if not found:
        return "-", "-"
    return f"{statistics.median(found):g}", f"{max(found)}"


def fractions_markdown(results: Sequence[GridResult]) -> str:
    """The fraction of starts where each check holds, per scenario and human level, as
    markdown: the grids, the table, and every start where some check failed."""
    seeds = ", ".join(sorted({str(r.seed) for r in results})) or "-"
    lines = [f"Grids of starts (seed of the human's actions: {seeds}):", ""]
    lines += [f"- {r.scenario} ({len(r.grid)} starts): {r.grid.axes()}" for r in results]
    lines += ["", "| scenario | human | starts | " + " | ".join(CHECKS.values())
              + " | median step of belief > 0.9 | latest | all checks |",
              "|---|---|---|" + "---|" * len(CHECKS) + "---|---|---|"]
    for result in results:
        for level in result.levels:
            runs = result.for_level(level)
            median, latest = _steps(runs)
            cells = [_fraction(runs, key) for key in CHECKS]
            every = f"{sum(r.all_hold for r in runs)}/{len(runs)}"
            lines.append(f"| {result.scenario} | level-{level} | {len(runs)} | " + " | ".join(cells)
                         + f" | {median} | {latest} | {every} |")
    lines += ["", *failures_markdown(results)]
    return "\n".join(lines) + "\n"


def failures_markdown(results: Sequence[GridResult]) -> list[str]:
    """One bullet per run where a check failed: the start, what happened, what failed."""
    failed = [r for result in results for r in result.runs if not r.all_hold]
    if not failed:
        return ["Every check held from every start."]
    lines = ["Starts where a check failed:", ""]
    for r in failed:
        default = " (the default start)" if r.is_default else ""
        lines.append(f"- {r.scenario} vs level-{r.human_level}, {r.start.label}{default}: "
                     f"{r.describe()} -- failed: {', '.join(r.failed)}")
    return lines


def runs_total(grids: Sequence[StartGrid], levels: Sequence[int] = HUMAN_LEVELS) -> int:
    """How many closed-loop runs the grids take (for a progress bar)."""
    return sum(len(g) for g in grids) * len(levels)

