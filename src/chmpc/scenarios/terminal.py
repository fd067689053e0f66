"""Terminal sets of the driving games: where the ego may end the horizon (issue: the deadline
beyond N).

The paper's DM_3 keeps Omega with probability 1 - epsilon over the N predicted steps and looks
no further, so a plan may end where only luck keeps the next steps safe: in merging, a race
for the gap can reach x = 80 m in the lane that ends at 100 m with the human still beside the
ego, and no safe continuation is left. A terminal set T asks more of the horizon's last state
x_N: from x_N the ego alone can keep, for good, the part of Omega that binds it alone. Its own
motion depends on its own actions only, so x_N's ego part is a function of its sequence and
P(x_1..x_N in Omega and x_N in T) = P(x_1..x_N in Omega) 1[x_N in T]: exact, a mask on the
sequences' safety (chmpc.engine.decision, ``SolverOptions.terminal``).

Here: the least distance a car needs to reach v_min through its unmasked accelerations
(:func:`stopping_distances`) and the ego's own state after each of its sequences
(:func:`ego_final_rows`); the merging game's set is "in the left lane, or able to stop before
the right lane ends".
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.scenarios.vehicle import displacement

if TYPE_CHECKING:
    from chmpc.scenarios.base import CarModel, DrivingGame


@functools.lru_cache(maxsize=64)
def stopping_distances(car: CarModel) -> dict[float, float]:
    """For each lattice speed v from which the car can reach v_min through unmasked
    accelerations, the least distance covered doing so: d(v_min) = 0,
    d(v) = min over a with v + a dt in [v_min, v_max] of displacement(v, a) + d(v + a dt),
    solved by relaxation to the fixed point (every step covers a distance >= 0)."""
    dt = car.dt
    speeds = [float(v) for v in np.arange(car.v_min, car.v_max + 1)]
    dist = {float(car.v_min): 0.0}
    changed = True
    while changed:
        changed = False
        for v in speeds:
            for a in car.actions.accelerations:
                w = v + a * dt
                if not (car.v_min <= w <= car.v_max) or w not in dist:
                    continue
                d = float(displacement(v, a, 1.0, dt)) + dist[w]
                if d < dist.get(v, np.inf):
                    dist[v] = d
                    changed = True
    return dist


def ego_final_rows(game: DrivingGame, state: FloatArray, horizon: int) -> FloatArray:
    """The state after each of the ego's |U^1|^N sequences (lexicographic, u_0 most
    significant) with the human's action fixed: shape (|U^1|^N, 6). Only the ego's part
    (columns 0-2) is meant: it depends on the ego's own actions alone."""
    a1 = game.n_actions[0]
    seqs = np.indices((a1,) * horizon).reshape(horizon, -1)
    rows = np.repeat(np.asarray(state, dtype=np.float64).reshape(1, -1), seqs.shape[1], axis=0)
    still = np.zeros(len(rows), dtype=np.int64)
    for tau in range(horizon):
        rows = game.step(rows, seqs[tau], still)
    return rows
