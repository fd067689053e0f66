"""Decisions with M other agents (issue 13): the pairwise model for M = 1..4 and the joint model.

On one random tabular game per M (``--states`` states per block, ``--actions`` actions for every
player, levels K = {1, 2}, priors 0.5 / 0.5 per agent, epsilon 0.1, discount 0.9; see
:func:`random_game`) it measures, with ``time.perf_counter`` per decision:

1. pairwise (``chmpc.engine.multi.decide_pairwise``, horizon ``--horizon``): ``--decisions``
   decisions from uniformly drawn joint starts, (a) cold: fresh models for every decision, so
   each pays for the level-k models it reads; (b) warm: one set of models shared by all
   decisions in turn (the memo fills as they go, as in a closed loop); median and p99 of each,
   the growth against M = 1, the share of feasible decisions and the largest
   safety - union bound gap seen;
2. joint (``chmpc.engine.multi.decide_joint``) for M = 1..4 and N = 1..4: the joint level-k
   models on every joint state (built once per game) plus the first decision, wall clock,
   skipped where the joint tables or one W step would exceed ``--joint-max-floats``; the
   largest N deciding in under 1 s is printed for each M;
3. pairwise against joint from the same starts (M = 2, N = 3; M = 3, N = 1 and 2): how often
   the first action differs, and how often the pairwise rule, feasible by its own model, is
   below 1 - epsilon by the joint model's prediction (and the lowest such safety).

Untimed decisions on a tiny game first (each horizon), so numba's compilation is not in the timings.

Usage (from the repository root)::

    python bench/bench_multi.py --quick      # ~1 minute
    python bench/bench_multi.py              # 200 decisions per M
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from blas_threads import limit_blas_threads  # noqa: E402  (before numpy)

limit_blas_threads(sys.argv)

import numpy as np  # noqa: E402

from chmpc.core.multigame import MultiSpec  # noqa: E402
from chmpc.core.multitabular import MultiTabularGame  # noqa: E402
from chmpc.engine.decision import multilinear  # noqa: E402
from chmpc.engine.multi import (  # noqa: E402
    JointModels,
    PairwiseModels,
    decide_joint,
    decide_pairwise,
    joint_tables,
)

LEVELS = (1, 2)
EPSILON = 0.1
DISCOUNT = 0.9


def random_game(m: int, states: int, actions: int, rng: np.random.Generator) -> MultiTabularGame:
    """Uniform random dynamics per block, about 8% of the pairs (x^0, x^j) unsafe, rewards
    N(0, 1) (the ego's pair terms paying a little more for actions > 0), Dirichlet(1) level 0,
    and agent-agent cross terms N(0, 1) (read by the joint model only)."""
    s, a = states, actions
    shape = (s, s, a, a)
    bonus = 0.3 * (np.arange(a) > 0)[None, None, :, None]
    return MultiTabularGame(
        ego_next=rng.integers(0, s, (s, a)), ego_reward=rng.standard_normal((s, a)),
        ego_level0=rng.dirichlet(np.ones(a), s),
        agent_next=tuple(rng.integers(0, s, shape) for _ in range(m)),
        ego_pair_reward=tuple(rng.standard_normal(shape) + bonus for _ in range(m)),
        agent_reward=tuple(rng.standard_normal(shape) for _ in range(m)),
        agent_level0=tuple(rng.dirichlet(np.ones(a), (s, s)) for _ in range(m)),
        safe=tuple(rng.random((s, s)) >= 0.08 for _ in range(m)),
        cross_reward={(j, i): rng.standard_normal(shape) for j in range(1, m + 1) for i in range(1, m + 1) if i != j})


def spec_for(m: int, horizon: int) -> MultiSpec:
    return MultiSpec(horizon=horizon, discount=DISCOUNT, epsilon=EPSILON, levels=LEVELS,
                     priors=((0.5, 0.5),) * m)


def starts(game: MultiTabularGame, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    return [np.array([float(rng.integers(s)) for s in game.n_states]) for _ in range(n)]


def quantiles(times: list[float]) -> tuple[float, float]:
    ms = sorted(1e3 * t for t in times)
    return statistics.median(ms), ms[min(len(ms) - 1, int(np.ceil(0.99 * len(ms))) - 1)]


def bench_pairwise(m: int, args: argparse.Namespace) -> dict:
    rng = np.random.default_rng([args.seed, m])
    game, spec = random_game(m, args.states, args.actions, rng), spec_for(m, args.horizon)
    beliefs = tuple(np.array(p) for p in spec.priors)
    xs = starts(game, args.decisions, rng)
    cold, warm, feasible, gap = [], [], 0, 0.0
    for x in xs:
        t0 = time.perf_counter()
        decide_pairwise(PairwiseModels(game, spec), x, beliefs)
        cold.append(time.perf_counter() - t0)
    shared = PairwiseModels(game, spec)
    for x in xs:
        t0 = time.perf_counter()
        d = decide_pairwise(shared, x, beliefs)
        warm.append(time.perf_counter() - t0)
        feasible += d.decision.feasible
        gap = max(gap, d.safety - d.union_bound)
    return {"m": m, "cold": quantiles(cold), "warm": quantiles(warm), "feasible": feasible / len(xs), "gap": gap}


def bench_joint(m: int, horizon: int, args: argparse.Namespace) -> float | None:
    """Seconds for the joint models on every joint state plus one decision; None if skipped."""
    # the joint tables (successors and M + 1 rewards) and one W step hold about this many floats
    floats = args.states ** (m + 1) * args.actions ** (m + 1) * max(m + 2, args.actions ** (horizon - 1))
    if floats > args.joint_max_floats:
        return None
    rng = np.random.default_rng([args.seed, m])
    game, spec = random_game(m, args.states, args.actions, rng), spec_for(m, horizon)
    x = starts(game, 1, rng)[0]
    t0 = time.perf_counter()
    decide_joint(JointModels(game, spec), x, tuple(np.array(p) for p in spec.priors))
    return time.perf_counter() - t0


def compare_models(m: int, horizon: int, n_starts: int, args: argparse.Namespace) -> dict:
    """Pairwise against joint decisions from the same starts of the game of M agents: how often
    the first action differs, and the pairwise rule's joint safety under the joint model."""
    rng = np.random.default_rng([args.seed, m])
    game, spec = random_game(m, args.states, args.actions, rng), spec_for(m, horizon)
    beliefs = tuple(np.array(p) for p in spec.priors)
    pair, joint = PairwiseModels(game, spec), JointModels(game, spec)
    differ, unsafe_under_joint, feasible, worst = 0, 0, 0, 1.0
    for x in starts(game, n_starts, rng):
        dp, dj = decide_pairwise(pair, x, beliefs), decide_joint(joint, x, beliefs)
        differ += dp.action != dj.action
        if dp.decision.feasible and dj.decision.feasible:
            feasible += 1
            walk = joint_tables(game, joint.policy, spec.levels, beliefs, x, horizon, spec.discount)
            safety = multilinear(walk.tables.safety, dp.gamma)
            unsafe_under_joint += safety < 1.0 - spec.epsilon - 1e-9
            worst = min(worst, safety)
    return {"m": m, "n": horizon, "starts": n_starts, "differ": differ, "both_feasible": feasible,
            "unsafe": unsafe_under_joint, "worst": worst}


def warm_up(args: argparse.Namespace) -> None:
    """One decision of each kind per horizon on a tiny game, untimed: numba compiles (or loads
    from its cache) the walk and the solver once per table dimension N."""
    tiny = random_game(2, 2, args.actions, np.random.default_rng(0))
    for n in sorted({*range(1, 5), args.horizon}):
        spec = spec_for(2, n)
        beliefs = tuple(np.array(p) for p in spec.priors)
        decide_pairwise(PairwiseModels(tiny, spec), np.zeros(3), beliefs)
        decide_joint(JointModels(tiny, spec), np.zeros(3), beliefs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--states", type=int, default=6, help="states per block (ego and each agent)")
    parser.add_argument("--actions", type=int, default=5, help="actions of every player")
    parser.add_argument("--horizon", type=int, default=3, help="N of the pairwise decisions")
    parser.add_argument("--decisions", type=int, default=200, help="decisions per M (pairwise)")
    parser.add_argument("--joint-max-floats", type=float, default=1e8,
                        help="skip a joint (M, N) whose W tables would hold more floats")
    parser.add_argument("--compare-starts", type=int, default=50,
                        help="starts of the pairwise-against-joint comparison (a fifth of them at M = 3, N = 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="50 decisions per M")
    parser.add_argument("--blas-threads", type=int, default=1)
    args = parser.parse_args()
    if args.quick:
        args.decisions = 50
        args.compare_starts = 20
    print(f"# bench_multi: {args.states} states per block, |A| = {args.actions}, K = {LEVELS}, "
          f"epsilon = {EPSILON}, seed {args.seed}")
    print(f"\n## Pairwise model, N = {args.horizon}, {args.decisions} decisions from random joint starts (ms)\n")
    print("| M | cold median | cold p99 | warm median | warm p99 | warm median / M=1 | feasible | max safety - union bound |")
    print("|---|---|---|---|---|---|---|---|")
    warm_up(args)
    base = None
    for m in range(1, 5):
        r = bench_pairwise(m, args)
        base = base or r["warm"][0]
        print(f"| {m} | {r['cold'][0]:.2f} | {r['cold'][1]:.2f} | {r['warm'][0]:.2f} | {r['warm'][1]:.2f} | "
              f"{r['warm'][0] / base:.2f} | {r['feasible']:.0%} | {r['gap']:.3f} |", flush=True)
    print("\n## Joint model: models on every joint state + one decision (s)\n")
    print("| M \\ N | " + " | ".join(str(n) for n in range(1, 5)) + " |")
    print("|---|" + "---|" * 4)
    under = {}
    for m in range(1, 5):
        cells = []
        for n in range(1, 5):
            sec = bench_joint(m, n, args)
            cells.append("skipped" if sec is None else f"{sec:.3f}")
            if sec is not None and sec < 1.0:
                under[m] = n
        print(f"| {m} | " + " | ".join(cells) + " |", flush=True)
    print("\nlargest N decided in under 1 s by the joint model, per M: "
          + (", ".join(f"M = {m}: N = {n}" for m, n in under.items()) or "none"))
    print("\n## Pairwise against joint decisions from the same starts\n")
    print("| M | N | starts | first action differs | both feasible | pairwise rule below 1 - eps under the joint model | its lowest joint-model safety |")
    print("|---|---|---|---|---|---|---|")
    for m, n, count in ((2, 3, args.compare_starts), (3, 1, args.compare_starts), (3, 2, max(1, args.compare_starts // 5))):
        r = compare_models(m, n, count, args)
        print(f"| {m} | {n} | {r['starts']} | {r['differ']} | {r['both_feasible']} | {r['unsafe']} | {r['worst']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
