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
(x, sigma, still-safe flag, probability), merged when two branches reach the same point, and
the last step is read off one-step tables instead of being expanded. The dense, literal
formulas are in :mod:`chmpc.dense` and are the tests' oracle.

Both functions are multilinear in (gamma_0..gamma_{N-1}), so :func:`sequence_tables` computes
them once for every pure sequence (the tree of ego prefixes): any Gamma's value is then the
contraction of that table with the gammas (see :mod:`chmpc.decision`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.game import FloatArray, IntArray
from chmpc.levelk import LevelKModels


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


@dataclass
class _Entries:
    """A sparse distribution: entry j is (prefix, state id, level index, still safe) with mass p."""

    prefix: IntArray
    sid: IntArray
    lev: IntArray
    alive: np.ndarray
    p: FloatArray
    levels: tuple[int, ...]


def _initial(models: LevelKModels, state: FloatArray, belief: FloatArray,
             levels: tuple[int, ...] | None) -> _Entries:
    """pi_{0|t}: the observed state with the belief over K (levels of zero belief dropped)."""
    levels = models.spec.levels if levels is None else tuple(int(k) for k in levels)
    b = np.asarray(belief, dtype=np.float64).ravel()
    if b.shape != (len(levels),):
        raise ValueError(f"belief must have {len(levels)} entries (levels {list(levels)}), got {b.shape}")
    x = models.graph.intern(np.asarray(state, dtype=np.float64).reshape(1, -1))[0]
    lev = np.flatnonzero(b > 0.0)
    n = len(lev)
    return _Entries(np.zeros(n, np.int64), np.full(n, x, np.int64), lev.astype(np.int64),
                    np.ones(n, np.bool_), b[lev], levels)


def _environment_policy(models: LevelKModels, e: _Entries) -> FloatArray:
    """pi^{2,sigma}(x, .) for each entry, by its own level."""
    levels = e.levels
    if len(levels) == 1:
        return models.policy_ids(2, levels[0], e.sid)
    out = np.empty((len(e.sid), models.graph.n_actions[1]))
    bounds = np.searchsorted(e.lev, np.arange(len(levels) + 1))  # entries are sorted by level
    for j, k in enumerate(levels):
        lo, hi = bounds[j], bounds[j + 1]
        if hi > lo:
            out[lo:hi] = models.policy_ids(2, k, e.sid[lo:hi])
    return out


def _one_step(models: LevelKModels, e: _Entries, t: int,
              last: bool) -> tuple[FloatArray, FloatArray | None, FloatArray, np.ndarray]:
    """Per entry and ego action: the expected reward and (on the last step) the safe-survival
    mass; with the environment's policy and the safety of every branch."""
    graph = models.graph
    pi2 = _environment_policy(models, e)                     # (n, A2)
    rew = np.einsum("nab,nb->na", graph.rewards(1, e.sid), pi2)
    safe = graph.step_safe(e.sid, t)                         # (n, A1, A2)
    survive = None
    if last:
        survive = np.einsum("nab,nb->na", safe.astype(np.float64), pi2) * e.alive[:, None]
    return rew, survive, pi2, safe


def _merge(prefix: IntArray, sid: IntArray, lev: IntArray, alive: np.ndarray, p: FloatArray,
           levels: tuple[int, ...], n_states: int) -> _Entries:
    """Sum the mass of entries that share (prefix, state, level, alive); drop zero mass."""
    keep = p > 0.0
    prefix, sid, lev, alive, p = prefix[keep], sid[keep], lev[keep], alive[keep], p[keep]
    n_prefix = int(prefix.max()) + 1 if len(prefix) else 1
    # level most significant, so the merged entries come sorted by level
    key = ((lev * n_prefix + prefix) * n_states + sid) * 2 + alive
    uniq, inv = np.unique(key, return_inverse=True)
    mass = np.bincount(inv.ravel(), weights=p, minlength=len(uniq))
    alive_u = (uniq % 2).astype(np.bool_)
    rest = uniq // 2
    sid_u = rest % n_states
    rest //= n_states
    return _Entries(rest % n_prefix, sid_u, rest // n_prefix, alive_u, mass, levels)


def _branch(models: LevelKModels, e: _Entries, pi2: FloatArray, safe: np.ndarray,
            ego_weight: FloatArray | None) -> _Entries:
    """The next distribution: every (u^1, u^2) branch; prefixes extended unless ego_weight given."""
    nxt = models.graph.successors(e.sid)
    n, a1, a2 = nxt.shape
    w = pi2[:, None, :] * e.p[:, None, None]
    if ego_weight is None:
        prefix = e.prefix[:, None, None] * a1 + np.arange(a1)[None, :, None]
    else:
        w = w * ego_weight[None, :, None]
        prefix = np.broadcast_to(e.prefix[:, None, None], nxt.shape)
    shape = nxt.shape
    return _merge(np.broadcast_to(prefix, shape).ravel(), nxt.ravel(),
                  np.broadcast_to(e.lev[:, None, None], shape).ravel(),
                  (e.alive[:, None, None] & safe).ravel(), np.broadcast_to(w, shape).ravel(),
                  e.levels, models.graph.n_states)


def _sum_by_prefix(prefix: IntArray, rows: FloatArray, n_prefix: int) -> FloatArray:
    """out[q, a] = sum of rows[j, a] over the entries j with prefix q."""
    a = rows.shape[1]
    flat = (prefix[:, None] * a + np.arange(a)[None, :]).ravel()
    return np.bincount(flat, weights=rows.ravel(), minlength=n_prefix * a).reshape(n_prefix, a)


def predict(models: LevelKModels, state: FloatArray, belief: FloatArray, gamma: FloatArray,
            t: int = 0, levels: tuple[int, ...] | None = None) -> Prediction:
    """value(Gamma) and safety(Gamma) for one randomized rule ``gamma`` of shape (N, |U^1|).

    ``belief`` is over ``levels`` (the spec's K by default).
    """
    gamma = np.asarray(gamma, dtype=np.float64)
    n_h = models.spec.horizon
    if gamma.shape != (n_h, models.graph.n_actions[0]):
        raise ValueError(f"gamma must have shape {(n_h, models.graph.n_actions[0])}, got {gamma.shape}")
    e = _initial(models, state, belief, levels)
    lam = models.spec.discount
    value = 0.0
    for tau in range(n_h):
        rew, survive, pi2, safe = _one_step(models, e, t + tau, last=tau == n_h - 1)
        value += lam**tau * float(e.p @ (rew @ gamma[tau]))
        if survive is not None:
            return Prediction(value=value, safety=float(e.p @ (survive @ gamma[tau])))
        e = _branch(models, e, pi2, safe, gamma[tau])
    raise AssertionError("unreachable")


def sequence_tables(models: LevelKModels, state: FloatArray, belief: FloatArray,
                    t: int = 0, levels: tuple[int, ...] | None = None) -> SequenceTables:
    """value and safety of every pure ego sequence (the multilinear forms' coefficients)."""
    n_h = models.spec.horizon
    a1 = models.graph.n_actions[0]
    e = _initial(models, state, belief, levels)
    lam = models.spec.discount
    value = np.zeros((a1,) * n_h)
    for tau in range(n_h):
        rew, survive, pi2, safe = _one_step(models, e, t + tau, last=tau == n_h - 1)
        n_prefix = a1**tau
        # reward at step tau, indexed by the prefix of length tau + 1
        step_value = _sum_by_prefix(e.prefix, e.p[:, None] * rew, n_prefix)
        value += lam**tau * step_value.reshape((a1,) * (tau + 1) + (1,) * (n_h - tau - 1))
        if survive is not None:
            safety = _sum_by_prefix(e.prefix, e.p[:, None] * survive, n_prefix)
            return SequenceTables(value=value, safety=safety.reshape((a1,) * n_h))
        e = _branch(models, e, pi2, safe, None)
    raise AssertionError("unreachable")
