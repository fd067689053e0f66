"""Grids of starts around a scenario's default, for the robustness study.

A grid is a frozen dataclass of axes (tuples of values) defined in the scenario's own module;
its starts, the Cartesian product of the axes, are ``overrides`` of the ``initial`` table for
:func:`chmpc.scenarios.load_scenario`, so every start is validated like a user's config file.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from chmpc.core.errors import ConfigError
from chmpc.scenarios.vehicle import POSITION_LATTICE

Pairs = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Start:
    """One start of a grid: a label and the ``initial`` values of both cars.

    ``ego`` / ``human`` are (key, value) pairs of the scenario's ``initial.ego`` /
    ``initial.human`` tables (keys the TOML file uses: position or x, lane, speed).
    """

    label: str
    ego: Pairs
    human: Pairs

    def __post_init__(self) -> None:
        if not self.label:
            raise ConfigError("start.label", "must not be empty")
        for who, pairs in (("ego", self.ego), ("human", self.human)):
            keys = [k for k, _ in pairs]
            if len(set(keys)) != len(keys):
                raise ConfigError(f"start.{who}", f"repeated key in {keys}")

    @property
    def overrides(self) -> dict[str, Any]:
        """The nested overrides for :func:`chmpc.scenarios.load_scenario`."""
        return {"initial": {"ego": dict(self.ego), "human": dict(self.human)}}


def check_axis(values: tuple[Any, ...], field: str, kind: type, lattice: bool = False) -> None:
    """A grid axis: non-empty, no repeats, values of ``kind``, positions on the lattice."""
    if not isinstance(values, tuple) or not values:
        raise ConfigError(field, f"must be a non-empty tuple, got {values!r}")
    if len(set(values)) != len(values):
        raise ConfigError(field, f"must not repeat a value, got {list(values)}")
    for v in values:
        number = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if kind is int and not (number and isinstance(v, int)):
            raise ConfigError(field, f"must hold integers, got {v!r}")
        if not number:
            raise ConfigError(field, f"must hold finite numbers, got {v!r}")
        if lattice and not float(v / POSITION_LATTICE).is_integer():
            raise ConfigError(field, f"must hold multiples of {POSITION_LATTICE} m (the state lattice), got {v!r}")


class StartGrid(ABC):
    """A scenario's grid of starts around its default (the Cartesian product of its axes)."""

    scenario: ClassVar[str]

    @abstractmethod
    def starts(self) -> tuple[Start, ...]:
        """Every start of the grid, the default among them."""

    @abstractmethod
    def axes(self) -> str:
        """One line naming the axes and their values, for the report."""

    def __len__(self) -> int:
        return len(self.starts())


def join_values(values: Sequence[float], signed: bool = False) -> str:
    """Axis values for a report: ``20/25/30`` (or ``-2/+0/+2`` when ``signed``)."""
    return "/".join(f"{v:+g}" if signed else f"{v:g}" for v in values)
