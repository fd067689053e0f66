"""Where a cold decision's time goes: the game's primitives against the engine's own work.

For each scenario, ``--decisions`` campaign starts (``sample_start`` with ``default_rng(--seed)``),
each decided once (``decide`` at the prior) with a fresh ``LevelKModels``: a decision from a
state the models have not seen. Every game primitive is timed at its outermost call (a primitive
called inside another counts to the outer one), in CPU seconds (``time.process_time``); the
state index (interning) likewise. "rest" is the total less all of these: the W recursion, the
memos, the prediction walk and the solver. One decision of a throwaway model runs first, so
numba's compilation is not counted.

Usage (from the repository root)::

    python bench/profile_cold.py                          # 5 cold decisions per scenario
    python bench/profile_cold.py --decisions 10 --cprofile # and the top functions by own time
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from chmpc import LevelKModels, decide  # noqa: E402
from chmpc.engine.backend import AVAILABLE as NUMBA  # noqa: E402
from chmpc.engine.intern import StateIndex  # noqa: E402
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario  # noqa: E402
from chmpc.scenarios.starts import sample_start  # noqa: E402

#: The game's methods timed, and the column each one's time goes to (level0_policy by player).
PRIMITIVES = ("level0_policy", "reward", "rewards", "step", "step_is_safe")


class Timer:
    """CPU seconds per column, counting only outermost calls of the wrapped functions."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.depth = 0

    def wrap(self, fn, column):  # noqa: ANN001, ANN201
        def timed(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[column(*args)] += time.process_time() - t0
                self.depth -= 1
        return timed


def column_of(name: str):  # noqa: ANN201
    if name == "level0_policy":
        return lambda player, *_: f"level-0 of {'the ego' if player == 1 else 'the human'}"
    if name in ("reward", "rewards"):
        return lambda *_: "R^1 + R^2"
    if name == "step":
        return lambda *_: "T"
    return lambda *_: "safety"


def profile(name: str, decisions: int, seed: int, prof: cProfile.Profile | None) -> tuple[float, int, dict[str, float]]:
    sc = load_scenario(name)
    game = sc.game
    rng = np.random.default_rng(seed)
    starts = [sample_start(sc, rng) for _ in range(decisions)]
    belief = np.asarray(sc.spec.prior)
    decide(LevelKModels(game, sc.spec), starts[0], belief)  # compile, outside the count
    timer = Timer()
    originals = {m: getattr(game, m) for m in PRIMITIVES if hasattr(game, m)}
    for m, fn in originals.items():
        setattr(game, m, timer.wrap(fn, column_of(m)))
    add = StateIndex.add
    StateIndex.add = timer.wrap(add, lambda *_: "interning")
    states = 0
    try:
        t0 = time.process_time()
        if prof is not None:
            prof.enable()
        for x in starts:
            models = LevelKModels(game, sc.spec)
            decide(models, x, belief)
            states += models.graph.n_states
        if prof is not None:
            prof.disable()
        total = time.process_time() - t0
    finally:
        StateIndex.add = add
        for m in originals:
            delattr(game, m)  # back to the class's method
    return total, states, dict(timer.seconds)


COLUMNS = ("level-0 of the human", "R^1 + R^2", "T", "interning", "level-0 of the ego", "safety")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(PAPER_SCENARIOS))
    ap.add_argument("--decisions", type=int, default=5)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--cprofile", action="store_true", help="also print cProfile's top functions by own time")
    args = ap.parse_args()
    print(f"numba {'on' if NUMBA else 'off'}, {args.decisions} cold decisions per scenario, "
          f"starts of default_rng({args.seed}), CPU seconds")
    print()
    print("| scenario | CPU s | states interned | " + " | ".join(COLUMNS) + " | rest |")
    print("|---|---:|---:|" + "---:|" * (len(COLUMNS) + 1))
    texts = []
    for name in args.scenarios.split(","):
        prof = cProfile.Profile() if args.cprofile else None
        total, states, secs = profile(name, args.decisions, args.seed, prof)
        cells = [f"{secs.get(c, 0.0):.2f} ({100 * secs.get(c, 0.0) / total:.0f}%)" for c in COLUMNS]
        rest = total - sum(secs.values())
        print(f"| {name} | {total:.2f} | {states:,} | " + " | ".join(cells) + f" | {rest:.2f} ({100 * rest / total:.0f}%) |",
              flush=True)
        if prof is not None:
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(25)
            texts.append(f"## {name}\n{buf.getvalue()}")
    for t in texts:
        print()
        print(t)


if __name__ == "__main__":
    main()
