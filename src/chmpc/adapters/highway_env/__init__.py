"""The CH controller in highway-env (``pip install 'chmpc[highway]'``): the ego of
``intersection-v0`` (straight through), ``highway-v0`` (overtaking) and a merge where the ego is
the merging car, against highway-env's IDM/MOBIL cars.

    >>> from chmpc.adapters.highway_env import run_episode
    >>> episode = run_episode("merging", ego="ch", seed=0)   # or ego="idm", "constant"
    >>> episode.crashed, episode.completed, episode.unsafe_steps, max(episode.decision_times)

What the adapter does, one module each:

- :mod:`~chmpc.adapters.highway_env.envs`: the three environments on highway-env's roads and
  cars (the ego's action type injected; the intersection's IDM attribute writes kept off
  ``IDMVehicle``; the ego's default left turn replaced by straight through; the merging ego
  placed on ``merge-v0``'s ramp), and the traffic presets;
- :mod:`~chmpc.adapters.highway_env.mapping`: the **state mapping**, highway-env's vehicles
  onto the game's row (which car is the human, the conflict-point frame of the intersection,
  lanes relative to the human's on the highway, the ramp as the merging game's right lane);
  :class:`chmpc.gym.CHPolicy` projects it onto the lattice and reports the error;
- :mod:`~chmpc.adapters.highway_env.control`: the **action mapping** and the **dynamics
  mismatch**: a low-level controller on highway-env's ``ControlledVehicle`` (its own lane and
  route following) applies ``CHPolicy.command``'s acceleration with a per-frame profile under
  which highway-env's Euler frames end each period at the model's v + a T and v T + a T^2 / 2
  (a constant a moves only v T + 0.467 a T^2 at 15 Hz), and a lane change as highway-env's
  gradual one;
- :mod:`~chmpc.adapters.highway_env.shield`: the **braking shield** under the plan: at every
  frame RSS's safe distance (:mod:`chmpc.scenarios.rss`) to the car ahead, braking where the
  plan would leave it short (the CH ego's guarded plan keeps the same distance);
- :mod:`~chmpc.adapters.highway_env.configs`: the chmpc tables the controller runs on there
  (lane width 4 m, speed bounds, road extents, ``lane_change_at = 0.5`` for highway-env's
  gradual lane change, the merge section's end before the ramp's obstacle), each measured or
  reasoned;
- :mod:`~chmpc.adapters.highway_env.episode`: one episode with the CH, IDM or constant-speed
  ego and its **collision checks** (highway-env's crash flag with whom and how, chmpc's safe
  set on the mapped states, the closest gap at every frame), completion and decision times;
  :mod:`~chmpc.adapters.highway_env.campaign`: seeded campaigns and their table;
- :mod:`~chmpc.adapters.highway_env.geometry`: routes as paths, crossings, rectangle gaps.

Importing this package imports highway-env (and registers its environments and the three
here with Gymnasium); without it an ImportError says what to install.
"""

from __future__ import annotations

try:
    import highway_env  # noqa: F401
except ImportError as err:  # pragma: no cover - exercised where the extra is missing
    raise ImportError("chmpc.adapters.highway_env needs highway-env: pip install 'chmpc[highway]'") from err

from chmpc.adapters.highway_env.configs import OVERRIDES
from chmpc.adapters.highway_env.control import CommandAction, CommandedVehicle, IntersectionIDMVehicle, step_profile
from chmpc.adapters.highway_env.envs import (DENSITIES, ENV_IDS, SCENARIOS, OvertakingHighwayEnv, RampMergeEnv,
                                             StraightIntersectionEnv, make_env, register_envs)
from chmpc.adapters.highway_env.episode import EGOS, CHDriver, HighwayEpisode, make_policy, run_episode
from chmpc.adapters.highway_env.mapping import MAPPINGS, MappedState

register_envs()

__all__ = ["CHDriver", "CommandAction", "CommandedVehicle", "DENSITIES", "EGOS", "ENV_IDS", "HighwayEpisode",
           "IntersectionIDMVehicle", "MAPPINGS", "MappedState", "OVERRIDES", "OvertakingHighwayEnv", "RampMergeEnv",
           "SCENARIOS", "StraightIntersectionEnv", "make_env", "make_policy", "register_envs", "run_episode",
           "step_profile"]
