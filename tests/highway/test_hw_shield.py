"""The braking shield in highway-env (:mod:`chmpc.adapters.highway_env.shield`): a driver
that only accelerates crashes without the shield and not with it; the shield's frame must be
the simulation's. The safe distance itself is held to plain Euler frames in
``tests/scenarios/test_rss.py``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("highway_env")

from chmpc.adapters.highway_env.episode import Safeguards, adapter_scenario, drive  # noqa: E402
from chmpc.adapters.highway_env.envs import make_env  # noqa: E402
from chmpc.core.errors import ConfigError  # noqa: E402
from chmpc.scenarios.rss import SafeDistance  # noqa: E402


class Reckless:
    """Accelerates at 2 m/s^2 in its lane whatever it sees."""

    def __init__(self, shield: SafeDistance | None) -> None:
        self.shield = shield

    def start(self, mapped) -> None:
        return None

    def act(self, mapped) -> np.ndarray:
        return np.array([2.0, 0.0])


@pytest.mark.parametrize("scenario, density, seed", [("overtaking", "one", 0), ("overtaking", "traffic", 2),
                                                     ("merging", "traffic", 0)])
def test_in_highway_env_a_reckless_driver_crashes_without_the_shield_and_not_with_it(scenario, density, seed):
    """Behind the slower car (overtaking) or at the ramp's end (merging): without the shield the
    ego hits it; with it, the shield brakes in some frames and the episode ends without a crash."""
    outcomes = {}
    for shield in (None, SafeDistance()):
        env = make_env(scenario, density=density)
        try:
            outcomes[shield is not None] = drive(env, adapter_scenario(scenario), "constant", density, seed, Reckless(shield))
        finally:
            env.close()
    assert outcomes[False].crashed and outcomes[False].shield_frames == 0
    assert not outcomes[True].crashed and outcomes[True].shield_frames > 0
    assert outcomes[True].closest_gap > 0.0


def test_a_shield_of_another_frame_is_refused():
    env = make_env("overtaking")
    try:
        with pytest.raises(ConfigError) as err:
            drive(env, adapter_scenario("overtaking"), "constant", "one", 0, Reckless(SafeDistance(frame_dt=0.1)))
    finally:
        env.close()
    assert err.value.field == "shield"


@pytest.mark.parametrize("kwargs, field", [({"traffic_guard": 1}, "traffic_guard"), ({"shield": 6.0}, "shield"),
                                           ({"traffic_guard": False}, "guard_human")])
def test_bad_safeguards_are_refused_by_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        Safeguards(**kwargs)
    assert err.value.field == field
