"""The three highway-env environments the CH controller drives, on highway-env's own roads and
IDM/MOBIL cars.

- :class:`StraightIntersectionEnv`: ``intersection-v0`` (:class:`~highway_env.envs.IntersectionEnv`)
  with the ego going **straight through** (``destination = "o2"``; highway-env's default "o1"
  is a left turn, which the chmpc intersection game does not model) and the other cars of
  :class:`~chmpc.adapters.highway_env.control.IntersectionIDMVehicle` (the environment's
  class-attribute writes land on that subclass, not on IDMVehicle for the whole process).
- :class:`OvertakingHighwayEnv`: ``highway-v0`` (:class:`~highway_env.envs.HighwayEnv`) on
  two lanes: the ego at 25 m/s, highway-env's slower IDM/MOBIL car ahead (21-24 m/s), both
  placed by highway-env's own ``create_random``; the task is to pass it and get back into its
  lane ahead of it.
- :class:`RampMergeEnv`: the ego is the merging car. ``merge-v0`` always puts the ego on the
  main road (no configuration moves it), so this environment keeps ``merge-v0``'s road
  (:meth:`~highway_env.envs.MergeEnv._make_road`: two main lanes, the ramp j-k-b and its
  80 m parallel section b-c ending in an obstacle at x = 310 m) and places the ego on the ramp
  and an IDM/MOBIL car on the main road's right lane, at the paper's speeds (6-10 m/s).

Each takes ``config["ego"]``: ``"commanded"`` (the ego is a
:class:`~chmpc.adapters.highway_env.control.CommandedVehicle`, its action a row (a, change
lane); the CH and constant-speed egos) or ``"idm"`` (highway-env's own IDM/MOBIL driver,
action ignored), and ``config["density"]``: a named traffic preset of :data:`DENSITIES`
(its keys set over the configuration; ``None`` leaves the keys as given).
:func:`make_env` builds one; the classes are also registered with Gymnasium as
``chmpc-highway/Intersection-v0``, ``chmpc-highway/Overtaking-v0``, ``chmpc-highway/Merging-v0``.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry
from highway_env import utils
from highway_env.envs.common.observation import observation_factory
from highway_env.envs.highway_env import HighwayEnv
from highway_env.envs.intersection_env import IntersectionEnv
from highway_env.envs.merge_env import MergeEnv
from highway_env.vehicle.graphics import VehicleGraphics

from chmpc.adapters.highway_env.control import CommandAction, IDMEgoAction
from chmpc.core.errors import ConfigError

#: The environments' scenario names, as chmpc's scenarios are named.
SCENARIOS: tuple[str, ...] = ("intersection", "overtaking", "merging")
#: What ``config["ego"]`` takes, and the action type of each.
EGO_ACTIONS = {"commanded": CommandAction, "idm": IDMEgoAction}
#: Traffic presets per scenario: highway-env config keys set by ``config["density"]``.
#: intersection "one": highway-env's challenger car only (drawn from any of the four roads;
#: on the ego's own road it is removed at the start, from the opposite road it does not
#: cross); "default": ``intersection-v0``'s own (10 cars, spawn probability 0.6).
#: overtaking "one": one car to overtake; "traffic": six more behind and ahead (highway-env's
#: create_random spacing). merging "one": the human only; "traffic": four more main-road cars.
DENSITIES: dict[str, dict[str, dict[str, Any]]] = {
    "intersection": {"one": {"initial_vehicle_count": 1, "spawn_probability": 0.0},
                     "default": {"initial_vehicle_count": 10, "spawn_probability": 0.6}},
    "overtaking": {"one": {"vehicles_count": 1}, "traffic": {"vehicles_count": 7}},
    "merging": {"one": {"vehicles_count": 0}, "traffic": {"vehicles_count": 4}},
}
#: Gymnasium ids of the environments.
ENV_IDS: dict[str, str] = {"intersection": "chmpc-highway/Intersection-v0",
                           "overtaking": "chmpc-highway/Overtaking-v0",
                           "merging": "chmpc-highway/Merging-v0"}


class AdapterEnvMixin:
    """The ego's action type from ``config["ego"]`` and the traffic from ``config["density"]``."""

    SCENARIO = ""

    def define_spaces(self) -> None:
        ego = self.config["ego"]
        if ego not in EGO_ACTIONS:
            raise ConfigError("ego", f"must be one of {sorted(EGO_ACTIONS)}, got {ego!r}")
        self.observation_type = observation_factory(self, self.config["observation"])
        self.action_type = EGO_ACTIONS[ego](self)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    def _reset(self) -> None:
        super()._reset()
        self.vehicle.color = VehicleGraphics.EGO_COLOR  # drawn as highway-env draws its own ego (the IDM one too)

    def configure(self, config: dict | None) -> None:
        super().configure(config)
        density = self.config.get("density")
        presets = DENSITIES[self.SCENARIO]
        if density is not None:
            if density not in presets:
                raise ConfigError("density", f"must be one of {sorted(presets)}, got {density!r}")
            self.config.update(presets[density])


