"""How often do the pairwise and the joint behaviour models lead to different ego decisions?

At the crossing with M = 2 humans, N = 2 (the joint model enumerates every joint state: a joint
decision takes about 1 s there, and 40 s at N = 3 on lattices of depth 4), the safe set checked
at the sample instants (the tabular
chance constraint reads states): from each of the campaign's first S starts (``CrossingStarts``,
episode seeds of root ``--seed``), the driving game tabulated over each car's lattice to
``--depth`` steps (:func:`chmpc.scenarios.paired_tabular.tabulate`), and at the start, for the
prior and for beliefs leaning to (level 1, level 2) and (level 2, level 1), DM_3 with the pairwise
models and with the joint ones (every player best-responding to all the others at level k - 1).
Prints how many first actions and rules differ, where, the pairwise decision on the tables
against the driving engine's (must be equal), and on ``--check`` starts the joint decision at
depth + 1 against depth (equal: the frontier is not read).

Usage (from the repository root)::

    python bench/bench_joint_vs_pairwise.py --starts 100 --depth 3 --check 5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from chmpc.core.seeds import episode_seeds  # noqa: E402
from chmpc.engine.multi import JointModels, PairwiseModels, decide_joint, decide_pairwise  # noqa: E402
from chmpc.scenarios.crossing import CrossingStarts, crossing_spec, load_crossing, make  # noqa: E402
from chmpc.scenarios.paired_tabular import tabulate  # noqa: E402

BELIEFS = {"prior": (0.5, 0.5, 0.5, 0.5), "1-2 leaning": (0.8, 0.2, 0.2, 0.8), "2-1 leaning": (0.2, 0.8, 0.8, 0.2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--check", type=int, default=5, help="starts whose joint decision is redone at depth + 1")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    config = load_crossing(overrides={"safety": {"check": "sample_instants"}, "solver": {"horizon": 2}})
    game, _ = make(config)
    spec = crossing_spec(config)
    driving = PairwiseModels(game, spec)
    counts = {name: [0, 0] for name in BELIEFS}  # first action differs, rule differs
    tab_mismatch, frontier_mismatch, seconds, where = 0, 0, [], []
    for i, seed in enumerate(episode_seeds(args.seed, args.starts)):
        x = CrossingStarts().sample(np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(2)[0]), game)
        tab = tabulate(game, x, args.depth)
        root = tab.index_of(x)
        pair_tab, joint = PairwiseModels(tab, spec), JointModels(tab, spec)
        for name, b in BELIEFS.items():
            beliefs = (np.array(b[:2]), np.array(b[2:]))
            p = decide_pairwise(pair_tab, root, beliefs).decision
            d = decide_pairwise(driving, x, beliefs).decision
            tab_mismatch += not (np.array_equal(p.gamma, d.gamma) and abs(p.value - d.value) <= 1e-9)
            tic = time.perf_counter()
            j = decide_joint(joint, root, beliefs)
            seconds.append(time.perf_counter() - tic)
            j = getattr(j, "decision", j)
            first, rule = j.action != p.action, not np.allclose(j.gamma, p.gamma, atol=1e-9)
            counts[name][0] += first
            counts[name][1] += rule
            if first:
                where.append((name, x.round(1).tolist(), p.action, j.action))
            if i < args.check and name == "prior":
                deeper = tabulate(game, x, args.depth + 1)
                jd = decide_joint(JointModels(deeper, spec), deeper.index_of(x), beliefs)
                jd = getattr(jd, "decision", jd)
                frontier_mismatch += not (np.allclose(jd.gamma, j.gamma, atol=1e-9) and abs(jd.value - j.value) <= 1e-9)
    n = args.starts
    print(f"crossing, M = 2, N = 2, {n} starts, lattice depth {args.depth}: joint decision median "
          f"{np.median(seconds):.2f} s, max {max(seconds):.2f} s")
    print(f"pairwise on the tables vs the driving engine: {tab_mismatch} of {3 * n} decisions differ; "
          f"joint at depth {args.depth + 1} vs {args.depth}: {frontier_mismatch} of {min(args.check, n)} differ")
    print("| belief | first action differs | rule (gamma) differs |")
    print("|---|---:|---:|")
    for name, (first, rule) in counts.items():
        print(f"| {name} | {first} of {n} ({100 * first / n:.0f}%) | {rule} of {n} ({100 * rule / n:.0f}%) |")
    for name, x, pa, ja in where[:12]:
        print(f"- {name}: start {x}: pairwise action {pa}, joint {ja}")


if __name__ == "__main__":
    main()
