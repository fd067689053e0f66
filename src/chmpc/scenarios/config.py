"""Scenario configuration: TOML tables loaded into frozen, validated dataclasses.

Every section of a scenario file maps to one dataclass below (or a scenario's own); every key
is required and unknown keys are an error, so a typo cannot be silently ignored. Errors are
:class:`chmpc.core.errors.ConfigError` naming the dotted key, e.g. ``reward.collision_penalty``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from chmpc.core.errors import ConfigError
from chmpc.core.validation import require
from chmpc.core.game import GameSpec
from chmpc.scenarios.vehicle import POSITION_LATTICE, time_step_problem

T = TypeVar("T")

CHECK_MODES = ("exact", "between_samples", "sample_instants")
TIE_RULES = ("least_effort", "first")




# -- generic table -> dataclass ---------------------------------------------------------
def build(cls: type[T], table: Any, path: str) -> T:
    """Construct dataclass ``cls`` from a TOML table, strictly.

    Every field without a default must be present, no other key may be, values must have the field's type
    (ints for int fields, numbers for float fields, arrays for tuples, tables for nested
    dataclasses). Errors raised by the dataclass's own validation are re-raised with the
    dotted ``path`` prefixed.
    """
    if not isinstance(table, Mapping):
        raise ConfigError(path or "<file>", f"must be a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    prefix = f"{path}." if path else ""
    for key in table:
        if key not in fields:
            raise ConfigError(f"{prefix}{key}", f"unknown key; expected one of {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name in table:
            kwargs[name] = _convert(hints[name], table[name], f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{prefix}{name}", "missing")
    try:
        return cls(**kwargs)
    except ConfigError as err:
        field = err.field if err.field.startswith(prefix) else f"{prefix}{err.field}"
        raise ConfigError(field, err.problem) from None


def _convert(hint: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return build(hint, value, path)
    if origin is tuple:
        require(isinstance(value, list), path, f"must be an array, got {value!r}")
        (item, _ellipsis) = typing.get_args(hint)
        return tuple(_convert(item, v, f"{path}[{i}]") for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        raise TypeError(f"unsupported annotation {hint!r}")
    if hint is bool:
        require(isinstance(value, bool), path, f"must be true or false, got {value!r}")
        return value
    if hint is int:
        require(isinstance(value, int) and not isinstance(value, bool), path,
                 f"must be an integer, got {value!r}")
        return value
    if hint is float:
        require(isinstance(value, (int, float)) and not isinstance(value, bool), path,
                 f"must be a number, got {value!r}")
        require(math.isfinite(value), path, f"must be finite, got {value!r}")
        return float(value)
    if hint is str:
        require(isinstance(value, str), path, f"must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported annotation {hint!r}")


def _on_grid(x: float, step: float) -> bool:
    return math.isfinite(x) and float(x / step).is_integer()


# -- sections shared by the scenarios ---------------------------------------------------
@dataclass(frozen=True)
class SolverConfig:
    """The decision problem's settings (Eqs. levelk_policy, DM_3, AV_chance)."""

    horizon: int
    discount: float
    epsilon: float
    levels: tuple[int, ...]
    prior: tuple[float, ...]
    temperature: float

    def __post_init__(self) -> None:
        self.to_spec()  # GameSpec validates and names the field

    def to_spec(self) -> GameSpec:
        return GameSpec(horizon=self.horizon, discount=self.discount, epsilon=self.epsilon,
                        levels=self.levels, prior=self.prior, temperature=self.temperature)


