"""Gymnasium ids of the registered scenarios: ``chmpc/<Name>-v0`` (``chmpc/Intersection-v0``, ...).

:func:`register_envs` registers one id per scenario of the registry (the paper's three, those
announced under the ``chmpc.scenarios`` entry points, any ``register``-ed before the call);
``import chmpc.gym`` calls it, and a scenario registered later needs one more call. Each id
makes :class:`chmpc.gym.env.ScenarioEnv` on its scenario; ``gymnasium.make(id, human="idm",
...)`` passes the environment's other arguments. ``gymnasium.make("chmpc.gym:chmpc/Merging-v0")``
imports this package first. :func:`register_crossing` registers ``chmpc/Crossing-v0``, the
crossing with several human cars (:class:`chmpc.gym.crossing.CrossingEnv`).
"""

from __future__ import annotations

import re

import gymnasium

from chmpc.core.errors import ConfigError
from chmpc.scenarios import get_definition, scenario_names

#: The namespace and version of every id.
NAMESPACE, VERSION = "chmpc", 0
ENTRY_POINT = "chmpc.gym.env:ScenarioEnv"
#: The crossing with several human cars (:class:`chmpc.gym.crossing.CrossingEnv`).
CROSSING_ID, CROSSING_ENTRY_POINT = f"{NAMESPACE}/Crossing-v{VERSION}", "chmpc.gym.crossing:CrossingEnv"


def env_id(scenario: str) -> str:
    """The id of a registered scenario: its name in CamelCase, ``merging`` -> ``chmpc/Merging-v0``,
    ``my-road`` / ``my_road`` -> ``chmpc/MyRoad-v0``."""
    get_definition(scenario)  # ConfigError naming the registered scenarios
    camel = "".join(part[:1].upper() + part[1:] for part in re.split(r"[-_]", scenario) if part)
    return f"{NAMESPACE}/{camel}-v{VERSION}"


def register_envs() -> tuple[str, ...]:
    """Register an id for every scenario of the registry (those registered already are kept);
    returns every scenario's id, in the registry's order."""
    ids = []
    for name in scenario_names():
        gid = env_id(name)
        known = gymnasium.registry.get(gid)
        if known is not None and known.kwargs.get("scenario") != name:
            raise ConfigError("scenario", f"{name!r} maps to the id {gid}, taken by {known.kwargs.get('scenario')!r}")
        if known is None:
            gymnasium.register(gid, entry_point=ENTRY_POINT, kwargs={"scenario": name})
        ids.append(gid)
    return tuple(ids)


def register_crossing() -> str:
    """Register :data:`CROSSING_ID` (kept if registered already); returns it."""
    if gymnasium.registry.get(CROSSING_ID) is None:
        gymnasium.register(CROSSING_ID, entry_point=CROSSING_ENTRY_POINT)
    return CROSSING_ID
