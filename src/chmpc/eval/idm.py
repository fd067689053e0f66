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

What the presets can and cannot change here: the actions are a lattice of accelerations
(+-2 m/s^2 on the highway, +-2 and +-4 at the intersection), so any free-road IDM acceleration
above half the step snaps to the same +2 m/s^2; and on the highway the human meets the ego in
its lane only once the ego has merged or cut in, which ends the episode. On the highway the
presets therefore differ in the free-road acceleration only: a defensive a = 0.73 m/s^2 keeps
its speed, the default and aggressive ones both accelerate at +2 m/s^2 to v_max, as the
level-2 model does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.scenarios import Scenario
from chmpc.scenarios.base import CarModel
from chmpc.scenarios.definition import LeaderRule
from chmpc.scenarios.vehicle import feasible


@dataclass(frozen=True)
class IDMParams:
    """Parameters of the Intelligent Driver Model and of its gap acceptance (module docstring).

    comfort_accel a [m/s^2], comfort_decel b [m/s^2], time_headway T [s], delta, min_gap s0
    [m], desired_speed v0 [m/s] (None: the car's v_max), critical_gap t_c [s] (read by the
    scenario's leader rule: at the intersection the IDM human yields when the ego would
    reach the conflict zone within t_c; the gap human yields when the ego leads it by more
    than t_c). Defaults: highway-env's IDMVehicle and the HCM's 6.5 s.
    """

    comfort_accel: float = 3.0
    comfort_decel: float = 5.0
    time_headway: float = 1.5
    delta: float = 4.0
    min_gap: float = 5.0
    desired_speed: float | None = None
    critical_gap: float = 6.5

    def __post_init__(self) -> None:
        for name in ("comfort_accel", "comfort_decel", "time_headway", "delta"):
            value = getattr(self, name)
            if not (_is_number(value) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"idm.{name}", f"must be a finite number > 0, got {value!r}")
        for name in ("min_gap", "critical_gap"):
            value = getattr(self, name)
            if not (_is_number(value) and math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"idm.{name}", f"must be a finite number >= 0, got {value!r}")
        speed = self.desired_speed
        if speed is not None and not (_is_number(speed) and math.isfinite(speed) and speed > 0.0):
            raise ConfigError("idm.desired_speed", f"must be None or a finite number > 0, got {speed!r}")


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: The named IDM humans' parameters (module docstring for the sources).
IDM_DEFAULT = IDMParams()
IDM_AGGRESSIVE = IDMParams(comfort_accel=6.0, comfort_decel=5.0, time_headway=1.0, delta=4.0, min_gap=2.0,
                           critical_gap=4.1)
IDM_DEFENSIVE = IDMParams(comfort_accel=0.73, comfort_decel=1.67, time_headway=1.6, delta=4.0, min_gap=5.0,
                          critical_gap=7.1)
GAP_DEFAULT = IDMParams(critical_gap=0.0)
IDM_PRESETS: dict[str, IDMParams] = {"idm": IDM_DEFAULT, "idm-aggressive": IDM_AGGRESSIVE,
                                     "idm-defensive": IDM_DEFENSIVE}


def idm_acceleration(v: float, v0: float, params: IDMParams, gap: float | None = None,
                     v_leader: float = 0.0) -> float:
    """The IDM acceleration [m/s^2] at speed v with desired speed v0 (module docstring).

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
