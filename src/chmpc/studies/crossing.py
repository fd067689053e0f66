"""A scenario with several human cars in closed loop: an ego against a mix of human levels.

The crossing (:mod:`chmpc.scenarios.crossing`) and the merge into a stream
(:mod:`chmpc.scenarios.stream`), each read through its
:class:`~chmpc.scenarios.paired.MultiScenarioDef` (:func:`definition_of`); the loop below is the
same for both, the stream's humans levels only.

The CH ego (the default; the others, among them the oracle and the fixed level-k egos:
:mod:`chmpc.studies.crossing_egos`): at every step it decides by Eq. DM_3 with the chance
constraint over all humans jointly (:func:`chmpc.engine.multi.decide_pairwise`, its beliefs one
per human) and applies the most likely first action of gamma. Each human j is a level-k_j pairwise human of its own pair game:
u^j ~ pi^{j,k_j}(x^0, x^j) (:class:`chmpc.engine.multi.PairwiseModels`, the models the ego
predicts with), drawn with the caller's seeded Generator in the order j = 1..M; or a car given
as ``"idm"`` is the intersection's IDM human on its pair state with the ego
(:func:`chmpc.scenarios.crossing.idm_action`, deterministic: it draws nothing). Every human's
action is then limited by the stated rule that keeps the humans apart
(:func:`chmpc.scenarios.crossing.follow_action`).
The ego then updates every belief from its human's own move (Eq. Bayesian per agent). The run's
outcome counts the human-human violations and the steps the rule acted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.engine.decision import SolverOptions
from chmpc.engine.multi import (
    MaximinDecision,
    MultiDecision,
    PairwiseModels,
)
from chmpc.scenarios import crossing, stream
from chmpc.scenarios.crossing import (
    IDM,
    CrossingConfig,
    CrossingGame,
    CrossingOutcome,
    HumanKind,
    MixClaim,
    crossing_spec,  # noqa: F401  (re-exported: the crossing's spec beside run_mix)
)
from chmpc.scenarios.paired import MultiScenarioDef
from chmpc.scenarios.stream import StreamConfig, StreamOutcome
from chmpc.studies.crossing_egos import Level0Decision, make_crossing_ego


@dataclass(frozen=True)
class MixRun:
    """One closed-loop run: the humans' levels (a level of K, or ``"idm"``, per car), the states
    (T + 1 rows), the joint actions (T rows (u^0, u^1..u^M)), the beliefs before each step and
    after the last (T + 1 tuples of one belief per human; () for the level-0 and maximin egos,
    which have none), the decisions, their times [s], the outcome and the ego's name
    (:mod:`chmpc.studies.crossing_egos`)."""

    levels: tuple[HumanKind, ...]
    seed: int
    states: tuple[tuple[float, ...], ...]
    actions: tuple[tuple[int, ...], ...]
    beliefs: tuple[tuple[tuple[float, ...], ...], ...]
    decisions: tuple[MultiDecision | MaximinDecision | Level0Decision, ...]
    decision_times: tuple[float, ...]
    outcome: CrossingOutcome | StreamOutcome
    ego: str = "ch"


#: The scenarios with several humans the closed loop runs, by their config class.
MULTI_SCENARIOS: dict[type, MultiScenarioDef] = {CrossingConfig: crossing.DEFINITION, StreamConfig: stream.DEFINITION}


def definition_named(name: str) -> MultiScenarioDef:
    """The :class:`~chmpc.scenarios.paired.MultiScenarioDef` named ``name`` (ConfigError naming
    ``scenario`` otherwise)."""
    for d in MULTI_SCENARIOS.values():
        if d.name == name:
            return d
    raise ConfigError("scenario", f"must be one of {[d.name for d in MULTI_SCENARIOS.values()]}, got {name!r}")


def definition_of(config: CrossingConfig | StreamConfig) -> MultiScenarioDef:
    """The :class:`~chmpc.scenarios.paired.MultiScenarioDef` of ``config`` (ConfigError naming
    ``config`` for another kind)."""
    try:
        return MULTI_SCENARIOS[type(config)]
    except KeyError:
        raise ConfigError("config", f"is not a scenario with several humans: {type(config).__name__}") from None


def run_mix(config: CrossingConfig | StreamConfig, levels: tuple[HumanKind, ...], seed: int = 0,
            models: PairwiseModels | None = None, x0: FloatArray | None = None,
            options: SolverOptions = SolverOptions(), ego: str = "ch",
            ego_models: dict[tuple[int, ...], PairwiseModels] | None = None) -> MixRun:
    """The ``ego`` (:mod:`chmpc.studies.crossing_egos`; the CH ego by default) against humans of
    ``levels`` (one per human: a level, or ``"idm"``) from the file's start (or ``x0``).
    ``models``: the humans' pairwise models (the file's spec), which CH and the egos whose levels
    are in their K decide on too; ``ego_models``: the wider models of the other fixed-belief egos,
    by K, kept by the caller."""
    scenario = definition_of(config)
    game, start = scenario.make(config)
    levels = scenario.check_kinds(tuple(levels), game.n_agents)
    models = models or PairwiseModels(game, scenario.spec(config))
    driver = make_crossing_ego(ego, models, levels, options, ego_models)
    rng = np.random.default_rng(seed)
    x = np.asarray(start if x0 is None else x0, dtype=np.float64).reshape(-1)
    states, actions, trail, decisions, times = [tuple(x.tolist())], [], [_beliefs(driver.beliefs)], [], []
    applied = 0
    for t in range(config.episode.steps):
        if scenario.done(game, x):
            break
        tic = time.perf_counter()
        d = driver.decide(x, t)
        times.append(time.perf_counter() - tic)
        drawn, humans = scenario.human_actions(game, levels, x, models.policy, rng)
        applied += sum(u != v for u, v in zip(humans, drawn))
        joint = [d.action, *humans]
        x_next = game.step(x, tuple(joint))
        driver.observe(x, d.action, x_next)
        x = x_next
        states.append(tuple(x.tolist()))
        actions.append(tuple(joint))
        trail.append(_beliefs(driver.beliefs))
        decisions.append(d)
    outcome = scenario.outcome(game, np.array(states), np.array(actions).reshape(-1, game.n_agents + 1), applied)
    return MixRun(levels, seed, tuple(states), tuple(actions), tuple(trail),
                  tuple(decisions), tuple(times), outcome, ego)


def check_mix(config: CrossingConfig | StreamConfig, claim: MixClaim | stream.StreamClaim, seed: int = 0,
              models: PairwiseModels | None = None) -> tuple[bool, MixRun]:
    """Run the claim's mix and say whether the predicted order held, the ego safe throughout."""
    run = run_mix(config, claim.levels, seed, models)
    return claim.holds(run.outcome), run


def describe_run(game: CrossingGame, run: MixRun) -> str:
    """One line: the order with each human, safety, human-human violations, rule steps."""
    order = ", ".join(f"human {j} ({'IDM' if k == IDM else f'level {k}'}): "
                      f"ego {'first' if f else 'after' if f is not None else 'neither'}"
                      for j, (k, f) in enumerate(zip(run.levels, run.outcome.ego_first), start=1))
    o = run.outcome
    return (f"{order}; {'ego safe' if o.safe else 'EGO SAFE SET VIOLATED'}; "
            f"{o.n_human_collisions} human-human violations; following rule acted {o.rule_applied} times; "
            f"{len(run.actions)} steps")


def _beliefs(beliefs: tuple[FloatArray, ...]) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in b) for b in beliefs)
