"""The braking shield: at every simulation frame, the ego keeps a safe distance to the car ahead.

The CH plan is made once a period (1 s) against the one car the game models, with the other
cars predicted at constant acceleration (the traffic guard, which with a
:class:`~chmpc.scenarios.rss.SafeDistance` also keeps RSS's safe distance to each car ahead
over the plan). In dense traffic the cars ahead do what no one-second plan foresees: they
brake behind their own leaders and MOBIL moves them into the ego's lane. Below the plan, the
commanded vehicle checks at every frame (15 Hz) RSS's safe distance
(:mod:`chmpc.scenarios.rss`, written for highway-env's position-first Euler frames) to the car
ahead; where the frame's planned acceleration would leave it short, the frame brakes at
``ego_brake`` instead (RSS's proper response) and the override is counted
(``CommandedVehicle.shield_frames``). From a safe distance, a car ahead that brakes no harder
than ``front_brake`` (highway-env's IDM cars brake at most ``ACC_MAX`` = 6 m/s^2) is then
never hit (``tests/highway/test_hw_shield.py``: in plain Euler frames, and in real highway-env
episodes where a driver that only accelerates crashes without the shield and not with it).

The cars ahead are the one highway-env's IDM cars look at (``road.neighbour_vehicles`` on the
ego's lane, and on its target lane as well during a lane change) and the one found on the
lanes that continue the ego's (:func:`connected_front`: highway-env's same-lane search does not
see a car just inside an intersection, highway-env issue #626); static obstacles (the ramp's
end) count as cars at rest that never creep back (:func:`obstacle_allowance`: RSS's distance
to them without the standstill gap). A car that cuts in closer than d_min, or one crossing the ego's
path, is beyond what the shield can promise: it brakes then, as hard as it may.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def fronts_of(vehicle: Any) -> list[tuple[float, float]]:
    """(bumper gap [m], speed away from it [m/s]) of each car ahead of ``vehicle`` that heads its
    way (:func:`heads_along`; a car crossing the lane, inside an intersection, is not RSS's
    car ahead): on its lane (and, while it changes lanes, on its target lane) as highway-env's
    IDM cars see them, the gap and speed along the lane; and the car ahead found on the lanes
    that continue it (highway-env's connected-lane search, :func:`connected_front`: a car just
    past the lane's end, inside an intersection, that the same-lane search misses), the gap
    centre to centre less half the two lengths and the speed along the line between them."""
    road = vehicle.road
    lanes = [vehicle.lane_index]
    if vehicle.target_lane_index != vehicle.lane_index:
        lanes.append(vehicle.target_lane_index)
    out = []
    for index in lanes:
        front, _ = road.neighbour_vehicles(vehicle, index)
        if front is not None and heads_along(front, vehicle):
            lane = road.network.get_lane(index)
            centre = lane.local_coordinates(front.position)[0] - lane.local_coordinates(vehicle.position)[0]
            heading = lane.heading_at(lane.local_coordinates(front.position)[0])
            speed = float(np.asarray(front.velocity) @ np.array([np.cos(heading), np.sin(heading)]))
            out.append((float(centre - (vehicle.LENGTH + front.LENGTH) / 2) + obstacle_allowance(front, vehicle), speed))
        beyond = connected_front(vehicle, index)
        if beyond is not None and beyond is not front and heads_along(beyond, vehicle):
            line = np.asarray(beyond.position, dtype=np.float64) - np.asarray(vehicle.position, dtype=np.float64)
            distance = float(np.linalg.norm(line))
            speed = float(np.asarray(beyond.velocity) @ line) / distance if distance > 0.0 else 0.0
            out.append((distance - (vehicle.LENGTH + beyond.LENGTH) / 2 + obstacle_allowance(beyond, vehicle), speed))
    return out


def obstacle_allowance(front: Any, vehicle: Any) -> float:
    """What the gap to ``front`` is credited: the standstill gap of ``vehicle``'s shield if
    ``front`` is a static obstacle (no route: the ramp's end), which cannot creep back, so the
    ego keeps RSS's distance to it only and can creep up to it as it merges; 0 for a car."""
    shield = getattr(vehicle, "shield", None)
    return float(shield.standstill) if shield is not None and is_obstacle(front) else 0.0


def is_obstacle(thing: Any) -> bool:
    """A static obstacle on the road (it has no route, as every vehicle has: the ramp's end)."""
    return not hasattr(thing, "route")


def heads_along(other: Any, vehicle: Any) -> bool:
    """``other`` heads within 45 degrees of ``vehicle``'s heading."""
    return bool(np.cos(other.heading - vehicle.heading) > np.cos(np.pi / 4))


def connected_front(vehicle: Any, index: Any) -> Any:
    """The car ahead of ``vehicle`` on lane ``index`` or on the lanes that continue it:
    highway-env's own ``Road.neighbour_vehicles`` with its connected-lane search (the fix of
    highway-env issue #626, opt-in so that its ``*-v0`` environments stay as they were),
    switched on for this one search only, so the IDM cars keep theirs."""
    road = vehicle.road
    before = road.neighbour_vehicles_connected_lanes
    road.neighbour_vehicles_connected_lanes = True
    try:
        front, _ = road.neighbour_vehicles(vehicle, index)
    finally:
        road.neighbour_vehicles_connected_lanes = before
    return front
