"""The driving games' masks in the decision: no masked acceleration ever gets probability.

For every registered scenario, from campaign starts and states reached from them by random
available steps, with each solver backend: ``decide``'s gamma_0 puts no mass on an action
``available_actions`` masks, and no sequence in the support of the rule is masked.
"""

from __future__ import annotations

import numpy as np
import pytest

from chmpc.engine.decision import SolverOptions, decide
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.solver.masks import support_is_allowed
from chmpc.scenarios import load_scenario, scenario_names


def reached_states(sc, rng: np.random.Generator, starts: int, steps: int) -> list[np.ndarray]:
    """Campaign starts and the states random available steps of both cars reach from them."""
    game = sc.game
    out = []
    for _ in range(starts):
        x = np.asarray(sc.definition.starts.sample(rng, sc), dtype=np.float64)
        for _ in range(steps):
            out.append(x)
            if sc.done(x):
                break
            u1 = int(rng.choice(np.flatnonzero(game.available_actions(1, x[None])[0])))
            u2 = int(rng.choice(np.flatnonzero(game.available_actions(2, x[None])[0])))
            x = game.step(x[None], np.array([u1]), np.array([u2]))[0]
    return out


@pytest.mark.parametrize("name", scenario_names())
def test_decide_never_gives_a_masked_action_probability(solver, name):
    sc = load_scenario(name)
    models = LevelKModels(sc.game, sc.spec)
    rng = np.random.default_rng(20240 + len(name))
    belief = np.asarray(sc.spec.prior)
    masked_somewhere = False
    for x in reached_states(sc, rng, starts=2, steps=4):
        d = decide(models, x, belief, options=SolverOptions(backend=solver.NAME))
        available = sc.game.available_actions(1, x[None])[0]
        assert np.all(d.gamma[0][~available] == 0.0), (x, d.gamma[0])
        assert available[d.action]
        allowed = sc.game.ego_sequences_available(x, sc.spec.horizon).reshape((sc.game.n_actions[0],) * sc.spec.horizon)
        assert support_is_allowed(d.gamma, allowed), (x, d.gamma)
        masked_somewhere |= not allowed.all()
    assert masked_somewhere  # the draw reached states where the mask binds
