"""Both players' penalised rewards and the step's safety under the exact check, compiled per entry.

``DrivingGame.rewards_and_step_safety`` computes, for a step (x, u^1, u^2): each car's motion
(``Motion.of``: the mask, the effective acceleration, the lane after u), x' (``moved``), the
exact check of the step (the scenario's ``exact_pair_safe`` and ``exact_road_safe``), the
samples' safety at x and x' and R^i_model (module docstring of :mod:`chmpc.scenarios.base`).
:func:`rewards_and_safety` does the same per entry in one loop, each operation in the numpy
path's order, with the scenario's parts from its :class:`~chmpc.scenarios.level0_kernels.KernelSpec`
(``tests/scenarios/test_reward_parts.py`` holds it to the numpy rewards bit for bit).
"""

from __future__ import annotations

import numpy as np

from chmpc.scenarios.exact_kernels import jit, merging_row_safe
from chmpc.scenarios.level0_kernels import pair_sample_safe, pair_step_safe, progress_of, road_sample_safe


@jit
def _motion(v: float, a_req: float, v_min: float, v_max: float, dt: float) -> tuple[bool, float]:
    """(feasible, effective_acceleration) of one entry (chmpc.scenarios.vehicle)."""
    nxt = v + a_req * dt
    avail = (nxt >= v_min) and (nxt <= v_max)
    clipped = nxt if nxt != nxt else (v_min if nxt < v_min else (v_max if nxt > v_max else nxt))
    return avail, (clipped - v) / dt


@jit
def _lane_after(y: float, change: bool, lanes: np.ndarray) -> float:
    """toggle_lane of one entry (lanes: right y, left y)."""
    if not change:
        return y
    return lanes[1] if abs(y - lanes[0]) < abs(y - lanes[1]) else lanes[0]


@jit
def rewards_and_safety(pair: int, road: int, prog1: int, prog2: int, p: np.ndarray, s: np.ndarray,
                       u1: np.ndarray, u2: np.ndarray, acc1: np.ndarray, chg1: np.ndarray, acc2: np.ndarray,
                       chg2: np.ndarray, bounds: np.ndarray, lanes1: np.ndarray, lanes2: np.ndarray,
                       heading: np.ndarray, dt: float, collision: float, mask: float, comfort_w: float,
                       r1: np.ndarray, r2: np.ndarray, safe: np.ndarray) -> None:
    """(R^1_model, R^2_model, step safety) of every row of ``s`` (M, 6) under (u1, u2) into
    r1, r2, safe. acc / chg: each car's accelerations and lane-change flags per action;
    bounds: (v_min 1, v_max 1, v_min 2, v_max 2); lanes: (right y, left y), NaN without lanes;
    heading: (h1x, h1y, h2x, h2y); comfort_w: the human's w (0: none)."""
    h1x, h1y, h2x, h2y = heading[0], heading[1], heading[2], heading[3]
    for m in range(s.shape[0]):
        x1, y1, v1, x2, y2, v2 = s[m, 0], s[m, 1], s[m, 2], s[m, 3], s[m, 4], s[m, 5]
        avail1, a1 = _motion(v1, acc1[u1[m]], bounds[0], bounds[1], dt)
        avail2, a2 = _motion(v2, acc2[u2[m]], bounds[2], bounds[3], dt)
        yn1 = y1 if lanes1[0] != lanes1[0] else _lane_after(y1, chg1[u1[m]], lanes1)
        yn2 = y2 if lanes2[0] != lanes2[0] else _lane_after(y2, chg2[u2[m]], lanes2)
        vs1, as1 = v1 * dt, a1 * dt * dt  # step units (StepPath.of_motion)
        vs2, as2 = v2 * dt, a2 * dt * dt
        pair_ok = pair_step_safe(pair, p, x1, y1, vs1, as1, yn1, h1x, h1y, x2, y2, vs2, as2, yn2, h2x, h2y)
        road_ok = True if road == 0 else merging_row_safe(x1, y1, vs1, as1, yn1, h1x, p[4], p[5], p[1], p[3])
        d1 = vs1 * 1.0 + 0.5 * as1 * 1.0 * 1.0  # displacement(v, a, 1.0, dt): path_along's order
        d2 = vs2 * 1.0 + 0.5 * as2 * 1.0 * 1.0
        nx1, ny1 = x1 + h1x * d1, yn1 + h1y * d1
        nx2, ny2 = x2 + h2x * d2, yn2 + h2y * d2
        pair_start = pair_sample_safe(pair, p, x1, y1, x2, y2)
        pair_end = pair_sample_safe(pair, p, nx1, ny1, nx2, ny2)
        ok1 = (pair_end and road_sample_safe(road, p, nx1, ny1)) and (
            (pair_ok and road_ok) or not (pair_start and road_sample_safe(road, p, x1, y1)))
        ok2 = pair_end and (pair_ok or not pair_start)
        r1[m] = (progress_of(prog1, p[6], nx1, ny1) - collision * (0.0 if ok1 else 1.0)
                 - mask * (0.0 if avail1 else 1.0)) - 0.0
        value = progress_of(prog2, p[6], nx2, ny2) - collision * (0.0 if ok2 else 1.0) - mask * (0.0 if avail2 else 1.0)
        r2[m] = value - comfort_w * (a2 * a2) if comfort_w != 0.0 else value - 0.0
        safe[m] = pair_ok and road_ok
