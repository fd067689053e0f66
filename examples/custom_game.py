"""A game of your own: two robots whose corridors cross at one junction cell.

Each robot moves 0, 1 or 2 cells per step along its own corridor (cells 0..11); the corridors
cross at cell 5. A step is unsafe when both robots occupy the junction during it (checked over
the whole step, not only at its end: a robot can pass the junction within one step). Each wants
to get far along its corridor; the level-0 robot always moves at full speed. Run it:

    python examples/custom_game.py
"""

from __future__ import annotations

import numpy as np

from chmpc import CHAgent, Game, GameSpec, LevelKHuman, LevelKModels, run_episode

CELLS = 12
JUNCTION = 5
MOVES = np.array([0, 1, 2])


class Junction(Game):
    """State row (ego cell, other cell), each along its own corridor."""

    n_actions = (3, 3)
    state_dim = 2

    def step(self, states, u1, u2):
        ego = np.minimum(states[:, 0] + MOVES[u1], CELLS - 1)
        other = np.minimum(states[:, 1] + MOVES[u2], CELLS - 1)
        return np.stack([ego, other], axis=1)

    def step_is_safe(self, states, u1, u2, t):
        nxt = self.step(states, u1, u2)
        ego_in = (states[:, 0] <= JUNCTION) & (JUNCTION <= nxt[:, 0])
        other_in = (states[:, 1] <= JUNCTION) & (JUNCTION <= nxt[:, 1])
        return ~(ego_in & other_in)

    def reward(self, player, states, u1, u2):
        nxt = self.step(states, u1, u2)
        crash = ~self.step_is_safe(states, u1, u2, 0)
        return nxt[:, player - 1] - 20.0 * crash  # own progress, minus the collision penalty

    def level0_policy(self, player, states):
        pi = np.zeros((len(states), 3))
        pi[:, 2] = 1.0  # full speed, the other robot ignored
        return pi


def main() -> None:
    game = Junction()
    spec = GameSpec(horizon=3, discount=0.9, epsilon=0.05, levels=(1, 2), prior=(0.5, 0.5))
    models = LevelKModels(game, spec)
    for level in (1, 2):
        trace = run_episode(game, CHAgent(models), LevelKHuman(models, level), np.array([1.0, 1.0]),
                            steps=6, rng=np.random.default_rng(0))
        cells = " ".join(f"({x[0]:.0f},{x[1]:.0f})" for x in trace.states)
        print(f"other robot level {level}: cells {cells}; belief in level {level} at the end "
              f"{trace.beliefs[-1][level - 1]:.2f}")


if __name__ == "__main__":
    main()
