"""Several human cars, each of its own level: the CH ego in chmpc/Crossing-v0.

Three human cars cross the ego's road one behind the other: a level-1 driver (who yields), a
level-2 driver (who does not) and an IDM driver outside the ego's models. The ego keeps one
belief per car (Eq. Bayesian on each car's own moves) and decides by Eq. DM_3 with the chance
constraint over all three jointly (chmpc.engine.multi.decide_pairwise). Run it:

    python examples/crossing_env.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import chmpc.gym  # noqa: F401  (registers the environments)
from chmpc.engine.multi import decide_pairwise, prior_beliefs, update_beliefs_pairwise


def main(seed: int = 0, humans: tuple = (1, 2, "idm")) -> list[dict]:
    env = gym.make("chmpc/Crossing-v0", humans=humans, start="default")
    models = env.unwrapped.models                    # the humans' pairwise level-k models
    beliefs = prior_beliefs(models.spec.priors)      # one belief over K = {1, 2} per car
    obs, info = env.reset(seed=seed)
    log, done, t = [], False, 0
    while not done:
        decision = decide_pairwise(models, obs, beliefs, t)
        nxt, reward, terminated, truncated, info = env.step(decision.action)
        beliefs = update_beliefs_pairwise(models, beliefs, obs, decision.action, nxt)
        log.append({"t": t, "state": nxt, "collision": info["collision"], "task_done": info["task_done"],
                    "beliefs": np.array(beliefs), "safety": decision.safety})
        print(f"t {t}  ego x {nxt[0]:6.1f}  P(safe) {decision.safety:.3f}  "
              f"P(level 2) per car {np.round(np.array(beliefs)[:, -1], 2)}")
        obs, done, t = nxt, terminated or truncated, t + 1
    return log


if __name__ == "__main__":
    main()
