"""``chmpc tabular GAME.npz``: a finite game's level-k policies, level belief and decision.

The level-k policies of a tabular game (:mod:`chmpc.core.tabular`), the belief over the
environment's level after an observed history, the decision (DM_3) at the current state
and, optionally, a closed-loop episode against a level-k environment player.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.belief import prior_belief, update_belief
from chmpc.cli.common import InputError, dumps, format_table, main, user_errors
from chmpc.engine.decision import Decision, decide
from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, GameSpec
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode
from chmpc.core.tabular import TabularGame, load_tabular
from chmpc.core.trace import Trace

#: The keys of a decision in the JSON output of ``chmpc tabular``.
DECISION_KEYS = ("gamma", "value", "safety", "upper_bound", "feasible", "action")
#: The keys of a history file.
HISTORY_KEYS = ("states", "ego_actions")


# -- history files -------------------------------------------------------------------------
@dataclass(frozen=True)
class History:
    """An observed history x_0..x_t (state indices) and u^1_0..u^1_{t-1} (ego actions)."""

    states: tuple[int, ...]
    ego_actions: tuple[int, ...]

    @property
    def t(self) -> int:
        """The number of observed transitions, which is the current time."""
        return len(self.ego_actions)

    @property
    def current_state(self) -> int:
        return self.states[-1]


def read_history(path: Path, game: TabularGame) -> History:
    """Read ``{"states": [...], "ego_actions": [...]}`` and check it against ``game``.

    Every problem is a :class:`ConfigError` whose field names the key and index, e.g.
    ``history: ego_actions[2]``.
    """
    return parse_history(_read_json("history", path), game)


def _read_json(field: str, path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(field, f"no such file {str(path)!r}") from None
    except UnicodeDecodeError:
        raise ConfigError(field, f"{str(path)!r} is not valid JSON (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(field, f"cannot read {str(path)!r} ({exc.strerror})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(field, f"{str(path)!r} is not valid JSON ({exc.msg} at line "
                                 f"{exc.lineno}, column {exc.colno})") from None


def parse_history(data: Any, game: TabularGame) -> History:
    """Validate a decoded history object against ``game`` (see :func:`read_history`)."""
    if not isinstance(data, dict):
        raise ConfigError("history", f"must be a JSON object with keys {', '.join(HISTORY_KEYS)}, "
                                     f"got {type(data).__name__}")
    for key in HISTORY_KEYS:
        if key not in data:
            raise ConfigError(f"history: {key}", "is missing")
    for key in data:
        if key not in HISTORY_KEYS:
            raise ConfigError(f"history: {key}",
                              f"is not a key of a history (expected {', '.join(HISTORY_KEYS)})")
    states, actions = data["states"], data["ego_actions"]
    for key, value in (("states", states), ("ego_actions", actions)):
        if not isinstance(value, list):
            raise ConfigError(f"history: {key}", f"must be a list of integers, got {type(value).__name__}")
    if not states:
        raise ConfigError("history: states", "must hold at least the current state")
    if len(actions) != len(states) - 1:
        raise ConfigError("history: ego_actions", f"has {len(actions)} entries but needs one fewer "
                                                  f"than states, which has {len(states)}")
    xs = tuple(game.check_state(f"history: states[{i}]", x) for i, x in enumerate(states))
    us = tuple(game.check_ego_action(f"history: ego_actions[{i}]", u) for i, u in enumerate(actions))
    for i, (x, u, x_next) in enumerate(zip(xs, us, xs[1:])):
        reachable = np.unique(game.next_state[x, u])
        if x_next not in reachable:
            raise ConfigError(f"history: states[{i + 1}]",
                              f"no environment action takes state {x} to state {x_next} under "
                              f"ego action {u} (ego_actions[{i}]); reachable: {reachable.tolist()}")
    return History(states=xs, ego_actions=us)


# -- the computations behind ``chmpc tabular`` ---------------------------------------------
@dataclass(frozen=True)
class TabularReport:
    """Everything ``chmpc tabular`` prints."""

    game: TabularGame
    spec: GameSpec
    pi2: dict[int, FloatArray]
    pi1: dict[int, FloatArray]
    history: History | None
    state: int
    t: int
    belief: FloatArray
    decision: Decision
    episode: Trace | None

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON object: pi2, pi1, belief, decision (and episode, if run)."""
        full = self.decision.to_dict()
        out: dict[str, Any] = {
            "pi2": {str(k): p.tolist() for k, p in self.pi2.items()},
            "pi1": {str(k): p.tolist() for k, p in self.pi1.items()},
            "belief": self.belief.tolist(),
            "decision": {key: full[key] for key in DECISION_KEYS},
        }
        if self.episode is not None:
            out["episode"] = self.episode.to_dict()
        return out


