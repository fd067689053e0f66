"""``chmpc crossing``: the crossing with several human cars: ``eval`` (a seeded campaign of egos
against mixes of human levels) and ``reproduce`` (the file's level mixes and their predicted
order)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click
from tqdm import tqdm

from chmpc.cli.common import main, prepare_out_dir, user_errors
from chmpc.engine.multi import PairwiseModels
from chmpc.scenarios.crossing import config_with_cars, load_crossing, make, mix_claims
from chmpc.studies.crossing import check_mix, crossing_spec, describe_run
from chmpc.studies.crossing_campaign import (
    CrossingCampaignSpec,
    run_records,
    write_campaign,
)


@main.group("crossing")
def crossing_group() -> None:
    """The crossing with several human cars (configs/crossing.toml)."""


@crossing_group.command("eval")
@click.option("--egos", required=True, metavar="LIST",
              help="Comma-separated egos: ch, oracle, levelk-1, levelk-2 (levelk-K), maximin, level0.")
@click.option("--humans", required=True, metavar="LIST",
              help="Human mixes: single levels together are one random mix (1,2: each car's level drawn "
                   "uniformly from {1, 2} per episode); levels joined by - are an explicit mix each "
                   "(1-2: car 1 level 1, car 2 level 2). idm may stand for a level: that car is the "
                   "intersection's IDM human, outside the model set (1-2-idm: car 3 IDM; idm: every car "
                   "IDM; 1,idm: each car level 1 or IDM). The oracle is refused with a mix that can hold "
                   "an IDM car.")
@click.option("--episodes", type=int, required=True, help="Episodes per (ego, mix) cell.")
@click.option("--cars", type=int, default=None, help="Human cars M (default: the file's).")
@click.option("--seed", type=int, default=0, show_default=True, help="The root of every episode seed.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("crossing-eval"), show_default=True,
              help="Directory for episodes.json, summary.md and summary.json.")
def eval_command(egos: str, humans: str, episodes: int, cars: int | None, seed: int, out: Path) -> None:
    """Run every ego against every human mix, EPISODES times each, from seeded starts
    (CrossingStarts); prints the summary (rates with Wilson 95% intervals)."""
    with user_errors("campaign"):
        spec = CrossingCampaignSpec(egos=tuple(egos.split(",")), humans=humans, episodes=episodes, cars=cars,
                                    seed=seed, out=out)
    prepare_out_dir(spec.out)
    began = time.perf_counter()
    total = spec.episodes * len(spec.egos) * len(spec.mixes)
    with tqdm(total=total, desc=f"crossing M={spec.config.n_humans}", unit="episode") as bar:
        records = run_records(spec, progress=lambda _: bar.update(1))
    seconds = time.perf_counter() - began
    files = write_campaign(spec, records)
    click.echo(files["summary_md"].read_text())
    click.echo(f"{len(records)} episodes in {seconds:.1f} s ({len(records) / seconds:.2f} episodes/s, serial)")
    for kind, path in files.items():
        click.echo(f"  {kind}: {path}")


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
def reproduce_command(out: Path, cars: int | None, seed: int, figures: bool, gifs: bool) -> None:
    """Run the file's level mixes (every assignment of levels 1 and 2 to the humans) from its
    start and say whether each predicted order holds, the ego safe throughout."""
    with user_errors("cars"):
        config = config_with_cars(load_crossing(), cars)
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

            row["figure"] = str(save_mix_figure(run, game.separation, out / f"mix-{mix}.png"))
        if gifs:
            from chmpc.viz.crossing import save_mix_gif

            row["gif"] = str(save_mix_gif(run, game.pair.road, game.pair.dt, out / f"mix-{mix}.gif"))
        rows.append(row)
    held = sum(r["holds"] for r in rows)
    head = f"crossing, M = {config.n_humans} humans, the file's start, seed {seed}: {held} of {len(rows)} mixes hold"
    (out / "summary.md").write_text("\n".join([f"## {head}", "", *lines, ""]))
    (out / "summary.json").write_text(json.dumps({"cars": config.n_humans, "seed": seed, "mixes": rows}, indent=2) + "\n")
    click.echo(head)


@crossing_group.command("robustness")
@click.option("--cars", type=int, default=None, help="Human cars M (default: the file's).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the humans' random actions.")
@click.option("--out", "out_file", type=click.Path(path_type=Path), default=None,
              help="Also write the table (markdown) to this file.")
@click.option("--applies/--no-applies", default=True, show_default=True,
              help="Also run the oracle ego on every mix: where each human's claim applies.")
def robustness_command(cars: int | None, seed: int, out_file: Path | None, applies: bool) -> None:
    """Every mix of levels 1 and 2 from a grid of starts around the file's (the ego 20/25/30 m
    before the crossing, the first human 2 m nearer, level or farther, the others 12 m apart,
    every car at 6 or 8 m/s): how often each predicted order holds, the ego safe."""
    from chmpc.studies.crossing_robustness import CrossingGrid, grid_markdown, run_crossing_grid

    with user_errors("cars"):
        config = config_with_cars(load_crossing(), cars)
    grid = CrossingGrid()
    total = grid.n_starts * 2 ** config.n_humans
    with tqdm(total=total, desc=f"crossing robustness M={config.n_humans}", unit="run") as bar:
        runs = run_crossing_grid(config, grid, seed, progress=lambda _: bar.update(1), applies=applies)
    table = grid_markdown(runs)
    click.echo(table)
    if out_file is not None:
        out_file.parent.mkdir(parents=True, exist_ok=True)
        out_file.write_text(f"## crossing, M = {config.n_humans}, seed {seed}\n\n{table}\n")
