"""The action mapping: a chmpc action (acceleration, change lane) as highway-env's ego does it.

:meth:`chmpc.gym.CHPolicy.command` turns an action into (a [m/s^2], change lane), held for one
decision period T (the paper's 1 s). The ego here is :class:`CommandedVehicle`, a low-level
controller on highway-env's :class:`~highway_env.vehicle.controller.ControlledVehicle`, not
``ContinuousAction``: with ``lateral=False`` that action type makes the ego a plain ``Vehicle``,
which follows no lane and no route (an intersection ego would drive straight off its turn),
and with ``lateral=True`` the policy would have to steer. The controlled vehicle keeps
highway-env's own lane keeping and route following (``follow_road`` and ``steering_control``,
the same steering IDM cars use) and applies the commanded acceleration instead of its speed
controller; a lane change sets the target lane to the neighbouring one, and the steering
controller moves the car over gradually, as IDM/MOBIL cars change lanes.

The dynamics mismatch it removes: highway-env integrates each of its n = f_sim T frames of
dt = T / n with Euler, position first (x += v dt, then v += a dt), so a constant a over one
period moves the car v T + a T^2 (n - 1) / (2 n), 0.467 a T^2 at 15 Hz, not the model's
v T + a T^2 / 2 (Eq. of :func:`chmpc.scenarios.vehicle.displacement`). Over frames j = 0..n-1
the controller applies

    a_j = a (alpha + beta j),   with  alpha + beta (n - 1) / 2 = 1  and
                                      alpha S_1 + beta S_2 = n^2 / 2,
    S_1 = sum_j (n - 1 - j) = n (n - 1) / 2,  S_2 = sum_j j (n - 1 - j) = n (n - 1) (n - 2) / 6,

the first condition giving the model's speed v + a T at the period's end, the second its
displacement v T + a T^2 / 2 (:func:`step_profile`; at 15 Hz, alpha = 1.1875 and beta =
-0.0268: the acceleration ramps from 1.19 a to 0.81 a). On a straight lane the ego then ends
each period exactly where the model puts it (the tests hold it to 1e-9 m). One limit: the car
brakes to a stop and no further (a_j is raised to -v / dt when it would reverse), where a real
state between the lattice speeds may ask for more braking than there is speed.

With a :class:`~chmpc.scenarios.rss.SafeDistance` set (``vehicle.shield``, the braking shield), a
frame whose planned acceleration would leave the car ahead closer than RSS's safe distance
brakes instead (:mod:`chmpc.adapters.highway_env.shield`); the CH ego runs with it by default.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.action import ActionType
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle

from chmpc.adapters.highway_env.shield import fronts_of
from chmpc.scenarios.rss import SafeDistance
from chmpc.core.errors import ConfigError


def step_profile(frames: int) -> tuple[float, float]:
    """(alpha, beta) of a_j = a (alpha + beta j), j = 0..frames-1: the per-frame accelerations
    after which Euler's frames end at the model's speed and displacement (module docstring)."""
    if not (isinstance(frames, int) and frames >= 1):
        raise ConfigError("frames", f"must be an integer >= 1, got {frames!r}")
    if frames == 1:  # one Euler frame moves v T whatever a is: only the speed can be matched
        return 1.0, 0.0
    n = frames
    s1 = n * (n - 1) / 2
    s2 = n * (n - 1) * (n - 2) / 6
    alpha, beta = np.linalg.solve(np.array([[1.0, (n - 1) / 2], [s1, s2]]), np.array([1.0, n * n / 2]))
    return float(alpha), float(beta)


def euler_period(speed: float, accelerations: np.ndarray, dt: float) -> tuple[float, float]:
    """(displacement, final speed) of highway-env's Euler frames (x += v dt, then v += a dt)
    under the per-frame ``accelerations``: the reference the profile is held to."""
    x, v = 0.0, float(speed)
    for a in np.asarray(accelerations, dtype=np.float64):
        x += v * dt
        v += float(a) * dt
    return x, v


class CommandedVehicle(ControlledVehicle):
    """highway-env's controlled vehicle driven by commands (a, change lane) per period: it
    follows its lanes and route with highway-env's steering controller and applies the
    commanded acceleration through :func:`step_profile` (module docstring)."""

    #: Drawn in highway-env's ego colour; a class attribute because intersection-v0's
    #: ``RegulatedRoad`` deletes the instance's ``color`` after marking a car as yielding.
    color = VehicleGraphics.EGO_COLOR

    def __init__(self, road, position, heading: float = 0, speed: float = 0, target_lane_index=None,  # noqa: ANN001
                 target_speed: float | None = None, route=None) -> None:  # noqa: ANN001
        super().__init__(road, position, heading, speed, target_lane_index, target_speed, route)
        self.commanded = 0.0           # a [m/s^2] of the current period
        self.profile = (1.0, 0.0)      # (alpha, beta) of the current period
        self.frame = 0                 # frames since the command
        self.frame_dt = 0.0            # dt of a frame [s]; 0 until the first command
        self.lane_change_refused = 0   # lane changes asked where highway-env has no reachable side lane
        self.shield: SafeDistance | None = None  # the braking shield (:mod:`.shield`); None: the plan only
        self.shield_frames = 0         # frames the shield braked instead of the plan

    def command(self, acceleration: float, change_lane: bool, frames: int, frame_dt: float) -> None:
        """Hold ``acceleration`` for the next ``frames`` frames of ``frame_dt`` s; with
        ``change_lane``, target the neighbouring lane (the one side lane of a two-lane road)."""
        self.commanded = float(acceleration)
        self.profile = step_profile(frames)
        self.frame = 0
        self.frame_dt = float(frame_dt)
        if self.shield is not None and abs(self.frame_dt - self.shield.frame_dt) > 1e-12:
            raise ConfigError("shield", f"frame_dt {self.shield.frame_dt} s is not the simulation's frame {self.frame_dt} s")
        if change_lane:
            side = [i for i in self.road.network.side_lanes(self.target_lane_index)
                    if self.road.network.get_lane(i).is_reachable_from(self.position)]
            if len(side) == 1:
                self.target_lane_index = side[0]
            else:  # none (a ramp before its section) or several (no single neighbour): keep the lane
                self.lane_change_refused += 1

    def frame_acceleration(self) -> float:
        """a_j of the current frame, or the shield's braking where the car ahead is closer than
        its safe distance, raised so the car stops rather than reverses."""
        alpha, beta = self.profile
        a = self.commanded * (alpha + beta * self.frame)
        if self.shield is not None and self.frame_dt > 0.0:
            a, braked = self.shield.frame_acceleration(a, self.speed, fronts_of(self))
            self.shield_frames += int(braked)
        if self.frame_dt > 0.0:
            a = max(a, -self.speed / self.frame_dt)
        return a

    def act(self, action: dict | str | None = None) -> None:
        """Each frame: follow the road, steer to the target lane, apply a_j (``action`` is unused:
        commands come through :meth:`command`)."""
        if self.crashed:
            return
        self.follow_road()
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        Vehicle.act(self, {"steering": steering, "acceleration": self.frame_acceleration()})

    def step(self, dt: float) -> None:
        super().step(dt)
        self.frame += 1


def frames_per_period(env) -> tuple[int, float]:  # noqa: ANN001
    """(frames of one decision period, dt of a frame) of a highway-env environment."""
    sim, pol = env.config["simulation_frequency"], env.config["policy_frequency"]
    frames = int(sim // pol)
    return frames, 1.0 / sim


class CommandAction(ActionType):
    """The ego's action: a row (acceleration [m/s^2], change lane: >= 0.5 means yes), applied
    by :class:`CommandedVehicle` over one period. Accelerations are bounded by
    ``acceleration_range`` (highway-env's ContinuousAction's default, +-5 m/s^2)."""

    def __init__(self, env, acceleration_range: tuple[float, float] = (-5.0, 5.0), **kwargs) -> None:  # noqa: ANN001, ANN003
        super().__init__(env)
        self.acceleration_range = (float(acceleration_range[0]), float(acceleration_range[1]))

    def space(self) -> spaces.Box:
        lo, hi = self.acceleration_range
        return spaces.Box(np.array([lo, 0.0], dtype=np.float32), np.array([hi, 1.0], dtype=np.float32),
                          dtype=np.float32)

    @property
    def vehicle_class(self) -> type:
        return CommandedVehicle

    def act(self, action) -> None:  # noqa: ANN001
        a, change = np.asarray(action, dtype=np.float64).reshape(2)
        lo, hi = self.acceleration_range
        if not (np.isfinite(a) and lo <= a <= hi):
            raise ConfigError("action", f"acceleration must lie in [{lo}, {hi}] m/s^2, got {a}")
        frames, dt = frames_per_period(self.env)
        self.controlled_vehicle.command(a, bool(change >= 0.5), frames, dt)


class IDMEgoAction(ActionType):
    """highway-env's own driver as the ego: the ego is an IDM/MOBIL vehicle of the class the
    other cars use, which decides everything in ``road.act()``; the action is ignored."""

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(1)

    @property
    def vehicle_class(self) -> type:
        return utils.class_from_path(self.env.config["other_vehicles_type"])  # the other cars' class

    def act(self, action) -> None:  # noqa: ANN001
        return None


class IntersectionIDMVehicle(IDMVehicle):
    """IDM/MOBIL for the intersection: highway-env's ``IntersectionEnv`` writes
    ``DISTANCE_WANTED = 7``, ``COMFORT_ACC_MAX = 6``, ``COMFORT_ACC_MIN = -3`` on the class named
    in ``other_vehicles_type`` at every reset, for the whole process; naming this subclass
    there lets those values land on it, so ``IDMVehicle`` (and every later highway or merge
    environment in the process) keeps its own."""
