"""The bounds of a driving scenario's state rows over an episode: the environment's observation space.

A row is (x1, y1, v1, x2, y2, v2) [m, m, m/s] (:data:`chmpc.gym.projection.STATE_FIELDS`). Per car,
with its road ((x_lo, x_hi), (y_lo, y_hi)) = ``game.road_box(i)`` (every start lies on it),
speeds v_min <= v <= v_max and at most T steps of dt seconds:

- speed: [v_min, v_max] (the masks keep it there);
- the position along the road: [lo + T dt min(v_min, 0), hi + T dt max(v_max, 0)]: one step
  moves the car by dt (v + v') / 2, between dt v_min and dt v_max, so T steps from a start on
  the road stay in that range (the episode ends after T steps at most);
- the position across the road: the road's own range (a car changes lanes between lane
  centres, or keeps its lane).

A game whose ``road_box`` is None leaves that car's positions unbounded (-inf, inf).
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.gym.projection import along_axis
from chmpc.scenarios import Scenario
from chmpc.scenarios.base import DrivingGame


def state_bounds(scenario: Scenario, steps: int) -> tuple[FloatArray, FloatArray]:
    """(low, high) of every state row of an episode of at most ``steps`` steps (module docstring)."""
    game = scenario.game
    if not isinstance(game, DrivingGame):
        raise ConfigError("scenario", f"an environment needs a driving game, got {type(game).__name__}")
    parts = [car_bounds(game, i + 1, steps) for i in range(len(game.cars))]
    return np.concatenate([lo for lo, _ in parts]), np.concatenate([hi for _, hi in parts])


def car_bounds(game: DrivingGame, player: int, steps: int) -> tuple[FloatArray, FloatArray]:
    """(low, high) of car ``player``'s (x, y, v) over an episode of at most ``steps`` steps
    (module docstring), shape (3,) each."""
    car = game.cars[player - 1]
    low, high = np.full(3, -np.inf), np.full(3, np.inf)
    low[2], high[2] = car.v_min, car.v_max
    box = game.road_box(player)
    if box is None:
        return low, high
    axis = along_axis(car)
    (lo, hi), (side_lo, side_hi) = box[axis], box[1 - axis]
    low[axis] = lo + steps * game.dt * min(car.v_min, 0.0)
    high[axis] = hi + steps * game.dt * max(car.v_max, 0.0)
    low[1 - axis], high[1 - axis] = side_lo, side_hi
    return low, high
