"""``chmpc robustness``: the Section V outcomes over a grid of starts around each default, or
(``--sampled S``) when each claim applies, over S starts of the campaign distribution."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import click
from tqdm import tqdm

from chmpc.cli.common import InputError, main, parse_settings, scenario_names, user_errors
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.tables import default_cache_dir
from chmpc.eval.episode import ModelCache
from chmpc.scenarios import PAPER_SCENARIOS, Scenario
from chmpc.studies.claims import SampledResult, SampledStart, run_sampled, sampled_json_text, sampled_markdown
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
                   "(the ch-terminal ego, beyond the paper; merging: able to stop before the lane ends); "
                   "with --sampled, ch-terminal beside ch.")
@click.option("--sampled", type=int, default=None, metavar="S",
              help="Instead of the grid: S starts drawn from the campaign distribution (the campaign's "
                   "episodes 0..S-1 of root --seed), and per claim where it applies, where it held and "
                   "the classes of miss; --out also gets the JSON beside it (.json).")
@click.option("--tables/--no-tables", default=True, show_default=True,
              help="With --sampled: read the level-k models from the region tables (built on first use).")
@click.option("--tables-dir", type=click.Path(path_type=Path), default=None,
              help="With --sampled: the tables' cache directory (default: $XDG_CACHE_HOME/chmpc).")
@click.option("--table-depth", type=int, default=None,
              help="With --sampled: episode steps the tables cover (default: the scenario's).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="With --sampled: override one config value of every scenario, egos and humans alike "
                   "(dotted key, TOML value; repeatable), e.g. --set solver.horizon=4.")
def robustness_command(scenarios: tuple[str, ...], out_file: Path | None, seed: int, terminal: bool,
                       sampled: int | None, tables: bool, tables_dir: Path | None, table_depth: int | None,
                       settings: tuple[str, ...]) -> None:
    """Check the paper's outcomes from a grid of starts around each scenario's default.

    Runs every start against a level-1 and a level-2 human and prints, per scenario and
    level, the fraction of starts where each check holds, and the starts where one failed.
    With --sampled S: when each claim applies (the human's level changes the knowing ego's
    outcome), measured over S sampled starts.
    """
    names = scenario_names(scenarios)
    if seed < 0:
        raise InputError("seed", f"must be >= 0, got {seed}")
    check_out_file(out_file)
    if sampled is not None:
        if sampled < 1:
            raise InputError("sampled", f"must be >= 1, got {sampled}")
        if table_depth is not None and table_depth < 0:
            raise InputError("table_depth", f"must be an integer >= 0, got {table_depth}")
        overrides = parse_settings(settings)
        sampled_command(names, sampled, seed, terminal, out_file, tables_dir if tables else None, tables,
                        table_depth, overrides, settings)
        return
    if tables_dir is not None or not tables or table_depth is not None or settings:
        raise InputError("tables", "--tables-dir, --no-tables, --table-depth and --set only with --sampled")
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
    write_report(out_file, report)


def write_report(path: Path | None, text: str) -> None:
    """Write ``text`` to ``path`` (nothing when None), an unwritable file an input error."""
    if path is None:
        return
    try:
        path.write_text(text)
    except OSError as err:
        raise InputError("out", f"cannot write {path}: {err.strerror or err}") from None
    click.echo(f"written to {path}")


def sampled_models(name: str, tables_dir: Path | None, tables: bool, table_depth: int | None = None,
                   overrides: dict | None = None) -> tuple[Scenario, LevelKModels]:
    """(scenario, models) of the scenario with ``overrides``: on its region tables (``table_depth``
    steps) when asked and possible, else on the spot (as a campaign worker's
    :class:`chmpc.eval.episode.ModelCache` makes them)."""
    return ModelCache(tables=(tables_dir or default_cache_dir()) if tables else None, table_depth=table_depth,
                      overrides=overrides).get(name)


def sampled_command(names: Sequence[str], sampled: int, seed: int, terminal: bool, out_file: Path | None,
                    tables_dir: Path | None, tables: bool, table_depth: int | None = None,
                    overrides: dict | None = None, settings: Sequence[str] = ()) -> None:
    """``--sampled S``: the claims over S sampled starts per scenario, judging ``ch`` (and
    ``ch-terminal`` with ``terminal``), printed and written (markdown to ``out_file``, JSON
    beside it)."""
    if out_file is not None and out_file.suffix == ".json":
        raise InputError("out", f"{out_file}: the markdown report's file; the JSON goes beside it")
    with user_errors("sampled"):  # every scenario's config checked before anything runs
        loaded = [sampled_models(name, tables_dir, tables, table_depth, overrides) for name in names]
    began = time.perf_counter()
    results: list[SampledResult] = []
    with tqdm(total=sampled * len(names) * (2 if terminal else 1), desc="claims", unit="start") as bar:
        def done(run: SampledStart) -> None:
            bar.update(1)

        for scenario, models in loaded:
            with user_errors("sampled"):
                for judged_terminal in ((False, True) if terminal else (False,)):
                    results.append(run_sampled(scenario, sampled, seed, models, judged_terminal, on_start=done))
    report = sampled_markdown(results)
    if settings:  # the report says which game it judged
        report = f"With {', '.join(settings)} (every model, egos and humans alike).\n\n{report}"
    click.echo(report)
    parts = ", ".join(f"{r.scenario} {r.seconds:.1f} s" for r in results)
    click.echo(f"{sampled} starts per scenario in {time.perf_counter() - began:.1f} s ({parts})")
    write_report(out_file, report)
    if out_file is not None:
        write_report(out_file.with_suffix(".json"), sampled_json_text(results))
