"""Rule-based humans: the Intelligent Driver Model, its presets, and the gap-accepting driver.

IDM (Treiber, Hennecke and Helbing, Phys. Rev. E 62, 1805, 2000):

    a_IDM = a [1 - (v / v0)^delta - (s* / s)^2],
    s*    = s0 + max(0, v T + v dv / (2 sqrt(a b))),

with s the bumper-to-bumper gap to the leader and dv = v - v_leader its approach rate. Whom
the human follows, and at what gap, is a scenario's *leader rule*
(:data:`chmpc.scenarios.definition.LeaderRule`): the IDM human uses
``ScenarioDef.idm_leader`` (on the highway it keeps its lane and follows the ego when the ego
is ahead in its lane; at the intersection it accepts or rejects the gap before the ego), the
gap-accepting human ``ScenarioDef.gap_leader`` (it yields or not by the ego's lead in time,
:func:`chmpc.scenarios.highway.gap_leader`, :func:`chmpc.scenarios.intersection.gap_leader`).
The continuous acceleration is snapped to the nearest admissible action (:func:`snap_action`).
These humans are deterministic: ``act`` ignores the Generator.

The presets (:data:`IDM_PRESETS`) and where their values come from:

- ``idm``: highway-env's ``IDMVehicle`` (Leurent, highway-env, 2018): a = COMFORT_ACC_MAX =
  3 m/s^2, b = -COMFORT_ACC_MIN = 5 m/s^2, T = TIME_WANTED = 1.5 s, delta = DELTA = 4,
  s0 = 5 m (its DISTANCE_WANTED of 10 m is centre to centre, 5 m cars), and the intersection's
  critical gap t_c = 6.5 s, the Highway Capacity Manual's base critical headway for a
  minor-street through movement across a two-lane major street (HCM 2010, Exhibit 19-10);
- ``idm-aggressive``: short time headway, hard acceleration, short accepted gaps:
  a = 6 m/s^2 (highway-env's ACC_MAX, and the COMFORT_ACC_MAX its ``intersection-v0`` sets for
  its other cars), b = 5 m/s^2 (highway-env), T = 1.0 s (the typical highway time gap of
  Treiber and Kesting, *Traffic Flow Dynamics*, Springer 2013, Table 11.2, against
  highway-env's 1.5 s and Treiber et al.'s 1.6 s), s0 = 2 m (Treiber et al. 2000),
  delta = 4, t_c = 4.1 s (HCM 2010 Exhibit 19-10's shortest base critical headway, a
  major-street left turn);
- ``idm-defensive``: gentle acceleration and braking and a long time headway from the
  original calibration of Treiber et al. 2000 (Table I: a = 0.73 m/s^2, b = 1.67 m/s^2,
  T = 1.6 s, delta = 4), with highway-env's standstill gap s0 = 5 m kept (Treiber et al.'s
  2 m would make it follow closer than the default at low speed), and t_c = 7.1 s (HCM 2010
  Exhibit 19-10's longest base critical headway, a minor-street left turn);
- ``gap``: the ``idm`` kinematics under the scenario's critical-gap rule with t_c = 0 s: it
  yields exactly when the ego leads it (first come, first served; where a lane ends this is
  the zipper rule of the traffic codes, e.g. the German StVO section 7(4)).

The desired speed v0 is the human car's top speed v_max (``desired_speed=None``), the speed
the scenario lets it reach, in every preset.

The law, :class:`IDMParams` and the presets are :mod:`chmpc.scenarios.idm`'s (re-exported here),
so that the crossing with several human cars drives its IDM humans with the same code.

What the presets can and cannot change here: the actions are a lattice of accelerations
(+-2 m/s^2 on the highway, +-2 and +-4 at the intersection), so any free-road IDM acceleration
above half the step snaps to the same +2 m/s^2; and on the highway the human meets the ego in
its lane only once the ego has merged or cut in, which ends the episode. On the highway the
presets therefore differ in the free-road acceleration only: a defensive a = 0.73 m/s^2 keeps
its speed, the default and aggressive ones both accelerate at +2 m/s^2 to v_max, as the
level-2 model does.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.scenarios import Scenario
from chmpc.scenarios.definition import LeaderRule
from chmpc.scenarios.idm import (GAP_DEFAULT, IDM_AGGRESSIVE, IDM_DEFAULT, IDM_DEFENSIVE, IDM_PRESETS, IDMParams,
                                 human_idm_action, idm_acceleration, snap_action)


class IDMHuman:
    """The human as an Intelligent Driver Model under a leader rule, snapped to its actions.

    ``leader``: the rule saying whom it follows and at what gap, by default the scenario's
    ``idm_leader`` (module docstring). The human is deterministic; ``act`` ignores the
    Generator.
    """

    level = None

    def __init__(self, scenario: Scenario, params: IDMParams = IDM_DEFAULT,
                 leader: LeaderRule | None = None) -> None:
        self.game = scenario.game
        self.leader: LeaderRule = scenario.definition.idm_leader if leader is None else leader
        self.params = params

    def acceleration(self, state: FloatArray) -> float:
        """The continuous IDM acceleration at a state row (x1, y1, v1, x2, y2, v2)."""
        return human_idm_action(self.game, state, self.params, self.leader)[0]

    def act(self, state: FloatArray, rng: np.random.Generator) -> int:
        return human_idm_action(self.game, state, self.params, self.leader)[1]


def gap_human(scenario: Scenario, params: IDMParams = GAP_DEFAULT) -> IDMHuman:
    """The gap-accepting human: IDM kinematics under the scenario's critical-gap rule
    (``ScenarioDef.gap_leader``); ConfigError("human", ...) if the scenario has none."""
    rule = scenario.definition.gap_leader
    if rule is None:
        raise ConfigError("human", f"scenario {scenario.name!r} defines no critical-gap rule (gap_leader) "
                                   "for the gap human")
    return IDMHuman(scenario, params, leader=rule)


__all__ = ["GAP_DEFAULT", "IDMHuman", "IDMParams", "IDM_AGGRESSIVE", "IDM_DEFAULT", "IDM_DEFENSIVE",
           "IDM_PRESETS", "gap_human", "idm_acceleration", "snap_action"]
