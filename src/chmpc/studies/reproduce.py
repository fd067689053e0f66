"""Section V reproduced: each scenario against the human levels its claims are about.

For each case a closed-loop trace and the check of the paper's claim; one markdown table of
the outcomes. The pictures of the cases (a figure like the paper's Figs. 1-3, the belief over
levels, a GIF) are drawn from these results by :mod:`chmpc.viz.report`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.core.trace import IDENTIFY_THRESHOLD, Trace, identification_step
from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.decision import SolverOptions
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.engine.tables import cached_models
from chmpc.scenarios import PAPER_SCENARIOS, Scenario, get_definition, load_scenario

#: The human levels of the paper's claims (level-1 and level-2, Section V).
HUMAN_LEVELS = (1, 2)
#: Episode length the offline tables cover from the default start (the six cases take 3-6 steps).
TABLE_DEPTH = 6


@dataclass(frozen=True)
class CaseResult:
    """One closed-loop run of a scenario against a human of ``human_level``."""

    scenario: str
    human_level: int
    seed: int
    trace: Trace
    outcome: Any
    holds: bool
    identified_at: int | None

    @property
    def stem(self) -> str:
        return f"{self.scenario}-level{self.human_level}"

    @property
    def median_decision_ms(self) -> float:
        return 1000.0 * float(np.median(self.trace.decision_times)) if self.trace.decision_times else 0.0


def run_case(scenario: Scenario, human_level: int, seed: int = 0,
             models: LevelKModels | None = None, terminal: bool = False) -> CaseResult:
    """The CH ego (prior from the scenario's spec) against a level-``human_level`` human;
    with ``terminal`` it asks the game's terminal set of the horizon's last state
    (``SolverOptions.terminal``: the ``ch-terminal`` ego, not the paper's)."""
    models = models or LevelKModels(scenario.game, scenario.spec)
    agent = CHAgent(models, AgentOptions(solver=SolverOptions(terminal=terminal)))
    trace = run_episode(scenario.game, agent, LevelKHuman(models, human_level), scenario.x0,
                        scenario.steps, np.random.default_rng(seed), done=scenario.done, seed=seed)
    outcome = scenario.outcome(trace.states, trace.ego_actions, trace.env_actions)
    return CaseResult(scenario.name, human_level, seed, trace, outcome,
                      scenario.definition.outcome_holds(human_level, outcome),
                      identification_step(trace, human_level))


def with_pairwise_checks(results: Sequence[CaseResult]) -> list[CaseResult]:
    """Apply each scenario's comparisons across levels (overtaking: quicker against level-1)
    to the cases they compare: a case holds only if every comparison it takes part in holds."""
    by_key = {(r.scenario, r.human_level): r for r in results}
    failed: set[tuple[str, int]] = set()
    for name in dict.fromkeys(r.scenario for r in results):
        for comparison in get_definition(name).comparisons:
            pair = [by_key.get((name, k)) for k in comparison.levels]
            if pair[0] is None or pair[1] is None:
                continue
            if not comparison.holds(pair[0].outcome, pair[1].outcome):
                failed.update((name, k) for k in comparison.levels)
    return [replace(r, holds=False) if (r.scenario, r.human_level) in failed else r for r in results]


def scenario_models(scenario: Scenario, cache_dir: Path | None = None,
                    depth: int = TABLE_DEPTH) -> LevelKModels:
    """The scenario's level-k models: fresh, or with offline tables from ``cache_dir``
    (built and saved there first when missing) for episodes of up to ``depth`` steps."""
    if cache_dir is None:
        return LevelKModels(scenario.game, scenario.spec)
    models, _ = cached_models(scenario.game, scenario.spec, scenario.config, cache_dir, scenario.x0,
                              depth, scenario.done, scenario.name)
    return models


def reproduce(scenarios: Sequence[str] = PAPER_SCENARIOS, levels: Sequence[int] | None = None,
              seed: int = 0, on_case: Callable[[CaseResult], None] | None = None,
              cache_dir: Path | None = None) -> list[CaseResult]:
    """Run every (scenario, level) case: ``levels``, or each scenario's claimed levels.

    With ``cache_dir`` the level-k models come from offline tables (see :mod:`chmpc.engine.tables`);
    the decisions are the same, only faster. Nothing is written: pass the results to
    :func:`summary_markdown` and to :mod:`chmpc.viz.report` for the files.
    """
    results = []
    for name in scenarios:
        scenario = load_scenario(name)
        models = scenario_models(scenario, cache_dir)  # shared by every human: same game
        for level in (scenario.definition.levels if levels is None else levels):
            result = run_case(scenario, level, seed, models)
            results.append(result)
            if on_case is not None:
                on_case(result)
    return with_pairwise_checks(results)


def summary_markdown(results: Sequence[CaseResult]) -> str:
    """The six outcomes as a markdown table (with the decisions where no rule was feasible)."""
    lines = [f"| scenario | human | paper's outcome | this run | holds | belief > {IDENTIFY_THRESHOLD:g} at step | steps | "
             "infeasible decisions | median decision [ms] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        definition = get_definition(r.scenario)
        lines.append(f"| {r.scenario} | level-{r.human_level} | {definition.expected(r.human_level)} | "
                     f"{definition.describe(r.outcome)} | {'yes' if r.holds else 'NO'} | "
                     f"{'-' if r.identified_at is None else r.identified_at} | {r.trace.n_steps} | "
                     f"{r.trace.infeasible_decisions} | {r.median_decision_ms:.1f} |")
    return "\n".join(lines) + "\n"
