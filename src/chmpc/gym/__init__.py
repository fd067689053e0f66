"""The controller and the scenarios in the loops people already use: a Gymnasium environment per
scenario, and the CH controller as a policy object.

- :mod:`~chmpc.gym.env`: :class:`ScenarioEnv`, a registered scenario as a Gymnasium
  environment (start distribution, human model, observation, reward, info, rendering);
- :mod:`~chmpc.gym.registration`: the ids ``chmpc/Intersection-v0``, ``chmpc/Overtaking-v0``,
  ``chmpc/Merging-v0``, ... (one per registered scenario, registered on import), and
  ``chmpc/Crossing-v0``;
- :mod:`~chmpc.gym.crossing`: :class:`CrossingEnv`, the crossing with several human cars, each
  of its own level (or IDM), one belief per car;
- :mod:`~chmpc.gym.policy`: :class:`CHPolicy`, the paper's controller for any loop
  (``reset(obs)``, ``act(obs) -> action``), on exact or continuous states;
- :mod:`~chmpc.gym.projection`: a continuous state onto the game's lattice, with its error;
- :mod:`~chmpc.gym.inference`: Eq. Bayesian on inexact observations (a stated Gaussian noise
  model; exactly the engine's update on a model transition);
- :mod:`~chmpc.gym.bounds`, :mod:`~chmpc.gym.loading`: the observation space's bounds; the
  scenario and models from what the user passes.

The environment needs gymnasium (``pip install 'chmpc[gym]'``); the policy, the projection and
the update do not, and import without it.

Imports: core, engine, scenarios, eval and viz (viz only when a frame is rendered); nothing of
chmpc imports this package but the CLI.
"""

from __future__ import annotations

from typing import Any

from chmpc.gym.inference import BeliefUpdate, ObservationNoise, tolerant_update
from chmpc.gym.policy import CHPolicy, PolicyStep
from chmpc.gym.projection import STATE_FIELDS, Projection, project_state

try:
    import gymnasium  # noqa: F401
except ImportError:  # the policy works without it; the environments need it
    HAVE_GYMNASIUM = False
else:
    HAVE_GYMNASIUM = True
    from chmpc.gym.crossing import CrossingEnv
    from chmpc.gym.env import ScenarioEnv
    from chmpc.gym.registration import env_id, register_crossing, register_envs

    ENV_IDS: tuple[str, ...] = register_envs()
    CROSSING_ENV_ID: str = register_crossing()

_NEEDS_GYMNASIUM = ("CROSSING_ENV_ID", "CrossingEnv", "ENV_IDS", "ScenarioEnv", "env_id", "register_crossing",
                    "register_envs")


def __getattr__(name: str) -> Any:
    if name in _NEEDS_GYMNASIUM:
        raise ImportError(f"chmpc.gym.{name} needs gymnasium: pip install 'chmpc[gym]'")
    raise AttributeError(f"module 'chmpc.gym' has no attribute {name!r}")


__all__ = ["BeliefUpdate", "CHPolicy", "CROSSING_ENV_ID", "CrossingEnv", "ENV_IDS", "HAVE_GYMNASIUM", "ObservationNoise", "PolicyStep",
           "Projection", "STATE_FIELDS", "ScenarioEnv", "env_id", "project_state", "register_crossing", "register_envs",
           "tolerant_update"]
