"""The errors chmpc raises for bad input: each names the field and the problem."""

from __future__ import annotations


class ChmpcError(Exception):
    """Base class of chmpc's own errors."""


class ConfigError(ChmpcError, ValueError):
    """A setting, file field or argument is invalid. ``field`` names it."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


class ImpossibleObservationError(ChmpcError, ValueError):
    """An observed transition that every candidate level-k model gives probability zero."""


class UnexplainedObservationError(ImpossibleObservationError):
    """A transition some environment action produces, but that every candidate level with
    positive belief gives probability zero: the posterior of Eq. Bayesian would be 0/0."""
