"""What the environment and policy tests share: the paper's scenarios loaded once, their models,
and states of chmpc episodes (imported by name: pytest puts this directory on ``sys.path``)."""

from __future__ import annotations

import numpy as np

from chmpc.engine.levelk import LevelKModels
from chmpc.scenarios import PAPER_SCENARIOS, Scenario, load_scenario
from chmpc.scenarios.starts import sample_start

SCENARIOS: dict[str, Scenario] = {name: load_scenario(name) for name in PAPER_SCENARIOS}
#: One set of level-k models per scenario, shared by the tests (an exact memo).
MODELS: dict[str, LevelKModels] = {name: LevelKModels(sc.game, sc.spec) for name, sc in SCENARIOS.items()}


def lattice_states(name: str, seed: int, steps: int) -> np.ndarray:
    """A sampled start and ``steps`` random steps (any actions, masked ones too) from it."""
    sc = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    x = sample_start(sc, rng)
    out = [x]
    n1, n2 = sc.game.n_actions
    for _ in range(steps):
        x = sc.game.step(x[None], rng.integers(0, n1, 1), rng.integers(0, n2, 1))[0]
        out.append(x)
    return np.array(out)
