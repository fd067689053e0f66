"""Cars on paths of their own: where they conflict with the ego's, and the sequences clear of them.

The path-velocity decomposition (Kant and Zucker, "Toward efficient trajectory planning: the
path-velocity decomposition", IJRR 1986): two cars that each follow a fixed path conflict
where their footprints overlap, a set of pairs (ego's arc, car's arc) fixed by the paths'
geometry alone; whether they collide then depends only on their progress along the paths in
time. A :class:`PathConflict` is that set, tabulated on a grid of arc lengths, for one car
outside the game (at an intersection: a car turning across or alongside the ego's route, at
any angle, corners cut as the simulator's paths cut them), with the car's speed and
acceleration. :func:`conflict_grid` builds the set from two sampled paths and the cars'
rectangles (overlap of the rectangles grown by a margin, by the separating-axis test);
:func:`clear_of_conflicts` marks, as :func:`chmpc.scenarios.traffic.clear_of_crossing` does for
the game's right-angle crossings, the ego sequences whose progress along the path keeps out
of every car's set through each step and, braking hardest from the horizon's end, for
``after`` s more, each car's acceleration anywhere between two bounds (stopping at 0, never
reversing): the highway-env adapter takes from braking hardest (IDM cars brake hard for each
other inside an intersection) up to holding its speed or its current acceleration if higher
(a car braking now may drive on: an IDM car yielding to another, then starting again).

The ego's progress is its game x (its arc along its route less a fixed origin): the ego
drives its route as the game's ego drives the x axis (a road without lane changes). As with
the other guards, P(safe w.r.t. the human and these cars) = P(safe w.r.t. the human) x
1[clear], so ``decide(..., clear=)`` takes the product of the tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.scenarios.base import DrivingGame
from chmpc.scenarios.traffic import (AFTER, SUBSTEPS, braking_positions, check_instants, cumulative_clear, ego_paths,
                                     predicted_x)


def rectangles_overlap(c1: FloatArray, u1: FloatArray, c2: FloatArray, u2: FloatArray,
                       half1: tuple[float, float], half2: tuple[float, float]) -> BoolArray:
    """Whether rectangles overlap, by the separating-axis test (pairwise over the leading axes):
    centres ``c1``, ``c2`` (..., 2), unit headings ``u1``, ``u2`` (..., 2), half (length, width)
    ``half1``, ``half2``. Touching counts as overlap."""
    n1 = np.stack([-u1[..., 1], u1[..., 0]], axis=-1)
    n2 = np.stack([-u2[..., 1], u2[..., 0]], axis=-1)
    d = c2 - c1
    overlap = np.ones(np.broadcast_shapes(d.shape[:-1], u1.shape[:-1], u2.shape[:-1]), dtype=np.bool_)
    for axis in (u1, n1, u2, n2):
        r1 = half1[0] * np.abs(np.sum(u1 * axis, -1)) + half1[1] * np.abs(np.sum(n1 * axis, -1))
        r2 = half2[0] * np.abs(np.sum(u2 * axis, -1)) + half2[1] * np.abs(np.sum(n2 * axis, -1))
        overlap &= np.abs(np.sum(d * axis, -1)) <= r1 + r2
    return overlap


def conflict_grid(ego_points: FloatArray, ego_headings: FloatArray, car_points: FloatArray,
                  car_headings: FloatArray, size: tuple[float, float] = (5.0, 2.0),
                  margin: float = 0.5) -> BoolArray:
    """blocked[i, j]: the ego at its path's sample i and the car at its sample j overlap, both
    ``size`` (length, width) rectangles along their paths' headings, each grown by ``margin``
    on every side (for the path-following error and the grid's half step). (n_ego, n_car)."""
    if not (np.isfinite(margin) and margin >= 0.0):
        raise ConfigError("margin", f"must be a finite number >= 0, got {margin!r}")
    half = (size[0] / 2 + margin, size[1] / 2 + margin)
    reach = 2.0 * float(np.hypot(*half))
    gap = np.linalg.norm(ego_points[:, None, :] - car_points[None, :, :], axis=2)
    blocked = np.zeros(gap.shape, dtype=np.bool_)
    i, j = np.nonzero(gap <= reach)  # farther apart than two half-diagonals: no overlap
    blocked[i, j] = rectangles_overlap(ego_points[i], ego_headings[i], car_points[j], car_headings[j], half, half)
    return blocked


@dataclass(frozen=True, eq=False)
class PathConflict:
    """One car on its own path: ``blocked[i, j]`` is the conflict set at the ego's game x =
    ``x0 + i step`` and the car's arc ``s0 + j step`` (arcs measured from the car's current
    position, so it is at 0 now), with the car's ``speed`` >= 0 and its acceleration anywhere
    in [``acceleration_low``, ``acceleration_high``] over the time checked: its arc then lies
    between the two constant-acceleration predictions (each stopping at speed 0), and a pair is
    in conflict when any arc between them is. Equal bounds: the one prediction. Pairs off the
    grid are free (the grid covers the paths ahead of both)."""

    x0: float
    s0: float
    step: float
    blocked: BoolArray
    speed: float
    acceleration_low: float
    acceleration_high: float

    def __post_init__(self) -> None:
        for name in ("x0", "s0", "acceleration_low", "acceleration_high"):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(name, f"must be finite, got {getattr(self, name)!r}")
        if self.acceleration_low > self.acceleration_high:
            raise ConfigError("acceleration_low", f"must be <= acceleration_high, got {self.acceleration_low!r} "
                              f"> {self.acceleration_high!r}")
        if not (np.isfinite(self.step) and self.step > 0.0):
            raise ConfigError("step", f"must be a finite number > 0, got {self.step!r}")
        if not (np.isfinite(self.speed) and self.speed >= 0.0):
            raise ConfigError("speed", f"must be a finite number >= 0, got {self.speed!r}")
        blocked = np.asarray(self.blocked)
        if blocked.ndim != 2 or blocked.dtype != np.bool_:
            raise ConfigError("blocked", f"must be a 2-d bool array, got {blocked.dtype} of shape {blocked.shape}")

    @cached_property
    def counts(self) -> np.ndarray:
        """counts[i, j]: the blocked cells of row i before column j (n_ego, n_car + 1), for the
        interval lookups of :meth:`hits`; computed at the first lookup."""
        out = np.zeros((self.blocked.shape[0], self.blocked.shape[1] + 1), dtype=np.int64)
        np.cumsum(self.blocked, axis=1, out=out[:, 1:])
        return out

    def arcs(self, times: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The car's least and greatest arc past where it is at ``times`` [s]: (T,) each."""
        rows = np.array([[0.0, 0.0, self.speed, self.acceleration_low], [0.0, 0.0, self.speed, self.acceleration_high]])
        low, high = predicted_x(rows, np.asarray(times, dtype=np.float64))
        return low, high

    def hits(self, ego_x: FloatArray, car_low: FloatArray, car_high: FloatArray) -> BoolArray:
        """Whether the ego at ``ego_x`` meets the set with the car anywhere in [car_low,
        car_high] (broadcast), each position rounded to the nearest grid point."""
        n_ego, n_car = self.blocked.shape
        i = np.rint((np.asarray(ego_x) - self.x0) / self.step)
        lo = np.rint((np.asarray(car_low) - self.s0) / self.step)
        hi = np.rint((np.asarray(car_high) - self.s0) / self.step)
        i, lo, hi = np.broadcast_arrays(i, lo, hi)
        inside = (i >= 0) & (i < n_ego) & (hi >= 0) & (lo < n_car)
        out = np.zeros(i.shape, dtype=np.bool_)
        row = i[inside].astype(np.intp)
        first = np.clip(lo[inside], 0, n_car - 1).astype(np.intp)
        last = np.clip(hi[inside], 0, n_car - 1).astype(np.intp)
        out[inside] = self.counts[row, last + 1] > self.counts[row, first]
        return out


def clear_of_conflicts(game: DrivingGame, state: FloatArray, horizon: int, conflicts: list[PathConflict],
                       substeps: int = SUBSTEPS, after: float = AFTER) -> BoolArray:
    """clear[k - 1, s]: the ego's sequence s keeps out of every car's conflict set through step
    k, and at the last step for ``after`` s of braking hardest from its end (module docstring):
    a (horizon, |U^1|^N) bool array, cumulative in k."""
    if not isinstance(game, DrivingGame) or game.cars[0].lanes is not None:
        raise ConfigError("conflicts", "needs a driving game without lane changes (the ego on its route)")
    if not all(isinstance(c, PathConflict) for c in conflicts):
        raise ConfigError("conflicts", "must be a list of PathConflict")
    s0 = np.asarray(state, dtype=np.float64).reshape(-1)
    n_seq = game.cars[0].actions.n ** horizon
    if not conflicts:
        return np.ones((horizon, n_seq), dtype=np.bool_)
    ex, _, v_end = ego_paths(game, s0, horizon, substeps)
    car = game.cars[0]
    times = check_instants(car.dt, horizon * substeps, substeps)
    later = check_instants(car.dt, int(np.ceil(after / car.dt * substeps)), substeps)
    xb = braking_positions(game, ex[:, -1], v_end, later)
    bad = np.zeros((n_seq, horizon), dtype=np.bool_)
    for c in conflicts:
        low, high = c.arcs(times)
        bad |= c.hits(ex, low[None, :], high[None, :]).reshape(n_seq, horizon, substeps).any(axis=2)
        low, high = c.arcs(times[-1] + later)
        bad[:, -1] |= c.hits(xb, low[None, :], high[None, :]).any(axis=1)
    return cumulative_clear(bad)


__all__ = ("PathConflict", "clear_of_conflicts", "conflict_grid", "rectangles_overlap")
