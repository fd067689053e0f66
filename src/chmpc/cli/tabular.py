"""``chmpc tabular GAME.npz``: a finite game's level-k policies, level belief and decision.

The level-k policies of a tabular game (:mod:`chmpc.core.tabular`), the belief over the
environment's level after an observed history, the decision (DM_3) at the current state
and, optionally, a closed-loop episode against a level-k environment player.
"""

from __future__ import annotations

from pathlib import Path

import click

from chmpc.cli.common import InputError, format_table, main, user_errors
from chmpc.core.jsonio import dumps
from chmpc.core.tabular import load_tabular
from chmpc.core.trace import Trace
from chmpc.engine.decision import decide
from chmpc.engine.levelk import LevelKModels
from chmpc.core.game import FloatArray
from chmpc.studies.tabular import (TabularReport, history_belief, level_policies, read_history,
                                   resolve_state, run_tabular_episode)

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
    with user_errors("history"):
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
