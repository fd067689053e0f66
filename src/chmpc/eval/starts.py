"""Random initial states of the campaigns: a documented distribution per scenario.

Each scenario's distribution is a frozen dataclass of closed ranges around the packaged
default start (which is one of its points). Positions are drawn uniformly on a 0.5 m grid and
speeds uniformly among the integers of their range, each coordinate independently, in the
order the fields are listed:

- intersection (:class:`IntersectionStarts`): the ego ``ego_distance`` in [18, 32] m before
  the conflict point, the human ``ego_distance + human_offset`` (offset in [-4, 4] m), speeds
  in [5, 8] m/s each (default 25 m, offset 0, 8 and 8 m/s);
- overtaking (:class:`OvertakingStarts`): the human at x = 0 in the right lane, the ego
  ``gap`` in [2, 12] m behind it in the passing lane; ego speed in [9, 12] m/s, human speed
  in [6, 9] m/s (default gap 6 m, 10 and 8 m/s);
- merging (:class:`MergingStarts`): the ego at ``ego_x`` in [-4, 4] m in the right lane, the
  human at ``ego_x + human_offset`` (offset in [-6, 6] m) in the left lane; speeds in
  [6, 10] m/s each (default x = 0, offset 0, 8 and 8 m/s).

Why these numbers: every start is a genuine interaction (both cars reach the conflict
together within a few seconds) from which the ego can still brake to a stop before the
conflict (4 m/s^2 from 8 m/s takes 8 m at the intersection), and they span the grids of
:mod:`chmpc.studies.robustness` with some room.

The lattice: with dt = 1 s and integer speeds and accelerations a position moves by
v + a / 2 per step, a multiple of 0.5 m, so every state reached from a start on the 0.5 m
grid stays on it, exactly in binary floating point (see :mod:`chmpc.scenarios.vehicle`); the
configs accept any multiple of 0.25 m, and the default starts lie on the 0.5 m grid, so the
sampled episodes share the default's states and the level-k memo.

:func:`sample_start` checks each draw: speeds within the cars' bounds, positions on the
road, inside the safe set Omega, and the task not already over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from chmpc.scenarios import Scenario, load_scenario
from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray

#: The grid of sampled positions [m].
POSITION_STEP = 0.5


def _check_range(value: object, field: str, integer: bool) -> None:
    """A closed range (lo, hi): numbers, lo <= hi, integers or on the 0.5 m grid."""
    ok = isinstance(value, tuple) and len(value) == 2
    if ok:
        lo, hi = value
        kinds = (int,) if integer else (int, float)
        ok = all(isinstance(v, kinds) and not isinstance(v, bool) and math.isfinite(v) for v in value) and lo <= hi
    if not ok:
        kind = "integers" if integer else "numbers"
        raise ConfigError(field, f"must be a range (lo, hi) of {kind} with lo <= hi, got {value!r}")
    if not integer and not all(float(v / POSITION_STEP).is_integer() for v in value):
        raise ConfigError(field, f"must lie on the {POSITION_STEP} m grid, got {value!r}")


def draw_position(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform on {lo, lo + 0.5, ..., hi} (exact in floating point)."""
    n = int(round((hi - lo) / POSITION_STEP))
    return float(lo + POSITION_STEP * int(rng.integers(0, n + 1)))


def draw_speed(rng: np.random.Generator, lo: int, hi: int) -> float:
    """Uniform on the integers {lo, ..., hi}."""
    return float(int(rng.integers(lo, hi + 1)))


class StartDistribution:
    """Shared validation: every field is a range; speed fields (``*_speed``) hold integers."""

    scenario: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            _check_range(getattr(self, f.name), f"starts.{self.scenario}.{f.name}",
                         integer=f.name.endswith("speed"))

    def sample(self, rng: np.random.Generator, scenario: Scenario) -> FloatArray:  # pragma: no cover
        """One state row drawn with ``rng`` (lanes and roads from ``scenario``)."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line naming each range, for reports."""
        parts = [f"{f.name} {getattr(self, f.name)[0]:g}..{getattr(self, f.name)[1]:g}" for f in fields(self)]  # type: ignore[arg-type]
        return f"{self.scenario}: " + ", ".join(parts) + " (uniform, positions on the 0.5 m grid)"


@dataclass(frozen=True)
class IntersectionStarts(StartDistribution):
    """Intersection: distances before the conflict point [m] and speeds [m/s] (module docstring)."""

    scenario: ClassVar[str] = "intersection"
    ego_distance: tuple[float, float] = (18.0, 32.0)
    human_offset: tuple[float, float] = (-4.0, 4.0)
    ego_speed: tuple[int, int] = (5, 8)
    human_speed: tuple[int, int] = (5, 8)

    def sample(self, rng: np.random.Generator, scenario: Scenario) -> FloatArray:
        d1 = draw_position(rng, *self.ego_distance)
        d2 = d1 + draw_position(rng, *self.human_offset)
        v1 = draw_speed(rng, *self.ego_speed)
        v2 = draw_speed(rng, *self.human_speed)
        return np.array([-d1, 0.0, v1, 0.0, -d2, v2])