@dataclass(frozen=True)
class CarConfig:
    """One car's action set and speed bounds [m/s, m/s^2]."""

    accelerations: tuple[int, ...]
    v_min: int
    v_max: int

    def __post_init__(self) -> None:
        acc = self.accelerations
        require(len(acc) >= 1, "accelerations", "must not be empty")
        require(list(acc) == sorted(set(acc)), "accelerations",
                 f"must be strictly increasing, got {list(acc)}")
        require(0 in acc, "accelerations",
                 f"must contain 0 so that some action is available at every speed, got {list(acc)}")
        require(self.v_min >= 0, "v_min", f"must be >= 0 (no reversing), got {self.v_min}")
        require(self.v_max > self.v_min, "v_max",
                 f"must exceed v_min={self.v_min}, got {self.v_max}")


@dataclass(frozen=True)
class SafetyConfig:
    """How the safe set is checked along a step (see chmpc.scenarios.base.CheckPoints).

    check: "exact" holds the safe set at every instant of each step, in closed form
    (:mod:`chmpc.scenarios.exact`); "between_samples" evaluates it at ``substeps`` equally
    spaced instants of each step along the exact double-integrator path (and at the
    lane-change instant in both lanes), which can miss a brief dip between them;
    "sample_instants" is the paper's check at the end of the step only. ``substeps`` is used by
    "between_samples" (and by "exact" for nothing).
    lane_change_at: the fraction of the step at which a lane change happens.
    car_length, separation_factor: the safe set's distance is separation_factor * l_car
    (1.2 l_car at the intersection, 1.6 l_car longitudinally on the highway).
    """

    check: str
    substeps: int
    lane_change_at: float
    car_length: float
    separation_factor: float

    def __post_init__(self) -> None:
        require(self.check in CHECK_MODES, "check",
                 f"must be one of {list(CHECK_MODES)}, got {self.check!r}")
        require(1 <= self.substeps <= 64, "substeps", f"must lie in [1, 64], got {self.substeps}")
        require(0.0 <= self.lane_change_at <= 1.0, "lane_change_at",
                 f"must lie in [0, 1], got {self.lane_change_at}")
        require(self.car_length > 0.0, "car_length", f"must be > 0, got {self.car_length}")
        require(self.separation_factor > 0.0, "separation_factor",
                 f"must be > 0, got {self.separation_factor}")

    @property
    def separation(self) -> float:
        """The separation distance of the safe set: separation_factor * l_car [m]."""
        return self.separation_factor * self.car_length


@dataclass(frozen=True)
class RewardConfig:
    """Penalties added to the paper's reward in the level-k models.

    R^i(x, u) = paper's R^i(T(x, u)) - collision_penalty * 1[step unsafe]
                - mask_penalty * 1[own acceleration unavailable]
                - 1[i = 2] human_comfort_weight * a_h^2,

    with a_h the human's applied acceleration [m/s^2] over the step (the weight is in reward
    units per (m/s^2)^2). The packaged scenarios
    use human_comfort_weight = 0 (the paper's reward); a positive weight is the game of a
    comfort-minded human (the ``lk2-comfort`` human of :mod:`chmpc.eval.humans`).
    """

    collision_penalty: float
    mask_penalty: float
    human_comfort_weight: float

    def __post_init__(self) -> None:
        require(self.collision_penalty > 0.0, "collision_penalty",
                 f"must be > 0, got {self.collision_penalty}")
        require(self.mask_penalty >= 1000.0, "mask_penalty",
                 f"must be >= 1000 so that masked actions get softmax probability 0, got {self.mask_penalty}")
        require(self.human_comfort_weight >= 0.0, "human_comfort_weight",
                 f"must be >= 0, got {self.human_comfort_weight}")


@dataclass(frozen=True)
class Level0Config:
    """Level-0 plans against the other car frozen in place; how its ties are broken.

    tie_rule: "least_effort" picks, among sequences within ``tie_tolerance`` of the best, the
    one of least total effort (sum of |a| plus lane changes), then the first in order;
    "first" picks the first best sequence. The tolerance is relative: a sequence ties when
    its value is within tie_tolerance * max(1, |best|) of the best.
    """

    tie_rule: str
    tie_tolerance: float

    def __post_init__(self) -> None:
        require(self.tie_rule in TIE_RULES, "tie_rule",
                 f"must be one of {list(TIE_RULES)}, got {self.tie_rule!r}")
        require(0.0 <= self.tie_tolerance < 1.0, "tie_tolerance",
                 f"must lie in [0, 1), got {self.tie_tolerance}")


