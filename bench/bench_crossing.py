"""Decisions at the crossing with M = 1, 2, 3 human cars (issue 13, part 4): the pairwise model on
the driving game (``chmpc.scenarios.crossing``, N = 3, |A| = 5, K = {1, 2}, epsilon 0.01).

For each M, from seeded starts of :class:`chmpc.scenarios.crossing.CrossingStarts` (one
Generator, seed ``--seed``), with ``time.perf_counter`` around ``decide_pairwise``:

1. cold: fresh models for every start, so the decision pays for every level-k model it reads
   (the humans' pi^{2,k} and the ego's level-(k-1) models on the states N steps ahead, computed
   on the spot: there are no offline tables for this game);
2. warm: the same decision again at the same start, its models now in the memo (the solve alone);
3. closed loop: ``--episodes`` episodes of ``chmpc.studies.crossing.run_mix`` (levels of the
   humans drawn 1 or 2 with the same Generator, models fresh per episode and shared across its
   steps), every step's decision time; with the episodes' outcomes: the predicted order held,
   the ego safe, human-human violations, steps the humans' following rule acted.

Median and p99 of each (with few samples the p99 is close to the largest). One untimed decision
first, so numba's compilation is not in the timings.

Usage (from the repository root)::

    python bench/bench_crossing.py --quick    # 10 starts, 4 episodes per M (~15 s)
    python bench/bench_crossing.py            # 40 starts, 12 episodes per M
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from blas_threads import limit_blas_threads  # noqa: E402  (before numpy)

limit_blas_threads(sys.argv)

import numpy as np  # noqa: E402

from chmpc.engine.multi import PairwiseModels, decide_pairwise, prior_beliefs  # noqa: E402
from chmpc.scenarios.crossing import (  # noqa: E402
    CrossingStarts,
    load_crossing,
    make,
    predicted_ego_first,
)
from chmpc.studies.crossing import crossing_spec, run_mix  # noqa: E402


def config_for(m: int):  # noqa: ANN201
    """The packaged crossing with m humans 12 m apart (their starts are redrawn anyway)."""
    return load_crossing(overrides={"initial": {"humans": [{"position": -25.0 - 12.0 * j, "speed": 8}
                                                           for j in range(m)]}})


def ms(values: list[float]) -> str:
    a = 1000.0 * np.asarray(values)
    return f"{np.median(a):8.1f} {np.percentile(a, 99):8.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--starts", type=int, default=None)
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--agents", default="1,2,3")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", default=None, help="BLAS threads (blas_threads.py)")
    args = ap.parse_args()
    n_starts = args.starts or (10 if args.quick else 40)
    n_episodes = args.episodes if args.episodes is not None else (4 if args.quick else 12)
    agents = [int(v) for v in args.agents.split(",")]
    starts = CrossingStarts()

    warm_config = config_for(1)
    warm_game, warm_x = make(warm_config)
    decide_pairwise(PairwiseModels(warm_game, crossing_spec(warm_config)), warm_x,
                    prior_beliefs(crossing_spec(warm_config).priors))  # numba compiles here, untimed

    print(f"crossing, pairwise model, N = 3, |A| = 5, K = {{1, 2}}; {n_starts} seeded starts, "
          f"{n_episodes} episodes per M (seed {args.seed})")
    print(f"starts: {starts.describe()}")
    print(f"{'M':>2} {'cold med':>8} {'p99':>8} {'warm med':>8} {'p99':>8} {'loop med':>8} {'p99':>8}"
          f" {'steps':>5} {'order':>7} {'ego safe':>8} {'h-h viol':>8} {'rule':>5}")
    for m in agents:
        rng = np.random.default_rng(args.seed + m)
        config = config_for(m)
        game, _ = make(config)
        spec = crossing_spec(config)
        cold, warm = [], []
        for _ in range(n_starts):
            x = starts.sample(rng, game)
            models = PairwiseModels(game, spec)
            beliefs = prior_beliefs(spec.priors)
            tic = time.perf_counter()
            decide_pairwise(models, x, beliefs)
            cold.append(time.perf_counter() - tic)
            tic = time.perf_counter()
            decide_pairwise(models, x, beliefs)
            warm.append(time.perf_counter() - tic)
        loop, held, safe, viol, rule = [], 0, 0, 0, 0
        for e in range(n_episodes):
            x = starts.sample(rng, game)
            levels = tuple(int(k) for k in rng.integers(1, 3, size=m))
            run = run_mix(config, levels, seed=args.seed + 1000 * m + e, x0=x)
            loop += list(run.decision_times)
            predicted = predicted_ego_first(levels, tuple(float(y) for y in x[4::3]))
            held += tuple(run.outcome.ego_first) == predicted
            safe += run.outcome.safe
            viol += run.outcome.n_human_collisions
            rule += run.outcome.rule_applied
        print(f"{m:>2} {ms(cold)} {ms(warm)} {ms(loop) if loop else '-':>17} {len(loop):>5} "
              f"{held:>3}/{n_episodes:<3} {safe:>4}/{n_episodes:<3} {viol:>8} {rule:>5}", flush=True)
    print("times in ms (median, p99); order: episodes whose order with every human was the predicted one "
          "(chmpc.scenarios.crossing.predicted_ego_first) from a random start, not only the default; "
          "h-h viol: human-human violations; rule: human steps the following rule changed")


if __name__ == "__main__":
    main()
