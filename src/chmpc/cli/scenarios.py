"""``chmpc reproduce`` and ``chmpc run``: the paper's traffic scenarios (Section V) to files."""

from __future__ import annotations

from pathlib import Path

import click
from tqdm import tqdm

from chmpc.cli.common import InputError, main, user_errors
from chmpc.engine.tables import default_cache_dir
from chmpc.scenarios import PAPER_SCENARIOS, get_definition, load_scenario, scenario_names
from chmpc.studies.reproduce import CaseResult, reproduce, run_case, summary_markdown


def _print_case(result: CaseResult, files: dict[str, Path] | None = None) -> None:
    mark = "holds" if result.holds else "DOES NOT HOLD"
    ident = "never" if result.identified_at is None else f"step {result.identified_at}"
    definition = get_definition(result.scenario)
    tqdm.write(f"{result.scenario:>12} vs level-{result.human_level}: {definition.describe(result.outcome)}"
               f" [paper: {definition.expected(result.human_level)}: {mark}];"
               f" belief > 0.9 at {ident}; median decision {result.median_decision_ms:.1f} ms")
    for kind, path in (files or {}).items():
        tqdm.write(f"{'':>14}{kind}: {path}")


@main.command("reproduce")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("reproduce-out"), show_default=True, help="Directory for all files.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the humans' random actions.")
@click.option("--tables", is_flag=True,
              help="Use offline tables of the level-k models (built once into --cache-dir, "
                   "about 40 s; later runs load them): same decisions, milliseconds each.")
@click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Where the tables live (default: $XDG_CACHE_HOME/chmpc).")
def reproduce_command(out_dir: Path, seed: int, tables: bool, cache_dir: Path | None) -> None:
    """Reproduce Section V: three scenarios x level-1 / level-2 humans.

    Writes, per case, a trace (JSON), a figure like the paper's, a belief plot and a GIF,
    and summary.md with the six outcomes.
    """
    from chmpc.viz.report import write_case, write_comparison
    from chmpc.viz.roads import drawer_for

    cache = (cache_dir or default_cache_dir()) if tables else None
    names = PAPER_SCENARIOS
    with user_errors("scenario"):
        drawers = {name: drawer_for(load_scenario(name)) for name in names}
    total = sum(len(get_definition(name).levels) for name in names)
    with tqdm(total=total, desc="reproduce", unit="case") as bar:
        def done(result: CaseResult) -> None:
            write_case(result, drawers[result.scenario], out_dir)
            _print_case(result)
            bar.update(1)

        results = reproduce(names, seed=seed, on_case=done, cache_dir=cache)
    for name in names:
        write_comparison([r for r in results if r.scenario == name], drawers[name], out_dir / f"{name}-figure.png")
    (out_dir / "summary.md").write_text(summary_markdown(results))
    click.echo(summary_markdown(results))
    click.echo(f"files in {out_dir}/ (summary.md, <scenario>-level<k>.json / -scene.png / -belief.png / .gif)")
    if not all(r.holds for r in results):
        click.echo("note: not every outcome matched the paper's (see the table)", err=True)


@main.command("run")
@click.argument("scenario")
@click.option("--human-level", type=click.IntRange(min=0), required=True, metavar="K",
              help="The human's true level (any k >= 0; the ego's K comes from the config).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A scenario TOML file (default: the packaged one).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("run-out"), show_default=True)
def run_command(scenario: str, human_level: int, seed: int, config_file: Path | None, out_dir: Path) -> None:
    """Run one scenario against a level-K human and write its trace, figures and GIF.

    SCENARIO is a registered scenario (the paper's: intersection, overtaking, merging)."""
    from chmpc.viz.report import write_case
    from chmpc.viz.roads import drawer_for

    with user_errors("scenario"):
        get_definition(scenario)
    with user_errors("config"):
        sc = load_scenario(config_file if config_file is not None else scenario)
    if sc.name != scenario:
        raise InputError("config", f"{config_file} is a {sc.name!r} scenario, not {scenario!r}")
    with user_errors("scenario"):
        drawer = drawer_for(sc)
    with tqdm(total=1, desc=f"{scenario} vs level-{human_level}", unit="case") as bar:
        result = run_case(sc, human_level, seed)
        files = write_case(result, drawer, out_dir)
        bar.update(1)
    if human_level in sc.definition.claims:
        _print_case(result, files)
    else:
        click.echo(f"{scenario} vs level-{human_level}: {sc.definition.describe(result.outcome)}")
        for kind, path in files.items():
            click.echo(f"  {kind}: {path}")
