"""The paper's three traffic scenarios (Section V) as games for the chmpc engine.

Each scenario is one TOML file in ``configs/`` holding every parameter the paper leaves open;
``load_scenario(name_or_path)`` validates it and returns a :class:`Scenario`.
"""

from chmpc.scenarios.base import CheckPoints, DrivingGame
from chmpc.scenarios.intersection import IntersectionGame, IntersectionOutcome
from chmpc.scenarios.merging import MergingGame, MergingOutcome
from chmpc.scenarios.overtaking import OvertakingGame, OvertakingOutcome
from chmpc.scenarios.road import CAR_LENGTH, LANE_WIDTH, Highway, Intersection, MergeSection, MergingRoad
from chmpc.scenarios.registry import (SCENARIOS, Scenario, config_path, load_scenario, load_table,
                                     scenario_from_table)

__all__ = [
    "CAR_LENGTH", "LANE_WIDTH", "SCENARIOS", "CheckPoints", "DrivingGame", "Highway",
    "Intersection", "IntersectionGame", "IntersectionOutcome", "MergeSection", "MergingGame",
    "MergingOutcome", "MergingRoad", "OvertakingGame", "OvertakingOutcome", "Scenario",
    "config_path", "load_scenario", "load_table", "scenario_from_table",
]
