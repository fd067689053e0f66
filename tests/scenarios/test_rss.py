"""RSS's safe distance in a simulator's Euler frames (:mod:`chmpc.scenarios.rss`).

The rule is held to plain frame loops (position first, then speed, the stop clamp of both
cars): from a gap of at least d_min the rear car never touches a front car that brakes no
harder than ``front_brake``, whatever its plan asks (and a rear car braking harder than the
front, outside RSS's assumption, is refused); d_min is the least such gap (one frame of the
plan and then braking from d_min - delta ends delta short); the closed-form stopping distance
is the frames' own sum."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chmpc.core.errors import ConfigError
from chmpc.scenarios.rss import SafeDistance

DT = 1 / 15  # highway-env's simulation frame at 15 Hz


def euler_frame(x: float, v: float, a: float, dt: float) -> tuple[float, float]:
    """highway-env's ``Vehicle.step``: the position moves first, then the speed; a car stops
    rather than reverses."""
    a = max(a, -v / dt)
    return x + v * dt, v + a * dt


def frames_to_rest(speed: float, brake: float, dt: float) -> float:
    """Distance braking at ``brake`` from ``speed`` to rest, frame by frame."""
    x, v = 0.0, speed
    while v > 0.0:
        x, v = euler_frame(x, v, -brake, dt)
    return x


def follow(shield: SafeDistance, gap: float, v_rear: float, v_front: float, plans: list[float],
           front_accels: list[float], dt: float) -> list[float]:
    """The gaps frame by frame of a rear car driving ``plans`` through the shield behind a
    front car driving ``front_accels``."""
    x_r, x_f, gaps = 0.0, gap, [gap]
    for plan, a_f in zip(plans, front_accels):
        a_r, _ = shield.frame_acceleration(plan, v_rear, [(x_f - x_r, v_front)])
        x_r, v_rear = euler_frame(x_r, v_rear, a_r, dt)
        x_f, v_front = euler_frame(x_f, v_front, a_f, dt)
        gaps.append(x_f - x_r)
    return gaps


@settings(max_examples=300, deadline=None)
@given(v_rear=st.floats(0.0, 35.0), v_front=st.floats(0.0, 35.0), slack=st.floats(0.0, 5.0),
       brakes=st.tuples(st.floats(1.0, 8.0), st.floats(0.0, 4.0)), dt=st.sampled_from([1 / 15, 0.05, 0.1, 0.2]),
       plans=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=8),
       front=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8), seed=st.integers(0, 2**32 - 1),
       standstill=st.sampled_from([0.0, 0.5, 2.0]))
def test_from_a_safe_distance_the_car_ahead_is_never_touched(v_rear, v_front, slack, brakes, dt, plans, front, seed,
                                                            standstill):
    """Random plans (held for random runs of frames) against a front car whose accelerations
    lie anywhere in [-front_brake, 3] m/s^2, hardest braking included: the gap stays >= the
    standstill gap (>= 0 without one)."""
    ego_brake, extra = brakes
    shield = SafeDistance(ego_brake=ego_brake, front_brake=ego_brake + extra, frame_dt=dt, standstill=standstill)
    rng = np.random.default_rng(seed)
    frames = 400
    plan_frames = np.repeat(plans, -(-frames // len(plans)))[:frames]
    levels = np.asarray(front)[rng.integers(0, len(front), frames)]
    front_accels = list(-shield.front_brake + levels * (shield.front_brake + 3.0))
    gap = float(shield.safe_distance(v_rear, v_front, plan_frames[0])) + slack
    gaps = follow(shield, gap, v_rear, v_front, list(plan_frames), front_accels, dt)
    assert min(gaps) >= standstill - 1e-9


@settings(max_examples=200, deadline=None)
@given(speed=st.floats(0.0, 40.0), brake=st.floats(0.5, 10.0), dt=st.floats(0.01, 0.25))
def test_the_stopping_distance_is_the_frames_own_sum(speed, brake, dt):
    shield = SafeDistance(ego_brake=brake, front_brake=brake, frame_dt=dt)
    assert float(shield.stopping_distance(speed)) == pytest.approx(frames_to_rest(speed, brake, dt), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("speed, plan", [(30.0, 0.0), (30.0, 3.0), (12.5, -2.0), (0.3, 1.0)])
def test_the_safe_distance_is_the_least_gap_for_one_frame_of_the_plan(speed, plan):
    """Behind a car at rest: one frame of the plan, then the hardest braking, from d_min ends
    exactly at the car, from d_min - 0.05 m it ends 0.05 m into it."""
    shield = SafeDistance()
    d_min = float(shield.safe_distance(speed, 0.0, plan))
    for short in (0.0, 0.05):
        x, v = euler_frame(0.0, speed, plan, DT)
        while v > 0.0:
            x, v = euler_frame(x, v, -shield.ego_brake, DT)
        assert (d_min - short) - x == pytest.approx(-short, abs=1e-9)


def test_the_shield_brakes_only_when_the_gap_is_short():
    shield = SafeDistance()
    d_min = float(shield.safe_distance(20.0, 10.0, 1.0))
    assert shield.frame_acceleration(1.0, 20.0, [(d_min, 10.0)]) == (1.0, False)
    assert shield.frame_acceleration(1.0, 20.0, [(d_min - 1e-6, 10.0)]) == (-6.0, True)
    assert shield.frame_acceleration(1.0, 20.0, [(100.0, 20.0), (d_min - 1e-6, 10.0)]) == (-6.0, True)
    assert shield.frame_acceleration(-8.0, 20.0, [(0.0, 0.0)]) == (-8.0, True)  # a harder plan stands
    assert shield.frame_acceleration(2.0, 20.0, []) == (2.0, False)  # nobody ahead


@pytest.mark.parametrize("kwargs, field", [({"ego_brake": 0.0}, "ego_brake"), ({"front_brake": float("nan")}, "front_brake"),
                                           ({"ego_brake": 7.0, "front_brake": 6.0}, "ego_brake"),
                                           ({"front_brake": "6"}, "front_brake"), ({"frame_dt": 0.0}, "frame_dt"),
                                           ({"length": -5.0}, "length"), ({"ego_brake": True}, "ego_brake"),
                                           ({"standstill": -1.0}, "standstill"), ({"standstill": np.inf}, "standstill")])
def test_bad_shields_are_refused_by_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        SafeDistance(**kwargs)
    assert err.value.field == field