@dataclass(frozen=True)
class RoadStart:
    """A car's initial position along its road [m] and speed [m/s] (intersection)."""

    position: float
    speed: int

    def __post_init__(self) -> None:
        require(_on_grid(self.position, POSITION_LATTICE), "position",
                 f"must be a multiple of {POSITION_LATTICE} m (the state lattice), got {self.position}")


@dataclass(frozen=True)
class LaneStart:
    """A car's initial x [m], lane ("right" or "left") and speed [m/s] (highway)."""

    x: float
    lane: str
    speed: int

    def __post_init__(self) -> None:
        require(_on_grid(self.x, POSITION_LATTICE), "x",
                 f"must be a multiple of {POSITION_LATTICE} m (the state lattice), got {self.x}")
        require(self.lane in ("right", "left"), "lane",
                 f"must be 'right' or 'left', got {self.lane!r}")


def check_speed(start_speed: int, car: CarConfig, field: str) -> None:
    require(car.v_min <= start_speed <= car.v_max, field,
             f"must lie in [{car.v_min}, {car.v_max}], got {start_speed}")


def check_mask_vs_temperature(reward: RewardConfig, solver: SolverConfig) -> None:
    """A masked action's probability exp(-mask_penalty / temperature) must underflow to 0."""
    require(reward.mask_penalty / solver.temperature >= 1000.0, "reward.mask_penalty",
             f"must be >= 1000 * temperature = {1000.0 * solver.temperature}")


@dataclass(frozen=True)
class EpisodeConfig:
    """Closed-loop length: at most ``steps`` decisions (an episode also ends when done), one
    every ``dt`` seconds (the sampling period of the double integrator, chmpc.scenarios.vehicle)."""

    steps: int
    dt: float

    def __post_init__(self) -> None:
        require(1 <= self.steps <= 1000, "steps", f"must lie in [1, 1000], got {self.steps}")
        require(math.isfinite(self.dt) and self.dt > 0.0, "dt", f"must be a finite number > 0 [s], got {self.dt!r}")


def check_time_step(episode: EpisodeConfig, ego: CarConfig, human: CarConfig) -> None:
    """episode.dt keeps both cars on the state lattice (:func:`chmpc.scenarios.vehicle.time_step_problem`):
    every a dt an integer, every step's position change a multiple of POSITION_LATTICE."""
    for who, car in (("ego", ego), ("human", human)):
        problem = time_step_problem(episode.dt, car.accelerations, car.v_min, car.v_max)
        require(problem is None, "episode.dt",
                f"dt = {episode.dt:g} s does not keep the {who} on the state lattice: {problem}")


@dataclass(frozen=True)
class DrivingConfig:
    """The tables every driving scenario file has, and the checks across them.

    A scenario's config subclasses it: sets ``NAME`` (the file's ``scenario`` must equal it),
    types ``initial`` with its own start dataclass (``ego`` and ``human``, each with a
    ``speed``), adds its road tables (and any other) as fields, and states its own checks
    across tables in :meth:`check_scenario`, which runs before the shared ones.
    """

    NAME: ClassVar[str] = ""

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    initial: Any
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        require(self.scenario == self.NAME, "scenario",
                f"must be {self.NAME!r} for this file, got {self.scenario!r}")
        self.check_scenario()
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        check_speed(self.initial.human.speed, self.human, "initial.human.speed")
        check_mask_vs_temperature(self.reward, self.solver)
        check_time_step(self.episode, self.ego, self.human)

    def check_scenario(self) -> None:
        """The scenario's own checks across its tables (road, start positions); none here."""