class StraightIntersectionEnv(AdapterEnvMixin, IntersectionEnv):
    """``intersection-v0``, the ego straight through (module docstring)."""

    SCENARIO = "intersection"

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"destination": "o2", "ego": "commanded", "density": "one",
                       "other_vehicles_type": "chmpc.adapters.highway_env.control.IntersectionIDMVehicle"})
        return config


class OvertakingHighwayEnv(AdapterEnvMixin, HighwayEnv):
    """``highway-v0`` on two lanes with one car to overtake (module docstring)."""

    SCENARIO = "overtaking"

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"lanes_count": 2, "ego": "commanded", "density": "one", "duration": 40})
        return config

    def _reset(self) -> None:
        if self.config["lanes_count"] != 2:
            raise ConfigError("lanes_count", f"the overtaking game has two lanes, got {self.config['lanes_count']}")
        super()._reset()


class RampMergeEnv(AdapterEnvMixin, MergeEnv):
    """``merge-v0``'s road with the ego on the ramp (module docstring).

    Starts, drawn with the environment's generator: the ego on the ramp at x in ``ego_x``
    (m; the section begins at 230), speed in ``speed``; the human on the main road's right
    lane at the ego's x plus an offset in ``human_offset``, speed in ``speed``, IDM's target
    speed its start speed (as highway-env's cars keep theirs); ``vehicles_count`` more IDM
    cars on the main road, in either lane, at least ``traffic_gap`` m from every other car.
    """

    SCENARIO = "merging"
    RAMP = (("j", "k", 0), ("k", "b", 0))  # the ramp's lanes before its parallel section
    RAMP_JOINS_AT = 150.0                  # x where the straight ramp j-k becomes the sine k-b

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"ego": "commanded", "density": "one", "duration": 30, "ego_x": [170.0, 190.0],
                       "human_offset": [-10.0, 10.0], "speed": [6.0, 10.0], "vehicles_count": 0,
                       "traffic_gap": 20.0})
        return config

    def _is_truncated(self) -> bool:
        return self.time >= self.config["duration"]

    def _rewards(self, action: Any) -> dict[str, float]:
        return {"collision_reward": float(self.vehicle.crashed)}

    def _reward(self, action: Any) -> float:
        return -float(self.vehicle.crashed)

    def _make_vehicles(self) -> None:
        road, rng, cfg = self.road, self.np_random, self.config
        x_e = float(rng.uniform(*cfg["ego_x"]))
        ramp = self.RAMP[0] if x_e < self.RAMP_JOINS_AT else self.RAMP[1]
        lane = road.network.get_lane(ramp)
        s_e = x_e if ramp == self.RAMP[0] else x_e - self.RAMP_JOINS_AT
        ego = self.action_type.vehicle_class(road, lane.position(s_e, 0.0), lane.heading_at(s_e),
                                             float(rng.uniform(*cfg["speed"])))
        road.vehicles.append(ego)
        idm = utils.class_from_path(cfg["other_vehicles_type"])
        main = road.network.get_lane(("a", "b", 1))
        x_h = x_e + float(rng.uniform(*cfg["human_offset"]))
        human = idm(road, main.position(x_h, 0.0), main.heading_at(x_h), float(rng.uniform(*cfg["speed"])))
        road.vehicles.append(human)
        placed = [x_e, x_h]
        for _ in range(int(cfg["vehicles_count"])):
            for _attempt in range(50):  # a free spot; the main road is 460 m long
                x = float(rng.uniform(60.0, 330.0))
                if min(abs(x - p) for p in placed) >= cfg["traffic_gap"]:
                    break
            else:
                break
            lane = road.network.get_lane(("a", "b", int(rng.integers(2))))
            road.vehicles.append(idm(road, lane.position(x, 0.0), lane.heading_at(x), float(rng.uniform(*cfg["speed"]))))
            placed.append(x)
        self.vehicle = ego


ENV_CLASSES: dict[str, type] = {"intersection": StraightIntersectionEnv, "overtaking": OvertakingHighwayEnv,
                                "merging": RampMergeEnv}


def make_env(scenario: str, ego: str = "commanded", density: str = "one", render_mode: str | None = None,
             config: dict[str, Any] | None = None) -> Any:
    """The environment of ``scenario`` (one of :data:`SCENARIOS`), unwrapped, with ``ego``
    ("commanded" or "idm") and the ``density`` preset; ``config`` adds highway-env keys."""
    if scenario not in ENV_CLASSES:
        raise ConfigError("scenario", f"must be one of {list(SCENARIOS)}, got {scenario!r}")
    return ENV_CLASSES[scenario](config={"ego": ego, "density": density, **(config or {})}, render_mode=render_mode)


def register_envs() -> tuple[str, ...]:
    """Register the three environments with Gymnasium (once); returns their ids."""
    for name, env_id in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=f"{__name__}:{ENV_CLASSES[name].__name__}")
    return tuple(ENV_IDS.values())

