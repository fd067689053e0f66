"""``chmpc crossing``: the crossing with several human cars: ``eval`` (a seeded campaign of egos
against mixes of human levels) and ``reproduce`` (the file's level mixes and their predicted
order)."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click
from tqdm import tqdm

from chmpc.cli.common import main, prepare_out_dir, user_errors
from chmpc.cli.crossing_runs import check_run_options, ensure_tables, run_campaign_records
from chmpc.engine.multi import PairwiseModels
from chmpc.engine.tables import default_cache_dir
from chmpc.eval.backends import BACKENDS
from chmpc.eval.pair_region import PAIR_REGION_DEPTH
from chmpc.scenarios.crossing import ROADS, crossing_config, describe_roads, make, mix_claims, parse_roads
from chmpc.studies.crossing import check_mix, crossing_spec, describe_run
from chmpc.studies.crossing_campaign import (
    CrossingCampaignSpec,
    CrossingRecord,
    append_records,
    resume_records,
    write_campaign,
)


@main.group("crossing")
def crossing_group() -> None:
    """The crossing with several human cars (configs/crossing.toml)."""


def roads_option(command):  # noqa: ANN001, ANN201
    """The --roads option of every crossing command."""
    return click.option("--roads", default=None, metavar="LIST",
                        help=f"Each human car's approach, comma-separated, one per car (among {', '.join(ROADS)}: "
                             "south drives north, north drives south in the opposite lane; e.g. south,north for "
                             "a four-way crossing); each approach's first car as far before its conflict point as the "
                             "file's first car, the next 12 m behind (default: the file's cars, all from the south).")(command)


def campaign_options(command):  # noqa: ANN001, ANN201
    """The options every campaign command with several humans takes (``crossing eval``,
    ``stream eval``), beside its own."""
    options = [
        click.option("--egos", required=True, metavar="LIST",
                     help="Comma-separated egos: ch, oracle, levelk-1, levelk-2 (levelk-K), maximin, level0, "
                          "ch-terminal, oracle-terminal (ch, oracle with the terminal set)."),
        click.option("--humans", required=True, metavar="LIST",
                     help="Human mixes: single levels together are one random mix (1,2: each car's level drawn "
                          "uniformly from {1, 2} per episode); levels joined by - are an explicit mix each "
                          "(1-2: car 1 level 1, car 2 level 2). At the crossing idm may stand for a level: that "
                          "car is the intersection's IDM human, outside the model set (1-2-idm: car 3 IDM; idm: "
                          "every car IDM; 1,idm: each car level 1 or IDM). The oracle is refused with a mix that "
                          "can hold an IDM car."),
        click.option("--episodes", type=int, required=True, help="Episodes per (ego, mix) cell."),
        click.option("--cars", type=int, default=None, help="Human cars M (default: the file's)."),
        click.option("--seed", type=int, default=0, show_default=True, help="The root of every episode seed."),
        click.option("--workers", type=int, default=1, show_default=True,
                     help="Parallel workers (1: serial, in this process)."),
        click.option("--backend", type=click.Choice(BACKENDS), default=BACKENDS[0], show_default=True,
                     help="A local process pool, or a Ray cluster (pip install 'chmpc[ray]')."),
        click.option("--batch-size", type=int, default=25, show_default=True,
                     help="Episodes per task of a worker."),
        click.option("--tables-dir", type=click.Path(path_type=Path), default=None,
                     help="The tables' cache directory (default: $XDG_CACHE_HOME/chmpc)."),
        click.option("--table-depth", type=int, default=PAIR_REGION_DEPTH, show_default=True,
                     help="Episode steps the tables cover; later steps are computed on the spot."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def run_campaign_command(spec: CrossingCampaignSpec, workers: int, backend: str, batch_size: int,
                         tables: bool, tables_dir: Path | None, table_depth: int) -> None:
    """A campaign command's body: resume, build the tables, run, write and print the summary."""
    with user_errors("campaign"):
        check_run_options(workers, batch_size, table_depth)
    prepare_out_dir(spec.out)
    with user_errors("campaign"):
        done = resume_records(spec)
    cache = (tables_dir or default_cache_dir()) if tables else None
    total = spec.episodes * len(spec.egos) * len(spec.mixes)
    if cache is not None and len(done) < total:
        with user_errors("tables"):
            ensure_tables(spec, cache, table_depth, progress=True)
    began = time.perf_counter()

    def finished(records: Sequence[CrossingRecord]) -> None:
        append_records(spec, records)
        bar.update(len(records))

    with tqdm(total=total, initial=len(done), desc=f"{spec.scenario} M={spec.config.n_humans}", unit="episode") as bar, \
            user_errors("campaign"):
        records = run_campaign_records(spec, workers, backend, cache, table_depth, batch_size, finished, done)
    seconds = time.perf_counter() - began
    files = write_campaign(spec, records)
    click.echo(files["summary_md"].read_text())
    ran = len(records) - len(done)
    how = "serial" if workers == 1 else f"{workers} workers, {backend}"
    rate = f" ({ran / seconds:.2f} episodes/s)" if ran and seconds > 0 else ""
    click.echo(f"{ran} episodes run in {seconds:.1f} s{rate} ({how}"
               f"{', tables D = ' + str(table_depth) if cache is not None else ', no tables'}); "
               f"{len(done)} already in {spec.out}")
    for kind, path in files.items():
        click.echo(f"  {kind}: {path}")


@crossing_group.command("eval")
@campaign_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("crossing-eval"), show_default=True,
              help="Directory for episodes.json, summary.md and summary.json.")
@click.option("--tables/--no-tables", default=True, show_default=True,
              help="Read the pair games' models from the crossing's pair region tables (built on first use, "
                   "cached on disk, shared by the workers); the records are the same either way.")
