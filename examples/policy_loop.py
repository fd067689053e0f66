"""The CH controller in a loop of your own: CHPolicy on continuous, noisy states.

A toy simulator of the merging scenario: the human at a constant 8 m/s, the ego's commanded
acceleration held for 1 s, every state observed with Gaussian noise (so no observation is on
the model's lattice).
The policy projects each observation onto its lattice and updates its belief with its noise
model (never an exception on a real observation). Run it:

    python examples/policy_loop.py
"""

from __future__ import annotations

import numpy as np

from chmpc.gym import CHPolicy


def main(seed: int = 0, steps: int = 15) -> list[dict]:
    rng = np.random.default_rng(seed)
    policy = CHPolicy("merging")                          # or a TOML path, or a loaded Scenario
    right, left = policy.scenario.game.highway.lane_centres
    state = np.array([-6.0, right, 8.0, 0.0, left, 8.0])  # (x1, y1, v1, x2, y2, v2): ego on the ending lane
    policy.reset(state)
    log = []
    for _ in range(steps):
        obs = state + rng.normal(0.0, [0.1, 0.05, 0.1, 0.1, 0.05, 0.1])
        accel, change = policy.command(policy.act(obs))  # m/s^2 held for 1 s, and whether to change lane
        state[[0, 3]] += state[[2, 5]] + [accel / 2, 0.0]  # the simulator: 1 s of a double integrator
        state[2] += accel
        state[1] = left if change else state[1]
        log.append({**policy.last.as_info(), "state": state.copy()})
        print(f"x1 {state[0]:6.1f} lane {'left ' if state[1] == left else 'right'} v1 {state[2]:4.1f}  "
              f"belief {np.round(policy.belief, 2)}  position error {policy.last.projection.position_error:.2f} m")
        if state[1] == left:
            break
    return log


if __name__ == "__main__":
    main()
