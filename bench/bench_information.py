"""Do the information bounds flag the episodes where CH goes wrong?

For each scenario, the campaign's episodes 0..S-1 of root 0 (``--starts``): CH against a
level-1 and a level-2 human from each start (the region tables), and at the start, with the
prior, the information bounds of :mod:`chmpc.engine.information` (the gap: what being told the
level before committing would be worth; the unconstrained EVPI beside it). Prints, per scenario
and human, the episodes with a collision, the gap's quartiles among the episodes with and
without one, and the collision rate among the starts whose gap is in the top quarter against
the rest: whether the gap at the first decision could trigger a dearer solve. With
``--every-step``, the same over the largest gap of each episode among its decisions before its
first unsafe step (every decision where none is; each at the decision's state, time and
belief): whether a trigger read at every decision would flag the episodes that go wrong in time.

Usage (from the repository root)::

    python bench/bench_information.py --scenarios merging,intersection --starts 300 [--every-step]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from chmpc import run_scenario  # noqa: E402
from chmpc.engine.information import information_bounds  # noqa: E402
from chmpc.engine.tables import default_cache_dir  # noqa: E402
from chmpc.eval.campaign import episode_seeds  # noqa: E402
from chmpc.eval.episode import ModelCache, step_safety  # noqa: E402


def quartiles(a: list[float]) -> str:
    return "-" if not a else " / ".join(f"{q:.1f}" for q in np.percentile(a, [25, 50, 75]))


def largest_gap_before_harm(models, sc, trace) -> float:
    """The largest gap over the decisions before the first step whose pairwise safety fails."""
    pair_ok, _ = step_safety(sc.game, trace.states, trace.ego_actions, trace.env_actions)
    bad = np.flatnonzero(~np.asarray(pair_ok))
    last = int(bad[0]) + 1 if len(bad) else trace.n_steps  # the decision at the unsafe step's start counts
    gaps = [information_bounds(models, trace.states[t], trace.beliefs[t], t).gap for t in range(last)]
    known = [g for g in gaps if g is not None]
    return max(known) if known else np.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="merging,intersection")
    ap.add_argument("--starts", type=int, default=300)
    ap.add_argument("--tables-dir", type=Path, default=None)
    ap.add_argument("--every-step", action="store_true",
                    help="the largest gap over an episode's decisions, not the gap at its first")
    args = ap.parse_args()
    cache = ModelCache(tables=args.tables_dir or default_cache_dir())
    print("| scenario | human | episodes | collisions | gap quartiles, collided | gap quartiles, not | "
          "collision % gap in top quarter / rest | EVPI median |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for name in args.scenarios.split(","):
        sc, models = cache.get(name)
        prior = np.asarray(sc.spec.prior, dtype=np.float64)
        for human in ("1", "2"):
            gaps, evpis, hit = [], [], []
            for seed in episode_seeds(0, args.starts):
                run = run_scenario(sc, ego="ch", human=human, start="sample", seed=int(seed), models=models)
                bounds = information_bounds(models, run.trace.states[0], prior)
                if args.every_step:
                    gaps.append(largest_gap_before_harm(models, sc, run.trace))
                else:
                    gaps.append(np.nan if bounds.gap is None else bounds.gap)
                evpis.append(bounds.evpi)
                hit.append(bool(run.record.collision))
            g, h = np.asarray(gaps), np.asarray(hit)
            known = ~np.isnan(g)
            top = known & (g >= np.nanpercentile(g, 75))
            rest = known & ~top
            rate = f"{100 * h[top].mean():.1f} / {100 * h[rest].mean():.1f}" if top.any() and rest.any() else "-"
            print(f"| {name} | {human} | {len(h)} | {int(h.sum())} | {quartiles(list(g[known & h]))} | "
                  f"{quartiles(list(g[known & ~h]))} | {rate} | {np.median(evpis):.1f} |")


if __name__ == "__main__":
    main()
