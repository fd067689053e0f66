"""Shared fixtures: the solver's backends, chosen the public way (``solver_backend``).

This file also makes pytest put ``tests/`` on ``sys.path`` (rootdir-relative "prepend" import
mode; ``tests/`` has no ``__init__.py``), so the modules shared by the tests -- ``helpers``
(the command line, pictures, the examples), ``strategies`` (hypothesis strategies) and
``oracles`` (slow, obviously correct references) -- import by name from every subdirectory.
"""

from __future__ import annotations

import pytest

from chmpc.engine.backend import AVAILABLE
from chmpc.engine.solver.backend import SolverBackend, solver_backend


def _backend(name: str) -> SolverBackend:
    if name == "numba" and not AVAILABLE:
        pytest.skip("numba is not installed")
    return solver_backend(name)


@pytest.fixture(scope="session", params=["numpy", "numba"])
def solver(request: pytest.FixtureRequest) -> SolverBackend:
    """Each solver backend in turn (numba skipped where it is not installed)."""
    return _backend(request.param)


@pytest.fixture(scope="session")
def numpy_solver() -> SolverBackend:
    """The numpy backend: the oracle of the compiled one."""
    return _backend("numpy")


@pytest.fixture(scope="session")
def numba_solver() -> SolverBackend:
    """The numba backend (skipped where numba is not installed)."""
    return _backend("numba")
