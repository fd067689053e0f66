"""Where a campaign's episodes run: in this process, in a local process pool, or on Ray.

The unit of work is a :class:`Batch`: many episodes (20-50 by default) of one scenario, run
one after the other by :func:`run_batch` with a model cache made for that batch. Workers hold
no state between batches and read no globals, so a batch's records depend only on the batch:
any backend with any worker count gives the same records (in another order).

- ``workers == 1`` with the ``process`` backend: every batch in this process, one cache for all
  (:func:`serial_batches`);
- ``process``: a :class:`concurrent.futures.ProcessPoolExecutor` with ``workers`` processes
  started by ``spawn`` (:func:`process_batches`), so it is safe on every platform and with
  threads in the parent;
- ``ray``: remote tasks on a Ray cluster (:func:`ray_batches`); ``ray`` is imported only
  here. When Ray is not initialized yet, this starts a local instance with ``workers`` CPUs,
  or connects to the cluster named by ``RAY_ADDRESS`` when that is set, and shuts down what it
  started. At most ``2 * workers`` batches are in flight; results are collected with
  ``ray.wait`` as they finish.

Each backend is a generator of finished batches (lists of records) in completion order.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from chmpc.errors import ConfigError

#: The backends, the default first.
BACKENDS = ("process", "ray")

#: ``record(scenario, ego, human, episode, seed, cache) -> record``, pure in its arguments.
RecordFn = Callable[[str, str, str, int, int, Any], Any]


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run: the cell (ego, human), the episode index and its seed."""

    ego: str
    human: str
    episode: int
    seed: int

    def __post_init__(self) -> None:
        if self.episode < 0 or self.seed < 0:
            raise ConfigError("task", f"episode and seed must be >= 0, got {self.episode}, {self.seed}")

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.ego, self.human, self.episode)


@dataclass(frozen=True)
class Batch:
    """Episodes of one scenario run together by one worker."""

    scenario: str
    tasks: tuple[EpisodeTask, ...]

    def __post_init__(self) -> None:
        if not self.tasks:
            raise ConfigError("batch", "must hold at least one episode")

    def __len__(self) -> int:
        return len(self.tasks)


@dataclass(frozen=True)
class Runner:
    """How an episode becomes a record, and how a record is read back from a CSV row.

    ``record`` is called as ``record(scenario, ego, human, episode, seed, cache)`` with a cache
    from ``new_cache()``; ``from_row`` parses a row that ``record(...).to_row()`` wrote. All
    three must be top-level (picklable) callables for the process and Ray backends.
    """

    record: RecordFn
    new_cache: Callable[[], Any]
    from_row: Callable[[dict[str, str]], Any]


def default_runner() -> Runner:
    """The real episodes of :mod:`chmpc.eval.episode`."""
    from chmpc.eval.episode import EpisodeRecord, ModelCache, run_record

    return Runner(record=run_record, new_cache=ModelCache, from_row=EpisodeRecord.from_row)


def run_batch(batch: Batch, runner: Runner, cache: Any = None) -> list[Any]:
    """The records of a batch's episodes, in order (a new cache unless one is given)."""
    cache = runner.new_cache() if cache is None else cache
    return [runner.record(batch.scenario, t.ego, t.human, t.episode, t.seed, cache) for t in batch.tasks]


# -- the backends --------------------------------------------------------------------------
def serial_batches(batches: Sequence[Batch], runner: Runner) -> Iterator[list[Any]]:
    """Every batch in this process, in order, sharing one cache (the one worker's)."""
    if not batches:
        return
    cache = runner.new_cache()
    for batch in batches:
        yield run_batch(batch, runner, cache)


def process_batches(batches: Sequence[Batch], runner: Runner, workers: int) -> Iterator[list[Any]]:
    """The batches on a spawn-started process pool of ``workers`` processes, as they finish."""
    if not batches:
        return
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(batches)), mp_context=context)
    try:
        pending: set[Future[list[Any]]] = {pool.submit(run_batch, b, runner) for b in batches}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def ray_batches(batches: Sequence[Batch], runner: Runner, workers: int) -> Iterator[list[Any]]:
    """The batches as Ray tasks, at most ``2 * workers`` in flight, collected with ``ray.wait``."""
    if not batches:
        return
    ray = import_ray()
    started = start_ray(ray, workers)
    try:
        remote = ray.remote(num_cpus=1)(run_batch)
        queue, in_flight = list(reversed(batches)), []
        while queue or in_flight:
            while queue and len(in_flight) < 2 * workers:
                in_flight.append(remote.remote(queue.pop(), runner))
            ready, in_flight = ray.wait(in_flight, num_returns=1)
            yield from ray.get(ready)
    finally:
        if started:
            ray.shutdown()


def import_ray() -> Any:
    """The ``ray`` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", "ray is not installed; install it with: pip install 'chmpc[ray]'") from None
    return ray


def start_ray(ray: Any, workers: int) -> bool:
    """Initialize Ray unless it is: the cluster at RAY_ADDRESS, else a local one. True if started here."""
    if ray.is_initialized():
        return False
    if os.environ.get("RAY_ADDRESS"):
        ray.init(include_dashboard=False)
    else:
        ray.init(num_cpus=workers, include_dashboard=False)
    return True


def run_batches(backend: str, workers: int, batches: Sequence[Batch], runner: Runner) -> Iterator[list[Any]]:
    """The finished batches on ``backend`` with ``workers`` workers (serial for one process)."""
    if backend not in BACKENDS:
        raise ConfigError("backend", f"must be one of {list(BACKENDS)}, got {backend!r}")
    if workers < 1:
        raise ConfigError("workers", f"must be >= 1, got {workers}")
    if backend == "ray":
        return ray_batches(batches, runner, workers)
    if workers == 1:
        return serial_batches(batches, runner)
    return process_batches(batches, runner, workers)
