"""Random initial states of the campaigns: the machinery every scenario's distribution shares.

A scenario's start distribution is a frozen dataclass of closed ranges (lo, hi) around its
packaged default start (which is one of its points), defined in the scenario's own module and
held by its :class:`chmpc.scenarios.definition.ScenarioDef`. Positions are drawn uniformly on
the :data:`chmpc.scenarios.vehicle.START_LATTICE` grid and speeds uniformly among the integers
of their range from which the car can brake to its lowest speed exactly (a multiple of its
acceleration grid away: with accelerations +-2, +-4 and v_min = 0, the even speeds), each
coordinate independently, in the order the fields are listed.

Why the grid: with dt = 1 s and integer speeds and accelerations a position moves by v + a / 2
per step, a multiple of 0.5 m, so every state reached from a start on the 0.5 m grid stays on
it, exactly in binary floating point (see :mod:`chmpc.scenarios.vehicle`); the sampled
episodes then share the default's states and the level-k memo.

:func:`sample_start` checks each draw (:func:`check_start`): speeds within the cars' bounds,
positions on the road and on the lattice, inside the safe set Omega, the task not already over.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.scenarios.vehicle import START_LATTICE

if TYPE_CHECKING:
    from chmpc.scenarios.base import CarModel
    from chmpc.scenarios.registry import Scenario


def check_range(value: object, field: str, integer: bool) -> None:
    """A closed range (lo, hi): numbers, lo <= hi, integers or on the start lattice."""
    ok = isinstance(value, tuple) and len(value) == 2
    if ok:
        lo, hi = value
        kinds = (int,) if integer else (int, float)
        ok = all(isinstance(v, kinds) and not isinstance(v, bool) and math.isfinite(v) for v in value) and lo <= hi
    if not ok:
        kind = "integers" if integer else "numbers"
        raise ConfigError(field, f"must be a range (lo, hi) of {kind} with lo <= hi, got {value!r}")
    if not integer and not all(float(v / START_LATTICE).is_integer() for v in value):
        raise ConfigError(field, f"must lie on the {START_LATTICE} m grid, got {value!r}")


def position_values(lo: float, hi: float) -> list[float]:
    """{lo, lo + 0.5, ..., hi} (exact in floating point): what :func:`draw_position` draws from."""
    n = int(round((hi - lo) / START_LATTICE))
    return [float(lo + START_LATTICE * k) for k in range(n + 1)]


def speed_values(lo: int, hi: int, car: CarModel | None = None) -> list[float]:
    """The integers {lo, ..., hi} from which ``car`` can brake to v_min exactly
    (:meth:`CarModel.can_stop`: with masked accelerations excluded from every decision, a car
    at a speed off its acceleration grid could never stop); every integer when ``car`` is None.
    What :func:`draw_speed` draws from."""
    speeds = [float(v) for v in range(lo, hi + 1) if car is None or car.can_stop(v)]
    if not speeds:
        raise ConfigError("starts", f"no speed in [{lo}, {hi}] from which the car can brake to "
                                    f"v_min = {car.v_min:g} with its unmasked accelerations")
    return speeds


def draw_position(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform on {lo, lo + 0.5, ..., hi} (:func:`position_values`)."""
    values = position_values(lo, hi)
    return values[int(rng.integers(0, len(values)))]


def draw_speed(rng: np.random.Generator, lo: int, hi: int, car: CarModel | None = None) -> float:
    """Uniform on :func:`speed_values`."""
    speeds = speed_values(lo, hi, car)
    return speeds[int(rng.integers(0, len(speeds)))]


class StartDistribution:
    """Shared validation and reporting: every field is a range; ``*_speed`` fields hold integers.

    A subclass (a frozen dataclass) implements :meth:`sample`, :meth:`support`,
    :meth:`positions_along` and :meth:`check_on_road` for its scenario.
    """

    scenario: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            check_range(getattr(self, f.name), f"starts.{self.scenario}.{f.name}",
                        integer=f.name.endswith("speed"))

    def sample(self, rng: np.random.Generator, scenario: Scenario) -> FloatArray:  # pragma: no cover
        """One state row drawn with ``rng`` (lanes and roads from ``scenario``)."""
        raise NotImplementedError

    def support(self, scenario: Scenario) -> FloatArray:  # pragma: no cover
        """Every row :meth:`sample` can draw, each once, shape (M, state_dim): the product of
        the fields' grids in field order, combined as :meth:`sample` combines them."""
        raise NotImplementedError

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:  # pragma: no cover
        """Each car's position along its own road (the coordinates on the start lattice)."""
        raise NotImplementedError

    def check_on_road(self, scenario: Scenario, state: FloatArray) -> None:  # pragma: no cover
        """Raise ConfigError unless both cars stand on their roads (lanes, extent)."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line naming each range, for reports."""
        parts = [f"{f.name} {getattr(self, f.name)[0]:g}..{getattr(self, f.name)[1]:g}" for f in fields(self)]  # type: ignore[arg-type]
        return f"{self.scenario}: " + ", ".join(parts) + f" (uniform, positions on the {START_LATTICE} m grid)"


def sample_start(scenario: Scenario, rng: np.random.Generator,
                 distribution: StartDistribution | None = None) -> FloatArray:
    """One initial state row drawn with ``rng`` from the scenario's campaign distribution (or
    ``distribution``), checked by :func:`check_start`."""
    dist = scenario.definition.starts if distribution is None else distribution
    if dist.scenario != scenario.name:
        raise ConfigError("starts", f"a {dist.scenario!r} distribution cannot start {scenario.name!r}")
    state = dist.sample(rng, scenario)
    check_start(scenario, state, dist)
    return state


def check_start(scenario: Scenario, state: FloatArray, distribution: StartDistribution | None = None) -> None:
    """Raise ConfigError unless ``state`` is a valid start of ``scenario``: on the start lattice
    with integer speeds within both cars' bounds, on the road, in Omega, not done."""
    dist = scenario.definition.starts if distribution is None else distribution
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    game = scenario.game
    if s.shape != (game.state_dim,) or not np.all(np.isfinite(s)):
        raise ConfigError("start", f"must be {game.state_dim} finite numbers, got {s.tolist()}")
    for i, car in enumerate(game.cars):
        v = s[3 * i + 2]
        if not (float(v).is_integer() and car.v_min <= v <= car.v_max):
            raise ConfigError(f"start.{('ego', 'human')[i]}.speed",
                              f"must be an integer in [{car.v_min}, {car.v_max}], got {v}")
        if not car.can_stop(v):
            raise ConfigError(f"start.{('ego', 'human')[i]}.speed",
                              f"{v:g} m/s cannot brake to {car.v_min:g} m/s with the car's unmasked accelerations")
    along = dist.positions_along(s)
    if not all(float(p / START_LATTICE).is_integer() for p in along):
        raise ConfigError("start", f"positions along the roads {along} are not on the {START_LATTICE} m lattice")
    dist.check_on_road(scenario, s)
    if not bool(game.is_safe(s[None, :], 0)[0]):
        raise ConfigError("start", f"{s.tolist()} is outside the safe set Omega")
    if scenario.done(s):
        raise ConfigError("start", f"{s.tolist()} is a state where the episode is already over")
