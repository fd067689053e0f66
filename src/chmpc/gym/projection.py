"""A continuous state onto the driving game's lattice, and how far it had to move.

The engine caches states by their bytes, and level 0 enumerates plans from integer speeds, so a
state fed to the models must lie on the game's lattice (:mod:`chmpc.scenarios.vehicle`). A
state from another simulator does not; :func:`project_state` moves it there, coordinate by
coordinate of the row (x1, y1, v1, x2, y2, v2), car by car:

- the position *along* the car's road (the coordinate its heading points along) to the
  nearest multiple of :data:`~chmpc.scenarios.vehicle.POSITION_LATTICE` (0.25 m; halfway
  between two, the even multiple, numpy's rounding);
- the position *across* its road: for a car that may change lanes, the nearest of its lane
  centres (halfway, the right lane); for one that keeps its lane, the coordinate of its lane
  in the scenario's packaged start (a car without lane changes never leaves it, and every
  campaign start keeps it, ``check_start``);
- the speed to the nearest speed of [v_min, v_max] from which the car can brake to v_min
  exactly (:meth:`~chmpc.scenarios.base.CarModel.can_stop`: integers, and with accelerations
  of +-2 m/s^2 from v_min = 0 the even ones, as every campaign start is); halfway, the lower.
  A car at a speed it cannot brake down from would be modelled as unable to stop.

A state already on the lattice (every state of a chmpc episode) is returned bit for bit, with
error 0 (a -0.0 becomes 0.0: the engine tells states apart by their bytes). The error
reported is per coordinate, |observed - projected|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.scenarios import Scenario
from chmpc.scenarios.base import CarModel, DrivingGame, stoppable_speeds
from chmpc.scenarios.vehicle import POSITION_LATTICE

#: The names of a state row's coordinates, in order.
STATE_FIELDS: tuple[str, ...] = ("x1", "y1", "v1", "x2", "y2", "v2")
_POSITIONS, _SPEEDS = (0, 1, 3, 4), (2, 5)


@dataclass(frozen=True)
class Projection:
    """A state on the lattice and the move that put it there.

    ``state``: the projected row; ``observed``: the row as given; ``error``: |observed -
    state| per coordinate; ``position_error`` [m] / ``speed_error`` [m/s]: the largest over the
    four positions / the two speeds; ``exact``: nothing moved.
    """

    state: FloatArray
    observed: FloatArray
    error: FloatArray

    @property
    def position_error(self) -> float:
        return float(self.error[list(_POSITIONS)].max())

    @property
    def speed_error(self) -> float:
        return float(self.error[list(_SPEEDS)].max())

    @property
    def exact(self) -> bool:
        """The observed row was on the lattice already, bit for bit."""
        return self.state.tobytes() == self.observed.tobytes()


def observation_row(obs: object, dim: int = len(STATE_FIELDS)) -> FloatArray:
    """``obs`` as a float64 row of ``dim`` finite numbers (ConfigError("obs", ...) otherwise)."""
    try:
        row = np.array(obs, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError("obs", f"must be {dim} numbers {STATE_FIELDS}, got {obs!r}") from None
    if row.shape != (dim,):
        raise ConfigError("obs", f"must be {dim} numbers {STATE_FIELDS}, got {row.size}")
    if not np.all(np.isfinite(row)):
        raise ConfigError("obs", f"must be finite numbers {STATE_FIELDS}, got {row.tolist()}")
    return row


def along_axis(car: CarModel) -> int:
    """0 (x) or 1 (y): the coordinate the car's heading points along (an axis-aligned road)."""
    hx, hy = car.heading
    if hx * hy != 0.0 or abs(hx) + abs(hy) != 1.0:
        raise ConfigError("scenario", f"the projection needs roads along x or y, got heading {car.heading}")
    return 0 if hx != 0.0 else 1


def nearest(values: FloatArray, target: float) -> float:
    """The entry of ``values`` (sorted ascending) nearest ``target``, the lower one on a tie."""
    i = int(np.argmin(np.abs(values - target)))  # argmin returns the first (lowest) of equal distances
    return float(values[i])


def project_car(car: CarModel, x: float, y: float, v: float, lateral: float) -> tuple[float, float, float]:
    """One car's (x, y, v) on the lattice; ``lateral``: its lane's coordinate if it keeps its lane."""
    pos = [x, y]
    axis = along_axis(car)
    pos[axis] = float(np.round(pos[axis] / POSITION_LATTICE) * POSITION_LATTICE)  # exact: a power of two
    if car.lanes is not None:
        pos[1 - axis] = nearest(np.sort(np.asarray(car.lanes, dtype=np.float64)), pos[1 - axis])
    else:
        pos[1 - axis] = lateral
    speeds = np.array(sorted(stoppable_speeds(car)), dtype=np.float64)
    return pos[0], pos[1], nearest(speeds, v)


def project_state(scenario: Scenario, obs: object) -> Projection:
    """The state row ``obs`` on the lattice of ``scenario``'s driving game (module docstring)."""
    game = scenario.game
    if not isinstance(game, DrivingGame):
        raise ConfigError("scenario", f"the projection is defined for driving games, got {type(game).__name__}")
    row = observation_row(obs, game.state_dim)
    out = np.empty_like(row)
    for i, car in enumerate(game.cars):
        lateral = float(scenario.x0[3 * i + 1 - along_axis(car)])
        out[3 * i: 3 * i + 3] = project_car(car, *row[3 * i: 3 * i + 3], lateral)
    out = out + 0.0  # -0.0 to 0.0: the engine interns states by their bytes
    return Projection(out, row, np.abs(row - out))
