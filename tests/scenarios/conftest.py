"""Shared fixtures: the three packaged scenarios, loaded once per test session."""

from __future__ import annotations

import pytest

from chmpc.scenarios import PAPER_SCENARIOS, Scenario, load_scenario


@pytest.fixture(scope="session")
def scenarios() -> dict[str, Scenario]:
    return {name: load_scenario(name) for name in PAPER_SCENARIOS}