@roads_option
def eval_command(egos: str, humans: str, episodes: int, cars: int | None, seed: int, out: Path, workers: int,
                 backend: str, batch_size: int, tables: bool, tables_dir: Path | None, table_depth: int,
                 roads: str | None) -> None:
    """Run every ego against every human mix, EPISODES times each, from seeded starts
    (CrossingStarts); prints the summary (rates with Wilson 95% intervals)."""
    with user_errors("campaign"):
        spec = CrossingCampaignSpec(egos=tuple(egos.split(",")), humans=humans, episodes=episodes, cars=cars,
                                    seed=seed, out=out, roads=parse_roads(roads))
    run_campaign_command(spec, workers, backend, batch_size, tables, tables_dir, table_depth)


@crossing_group.command("reproduce")
@click.option("--out", type=click.Path(path_type=Path), default=Path("crossing-reproduce"), show_default=True,
              help="Directory for summary.md, summary.json and the figures.")
@click.option("--cars", type=int, default=None, help="Human cars M (default: the file's).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the humans' random actions.")
@click.option("--figures/--no-figures", default=True, show_default=True,
              help="A figure per mix: the cars' paths and one belief curve per human.")
@click.option("--gifs/--no-gifs", default=True, show_default=True,
              help="A GIF per mix: every car on the road, one colour each.")
@roads_option
def reproduce_command(out: Path, cars: int | None, seed: int, figures: bool, gifs: bool, roads: str | None) -> None:
    """Run the file's level mixes (every assignment of levels 1 and 2 to the humans) from its
    start and say whether each predicted order holds, the ego safe throughout."""
    with user_errors("cars"):
        config = crossing_config(cars, parse_roads(roads))
    prepare_out_dir(out)
    game, _ = make(config)
    models = PairwiseModels(game, crossing_spec(config))
    rows, lines = [], []
    for claim in mix_claims(config):
        holds, run = check_mix(config, claim, seed, models)
        mix = "-".join(str(k) for k in claim.levels)
        line = f"mix {mix}: {'holds' if holds else 'DOES NOT HOLD'}: {describe_run(game, run)}"
        click.echo(line)
        lines.append(f"- {line}")
        row = {"levels": list(claim.levels), "predicted_ego_first": list(claim.ego_first),
               "ego_first": list(run.outcome.ego_first), "safe": run.outcome.safe, "holds": holds,
               "human_collisions": run.outcome.n_human_collisions, "steps": len(run.actions)}
        if figures:
            from chmpc.viz.crossing import save_mix_figure

            row["figure"] = str(save_mix_figure(run, game.separation, out / f"mix-{mix}.png", roads=game.roads))
        if gifs:
            from chmpc.viz.crossing import save_mix_gif

            row["gif"] = str(save_mix_gif(run, game.pair.road, game.pair.dt, out / f"mix-{mix}.gif", roads=game.roads))
        rows.append(row)
    held = sum(r["holds"] for r in rows)
    head = (f"crossing, M = {config.n_humans} humans{describe_roads(game.roads)}, the file's start, seed {seed}: "
            f"{held} of {len(rows)} mixes hold")
    (out / "summary.md").write_text("\n".join([f"## {head}", "", *lines, ""]))
    (out / "summary.json").write_text(json.dumps({"cars": config.n_humans, "roads": list(game.roads), "seed": seed, "mixes": rows}, indent=2) + "\n")
    click.echo(head)


def grid_options(command):  # noqa: ANN001, ANN201
    """The options every robustness command with several humans takes (``crossing robustness``,
    ``stream robustness``)."""
    options = [
        click.option("--cars", type=int, default=None, help="Human cars M (default: the file's)."),
        click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
                     help="Seed of the humans' random actions."),
        click.option("--out", "out_file", type=click.Path(path_type=Path), default=None,
                     help="Also write the table (markdown) to this file."),
        click.option("--applies/--no-applies", default=True, show_default=True,
                     help="Also run the oracle ego on every mix: where each human's claim applies."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


@crossing_group.command("robustness")
@grid_options
@roads_option
def robustness_command(cars: int | None, seed: int, out_file: Path | None, applies: bool, roads: str | None) -> None:
    """Every mix of levels 1 and 2 from a grid of starts around the file's (the ego 20/25/30 m
    before the crossing, the first human 2 m nearer, level or farther, the others 12 m apart,
    every car at 6 or 8 m/s): how often each predicted order holds, the ego safe."""
    from chmpc.studies.crossing_robustness import CrossingGrid

    with user_errors("cars"):
        config = crossing_config(cars, parse_roads(roads))
    run_grid_command(config, CrossingGrid(), seed, out_file, applies,
                     f"crossing, M = {config.n_humans}{describe_roads(config.initial.roads)}, seed {seed}")


def run_grid_command(config: Any, grid: Any, seed: int, out_file: Path | None, applies: bool, heading: str) -> None:
    """A robustness command's body: every mix from every start of ``grid``, with a progress bar;
    prints the table and writes it under ``heading`` to ``out_file`` when given."""
    from chmpc.studies.crossing_robustness import grid_markdown, run_crossing_grid

    total = grid.n_starts * 2 ** config.n_humans
    with tqdm(total=total, desc=f"{config.NAME} robustness M={config.n_humans}", unit="run") as bar, \
            user_errors("start"):
        runs = run_crossing_grid(config, grid, seed, progress=lambda _: bar.update(1), applies=applies)
    table = grid_markdown(runs)
    click.echo(table)
    if out_file is not None:
        out_file.parent.mkdir(parents=True, exist_ok=True)
        out_file.write_text(f"## {heading}\n\n{table}\n")
