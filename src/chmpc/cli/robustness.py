"""``chmpc robustness``: the Section V outcomes over a grid of starts around each default."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import click
from tqdm import tqdm

from chmpc.cli.common import InputError, main, scenario_names, user_errors
from chmpc.scenarios import PAPER_SCENARIOS
from chmpc.studies.robustness import GridResult, StartRun, default_grid, fractions_markdown, run_grid, runs_total


def check_out_file(path: Path | None) -> None:
    """The report file must be a file whose directory exists."""
    if path is None:
        return
    if path.is_dir():
        raise InputError("out", f"{path} is a directory; expected a markdown file")
    if not path.parent.is_dir():
        raise InputError("out", f"directory {path.parent} does not exist")


def timing_line(results: Sequence[GridResult], seconds: float) -> str:
    """How many runs took how long, per scenario."""
    parts = ", ".join(f"{r.scenario} {r.seconds:.1f} s" for r in results)
    return f"{sum(len(r.runs) for r in results)} closed-loop runs in {seconds:.1f} s ({parts})"


@main.command("robustness")
@click.option("--scenario", "scenarios", multiple=True, metavar="NAME",
              help=f"A scenario to check (repeatable; default: the paper's {', '.join(PAPER_SCENARIOS)}).")
@click.option("--out", "out_file", type=click.Path(path_type=Path), default=None,
              help="Also write the markdown report to this file.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the humans' random actions (the same in every run).")
@click.option("--terminal", is_flag=True,
              help="The CH ego asks the game's terminal set of the horizon's last state "
                   "(the ch-terminal ego, beyond the paper; merging: able to stop before the lane ends).")
def robustness_command(scenarios: tuple[str, ...], out_file: Path | None, seed: int, terminal: bool) -> None:
    """Check the paper's outcomes from a grid of starts around each scenario's default.

    Runs every start against a level-1 and a level-2 human and prints, per scenario and
    level, the fraction of starts where each check holds, and the starts where one failed.
    """
    names = scenario_names(scenarios)
    if seed < 0:
        raise InputError("seed", f"must be >= 0, got {seed}")
    check_out_file(out_file)
    with user_errors("grid"):
        grids = [default_grid(name) for name in names]
    began = time.perf_counter()
    with tqdm(total=runs_total(grids), desc="robustness", unit="run") as bar:
        def done(run: StartRun) -> None:
            bar.set_postfix_str(f"{run.scenario} vs level-{run.human_level}", refresh=False)
            bar.update(1)

        with user_errors("grid"):
            results = [run_grid(grid, seed, on_run=done, terminal=terminal) for grid in grids]
    report = fractions_markdown(results)
    click.echo(report)
    click.echo(timing_line(results, time.perf_counter() - began))
    if out_file is not None:
        try:
            out_file.write_text(report)
        except OSError as err:
            raise InputError("out", f"cannot write {out_file}: {err.strerror or err}") from None
        click.echo(f"written to {out_file}")
