"""The driving games' level-0 planner under the exact check as one compiled loop per state.

``DrivingGame._level0_values`` sums, for every own open-loop sequence, lambda^tau R^i_model of
its steps against the other car frozen at its position (Section V's level 0); with
``check = "exact"`` each step's safety is the closed form of :mod:`chmpc.scenarios.exact`
against a car at rest and the charge follows ``DrivingGame._uncharged``. :func:`level0_totals`
computes the same sums state by state: per prefix node of step tau its start and end
(``PlanTables``), the exact check (:mod:`chmpc.scenarios.exact_kernels`' rows), the samples'
safety at both ends, the reward, then each sequence's total, with every operation in the
numpy path's order, so the totals are the same floats and the tie rule (numpy, on the totals)
picks the same first action.

The scenario's own parts enter as a :class:`KernelSpec` a scenario class states beside its
``progress`` / ``pair_safe`` / ``road_safe`` and their exact forms (``DrivingGame.kernel_spec``):
the pairwise safe set (distance, or the highway's lanes), the road constraint (none, or the
merge section), and the reward R^i as one of a few linear forms. A class that changes any of
those methods below the class stating the spec gets the numpy planner
(``DrivingGame._compiled_level0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.scenarios.exact_kernels import (jit, distance_row_safe, highway_row_safe,
                                           merging_row_safe)

#: The pairwise safe sets: ||s1 - s2|| >= sep (intersection); the highway's (Eq. safety_overtake).
PAIR_DISTANCE, PAIR_HIGHWAY = 0, 1
#: The ego's road constraint: none; the merge section (Eq. safety_merge's second bracket).
ROAD_NONE, ROAD_MERGING = 0, 1
#: R^i(x, y): x; y; c x - y; x + c y (c = ``progress_coef``), each evaluated as written here.
PROGRESS_X, PROGRESS_Y, PROGRESS_CX_MINUS_Y, PROGRESS_X_PLUS_CY = 0, 1, 2, 3


@dataclass(frozen=True)
class KernelSpec:
    """A scenario's safe set and reward in the planner's terms (module docstring).

    pair: PAIR_*, with ``separation`` and for the highway ``lane_width``, ``lane_tol`` and the
    lane-change instant ``lane_change_at``; road: ROAD_*, with ``x_start`` / ``x_end`` of the
    merge section; progress: PROGRESS_* per player (1, 2) with ``progress_coef``."""

    pair: int
    separation: float
    progress: tuple[int, int]
    progress_coef: float = 0.0
    road: int = ROAD_NONE
    lane_width: float = 0.0
    lane_tol: float = 0.0
    lane_change_at: float = 0.0
    x_start: float = 0.0
    x_end: float = 0.0

    def params(self) -> np.ndarray:
        return np.array([self.separation, self.lane_width, self.lane_tol, self.lane_change_at,
                         self.x_start, self.x_end, self.progress_coef], dtype=np.float64)


@jit
def progress_of(kind: int, coef: float, x: float, y: float) -> float:
    if kind == 0:
        return x
    if kind == 1:
        return y
    if kind == 2:
        return coef * x - y
    return x + coef * y


@jit
def pair_sample_safe(kind: int, p: np.ndarray, x1: float, y1: float, x2: float, y2: float) -> bool:
    """The scenario's pair_safe at one instant."""
    if kind == 0:
        dx = x1 - x2
        dy = y1 - y2
        return dx * dx + dy * dy >= p[0] * p[0]
    return (abs(x1 - x2) >= p[0]) or (abs(y1 - y2) >= p[1] - p[2])


@jit
def road_sample_safe(kind: int, p: np.ndarray, x: float, y: float) -> bool:
    """The scenario's road_safe at one instant (MergingGame.road_safe; none: True)."""
    if kind == 0:
        return True
    left = y > p[1]
    if x <= p[4]:
        return not left
    return (x <= p[5]) or left


