"""The campaign backends: batches, serial and process-pool runs, and Ray on a local instance."""

from __future__ import annotations

import importlib.util
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from chmpc.core.errors import ConfigError
from chmpc.eval.backends import (Batch, EpisodeTask, Runner, default_runner, process_batches, run_batch,
                                 run_batches, serial_batches)
from chmpc.eval.campaign import CampaignSpec, make_batches, run_campaign

HAVE_RAY = importlib.util.find_spec("ray") is not None


# -- a stand-in for chmpc.eval.episode: a pure record of its arguments ------------------------
@dataclass(frozen=True)
class StubRecord:
    """The fields of an EpisodeRecord, with its CSV round trip."""

    scenario: str
    ego: str
    human: str
    episode: int
    seed: int
    steps: int
    collision: bool
    violation_rate: float
    success: bool
    time_to_complete: int | None
    cumulative_reward: float
    identify_step: int | None
    infeasible_decisions: int
    masked_actions: int
    decision_times_ms: tuple[float, ...]

    def to_row(self) -> dict[str, Any]:
        row = {k: getattr(self, k) for k in self.__dataclass_fields__}
        row["decision_times_ms"] = json.dumps(list(self.decision_times_ms))
        for k in ("time_to_complete", "identify_step"):
            row[k] = "" if row[k] is None else row[k]
        return row

    @classmethod
    def from_row(cls, row: dict[str, str]) -> StubRecord:
        def opt(v: str) -> int | None:
            return None if v == "" else int(v)

        return cls(row["scenario"], row["ego"], row["human"], int(row["episode"]), int(row["seed"]),
                   int(row["steps"]), row["collision"] == "True", float(row["violation_rate"]),
                   row["success"] == "True", opt(row["time_to_complete"]), float(row["cumulative_reward"]),
                   opt(row["identify_step"]), int(row["infeasible_decisions"]), int(row["masked_actions"]),
                   tuple(json.loads(row["decision_times_ms"])))


class StubCache:
    """Counts the episodes it served (a cache of one worker or batch)."""

    def __init__(self) -> None:
        self.served = 0


def stub_record(scenario: str, ego: str, human: str, episode: int, seed: int, cache: StubCache) -> StubRecord:
    """Outcomes drawn from the seed and the cell's names only; decision times from the clock."""
    cache.served += 1
    rng = np.random.default_rng([seed, len(ego), len(human), sum(map(ord, ego + human))])
    steps = int(rng.integers(4, 12))
    success = bool(rng.random() < 0.7)
    return StubRecord(scenario, ego, human, episode, seed, steps, bool(rng.random() < 0.1),
                      float(rng.integers(0, steps + 1)) / steps, success,
                      int(rng.integers(1, steps + 1)) if success else None, float(rng.normal(10.0, 3.0)),
                      int(rng.integers(0, steps)) if rng.random() < 0.6 else None,
                      int(rng.integers(0, steps + 1)) if rng.random() < 0.3 else 0, 0,
                      tuple(1000.0 * (time.perf_counter() % 1e-3) for _ in range(steps)))


STUB = Runner(record=stub_record, new_cache=StubCache, from_row=StubRecord.from_row)


def tasks(n: int) -> tuple[EpisodeTask, ...]:
    return tuple(EpisodeTask(ego, human, i, 1000 + i) for ego in ("a", "b") for human in ("1", "2")
                 for i in range(n))


def outcome(record: Any) -> tuple:
    """A record's fields without the decision times (which are measured, not drawn)."""
    row = record.to_row()
    row.pop("decision_times_ms")
    return tuple(sorted((k, str(v)) for k, v in row.items()))


# -- batches -------------------------------------------------------------------------------
def test_batches_cover_the_tasks_in_order() -> None:
    work = tasks(5)
    batches = make_batches("intersection", work, 6)
    assert [len(b) for b in batches] == [6, 6, 6, 2]
    assert tuple(t for b in batches for t in b.tasks) == work
    with pytest.raises(ConfigError):
        Batch("intersection", ())
    with pytest.raises(ConfigError):
        EpisodeTask("a", "1", -1, 0)


def test_a_batch_runs_its_episodes_in_order_with_one_cache() -> None:
    cache = StubCache()
    batch = Batch("intersection", tasks(2))
    records = run_batch(batch, STUB, cache)
    assert [(r.ego, r.human, r.episode, r.seed) for r in records] == [(t.ego, t.human, t.episode, t.seed)
                                                                      for t in batch.tasks]
    assert cache.served == len(batch)


