"""Eq. Bayesian on observations that are not model transitions: a stated noise model.

The engine's update (:func:`chmpc.engine.belief.update_belief`) needs the observed x' to be a
transition T(x, u^1, u^2) of the model, and raises ImpossibleObservationError on any other
state. A state from another simulator, projected onto the lattice, is rarely one. Here the
observation y of x' = T(x, u^1, u^2), u^2 ~ pi^{2,k}(x), is modelled as

    y = x'                 when y is a transition of x under u^1 (bit for bit): exact, and
                           the update is Eq. Bayesian itself, ``update_belief`` unchanged;
    y = x' + e, otherwise, e ~ N(0, diag(s_p^2, s_p^2, s_v^2)) on the human's (x2, y2, v2),

so that, in the second case,

    P(y | x, u^1, k)  proportional to  sum_{u^2} pi^{2,k}(x, u^2) exp(-||(y_h - T_h(x, u^1, u^2)) / s||^2 / 2),

with y_h, T_h the human's three coordinates and s = (s_p, s_p, s_v) (:class:`ObservationNoise`).
The ego's own coordinates of T do not depend on u^2, so their factor is the same for every k
and cancels in the posterior. The exact case is the limit s -> 0 of the Gaussian one: when y is
a transition, the terms of the u^2 that reach it dominate (the tests hold the two together).
The sums are taken in the log domain (log-sum-exp), so an observation far from every predicted
transition still moves the belief towards the level that explains it least badly instead of
underflowing to 0/0.

Never an exception on a finite observation: where Eq. Bayesian is 0/0 (a transition that every
level with positive belief gives probability zero, ``UnexplainedObservationError``), the belief
is kept for that step, as the campaigns' CH ego does (:class:`chmpc.eval.egos.CHEgo`), and the
update says so (``mode == "kept"``). With a likelihood floor f (the robust mode of
:mod:`chmpc.engine.belief`) each level's likelihood is raised to at least f, in the noisy case
relative to the largest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError, UnexplainedObservationError
from chmpc.core.game import FloatArray
from chmpc.core.validation import is_finite_number
from chmpc.engine.belief import level_likelihoods, update_belief
from chmpc.engine.levelk import LevelKModels

#: The length of a driving state row (x1, y1, v1, x2, y2, v2), which the noise model is stated on.
DRIVING_DIM = 6
#: How an update was made: Eq. Bayesian on a model transition, the Gaussian noise model, or
#: the belief kept (Eq. Bayesian 0/0).
MODES: tuple[str, ...] = ("exact", "noisy", "kept")


@dataclass(frozen=True)
class ObservationNoise:
    """Standard deviations of the observation noise: ``position`` [m] on each position
    coordinate, ``speed`` [m/s] on the speed (both finite and > 0).

    The defaults, 0.5 m and 0.5 m/s, are of the size of the lattice's own rounding (0.25 m,
    and speeds a step of 2 m/s apart) and of a 1 s step integrated another way (Euler at
    15 Hz moves v + 0.467 a instead of v + a / 2: 0.13 m at 4 m/s^2)."""

    position: float = 0.5
    speed: float = 0.5

    def __post_init__(self) -> None:
        for name in ("position", "speed"):
            value = getattr(self, name)
            if not (is_finite_number(value) and value > 0):
                raise ConfigError(f"noise.{name}", f"must be a finite number > 0, got {value!r}")

    def scales(self) -> FloatArray:
        """(s_p, s_p, s_v): the scale of the human's (x2, y2, v2)."""
        return np.array([self.position, self.position, self.speed], dtype=np.float64)


@dataclass(frozen=True)
class BeliefUpdate:
    """One update: the posterior, how it was made (:data:`MODES`), and per level the
    likelihood used (exact: P(x' | x, u^1, k); noisy: relative to the largest, so in (0, 1];
    kept: the exact ones, all zero where the belief is positive)."""

    belief: FloatArray
    mode: str
    likelihoods: FloatArray


def successors(models: LevelKModels, state: FloatArray, ego_action: int) -> FloatArray:
    """T(x, u^1, u^2) for every u^2, shape (|U^2|, state_dim)."""
    game = models.game
    n1, n2 = game.n_actions
    if not 0 <= int(ego_action) < n1:
        raise ConfigError("ego_action", f"must be in 0..{n1 - 1}, got {ego_action!r}")
    rows = np.repeat(np.asarray(state, dtype=np.float64).reshape(1, -1), n2, axis=0)
    return np.asarray(game.step(rows, np.full(n2, int(ego_action)), np.arange(n2)), dtype=np.float64)


