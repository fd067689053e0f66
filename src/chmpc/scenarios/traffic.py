"""Cars outside the game: their predicted paths and the ego sequences that keep clear of them.

A simulator's scene holds cars the two-player game does not model: the traffic around the ego
and its human. Each such car is given in the game's frame as a row (x, y, v, a): position
along the road (at the intersection, the arc length along the *ego's* route, for a car on that
route), lateral position, speed and its current acceleration. It is predicted to hold that
acceleration over the horizon, stopping at speed 0 (never reversing): a deterministic,
non-reacting agent. :func:`clear_of_traffic` marks, for every open-loop sequence of the ego's
(C order, as the decision's tables), whether its exact path (Motion.of: the speed bounds, the
lane change at ``safety.lane_change_at`` of its step) keeps the game's separation to every
predicted car through each step:

- a car that starts **ahead** of the ego (x >= the ego's x) must be at least ``separation``
  from it, along the road, whenever they share a lane (a car's centre within a quarter lane of
  a lane's centre occupies that lane, between lanes both);
- a car that starts **behind** the ego binds only in a lane the ego has moved into during the
  horizon (the ego cannot stop a car from running into its back; it must not cut in front of one);
- on a road without lane changes (the intersection) every car given is on the ego's path;
- and at the horizon's end the ego can still **brake behind** every car that binds it then
  and is ahead of it: braking hardest from its end state (to its lowest speed, then holding it), it
  keeps the separation to each such car's continued prediction until it has stopped. A
  sequence that ends too fast too close behind a slower car is not clear, though the collision
  would come after the horizon (the terminal condition of :mod:`chmpc.scenarios.terminal`, for
  these cars);
- with a :class:`~chmpc.scenarios.rss.SafeDistance` ``keep``, also RSS's safe distance: at
  every check instant the bumper gap (centres less ``keep.length``) to each binding car ahead
  is at least d_min for the ego's speed and acceleration then and the car's predicted speed,
  so that a simulator's braking shield of the same distance need not brake below the plan
  (:mod:`chmpc.scenarios.rss`).

Cars that **cross** the ego's path (at an intersection, cars other than the human whose routes
cross the ego's) are given as crossing rows (x, y, v, a) in the game's plane: a car at (x, y)
driving along the game's y axis, as the intersection game's human does (at x its route's
crossing with the ego's path). :func:`clear_of_crossing` marks the ego sequences that keep
the game's separation (the distance between the two positions in the plane, as the game's
safe set) to each such car's prediction through each step and, braking hardest from the
horizon's end (to its lowest speed, then holding it), for ``after`` s more: a sequence that
ends where a crossing car will arrive, too fast to stop short of its path, is not clear.

With the human independent of these predicted cars, P(safe with respect to the human and the
traffic) = P(safe w.r.t. the human) x 1[the sequence is clear of the traffic], so the chance
constraint of DM_3 over both is the tables' safety times this table, exactly
(``decide(..., clear=...)``), as the terminal condition is. The check runs every
``dt / substeps`` s, not in closed form: it is a guard against cars the game's reasoning does
not cover, as good as their constant-acceleration prediction.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray
from chmpc.scenarios.base import DrivingGame, Motion
from chmpc.scenarios.rss import SafeDistance
from chmpc.scenarios.vehicle import action_sequences

#: Check instants per step of the traffic guard (0.05 s at dt = 1 s).
SUBSTEPS = 20


def traffic_rows(traffic: object, name: str = "traffic") -> FloatArray:
    """``traffic`` as a (k, 4) float array of finite (x, y, v, a) rows (k may be 0); errors
    name the argument ``name``."""
    rows = np.asarray(traffic, dtype=np.float64)
    if rows.size == 0:
        return rows.reshape(0, 4)
    if rows.ndim != 2 or rows.shape[1] != 4:
        raise ConfigError(name, f"must be rows (x, y, v, a), got shape {rows.shape}")
    if not np.all(np.isfinite(rows)) or np.any(rows[:, 2] < 0.0):
        raise ConfigError(name, "must be finite rows with speeds >= 0")
    return rows


def ego_paths(game: DrivingGame, state: FloatArray, horizon: int, substeps: int = SUBSTEPS
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The ego's position x and lateral position y along every open-loop sequence
    (:func:`~chmpc.scenarios.vehicle.action_sequences` order), at the instants j dt / substeps,
    j = 1..horizon * substeps: arrays (|U^1|^N, horizon * substeps), y jumping at
    ``lane_change_at`` of a changing step; and each sequence's end speed (|U^1|^N,)."""
    x, y, _, _, v_end = ego_motion(game, state, horizon, substeps)
    return x, y, v_end


