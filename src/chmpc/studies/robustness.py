"""The Section V outcomes over a grid of starts around each scenario's default.

The paper shows each scenario from one start. Here every scenario is run from a documented
grid of initial gaps and speeds around its packaged default (the default is one of the grid's
points), against a level-1 and a level-2 human, and each run is checked for:

- the paper's outcome (:meth:`chmpc.scenarios.ScenarioDef.outcome_holds`, no collision included);
- each comparison across levels the scenario defines (overtaking: fewer steps in the passing
  lane against level-1 than against level-2 from the same start);
- no collision: the configured safe-set check held on every step;
- each extra check the scenario defines (merging: the ego merged, inside the merge section);
- the belief in the human's true level exceeded 0.9, and at which step.

A grid is the frozen dataclass of its scenario's definition (``ScenarioDef.grid``, e.g.
:class:`chmpc.scenarios.intersection.IntersectionGrid`); its starts are ``overrides`` of the ``initial`` table for
:func:`chmpc.scenarios.load_scenario`, so every start is validated like a user's config file
(speed bounds, road extent, the 0.25 m position lattice). Only the start changes, so the
level-k models are built once per scenario and shared by all its starts (this is checked:
a start whose config differs from the default in anything but ``initial`` gets its own).

    >>> results = [run_grid(default_grid(name)) for name in PAPER_SCENARIOS]
    >>> print(fractions_markdown(results))
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from chmpc.core.errors import ConfigError
from chmpc.core.trace import IDENTIFY_THRESHOLD
from chmpc.engine.levelk import LevelKModels
from chmpc.scenarios import Scenario, get_definition, load_scenario
from chmpc.scenarios.grid import Start, StartGrid
from chmpc.studies.reproduce import HUMAN_LEVELS, run_case

def check_keys(scenarios: Sequence[str]) -> dict[str, str]:
    """The checks of runs of ``scenarios``, in table order (key -> column heading): the
    paper's outcome, each scenario's comparisons across levels, no collision, each scenario's
    extra checks, the identification of the level."""
    definitions = [get_definition(name) for name in dict.fromkeys(scenarios)]
    comparisons = {c.key: c.heading for d in definitions for c in d.comparisons}
    extra = {c.key: c.heading for d in definitions for c in d.checks}
    return {"outcome": "paper's outcome", **comparisons, "safe": "no collision", **extra,
            "identified": f"belief > {IDENTIFY_THRESHOLD:g}"}


def default_grid(name: str) -> StartGrid:
    """The documented grid of a scenario (the one the README reports for the paper's three)."""
    return get_definition(name).grid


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

    ``comparisons`` holds (key, result) of each of the scenario's comparisons across levels at
    this start (overtaking: quicker against level-1), for those whose levels were all run;
    ``identified_at`` the first step with belief > 0.9 in the true level (None if never).
    """

    scenario: str
    human_level: int
    start: Start
    is_default: bool
    outcome: Any
    holds: bool
    comparisons: tuple[tuple[str, bool], ...]
    identified_at: int | None
    steps: int

    def __post_init__(self) -> None:
        definition = get_definition(self.scenario)  # ConfigError naming the registered ones
        known = {c.key for c in definition.comparisons}
        for key, _ in self.comparisons:
            if key not in known:
                raise ConfigError("comparisons", f"{key!r} is not a comparison of {self.scenario!r}")
        if self.steps < 0 or (self.identified_at is not None and not 0 <= self.identified_at <= self.steps):
            raise ConfigError("identified_at", f"must lie in [0, {self.steps}], got {self.identified_at}")

    def checks(self) -> dict[str, bool | None]:
        """Each check of the scenario (:func:`check_keys`): True / False, or None where it
        does not apply (a comparison whose levels were not all run)."""
        definition = get_definition(self.scenario)
        own = {c.key: bool(c.holds(self.outcome)) for c in definition.checks}
        own.update(dict(self.comparisons))
        own.update(outcome=self.holds, safe=bool(self.outcome.safe), identified=self.identified_at is not None)
        return {key: own.get(key) for key in check_keys([self.scenario])}

    @property
    def all_hold(self) -> bool:
        return all(v is not False for v in self.checks().values())

    @property
    def failed(self) -> tuple[str, ...]:
        headings = check_keys([self.scenario])
        return tuple(headings[k] for k, v in self.checks().items() if v is False)

    def describe(self) -> str:
        ident = "never" if self.identified_at is None else f"at step {self.identified_at}"
        return f"{get_definition(self.scenario).describe(self.outcome)}; belief > {IDENTIFY_THRESHOLD:g} {ident}"


@dataclass(frozen=True)
class GridResult:
    """Every run of one scenario's grid: each start against each human level.

    ``shared_models``: all starts shared the default's level-k models (the starts change only
    the initial state); ``seconds``: wall-clock time of the whole grid; ``terminal``: the CH
    ego asked the game's terminal set (the ``ch-terminal`` ego).
    """

    scenario: str
    grid: StartGrid
    seed: int
    levels: tuple[int, ...]
    runs: tuple[StartRun, ...]
    shared_models: bool
    seconds: float
    terminal: bool = False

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
             on_run: Callable[[StartRun], None] | None = None, terminal: bool = False) -> GridResult:
    """Run every start of ``grid`` against every human level (the human's Generator seeded
    with ``seed`` in every run); ``on_run`` is called after each run; ``terminal``: the CH ego
    asks the game's terminal set (:func:`chmpc.studies.reproduce.run_case`)."""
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
        runs += _run_start(scenario, start, is_default, levels, seed, start_models, on_run, terminal)
    return GridResult(grid.scenario, grid, seed, levels, tuple(runs), shared, time.perf_counter() - began, terminal)


def _run_start(scenario: Scenario, start: Start, is_default: bool, levels: tuple[int, ...], seed: int,
               models: LevelKModels, on_run: Callable[[StartRun], None] | None,
               terminal: bool = False) -> list[StartRun]:
    """The runs of one start, one per level, with the scenario's comparisons filled in."""
    cases = {level: run_case(scenario, level, seed, models, terminal) for level in levels}
    comparisons = tuple((c.key, bool(c.holds(cases[c.levels[0]].outcome, cases[c.levels[1]].outcome)))
                        for c in scenario.definition.comparisons if all(k in cases for k in c.levels))
    runs = []
    for level, case in cases.items():
        run = StartRun(scenario.name, level, start, is_default, case.outcome, case.holds, comparisons,
                       case.identified_at, case.trace.n_steps)
        runs.append(run)
        if on_run is not None:
            on_run(run)
    return runs


# -- the report ----------------------------------------------------------------------------
def _fraction(runs: Sequence[StartRun], key: str) -> str:
    values = [r.checks().get(key) for r in runs]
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
    if any(r.terminal for r in results):
        lines[0:0] = ["The ego: ch-terminal (the terminal set of the horizon's last state asked).", ""]
    lines += [f"- {r.scenario} ({len(r.grid)} starts): {r.grid.axes()}" for r in results]
    checks = check_keys([r.scenario for r in results])
    lines += ["", "| scenario | human | starts | " + " | ".join(checks.values())
              + f" | median step of belief > {IDENTIFY_THRESHOLD:g} | latest | all checks |",
              "|---|---|---|" + "---|" * len(checks) + "---|---|---|"]
    for result in results:
        for level in result.levels:
            runs = result.for_level(level)
            median, latest = _steps(runs)
            cells = [_fraction(runs, key) for key in checks]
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