def resolve_state(game: TabularGame, state: int | None, history: History | None) -> int:
    """The state to decide at: the history's last state, else ``--state``, else 0."""
    if history is None:
        return game.check_state("--state", 0 if state is None else state)
    if state is not None and state != history.current_state:
        raise ConfigError("--state", f"is {state} but the history ends in state {history.current_state}")
    return history.current_state


def history_belief(models: LevelKModels, game: TabularGame, history: History | None,
                   likelihood_floor: float | None = None) -> FloatArray:
    """The belief over K after ``history`` (the prior without one), Eq. Bayesian step by step.

    An observation that no level explains is reported with the index of its transition.
    """
    belief = prior_belief(models)
    if history is None:
        return belief
    for i, (x, u, x_next) in enumerate(zip(history.states, history.ego_actions, history.states[1:])):
        with user_errors(f"history: states[{i + 1}]"):
            belief = update_belief(models, belief, game.row(x), u, game.row(x_next), likelihood_floor)
    return belief


def level_policies(models: LevelKModels, game: TabularGame) -> tuple[dict[int, FloatArray], dict[int, FloatArray]]:
    """pi^{2,k} on all states for k in K, and pi^{1,k} for k = 0..max(K)-1."""
    states = game.all_states()
    spec = models.spec
    pi2 = {k: models.policy(2, k, states) for k in spec.levels}
    pi1 = {k: models.policy(1, k, states) for k in range(spec.max_level)}
    return pi2, pi1


def run_tabular(game_path: Path, state: int | None = None, history_path: Path | None = None,
                true_level: int | None = None, steps: int = 20, seed: int = 0,
                likelihood_floor: float | None = None) -> TabularReport:
    """Load the game, infer the belief, decide, and (with ``true_level``) run an episode."""
    with user_errors("game"):
        game, spec = load_tabular(game_path)
    if true_level is not None and true_level < 0:
        raise InputError("--true-level", f"must be >= 0, got {true_level}")
    with user_errors("history"):
        history = None if history_path is None else read_history(history_path, game)
        x = resolve_state(game, state, history)
    t = 0 if history is None else history.t
    models = LevelKModels(game, spec)
    belief = history_belief(models, game, history, likelihood_floor)
    decision = decide(models, game.row(x), belief, t)
    pi2, pi1 = level_policies(models, game)
    episode = None
    if true_level is not None:
        with user_errors("episode"):
            episode = run_tabular_episode(models, game, x, t, belief, true_level, steps, seed,
                                          likelihood_floor)
    return TabularReport(game=game, spec=spec, pi2=pi2, pi1=pi1, history=history, state=x, t=t,
                         belief=belief, decision=decision, episode=episode)


def run_tabular_episode(models: LevelKModels, game: TabularGame, state: int, t: int,
                        belief: FloatArray, true_level: int, steps: int, seed: int,
                        likelihood_floor: float | None = None) -> Trace:
    """A closed-loop episode from ``state`` at time t with ``belief``, the environment of
    level ``true_level`` drawing its actions with ``numpy.random.default_rng(seed)``."""
    agent = CHAgent(models, AgentOptions(likelihood_floor=likelihood_floor))
    human = LevelKHuman(models, true_level)
    return run_episode(game, agent, human, game.row(state), steps, np.random.default_rng(seed),
                       t0=t, belief0=belief, seed=seed)