def ego_motion(game: DrivingGame, state: FloatArray, horizon: int, substeps: int = SUBSTEPS
               ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`ego_paths` with the speed and the acceleration at each instant: (x, y, v, a, v_end)."""
    car = game.cars[0]
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    seqs = action_sequences(car.actions.n, horizon)
    x = np.full(len(seqs), s[0])
    y = np.full(len(seqs), s[1])
    v = np.full(len(seqs), s[2])
    frac = np.arange(1, substeps + 1) / substeps
    at = float(game.safety.lane_change_at)
    xs, ys, vs, accs = [], [], [], []
    for tau in range(horizon):
        m = Motion.of(car, y, v, seqs[:, tau])
        d = car.dt * frac[None, :]
        xs.append(x[:, None] + v[:, None] * d + 0.5 * m.a[:, None] * d * d)
        ys.append(np.where(frac[None, :] >= at, m.y_new[:, None], y[:, None]))
        vs.append(v[:, None] + m.a[:, None] * d)
        accs.append(np.repeat(m.a[:, None], substeps, axis=1))
        x = x + v * car.dt + 0.5 * m.a * car.dt * car.dt
        v = v + m.a * car.dt
        y = m.y_new
    return (np.concatenate(xs, axis=1), np.concatenate(ys, axis=1), np.concatenate(vs, axis=1),
            np.concatenate(accs, axis=1), v)


def check_instants(dt: float, count: int, substeps: int) -> FloatArray:
    """The check instants j dt / substeps [s], j = 1..count (the first ``substeps`` of them the
    first step's)."""
    return dt * np.arange(1, count + 1) / substeps


def cumulative_clear(bad: BoolArray) -> BoolArray:
    """clear[k - 1, s] from bad[s, k - 1] (a sequence fails within step k): clear through step
    k iff no failure at or before it, (horizon, |U^1|^N)."""
    return ~np.cumsum(bad, axis=1).astype(np.bool_).T


def predicted_x(traffic: FloatArray, times: FloatArray) -> FloatArray:
    """Each car's position at ``times`` [s] holding its acceleration, stopped at speed 0: (k, T)."""
    x, v, a = traffic[:, 0:1], traffic[:, 2:3], traffic[:, 3:4]
    t = times[None, :]
    braking = a < 0.0
    t_stop = np.where(braking, v / np.where(braking, -a, 1.0), np.inf)
    tc = np.minimum(t, t_stop)
    return x + v * tc + 0.5 * a * tc * tc


def predicted_v(traffic: FloatArray, times: FloatArray) -> FloatArray:
    """Each car's speed at ``times`` [s] holding its acceleration, stopped at 0: (k, T)."""
    v, a = traffic[:, 2:3], traffic[:, 3:4]
    return np.maximum(v + a * times[None, :], 0.0)


def lanes_occupied(game: DrivingGame, y: FloatArray) -> BoolArray:
    """Which of the game's two lanes a lateral position occupies: (..., 2); within a quarter
    lane of a centre that lane, between the two such bands both, beyond them neither (a lane
    the game does not have). One lane (always occupied) without lane changes."""
    lanes = game.cars[0].lanes
    y = np.asarray(y, dtype=np.float64)
    if lanes is None:
        return np.ones((*y.shape, 1), dtype=np.bool_)
    centres = np.asarray(lanes, dtype=np.float64)
    quarter = abs(centres[1] - centres[0]) / 4.0
    near = np.abs(y[..., None] - centres) <= quarter
    between = (y > centres.min() + quarter) & (y < centres.max() - quarter)
    return near | between[..., None]


def clear_of_traffic(game: DrivingGame, state: FloatArray, horizon: int, traffic: object,
                     substeps: int = SUBSTEPS, keep: SafeDistance | None = None) -> BoolArray:
    """clear[k - 1, s]: the ego's sequence s keeps clear of every car of ``traffic`` through
    step k (module docstring; with ``keep``, at RSS's safe distance behind each car ahead):
    a (horizon, |U^1|^N) bool array, cumulative in k."""
    if not isinstance(game, DrivingGame):
        raise ConfigError("traffic", f"needs a driving game, got {type(game).__name__}")
    rows = traffic_rows(traffic)
    s0 = np.asarray(state, dtype=np.float64).reshape(-1)
    if len(rows) == 0:
        return np.ones((horizon, game.cars[0].actions.n ** horizon), dtype=np.bool_)
    ex, ey, ev, ea, v_end = ego_motion(game, s0, horizon, substeps)
    times = check_instants(game.cars[0].dt, horizon * substeps, substeps)
    cx = predicted_x(rows, times)                                       # (k, T)
    ego_lanes = lanes_occupied(game, ey)                                 # (S, T, L)
    start_lanes = lanes_occupied(game, s0[1])                            # (L,)
    car_lanes = lanes_occupied(game, rows[:, 1])                         # (k, L)
    shared = ego_lanes[:, None, :, :] & car_lanes[None, :, None, :]      # (S, k, T, L)
    starts_ahead = (rows[:, 0] >= s0[0])[None, :, None]                 # (1, k, 1)
    binds = np.where(starts_ahead, shared.any(axis=-1), (shared & ~start_lanes).any(axis=-1))
    close = np.abs(cx[None, :, :] - ex[:, None, :]) < float(game.separation)  # (S, k, T)
    hit = binds & close
    if keep is not None:
        gap = cx[None, :, :] - ex[:, None, :] - keep.length                  # (S, k, T)
        short = gap < keep.safe_distance(ev[:, None, :], predicted_v(rows, times)[None, :, :], ea[:, None, :])
        hit |= binds & (cx[None, :, :] >= ex[:, None, :]) & short
    bad = hit.any(axis=1).reshape(len(ex), horizon, substeps).any(axis=2)  # (S, N): within step k
    bad[:, -1] |= ~can_brake_behind(game, rows, ex[:, -1], v_end, binds[:, :, -1], times[-1], substeps)
    return cumulative_clear(bad)


#: Seconds after the horizon over which the crossing check follows the ego's braking.
AFTER = 10.0


def clear_of_crossing(game: DrivingGame, state: FloatArray, horizon: int, crossing: object,
                      substeps: int = SUBSTEPS, after: float = AFTER) -> BoolArray:
    """clear[k - 1, s]: the ego's sequence s keeps the game's separation to every crossing car
    of ``crossing`` through step k, and at the last step for ``after`` s of braking hardest from
    its end (module docstring): a (horizon, |U^1|^N) bool array, cumulative in k."""
    if not isinstance(game, DrivingGame):
        raise ConfigError("crossing", f"needs a driving game, got {type(game).__name__}")
    rows = traffic_rows(crossing, "crossing")
    s0 = np.asarray(state, dtype=np.float64).reshape(-1)
    if len(rows) == 0:
        return np.ones((horizon, game.cars[0].actions.n ** horizon), dtype=np.bool_)
    ex, ey, v_end = ego_paths(game, s0, horizon, substeps)
    car = game.cars[0]
    times = check_instants(car.dt, horizon * substeps, substeps)
    sep2 = float(game.separation) ** 2
    along = np.column_stack([rows[:, 1], rows[:, 0], rows[:, 2], rows[:, 3]])  # motion along y
    cy = predicted_x(along, times)                                                        # (k, T)
    near = (ex[:, None, :] - rows[None, :, 0, None]) ** 2 + (ey[:, None, :] - cy[None, :, :]) ** 2 < sep2
    bad = near.any(axis=1).reshape(len(ex), horizon, substeps).any(axis=2)
    later = check_instants(car.dt, int(np.ceil(after / car.dt * substeps)), substeps)  # (T',)
    xb = braking_positions(game, ex[:, -1], v_end, later)                               # (S, T')
    cy_after = predicted_x(along, times[-1] + later)                                     # (k, T')
    near_after = (xb[:, None, :] - rows[None, :, 0, None]) ** 2 + (ey[:, None, -1:] - cy_after[None, :, :]) ** 2 < sep2
    bad[:, -1] |= near_after.any(axis=(1, 2))
    return cumulative_clear(bad)


def braking_positions(game: DrivingGame, x_end: FloatArray, v_end: FloatArray, later: FloatArray) -> FloatArray:
    """The ego's x at ``later`` [s] (T',) past the horizon's end, braking hardest from
    (``x_end``, ``v_end``) (S,) to its lowest speed, then holding it (no braking action: holding
    its speed): (S, T')."""
    car = game.cars[0]
    brake = max(-min(car.actions.accelerations), 0.0)
    stop = (v_end - car.v_min) / brake if brake > 0.0 else np.full(len(x_end), np.inf)
    tb = np.minimum(later[None, :], stop[:, None])
    return x_end[:, None] + v_end[:, None] * tb - 0.5 * brake * tb * tb + car.v_min * (later[None, :] - tb)


def can_brake_behind(game: DrivingGame, traffic: FloatArray, x_end: FloatArray, v_end: FloatArray,
                     binds_end: BoolArray, t_end: float, substeps: int = SUBSTEPS) -> BoolArray:
    """Per ego sequence: braking hardest from its end (x_end, v_end at t_end), to its lowest
    speed, it keeps the separation to every car that binds it at the end (``binds_end`` (S, k):
    the rule of the horizon) and is then ahead of it, each continuing its prediction, until the
    ego's speed is at its lowest (module docstring). True where the ego cannot brake (no
    negative acceleration)."""
    car = game.cars[0]
    brake = -min(car.actions.accelerations)
    n_seq = len(x_end)
    if brake <= 0.0 or len(traffic) == 0:
        return np.ones(n_seq, dtype=np.bool_)
    span = float(np.max(v_end - car.v_min)) / brake
    if span <= 0.0:
        return np.ones(n_seq, dtype=np.bool_)
    after = check_instants(car.dt, int(np.ceil(span / car.dt * substeps)), substeps)  # (T',)
    ex = braking_positions(game, x_end, v_end, after)                                    # (S, T')
    cx = predicted_x(traffic, t_end + after)                                             # (k, T')
    c_end = predicted_x(traffic, np.array([t_end]))[:, 0]                                # (k,)
    ahead = binds_end & (c_end[None, :] >= x_end[:, None])                              # (S, k)
    close = (cx[None, :, :] - ex[:, None, :]) < float(game.separation)                   # (S, k, T')
    return ~(ahead[:, :, None] & close).any(axis=(1, 2))


__all__ = ("AFTER", "SUBSTEPS", "braking_positions", "can_brake_behind", "check_instants", "cumulative_clear", "clear_of_crossing", "clear_of_traffic", "ego_motion", "ego_paths", "lanes_occupied",
           "predicted_v", "predicted_x", "traffic_rows")