@dataclass(frozen=True)
class OvertakingStarts(StartDistribution):
    """Overtaking: the ego's gap behind the human [m] and speeds [m/s] (module docstring)."""

    scenario: ClassVar[str] = "overtaking"
    gap: tuple[float, float] = (2.0, 12.0)
    ego_speed: tuple[int, int] = (9, 12)
    human_speed: tuple[int, int] = (6, 9)

    def sample(self, rng: np.random.Generator, scenario: Scenario) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        g = draw_position(rng, *self.gap)
        v1 = draw_speed(rng, *self.ego_speed)
        v2 = draw_speed(rng, *self.human_speed)
        return np.array([-g, left, v1, 0.0, right, v2])


@dataclass(frozen=True)
class MergingStarts(StartDistribution):
    """Merging: the ego's x, the human's offset from it [m] and speeds [m/s] (module docstring)."""

    scenario: ClassVar[str] = "merging"
    ego_x: tuple[float, float] = (-4.0, 4.0)
    human_offset: tuple[float, float] = (-6.0, 6.0)
    ego_speed: tuple[int, int] = (6, 10)
    human_speed: tuple[int, int] = (6, 10)

    def sample(self, rng: np.random.Generator, scenario: Scenario) -> FloatArray:
        right, left = scenario.game.highway.lane_centres
        x1 = draw_position(rng, *self.ego_x)
        x2 = x1 + draw_position(rng, *self.human_offset)
        v1 = draw_speed(rng, *self.ego_speed)
        v2 = draw_speed(rng, *self.human_speed)
        return np.array([x1, right, v1, x2, left, v2])


#: The campaigns' start distribution of each scenario.
START_DISTRIBUTIONS: dict[str, StartDistribution] = {
    "intersection": IntersectionStarts(),
    "overtaking": OvertakingStarts(),
    "merging": MergingStarts(),
}


def start_distribution(name: str) -> StartDistribution:
    """The documented start distribution of a scenario."""
    if name not in START_DISTRIBUTIONS:
        raise ConfigError("scenario", f"unknown scenario {name!r}; expected one of {list(START_DISTRIBUTIONS)}")
    return START_DISTRIBUTIONS[name]


def sample_start(scenario_name: str, rng: np.random.Generator, scenario: Scenario | None = None,
                 distribution: StartDistribution | None = None) -> FloatArray:
    """One initial state row (x1, y1, v1, x2, y2, v2) drawn with ``rng``, checked by
    :func:`check_start` against ``scenario`` (the packaged one when None)."""
    dist = start_distribution(scenario_name) if distribution is None else distribution
    if dist.scenario != scenario_name:
        raise ConfigError("starts", f"a {dist.scenario!r} distribution cannot start {scenario_name!r}")
    scenario = load_scenario(scenario_name) if scenario is None else scenario
    state = dist.sample(rng, scenario)
    check_start(scenario, state)
    return state


def check_start(scenario: Scenario, state: FloatArray) -> None:
    """Raise ConfigError unless ``state`` is a valid start of ``scenario``: on the 0.5 m
    lattice with integer speeds within both cars' bounds, on the road, in Omega, not done."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    game = scenario.game
    if s.shape != (game.state_dim,) or not np.all(np.isfinite(s)):
        raise ConfigError("start", f"must be {game.state_dim} finite numbers, got {s.tolist()}")
    for i, car in enumerate(game.cars):
        v = s[3 * i + 2]
        if not (float(v).is_integer() and car.v_min <= v <= car.v_max):
            raise ConfigError(f"start.{('ego', 'human')[i]}.speed",
                              f"must be an integer in [{car.v_min}, {car.v_max}], got {v}")
    along = (s[0], s[4]) if scenario.name == "intersection" else (s[0], s[3])
    if not all(float(p / POSITION_STEP).is_integer() for p in along):
        raise ConfigError("start", f"positions along the roads {along} are not on the {POSITION_STEP} m lattice")
    _check_on_road(scenario, s)
    if not bool(game.is_safe(s[None, :], 0)[0]):
        raise ConfigError("start", f"{s.tolist()} is outside the safe set Omega")
    if scenario.done(s):
        raise ConfigError("start", f"{s.tolist()} is a state where the episode is already over")


def _check_on_road(scenario: Scenario, s: FloatArray) -> None:
    if scenario.name == "intersection":
        approach = scenario.game.road.approach
        if not (s[1] == 0.0 and s[3] == 0.0 and abs(s[0]) <= approach and abs(s[4]) <= approach):
            raise ConfigError("start", f"{s.tolist()} is not on the two roads (within +-{approach} m)")
        return
    highway = scenario.game.highway
    for i, who in ((0, "ego"), (3, "human")):
        if not highway.x_min <= s[i] <= highway.x_max:
            raise ConfigError(f"start.{who}.x", f"must lie in [{highway.x_min}, {highway.x_max}], got {s[i]}")
        if min(abs(s[i + 1] - c) for c in highway.lane_centres) > 1e-9:
            raise ConfigError(f"start.{who}.y", f"must be a lane centre {highway.lane_centres}, got {s[i + 1]}")
    if s[4] != scenario.x0[4]:
        raise ConfigError("start.human.y", f"the human starts in its packaged lane (y = {scenario.x0[4]}), got {s[4]}")


__all__ = ["IntersectionStarts", "MergingStarts", "OvertakingStarts", "POSITION_STEP",
           "START_DISTRIBUTIONS", "StartDistribution", "check_start", "draw_position", "draw_speed",
           "sample_start", "start_distribution"]