def is_transition(models: LevelKModels, state: FloatArray, ego_action: int, observed: FloatArray) -> bool:
    """Whether ``observed`` is T(x, u^1, u^2) for some u^2, bit for bit (as the engine interns)."""
    y = np.asarray(observed, dtype=np.float64).reshape(-1)
    return any(row.tobytes() == y.tobytes() for row in successors(models, state, ego_action))


def noisy_log_likelihoods(models: LevelKModels, state: FloatArray, ego_action: int, observed: FloatArray,
                          noise: ObservationNoise, levels: tuple[int, ...]) -> FloatArray:
    """log P(y | x, u^1, k) of the Gaussian model (module docstring) for each k in ``levels``,
    up to one constant shared by every k (driving state rows)."""
    nxt = successors(models, state, ego_action)[:, 3:6]
    y = np.asarray(observed, dtype=np.float64).reshape(-1)[3:6]
    with np.errstate(over="ignore"):
        log_kernel = -0.5 * np.sum(((y - nxt) / noise.scales()) ** 2, axis=1)
    x = np.asarray(state, dtype=np.float64).reshape(1, -1)
    with np.errstate(divide="ignore"):
        log_pi = np.log(np.stack([models.policy(2, k, x)[0] for k in levels]))
    return logsumexp(log_pi + log_kernel[None, :], axis=1)


def logsumexp(a: FloatArray, axis: int) -> FloatArray:
    """log sum exp along ``axis``; -inf where every term is -inf."""
    top = np.max(a, axis=axis, keepdims=True)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.squeeze(safe, axis=axis) + np.log(np.sum(np.exp(a - safe), axis=axis))


def noisy_update(belief: FloatArray, log_lik: FloatArray, likelihood_floor: float | None) -> BeliefUpdate:
    """b'(k) proportional to b(k) P(y | x, u^1, k) from the log-likelihoods, in the log domain;
    the belief kept where no level with positive belief has a finite likelihood."""
    b = np.asarray(belief, dtype=np.float64)
    top = np.max(log_lik)
    log_rel = log_lik - top if np.isfinite(top) else np.full_like(log_lik, -np.inf)
    rel = np.exp(log_rel)
    if likelihood_floor is not None:  # rel >= f > 0 from here: no underflow left to guard against
        rel = np.maximum(rel, likelihood_floor)
        log_rel = np.log(rel)
    with np.errstate(divide="ignore"):
        log_post = np.log(b) + log_rel
    total = logsumexp(log_post, axis=0)
    if not np.isfinite(total):
        return BeliefUpdate(b.copy(), "kept", rel)
    return BeliefUpdate(np.exp(log_post - total), "noisy", rel)


def tolerant_update(models: LevelKModels, belief: FloatArray, state: FloatArray, ego_action: int,
                    observed: FloatArray, noise: ObservationNoise = ObservationNoise(),
                    likelihood_floor: float | None = None, levels: tuple[int, ...] | None = None) -> BeliefUpdate:
    """The posterior over ``levels`` (the spec's K by default) after observing ``observed``
    from ``state`` under ``ego_action``: Eq. Bayesian when the observation is a model
    transition, the Gaussian noise model otherwise (module docstring); never raises on a
    finite observation."""
    levels = models.spec.levels if levels is None else tuple(levels)
    if likelihood_floor is not None and not likelihood_floor > 0.0:
        raise ConfigError("likelihood_floor", f"must be > 0, got {likelihood_floor!r}")
    y = np.asarray(observed, dtype=np.float64).reshape(-1) + 0.0  # -0.0 to 0.0, as the lattice holds it
    if not is_transition(models, state, ego_action, y):
        if models.game.state_dim != DRIVING_DIM:
            raise ConfigError("observed", f"{y.tolist()} is no transition of the model, and the noise model is "
                                          "defined on driving state rows (x1, y1, v1, x2, y2, v2) only")
        log_lik = noisy_log_likelihoods(models, state, ego_action, y, noise, levels)
        return noisy_update(belief, log_lik, likelihood_floor)
    lik = level_likelihoods(models, state, ego_action, y, levels)
    try:
        post = update_belief(models, belief, state, ego_action, y, likelihood_floor, levels)
    except UnexplainedObservationError:
        return BeliefUpdate(np.asarray(belief, dtype=np.float64).copy(), "kept", lik)
    return BeliefUpdate(post, "exact", lik)
