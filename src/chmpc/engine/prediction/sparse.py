"""Prediction over the augmented state (x, sigma): Propositions 1 and 2, fast.

For a randomized open-loop rule Gamma = (gamma_0..gamma_{N-1}) over U^1, starting from the
observed x_t and the belief b over K,

    value(Gamma)  = E[ sum_{tau=0}^{N-1} lambda^tau R^1(x_tau, u^1_tau, u^2_tau) ]      (Prop. 1)
    safety(Gamma) = P( x_{tau+1} in X_{t+tau+1} for all tau = 0..N-1 )               (Prop. 2)

with u^1_tau ~ gamma_tau and u^2_tau ~ pi^{2,sigma}(x_tau). The value is over the unconstrained
distribution (Eq. state_prediction); the safety over the distribution with the unsafe mass
removed at each step (Prop. 2, steps 2-4). Where Prop. 1 assumes R^1 of the next state, the
general R^1(x, u^1, u^2) is used here; the two agree when R^1 depends on the next state only.

Instead of dense |X x K| vectors, the distributions are kept as sparse lists of entries
(x, sigma, still-safe flag, probability: :mod:`chmpc.engine.prediction.entries`), merged when two
branches reach the same point, and the last step is read off one-step tables instead of being
expanded. The walk is the ``walk`` of :mod:`chmpc.engine.prediction.numpy_walk` or of
:mod:`chmpc.engine.prediction.numba_walk`, chosen by
:func:`chmpc.engine.prediction.backend.walk_backend`. The dense, literal formulas are in
:mod:`chmpc.engine.prediction.dense` and are the tests' oracle.

Both functions are multilinear in (gamma_0..gamma_{N-1}), so :func:`sequence_tables` computes
them once for every pure sequence (the tree of ego prefixes): any Gamma's value is then the
contraction of that table with the gammas (see :mod:`chmpc.engine.solver.multilinear` and :mod:`chmpc.engine.decision`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.game import FloatArray
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction import numpy_walk
from chmpc.engine.prediction.backend import walk_backend
from chmpc.engine.prediction.entries import initial_entries


@dataclass(frozen=True)
class Prediction:
    """Expected discounted reward (Prop. 1) and time-joint safety probability (Prop. 2)."""

    value: float
    safety: float


@dataclass(frozen=True)
class SequenceTables:
    """value[s] and safety[s] for every pure ego sequence s in (U^1)^N, arrays of shape (|U^1|,)*N."""

    value: FloatArray
    safety: FloatArray


def predict(models: LevelKModels, state: FloatArray, belief: FloatArray, gamma: FloatArray,
            t: int = 0, levels: tuple[int, ...] | None = None, backend: str = "auto") -> Prediction:
    """value(Gamma) and safety(Gamma) for one randomized rule ``gamma`` of shape (N, |U^1|).

    ``belief`` is over ``levels`` (the spec's K by default). ``backend``: "auto" (the compiled
    walk of :mod:`chmpc.engine.prediction.numba_walk` when numba is installed and the safe sets
    are time-invariant), "numba" (the same, numba required) or "numpy"
    (:func:`chmpc.engine.prediction.backend.walk_backend`).
    """
    gamma = np.asarray(gamma, dtype=np.float64)
    n_h = models.spec.horizon
    if gamma.shape != (n_h, models.graph.n_actions[0]):
        raise ValueError(f"gamma must have shape {(n_h, models.graph.n_actions[0])}, got {gamma.shape}")
    start = initial_entries(models, state, belief, levels)
    value, safety = walk_backend(models, backend).walk(models, start, t, gamma)
    return Prediction(value=float(value[0]), safety=float(safety[0]))


def sequence_tables(models: LevelKModels, state: FloatArray, belief: FloatArray,
                    t: int = 0, levels: tuple[int, ...] | None = None, backend: str = "auto") -> SequenceTables:
    """value and safety of every pure ego sequence (the multilinear forms' coefficients);
    ``backend`` as in :func:`predict`."""
    shape = (models.graph.n_actions[0],) * models.spec.horizon
    start = initial_entries(models, state, belief, levels)
    value, safety = walk_backend(models, backend).walk(models, start, t, None)
    return SequenceTables(value=value.reshape(shape), safety=safety.reshape(shape))


def survival_tables(models: LevelKModels, state: FloatArray, belief: FloatArray, t: int = 0,
                    levels: tuple[int, ...] | None = None) -> tuple[FloatArray, ...]:
    """S_1..S_N: S_k[s] = P(safe at steps 1..k | pure ego sequence s) (Prop. 2 cut at step k),
    each of shape (|U^1|,)*N (constant in s_k..s_{N-1}); S_N is the safety of
    :func:`sequence_tables`. Always the numpy walk (:func:`chmpc.engine.prediction.numpy_walk.survival_walk`):
    it is needed only where no rule is feasible."""
    a1, n_h = models.graph.n_actions[0], models.spec.horizon
    start = initial_entries(models, state, belief, levels)
    by_prefix = numpy_walk.survival_walk(models, start, t)
    return tuple(np.broadcast_to(s.reshape((a1,) * k + (1,) * (n_h - k)), (a1,) * n_h).copy()
                 for k, s in enumerate(by_prefix, start=1))
