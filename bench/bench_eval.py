"""Campaign benchmark of chmpc: episodes per second of ``chmpc eval`` with 1 and 2 workers.

Runs the same small campaign (default: intersection, the CH ego against level-1 and level-2
humans, 40 episodes per cell) once per worker count, each into a fresh directory, with the
process backend (``--workers 1`` is serial, in this process), and prints a markdown table:
workers, episodes, wall-clock seconds, episodes per second and the speed-up over the first
row; and the CPU seconds spent (this process and its workers), which tell how much work the
workers repeated (and, against the wall clock, how far a busy machine slowed them). It also
checks that every worker count produced the same records (up to the measured decision
times), as the campaign's seeding promises.

``--modes`` runs the campaign with the models computed on the spot (``cold``, the reference
engine) and/or read from the scenario's region tables (``tables``: :mod:`chmpc.eval.region`,
built into ``--tables-dir`` first when absent, the build timed apart and not counted in the
campaign's seconds); every run must give the same records.

Every worker keeps its own model cache, and the level-k models memoized for one start serve
the next ones too, so each worker repeats much of the others' warm-up: on short campaigns
the CPU seconds grow with the worker count and the speed-up stays well below it.

Usage (from the repository root)::

    python bench/bench_eval.py                                   # ~3-4 minutes on 2 cores
    python bench/bench_eval.py --episodes 10 --workers 1,2       # quicker
    python bench/bench_eval.py --egos ch,oracle --humans 1,2,idm --out bench-eval.md
    python bench/bench_eval.py --modes cold,tables --workers 2 --episodes 150   # the tables against the reference

``--blas-threads`` (default 1) sets ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` /
``MKL_NUM_THREADS`` before numpy is imported (here and in the workers, which inherit the
environment): a decision is many tiny BLAS calls, and several BLAS threads per worker on a
small machine oversubscribe it. ``--blas-threads 0`` leaves the environment as it is.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="intersection")
    p.add_argument("--egos", default="ch")
    p.add_argument("--humans", default="1,2")
    p.add_argument("--episodes", type=int, default=40, help="episodes per (ego, human) cell")
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=10)
    p.add_argument("--blas-threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    p.add_argument("--modes", default="cold", help="comma-separated: cold (models on the spot), tables (region tables)")
    p.add_argument("--tables-dir", type=Path, default=None, help="the region tables' cache (default: chmpc's)")
    p.add_argument("--table-depth", type=int, default=None, help="episode steps they cover (default: the scenario's)")
    return p.parse_args(argv)


@dataclass(frozen=True)
class Timing:
    """One run of the campaign."""

    workers: int
    mode: str
    episodes: int
    seconds: float
    cpu_seconds: float
    outcomes: tuple[tuple[Any, ...], ...]

    @property
    def rate(self) -> float:
        return self.episodes / self.seconds


def outcomes(records: Any) -> tuple[tuple[Any, ...], ...]:
    """The records without their decision times, sorted: what the seeds determine."""
    rows = []
    for r in records:
        row = r.to_row()
        row.pop("decision_times_ms")
        rows.append(tuple(sorted(row.items())))
    return tuple(sorted(rows))


def time_campaign(args: argparse.Namespace, workers: int, mode: str, root: Path) -> Timing:
    """Run the campaign with ``workers`` in ``mode`` into a fresh directory under ``root``."""
    from chmpc.eval.campaign import CampaignSpec, run_campaign
    from chmpc.eval.egos import parse_egos
    from chmpc.eval.humans import parse_humans

    spec = CampaignSpec(scenario=args.scenario, egos=parse_egos(args.egos), humans=parse_humans(args.humans),
                        episodes=args.episodes, seed=args.seed, workers=workers, backend="process",
                        out=root / f"{mode}-workers-{workers}", batch_size=args.batch_size,
                        tables=args.tables_dir if mode == "tables" else None, table_depth=args.table_depth)
    cpu_before = cpu_seconds()
    began = time.perf_counter()
    result = run_campaign(spec, progress=True)
    seconds = time.perf_counter() - began
    return Timing(workers, mode, result.ran, seconds, cpu_seconds() - cpu_before, outcomes(result.records))


def build_tables(args: argparse.Namespace) -> str:
    """Build (or find) the region tables before any campaign is timed; one line on them."""
    from chmpc.eval.region import build_region, region_depth
    from chmpc.scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    made = build_region(scenario, args.tables_dir, args.table_depth)
    how = f"built in {made.seconds:.1f} s wall, {made.cpu_seconds:.1f} s CPU" if made.built else "found in the cache"
    return (f"Region tables (D = {region_depth(scenario, args.table_depth)}, {made.starts} starts): {how}, "
            f"{made.info.nbytes / 1e6:.0f} MB on disk.")


def cpu_seconds() -> float:
    """CPU time of this process and of its finished (joined) children, user + system."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def table(args: argparse.Namespace, timings: list[Timing]) -> str:
    """The markdown table of the runs."""
    base = timings[0].rate
    heading = (f"Campaign: {args.scenario}, egos {args.egos}, humans {args.humans}, {args.episodes} episodes "
               f"per cell, batch size {args.batch_size}, seed {args.seed}; {platform.machine()}, "
               f"{os.cpu_count()} CPUs, Python {platform.python_version()}, BLAS threads "
               f"{args.blas_threads or 'as set'}.")
    lines = [heading, "",
             "| models | workers | episodes | wall s | CPU s | episodes/s | speed-up |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {t.mode} | {t.workers} | {t.episodes} | {t.seconds:.1f} | {t.cpu_seconds:.1f} | {t.rate:.2f} | "
              f"{t.rate / base:.2f}x |" for t in timings]
    same = all(t.outcomes == timings[0].outcomes for t in timings)
    lines += ["", f"Same records in every run (up to decision times): {'yes' if same else 'NO'}.", ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    if args.blas_threads > 0:  # before numpy is imported, here and so in the spawned workers
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = str(args.blas_threads)
    counts = [int(w) for w in args.workers.split(",")]
    modes = args.modes.split(",")
    if "tables" in modes:
        from chmpc.engine.tables import default_cache_dir

        args.tables_dir = args.tables_dir or default_cache_dir()
        built = build_tables(args)
        print(built, flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-eval-") as tmp:
        timings = [time_campaign(args, w, mode, Path(tmp)) for mode in modes for w in counts]
    text = table(args, timings)
    if "tables" in modes:
        text += "\n" + built + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text)
        print(f"written to {args.out}")
    return 0 if all(t.outcomes == timings[0].outcomes for t in timings) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
