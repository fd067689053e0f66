"""The human drivers of the evaluation campaigns: inside and outside the ego's model set.

Names (:data:`HUMAN_NAMES`):

- ``"0"``, ``"1"``, ``"2"``, ``"3"``: a level-k human of the ego's own hierarchy,
  u^2 ~ pi^{2,k}(x) (Eq. levelk_policy, Eq. disturbance), from the ego's LevelKModels;
- ``"idm"``: the Intelligent Driver Model (Treiber, Hennecke and Helbing, Phys. Rev. E 62,
  1805, 2000) with highway-env's default parameters, keeping its lane on the highway and
  with a gap-acceptance rule at the intersection (:class:`IDMHuman`);
- ``"lk2-cold"``: a level-2 human of a *different* hierarchy, built on the same game with
  softmax temperature 0.25 instead of the scenario's (a sharper, more rational driver);
- ``"lk2-bold"``: a level-2 human of a hierarchy whose collision penalty C is half the
  scenario's (a driver that accepts more risk).

The last three are outside the ego's model set: no level of the ego's K is their true level
(:func:`human_true_level` is None), so the oracle ego is undefined against them and the time
to identify the level is not measured.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from chmpc.scenarios import Scenario, load_scenario
from chmpc.scenarios.base import CarModel
from chmpc.scenarios.definition import LeaderRule
from chmpc.scenarios.vehicle import feasible
from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman
from chmpc.core.validation import parse_names

#: The level-k humans of the ego's own hierarchy, by name.
LEVEL_HUMANS: dict[str, int] = {"0": 0, "1": 1, "2": 2, "3": 3}

#: Level-2 humans of another hierarchy on the same game: name -> model variant.
VARIANT_HUMANS: dict[str, str] = {"lk2-cold": "cold", "lk2-bold": "bold"}

HUMAN_NAMES: tuple[str, ...] = (*LEVEL_HUMANS, "idm", *VARIANT_HUMANS)

#: Model variants: "default" is the packaged scenario; the others change only the level-k
#: models' settings (see :func:`variant_overrides`).
VARIANTS: tuple[str, ...] = ("default", "cold", "bold")

#: Softmax temperature of the "cold" variant (the packaged scenarios use 1.0).
COLD_TEMPERATURE = 0.25
#: Factor on the collision penalty C of the "bold" variant.
BOLD_PENALTY_FACTOR = 0.5


# -- model variants -------------------------------------------------------------------------
class ModelSource(Protocol):
    """Where a human of another model variant gets its scenario and (shared) level-k models."""

    def get(self, scenario: str, variant: str = "default") -> tuple[Scenario, LevelKModels]: ...


def variant_overrides(variant: str, base: Scenario) -> dict[str, Any]:
    """The ``load_scenario`` overrides of a model variant of the packaged scenario ``base``.

    "default": none; "cold": solver.temperature = 0.25; "bold": reward.collision_penalty =
    C / 2 (C the scenario's own). Each changes the level-k models only: the state layout, the
    dynamics, the action sets and the safe set stay those of ``base`` (see
    :func:`check_compatible`).
    """
    if variant == "default":
        return {}
    if variant == "cold":
        return {"solver": {"temperature": COLD_TEMPERATURE}}
    if variant == "bold":
        penalty = BOLD_PENALTY_FACTOR * base.config.reward.collision_penalty
        return {"reward": {"collision_penalty": penalty}}
    raise ConfigError("variant", f"unknown model variant {variant!r}; expected one of {list(VARIANTS)}")


def load_variant(name: str, variant: str, base: Scenario | None = None) -> Scenario:
    """The scenario ``name`` with a model variant's overrides, checked compatible with the default."""
    base = load_scenario(name) if base is None else base
    if variant == "default":
        return base
    scenario = load_scenario(name, variant_overrides(variant, base))
    check_compatible(base, scenario)
    return scenario


def check_compatible(base: Scenario, other: Scenario) -> None:
    """Raise ConfigError unless ``other`` plays on the same game as ``base``: the same
    scenario kind, state layout, action sets, speed bounds, roads, safe-set checks and start;
    only the solver settings and the reward penalties may differ."""
    problems = []
    if base.name != other.name or type(base.game) is not type(other.game):
        problems.append(f"scenario {other.name!r} is not {base.name!r}")
    elif base.game.state_dim != other.game.state_dim or base.game.n_actions != other.game.n_actions:
        problems.append("state layout or number of actions differs")
    elif base.game.cars != other.game.cars:
        problems.append("the cars (action sets, speed bounds, lanes) differ")
    else:
        same_rest = dataclasses.replace(other.config, solver=base.config.solver,
                                        reward=base.config.reward) == base.config
        if not same_rest:
            problems.append("the game differs in more than the solver settings and the reward penalties")
    if problems:
        raise ConfigError("variant", f"not compatible with the default {base.name!r} game: {problems[0]}")


# -- level-k humans -------------------------------------------------------------------------
class VariantLevelKHuman:
    """A level-k human of another hierarchy (model variant) on the same game.

    u^2 ~ pi^{2,k}_variant(x), with pi_variant the level-k models of the variant's game and
    spec. ``level`` is None: the human is outside the ego's model set; ``nominal_level`` is
    its level in its own hierarchy.
    """

    level = None

    def __init__(self, models: LevelKModels, nominal_level: int, variant: str) -> None:
        self._inner = LevelKHuman(models, nominal_level)
        self.nominal_level = int(nominal_level)
        self.variant = variant

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        return self._inner.act(state, rng)


# -- the Intelligent Driver Model -----------------------------------------------------------
@dataclass(frozen=True)
class IDMParams:
    """Parameters of the Intelligent Driver Model and of its intersection gap acceptance.

    IDM (Treiber, Hennecke and Helbing 2000):

        a_IDM = a [1 - (v / v0)^delta - (s* / s)^2],
        s*    = s0 + max(0, v T + v dv / (2 sqrt(a b))),

    with s the bumper-to-bumper gap to the leader and dv = v - v_leader its approach rate.
    Defaults are highway-env's ``IDMVehicle`` (Leurent, highway-env, 2018):
    a = COMFORT_ACC_MAX = 3 m/s^2, b = -COMFORT_ACC_MIN = 5 m/s^2, T = TIME_WANTED = 1.5 s,
    delta = DELTA = 4, s0 = DISTANCE_WANTED = 5 m. The desired speed v0 is the human car's
    top speed v_max (``desired_speed=None``), the speed the scenario lets it reach.

    critical_gap t_c [s]: at the intersection the human yields (treats the conflict zone as a
    stopped car) when the ego would reach the zone within t_c; 6.5 s is the Highway Capacity
    Manual's base critical headway for a minor-street through movement across a two-lane
    major street (HCM 2010, Exhibit 19-10): a cautious, stop-sign-like acceptance.
    """

    comfort_accel: float = 3.0
    comfort_decel: float = 5.0
    time_headway: float = 1.5
    delta: float = 4.0
    min_gap: float = 5.0
    desired_speed: float | None = None
    critical_gap: float = 6.5

    def __post_init__(self) -> None:
        for name in ("comfort_accel", "comfort_decel", "time_headway", "delta", "critical_gap"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"idm.{name}", f"must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.min_gap) and self.min_gap >= 0.0):
            raise ConfigError("idm.min_gap", f"must be a finite number >= 0, got {self.min_gap!r}")
        if self.desired_speed is not None and not (math.isfinite(self.desired_speed) and self.desired_speed > 0.0):
            raise ConfigError("idm.desired_speed", f"must be None or > 0, got {self.desired_speed!r}")


def idm_acceleration(v: float, v0: float, params: IDMParams, gap: float | None = None,
                     v_leader: float = 0.0) -> float:
    """The IDM acceleration [m/s^2] at speed v with desired speed v0 (see :class:`IDMParams`).

    ``gap`` is the bumper-to-bumper distance to the leader (None: free road); a gap <= 0
    (the leader overlaps) returns -inf, the strongest braking available.
    """
    a = params.comfort_accel
    free = a * (1.0 - (max(v, 0.0) / v0) ** params.delta)
    if gap is None:
        return free
    if gap <= 0.0:
        return -math.inf
    dv = v - v_leader
    s_star = params.min_gap + max(0.0, v * params.time_headway
                                  + v * dv / (2.0 * math.sqrt(a * params.comfort_decel)))
    return free - a * (s_star / gap) ** 2


def snap_action(car: CarModel, v: float, accel: float) -> int:
    """The admissible action nearest to a continuous acceleration.

    Admissible: keeps the lane (no lane change) and its acceleration is not masked at speed
    v (v + a dt in [v_min, v_max], so the next state stays on the lattice). The IDM's law is
    continuous [m/s^2]; the snapped acceleration is held for the car's step of dt seconds
    (``car.dt``), as every action of the game is. Nearest: least
    |a_u - accel|; ties go to the smaller acceleration (the more cautious). The set is never
    empty: every action set holds a = 0 and v lies within the bounds.
    """
    acc = car.actions.accel_array
    ok = feasible(np.full_like(acc, float(v)), acc, car.v_min, car.v_max, car.dt) & ~car.actions.change_array
    idx = np.flatnonzero(ok)
    if not len(idx):
        raise ValueError(f"no admissible action at speed {v} (is it within [{car.v_min}, {car.v_max}]?)")
    target = float(np.clip(accel, acc[idx].min(), acc[idx].max()))  # -inf / +inf to the extremes
    dist = np.abs(acc[idx] - target)
    best = idx[dist == dist.min()]
    return int(best[np.argmin(acc[best])])


class IDMHuman:
    """The human as an Intelligent Driver Model, snapped to its admissible actions.

    Whom it follows, and at what gap, is its scenario's leader rule
    (:attr:`chmpc.scenarios.ScenarioDef.idm_leader`): on the highway (overtaking, merging)
    the human keeps its lane and follows the ego when the ego is ahead in its lane; at the
    intersection it accepts or rejects the gap before the ego (yielding means following a
    virtual stopped car at the edge of its conflict zone). The IDM acceleration is snapped
    by :func:`snap_action`. The human is deterministic; ``act`` ignores the Generator.
    """

    level = None

    def __init__(self, scenario: Scenario, params: IDMParams = IDMParams()) -> None:
        self.game = scenario.game
        self.leader: LeaderRule = scenario.definition.idm_leader
        self.params = params
        self.car = self.game.cars[1]
        self.v0 = float(self.car.v_max if params.desired_speed is None else params.desired_speed)

    def acceleration(self, state: FloatArray) -> float:
        """The continuous IDM acceleration at a state row (x1, y1, v1, x2, y2, v2)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        gap, v_lead = self.leader(self.game, s, self.params)
        return idm_acceleration(float(s[5]), self.v0, self.params, gap, v_lead)

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        return snap_action(self.car, float(s[5]), self.acceleration(s))


# -- names ----------------------------------------------------------------------------------
def human_true_level(name: str) -> int | None:
    """The human's level in the ego's hierarchy (None for humans outside the model set)."""
    _check_name(name)
    return LEVEL_HUMANS.get(name)


def human_variant(name: str) -> str:
    """The model variant a human's behaviour comes from ("default" for levels 0-3 and idm)."""
    _check_name(name)
    return VARIANT_HUMANS.get(name, "default")


def make_human(name: str, scenario: Scenario, models: LevelKModels,
               source: ModelSource | None = None) -> LevelKHuman | IDMHuman | VariantLevelKHuman:
    """The named human (see the module docstring) for ``scenario``.

    ``models`` are the ego's level-k models (used by the level-k humans). A variant human
    takes its own models from ``source`` (so they are shared across episodes), or builds
    fresh ones when ``source`` is None.
    """
    _check_name(name)
    if name in LEVEL_HUMANS:
        return LevelKHuman(models, LEVEL_HUMANS[name])
    if name == "idm":
        return IDMHuman(scenario)
    variant = VARIANT_HUMANS[name]
    if source is not None:
        _, variant_models = source.get(scenario.name, variant)
    else:
        other = load_variant(scenario.name, variant)
        variant_models = LevelKModels(other.game, other.spec)
    return VariantLevelKHuman(variant_models, 2, variant)


def parse_humans(text: str) -> tuple[str, ...]:
    """Comma-separated human names, e.g. "1,2,idm", validated (ConfigError naming a bad one)."""
    return parse_names(text, HUMAN_NAMES, "humans", "human")


def _check_name(name: str) -> None:
    if name not in HUMAN_NAMES:
        raise ConfigError("human", f"unknown human {name!r}; expected one of {list(HUMAN_NAMES)}")




__all__ = [
    "BOLD_PENALTY_FACTOR", "COLD_TEMPERATURE", "HUMAN_NAMES", "IDMHuman", "IDMParams",
    "LEVEL_HUMANS", "ModelSource", "VARIANTS", "VARIANT_HUMANS", "VariantLevelKHuman",
    "check_compatible", "human_true_level", "human_variant",
    "idm_acceleration", "load_variant", "make_human", "parse_humans", "snap_action",
    "variant_overrides",
]
