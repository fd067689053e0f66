"""Section V reproduced: the three scenarios against level-1 and level-2 humans, to files.

For each case: a closed-loop trace (JSON), a figure like the paper's Figs. 1-3, the belief over
levels against time and an animated GIF; and one markdown table of the six outcomes. This is
the application layer: it joins the scenarios, the closed loop and the pictures.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.engine.agent import CHAgent
from chmpc.scenarios import Scenario, load_scenario
from chmpc.scenarios.paper import EXPECTED, describe, identification_step, outcome_holds, overtake_quicker
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.engine.tables import cached_models
from chmpc.core.trace import Trace

SCENARIO_NAMES = ("intersection", "overtaking", "merging")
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
             models: LevelKModels | None = None) -> CaseResult:
    """The CH ego (prior from the scenario's spec) against a level-``human_level`` human."""
    models = models or LevelKModels(scenario.game, scenario.spec)
    trace = run_episode(scenario.game, CHAgent(models), LevelKHuman(models, human_level), scenario.x0,
                        scenario.steps, np.random.default_rng(seed), done=scenario.done, seed=seed)
    outcome = scenario.outcome(trace.states, trace.ego_actions, trace.env_actions)
    return CaseResult(scenario.name, human_level, seed, trace, outcome,
                      outcome_holds(scenario.name, human_level, outcome),
                      identification_step(trace, human_level))


def with_pairwise_checks(results: Sequence[CaseResult]) -> list[CaseResult]:
    """Apply the overtaking comparison (quicker against level-1) to both overtaking cases."""
    by_key = {(r.scenario, r.human_level): r for r in results}
    one, two = by_key.get(("overtaking", 1)), by_key.get(("overtaking", 2))
    if one is None or two is None:
        return list(results)
    quicker = overtake_quicker(one.outcome, two.outcome)
    return [CaseResult(r.scenario, r.human_level, r.seed, r.trace, r.outcome, r.holds and quicker,
                       r.identified_at) if r.scenario == "overtaking" else r for r in results]


def write_case(result: CaseResult, road: Any, out_dir: Path) -> dict[str, Path]:
    """The trace, scene figure, belief plot and GIF of one case under ``out_dir``."""
    from chmpc.viz import save_case  # the pictures are imported only where they are drawn

    out_dir.mkdir(parents=True, exist_ok=True)
    trace_path = out_dir / f"{result.stem}.json"
    result.trace.save(trace_path)
    files = save_case(result.trace, road, out_dir, result.stem, steps=snapshot_steps(result.trace))
    return {"trace": trace_path, **files}


def write_comparison(cases: Sequence[CaseResult], road: Any, path: Path) -> Path:
    """The paper-style figure of one scenario: the cases side by side, (a-1).. (b-1).., each step labelled."""
    from chmpc.viz import figure_for

    titles = [f"({chr(ord('a') + i)}) level-{c.human_level} human" for i, c in enumerate(cases)]
    figure_for([c.trace for c in cases], road, titles=titles).savefig(path, dpi=150)
    return path


def snapshot_steps(trace: Trace, n: int = 4) -> list[int]:
    """``n`` steps spread over the episode, always including the first and the last."""
    last = trace.n_steps
    return sorted({int(round(v)) for v in np.linspace(0, last, min(n, last + 1))})


def scenario_models(scenario: Scenario, cache_dir: Path | None = None,
                    depth: int = TABLE_DEPTH) -> LevelKModels:
    """The scenario's level-k models: fresh, or with offline tables from ``cache_dir``
    (built and saved there first when missing) for episodes of up to ``depth`` steps."""
    if cache_dir is None:
        return LevelKModels(scenario.game, scenario.spec)
    models, _ = cached_models(scenario.game, scenario.spec, scenario.config, cache_dir, scenario.x0,
                              depth, scenario.done, scenario.name)
    return models


def reproduce(out_dir: Path, scenarios: Sequence[str] = SCENARIO_NAMES,
              levels: Sequence[int] = HUMAN_LEVELS, seed: int = 0,
              on_case: Callable[[CaseResult], None] | None = None,
              cache_dir: Path | None = None) -> list[CaseResult]:
    """Run every (scenario, level) case, write its files, and the summary table ``summary.md``.

    With ``cache_dir`` the level-k models come from offline tables (see :mod:`chmpc.engine.tables`);
    the decisions are the same, only faster.
    """
    results = []
    for name in scenarios:
        scenario = load_scenario(name)
        models = scenario_models(scenario, cache_dir)  # shared by both humans: same game
        cases = []
        for level in levels:
            result = run_case(scenario, level, seed, models)
            write_case(result, scenario.road, out_dir)
            cases.append(result)
            if on_case is not None:
                on_case(result)
        write_comparison(cases, scenario.road, out_dir / f"{name}-figure.png")
        results += cases
    results = with_pairwise_checks(results)
    (out_dir / "summary.md").write_text(summary_markdown(results))
    return results


def summary_markdown(results: Sequence[CaseResult]) -> str:
    """The six outcomes as a markdown table."""
    lines = ["| scenario | human | paper's outcome | this run | holds | belief > 0.9 at step | steps | median decision [ms] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.scenario} | level-{r.human_level} | {EXPECTED.get((r.scenario, r.human_level), '-')} | "
                     f"{describe(r.scenario, r.outcome)} | {'yes' if r.holds else 'NO'} | "
                     f"{'-' if r.identified_at is None else r.identified_at} | {r.trace.n_steps} | "
                     f"{r.median_decision_ms:.1f} |")
    return "\n".join(lines) + "\n"
