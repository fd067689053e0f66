"""``chmpc stream``: the merge into a stream of human cars: ``eval`` (a seeded campaign of egos
against mixes of human levels, the crossing's campaign on the stream), ``robustness`` (the mixes
over a grid of starts) and ``reproduce`` (the file's level mixes and their predicted gap)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from chmpc.cli.common import main, prepare_out_dir, user_errors
from chmpc.cli.crossing import campaign_options, grid_options, run_campaign_command, run_grid_command
from chmpc.engine.multi import PairwiseModels
from chmpc.scenarios.stream import load_stream, make, mix_claims, stream_spec
from chmpc.studies.crossing import check_mix
from chmpc.studies.crossing_campaign import CrossingCampaignSpec


@main.group("stream")
def stream_group() -> None:
    """The merge into a stream of human cars (configs/stream.toml)."""


@stream_group.command("eval")
@campaign_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("stream-eval"), show_default=True,
              help="Directory for episodes.json, summary.md and summary.json.")
@click.option("--tables/--no-tables", default=False, show_default=True,
              help="Read the pair games' models from the stream's pair region tables (built on first use, "
                   "cached on disk, shared by the workers; the merging pairs' lattice is large: with "
                   "--table-depth 6 about 70 s and 2.9 GB to build, 392 MB on disk); the records are the "
                   "same either way.")
def eval_command(egos: str, humans: str, episodes: int, cars: int | None, seed: int, out: Path, workers: int,
                 backend: str, batch_size: int, tables: bool, tables_dir: Path | None, table_depth: int) -> None:
    """Run every ego against every human mix (levels only), EPISODES times each, from seeded
    starts (StreamStarts); prints the summary (rates with Wilson 95% intervals)."""
    with user_errors("campaign"):
        spec = CrossingCampaignSpec(egos=tuple(egos.split(",")), humans=humans, episodes=episodes, cars=cars,
                                    seed=seed, out=out, scenario="stream")
    run_campaign_command(spec, workers, backend, batch_size, tables, tables_dir, table_depth)


@stream_group.command("robustness")
@grid_options
def robustness_command(cars: int | None, seed: int, out_file: Path | None, applies: bool) -> None:
    """Every mix of levels 1 and 2 from a grid of starts around the file's (the first human 4 m
    behind, alongside or 4 m ahead of the ego, the others 12 m apart, every car at 6, 8 or
    10 m/s): how often each predicted gap holds, the ego safe, merged inside the section."""
    from chmpc.scenarios.stream import config_with_cars
    from chmpc.studies.crossing_robustness import StreamGrid

    with user_errors("cars"):
        config = config_with_cars(load_stream(), cars)
    run_grid_command(config, StreamGrid(), seed, out_file, applies, f"stream, M = {config.n_humans}, seed {seed}")


@stream_group.command("reproduce")
@click.option("--config", "config_file", type=click.Path(path_type=Path), default=None,
              help="A stream file (default: the packaged configs/stream.toml).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("stream-reproduce"), show_default=True,
              help="Directory for summary.md, summary.json and the figures.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the humans' random actions.")
@click.option("--figures/--no-figures", default=True, show_default=True,
              help="A figure per mix: every car's x and one belief curve per human.")
@click.option("--gifs/--no-gifs", default=True, show_default=True,
              help="A GIF per mix: every car on the road, one colour each.")
def reproduce_command(config_file: Path | None, out: Path, seed: int, figures: bool, gifs: bool) -> None:
    """Run the file's level mixes (every assignment of levels 1 and 2 to the humans) from its
    start and say whether each predicted gap holds: merged inside the section, ahead of or
    behind each human as the paper's logic has it, the ego safe throughout."""
    with user_errors("config"):
        config = load_stream(config_file)
    prepare_out_dir(out)
    game, _ = make(config)
    models = PairwiseModels(game, stream_spec(config))
    rows, lines = [], []
    for claim in mix_claims(config):
        holds, run = check_mix(config, claim, seed, models)
        o = run.outcome
        mix = "-".join(str(k) for k in claim.levels)
        gap = ", ".join(f"human {j}: {'ahead' if a else 'behind' if a is not None else 'not merged'}"
                        for j, a in enumerate(o.ahead, start=1))
        where = "not merged" if o.merge_step is None else (f"merged at step {o.merge_step}, x = {o.x_change:.1f} m "
                                                           f"({'inside' if o.inside_section else 'OUTSIDE'} the section)")
        line = (f"mix {mix}: {'holds' if holds else 'DOES NOT HOLD'}: {where}; {gap}; "
                f"{'ego safe' if o.safe else 'EGO SAFE SET VIOLATED'}; {o.n_human_collisions} human-human violations")
        click.echo(line)
        lines.append(f"- {line}")
        row = {"levels": list(claim.levels), "predicted_ahead": list(claim.ahead), "ahead": list(o.ahead),
               "merge_step": o.merge_step, "x_change": o.x_change, "inside_section": o.inside_section,
               "safe": o.safe, "holds": holds, "human_collisions": o.n_human_collisions, "steps": len(run.actions)}
        if figures:
            from chmpc.viz.stream import save_stream_figure

            section = (game.pair.road.section.x_start, game.pair.road.section.x_end)
            row["figure"] = str(save_stream_figure(run, section, game.pair.highway.lane_width, out / f"mix-{mix}.png"))
        if gifs:
            from chmpc.viz.stream import save_stream_gif

            row["gif"] = str(save_stream_gif(run, game.pair.road, game.pair.dt, game.pair.lane_change_at,
                                             out / f"mix-{mix}.gif"))
        rows.append(row)
    held = sum(r["holds"] for r in rows)
    head = f"stream, M = {config.n_humans} humans, the file's start, seed {seed}: {held} of {len(rows)} mixes hold"
    (out / "summary.md").write_text("\n".join([f"## {head}", "", *lines, ""]))
    (out / "summary.json").write_text(json.dumps({"cars": config.n_humans, "seed": seed, "mixes": rows}, indent=2) + "\n")
    click.echo(head)
