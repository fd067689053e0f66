"""The Intelligent Driver Model's law, its parameters and its named presets.

IDM (Treiber, Hennecke and Helbing, Phys. Rev. E 62, 1805, 2000):

    a_IDM = a [1 - (v / v0)^delta - (s* / s)^2],
    s*    = s0 + max(0, v T + v dv / (2 sqrt(a b))),

with s the bumper-to-bumper gap to the leader and dv = v - v_leader its approach rate; the
continuous acceleration is snapped to the nearest admissible action (:func:`snap_action`).
The presets' values and their sources are stated in :mod:`chmpc.eval.idm`, whose rule-based
humans (the IDM and gap-accepting drivers of the two-player scenarios) use this law; it lives
here so that the scenarios' own humans (the crossing with several cars,
:func:`chmpc.scenarios.crossing.idm_action`) use the very same code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.scenarios.base import CarModel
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


def human_idm_action(game: Any, state: FloatArray, params: IDMParams,
                     leader: Callable[[Any, FloatArray, IDMParams], tuple[float | None, float]]) -> tuple[float, int]:
    """The two-player game's human (player 2) as an IDM driver at a state row (x1, y1, v1, x2,
    y2, v2): the IDM acceleration at its speed v2, desired speed ``params.desired_speed`` (its
    v_max when None), under ``leader``'s (gap, leader speed); returns that acceleration and the
    admissible action nearest to it (:func:`snap_action`)."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    car = game.cars[1]
    v0 = float(car.v_max if params.desired_speed is None else params.desired_speed)
    gap, v_lead = leader(game, s, params)
    accel = idm_acceleration(float(s[5]), v0, params, gap, v_lead)
    return accel, snap_action(car, float(s[5]), accel)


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


__all__ = ["GAP_DEFAULT", "IDMParams", "IDM_AGGRESSIVE", "IDM_DEFAULT", "IDM_DEFENSIVE", "IDM_PRESETS",
           "idm_acceleration", "snap_action"]
