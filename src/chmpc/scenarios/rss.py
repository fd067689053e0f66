"""Responsibility-Sensitive Safety's longitudinal safe distance, in a simulator's Euler frames.

Shalev-Shwartz, Shammah and Shashua ("On a Formal Model of Safe and Scalable Self-driving
Cars", 2017, Definition 1): a rear car at v_r behind a front car at v_f is at a safe distance
when, applying its acceleration a for a response time rho and then braking at b_rear, it
stays clear of the front car braking at up to b_front. Written for a simulator that steps in
frames of dt with the position first (x += v dt, then v += a dt, the last frame stopping the
car; highway-env's ``Vehicle.step``), with rho = one frame, the gap (bumper to bumper) must be
at least

    d_min = [ v_r dt + E(v_r + a dt) - v_f^2 / (2 b_front) ]_+  (+ a standstill gap d_0) ,

E(u) the frames' distance braking at b_rear from u: with u = (n + f) b_rear dt, n whole and
0 <= f < 1, E(u) = (n + 1) (n / 2 + f) b_rear dt^2, about u^2 / (2 b_rear) + u dt / 2 (half a
frame of speed beyond RSS's continuous u^2 / (2 b_rear)). The front car's term is its
continuous stopping distance, which its own frames never fall below. With b_rear <= b_front
(RSS's assumption) the gap to a front car braking hardest is least at the start or at the
end, which d_min checks; by induction over frames, a rear car that brakes at b_rear whenever
the gap is short of d_min for its planned acceleration never touches a front car that brakes
no harder than b_front. Used at every frame by a simulator's braking shield
(:mod:`chmpc.adapters.highway_env.shield`) and, over a plan, by the traffic guard
(:func:`chmpc.scenarios.traffic.clear_of_traffic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray

#: highway-env's simulation frame [s] at its 15 Hz.
HIGHWAY_ENV_FRAME = 1.0 / 15.0


def _positive_number(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value > 0):
        raise ConfigError(name, f"must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class SafeDistance:
    """RSS's safe distance (module docstring) for braking ``ego_brake`` behind a car that may
    brake at up to ``front_brake`` [m/s^2] (``ego_brake <= front_brake``), in frames of
    ``frame_dt`` [s]; ``length`` [m]: a car's length, for gaps between cars' centres;
    ``standstill`` [m]: a gap kept on top of RSS's distance, so that both cars braking hardest
    end that far apart (RSS's own ends at 0; a cruise controller's standstill distance: room
    for a car ahead that creeps back). The defaults are highway-env's: ``IDMVehicle.ACC_MAX``
    = 6, the hardest its cars brake; 15 Hz; 5 m cars."""

    ego_brake: float = 6.0
    front_brake: float = 6.0
    frame_dt: float = HIGHWAY_ENV_FRAME
    length: float = 5.0
    standstill: float = 0.0

    def __post_init__(self) -> None:
        for name in ("ego_brake", "front_brake", "frame_dt", "length"):
            _positive_number(name, getattr(self, name))
        if isinstance(self.standstill, bool) or not isinstance(self.standstill, (int, float)) or \
                not (np.isfinite(self.standstill) and self.standstill >= 0):
            raise ConfigError("standstill", f"must be a finite number >= 0, got {self.standstill!r}")
        if self.ego_brake > self.front_brake:
            raise ConfigError("ego_brake", f"must be <= front_brake ({self.front_brake}), got {self.ego_brake}: "
                              "then the gap is least at the start or the end, which d_min checks")

    def stopping_distance(self, speed: FloatArray | float) -> FloatArray:
        """E(u) [m]: the frames' distance braking at ``ego_brake`` from ``speed`` to rest."""
        u = np.maximum(np.asarray(speed, dtype=np.float64), 0.0)
        step = self.ego_brake * self.frame_dt
        n = np.floor(u / step)
        return (n + 1) * (n * step / 2 + (u - n * step)) * self.frame_dt

    def safe_distance(self, v_rear: FloatArray | float, v_front: FloatArray | float,
                      acceleration: FloatArray | float) -> FloatArray:
        """d_min [m] (module docstring), elementwise: the rear car at ``v_rear`` applying
        ``acceleration`` for one frame (stopping rather than reversing), the front car at ``v_front``."""
        v = np.maximum(np.asarray(v_rear, dtype=np.float64), 0.0)
        after = np.maximum(v + np.asarray(acceleration, dtype=np.float64) * self.frame_dt, 0.0)
        v_f = np.maximum(np.asarray(v_front, dtype=np.float64), 0.0)
        rss = np.maximum(v * self.frame_dt + self.stopping_distance(after) - v_f * v_f / (2 * self.front_brake), 0.0)
        return rss + self.standstill

    def frame_acceleration(self, planned: float, speed: float,
                           fronts: list[tuple[float, float]]) -> tuple[float, bool]:
        """(the frame's acceleration, overridden): ``planned`` unless some (gap [m], front speed
        [m/s]) of ``fronts`` is short of the safe distance, then the braking -``ego_brake``
        (RSS's proper response; a harder plan stands)."""
        for gap, v_front in fronts:
            if gap < float(self.safe_distance(speed, v_front, planned)):
                return min(planned, -self.ego_brake), True
        return planned, False


__all__ = ("HIGHWAY_ENV_FRAME", "SafeDistance")