@jit
def pair_step_safe(kind: int, p: np.ndarray, x1: float, y1: float, v1: float, a1: float, yn1: float, h1x: float,
               h1y: float, x2: float, y2: float, v2: float, a2: float, yn2: float, h2x: float, h2y: float) -> bool:
    """The scenario's exact_pair_safe of one step (car 1's path first)."""
    if kind == 0:
        return distance_row_safe(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, p[0])
    return highway_row_safe(x1, y1, v1, a1, yn1, h1x, x2, y2, v2, a2, yn2, h2x, p[0], p[1], p[2], p[3])


@jit
def level0_totals(player: int, pair: int, road: int, prog: int, p: np.ndarray, x0: np.ndarray, y0: np.ndarray,
                  vidx: np.ndarray, lane0: np.ndarray, lane_y: np.ndarray, xo: np.ndarray, yo: np.ndarray,
                  heading: np.ndarray, other_heading: np.ndarray, dt: float, nodes: np.ndarray,
                  start_disp: np.ndarray, start_speed: np.ndarray, accel: np.ndarray, disp_end: np.ndarray,
                  available: np.ndarray, parity_start: np.ndarray, parity_end: np.ndarray,
                  node_of_sequence: np.ndarray, weights: np.ndarray, collision: float, mask: float,
                  comfort_w: float, total: np.ndarray) -> None:
    """DrivingGame._level0_values (exact check) into ``total`` (M, |U|^N): the tables padded to
    (N, n_speeds, max nodes); ``nodes[tau]`` the nodes of step tau; ``lane0[m]`` -1 without
    lanes; ``weights[tau]`` = lambda^tau; ``comfort_w`` the human's w (0: no comfort term)."""
    hx, hy = heading[0], heading[1]
    ox, oy = other_heading[0], other_heading[1]
    r = np.empty(nodes.max())
    for m in range(len(x0)):
        vi = vidx[m]
        for s in range(total.shape[1]):
            total[m, s] = 0.0
        for tau in range(len(nodes)):
            for j in range(nodes[tau]):
                ds, de = start_disp[tau, vi, j], disp_end[tau, vi, j]
                xs, xe = x0[m] + hx * ds, x0[m] + hx * de
                if lane0[m] < 0:
                    ys = y0[m] + hy * ds
                    yn = ys
                    ye = y0[m] + hy * de
                else:
                    ys = lane_y[lane0[m] ^ parity_start[tau, j]]
                    yn = lane_y[lane0[m] ^ parity_end[tau, j]]
                    ye = yn
                acc = accel[tau, vi, j]
                v_step, a_step = start_speed[tau, vi, j] * dt, acc * dt * dt
                if player == 1:
                    ok = pair_step_safe(pair, p, xs, ys, v_step, a_step, yn, hx, hy, xo[m], yo[m], 0.0, 0.0, yo[m], ox, oy)
                    if road == 1:
                        ok = ok and merging_row_safe(xs, ys, v_step, a_step, yn, hx, p[4], p[5], p[1], p[3])
                    start_ok = pair_sample_safe(pair, p, xs, ys, xo[m], yo[m]) and road_sample_safe(road, p, xs, ys)
                    end_ok = pair_sample_safe(pair, p, xe, ye, xo[m], yo[m]) and road_sample_safe(road, p, xe, ye)
                else:
                    ok = pair_step_safe(pair, p, xo[m], yo[m], 0.0, 0.0, yo[m], ox, oy, xs, ys, v_step, a_step, yn, hx, hy)
                    start_ok = pair_sample_safe(pair, p, xo[m], yo[m], xs, ys)
                    end_ok = pair_sample_safe(pair, p, xo[m], yo[m], xe, ye)
                step_ok = end_ok and (ok or not start_ok)
                value = (progress_of(prog, p[6], xe, ye) - collision * (0.0 if step_ok else 1.0)
                         - mask * (0.0 if available[tau, vi, j] else 1.0))
                if comfort_w != 0.0:
                    value = value - comfort_w * (acc * acc)
                else:
                    value = value - 0.0
                r[j] = value
            w = weights[tau]
            for s in range(total.shape[1]):
                total[m, s] = total[m, s] + w * r[node_of_sequence[tau, s]]