def _num(x: float | None, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _policy_lines(title: str, table: FloatArray, action: str, max_rows: int) -> list[str]:
    n = len(table)
    shown = n if max_rows <= 0 else min(n, max_rows)
    note = "" if shown == n else f" (first {shown} of {n} states; --json prints all)"
    header = ["state", *(f"{action}={a}" for a in range(table.shape[1]))]
    rows = [[str(s), *(_num(p) for p in table[s])] for s in range(shown)]
    return [f"{title}{note}", *format_table(header, rows), ""]


def _decision_lines(report: TabularReport) -> list[str]:
    d, spec = report.decision, report.spec
    header = ["tau", *(f"u1={a}" for a in range(d.gamma.shape[1]))]
    rows = [[str(tau), *(_num(p) for p in g)] for tau, g in enumerate(d.gamma)]
    status = "feasible" if d.feasible else "infeasible: the safest rule is returned"
    return [f"decision at state {report.state}, t = {report.t} ({status})",
            *format_table(header, rows),
            f"  value        {_num(d.value)}",
            f"  safety       {_num(d.safety)}  (required >= {_num(1.0 - spec.epsilon)})",
            f"  upper bound  {_num(d.upper_bound)}",
            f"  action       {d.action}", ""]


def _episode_lines(trace: Trace) -> list[str]:
    levels = [f"b({k})" for k in trace.levels]
    header = ["step", "state", "u1", "u2", "value", "safety", "feasible", *levels]
    rows = []
    for i, d in enumerate(trace.decisions):
        rows.append([str(i), f"{trace.states[i][0]:g}", str(trace.ego_actions[i]),
                     str(trace.env_actions[i]), _num(d.value), _num(d.safety),
                     "yes" if d.feasible else "no", *(_num(b) for b in trace.beliefs[i])])
    rows.append([str(trace.n_steps), f"{trace.states[-1][0]:g}", "", "", "", "", "",
                 *(_num(b) for b in trace.beliefs[-1])])
    title = (f"episode: environment of level {trace.true_level}, {trace.n_steps} steps, "
             f"seed {trace.seed}")
    return [title, *format_table(header, rows), ""]


def summary_lines(report: TabularReport, game_path: Path, max_rows: int = 10) -> list[str]:
    """The human-readable summary of ``chmpc tabular``."""
    game, spec = report.game, report.spec
    a1, a2 = game.n_actions
    if report.history is None:
        history = "none"
    else:
        n = report.history.t
        history = f"{n} transition{'' if n == 1 else 's'}, now at state {report.state}"
    lines = [f"game         {game_path}",
             f"  states {game.n_states}, ego actions {a1}, environment actions {a2}",
             f"  horizon {spec.horizon}, discount {spec.discount:g}, epsilon {spec.epsilon:g}, "
             f"temperature {spec.temperature:g}",
             f"history      {history}",
             *format_table(["level", "prior", "belief"],
                           [[str(k), _num(p), _num(b)]
                            for k, p, b in zip(spec.levels, spec.prior, report.belief)]),
             ""]
    for k, table in report.pi2.items():
        lines += _policy_lines(f"pi2, level {k} (environment)", table, "u2", max_rows)
    for k, table in report.pi1.items():
        lines += _policy_lines(f"pi1, level {k} (ego)", table, "u1", max_rows)
    lines += _decision_lines(report)
    if report.episode is not None:
        lines += _episode_lines(report.episode)
    return lines[:-1] if lines and lines[-1] == "" else lines


# -- ``chmpc tabular`` ---------------------------------------------------------------------
_EPISODE_ONLY = ("true_level", "steps", "seed")


@main.command("tabular")
@click.argument("game_file", metavar="GAME.npz", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--state", type=int, default=None, metavar="I",
              help="Decide at state I (default: the history's last state, else 0).")
@click.option("--history", "history_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, metavar="H.json",
              help='Observed history {"states": [x0..xt], "ego_actions": [u0..u(t-1)]}.')
@click.option("--episode", is_flag=True, help="Also run a closed-loop episode from that state.")
@click.option("--true-level", type=int, default=None, metavar="K",
              help="The environment's true level in the episode (required with --episode).")
@click.option("--steps", type=click.IntRange(min=0), default=20, show_default=True, metavar="T",
              help="Episode length.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, metavar="S",
              help="Seed of the environment's random actions in the episode.")
@click.option("--likelihood-floor", type=click.FloatRange(min=0.0, min_open=True), default=None,
              metavar="F", help="Robust belief updates: raise every level's likelihood to at least F.")
@click.option("--rows", "max_rows", type=click.IntRange(min=0), default=10, show_default=True,
              help="Policy rows shown in the summary (0: all); --json always prints all.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a summary.")
@click.pass_context
def tabular(ctx: click.Context, game_file: Path, state: int | None, history_file: Path | None,
            episode: bool, true_level: int | None, steps: int, seed: int,
            likelihood_floor: float | None, max_rows: int, as_json: bool) -> None:
    """Level-k policies, level belief and decision (DM_3) for the tabular game GAME.npz.

    With --json the output has the keys pi2 (every level in K), pi1 (levels 0..max(K)-1),
    belief (over K, aligned with K), decision and, with --episode, episode.
    """
    _check_episode_options(ctx, episode, true_level)
    report = run_tabular(game_file, state=state, history_path=history_file,
                         true_level=true_level if episode else None, steps=steps, seed=seed,
                         likelihood_floor=likelihood_floor)
    if as_json:
        click.echo(dumps(report.to_json_dict()))
    else:
        click.echo("\n".join(summary_lines(report, game_file, max_rows)))


def _check_episode_options(ctx: click.Context, episode: bool, true_level: int | None) -> None:
    """--true-level is required with --episode; the episode options need --episode."""
    if episode and true_level is None:
        raise click.UsageError("--true-level is required with --episode", ctx)
    if not episode:
        given = [name for name in _EPISODE_ONLY
                 if ctx.get_parameter_source(name) is click.core.ParameterSource.COMMANDLINE]
        if given:
            option = "--" + given[0].replace("_", "-")
            raise click.UsageError(f"{option} only applies with --episode", ctx)
