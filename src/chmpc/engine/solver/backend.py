"""The solver's backends: one protocol, two modules that implement it, one function choosing.

A backend is a module with the steps of DM_3 on the pure-sequence tables under the names of
:class:`SolverBackend`: :mod:`chmpc.engine.solver.numpy_backend` (the oracle) and
:mod:`chmpc.engine.solver.numba_backend` (the same steps as compiled loops). What is put
together from the steps (bounds, candidates, the local search, SLSQP) is written once, in
:mod:`chmpc.engine.solver.search`; the thresholds both backends use, in
:mod:`chmpc.engine.solver.thresholds`.
"""

from __future__ import annotations

from typing import Protocol

from chmpc.core.game import FloatArray
from chmpc.engine.backend import use_compiled
from chmpc.engine.solver import numba_backend, numpy_backend


class SolverBackend(Protocol):
    """The steps of the DM_3 solver. Tables f, g: shape (|U^1|,)*N; rules gamma: (N, |U^1|);
    LPs on vectors a, b (or rows of (R, A) arrays) over the simplex, s.t. b.p >= level."""

    #: The ``backend`` string that chooses it ("numpy" or "numba").
    NAME: str

    def lp_on_simplex(self, a: FloatArray, b: FloatArray, level: float) -> tuple[float, int, int, float]:
        """argmax_p a.p s.t. b.p >= level: (value, i, j, theta), p = theta e_i + (1 - theta) e_j; i = -1 if infeasible."""

    def block_lp(self, a: FloatArray, b: FloatArray, level: float) -> tuple[float, FloatArray]:
        """The same LP for a handful of actions: (value, weights); value -inf, weights 0 if infeasible."""

    def rowwise_lp(self, a: FloatArray, b: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
        """The same LP on every row of (R, A) arrays: (values (R,), weights (R, A))."""

    def evaluate_many(self, f: FloatArray, g: FloatArray, gammas: FloatArray) -> tuple[FloatArray, FloatArray]:
        """value and safety (the multilinear forms) at each rule of ``gammas`` (K, N, |U^1|)."""

    def gradients(self, f: FloatArray, g: FloatArray, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
        """d/d gamma[tau, u] of value and safety, each (N, |U^1|)."""

    def segment_values(self, f: FloatArray, g: FloatArray, start: FloatArray, end: FloatArray,
                       grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """value and safety at (1 - s) start + s end for s in ``grid``."""

    def one_step_mixes(self, f: FloatArray, g: FloatArray, level: float) -> FloatArray:
        """Per step tau, the best rule mixing gamma_tau only (others pure), where one is feasible: (K, N, |U^1|)."""

    def is_kkt_point(self, f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                     tol: float = ...) -> bool:
        """First-order optimality of ``gamma`` for max value s.t. safety >= level."""

    def coordinate_ascent(self, f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                          sweeps: int) -> FloatArray:
        """Exact block-coordinate ascent from a feasible ``gamma``, at most ``sweeps`` sweeps."""

    def pair_exchange(self, f: FloatArray, g: FloatArray, gamma: FloatArray, level: float, tol: float,
                      steps: int) -> FloatArray:
        """Two blocks at a time towards a KKT point from a feasible ``gamma``, at most ``steps`` steps."""

    def two_block_step(self, f: FloatArray, g: FloatArray, gamma: FloatArray, level: float,
                       tol: float) -> tuple[FloatArray, bool]:
        """The exact two-block step from a feasible ``gamma``: (a strictly better feasible rule, True) or (gamma, False)."""

    def search(self, f: FloatArray, g: FloatArray, level: float, tol: float,
               sweeps: int) -> tuple[FloatArray, float, float, float, float, bool]:
        """DM_3 up to the SLSQP polish: (gamma, value, safety, upper, lower, unsettled)."""


def solver_backend(backend: str) -> SolverBackend:
    """The solver's steps for ``backend``: "numba" (numba required), "numpy", or "auto" (numba
    when it is installed), as ``SolverOptions.backend``."""
    return numba_backend if use_compiled(backend) else numpy_backend
