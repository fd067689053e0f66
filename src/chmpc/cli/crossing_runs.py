"""The campaigns with several humans (the crossing, the stream) on the campaign backends (:mod:`chmpc.eval.backends`), each worker's
models reading the crossing's pair region tables (:mod:`chmpc.eval.pair_region`).

The campaign itself (the seeds, the episodes, the records) is
:mod:`chmpc.studies.crossing_campaign`'s; this module only spreads its episodes over processes
(or Ray actors) and gives each worker one set of :class:`~chmpc.engine.multi.PairwiseModels`, on
the tables when asked. The models are an exact memo, so the records are those of
:func:`~chmpc.studies.crossing_campaign.run_records` in one process without tables, row for
row but for the decision times (tested), and they are returned in its order whatever order the
batches finish in. It lives with the CLI because it joins two layers that may not import each
other (studies and eval).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from chmpc.core.errors import ConfigError
from chmpc.core.seeds import episode_seeds
from chmpc.core.validation import is_int
from chmpc.engine.multi import PairwiseModels, decide_pairwise, prior_beliefs
from chmpc.eval.backends import Batch, EpisodeTask, Runner, run_batches
from chmpc.eval.pair_region import PAIR_REGION_DEPTH, build_pair_regions, pair_region_models
from chmpc.studies.crossing import definition_of
from chmpc.studies.crossing_campaign import CrossingCampaignSpec, CrossingRecord, run_episode


class CrossingWorker:
    """What one worker keeps from batch to batch: the campaign's file and mixes, its models (on
    the pair region tables in ``tables`` when given, D = ``depth``), and the wider-K models
    of the fixed-level egos; the compiled kernels are loaded in a throwaway decision here, not
    in the first timed one."""

    def __init__(self, spec: CrossingCampaignSpec, tables: Path | None, depth: int) -> None:
        self.spec = spec
        self.mixes = {m.name: m for m in spec.mixes}
        scenario = definition_of(spec.config)
        game, x = scenario.make(spec.config)
        models_spec = scenario.spec(spec.config)
        self.models = (PairwiseModels(game, models_spec) if tables is None else
                       pair_region_models(game, models_spec, scenario.starts, tables, depth, name=scenario.name))
        decide_pairwise(PairwiseModels(game, models_spec), x, prior_beliefs(models_spec.priors))
        self.wider: dict[tuple[int, ...], PairwiseModels] = {}

    def record(self, ego: str, mix: str, episode: int, seed: int) -> CrossingRecord:
        return run_episode(self.spec.config, self.models, ego, self.mixes[mix], episode, seed, self.wider)


def crossing_record(scenario: str, ego: str, human: str, episode: int, seed: int,
                    cache: CrossingWorker) -> CrossingRecord:
    """A :data:`~chmpc.eval.backends.RecordFn`: the episode of cell (ego, mix ``human``)."""
    return cache.record(ego, human, episode, seed)


def no_rows(row: dict[str, str]) -> CrossingRecord:
    """The runner's CSV reader: crossing records are kept as json (``episodes.json``), not rows."""
    raise NotImplementedError("crossing records are read with studies.crossing_campaign.read_records")


def campaign_tasks(spec: CrossingCampaignSpec) -> list[EpisodeTask]:
    """Every episode of every cell, in :func:`~chmpc.studies.crossing_campaign.run_records`'
    order (episode by episode, then ego, then mix)."""
    return [EpisodeTask(ego, mix.name, i, int(seed))
            for i, seed in enumerate(episode_seeds(spec.seed, spec.episodes))
            for ego in spec.egos for mix in spec.mixes]


def check_run_options(workers: int, batch_size: int, depth: int) -> None:
    """ConfigError naming the first bad one of ``workers`` (>= 1), ``batch_size`` (>= 1) and the
    tables' ``depth`` (>= 0)."""
    for field, value, low in (("workers", workers, 1), ("batch-size", batch_size, 1), ("table-depth", depth, 0)):
        if not is_int(value) or value < low:
            raise ConfigError(field, f"must be an integer >= {low}, got {value!r}")


def ensure_tables(spec: CrossingCampaignSpec, tables: Path, depth: int = PAIR_REGION_DEPTH,
                  progress: bool = False) -> None:
    """The campaign's pair region tables, built here (once, before any worker opens them)."""
    scenario = definition_of(spec.config)
    game, _ = scenario.make(spec.config)
    build_pair_regions(game, scenario.spec(spec.config), scenario.starts, tables, depth, name=scenario.name,
                       progress=progress)


def run_campaign_records(spec: CrossingCampaignSpec, workers: int = 1, backend: str = "process",
                         tables: Path | None = None, depth: int = PAIR_REGION_DEPTH, batch_size: int = 25,
                         progress: Callable[[Sequence[CrossingRecord]], None] | None = None,
                         done: Mapping[tuple[str, str, int], CrossingRecord] | None = None
                         ) -> tuple[CrossingRecord, ...]:
    """The campaign's records on ``workers`` workers of ``backend`` (one process: serial), in
    :func:`campaign_tasks` order; the tasks in ``done`` (records of an earlier run, by (ego,
    mix, episode)) are not run again; ``progress(records)`` after each batch."""
    done = dict(done or {})
    tasks = campaign_tasks(spec)
    todo = [t for t in tasks if t.key not in done]
    if tables is not None and todo:
        ensure_tables(spec, tables, depth)
    batches = [Batch(spec.scenario, tuple(todo[i: i + batch_size])) for i in range(0, len(todo), max(1, batch_size))]
    runner = Runner(record=crossing_record, new_cache=functools.partial(CrossingWorker, spec, tables, depth),
                    from_row=no_rows)
    for records in run_batches(backend, workers, batches, runner):
        done.update({r.key: r for r in records})
        if progress is not None:
            progress(records)
    return tuple(done[t.key] for t in tasks)


__all__ = ("CrossingWorker", "campaign_tasks", "check_run_options", "crossing_record", "ensure_tables", "run_campaign_records")
