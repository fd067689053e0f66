"""Cold first decisions: CPU ms per decision with nothing built, on campaign starts.

For each scenario, ``--decisions`` starts drawn from its campaign distribution
(``sample_start`` with ``default_rng(--seed)``), each decided once at the prior with a fresh
``LevelKModels`` (no tables, no memo kept): the cost of a decision from a state the models
have never seen. One throwaway decision runs first, so numba's start-up is not counted. It
prints each scenario's median, min and max CPU ms and the first actions.

``--src`` runs another checkout's ``src`` directory instead of this one's, with the same
starts (it reads only ``LevelKModels``, ``decide``, ``load_scenario`` and ``sample_start``, which
every version has), so two versions compare on the same machine, back to back::

    python bench/bench_cold.py                           # this checkout
    python bench/bench_cold.py --src /path/to/old/src    # an older one, same starts

``--check exact`` (the default) sets ``safety.check = "exact"`` for versions whose packaged
configs did not use it yet; ``--check packaged`` keeps each version's own configs.
``--variant N4`` (``solver.horizon = 4``) or ``A7`` (seven accelerations for both cars, as in
``bench_realtime.py``) measures the larger games.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: The larger games of bench_realtime.py's --variants (a copy: importing that script would load
#: this checkout's chmpc before --src puts another one first on the path).
VARIANTS = {
    "paper": lambda name: {},
    "N4": lambda name: {"solver": {"horizon": 4}},
    "A7": lambda name: {car: {"accelerations": [-6, -4, -2, 0, 2, 4, 6] if name == "intersection"
                              else [-3, -2, -1, 0, 1, 2, 3]} for car in ("ego", "human")},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="intersection,overtaking,merging")
    ap.add_argument("--decisions", type=int, default=10)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--src", type=Path, default=Path(__file__).resolve().parents[1] / "src",
                    help="the src directory of the version to run (default: this checkout's)")
    ap.add_argument("--check", choices=("exact", "packaged"), default="exact")
    ap.add_argument("--variant", choices=tuple(VARIANTS), default="paper")
    args = ap.parse_args()
    sys.path.insert(0, str(args.src.resolve()))
    import numpy as np

    from chmpc import LevelKModels, decide
    from chmpc.scenarios import load_scenario
    from chmpc.scenarios.starts import sample_start

    print(f"{args.src.resolve()}: {args.decisions} cold first decisions per scenario, starts of "
          f"default_rng({args.seed}), safety check {args.check}, variant {args.variant}, CPU ms")
    print()
    print("| scenario | median | min | max | first actions |")
    print("|---|---:|---:|---:|---|")
    for name in args.scenarios.split(","):
        overrides = VARIANTS[args.variant](name) | ({"safety": {"check": "exact"}} if args.check == "exact" else {})
        sc = load_scenario(name, overrides or None)
        rng = np.random.default_rng(args.seed)
        starts = [sample_start(sc, rng) for _ in range(args.decisions)]
        belief = np.asarray(sc.spec.prior)
        decide(LevelKModels(sc.game, sc.spec), starts[0], belief)  # numba's start-up
        times, actions = [], []
        for x in starts:
            models = LevelKModels(sc.game, sc.spec)
            t0 = time.process_time()
            d = decide(models, x, belief)
            times.append(1000.0 * (time.process_time() - t0))
            actions.append(int(d.action))
        print(f"| {name} | {np.median(times):.1f} | {min(times):.1f} | {max(times):.1f} | "
              f"{' '.join(map(str, actions))} |", flush=True)


if __name__ == "__main__":
    main()