def test_serial_and_process_pool_give_the_same_records() -> None:
    batches = make_batches("intersection", tasks(6), 5)
    serial = [r for b in serial_batches(batches, STUB) for r in b]
    pooled = [r for b in process_batches(batches, STUB, 2) for r in b]
    assert len(serial) == len(pooled) == 24
    assert sorted(map(outcome, serial)) == sorted(map(outcome, pooled))


def test_run_batches_picks_the_backend_and_checks_its_arguments() -> None:
    batches = make_batches("intersection", tasks(1), 2)
    assert sum(len(b) for b in run_batches("process", 1, batches, STUB)) == 4
    with pytest.raises(ConfigError, match="backend"):
        run_batches("dask", 2, batches, STUB)
    with pytest.raises(ConfigError, match="workers"):
        run_batches("process", 0, batches, STUB)
    assert list(run_batches("process", 2, [], STUB)) == []


# -- Ray (opt out with -m "not ray") ---------------------------------------------------------
@pytest.mark.ray
@pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed (pip install 'chmpc[ray]')")
def test_ray_backend_matches_serial(tmp_path: Path) -> None:
    import ray

    spec = {"scenario": "intersection", "egos": ("oracle", "levelk-2"), "humans": ("1", "idm"), "episodes": 2,
            "seed": 3, "batch_size": 1}
    serial = run_campaign(CampaignSpec(**spec, workers=1, out=tmp_path / "serial"))
    assert not ray.is_initialized()
    remote = run_campaign(CampaignSpec(**spec, workers=2, backend="ray", out=tmp_path / "ray"))
    assert not ray.is_initialized()  # the instance it started is shut down
    assert remote.ran == 6  # 3 cells (the oracle is undefined against idm), 6 batches on 2 actors
    assert sorted(map(outcome, serial.records)) == sorted(map(outcome, remote.records))


def test_the_default_runner_runs_real_episodes() -> None:
    from chmpc.eval import episode

    runner = default_runner()
    assert runner.record is episode.run_record and runner.from_row == episode.EpisodeRecord.from_row
    batch = Batch("intersection", (EpisodeTask("levelk-2", "1", 0, 11), EpisodeTask("levelk-2", "1", 1, 12)))
    records = run_batch(batch, runner)
    assert [(r.episode, r.seed) for r in records] == [(0, 11), (1, 12)]
    assert [runner.from_row({k: str(v) for k, v in r.to_row().items()}) for r in records] == records


def failing_record(scenario: str, ego: str, human: str, episode: int, seed: int, cache: StubCache) -> StubRecord:
    """Fails on episode 3: a ConfigError for ego "a", anything else for ego "b"."""
    if episode == 3:
        raise ConfigError("start", "no start") if ego == "a" else ZeroDivisionError("boom")
    return stub_record(scenario, ego, human, episode, seed, cache)


def dying_record(scenario: str, ego: str, human: str, episode: int, seed: int, cache: StubCache) -> StubRecord:
    """Kills its process on episode 3, as the kernel's out-of-memory killer would."""
    if episode == 3:
        os._exit(3)
    return stub_record(scenario, ego, human, episode, seed, cache)


def test_a_worker_that_dies_stops_the_pool() -> None:
    runner = Runner(record=dying_record, new_cache=StubCache, from_row=StubRecord.from_row)
    batches = make_batches("intersection", tuple(EpisodeTask("a", "1", i, i) for i in range(8)), 2)
    with pytest.raises(RuntimeError, match="exited with code 3"):
        list(process_batches(batches, runner, 2, poll_seconds=0.1))


@pytest.mark.parametrize("ego, error, match", [("a", ConfigError, "start: no start"),
                                               ("b", RuntimeError, "ZeroDivisionError: boom")])
def test_a_failing_batch_stops_the_pool_with_its_error(ego: str, error: type, match: str) -> None:
    runner = Runner(record=failing_record, new_cache=StubCache, from_row=StubRecord.from_row)
    batches = make_batches("intersection", tuple(EpisodeTask(ego, "1", i, i) for i in range(8)), 2)
    finished = []
    with pytest.raises(error, match=match):
        for records in process_batches(batches, runner, 2):
            finished += records
    assert len(finished) <= 6 and all(r.episode != 3 for r in finished)
